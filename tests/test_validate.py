"""``swarmrt validate``: every bad file in tests/corpus/bad/ fails with one helpful line.

Each corpus file must exit with code 2 and print exactly one line on stderr that names the file
and contains the substring recorded for it in ``tests/corpus/bad/expected.toml`` (no traceback).
Most cases run in-process through typer's CliRunner (stderr is captured apart from stdout);
a handful run the real CLI as subprocesses, to check what a user sees.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmrt.cli import app
from swarmrt.topology import TopologyError, load_topology

ROOT = Path(__file__).resolve().parent.parent
BAD = ROOT / "tests" / "corpus" / "bad"
TOPOLOGIES = sorted((ROOT / "topologies").glob("*.toml"))
EXPECTED: dict[str, str] = tomllib.loads((BAD / "expected.toml").read_text(encoding="utf-8"))
BAD_FILES = sorted(p for p in BAD.glob("*.toml") if p.name != "expected.toml")
TRIANGLE = ROOT / "topologies" / "triangle.toml"

pytestmark = pytest.mark.timeout(60)


def _validate(*args: str):
    return CliRunner().invoke(app, ["validate", *args])


def _one_error_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got {len(lines)}: {stderr!r}"
    return lines[0]


def test_corpus_is_complete() -> None:
    """Every corpus file has an expected message and every expected message has a file."""
    assert len(BAD_FILES) >= 30
    assert {p.stem for p in BAD_FILES} == set(EXPECTED)


@pytest.mark.parametrize("path", BAD_FILES, ids=lambda p: p.stem)
def test_bad_file_fails_with_one_line(path: Path) -> None:
    res = _validate(str(path))
    assert res.exit_code == 2, (res.exit_code, res.stdout, res.stderr, res.exception)
    line = _one_error_line(res.stderr)
    assert "Traceback" not in res.stderr
    assert res.stdout == ""
    assert line.startswith("error: ")
    assert path.name in line
    assert EXPECTED[path.stem] in line, line


@pytest.mark.parametrize("path", TOPOLOGIES, ids=lambda p: p.stem)
def test_shipped_topologies_validate(path: Path) -> None:
    res = _validate(str(path))
    assert res.exit_code == 0, res.stderr
    assert res.stderr == ""
    assert f"{path}: ok" in res.stdout


# --- the real command line, a few times (each start costs ~0.5 s) ---------------------------


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmrt.cli", *args],
        capture_output=True, text=True, timeout=30, cwd=ROOT,
    )


@pytest.mark.parametrize("name", ["syntax_unclosed_array", "no_spanning_tree", "expr_import",
                                  "markup_in_key"])
def test_bad_file_subprocess(name: str) -> None:
    path = BAD / f"{name}.toml"
    proc = _cli("validate", str(path))
    assert proc.returncode == 2, proc.stderr
    line = _one_error_line(proc.stderr)
    assert "Traceback" not in proc.stderr
    assert path.name in line and EXPECTED[name] in line


def test_good_file_subprocess() -> None:
    proc = _cli("validate", str(TRIANGLE))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert "ok — 4 robots (R0 leads), 3 edges, 60 s at dt = 0.01 s" in proc.stdout


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + TRIANGLE.read_bytes())
    res = _validate(str(path))
    assert res.exit_code == 0, res.stderr


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(TRIANGLE.read_bytes().replace(b"triangle", b"tri\xe1ngulo", 1))
    res = _validate(str(path))
    assert res.exit_code == 2
    assert "latin1.toml: cannot read the file" in _one_error_line(res.stderr)


def test_missing_file() -> None:
    res = _validate(str(BAD / "does-not-exist.toml"))
    assert res.exit_code == 2
    assert "does-not-exist.toml: file not found" in _one_error_line(res.stderr)


# --- --set overrides --------------------------------------------------------------------------


def test_set_applies() -> None:
    res = _validate(str(TRIANGLE), "--set", "sim.duration=12.5", "--set", "estimator.gamma=4")
    assert res.exit_code == 0, res.stderr
    assert "12.5 s at dt = 0.01 s" in res.stdout
    topo = load_topology(TRIANGLE, ["sim.duration=12.5", "estimator.gamma=4"])
    assert topo.sim.duration == 12.5
    assert topo.estimator.gamma == 4.0


def test_set_robot_pose_by_id() -> None:
    res = _validate(str(TRIANGLE), "--set", "robots.R1.pose=[0, 0, 1]")
    assert res.exit_code == 0, res.stderr
    topo = load_topology(TRIANGLE, ["robots.R1.pose=[0, 0, 1]"])
    assert topo.robot("R1").pose == (0.0, 0.0, 1.0)
    assert topo.robot("R2").pose == (10.0, 30.0, 17.0)  # the others are untouched


@pytest.mark.parametrize(
    ("assignment", "expected"),
    [
        ("estimator.gama=5",
         "estimator.gama (from --set estimator.gama=5): unknown key 'gama' — "
         "fix: did you mean 'gamma'?"),
        ("sim.dt=-1", "sim.dt (from --set sim.dt=-1): must be > 0, got -1"),
        ("robots.R1.pose=[0, 0]",
         "(from --set robots.R1.pose=[0, 0]): pose needs 3 numbers, got 2"),
        ("robots.R9.pose=[0, 0, 1]", "--set robots.R9.pose: no robot with id 'R9'"),
        ("follower.controller=kanyama", "did you mean 'kanayama'?"),
        ("sim.dt", "expected KEY=VALUE"),
    ],
)
def test_set_errors(assignment: str, expected: str) -> None:
    res = _validate(str(TRIANGLE), "--set", assignment)
    assert res.exit_code == 2, res.stdout
    line = _one_error_line(res.stderr)
    assert "triangle.toml" in line
    assert expected in line, line


# --- agents named in a topology are resolved --------------------------------------------------


def _with_agent(tmp_path: Path, agent: str) -> Path:
    text = TRIANGLE.read_text(encoding="utf-8").replace(
        'controller = "pd"', f'controller = "pd"\nagent = "{agent}"', 1
    )
    path = tmp_path / "scenario.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_agent_file_resolves(tmp_path: Path) -> None:
    (tmp_path / "my_agent.py").write_text(
        "from swarmrt.agents.follower import FollowerAgent\n\n"
        "class MyFollower(FollowerAgent):\n    pass\n",
        encoding="utf-8",
    )
    res = _validate(str(_with_agent(tmp_path, "my_agent.py:MyFollower")))
    assert res.exit_code == 0, res.stderr


def test_agent_file_that_fails_to_import(tmp_path: Path) -> None:
    (tmp_path / "broken_agent.py").write_text("raise RuntimeError('boom\\nsecond line')\n",
                                              encoding="utf-8")
    res = _validate(str(_with_agent(tmp_path, "broken_agent.py:Nope")))
    assert res.exit_code == 2
    line = _one_error_line(res.stderr)
    assert "follower.agent" in line and "failed to load: RuntimeError: boom second line" in line


def test_agent_not_checked_by_plain_load() -> None:
    """load_topology resolves agents only when asked (plant/supervisor processes do not)."""
    path = BAD / "unknown_agent.toml"
    load_topology(path)
    with pytest.raises(TopologyError, match="unknown agent 'folower'"):
        load_topology(path, agents=True)


# -- odd files (issue 14): validate blocked for ever on a FIFO, read a 3 GB file whole -----------

def test_a_fifo_or_a_device_is_refused_without_blocking(tmp_path) -> None:
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero")):
        res = subprocess.run([sys.executable, "-m", "swarmrt.cli", "validate", str(path)],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, (path, res.stderr)
        line = _one_error_line(res.stderr)
        assert str(path) in line and "not a regular file" in line, line


def test_an_oversize_file_is_refused_with_one_line(tmp_path) -> None:
    big = tmp_path / "big.toml"
    with big.open("wb") as fh:  # sparse: 3 GB of nothing, no disk used
        fh.truncate(3 * 1024**3)
    res = _validate(str(big))
    assert res.exit_code == 2, (res.stdout, res.stderr, res.exception)
    line = _one_error_line(res.stderr)
    assert "big.toml" in line and "larger than 1024 KiB" in line, line


@pytest.mark.parametrize(("fault", "warning"), [
    ("crash robot=R2 at=1e9", "starts at t = 1e+09 s, after the run ends (60 s); it has no effect"),
    ("delay ms=1e12", "ms = 1e+12 is at least the whole run (60 s): no message on these links"),
    ("chaos rate=1000/s", "a crash every 0.001 s on average is faster than a restart"),
])
def test_faults_that_cannot_happen_or_dwarf_the_run_are_warned(fault, warning) -> None:
    res = _validate(str(TRIANGLE), "--fault", fault)
    assert res.exit_code == 0, res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert line.startswith("warning: faults[0]") and warning in line, line


def test_ordinary_faults_give_no_warning() -> None:
    res = _validate(str(TRIANGLE), "--fault", "delay ms=100", "--fault", "chaos rate=1/min")
    assert res.exit_code == 0 and res.stderr == "", res.stderr

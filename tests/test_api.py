"""The public Python API (swarmrt.load / simulate / up), its typing and its notebook (issue 20)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import uuid
from pathlib import Path

import numpy as np
import psutil
import pytest

import swarmrt
from swarmrt.metrics import load_timeseries
from swarmrt.recorder import _fmt
from tests.proctools import run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
# differ between two runs of the same scenario: the wall clock
WALL_KEYS = ("wall_time_s", "real_time_factor")


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "swarmrt.cli", *args], capture_output=True,
                          text=True, timeout=240, cwd=cwd)


def _csv_from_frame(df) -> str:
    """The DataFrame written back as the recorder writes: equal text = equal bits."""
    lines = [",".join(df.columns)]
    ks = df["k"].to_numpy()
    body = df.drop(columns="k").to_numpy()
    for k, row in zip(ks, body, strict=True):
        lines.append(",".join([str(int(k)), *(_fmt(x) for x in row)]))
    return "\n".join(lines) + "\n"


@pytest.fixture
def no_disk(tmp_path, monkeypatch):
    """An empty working directory and an empty temporary-files root; both must stay empty."""
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp))
    yield
    assert list(cwd.iterdir()) == [], "simulate(out=None) left files in the working directory"
    assert list(tmp.iterdir()) == [], "simulate(out=None) left its temporary folder"


def test_simulate_the_triangle_equals_the_cli_run(tmp_path, no_disk):
    res = swarmrt.simulate(swarmrt.load(TRIANGLE))
    assert res.run_dir is None
    cli_dir = tmp_path / "cli"
    r = _cli("sim", str(TRIANGLE), "--out", str(cli_dir), "--no-progress")
    assert r.returncode == 0, r.stderr
    cli_summary = json.loads((cli_dir / "summary.json").read_text())
    assert set(res.summary) == set(cli_summary)
    for key in cli_summary:
        if key not in WALL_KEYS:
            assert res.summary[key] == cli_summary[key], key
    # the DataFrame is the CSV: same columns, float64, and written back it is the same text
    csv = (cli_dir / "timeseries.csv").read_text()
    assert list(res.timeseries.columns) == csv.split("\n", 1)[0].split(",")
    assert set(res.timeseries.dtypes) == {np.dtype("float64")}
    assert len(res.timeseries) == 6001
    assert _csv_from_frame(res.timeseries) == csv
    ts = load_timeseries(cli_dir / "timeseries.csv")
    for col, values in ts.items():
        assert np.array_equal(res.timeseries[col].to_numpy(), values, equal_nan=True), col


def _cli_error(*args: str) -> str:
    r = _cli("validate", str(TRIANGLE), *args)
    assert r.returncode == 2 and r.stderr.startswith("error: "), (r.stdout, r.stderr)
    return r.stderr.removeprefix("error: ").strip()


@pytest.mark.parametrize(("kwargs", "cli_args"), [
    ({"estimator__gamm": 5}, ["--set", "estimator.gamm=5"]),
    ({"estimator": {"gamma": -1}}, ["--set", "estimator.gamma=-1"]),
    ({"robots__R9__pose": [0, 0, 1]}, ["--set", "robots.R9.pose=[0, 0, 1]"]),
    ({"follower__controller": "pdq"}, ["--set", 'follower.controller="pdq"']),
    ({"faults": ["loss links=R1->R9 rate=0.3"]}, ["--fault", "loss links=R1->R9 rate=0.3"]),
])
def test_a_bad_input_raises_with_the_cli_text(kwargs, cli_args):
    with pytest.raises(swarmrt.SwarmrtError) as info:
        swarmrt.load(TRIANGLE, **kwargs)
    assert str(info.value) == _cli_error(*cli_args)
    assert "\n" not in str(info.value)


def test_a_missing_file_and_a_crash_in_sim(tmp_path):
    with pytest.raises(swarmrt.SwarmrtError, match="file not found"):
        swarmrt.load(tmp_path / "nope.toml")
    sc = swarmrt.load(TRIANGLE, duration=1, faults=["crash robot=R2 at=0.5"])
    r = _cli("sim", str(TRIANGLE), "--duration", "1", "--fault", "crash robot=R2 at=0.5",
             "--out", str(tmp_path / "x"))
    with pytest.raises(swarmrt.SwarmrtError) as info:
        swarmrt.simulate(sc)
    assert r.returncode == 2 and r.stderr.strip() == f"error: {info.value}"


def test_out_keeps_the_folder_and_save_writes_it(tmp_path):
    sc = swarmrt.load(TRIANGLE, duration=1, estimator={"gamma": 5}, faults="loss rate=0.2")
    assert sc.topology.estimator.gamma == 5 and sc.duration == 1
    assert sc.faults == ("loss rate=0.2",) and len(sc.topology.faults) == 1
    kept = swarmrt.simulate(sc, out=tmp_path / "run")
    assert kept.run_dir == tmp_path / "run"
    assert kept.summary == json.loads((tmp_path / "run" / "summary.json").read_text())
    assert kept.summary["faults"]["total"]["dropped"] > 0
    saved = kept.save(tmp_path / "copy")
    for name in ("timeseries.csv", "summary.json", "topology.toml", "run.json"):
        assert (saved / name).read_bytes() == (tmp_path / "run" / name).read_bytes(), name
    with pytest.raises(swarmrt.SwarmrtError, match="already holds a run"):
        kept.save(saved)
    # the saved folder is a run folder for the other commands
    r = _cli("summarize", str(saved), "--force")
    assert r.returncode == 0 and "complete: true" in r.stdout, r.stderr
    # export from memory = export of the folder
    r = _cli("export", str(tmp_path / "run"), "--format", "mcap")
    assert r.returncode == 0, r.stderr
    mine = kept.export(tmp_path / "mine.mcap")
    assert _mcap_messages(mine) == _mcap_messages(tmp_path / "run" / "recording.mcap")
    kept.export(tmp_path / "t.parquet", format="parquet")
    with pytest.raises(swarmrt.SwarmrtError, match="--format 'bag'"):
        kept.export(tmp_path / "x", format="bag")


def _mcap_messages(path: Path) -> list[tuple[str, int, bytes]]:
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        return [(c.topic, m.log_time, m.data) for _s, c, m in make_reader(fh).iter_messages()]


def test_figures_are_figures_and_nothing_is_written(no_disk):
    from matplotlib.figure import Figure

    res = swarmrt.simulate(swarmrt.load(TRIANGLE, duration=2))
    figs = res.figures()
    assert {"trajectories", "total_error", "estimates"} <= set(figs)
    assert all(isinstance(f, Figure) and f.axes for f in figs.values())


@pytest.mark.processes
def test_up_gives_the_simulators_record_and_leaves_nothing(no_disk):
    sc = swarmrt.load(TRIANGLE, duration=1)
    run_id = f"api-{uuid.uuid4().hex[:8]}"
    try:
        res = swarmrt.up(sc, run_id=run_id)
    finally:
        left = [p.pid for p in run_processes(run_id)]
        alive = wait_gone(left, 10)
        for pid in alive:
            os.kill(pid, 9)
    assert alive == [], f"processes of run {run_id} survived: {alive}"
    assert res.summary["mode"] == "up" and res.summary["complete"] is True
    ref = swarmrt.simulate(sc)
    assert _csv_from_frame(res.timeseries) == _csv_from_frame(ref.timeseries)
    with pytest.raises(swarmrt.SwarmrtError, match="--clock 'wall'"):
        swarmrt.up(sc, clock="wall")


@pytest.mark.slow
def test_mypy_strict_on_the_api_and_its_example(tmp_path):
    """mypy --strict passes on swarmrt/api.py and docs/api_example.py — and does see the types
    (a misuse in a third file is reported, so the lazy ``swarmrt.simulate`` is not ``Any``)."""
    # a module name of its own: mypy's cache (shared, for speed) is keyed by module name
    bad = tmp_path / f"misuse_{uuid.uuid4().hex[:12]}.py"
    bad.write_text("import swarmrt\n\n"
                   "n: int = swarmrt.simulate('x')\n"
                   "swarmrt.load(3.5)\n")
    r = subprocess.run(
        [sys.executable, "-m", "mypy", "--strict", "--follow-imports=silent",
         "--no-error-summary", "--cache-dir", str(ROOT / ".mypy_cache"),
         "swarmrt/api.py", "docs/api_example.py", str(bad)],
        capture_output=True, text=True, cwd=ROOT, timeout=280)
    errors = [ln for ln in r.stdout.splitlines() if ": error:" in ln]
    assert [ln for ln in errors if not ln.startswith(str(bad))] == [], r.stdout
    assert [ln.split(":")[1] for ln in errors] == ["3", "4"], r.stdout


@pytest.mark.slow
def test_the_notebook_runs(tmp_path):
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "docs" / "api.ipynb", as_version=4)
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    NotebookClient(nb, timeout=240, kernel_name="python3",
                   resources={"metadata": {"path": str(ROOT / "docs")}}).execute()
    outputs = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code"
                      for o in c.get("outputs", []))
    assert "triangle ['R0', 'R1', 'R2', 'R3'] 5.0 s at dt = 0.01 s" in outputs
    assert "unknown key 'gamm'" in outputs
    assert "run folder: None" in outputs
    kernels = [p.pid for p in psutil.Process().children(recursive=True) if p.pid not in before]
    assert wait_gone(kernels, 10) == [], "the notebook's kernel survived"
    assert not (ROOT / "docs" / "runs").exists()


def test_the_example_script_runs():
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "api_example.py"), "--duration", "3"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    values = dict(line.split() for line in r.stdout.splitlines())
    assert 0.2 < float(values["drop_fraction"]) < 0.4

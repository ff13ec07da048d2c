"""Run folders: topology.toml / run.json at the start of a run, and `swarmrt summarize`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarmrt.run import RUN_INFO, SUMMARY, TOPOLOGY_COPY, RunFolderError, summarize_run
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmrt.cli", *args], capture_output=True,
                          text=True, timeout=60)


def test_the_copy_is_the_topology_as_run(tmp_path):
    overrides = ["sim.duration=2", "estimator.gamma=7.5", "robots.R2.pose=[1,2,3]"]
    topo = load_topology(TRIANGLE, overrides, faults=["loss rate=0.1 start=0.5"])
    run_sim(topo, tmp_path, topology_path=TRIANGLE)
    assert load_topology(tmp_path / TOPOLOGY_COPY) == topo
    info = json.loads((tmp_path / RUN_INFO).read_text())
    assert info["mode"] == "sim" and info["topology"] == str(TRIANGLE.resolve())


def test_relative_agent_files_become_absolute(tmp_path):
    src = tmp_path / "scenario"
    src.mkdir()
    (src / "my_agents").mkdir()
    (src / "my_agents" / "still.py").write_text(
        "from swarmrt.agents.leader import LeaderAgent\n\n\nclass Still(LeaderAgent):\n    pass\n")
    agent_line = 'role = "leader"\nagent = "my_agents/still.py:Still"\n'
    text = TRIANGLE.read_text().replace('role = "leader"\n', agent_line, 1)
    (src / "t.toml").write_text(text)
    topo = load_topology(src / "t.toml", ["sim.duration=0.5"], agents=True)
    run_sim(topo, tmp_path / "run", topology_path=src / "t.toml", base_dir=src)
    copy = load_topology(tmp_path / "run" / TOPOLOGY_COPY, agents=True)  # resolves from anywhere
    assert copy.robot("R0").agent == f"{(src / 'my_agents' / 'still.py').resolve()}:Still"


def test_summarize_a_cut_record(tmp_path):
    topo = load_topology(TRIANGLE, ["sim.duration=3"])
    full = run_sim(topo, tmp_path, topology_path=TRIANGLE).summary
    # refuses to replace the run's own summary
    with pytest.raises(RunFolderError, match="exists"):
        summarize_run(tmp_path)
    # every tick recorded: the rebuilt metrics are the run's own, and it is complete
    again = summarize_run(tmp_path, force=True)
    assert again["complete"] is True and again["rebuilt"] is True
    for key in ("robots", "E_final", "E_max", "convergence_time_s", "recorded_ticks"):
        assert again[key] == full[key], key
    # what the record cannot give is kept from the run's summary, and said
    for key in ("faults", "wall_time_s", "real_time_factor"):
        assert again[key] == full[key], key
    assert "faults" in again["kept_from_run_summary"]
    # a killed run: 120 complete rows and half of the next one
    ts = tmp_path / "timeseries.csv"
    lines = ts.read_text().split("\n")
    ts.write_text("\n".join(lines[:121]) + "\n" + lines[121][: len(lines[121]) // 2])
    (tmp_path / SUMMARY).unlink()
    r = _cli("summarize", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "rebuilt from 120 recorded ticks (t = 0 … 1.19 s of 3 s), complete: false" in r.stdout
    s = json.loads((tmp_path / SUMMARY).read_text())
    assert s["complete"] is False and s["recorded_ticks"] == 120 and s["recorded_until_s"] == 1.19
    assert s["mode"] == "sim" and s["topology"] == str(TRIANGLE.resolve())
    # and again without --force: a one-line refusal, exit 1
    r = _cli("summarize", str(tmp_path))
    assert r.returncode == 1 and "--force" in r.stderr and r.stderr.count("\n") == 1


def test_summarize_says_why_it_cannot(tmp_path):
    with pytest.raises(RunFolderError, match="no such run folder"):
        summarize_run(tmp_path / "nothing")
    with pytest.raises(RunFolderError, match=r"topology\.toml is missing"):
        summarize_run(tmp_path)
    topo = load_topology(TRIANGLE, ["sim.duration=1"])
    run_sim(topo, tmp_path)
    (tmp_path / "timeseries.csv").write_text("")  # killed before the header was written
    with pytest.raises(RunFolderError, match="nothing was recorded"):
        summarize_run(tmp_path, force=True)



def test_summarize_a_record_of_no_tick(tmp_path):
    run_sim(load_topology(TRIANGLE, ["sim.duration=1"]), tmp_path)
    ts = tmp_path / "timeseries.csv"
    ts.write_text(ts.read_text().split("\n")[0] + "\n")  # killed right after the header
    s = summarize_run(tmp_path, force=True)
    assert s["recorded_ticks"] == 0 and s["recorded_until_s"] is None and s["complete"] is False
    assert s["E_final"] is None and s["robots"]["R1"]["rmse_position"] is None


def test_a_rebuilt_run_with_robots_missing_is_incomplete(tmp_path):
    """Issue 14: a record in which R2 and R3 stopped answering at tick 100 (the router killed,
    the plant ran on with nobody) was rebuilt as "complete": true."""
    topo = load_topology(TRIANGLE, ["sim.duration=3"])
    run_sim(topo, tmp_path, topology_path=TRIANGLE)
    ts = tmp_path / "timeseries.csv"
    header, *rows = ts.read_text().splitlines()
    cols = header.split(",")
    blank = [cols.index(f"{rid}.{c}") for rid in ("R2", "R3") for c in ("v", "omega")]
    out = []
    for k, row in enumerate(rows):
        cells = row.split(",")
        if k >= 100:
            for i in blank:
                cells[i] = "nan"
        out.append(",".join(cells))
    ts.write_text("\n".join([header, *out]) + "\n")
    (tmp_path / SUMMARY).unlink()
    r = _cli("summarize", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert "complete: false; R2 missing from 201 ticks" in r.stdout, r.stdout
    s = json.loads((tmp_path / SUMMARY).read_text())
    assert s["complete"] is False and s["recorded_ticks"] == topo.ticks + 1
    assert s["missing_robot_ticks"] == {"R2": 201, "R3": 201}


def test_summarize_force_keeps_the_runs_error_incomplete(tmp_path):
    topo = load_topology(TRIANGLE, ["sim.duration=1"])
    run_sim(topo, tmp_path, topology_path=TRIANGLE)
    s = json.loads((tmp_path / SUMMARY).read_text())
    s["complete"], s["error"] = False, "the run's router (pid 1) killed by signal SIGKILL"
    (tmp_path / SUMMARY).write_text(json.dumps(s))
    again = summarize_run(tmp_path, force=True)
    assert again["complete"] is False and again["error"].startswith("the run's router")

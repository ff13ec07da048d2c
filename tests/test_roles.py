"""Every role is a command: a swarm composed by hand from `swarmrt router`, `swarmrt plant`,
`swarmrt supervisor` and `swarmrt agent --robot ID`, started separately and in any order.

* the hand-composed swarm (one robot started before the router exists, one long after the
  plant began waiting) gives the same timeseries.csv as `swarmrt up`, byte for byte (lockstep);
* a robot that is never started makes the plant fail after `--start-timeout`, naming it.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarmrt.run import summarize_run
from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.runtime.zconfig import free_port
from swarmrt.topology import load_topology
from tests.proctools import kill_all, run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
DURATION = 4.0

pytestmark = pytest.mark.processes


class Roles:
    """Start `swarmrt <role> …` commands, each in its own session; end them all at teardown."""

    def __init__(self, tmp: Path):
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *args: str) -> subprocess.Popen:
        log = (self.tmp / f"{name}.log").open("wb")
        env = dict(os.environ, RUST_LOG="error")
        env.pop("SWARMRT_PARENT_PID", None)
        p = subprocess.Popen([sys.executable, "-m", "swarmrt.cli", *args], stdin=subprocess.DEVNULL,
                             stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text(errors="replace")

    def wait_for(self, name: str, text: str, timeout: float = 20.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in self.log(name):
                return
            if self.procs[name].poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"{name}: no {text!r} in its log:\n{self.log(name)}")

    def close(self) -> list[int]:
        """SIGTERM everything still running, then SIGKILL; the pids still alive (should be [])."""
        pids = [p.pid for p in self.procs.values()]
        for p in self.procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs.values():
            try:
                p.wait(timeout=3)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=3)
        return wait_gone(pids, 3.0)


@pytest.fixture
def roles(tmp_path):
    r = Roles(tmp_path)
    try:
        yield r
    finally:
        survivors = r.close()
        assert survivors == [], f"processes survived: {survivors}"


def _common(run_id: str, endpoint: str) -> list[str]:
    return [str(TRIANGLE), "--run-id", run_id, "--connect", endpoint,
            "--set", f"sim.duration={DURATION}"]


def test_hand_composed_swarm_equals_up(tmp_path, roles):
    run_id = f"t-roles-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "hand"
    common = _common(run_id, endpoint)
    # a robot first: its client retries the router's endpoint (--connect-timeout, default 10 s)
    roles.start("R0", "agent", *common, "--robot", "R0")
    time.sleep(0.5)
    roles.start("router", "router", "--listen", endpoint)
    roles.wait_for("router", "router ready")
    roles.start("plant", "plant", *common, "--run-dir", str(out), "--start-timeout", "60")
    for rid in ("R1", "R2"):
        roles.start(rid, "agent", *common, "--robot", rid)
    time.sleep(2.0)  # the plant is waiting for R3 by now
    assert not (out / "timeseries.csv").exists(), "the plant started without R3"
    roles.start("R3", "agent", *common, "--robot", "R3")
    time.sleep(2.0)  # ... and for the supervisor, which would miss the clock and run_end
    assert not (out / "timeseries.csv").exists(), "the plant started without the supervisor"
    roles.start("supervisor", "supervisor", *common, "--run-dir", str(out))
    for name in ("plant", "supervisor", "R0", "R1", "R2", "R3"):
        rc = roles.procs[name].wait(timeout=90)
        assert rc == 0, f"{name} exited with {rc}:\n{roles.log(name)}"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["real_time_factor"] > 0
    # the folder says what ran (the supervisor writes what `up` would): summarize rebuilds it
    info = json.loads((out / "run.json").read_text())
    assert info["run_id"] == run_id and info["clock"] == "lockstep"
    rebuilt = summarize_run(out, force=True)
    assert rebuilt["complete"] is True and rebuilt["recorded_ticks"] == summary["recorded_ticks"]

    ov = f"sim.duration={DURATION}"
    topo = load_topology(TRIANGLE, [ov])
    res = run_up(topo, TRIANGLE, tmp_path / "up", UpOptions(overrides=(ov,)))
    assert res.error is None, res.error
    hand, up = out / "timeseries.csv", tmp_path / "up" / "timeseries.csv"
    assert hand.read_bytes() == up.read_bytes()
    assert not run_processes(run_id) and not run_processes(res.run_id)


def test_missing_supervisor_fails_naming_it(tmp_path, roles):
    run_id = f"t-nosup-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = _common(run_id, endpoint)
    roles.start("router", "router", "--listen", endpoint)
    roles.wait_for("router", "router ready")
    for rid in ("R0", "R1", "R2", "R3"):
        roles.start(rid, "agent", *common, "--robot", rid)
    plant = roles.start("plant", "plant", *common, "--run-dir", str(tmp_path / "run"),
                        "--start-timeout", "2")
    rc = plant.wait(timeout=30)
    log = roles.log("plant")
    assert rc == 3, log
    assert "no supervisor after 2 s" in log and "swarmrt supervisor" in log, log
    assert not (tmp_path / "run" / "timeseries.csv").exists()


def test_missing_robot_fails_naming_it(tmp_path, roles):
    run_id = f"t-missing-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "run"
    common = _common(run_id, endpoint)
    roles.start("router", "router", "--listen", endpoint)
    roles.wait_for("router", "router ready")
    roles.start("supervisor", "supervisor", *common, "--run-dir", str(out))
    for rid in ("R0", "R1", "R2"):  # R3 is never started
        roles.start(rid, "agent", *common, "--robot", rid)
    t0 = time.monotonic()
    plant = roles.start("plant", "plant", *common, "--run-dir", str(out), "--start-timeout", "2")
    rc = plant.wait(timeout=30)
    waited = time.monotonic() - t0
    log = roles.log("plant")
    assert rc == 3, log
    assert "no robot process for R3 after 2 s" in log and "R0" not in log.split("after")[0], log
    assert f"--run-id {run_id}" in log  # the message says how to start it
    assert 2.0 <= waited < 15.0
    assert not (out / "timeseries.csv").exists()
    # the plant's run_end makes the supervisor stop the robots: the swarm winds down by itself
    for name in ("supervisor", "R0", "R1", "R2"):
        rc = roles.procs[name].wait(timeout=15)
        assert rc == 0, f"{name} exited with {rc}:\n{roles.log(name)}"
    kill_all([p.pid for p in run_processes(run_id)])


def test_roles_on_different_clocks_are_an_error_and_the_summary_names_the_plants(tmp_path, roles):
    """Plant and robots in real time, the supervisor in lockstep (a typo on one host): the run
    ends with an error naming the mismatch, and the summary says what the record is (real time)."""
    run_id = f"t-clocks-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "mixed"
    common = [str(TRIANGLE), "--run-id", run_id, "--connect", endpoint,
              "--set", "sim.duration=2"]
    roles.start("router", "router", "--listen", endpoint)
    roles.wait_for("router", "router ready")
    for rid in ("R0", "R1", "R2", "R3"):
        roles.start(rid, "agent", *common, "--robot", rid, "--clock", "realtime")
    roles.start("supervisor", "supervisor", *common, "--run-dir", str(out))
    roles.start("plant", "plant", *common, "--run-dir", str(out), "--clock", "realtime",
                "--start-timeout", "60")
    for name in ("plant", "supervisor"):
        roles.procs[name].wait(timeout=90)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["clock"] == "realtime"
    assert "disagree on --clock" in summary["error"] and "plant realtime" in summary["error"]

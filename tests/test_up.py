"""`swarmrt up`: real processes over Zenoh on loopback, compared with the in-process simulator."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmrt import keys
from swarmrt.metrics import load_timeseries
from swarmrt.runtime.robot import RobotProcess
from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.runtime.zconfig import ZenohOptions
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import descendants, kill_all, run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
LARGE = ROOT / "topologies" / "large.toml"

pytestmark = pytest.mark.processes


def _up(path: Path, tmp: Path, overrides: list[str], **kw):
    topo = load_topology(path, overrides)
    opts = UpOptions(overrides=tuple(overrides), **kw)
    return topo, run_up(topo, path, tmp, opts)


def _assert_same_trajectories(a: Path, b: Path) -> float:
    ta, tb = load_timeseries(a / "timeseries.csv"), load_timeseries(b / "timeseries.csv")
    assert list(ta) == list(tb)
    assert len(ta["t"]) == len(tb["t"])
    worst = 0.0
    for col in ta:
        worst = max(worst, float(np.max(np.abs(ta[col] - tb[col]))))
    return worst


@pytest.mark.parametrize("path,duration", [(TRIANGLE, 20.0), (LARGE, 5.0)],
                         ids=["triangle", "large"])
def test_lockstep_up_equals_sim(tmp_path, path, duration):
    if not path.exists():
        pytest.fail(f"{path} is missing")
    ov = [f"sim.duration={duration}"]
    topo, res = _up(path, tmp_path / "up", ov)
    assert res.error is None, res.error
    run_sim(topo, tmp_path / "sim")
    worst = _assert_same_trajectories(tmp_path / "up", tmp_path / "sim")
    assert worst <= 1e-9
    # bit-identical, in fact: the same floats cross the bus unchanged
    assert ((tmp_path / "up" / "timeseries.csv").read_bytes()
            == (tmp_path / "sim" / "timeseries.csv").read_bytes())
    s = res.summary
    assert s["mode"] == "up" and s["clock"] == "lockstep" and s["complete"] is True
    assert s["ticks"] == topo.ticks and s["recorded_ticks"] == topo.ticks + 1
    assert set(s["pids"]) == set(topo.robot_ids) and all(s["pids"].values())
    assert not run_processes(res.run_id)


def test_follower_cannot_hear_the_leader_unless_pinned(tmp_path):
    topo = load_topology(TRIANGLE)
    z = ZenohOptions(connect=("tcp/127.0.0.1:9",))
    leader_keys = {keys.pose("x", "R0"), keys.estimate("x", "R0"), keys.cmd("x", "R0")}
    for rid in ("R2", "R3"):  # not pinned: a_i0 = 0
        subs = set(RobotProcess(topo, rid, "x", z).subscriptions())
        assert not subs & leader_keys, (rid, subs & leader_keys)
        assert all("/R0/" not in k and not k.endswith("/R0") for k in subs)
    assert keys.estimate("x", "R0") in RobotProcess(topo, "R1", "x", z).subscriptions()
    # and on the wire: R2 received exactly its poses and R1's estimates, nothing else
    ov = ["sim.duration=3"]
    topo3, res = _up(TRIANGLE, tmp_path, ov)
    assert res.error is None, res.error
    ticks = topo3.ticks + 1
    r2 = res.summary["processes"]["R2"]
    assert r2["received"] == ticks + (ticks + 1)  # poses k = 0..K, R1's estimates k = −1..K
    assert list(r2["links"]) == ["R1->R2"]


def test_realtime_reports_deadlines_and_jitter(tmp_path):
    topo, res = _up(TRIANGLE, tmp_path, ["sim.duration=3"], clock="realtime")
    assert res.error is None, res.error
    rt = res.summary["realtime"]
    assert res.summary["clock"] == "realtime"
    assert rt["deadline_miss_rate"] is not None and 0.0 <= rt["deadline_miss_rate"] <= 1.0
    assert (rt["tick_jitter_ms"]["p50"] is not None
            and rt["tick_jitter_ms"]["p99"] >= rt["tick_jitter_ms"]["p50"])
    # the record covers the run, tick by tick
    assert res.summary["recorded_ticks"] == topo.ticks + 1
    # ticks on wall time: it cannot be faster than real time (how much slower depends on how
    # long a loaded host takes to answer tick 0, which the wall time includes: no upper bound)
    assert res.summary["wall_time_s"] > 0.8 * topo.sim.duration


def _start_cli_up(tmp: Path, run_id: str, duration: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(tmp),
         "--run-id", run_id, "--duration", str(duration), "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )


def _wait_for_processes(run_id: str, n: int, up: subprocess.Popen, timeout: float = 30.0) -> list:
    """The children of ``swarmrt up`` for ``run_id`` (the ``up`` process itself excluded)."""
    deadline = time.monotonic() + timeout
    procs = []
    while time.monotonic() < deadline:
        procs = [p for p in run_processes(run_id) if p.pid != up.pid]
        if len(procs) >= n:
            return procs
        time.sleep(0.1)
    return procs


def _roles(procs) -> list[str]:
    out = []
    for p in procs:
        cmd = p.cmdline()
        mod = cmd[cmd.index("-m") + 1] if "-m" in cmd else ""
        out.append(mod.rsplit(".", 1)[-1]
                   + (":" + cmd[cmd.index("--robot") + 1] if "--robot" in cmd else ""))
    return sorted(out)


def test_process_table_and_sigint(tmp_path):
    run_id = f"t-sigint-{os.getpid()}"
    up = _start_cli_up(tmp_path, run_id, 600.0)
    try:
        procs = _wait_for_processes(run_id, 6, up)
        assert _roles(procs) == ["plant", "robot:R0", "robot:R1", "robot:R2", "robot:R3",
                                 "supervisor"]
        # let it tick a little, then Ctrl-C
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (tmp_path / "timeseries.csv").exists():
            time.sleep(0.1)
        time.sleep(1.0)
        pids = [p.pid for p in procs]
        t0 = time.monotonic()
        up.send_signal(signal.SIGINT)
        up.wait(timeout=10)
        assert wait_gone(pids, 3.0) == []
        assert time.monotonic() - t0 < 3.5
        summary = json.loads((tmp_path / "summary.json").read_text())
        assert summary["complete"] is False and summary["recorded_ticks"] > 0
        assert up.returncode == 1  # interrupted runs say so
    finally:
        kill_all([p.pid for p in run_processes(run_id)])
        if up.poll() is None:
            up.kill()
    assert not run_processes(run_id)


def test_sigkill_of_up_leaves_no_orphans(tmp_path):
    run_id = f"t-sigkill-{os.getpid()}"
    up = _start_cli_up(tmp_path, run_id, 600.0)
    try:
        procs = _wait_for_processes(run_id, 6, up)
        assert len(procs) == 6
        pids = [p.pid for p in procs]
        up.send_signal(signal.SIGKILL)
        up.wait(timeout=5)
        assert wait_gone(pids, 10.0) == []  # parent-death signal + watchdog; slow on a loaded box
    finally:
        kill_all([p.pid for p in run_processes(run_id)])
    assert not run_processes(run_id)


def test_a_fault_free_robot_process_does_not_load_numpy():
    """numpy is ~11 MB of a robot's RSS (issue 7: ≤ 60 MB); only seeded link faults need it."""
    code = (
        "import sys\n"
        "from swarmrt.runtime.robot import RobotProcess\n"
        "from swarmrt.runtime.zconfig import ZenohOptions\n"
        "from swarmrt.topology import load_topology\n"
        f"t = load_topology({str(TRIANGLE)!r})\n"
        "r = RobotProcess(t, 'R1', 'x', ZenohOptions())\n"
        "r.node.filter.table('R0', 'R1')\n"
        "print('numpy' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_peer_mode_equals_sim(tmp_path):
    """--zmode peer: robots, plant and supervisor exchange samples directly — same run."""
    ov = ["sim.duration=5"]
    topo, res = _up(TRIANGLE, tmp_path / "up", ov, peers=True, run_id=f"t-peer-{os.getpid()}")
    assert res.error is None, res.error
    assert res.summary["complete"] is True
    run_sim(topo, tmp_path / "sim")
    assert ((tmp_path / "up" / "timeseries.csv").read_bytes()
            == (tmp_path / "sim" / "timeseries.csv").read_bytes())
    assert not run_processes(res.run_id)


def test_an_agent_that_raises_ends_its_robot_and_the_run(tmp_path):
    """The agent steps on a Zenoh thread (run to completion): an exception there must not be
    swallowed by zenoh-python — the robot prints the traceback, exits 1, and up reports it."""
    src = tmp_path / "scenario"
    src.mkdir()
    (src / "broken.py").write_text(
        "from swarmrt.agents.follower import FollowerAgent\n\n\n"
        "class Broken(FollowerAgent):\n"
        "    def step(self, obs):\n"
        "        if obs.k == 50:\n"
        "            raise RuntimeError('broken agent at tick 50')\n"
        "        return super().step(obs)\n")
    text = TRIANGLE.read_text()
    i = text.index('id = "R2"')
    (src / "t.toml").write_text(text[:i] + 'agent = "broken.py:Broken"\n' + text[i:])
    run_id = f"t-raise-{os.getpid()}"
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(src / "t.toml"),
         "--out", str(tmp_path / "run"), "--run-id", run_id, "--duration", "30", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _, err = up.communicate(timeout=120)
        assert up.returncode == 1, err
        assert "robot R2" in err and "exit" in err, err
        log = (tmp_path / "run" / "logs" / "R2.log").read_text()
        assert "RuntimeError: broken agent at tick 50" in log and "error in a Zenoh callback" in log
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
        kill_all([p.pid for p in run_processes(run_id)])
    assert not run_processes(run_id)


def test_two_runs_at_once_do_not_mix(tmp_path):
    a = _start_cli_up(tmp_path / "a", f"t-a-{os.getpid()}", 4.0)
    b = _start_cli_up(tmp_path / "b", f"t-b-{os.getpid()}", 4.0)
    try:
        for p in (a, b):
            p.communicate(timeout=120)
            assert p.returncode == 0
    finally:
        for p in (a, b):
            if p.poll() is None:
                p.kill()
    topo = load_topology(TRIANGLE, ["sim.duration=4.0"])
    run_sim(topo, tmp_path / "sim")
    for name in ("a", "b"):
        assert ((tmp_path / name / "timeseries.csv").read_bytes()
                == (tmp_path / "sim" / "timeseries.csv").read_bytes())
        s = json.loads((tmp_path / name / "summary.json").read_text())
        ticks = topo.ticks + 1
        # every process heard exactly its own run's messages
        assert s["processes"]["plant"]["received"] == 4 * ticks
        assert s["processes"]["plant"]["dropped_stale"] == 0
        assert s["processes"]["R3"]["received"] == ticks + ticks + 1


@pytest.mark.parametrize("after_s", [0.3, 1.5])
def test_ctrl_c_during_start_up_ends_at_once_without_a_traceback(tmp_path, after_s):
    run_id = f"t-startint-{os.getpid()}-{int(after_s * 10)}"
    up = _start_cli_up(tmp_path, run_id, 600.0)
    try:
        time.sleep(after_s)
        seen = [p.pid for p in descendants(up.pid)]
        started = (tmp_path / "timeseries.csv").exists()
        up.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        _, err = up.communicate(timeout=30)
        took = time.monotonic() - t0
        assert up.returncode not in (0, None)
        assert took < 5.0, f"took {took:.1f} s to stop"
        # A loaded host can take seconds to start Python. A signal before the interpreter has
        # its handler kills the process silently; one before swarmrt's first line is the
        # interpreter's KeyboardInterrupt (no frame of swarmrt in it). From swarmrt's first line
        # on, Ctrl-C is one line and no traceback.
        early = up.returncode == -signal.SIGINT or (
            err.rstrip().endswith("KeyboardInterrupt") and "/swarmrt/" not in err)
        if not early:
            assert "Traceback" not in err, err
            if not started:
                assert "interrupted" in err, (up.returncode, err)
        assert wait_gone(seen, 5.0) == []
    finally:
        kill_all([p.pid for p in run_processes(run_id)])
        if up.poll() is None:
            up.kill()
    assert not run_processes(run_id)

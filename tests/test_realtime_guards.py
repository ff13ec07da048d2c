"""Stalls, watchdogs and elapsed time across processes (issue 13).

* lockstep: ``stall robot=R2 ms=500`` gives the record of ``swarmrt sim`` with the same fault,
  byte for byte (the stall is the tick protocol's, :mod:`swarmrt.tick.robot`);
* real time: the stalled robot's process really sleeps, the plant's ``cmd_vel`` watchdog stops
  it meanwhile, and E stays bounded;
* real time: the plant SIGSTOPped for 1 s — every robot commands (0, 0) (its pose watchdog) and
  steps again when poses return; the plant's clock slips instead of replaying the lost second.

Real-time assertions are properties that survive a loaded host (counts, a bound on E, the
record complete), never a match with another real-time run; the figures measured are printed.
Every process is ended and checked gone.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest

from swarmrt.metrics import load_timeseries, total_error
from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import descendants, run_processes, wait_gone
from tests.test_stalls import TRIANGLE, _end, _find, _freeze, _start_up, _wait_rows

pytestmark = [pytest.mark.processes, pytest.mark.slow]

STALL = "stall robot=R2 ms=500 at=4"


def test_a_lockstep_stall_in_up_is_the_simulators(tmp_path):
    ov = ["sim.duration=8"]
    topo = load_topology(TRIANGLE, ov, faults=[STALL])
    run_sim(topo, tmp_path / "sim")
    rid = f"t-lstall-{os.getpid()}"
    res = run_up(topo, TRIANGLE, tmp_path / "up",
                 UpOptions(overrides=tuple(ov), faults=(STALL,), run_id=rid))
    assert res.error is None, res.error
    assert (tmp_path / "up" / "timeseries.csv").read_bytes() == \
        (tmp_path / "sim" / "timeseries.csv").read_bytes()
    procs = res.summary["processes"]
    assert procs["R2"]["stalls"] == 1 and procs["R2"]["stalled_ticks"] == 50
    assert procs["plant"]["watchdog_stops_by_robot"] == {"R2": 50 - topo.sim.cmd_timeout_ticks + 1}
    assert wait_gone([p.pid for p in run_processes(rid)], 5.0) == []


def test_a_realtime_stall_sleeps_and_the_watchdog_stops_the_robot(tmp_path):
    ov = ["sim.duration=8"]
    topo = load_topology(TRIANGLE, ov, faults=[STALL])
    ref = run_sim(load_topology(TRIANGLE, ov), tmp_path / "sim").summary
    rid = f"t-rtstall-{os.getpid()}"
    res = run_up(topo, TRIANGLE, tmp_path / "up",
                 UpOptions(clock="realtime", overrides=tuple(ov), faults=(STALL,), run_id=rid))
    assert res.error is None, res.error
    s = res.summary
    plant, r2 = s["processes"]["plant"], s["processes"]["R2"]
    ts = load_timeseries(tmp_path / "up" / "timeseries.csv")
    t = ts["t"]
    stopped = int(np.count_nonzero((t >= 4.0) & (t < 5.0) & (ts["R2.v"] == 0.0)))
    print(f"real-time stall of R2, 500 ms: watchdog stops {plant['watchdog_stops_by_robot']}, "
          f"R2 stopped on {stopped} rows of t = 4…5 s, clock slips {plant['clock_slips']} "
          f"({plant['slipped_s']:.2f} s), deadline misses {plant['deadline_misses']}; E_max "
          f"{s['E_max']:.2f} (lockstep {ref['E_max']:.2f}), E_final {s['E_final']:.3f}")
    assert s["recorded_ticks"] == topo.ticks + 1
    assert r2["stalls"] == 1
    # 500 ms of sleep: the plant ticks on (or slips, when it is itself starved) — R2 is stopped
    # on the ticks recorded while its command is too old, at least one of them
    assert plant["watchdog_stops_by_robot"].get("R2", 0) >= 1 and stopped >= 1
    assert plant["watchdog_stops"] == sum(plant["watchdog_stops_by_robot"].values())
    # bounded, not matched: timing noise alone gave 2.6× the lockstep E_max in a 60 s real-time
    # run at load ≈ 24; a diverging run is 1e3–1e7 × (tests/test_netns.py, REALTIME_E_FACTOR)
    assert np.isfinite(s["E_max"]) and s["E_max"] <= 5.0 * ref["E_max"]
    assert wait_gone([p.pid for p in run_processes(rid)], 5.0) == []


def test_a_stopped_plant_zeroes_every_robot_and_its_clock_slips(tmp_path):
    out = tmp_path / "up"
    up = _start_up(out, f"t-rtsigstop-{os.getpid()}",
                   ["--clock", "realtime", "--duration", "10"])
    pids: list[int] = []
    try:
        plant = _find(up, "plant")
        _wait_rows(out / "timeseries.csv", 1, up)
        pids = [p.pid for p in descendants(up.pid)]
        _wait_rows(out / "timeseries.csv", 500, up)
        t0 = time.monotonic()
        _freeze(plant, 1.0)
        froze = time.monotonic() - t0
        _, err = up.communicate(timeout=120)
        assert up.returncode == 0, err
    finally:
        _end(up, pids)
    assert wait_gone(pids, 5.0) == []
    s = json.loads((out / "summary.json").read_text())
    procs = s["processes"]
    delays = {r: procs[r]["pose_timeout_after_ms"] for r in ("R0", "R1", "R2", "R3")}
    topo = load_topology(TRIANGLE, ["sim.duration=10"])
    ts = load_timeseries(out / "timeseries.csv")
    e = total_error(ts, topo)
    print(f"plant stopped {froze:.2f} s: pose-timeout delays [ms] {delays}; clock slips "
          f"{procs['plant']['clock_slips']} ({procs['plant']['slipped_s']:.2f} s); E_max "
          f"{float(np.nanmax(e)):.2f}, E_final {float(e[-1]):.3f}")
    assert s["recorded_ticks"] == topo.ticks + 1
    for r in ("R0", "R1", "R2", "R3"):
        assert procs[r]["pose_timeouts"] >= 1 and procs[r]["pose_resyncs"] >= 1, (r, procs[r])
        # the (0, 0) follows the last pose by the timeout (50 ms) plus this robot's wake-up
        assert all(d >= 50.0 for d in delays[r]), delays
    assert procs["plant"]["clock_slips"] >= 1 and procs["plant"]["slipped_s"] >= 0.9 * froze

"""Elapsed time in the observation, the plant's cmd_vel watchdog, the robots' pose watchdog and
``stall`` faults (issue 13) — without processes: the agent, the tick protocol on a MemoryBus,
and ``swarmrt sim``. Every check is an exact value, a count or a bound that a wrong rule breaks.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmrt.agent import Observation, make_agent
from swarmrt.bus import MemoryBus
from swarmrt.faults import FaultError, parse_fault_string, stall_windows, validate_fault
from swarmrt.metrics import after_settling, load_timeseries, total_error
from swarmrt.node import RobotNode
from swarmrt.sim import run_sim
from swarmrt.tick.robot import POSE_TIMEOUT, RobotTicker
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
LEAD = (20.0, 30.0, 1.0, 3.0, 0.4)
PEER = (19.0, 31.0, 0.9, 2.8, 0.3)


def _follower(topo, rid="R2"):
    agent = make_agent(topo.robot(rid), topo)
    agent.initial_message(topo.robot(rid).pose)
    return agent


@pytest.mark.parametrize("gap", [1, 2, 7, 50])
def test_a_gap_integrates_the_estimate_over_the_ticks_that_passed(gap):
    """Stepping at k = 0 and then at k = gap (steps = gap) leaves the estimate where stepping at
    every tick with the same inputs does: gap + 1 Euler steps of Ts."""
    topo = load_topology(TRIANGLE)
    pose = topo.robot("R2").pose
    inputs = {"R0": LEAD, "R1": PEER}
    every = _follower(topo)
    for k in range(gap + 1):
        z_every = every.step(Observation(k, k * 0.01, pose, inputs)).publish
    jump = _follower(topo)
    jump.step(Observation(0, 0.0, pose, inputs))
    z_jump = jump.step(Observation(gap, gap * 0.01, pose, inputs, steps=gap)).publish
    assert np.allclose(z_jump, z_every, rtol=0, atol=1e-12), (z_jump, z_every)
    # and a robot that is *not* told the time passed is wrong by the missing ticks
    stale = _follower(topo)
    stale.step(Observation(0, 0.0, pose, inputs))
    z_stale = stale.step(Observation(gap, gap * 0.01, pose, inputs)).publish
    assert gap == 1 or not np.allclose(z_stale, z_every, atol=1e-6)


def test_the_pd_differences_divide_by_the_elapsed_time():
    """The same two observations, 1, 2 or 4 ticks apart (a centralized estimate: nothing is
    integrated, only the interval of Ω̇ and u̇_y differs): v is affine in 1/steps, as
    v = … − (… − Ω̇ x_e + u̇_y)/Ω with Ω̇, u̇_y = Δ/(steps·Ts) says."""
    topo = load_topology(TRIANGLE, ["estimator.kind=centralized"])
    pose1, pose2 = (10.0, 30.0, 0.5), (10.2, 30.1, 0.55)
    lead2 = (20.1, 30.2, 1.05, 3.1, 0.5)
    v = {}
    for steps in (1, 2, 4):
        a = _follower(topo)
        a.step(Observation(0, 0.0, pose1, {"R0": LEAD}))
        v[steps] = a.step(Observation(steps, steps * 0.01, pose2, {"R0": lead2},
                                      steps=steps)).cmd[0]
    assert v[1] != v[4]
    assert v[2] - v[4] == pytest.approx((v[1] - v[4]) * (1 / 2 - 1 / 4) / (1 - 1 / 4), rel=1e-9)


def test_the_node_tells_the_agent_the_ticks_since_its_last_step_and_the_stamps():
    topo = load_topology(TRIANGLE)
    seen = []

    class Spy:
        def initial_message(self, pose):
            return (0.0,) * 5

        def step(self, obs):
            seen.append((obs.k, obs.steps, dict(obs.stamps)))
            from swarmrt.agent import Output
            return Output(cmd=(0.0, 0.0), publish=(0.0,) * 5)

    node = RobotNode(Spy(), "R2", ["R1"])
    node.receive("R1", -1, PEER)
    node.step(0, 0.0, (0.0, 0.0, 0.0))
    node.receive("R1", 0, PEER)
    node.step(1, 0.01, (0.0, 0.0, 0.0))
    node.step(5, 0.05, (0.0, 0.0, 0.0))
    assert seen == [(0, 1, {"R1": -1}), (1, 1, {"R1": 0}), (5, 4, {"R1": 0})]
    del topo


# -- faults ---------------------------------------------------------------------------------------

def test_stall_fault_syntax_and_validation():
    f = validate_fault(parse_fault_string("stall robot=R2 ms=300 at=20 every=5"), "--fault")
    assert (f.robot, f.ms, f.at, f.every) == ("R2", 300.0, 20.0, 5.0)
    p = validate_fault(parse_fault_string("stall plant ms=300 at=20"), "--fault")
    assert p.robot == "plant"
    for bad, why in [("stall robot=R2 ms=300 at=20 every=0.2", "every"),
                     ("stall robot=R2 ms=300 at=20 jitter_ms=300", "jitter_ms"),
                     ("stall robot=R2 at=20", "ms"),
                     ("stall robot=R2 ms=-5 at=20", "ms")]:
        with pytest.raises(FaultError, match=why):
            validate_fault(parse_fault_string(bad), "--fault")
    with pytest.raises(ValueError, match="unknown robot"):
        load_topology(TRIANGLE, faults=["stall robot=R9 ms=300 at=20"])


def test_stall_windows_are_seeded_and_within_their_bounds():
    faults = ["stall robot=R2 ms=300 at=10 every=10 jitter_ms=100"]
    a = stall_windows(load_topology(TRIANGLE, faults=faults), "R2")
    b = stall_windows(load_topology(TRIANGLE, faults=faults), "R2")
    c = stall_windows(load_topology(TRIANGLE, ["sim.seed=7"], faults=faults), "R2")
    assert a == b and a != c
    assert [w[0] for w in a] == [1000, 2000, 3000, 4000, 5000, 6000]
    assert all(20 <= n <= 40 and abs(n - round(s / 0.01)) <= 1 for _, n, s in a)
    assert len({n for _, n, _ in a}) > 1  # the lengths vary
    assert stall_windows(load_topology(TRIANGLE, faults=faults), "R1") == []


# -- the watchdogs ------------------------------------------------------------------------------

def test_a_stalled_robot_is_held_then_stopped_by_the_cmd_vel_watchdog(tmp_path):
    """stall robot=R2 ms=500 at=20 in sim: R2's recorded command is its last one for the first
    cmd_timeout_ticks − 1 held ticks, then (0, 0) until it steps again; the other robots never
    stop; and the formation is held: E is back below 1 within 5 s of the stall's end."""
    topo = load_topology(TRIANGLE, ["sim.duration=30"], faults=["stall robot=R2 ms=500 at=20"])
    run_sim(topo, tmp_path)
    ts = load_timeseries(tmp_path / "timeseries.csv")
    k0, n = 2000, 50
    v, w = ts["R2.v"], ts["R2.omega"]
    timeout = topo.sim.cmd_timeout_ticks
    held, stop = slice(k0, k0 + timeout - 1), slice(k0 + timeout - 1, k0 + n)
    assert np.all(v[held] == v[k0 - 1]) and np.all(w[held] == w[k0 - 1])
    assert np.all(v[stop] == 0.0) and np.all(w[stop] == 0.0)
    assert v[k0 + n] != 0.0
    for rid in ("R1", "R3"):
        assert np.count_nonzero(ts[f"{rid}.v"][1:] == 0.0) == 0
    e = total_error(ts, topo)
    t = ts["t"]
    after = (t >= 20.5) & (t <= 25.5) & (e < 1.0)
    assert after.any(), float(np.nanmin(e[(t >= 20.5) & (t <= 25.5)]))
    assert after_settling(t, e)["late_max"] < 5.0


def test_a_shorter_stall_than_the_watchdog_is_only_held(tmp_path):
    topo = load_topology(TRIANGLE, ["sim.duration=21", "sim.cmd_timeout_ticks=20"],
                         faults=["stall robot=R2 ms=100 at=20"])
    run_sim(topo, tmp_path)
    v = load_timeseries(tmp_path / "timeseries.csv")["R2.v"]
    assert np.all(v[2000:2010] == v[1999]) and v[2010] != v[1999]


def test_a_plant_stall_does_not_change_a_lockstep_record(tmp_path):
    topo = load_topology(TRIANGLE, ["sim.duration=3"])
    run_sim(topo, tmp_path / "a")
    run_sim(load_topology(TRIANGLE, ["sim.duration=3"], faults=["stall plant ms=300 at=1"]),
            tmp_path / "b")
    assert (tmp_path / "a" / "timeseries.csv").read_bytes() == \
        (tmp_path / "b" / "timeseries.csv").read_bytes()


def test_a_robot_that_hears_no_pose_commands_zero_once_and_resyncs():
    topo = load_topology(TRIANGLE)
    bus = MemoryBus()
    sent = []
    bus.subscribe(("cmd", "R0"), lambda topic, m: sent.append(m))
    node = RobotNode(make_agent(topo.robot("R0"), topo), "R0", [])
    r = RobotTicker(node, bus, "realtime")
    r.subscribe()
    bus.publish(("pose", "R0"), {"kind": "pose", "id": "R0", "k": 0, "t": 0.0,
                                 "pose": (20.0, 30.0, 1.0)})
    bus.run()
    assert len(sent) == 1 and sent[0]["u"] != (0.0, 0.0)
    t_pose = r._pose_wall
    assert not r.pose_watchdog(0.05, topo.ticks, now=t_pose + 0.04)  # not yet
    assert r.pose_watchdog(0.05, topo.ticks, now=t_pose + 0.06)
    bus.run()
    assert sent[-1]["u"] == (0.0, 0.0) and sent[-1]["diag"] == {POSE_TIMEOUT: 1.0}
    assert sent[-1]["k"] == 0
    assert not r.pose_watchdog(0.05, topo.ticks, now=t_pose + 1.0)  # once, until poses return
    assert r.counters["pose_timeouts"] == 1 and r.counters["pose_timeout_after_ms"] == [60.0]
    bus.publish(("pose", "R0"), {"kind": "pose", "id": "R0", "k": 9, "t": 0.09,
                                 "pose": (20.0, 30.0, 1.0)})
    bus.run()
    assert r.counters["pose_resyncs"] == 1 and sent[-1]["k"] == 9
    lock = RobotTicker(RobotNode(make_agent(topo.robot("R0"), topo), "R0", []), MemoryBus())
    assert not lock.pose_watchdog(0.05, topo.ticks, now=1e9)  # lockstep waits, never zeroes


def test_the_watchdog_keys_are_validated():
    for bad in ("sim.cmd_timeout_ticks=0", "sim.pose_timeout_ticks=-1",
                "sim.cmd_timeout_ticks=2.5"):
        with pytest.raises(Exception, match="timeout_ticks"):
            load_topology(TRIANGLE, [bad])

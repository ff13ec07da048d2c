"""What keeps a real-time run going over links that lose messages (UDP): handler level here, the
measured effect across network namespaces in tests/test_netns.py (UDP, 30 % input loss).

* Zenoh's declared publishers filter on the writer side and the declaration they wait for can be
  lost on UDP: there every process publishes with undeclared puts (zconfig.declare_publisher);
* the real-time plant repeats tick 0's pose to a robot that has not answered it, and the robot
  answers a repeated pose of tick 0 with the command it already sent.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from swarmrt import keys
from swarmrt.agent import make_agent
from swarmrt.bus import MemoryBus
from swarmrt.node import RobotNode
from swarmrt.runtime.plant import FIRST_POSE_RESEND_S, PlantProcess
from swarmrt.runtime.zconfig import (
    UndeclaredPublisher,
    ZenohOptions,
    declare_publisher,
    open_session,
    unreliable_links,
)
from swarmrt.tick.robot import RobotTicker
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
NOWHERE = ZenohOptions(connect=("tcp/127.0.0.1:9",))  # never opened


@pytest.mark.parametrize(("opts", "lossy"), [
    (ZenohOptions(), False),
    (ZenohOptions(connect=("tcp/127.0.0.1:7447",)), False),
    (ZenohOptions(connect=("tls/127.0.0.1:7447", "quic/127.0.0.1:7447")), False),
    (ZenohOptions(connect=("udp/10.0.0.1:7447",)), True),
    (ZenohOptions(mode="router", listen=("tcp/127.0.0.1:7447", "udp/127.0.0.1:7447")), True),
])
def test_unreliable_links_from_the_endpoints(opts, lossy):
    assert unreliable_links(opts) is lossy


def test_unreliable_links_from_a_config_file(tmp_path):
    conf = tmp_path / "z.json5"
    conf.write_text('{ connect: { endpoints: ["udp/127.0.0.1:7447"] } }')
    assert unreliable_links(ZenohOptions(config_file=conf)) is True


def test_undeclared_publisher_delivers(tmp_path):
    opts = ZenohOptions(mode="peer", connect_timeout_s=0)
    session = open_session(opts)
    try:
        got, arrived = [], threading.Event()
        key = keys.estimate("lossy-test", "R1")

        def on_sample(sample):
            got.append(sample.payload.to_bytes())
            arrived.set()

        sub = session.declare_subscriber(key, on_sample)
        pub = UndeclaredPublisher(session, key)
        pub.put(b"hello")
        assert arrived.wait(5.0), "the undeclared put never arrived"
        assert got == [b"hello"]
        pub.undeclare()
        sub.undeclare()
        # on TCP the publisher is Zenoh's own
        declared = declare_publisher(session, key, opts)
        assert not isinstance(declared, UndeclaredPublisher)
        declared.undeclare()
    finally:
        session.close()


def _robot_past_tick_0(clock: str) -> tuple[RobotTicker, dict, list]:
    """The leader (it hears nobody) after its pose of tick 0 and its step; that pose; and the
    commands it published."""
    topo = load_topology(TRIANGLE)
    bus = MemoryBus()
    cmds: list = []
    bus.tap = lambda topic, m: cmds.append(m) if topic[0] == "cmd" else None
    node = RobotNode(make_agent(topo.robot("R0"), topo), "R0", [])
    r = RobotTicker(node, bus, clock)
    pose0 = {"kind": "pose", "id": "R0", "k": 0, "t": 0.0, "pose": (23.0, 25.0, 0.0)}
    r.on_pose(("pose", "R0"), pose0)
    return r, pose0, cmds


def test_realtime_robot_answers_a_repeated_first_pose_again():
    r, pose0, cmds = _robot_past_tick_0("realtime")
    assert r.counters["ticks"] == 1 and len(cmds) == 1
    first = cmds[0]
    assert first["k"] == 0
    r.on_pose(("pose", "R0"), pose0)  # the plant asks again: the answer was lost
    assert cmds == [first, first]  # the same command, the agent did not step again
    assert r.counters["ticks"] == 1 and r.counters["answered_again"] == 1
    assert r.counters["dropped_stale"] == 0
    # later ticks are not repeated: a duplicate of tick 1 is stale as before
    pose1 = {"kind": "pose", "id": "R0", "k": 1, "t": 0.01, "pose": (23.03, 25.0, 0.0)}
    r.on_pose(("pose", "R0"), pose1)
    r.on_pose(("pose", "R0"), pose1)
    assert r.counters["dropped_stale"] == 1 and r.counters["answered_again"] == 1
    assert len(cmds) == 3


def test_lockstep_robot_drops_a_repeated_pose():
    r, pose0, cmds = _robot_past_tick_0("lockstep")
    r.on_pose(("pose", "R0"), pose0)
    assert r.counters["dropped_stale"] == 1 and r.counters["answered_again"] == 0
    assert len(cmds) == 1


def test_realtime_plant_repeats_tick_0_to_robots_that_have_not_answered(tmp_path):
    topo = load_topology(TRIANGLE)
    plant = PlantProcess(topo, "x", tmp_path, NOWHERE, "realtime",
                         start_timeout=3 * FIRST_POSE_RESEND_S + 0.1)
    sent: dict[str, list] = {rid: [] for rid in topo.robot_ids}
    plant.bus = MemoryBus()
    plant.bus.tap = lambda topic, m: sent[m["id"]].append(m) if topic[0] == "pose" else None
    plant.expected = set(topo.robot_ids)

    def answer(rid: str) -> None:  # what the Zenoh bus hands the plant for a robot's cmd
        plant.q.put(("cmd", (("cmd", rid), {"kind": "cmd", "id": rid, "k": 0, "u": (1.0, 0.0),
                                            "diag": {}}, time.perf_counter())))

    # R0 and R1 have answered tick 0; R2 and R3 have not
    for rid in ("R0", "R1"):
        answer(rid)
    latest, arrived_k = dict.fromkeys(topo.robot_ids), {}
    t0 = time.monotonic()
    plant.await_first_commands(latest, arrived_k, time.perf_counter())
    waited = time.monotonic() - t0
    assert waited >= plant.start_timeout - 0.05  # R2, R3 never answered: the whole wait
    assert arrived_k == {"R0": 0, "R1": 0}
    for rid in ("R0", "R1"):
        assert sent[rid] == []
    for rid in ("R2", "R3"):
        assert 2 <= len(sent[rid]) <= 3, len(sent[rid])  # every FIRST_POSE_RESEND_S (3 on time)
        assert all(m["k"] == 0 and m["id"] == rid and m["t"] == 0.0 for m in sent[rid])
        assert tuple(sent[rid][0]["pose"]) == tuple(plant.plant.poses[rid])
    resent = plant.counters["first_pose_resent"]
    assert resent == sum(len(sent[r]) for r in ("R2", "R3"))
    # once they answer, the wait ends at once and nothing more is sent
    for rid in ("R2", "R3"):
        answer(rid)
    t0 = time.monotonic()
    plant.await_first_commands(latest, arrived_k, time.perf_counter())
    assert time.monotonic() - t0 < FIRST_POSE_RESEND_S
    assert plant.counters["first_pose_resent"] == resent


@pytest.mark.parametrize(("clock", "warned"), [("lockstep", True), ("realtime", False)])
def test_lockstep_plant_on_udp_warns(tmp_path, capsys, clock, warned):
    topo = load_topology(TRIANGLE)
    opts = ZenohOptions(connect=("udp/127.0.0.1:9",), connect_timeout_s=0)  # nobody there
    plant = PlantProcess(topo, "x", tmp_path, opts, clock)
    with pytest.raises(Exception, match="Unable to connect"):
        plant.run()
    assert ("lockstep over UDP stops for good" in capsys.readouterr().err) is warned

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

from swarmrt import keys, messages
from swarmrt.runtime.plant import FIRST_POSE_RESEND_S, PlantProcess
from swarmrt.runtime.robot import RobotProcess
from swarmrt.runtime.zconfig import (
    UndeclaredPublisher,
    ZenohOptions,
    declare_publisher,
    open_session,
    unreliable_links,
)
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
NOWHERE = ZenohOptions(connect=("tcp/127.0.0.1:9",))  # never opened


class Sent:
    """A publisher stand-in that keeps what was put."""

    def __init__(self):
        self.items: list[bytes] = []

    def put(self, payload) -> None:
        self.items.append(bytes(payload))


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


def _robot_past_tick_0(clock: str) -> tuple[RobotProcess, bytes]:
    """The leader (it hears nobody) after its pose of tick 0 and its step; and that pose."""
    topo = load_topology(TRIANGLE)
    r = RobotProcess(topo, "R0", "x", NOWHERE, clock=clock)
    r._pub_est, r._pub_cmd = Sent(), Sent()
    pose0 = messages.pose("R0", 0, 0.0, (23.0, 25.0, 0.0))
    r._handle_pose(pose0)
    r._try_step()
    return r, pose0


def test_realtime_robot_answers_a_repeated_first_pose_again():
    r, pose0 = _robot_past_tick_0("realtime")
    assert r.counters["ticks"] == 1 and len(r._pub_cmd.items) == 1
    first = r._pub_cmd.items[0]
    assert messages.decode(first, "cmd")["k"] == 0
    r._handle_pose(pose0)  # the plant asks again: the answer was lost
    r._try_step()
    assert r._pub_cmd.items == [first, first]  # the same command, the agent did not step again
    assert r.counters["ticks"] == 1 and r.counters["answered_again"] == 1
    assert r.counters["dropped_stale"] == 0
    # later ticks are not repeated: a duplicate of tick 1 is stale as before
    pose1 = messages.pose("R0", 1, 0.01, (23.03, 25.0, 0.0))
    r._handle_pose(pose1)
    r._try_step()
    r._handle_pose(pose1)
    assert r.counters["dropped_stale"] == 1 and r.counters["answered_again"] == 1
    assert len(r._pub_cmd.items) == 3


def test_lockstep_robot_drops_a_repeated_pose():
    r, pose0 = _robot_past_tick_0("lockstep")
    r._handle_pose(pose0)
    assert r.counters["dropped_stale"] == 1 and r.counters["answered_again"] == 0
    assert len(r._pub_cmd.items) == 1


def test_realtime_plant_repeats_tick_0_to_robots_that_have_not_answered(tmp_path):
    topo = load_topology(TRIANGLE)
    plant = PlantProcess(topo, "x", tmp_path, NOWHERE, "realtime",
                         start_timeout=3 * FIRST_POSE_RESEND_S + 0.1)
    plant._pub_pose = {rid: Sent() for rid in topo.robot_ids}
    plant.expected = set(topo.robot_ids)
    # R0 and R1 have answered tick 0; R2 and R3 have not
    for rid in ("R0", "R1"):
        plant.q.put(("cmd", (keys.cmd("x", rid), messages.cmd(rid, 0, (1.0, 0.0), {}),
                             time.perf_counter())))
    latest, arrived_k = dict.fromkeys(topo.robot_ids), {}
    t0 = time.monotonic()
    plant._await_first_commands(latest, arrived_k, time.perf_counter())
    waited = time.monotonic() - t0
    assert waited >= plant.start_timeout - 0.05  # R2, R3 never answered: the whole wait
    assert arrived_k == {"R0": 0, "R1": 0}
    for rid in ("R0", "R1"):
        assert plant._pub_pose[rid].items == []
    for rid in ("R2", "R3"):
        sent = [messages.decode(b, "pose") for b in plant._pub_pose[rid].items]
        assert 2 <= len(sent) <= 3, len(sent)  # every FIRST_POSE_RESEND_S (3 on time)
        assert all(m["k"] == 0 and m["id"] == rid and m["t"] == 0.0 for m in sent)
        assert tuple(sent[0]["pose"]) == tuple(plant.plant.poses[rid])
    resent = plant.counters["first_pose_resent"]
    assert resent == sum(len(plant._pub_pose[r].items) for r in ("R2", "R3"))
    # once they answer, the wait ends at once and nothing more is sent
    for rid in ("R2", "R3"):
        plant.q.put(("cmd", (keys.cmd("x", rid), messages.cmd(rid, 0, (1.0, 0.0), {}),
                             time.perf_counter())))
    t0 = time.monotonic()
    plant._await_first_commands(latest, arrived_k, time.perf_counter())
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

"""The tick protocol without Zenoh: the plant's and the robots' code of ``swarmrt up`` and
``swarmrt sim`` (swarmrt.tick) on scripted in-memory buses.

Each test runs the triangle's plant and robots on a bus that misbehaves in one way — delivers in
a random order, twice, loses a message, a robot that stalls, dies or rejoins — and checks what
the protocol promises: the same record as ``swarmrt sim`` (byte for byte), or a wait that names
whom it waits for; never a quiet divergence.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from swarmrt.agent import make_agent
from swarmrt.bus import MemoryBus
from swarmrt.linkfault import FaultyLinks
from swarmrt.messages import BadMessage, cmd, estimate, pose
from swarmrt.node import RobotNode
from swarmrt.plant import Plant
from swarmrt.recorder import Recorder, diag_keys_by_robot
from swarmrt.runtime.zbus import check
from swarmrt.sim import run_sim
from swarmrt.tick.plant import PlantTicker
from swarmrt.tick.robot import ForgeryError, RobotTicker
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
DURATION = "sim.duration=2"


class ShuffleBus(MemoryBus):
    """Interleaves the sources at random (seeded): each delivery takes the oldest message of a
    randomly chosen topic among those queued. What one publisher sends on one key stays in
    order, as Zenoh guarantees on a reliable link; everything else may come in any order."""

    def __init__(self, seed: int):
        super().__init__()
        self.rng = random.Random(seed)

    def run(self, until=None) -> int:
        q, n = self.queue, 0
        while q:
            topic = q[self.rng.randrange(len(q))][0]
            i = next(i for i, item in enumerate(q) if item[0] == topic)
            q.rotate(-i)
            _, msg, subs = q.popleft()
            q.rotate(i)
            for h in subs:
                h(topic, msg)
            n += 1
        return n


class TwiceBus(MemoryBus):
    """Delivers every message twice (a duplicating network)."""

    def publish(self, topic, msg) -> None:
        super().publish(topic, msg)
        super().publish(topic, msg)


class LossyBus(MemoryBus):
    """Loses the messages ``lose(topic, msg)`` picks."""

    def __init__(self, lose):
        super().__init__()
        self.lose = lose

    def publish(self, topic, msg) -> None:
        if not self.lose(topic, msg):
            super().publish(topic, msg)


def _swarm(tmp: Path, bus: MemoryBus, overrides=(DURATION,), pose_filter=None):
    """The triangle's plant and robots on ``bus`` (as run_sim wires them). ``pose_filter``:
    robot → f(handler) → the handler that robot's poses go through instead (a stall, a death)."""
    topo = load_topology(TRIANGLE, list(overrides))
    links = FaultyLinks(topo)
    nbrs = links.in_neighbours()
    plant = Plant(topo)
    rec = Recorder(tmp, topo, diag_keys_by_robot(topo))
    ticker = PlantTicker(plant, rec, bus, topo.robot_ids, topo.sim.dt, topo.ticks)
    ticker.subscribe()
    tickers = {}
    for r in topo.robots:
        node = RobotNode(make_agent(r, topo), r.id, nbrs[r.id], links)
        t = tickers[r.id] = RobotTicker(node, bus, "lockstep")
        wrap = (pose_filter or {}).get(r.id)
        if wrap is None:
            t.subscribe()
            continue
        bus.subscribe(("pose", r.id), wrap(t.on_pose))
        for j in node.in_neighbours:
            bus.subscribe(("estimate", j), t.on_estimate)
    return topo, ticker, tickers, rec


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory) -> bytes:
    out = tmp_path_factory.mktemp("proto-sim")
    run_sim(load_topology(TRIANGLE, [DURATION]), out)
    return (out / "timeseries.csv").read_bytes()


@pytest.mark.parametrize("seed", range(5))
def test_any_delivery_order_gives_the_sim_record(tmp_path, sim_csv, seed):
    _topo, ticker, _, rec = _swarm(tmp_path, bus := ShuffleBus(seed))
    ticker.begin(0)
    bus.run()
    rec.close()
    assert ticker.finished
    assert (tmp_path / "timeseries.csv").read_bytes() == sim_csv


def test_every_message_twice_gives_the_sim_record_and_counts_the_copies(tmp_path, sim_csv):
    topo, ticker, robots, rec = _swarm(tmp_path, bus := TwiceBus())
    ticker.begin(0)
    bus.run()
    rec.close()
    assert (tmp_path / "timeseries.csv").read_bytes() == sim_csv
    assert ticker.counters["dropped_stale"] == (topo.ticks + 1) * len(topo.robot_ids)  # copies
    for rid, r in robots.items():
        # a copy of every pose (ticks 0…N) and of each in-neighbour's estimate (ticks −1…N)
        n_in = len(r.node.in_neighbours)
        assert r.counters["dropped_stale"] == (topo.ticks + 1) + n_in * (topo.ticks + 2), rid


def test_a_lost_estimate_is_a_counted_gap_never_a_quiet_difference(tmp_path, sim_csv):
    lost = {"done": False}

    def lose(topic, msg):  # R1's estimate of tick 100, once
        if topic == ("estimate", "R1") and msg["k"] == 100 and not lost["done"]:
            lost["done"] = True
            return True
        return False

    _topo, ticker, robots, rec = _swarm(tmp_path, bus := LossyBus(lose))
    ticker.begin(0)
    bus.run()
    rec.close()
    assert ticker.finished
    # R2 stepped at 101 once R1's tick 101 showed that 100 would never come: counted
    assert robots["R2"].counters["gaps"] == 1
    assert sum(r.counters["gaps"] for r in robots.values()) == 1
    assert (tmp_path / "timeseries.csv").read_bytes() != sim_csv  # why it must be loud


def test_a_lost_pose_or_command_is_waited_for_by_name(tmp_path):
    def lose(topic, msg):  # R3's command of tick 100
        return topic == ("cmd", "R3") and msg["k"] == 100

    _topo, ticker, _robots, rec = _swarm(tmp_path, bus := LossyBus(lose))
    ticker.begin(0)
    bus.run()
    rec.close()
    assert not ticker.finished
    assert ticker.k == 100 and ticker.waiting_for() == ["R3"]
    assert rec.rows == 100  # rows 0…99: nothing recorded past what the protocol could prove
    assert ticker.stalled(5.0, now=ticker.began_at + 5.1)
    assert not ticker.stalled(5.0, now=ticker.began_at + 4.9) and not ticker.stalled(0)


def test_a_stalled_robot_is_waited_for_and_the_run_resumes_identical(tmp_path, sim_csv):
    """R3 stops answering at tick 150 for a while (its poses pile up unhandled), then goes on."""
    held: list = []
    stall = {"over": False}
    handlers = []

    def freeze(real_on_pose):
        handlers.append(real_on_pose)

        def frozen(topic, msg):
            if msg["k"] >= 150 and not stall["over"]:
                held.append((topic, msg))
            else:
                real_on_pose(topic, msg)
        return frozen

    _topo, ticker, _robots, rec = _swarm(tmp_path, bus := MemoryBus(), pose_filter={"R3": freeze})
    ticker.begin(0)
    bus.run()
    assert ticker.k == 150 and ticker.waiting_for() == ["R3"] and rec.rows == 150
    stall["over"] = True
    for topic, msg in held:
        handlers[0](topic, msg)
    bus.run()
    rec.close()
    assert ticker.finished
    assert (tmp_path / "timeseries.csv").read_bytes() == sim_csv


def test_a_robot_that_dies_is_driven_with_zero_and_a_rejoin_is_expected_again(tmp_path):
    dead = {"R2": False, "new": None}

    def mortal(on_pose):  # the first R2 until it dies, then the restarted one (once there is)
        def route(topic, msg):
            if not dead["R2"]:
                on_pose(topic, msg)
            elif dead["new"] is not None:
                dead["new"].on_pose(topic, msg)
        return route

    topo, ticker, robots, rec = _swarm(tmp_path, bus := MemoryBus(), pose_filter={"R2": mortal})

    ticker.begin(0)
    bus.run(until=lambda: ticker.k >= 50)
    dead["R2"] = True  # R2's process is gone from tick 50 on; the launcher says so
    bus.run()
    assert ticker.k in (50, 51) and ticker.waiting_for() == ["R2"]
    ticker.robot_gone("R2")
    robots["R3"].neighbour_gone("R2")
    robots["R3"].try_step()  # (the host steps a robot after news of a neighbour)
    bus.run(until=lambda: ticker.k >= 100)
    assert "R2" not in ticker.expected and ticker.plant.cmds["R2"] == (0.0, 0.0)
    lost_at = ticker.counters["lost_at_tick"]["R2"]
    # a restarted R2 (a new process: a new ticker that rejoins from what it hears)
    node = RobotNode(make_agent(topo.robot("R2"), topo), "R2", robots["R2"].node.in_neighbours,
                     FaultyLinks(topo))
    r2b = RobotTicker(node, bus, "lockstep", rejoin=True)
    r2b.born -= 10  # it has listened long enough
    dead["new"] = r2b
    for j in node.in_neighbours:
        bus.subscribe(("estimate", j), r2b.on_estimate)
    bus.run()
    rec.close()
    assert ticker.finished and "R2" in ticker.expected
    absent = ticker.counters["absent_ticks_by_robot"]["R2"]
    assert lost_at in (50, 51, 52) and absent >= 1
    assert robots["R3"].expected["R2"] is True  # heard again
    # the restarted R2 answered every tick from its first pose on: the rows say so
    assert r2b.counters["ticks"] == topo.ticks + 1 - lost_at - absent
    header, *rows = (tmp_path / "timeseries.csv").read_text().splitlines()
    v = header.split(",").index("R2.v")
    blank = [i for i, row in enumerate(rows) if row.split(",")[v] == "nan"]
    assert blank == list(range(lost_at, lost_at + absent))


# -- the edge checks (what the Zenoh bus drops before the protocol sees it) ---------------------

def test_wrong_ids_and_kinds_never_reach_the_protocol():
    with pytest.raises(BadMessage):
        check(("estimate", "R0"), estimate("R1", 0, (9.0,) * 5))  # R1's estimate on R0's key
    with pytest.raises(BadMessage):
        check(("pose", "R1"), pose("R3", 1, 0.01, (0.0, 0.0, 0.0)))
    with pytest.raises(BadMessage):
        check(("cmd", "R1"), estimate("R1", 0, (9.0,) * 5))  # a valid message of another kind
    assert check(("cmd", "R1"), cmd("R1", 3, (1.0, 0.5), {}))["k"] == 3


def test_robot_drops_forged_ticks():
    """A duplicate tick, a tick from the future and a jump ahead never reach the node."""
    topo = load_topology(TRIANGLE)
    bus = MemoryBus()
    node = RobotNode(make_agent(topo.robot("R1"), topo), "R1", ["R0"])
    r1 = RobotTicker(node, bus, "lockstep")
    r1.pose({"kind": "pose", "id": "R1", "k": 0, "t": 0.0, "pose": (20.0, 50.0, 5.0)})
    r1.estimate("R0", {"kind": "estimate", "id": "R0", "k": -1, "z": (1.0, 2.0, 3.0, 4.0, 5.0)})
    assert node.missing(0) == [] and r1.counters["received"] == 2
    for k in (-1, 2**40, 2):  # a second message of tick −1, one far ahead, one 2 ahead of pose 0
        z = (1.0, 2.0, 3.0, 4.0, 5.0) if k == -1 else (9.0,) * 5  # (a different -1: a conflict)
        r1.estimate("R0", {"kind": "estimate", "id": "R0", "k": k, "z": z})
    assert r1.counters["dropped_stale"] == 3 and node.missing(1) == ["R0"]
    r1.estimate("R0", {"kind": "estimate", "id": "R0", "k": 0, "z": (1.0,) * 5})
    assert node.missing(1) == []  # the genuine next tick is still accepted
    r1.pose({"kind": "pose", "id": "R1", "k": 0, "t": 0.0, "pose": (20.0, 50.0, 5.0)})  # a copy
    r1.pose({"kind": "pose", "id": "R1", "k": 7, "t": 0.0, "pose": (9.0, 9.0, 9.0)})  # ahead
    assert r1.counters["dropped_stale"] == 5
    assert r1.try_step()  # pose 0 as first accepted, with R0's tick −1
    sent = []
    bus.tap = lambda t, m: sent.append((t, m))
    assert not r1.try_step() and sent == []  # nothing pending: no second step


def test_plant_keeps_the_first_command_of_a_tick(tmp_path):
    """Every robot answers, then R1's answer is forged: the forgery is dropped, not applied."""
    topo = load_topology(TRIANGLE, ["sim.duration=0.05"])
    bus = MemoryBus()
    rec = Recorder(tmp_path, topo, {rid: () for rid in topo.robot_ids})
    ticker = PlantTicker(Plant(topo), rec, bus, topo.robot_ids, topo.sim.dt, topo.ticks)
    ticker.subscribe()

    def answer(topic, m) -> None:  # every robot answers its pose; then a forged R1
        bus.publish(("cmd", m["id"]), {"kind": "cmd", "id": m["id"], "k": m["k"],
                                       "u": (1.0, 0.5), "diag": {}})
        if m["id"] == "R3":
            bus.publish(("cmd", "R1"), {"kind": "cmd", "id": "R1", "k": m["k"],
                                        "u": (99.0, -99.0), "diag": {}})

    for rid in topo.robot_ids:
        bus.subscribe(("pose", rid), answer)
    ticker.begin(0)
    bus.run()
    rec.close()
    assert ticker.finished and rec.rows == topo.ticks + 1
    rows = (tmp_path / "timeseries.csv").read_text().splitlines()[1:]
    header = (tmp_path / "timeseries.csv").read_text().splitlines()[0].split(",")
    v = header.index("R1.v")
    assert all(row.split(",")[v] == "1.0" for row in rows)
    # every forged duplicate counted, the last tick's too (it comes after the end)
    assert ticker.counters["dropped_stale"] == topo.ticks + 1
    assert ticker.counters["conflicts"] == {"R1": topo.ticks + 1}


# -- forgeries: the first message of a tick is kept, a different second one is counted ---------

class ForgingBus(ShuffleBus):
    """A forger on an open swarm: with each genuine pose of tick k ≥ ``start`` for ``victim``,
    one made-up pose carrying tick k+1, right behind it; deliveries interleave at random
    (seeded), so the forgery often arrives while the victim still waits for a neighbour."""

    def __init__(self, seed: int, victim: str, start: int):
        super().__init__(seed)
        self.victim, self.start = victim, start

    def publish(self, topic, msg) -> None:
        super().publish(topic, msg)
        if topic == ("pose", self.victim) and msg["k"] >= self.start and msg["t"] >= 0:
            k = msg["k"] + 1
            super().publish(topic, {"kind": "pose", "id": self.victim, "k": k,
                                    "t": -1.0, "pose": (1.0, 2.0, 3.0)})


@pytest.mark.parametrize("seed", range(3))
def test_a_forged_next_tick_pose_never_deadlocks_and_ends_the_run_loudly(tmp_path, sim_csv,
                                                                         seed):
    """Before: the forged pose k+1 replaced the pending pose k, R2 never answered k and the
    plant waited for ever (the lockstep deadlock of issue 14). Now pose k is answered first
    (the forgery is held, never replaces it), and when the genuine pose k+1 comes after the
    forged one, R2 ends with a ForgeryError naming the tick and the source; the rows recorded
    until then are the simulator's."""
    _topo, ticker, robots, rec = _swarm(tmp_path, bus := ForgingBus(seed, "R2", 100))
    ticker.begin(0)
    with pytest.raises(ForgeryError, match=r"robot R2: .*pose of tick 101: a forgery"):
        bus.run()
    rec.close()
    assert robots["R2"].counters["conflicts"] == {"plant": 1}
    assert rec.rows == 101  # rows 0…100, every one answered with the genuine poses
    lines = sim_csv.splitlines(keepends=True)
    assert (tmp_path / "timeseries.csv").read_bytes() == b"".join(lines[:102])


def test_a_forged_pose_equal_to_the_genuine_one_is_harmless(tmp_path, sim_csv):
    """The same flood with the genuine poses (a replaying forger): sim's record, no conflict."""
    _topo, ticker, robots, rec = _swarm(tmp_path, bus := MemoryBus())
    real_publish = bus.publish
    ahead: dict[int, dict] = {}

    def publish(topic, msg) -> None:  # each genuine pose of R2 is sent a second time, late
        real_publish(topic, msg)
        if topic == ("pose", "R2"):
            ahead[msg["k"]] = msg
            if msg["k"] - 1 in ahead:
                real_publish(topic, ahead.pop(msg["k"] - 1))

    bus.publish = publish
    ticker.begin(0)
    bus.run()
    rec.close()
    assert (tmp_path / "timeseries.csv").read_bytes() == sim_csv
    assert robots["R2"].counters["conflicts"] == {}


def test_a_different_second_estimate_or_command_is_a_counted_conflict(tmp_path):
    topo = load_topology(TRIANGLE)
    node = RobotNode(make_agent(topo.robot("R1"), topo), "R1", ["R0"])
    r1 = RobotTicker(node, MemoryBus(), "realtime")  # counted; lockstep also ends the robot
    r1.pose({"kind": "pose", "id": "R1", "k": 0, "t": 0.0, "pose": (20.0, 50.0, 5.0)})
    r1.estimate("R0", {"kind": "estimate", "id": "R0", "k": -1, "z": (1.0, 2.0, 3.0, 4.0, 5.0)})
    r1.estimate("R0", {"kind": "estimate", "id": "R0", "k": -1, "z": (1.0, 2.0, 3.0, 4.0, 5.0)})
    assert r1.counters["conflicts"] == {}  # an identical copy is a duplicate, not a conflict
    r1.estimate("R0", {"kind": "estimate", "id": "R0", "k": -1, "z": (9.0,) * 5})
    r1.pose({"kind": "pose", "id": "R1", "k": 0, "t": 0.0, "pose": (9.0, 9.0, 9.0)})
    assert r1.counters["conflicts"] == {"R0": 1, "plant": 1}
    assert r1.counters["dropped_stale"] == 3
    lock = RobotTicker(RobotNode(make_agent(topo.robot("R1"), topo), "R1", ["R0"]), MemoryBus())
    lock.estimate("R0", {"kind": "estimate", "id": "R0", "k": -1, "z": (1.0,) * 5})
    with pytest.raises(ForgeryError, match="estimate of R0 of tick -1"):
        lock.estimate("R0", {"kind": "estimate", "id": "R0", "k": -1, "z": (2.0,) * 5})
    assert lock.counters["conflicts"] == {"R0": 1}

    topo = load_topology(TRIANGLE, ["sim.duration=0.05"])
    bus = MemoryBus()
    rec = Recorder(tmp_path, topo, {rid: () for rid in topo.robot_ids})
    ticker = PlantTicker(Plant(topo), rec, bus, topo.robot_ids, topo.sim.dt, topo.ticks)
    ticker.subscribe()

    def answer(topic, m) -> None:  # every robot answers; R1's answer comes twice, the same
        bus.publish(("cmd", m["id"]), {"kind": "cmd", "id": m["id"], "k": m["k"],
                                       "u": (1.0, 0.5), "diag": {}})
        if m["id"] == "R0":
            bus.publish(("cmd", "R1"), {"kind": "cmd", "id": "R1", "k": m["k"],
                                        "u": (1.0, 0.5), "diag": {}})

    for rid in topo.robot_ids:
        bus.subscribe(("pose", rid), answer)
    ticker.begin(0)
    bus.run()
    rec.close()
    assert ticker.counters["conflicts"] == {}

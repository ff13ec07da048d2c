"""Hostile messages on a running swarm's bus change nothing and are all counted (issue 8, item 1).

The integration test starts a Zenoh router itself, runs ``swarmrt up --connect`` to it (so that
``up`` starts no router of its own) and, from a separate session of this test process, publishes
more than 100,000 malformed or forged messages into the run's keys while the lockstep swarm runs.
It then checks that

* no process crashed: ``up`` exits 0, the run is complete, every process sent its final counters,
  no log holds a traceback, and no process is left in the OS process table;
* every hostile message was counted, exactly, by every process that could hear it: per process,
  ``dropped_bad`` and ``dropped_stale`` equal what the subscriptions let through (a robot hears its
  pose key, its in-neighbours' estimate keys and the control key; the plant every cmd key and the
  control key; the supervisor the clock, event and stats keys) and the genuine ``received``
  counts are those of a clean run;
* the trajectories are bit-identical to ``swarmrt sim`` of the same topology.

What is *not* sent: a message with the right id on the right key and a tick the receiver could
still be waiting for (an estimate of tick K−1 from R0 while R1 waits for it, a pose of the coming
tick, a plausible clock tick, a ``run_end`` event or a ``stop`` order, stats in a process's own
name). Such a message is indistinguishable from the genuine sender's — the first one to arrive
wins — and only authenticated sessions (issue 6: TLS and access control) can reject it. Every
*detectably* wrong message is sent: undecodable bytes, wrong msgpack types, NaN/inf, huge numbers,
wrong schema versions, payloads over ``messages.MAX_BYTES``, valid messages of the wrong kind for
the key, valid messages whose id is not the robot the key names, ticks that cannot be genuine
(already received, or beyond the run), unknown control orders, stats that cannot be written to
JSON. The forged ticks are chosen from the clock this test watches: when the plant announces tick
K, every robot has stepped K−1, so it holds pose K−1 and every in-neighbour's estimate of K−2, and
the plant has every command of K−1 — a forgery of those ticks (or older) is a provable duplicate.
"""

from __future__ import annotations

import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
import pytest

from swarmrt import keys, messages
from swarmrt.messages import MAX_BYTES, BadMessage
from swarmrt.runtime.zconfig import ZenohOptions, free_port, open_session
from swarmrt.sim import run_sim
from swarmrt.topology import Topology, load_topology
from tests.proctools import descendants, kill_all, run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
N_HOSTILE = 100_000
K0 = 200  # the flood starts once the clock has announced this tick
SEED = 8

# The tick rules themselves (first message wins, stale and future ticks, wrong ids) are tested
# without a bus in tests/test_tick_protocol.py.


# -- the forger ----------------------------------------------------------------------------------

KIND_OF_FAMILY = {"pose": "pose", "estimate": "estimate", "cmd": "cmd", "control": "event",
                  "clock": "clock", "event": "event", "stats": "stats", "alive": None}
# what each family's receivers pass to decode() as expect_kind (the supervisor passes none)
EXPECT = {"pose": "pose", "estimate": "estimate", "cmd": "cmd", "control": "event"}


@dataclass
class Forged:
    """Every hostile message sent: its key and what its receivers must count it as."""

    bad: Counter = field(default_factory=Counter)  # key → messages every receiver counts bad
    stale: Counter = field(default_factory=Counter)  # key → … counts stale
    kinds: Counter = field(default_factory=Counter)  # "family/category" → messages
    sent: int = 0
    checks: list = field(default_factory=list)  # (family, category, payload) for check()
    oversized: int = 0
    unheard: int = 0  # on keys no process subscribes to (liveliness keys, R3's estimate)


class Forger:
    """Seeded generator of hostile messages for the run ``run`` of ``topo``.

    ``batch(K, n)`` returns n (key, payload) pairs to send once the clock has announced tick K
    or later (so that forged "old" ticks are provably old); each is tallied in :attr:`forged`
    with the verdict every receiver must reach. :meth:`check` verifies the labels against
    :func:`messages.decode` itself. The flood is made before the swarm starts (on 2 busy cores,
    making it costs more than sending it).
    """

    def __init__(self, topo: Topology, run: str, seed: int):
        self.rng = random.Random(seed)
        self.run = run
        self.ids = topo.robot_ids
        self.ticks = topo.ticks
        self.dt = topo.sim.dt
        self.forged = Forged()
        self.families = [("pose", 4), ("estimate", 4), ("cmd", 4), ("control", 2), ("clock", 2),
                         ("event", 1), ("stats", 2), ("alive", 1)]

    # valid messages of each kind
    def _valid(self, kind: str, rid: str, k: int) -> dict:
        u = self.rng.uniform
        base: dict = {"v": 1, "kind": kind}
        if kind == "estimate":
            base |= {"id": rid, "k": k, "z": [u(-60, 60) for _ in range(5)]}
        elif kind == "cmd":
            base |= {"id": rid, "k": k, "u": [u(-5, 5), u(-3, 3)], "diag": {"S": u(-1, 1)}}
        elif kind == "pose":
            base |= {"id": rid, "k": k, "t": k * self.dt, "pose": [u(0, 50), u(0, 50), u(-9, 9)]}
        elif kind == "clock":
            base |= {"k": k, "t": k * self.dt, "live": list(self.ids)}
        elif kind == "event":
            base |= {"t": k * self.dt, "what": "note", "robot": None, "detail": {"n": k}}
        else:
            base |= {"id": rid, "counters": {"sent": k, "dropped_bad": 0}}
        return base

    def _key(self, family: str, rid: str) -> str:
        return {
            "pose": lambda: keys.pose(self.run, rid),
            "estimate": lambda: keys.estimate(self.run, rid),
            "cmd": lambda: keys.cmd(self.run, rid),
            "control": lambda: keys.control(self.run),
            "clock": lambda: keys.clock(self.run),
            "event": lambda: keys.event(self.run),
            "stats": lambda: keys.stats(self.run, rid),
            "alive": lambda: keys.alive(self.run, rid),
        }[family]()

    def _near(self, K: int) -> int:
        """Any tick of the run (the current one among them): for messages bad whatever the tick."""
        return self.rng.randint(-1, self.ticks)

    def _old_or_future(self, family: str, K: int) -> int:
        """A tick the receiver provably has already (or can never have) — see the module doc."""
        newest_old = {"pose": K - 1, "cmd": K - 1, "estimate": K - 2, "clock": K - 1}[family]
        lowest = -1 if family == "estimate" else 0
        if self.rng.random() < 0.5 and newest_old >= lowest:
            return self.rng.randint(lowest, newest_old)
        first_future = self.ticks + (1 if family == "cmd" else 2)
        top = 10**12 if family in ("pose", "clock") else 2**53 - 1  # (t = k·dt stays sane)
        return self.rng.choice([first_future, self.rng.randint(first_future, top)])

    def _corrupt(self, msg: dict, kind: str) -> tuple[str, dict]:
        """A copy of ``msg`` with one field made invalid (decode must reject it)."""
        m = dict(msg)
        rng = self.rng
        nums = {"estimate": "z", "cmd": "u", "pose": "pose"}.get(kind)
        choice = rng.randrange(9)
        if choice == 0 and nums:
            arr = list(m[nums])
            arr[rng.randrange(len(arr))] = rng.choice([math.nan, math.inf, -math.inf])
            m[nums] = arr
            return "nan_inf", m
        if choice == 1 and nums:
            arr = list(m[nums])
            arr[rng.randrange(len(arr))] = rng.choice([1e13, -1e15, 1e300, -1.7e308])
            m[nums] = arr
            return "huge_value", m
        if choice == 2 and "k" in m:
            m["k"] = rng.choice([2**53, 2**63 - 1, -2, -(2**40), 3.0, "7", True, None, [1]])
            return "bad_tick", m
        if choice == 3 and "id" in m:
            m["id"] = rng.choice(["", "R" * 65, 1, None, ["R1"], b"R1", True])
            return "bad_id", m
        if choice == 4 and nums:
            m[nums] = rng.choice([m[nums][:-1], [*m[nums], 0.0], "1,2,3", None, {"x": 1},
                                  [True] * len(m[nums]), [str(x) for x in m[nums]]])
            return "wrong_shape", m
        if choice == 5 and "t" in m:
            m["t"] = rng.choice([math.nan, math.inf, 1e200, "0.0", None])
            return "bad_time", m
        if choice == 6 and kind == "cmd":
            m["diag"] = rng.choice([{"S": math.nan}, {f"d{i}": 0.0 for i in range(65)}, [1.0],
                                    {"S": "x"}])
            return "bad_diag", m
        if choice == 7:
            if rng.random() < 0.3:
                del m["v"]
            else:
                m["v"] = rng.choice([0, 2, 3, 255, -1, True, 1.0, "1", None, [1]])
            return "wrong_version", m
        m["kind"] = rng.choice(["teleport", "", "ESTIMATE", 1, None, ["estimate"], {"k": 1}])
        return "unknown_kind", m

    def one(self, K: int) -> tuple[str, bytes]:
        rng = self.rng
        family = rng.choices([f for f, _ in self.families], [w for _, w in self.families])[0]
        pool = {"cmd": [*self.ids, "R9"], "stats": [*self.ids, "plant", "R9", "supervisor"]}
        rid = rng.choice(pool.get(family, self.ids))
        key = self._key(family, rid)
        kind = KIND_OF_FAMILY[family] or "estimate"
        valid = self._valid(kind, rid, self._near(K))
        verdict, payload, cat = "bad", b"", ""
        roll = rng.random()
        if roll < 0.003:
            cat = "oversized"
            size = MAX_BYTES + rng.randint(1, 12_000)
            if rng.random() < 0.5:
                payload = rng.randbytes(size)
            else:
                payload = messages.encode({**valid, "pad": b"\0" * size})
            self.forged.oversized += 1
        elif roll < 0.10:
            cat, payload = "random_bytes", rng.randbytes(rng.randint(0, 300))
        elif roll < 0.16:
            cat = "not_a_map"
            payload = msgpack.packb(rng.choice([None, 7, -1.5, "estimate", b"\x01\x02", [1, 2],
                                                [valid], msgpack.ExtType(3, b"x")]))
        elif roll < 0.22:
            cat = "truncated"
            full = messages.encode(valid)
            payload = full[: rng.randrange(len(full))]
        elif roll < 0.26:
            cat = "trailing_bytes"
            payload = messages.encode(valid) + rng.randbytes(rng.randint(1, 8))
        elif roll < 0.30:
            cat = "non_string_keys"
            payload = msgpack.packb({**valid, 1: 2})
        elif roll < 0.62:
            cat, m = self._corrupt(valid, kind)
            payload = messages.encode(m)
        elif roll < 0.72 and family not in ("alive",):
            cat = "wrong_kind"
            other = rng.choice([k for k in ("estimate", "cmd", "pose", "clock", "stats", "event")
                                if k != KIND_OF_FAMILY[family]])
            payload = messages.encode(self._valid(other, rid, self._near(K)))
        else:
            cat, verdict, payload = self._semantic(family, rid, kind, valid, K)
        if family == "alive":
            verdict = "unheard"
        self._tally(family, cat, key, verdict, payload)
        return key, payload

    def _semantic(self, family: str, rid: str, kind: str, valid: dict, K: int):
        """Valid shape, but detectably wrong for this key: (category, verdict, payload)."""
        rng = self.rng
        if family in ("pose", "estimate", "cmd"):
            if rng.random() < 0.5 or rid == "R9":  # another robot's message on this key
                other = rng.choice([r for r in [*self.ids, "R9"] if r != rid])
                return "wrong_id_for_key", "bad", messages.encode({**valid, "id": other})
            m = {**valid, "k": self._old_or_future(family, K)}
            if kind == "pose":
                m["t"] = m["k"] * self.dt
            return "impossible_tick", "stale", messages.encode(m)
        if family == "control":
            what = rng.choice(["restart", "pause", "STOP", "stop ", "start", "run_end", "halt"])
            return "unknown_order", "bad", messages.encode({**valid, "what": what})
        if family == "clock":
            if rng.random() < 0.5:
                k = self._old_or_future("clock", K)
                if k <= self.ticks:
                    return "old_tick", "stale", messages.encode({**valid, "k": k, "t": k * self.dt})
            k = rng.randint(self.ticks + 1, 10**12)
            return "tick_beyond_run", "bad", messages.encode({**valid, "k": k, "t": k * self.dt})
        if family == "stats":
            if rid in self.ids or rid == "plant":
                if rng.random() < 0.5:
                    other = rng.choice([r for r in [*self.ids, "plant"] if r != rid])
                    return "wrong_id_for_key", "bad", messages.encode({**valid, "id": other})
                junk = rng.choice([{"sent": math.nan}, {"sent": b"\x00"}, {"x": [math.inf]}])
                return "counters_not_json", "bad", messages.encode({**valid, "counters": junk})
            return "unknown_process", "bad", messages.encode(valid)
        if family == "event":
            return "wrong_kind", "bad", messages.encode(self._valid("pose", "R1", K))
        # alive: heard by no data subscriber (liveliness is a separate channel): anything goes
        return "put_on_liveliness_key", "unheard", messages.encode(valid)

    def _tally(self, family: str, cat: str, key: str, verdict: str, payload: bytes) -> None:
        f = self.forged
        f.sent += 1
        f.kinds[f"{family}/{cat}"] += 1
        if verdict == "unheard":
            f.unheard += 1
            return
        f.checks.append((family, cat, payload))
        (f.stale if verdict == "stale" else f.bad)[key] += 1

    def check(self) -> None:
        """The decoder is the oracle of "bad at decode time": every message labelled so must be
        rejected by it, every semantic verdict (wrong id, impossible tick …) must decode fine
        — a mislabelled message fails here, not as a count mismatch."""
        semantic_cats = {"wrong_id_for_key", "impossible_tick", "unknown_order", "old_tick",
                         "tick_beyond_run", "counters_not_json", "unknown_process"}
        for family, cat, payload in self.forged.checks:
            try:
                messages.decode(payload, EXPECT.get(family))
                decodes = True
            except BadMessage:
                decodes = False
            # the supervisor decodes first, then checks the kind against the key
            semantic = cat in semantic_cats or (family in ("clock", "event", "stats")
                                                and cat == "wrong_kind")
            assert decodes == semantic, (family, cat, payload[:80])

    def batch(self, K: int, n: int) -> list[tuple[str, bytes]]:
        return [self.one(K) for _ in range(n)]


def expected_counts(topo: Topology, run: str, forged: Forged) -> dict[str, dict[str, int]]:
    """Per process, the dropped_bad / dropped_stale its subscriptions make it count."""
    inn = topo.in_neighbours()
    out: dict[str, dict[str, int]] = {}
    for rid in topo.robot_ids:
        heard = [keys.pose(run, rid), keys.control(run), *(keys.estimate(run, j) for j in inn[rid])]
        out[rid] = {"dropped_bad": sum(forged.bad[k] for k in heard),
                    "dropped_stale": sum(forged.stale[k] for k in heard)}
    # the plant hears the commands and (as `swarmrt up` starts it, --membership launcher) the
    # control key, for the supervisor's member_exit orders
    cmd_keys = [k for k in {*forged.bad, *forged.stale}
                if k.endswith("/cmd") or k == keys.control(run)]
    out["plant"] = {"dropped_bad": sum(forged.bad[k] for k in cmd_keys),
                    "dropped_stale": sum(forged.stale[k] for k in cmd_keys)}
    sup = [k for k in {*forged.bad, *forged.stale}
           if k in (keys.clock(run), keys.event(run)) or k.startswith(keys.stats(run, ""))]
    out["supervisor"] = {"dropped_bad": sum(forged.bad[k] for k in sup),
                         "dropped_stale": sum(forged.stale[k] for k in sup)}
    return out


# -- the swarm -----------------------------------------------------------------------------------


@pytest.fixture
def router():
    """A Zenoh router of this test's own on a free loopback port; its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "swarmrt.runtime.router", "--listen", endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert "router ready" in line, line
        yield endpoint
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


class ClockWatch:
    """Follows the run's clock (genuine ticks only: this test's own forgeries are old or beyond
    the run, and ``k`` must grow)."""

    def __init__(self, ticks: int):
        self.ticks = ticks
        self.k = -1
        self.lock = threading.Lock()

    def __call__(self, sample) -> None:
        try:
            m = messages.decode(sample.payload.to_bytes(), "clock")
        except BadMessage:
            return
        with self.lock:
            if self.k < m["k"] <= self.ticks:
                self.k = m["k"]


def _wait_for(cond, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(0.01)


@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.timeout(900)  # ≈ 40 s on an idle machine; much more on 2 cores shared with others
def test_hostile_flood_changes_nothing_and_is_counted(tmp_path, router):
    import zenoh

    duration = 60.0
    overrides = [f"sim.duration={duration}"]
    topo = load_topology(TRIANGLE, overrides)
    run_id = f"t-hostile-{os.getpid()}"
    run_dir = tmp_path / "up"
    forger = Forger(topo, run_id, SEED)
    flood = forger.batch(K0, N_HOSTILE)
    forger.check()
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(run_dir),
         "--run-id", run_id, "--duration", str(duration), "--connect", router, "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    session = open_session(ZenohOptions(connect=(router,)))
    watch = ClockWatch(topo.ticks)
    children: list[int] = []
    try:
        sub = session.declare_subscriber(keys.clock(run_id), watch)
        pubs: dict[str, zenoh.Publisher] = {}
        _wait_for(lambda: watch.k >= K0 or up.poll() is not None, 90, f"tick {K0}")
        assert up.poll() is None, up.communicate()
        children = [p.pid for p in descendants(up.pid)]
        # `up --connect` starts no router of its own
        assert not any("swarmrt.runtime.router" in psutil_cmd(p) for p in children)
        t0, k0 = time.perf_counter(), watch.k
        for n, (key, payload) in enumerate(flood):
            if n % 1000 == 0 and up.poll() is not None:
                pytest.fail(f"`swarmrt up` ended during the flood: {up.communicate()}")
            pub = pubs.get(key)
            if pub is None:
                pub = pubs[key] = session.declare_publisher(
                    key, congestion_control=zenoh.CongestionControl.BLOCK)
            pub.put(payload)
        flood_s, k_end = time.perf_counter() - t0, watch.k
        # the swarm must keep running well past the flood, so that every process has taken
        # every hostile message off its queue before it sends its final counters
        assert k_end < topo.ticks - 500, (
            f"the run reached tick {k_end} of {topo.ticks} during the flood: raise the duration")
        out, err = up.communicate(timeout=600)
        sub.undeclare()
        for pub in pubs.values():
            pub.undeclare()
    finally:
        session.close()
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait(timeout=10)
        kill_all([p.pid for p in run_processes(run_id)])

    # no process crashed, none is left
    assert up.returncode == 0, (out, err)
    assert wait_gone(children, 5.0) == []
    assert not run_processes(run_id)
    for log in (run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), log
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["complete"] is True and s["recorded_ticks"] == topo.ticks + 1
    procs = s["processes"]
    assert all(procs[r]["final"] for r in [*topo.robot_ids, "plant"])

    # every hostile message counted by every process that could hear it — exactly
    f = forger.forged
    expected = expected_counts(topo, run_id, f)
    got = {p: {c: procs[p][c] for c in ("dropped_bad", "dropped_stale")} for p in expected}
    ticks = topo.ticks + 1
    print(f"\nhostile: {f.sent} messages ({f.oversized} oversized) in {flood_s:.2f} s, "
          f"ticks {k0}..{k_end} of {topo.ticks}; run wall {s['wall_time_s']:.2f} s")
    print("per process (dropped_bad, dropped_stale) expected == counted:")
    for p in expected:
        print(f"  {p:10s} {expected[p]['dropped_bad']:6d} {expected[p]['dropped_stale']:6d}")
    heard = sum(sum(v.values()) for v in expected.values())
    print(f"  total counted {heard} drops of {f.sent} messages "
          f"(one message is heard by every subscriber of its key: control by 4 robots, "
          f"R3's estimate and liveliness-key puts by none)")
    print("categories:", dict(sorted(f.kinds.items())))
    assert got == expected
    assert sum(f.bad.values()) + sum(f.stale.values()) + f.unheard == f.sent
    # the genuine traffic is exactly that of a clean run
    # (the plant counts a valid cmd as received before it looks at the tick)
    plant = procs["plant"]
    assert plant["received"] - plant["dropped_stale"] == len(topo.robot_ids) * ticks
    inn = topo.in_neighbours()
    for rid in topo.robot_ids:
        assert procs[rid]["received"] == ticks + len(inn[rid]) * (ticks + 1), rid
        assert procs[rid]["ticks"] == ticks
    # and the trajectories are those of the in-process simulator, bit for bit
    run_sim(topo, tmp_path / "sim")
    clean = (tmp_path / "sim" / "timeseries.csv").read_bytes()
    assert (run_dir / "timeseries.csv").read_bytes() == clean


def psutil_cmd(pid: int) -> list[str]:
    import psutil

    try:
        return psutil.Process(pid).cmdline()
    except psutil.NoSuchProcess:
        return []

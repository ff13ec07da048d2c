"""Hosts: one process runs K robots' agents (``[runtime] robots_per_process = K`` > 1).

Every agent is the one of a robot process — a :class:`~swarmrt.tick.robot.RobotTicker` around a
:class:`~swarmrt.node.RobotNode`, the code of ``swarmrt sim`` and of ``swarmrt agent`` — and
only the bus differs: :class:`HostBus` carries the K tickers' messages in one process.

* **Out**: every estimate and command the host's agents publish while one sample is handled is
  collected and sent as one ``batch`` message on ``host/<h>/out`` when the handling ends
  (:meth:`HostBus.flush`). An estimate for an agent of the same host is also delivered in the
  process (first in, first out, after the sample's own items, as :class:`~swarmrt.bus.MemoryBus`
  does in ``sim``), never encoded.
* **In**: the plant sends the host one ``batch`` of its robots' poses per tick on
  ``plant/poses/<h>`` (:class:`PlantHostsBus`); the host subscribes to the ``out`` key of every
  host that holds an in-neighbour of one of its agents.

Isolation stays per agent: a ticker subscribes on the host bus to its own pose and its
in-neighbours' estimates only, exactly as on Zenoh, so an agent never sees another robot's pose
or an estimate it could not hear; link faults are applied per link by each node (the same
:class:`~swarmrt.linkfault.FaultyLinks` rules as ``sim``). The *process* does receive more than
one robot may hear (a neighbouring host's whole batch, its commands included): what a host can
read is the union of its robots' rights plus the commands of hosts it hears.

Checks at the edge: a batch is decoded and checked item by item (``messages``: kind ``batch``)
and each item's ``id`` must be a robot of the host its key names (a pose batch: a robot of this
host); anything else drops the whole batch (``dropped_bad``). In lockstep the trajectories are
the simulator's, byte for byte, whatever K: the tickers wait for the same complete sets.

Membership: the host declares one liveliness token per robot and publishes each robot's counters
on its own stats key, so the plant and the supervisor see K robots, as with K processes. When a
host process exits, ``swarmrt up`` reports each of its robots gone.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarmrt import keys, messages
from swarmrt.agent import make_agent
from swarmrt.bus import CONTROL, Handler, Message, Topic
from swarmrt.faults import stall_windows
from swarmrt.linkfault import FaultyLinks, counters_to_wire
from swarmrt.messages import BadMessage
from swarmrt.node import RobotNode
from swarmrt.runtime.proc import (
    add_common_args,
    exit_now,
    install_stop_handlers,
    watch_parent,
    zenoh_options,
)
from swarmrt.runtime.robot import LINGER_S, MAIN_WAKE_S, STATS_EVERY_S  # a robot's pace
from swarmrt.runtime.zbus import ZenohBus
from swarmrt.runtime.zconfig import (
    ZenohOptions,
    declare_publisher,
    direct,
    open_session,
    report_failure,
)
from swarmrt.tick.robot import RobotTicker
from swarmrt.topology import Topology, load_topology


def host_name(i: int) -> str:
    return f"host{i}"


def host_map(topology: Topology) -> dict[str, list[str]]:
    """Host name → its robots (topology order)."""
    return {host_name(i): ids for i, ids in enumerate(topology.hosts())}


def _decode_batch(payload: bytes, allowed: set[str] | frozenset[str]) -> list[Message]:
    """The items of a batch; BadMessage unless every item's id is in ``allowed``."""
    m = messages.decode(payload, "batch")
    items = m["items"]
    for it in items:
        if it["id"] not in allowed:
            raise BadMessage(f"{it['id']}'s message in a batch of another host")
    return items


class HostBus:
    """The :class:`~swarmrt.bus.Bus` of K tickers in one host process (module docstring).

    ``publish`` of an estimate or a command collects it (and queues a local delivery of an
    estimate); ``deliver`` hands received items to their subscribers; ``flush`` runs the local
    deliveries until none is left and sends what was collected as one batch."""

    def __init__(self, session, run: str, host: str, zopts: ZenohOptions):
        self.host = host
        self._subs: dict[Topic, list[Handler]] = {}
        self._queue: deque[tuple[Topic, Message, list[Handler]]] = deque()
        self._out: list[Message] = []
        self._pub = declare_publisher(session, keys.host_out(run, host), zopts)
        self.batches_sent = 0

    def subscribe(self, topic: Topic, handler: Handler) -> None:
        self._subs.setdefault(topic, []).append(handler)

    def subscribed(self, topic: Topic) -> bool:
        return topic in self._subs

    def publish(self, topic: Topic, msg: Message) -> None:
        if topic[0] not in ("estimate", "cmd"):
            raise ValueError(f"a host publishes estimates and commands, not {topic!r}")
        self._out.append(msg)
        subs = self._subs.get(topic)
        if subs:
            self._queue.append((topic, msg, subs))

    def deliver(self, topic: Topic, msg: Message) -> None:
        for h in self._subs.get(topic, ()):
            h(topic, msg)

    def flush(self) -> None:
        q = self._queue
        while q:
            topic, msg, subs = q.popleft()
            for h in subs:
                h(topic, msg)
        if self._out:
            out, self._out = self._out, []
            self._pub.put(messages.encode({"v": messages.SCHEMA_VERSION, "kind": "batch",
                                           "host": self.host, "items": out}))
            self.batches_sent += 1


class PlantHostsBus:
    """The plant's bus when robots run in hosts: poses go out as one batch per host (sent when
    every robot of the host has its pose of the tick, or at :meth:`flush`), commands come in from
    the hosts' batches (ids checked against the host the key names); every other topic is the
    plain :class:`~swarmrt.runtime.zbus.ZenohBus`'s."""

    def __init__(self, inner: ZenohBus, hosts: dict[str, list[str]],
                 flush_on_receive: bool = True):
        self.inner = inner
        # lockstep: a command may complete the tick and publish the next poses in the Zenoh
        # thread; real time publishes from the main thread only (complete sets, or flush())
        self.flush_on_receive = flush_on_receive
        self.hosts = hosts
        self.host_of = {rid: h for h, ids in hosts.items() for rid in ids}
        self._allowed = {h: frozenset(ids) for h, ids in hosts.items()}
        self._buf: dict[str, list[Message]] = {h: [] for h in hosts}
        self._pubs = {h: declare_publisher(inner.session, keys.host_poses(inner.run, h),
                                           inner.zopts) for h in hosts}

    def publisher(self, topic: Topic) -> None:
        if topic[0] != "pose":
            self.inner.publisher(topic)

    def publish(self, topic: Topic, msg: Message) -> None:
        if topic[0] != "pose":
            self.inner.publish(topic, msg)
            return
        h = self.host_of[topic[1]]
        buf = self._buf[h]
        buf.append(msg)
        if len(buf) >= len(self.hosts[h]):
            self._send(h)

    def _send(self, h: str) -> None:
        buf = self._buf[h]
        if buf:
            self._buf[h] = []
            self._pubs[h].put(messages.encode({"v": messages.SCHEMA_VERSION, "kind": "batch",
                                               "host": "plant", "items": buf}))

    def flush(self) -> None:
        for h in self.hosts:
            self._send(h)

    def subscribe(self, topic: Topic, handler: Handler) -> None:
        if topic != ("cmd", "*"):
            self.inner.subscribe(topic, handler)
            return
        inner = self.inner
        lock, counters, closing = inner.lock, inner.counters, inner.closing
        allowed = self._allowed
        flush = self.flush if self.flush_on_receive else (lambda: None)

        def on(sample) -> None:
            h = keys.host_of(str(sample.key_expr))
            with lock:
                if closing():
                    return
                try:
                    ids = allowed.get(h)
                    if ids is None:
                        raise BadMessage(f"a batch on the key of no host ({h})")
                    items = _decode_batch(sample.payload.to_bytes(), ids)
                except BadMessage:
                    counters["dropped_bad"] += 1
                    return
                for it in items:
                    if it["kind"] == "cmd":
                        handler(("cmd", it["id"]), it)
                flush()

        inner.subscribers.append(inner.session.declare_subscriber(
            keys.all_host_outs(inner.run), direct(on, inner.on_error)))

    def undeclare(self) -> None:
        self.inner.undeclare()


class HostProcess:
    """K robots' agents in one process (module docstring)."""

    def __init__(self, topology: Topology, host: str, run_id: str, zopts: ZenohOptions,
                 clock: str = "lockstep", stop: threading.Event | None = None,
                 base_dir: Path | None = None, membership: str = "launcher"):
        self.topology = topology
        self.hosts = host_map(topology)
        if host not in self.hosts:
            raise ValueError(f"no host {host!r} in this topology (hosts: "
                             f"{', '.join(self.hosts)})")
        self.host = host
        self.ids = self.hosts[host]
        self.run_id = keys.check_run_id(run_id)
        self.zopts = zopts
        self.clock = clock
        self.membership = membership
        self.stop = stop or threading.Event()
        links = FaultyLinks(topology)
        nbrs = links.in_neighbours()
        self.nodes = {rid: RobotNode(make_agent(topology.robot(rid), topology, base_dir), rid,
                                     nbrs[rid], links) for rid in self.ids}
        self._lock = threading.RLock()
        self._closing = False
        self.failures: list[BaseException] = []
        self.tickers: dict[str, RobotTicker] = {}
        self.counters: dict[str, Any] = {"dropped_bad": 0}  # the host's own (the edge's checks)

    def heard_hosts(self) -> list[str]:
        """Other hosts holding an in-neighbour of one of this host's robots."""
        mine = set(self.ids)
        where = {rid: h for h, ids in self.hosts.items() for rid in ids}
        out = {where[j] for rid in self.ids for j in self.nodes[rid].in_neighbours
               if j not in mine}
        return sorted(out, key=list(self.hosts).index)

    def subscriptions(self) -> list[str]:
        run = self.run_id
        return [keys.host_poses(run, self.host),
                *(keys.host_out(run, h) for h in self.heard_hosts()), keys.control(run)]

    def _on_control(self, topic: Topic, m: Message) -> None:
        if m["what"] == "stop":
            self.stop.set()
            return
        if m["what"] == "member_exit" and self.membership == "launcher":
            for t in self.tickers.values():
                if m["robot"] in t.expected:
                    t.neighbour_gone(m["robot"])
                    t.try_step()
            self.bus.flush()
            return
        self.counters["dropped_bad"] += 1

    def run(self) -> int:
        session = open_session(self.zopts)
        try:
            run = self.run_id
            fail = report_failure(f"host {self.host}", self.stop, self.failures)
            self.bus = bus = HostBus(session, run, self.host, self.zopts)
            for rid, node in self.nodes.items():
                t = self.tickers[rid] = RobotTicker(node, bus, self.clock,
                                                    stalls=stall_windows(self.topology, rid))
                t.counters.update({"pid": os.getpid(), "dropped_bad": 0, "clock": self.clock,
                                   "host": self.host})
                t.subscribe()
            zbus = ZenohBus(session, run, self.zopts, self._lock, self.counters,
                            lambda: self._closing, fail)
            self._pub_stats = {rid: declare_publisher(session, keys.stats(run, rid), self.zopts)
                               for rid in self.ids}
            lock, counters = self._lock, self.counters
            subs = []

            def batch_handler(allowed: frozenset[str]) -> Callable[[Any], None]:
                def on(sample) -> None:
                    with lock:
                        if self._closing:
                            return
                        try:
                            items = _decode_batch(sample.payload.to_bytes(), allowed)
                        except BadMessage:
                            counters["dropped_bad"] += 1
                            return
                        for it in items:
                            topic = (it["kind"], it["id"])
                            if it["kind"] != "cmd" and bus.subscribed(topic):
                                bus.deliver(topic, it)
                        bus.flush()
                return on

            own = frozenset(self.ids)
            subs.append(session.declare_subscriber(keys.host_poses(run, self.host),
                                                   direct(batch_handler(own), fail)))
            for h in self.heard_hosts():
                subs.append(session.declare_subscriber(
                    keys.host_out(run, h), direct(batch_handler(frozenset(self.hosts[h])), fail)))
            zbus.subscribe(CONTROL, self._on_control)
            tokens = [session.liveliness().declare_token(keys.alive(run, rid)) for rid in self.ids]
            try:
                self._loop()
            finally:
                self._publish_stats(final=True)
                time.sleep(LINGER_S)
                for tok in tokens:
                    tok.undeclare()
                zbus.undeclare()
                for s in subs:
                    s.undeclare()
        finally:
            session.close()
        return 1 if self.failures else 0

    def _loop(self) -> None:
        next_stats = time.monotonic() + STATS_EVERY_S
        while not self.stop.wait(MAIN_WAKE_S):
            with self._lock:
                for t in self.tickers.values():
                    t.try_step()
                self.bus.flush()
                now = time.monotonic()
                if now >= next_stats:
                    self._publish_stats(final=False)
                    next_stats = now + STATS_EVERY_S
        with self._lock:
            self._closing = True

    def _publish_stats(self, final: bool) -> None:
        for i, (rid, t) in enumerate(self.tickers.items()):
            node = self.nodes[rid]
            links = {f"{src}->{rid}": counters_to_wire(c) for src, c in node.links.items()}
            counters = dict(t.counters, links=links, final=final)
            if i == 0:  # the host's own checks, counted once (on its first robot)
                counters["dropped_bad"] = self.counters["dropped_bad"]
                counters["host_batches_sent"] = self.bus.batches_sent
            try:
                self._pub_stats[rid].put(messages.encode(
                    {"v": messages.SCHEMA_VERSION, "kind": "stats", "id": rid,
                     "counters": counters}))
            except Exception as exc:  # the session may be closing; stats are best effort
                print(f"{rid}: stats not published: {exc!r}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt host",
                                description="Run the agents of one host (K robots) on Zenoh.")
    add_common_args(p)
    p.add_argument("--host", required=True, metavar="NAME",
                   help="the host this process runs (host0, host1, …: [runtime] "
                        "robots_per_process robots each, in topology order)")
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep")
    p.add_argument("--membership", choices=["liveliness", "launcher"], default="launcher")
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    try:
        proc = HostProcess(topo, ns.host, ns.run_id, zenoh_options(ns), ns.clock, stop,
                           base_dir=Path(ns.topology).resolve().parent, membership=ns.membership)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return proc.run()


if __name__ == "__main__":
    exit_now(main())

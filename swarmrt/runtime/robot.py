"""A robot process: one agent, on Zenoh.

It subscribes to exactly what the robot may hear — its own pose from the plant and the estimate
keys of its in-neighbours (a follower not pinned to the leader never subscribes to the leader's
keys) — and publishes its estimate and its command. *When* the agent steps is the tick
protocol's business, :class:`~swarmrt.tick.robot.RobotTicker`, the same code that runs in
``swarmrt sim``: this module gives it a :class:`~swarmrt.runtime.zbus.ZenohBus` and says which
neighbours are gone — with ``--membership liveliness`` (roles started by hand) when a
neighbour's liveliness token disappears, with ``--membership launcher`` (``swarmrt up``) when
the supervisor relays the launcher's word that its process exited (``member_exit`` on the
control key; liveliness is then not watched).

Run to completion: the Zenoh thread that receives a sample decodes it, feeds the ticker and,
when the tick is complete, steps the agent and publishes — all under one lock, so the agent
code is the same single-threaded code that runs in the in-process simulator. Handing each
sample to a main thread instead cost a thread wake-up per message (~0.1 ms of CPU and of
latency on this kind of machine: docs/benchmarks.md); the main thread only publishes the
counters once a second and retries a rejoin that is still listening.

Hostile input (counted, never fatal). ``dropped_bad``: not a valid message of the expected kind,
a valid message whose ``id`` is not the robot its key names (R1's estimate on R2's key, R3's pose
on R1's pose key), or an unknown control order. ``dropped_stale``: a valid message whose tick
cannot be genuine (the ticker's rules: swarmrt.tick.robot).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from swarmrt import keys, messages
from swarmrt.agent import make_agent
from swarmrt.bus import CONTROL, Message, Topic, cmd_topic, estimate_topic
from swarmrt.faults import stall_windows
from swarmrt.linkfault import FaultyLinks, counters_to_wire
from swarmrt.node import LinkFilter, RobotNode
from swarmrt.runtime.histogram import Histogram
from swarmrt.runtime.proc import (
    add_common_args,
    exit_now,
    install_stop_handlers,
    watch_parent,
    zenoh_options,
)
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

STATS_EVERY_S = 1.0
LINGER_S = 0.05
MAIN_WAKE_S = 0.1
# a stop order before this robot has seen the run's last poses (within this many seconds of
# simulation of the end: real time may skip a pose) does not end a run: only a forger sends it
EXIT_STOPPED_EARLY = 4
STOP_MARGIN_S = 1.0


def sample_source(sample) -> str:
    """The Zenoh session a sample says it comes from: its source info's id when the publisher
    attached one, else the id in its timestamp (the publishing session's HLC with swarmrt's
    configuration; the first router's for a session that does not stamp). Neither is
    authenticated in an open swarm: a closed swarm (--secure) is what admits only the run's
    processes."""
    info = getattr(sample, "source_info", None)
    if info is not None:
        return f"Zenoh session {info.source_id.zid} (its source info)"
    if sample.timestamp is not None:
        return f"Zenoh session {sample.timestamp.get_id()} (its timestamp's id)"
    return "an unnamed Zenoh session (no source info, no timestamp)"


class RobotProcess:
    def __init__(
        self,
        topology: Topology,
        robot_id: str,
        run_id: str,
        zopts: ZenohOptions,
        clock: str = "lockstep",
        link_filter: LinkFilter | None = None,
        stop: threading.Event | None = None,
        rejoin: bool = False,
        base_dir: Path | None = None,
        membership: str = "liveliness",
    ):
        self.topology = topology
        self.id = robot_id
        self.run_id = keys.check_run_id(run_id)
        self.zopts = zopts
        self.clock = clock
        self.membership = membership
        self.stop = stop or threading.Event()
        spec = topology.robot(robot_id)
        # the network faults of the topology, applied on the receiving side exactly as in `sim`;
        # in-neighbours are every *potential* link (topology switches may bring links in)
        links = FaultyLinks(topology)
        nbrs = links.in_neighbours()[robot_id]
        # a ``file.py:Class`` agent is found relative to the topology file (as in ``sim``)
        agent = make_agent(spec, topology, base_dir)
        self.node = RobotNode(agent, robot_id, nbrs, link_filter or links)
        self.rejoin = rejoin  # restarted mid-run: initialise from what the neighbours say
        # every handler runs under this lock (Zenoh threads and the main thread); reentrant in
        # case a put ever delivers to this session's own subscribers synchronously
        self._lock = threading.RLock()
        self._closing = False
        self.failures: list[BaseException] = []  # raised in a Zenoh callback: exit 1
        # wall-clock one-way latency per in-link [ms]: arrival time − the publisher's Zenoh
        # timestamp (HLC, wall clock; zconfig turns timestamping on). Meaningful on one machine
        # (network namespaces) or clock-synchronised hosts; a measurement only, never used
        # by the control. Reported in stats links[...]["wall_latency_ms"] (p50, p99, max, mean and
        # n = estimates that reached the process, before the tick checks: the transport's count).
        self._wall_lat: dict[str, tuple[Histogram, list[float]]] = {}
        self.ticker: RobotTicker | None = None
        self.counters: dict[str, Any] = {"pid": os.getpid(), "dropped_bad": 0, "clock": clock}
        self.stopped_early: int | None = None  # the tick of a stop order before the run's end
        self._control_source = "unknown"  # the Zenoh session the last control order came from

    def subscriptions(self) -> list[str]:
        """Every key expression this robot subscribes to (liveliness keys included)."""
        run, rid = self.run_id, self.id
        subs = [keys.pose(run, rid)]
        for j in self.node.in_neighbours:
            subs.append(keys.estimate(run, j))
            if self.membership == "liveliness":
                subs.append(keys.alive(run, j))
        return [*subs, keys.control(run)]

    # -- callbacks: run to completion on the receiving Zenoh thread, under the lock --------------

    def _measure(self, topic: Topic, sample) -> None:
        if topic[0] == "control":
            self._control_source = sample_source(sample)
            return
        if topic[0] != "estimate" or sample.timestamp is None:
            return
        latency_ms = (time.time() - sample.timestamp.get_time().timestamp()) * 1e3
        lat = self._wall_lat.get(topic[1])
        if lat is None:
            lat = self._wall_lat[topic[1]] = (Histogram(0.05, 2000.0), [0.0])
        h, total = lat
        h.add(latency_ms)
        total[0] += latency_ms

    def _on_control(self, topic: Topic, m: Message) -> None:
        if self.handle_control(m):
            newest = self.ticker.newest_pose if self.ticker is not None else None
            ticks = self.topology.ticks
            margin = round(STOP_MARGIN_S / self.topology.sim.dt)
            if self.stopped_early is None and (newest is None or newest < ticks - margin):
                # said loudly (the launcher names it): the tick, and the order's sender
                self.stopped_early = -1 if newest is None else newest
                with contextlib.suppress(OSError):  # a full disk holds the log
                    print(f"robot {self.id}: a stop order at tick {self.stopped_early} of "
                          f"{ticks}, before the end of the run, from {self._control_source}",
                          flush=True)
            self.stop.set()

    def handle_control(self, m: Message) -> bool:
        """An order on the control key; True when it is ``stop``."""
        if m["what"] == "stop":
            return True
        ticker = self.ticker
        if m["what"] == "member_exit" and self.membership == "launcher" and ticker is not None:
            if m["robot"] in ticker.expected:
                ticker.neighbour_gone(m["robot"])
                ticker.try_step()  # the neighbour that exited may have been the one waited for
            return False  # the exit of a robot this one does not hear: nothing to do
        self.counters["dropped_bad"] += 1  # "stop" and "member_exit" are the only orders
        return False

    def _on_alive(self, sample) -> None:
        with self._lock:
            if not self._closing and self.ticker is not None and sample.kind == self._delete:
                self.ticker.neighbour_gone(keys.last_chunk(str(sample.key_expr)))
                self.ticker.try_step()

    # -- main loop -------------------------------------------------------------------------------

    def run(self, standby: bool = False) -> int:
        """Serve the robot until told to stop. ``standby``: a warm spare — everything is loaded
        and the session open, but the robot takes over (subscribes, declares its token, rejoins)
        only when a line arrives on standard input."""
        import zenoh

        session = open_session(self.zopts)
        try:
            if standby:
                print("standby ready", flush=True)
                if not sys.stdin.readline() or self.stop.is_set():
                    return 0
                print("taking over", flush=True)  # the log tells a spare from a robot
            run, rid = self.run_id, self.id
            self._delete = zenoh.SampleKind.DELETE
            fail = report_failure(f"robot {rid}", self.stop, self.failures)
            bus = ZenohBus(session, run, self.zopts, self._lock, self.counters,
                           lambda: self._closing, fail, self._measure)
            self.ticker = ticker = RobotTicker(self.node, bus, self.clock, rejoin=self.rejoin,
                                               stalls=stall_windows(self.topology, rid))
            ticker.counters.update(self.counters)
            self.counters = bus.counters = ticker.counters
            # publishers first: a sample may be handled (and the agent step) as soon as its
            # subscriber is declared
            bus.publisher(estimate_topic(rid))
            bus.publisher(cmd_topic(rid))
            self._pub_stats = declare_publisher(session, keys.stats(run, rid), self.zopts)
            ticker.subscribe()
            bus.subscribe(CONTROL, self._on_control)
            lsubs = []
            if self.membership == "liveliness":
                lsubs = [session.liveliness().declare_subscriber(
                    keys.alive(run, j), direct(self._on_alive, fail))
                    for j in self.node.in_neighbours]
            token = session.liveliness().declare_token(keys.alive(run, rid))
            try:
                self._loop()
            finally:
                self._publish_stats(final=True)
                time.sleep(LINGER_S)  # let the final counters leave before the session closes
                token.undeclare()
                bus.undeclare()
                for s in lsubs:
                    s.undeclare()
        finally:
            session.close()
        if self.failures:
            return 1
        # for `swarmrt up` (membership launcher), which knows whether the run had ended; a
        # robot started by hand says it in its log only (the plant's start timeout, a stall and
        # an interrupted supervisor stop robots early too, and no launcher tells them apart)
        early = self.stopped_early is not None and self.membership == "launcher"
        return EXIT_STOPPED_EARLY if early else 0

    def _loop(self) -> None:
        """Samples are handled by the Zenoh threads (see the module docstring); this thread
        publishes the counters and retries a step that waits for time (a rejoin listening)."""
        assert self.ticker is not None
        next_stats = time.monotonic() + STATS_EVERY_S
        sim = self.topology.sim
        # real time: the pose watchdog ([sim] pose_timeout_ticks of wall time without a pose
        # commands (0, 0)) is checked four times per timeout
        pose_timeout = sim.pose_timeout_ticks * sim.dt
        realtime = self.clock == "realtime"
        wake = min(MAIN_WAKE_S, pose_timeout / 4) if realtime else MAIN_WAKE_S
        while not self.stop.wait(wake):
            with self._lock:
                self.ticker.try_step()
                now = time.monotonic()
                if realtime:
                    self.ticker.pose_watchdog(pose_timeout, self.topology.ticks, now)
                if now >= next_stats:
                    self._publish_stats(final=False)
                    next_stats = now + STATS_EVERY_S
        with self._lock:
            self._closing = True  # samples still arriving are ignored from now on

    def _publish_stats(self, final: bool) -> None:
        links = {f"{src}->{self.id}": counters_to_wire(c) for src, c in self.node.links.items()}
        for src, (h, total) in self._wall_lat.items():
            if f"{src}->{self.id}" in links:
                links[f"{src}->{self.id}"]["wall_latency_ms"] = dict(
                    h.percentiles(), mean=total[0] / h.n, n=h.n)
        counters = dict(self.counters, links=links, final=final)
        try:
            self._pub_stats.put(
                messages.encode(
                    {"v": messages.SCHEMA_VERSION, "kind": "stats", "id": self.id,
                     "counters": counters}
                )
            )
        except Exception as exc:  # the session may already be closing; stats are best effort
            print(f"{self.id}: stats not published: {exc!r}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt agent", description="Run one robot's agent on Zenoh.")
    add_common_args(p)
    p.add_argument("--robot", required=True, metavar="ID", help="the robot this process runs")
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="the run's clock; the same for every role (default lockstep)")
    p.add_argument("--rejoin", action="store_true",
                   help="restarted mid-run: initialise the estimate from the neighbours")
    p.add_argument("--standby", action="store_true",
                   help="a warm spare: load, then wait for a line on stdin to take over (rejoins)")
    p.add_argument("--membership", choices=["liveliness", "launcher"], default="liveliness",
                   help="who says a neighbour's process is gone: its liveliness token (default), "
                        "or the launcher that started it (swarmrt up), relayed by the supervisor")
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    if ns.robot not in topo.robot_ids:
        print(f"error: robot {ns.robot!r} is not in {ns.topology}", file=sys.stderr)
        return 2
    proc = RobotProcess(topo, ns.robot, ns.run_id, zenoh_options(ns), ns.clock, stop=stop,
                        rejoin=ns.rejoin or ns.standby, base_dir=Path(ns.topology).resolve().parent,
                        membership=ns.membership)
    return proc.run(standby=ns.standby)


if __name__ == "__main__":
    exit_now(main())

"""A robot process: one agent, on Zenoh.

It subscribes to exactly what the robot may hear — its own pose from the plant and the estimate
keys of its in-neighbours (a follower not pinned to the leader never subscribes to the leader's
keys) — and publishes its estimate and its command.

Run to completion: the Zenoh thread that receives a sample decodes it, feeds the
:class:`~swarmrt.node.RobotNode` and, when the tick is complete, steps the agent and publishes —
all under one lock, so the agent code is the same single-threaded code that runs in the
in-process simulator. Handing each sample to a main thread instead cost a thread wake-up per
message (~0.1 ms of CPU and of latency on this kind of machine: docs/benchmarks.md); the main
thread only publishes the counters once a second and retries a rejoin that is still listening.

Lockstep: on ``pose(k)`` the robot waits until every expected in-neighbour's message of tick
k−1 has arrived, then steps. A neighbour whose liveliness token disappears is no longer
expected (and what it said is forgotten) until it speaks again; a restarted robot (``--rejoin``,
``--standby``) expects only the neighbours it has heard since it joined. Real time: the robot
steps as soon as ``pose(k)`` arrives, with the latest messages delivered; a repeated pose of
tick 0 (the plant asks again when the answer did not come) is answered with the same command.

Hostile input (counted, never fatal). ``dropped_bad``: not a valid message of the expected kind,
a valid message whose ``id`` is not the robot its key names (R1's estimate on R2's key, R3's pose
on R1's pose key), or an unknown control order. ``dropped_stale``: a valid message whose tick
cannot be genuine — at most one message per (source, tick) is accepted, the first, so a
duplicate or older tick is dropped; so is an estimate more than one tick ahead of the newest
pose this robot has seen (a neighbour can be at most one tick ahead: the plant does not publish
pose k+1 before this robot's command of k) and, in lockstep, a pose other than the next tick.
What these rules cannot catch is a forger that sends the right id and the right tick before the
genuine sender (or, before this robot's first pose, any tick): only authenticated sessions (TLS,
access control) can.
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

from swarmrt import keys, messages
from swarmrt.agent import make_agent
from swarmrt.linkfault import FaultyLinks, counters_to_wire
from swarmrt.messages import BadMessage
from swarmrt.node import LinkFilter, RobotNode
from swarmrt.runtime.histogram import Histogram
from swarmrt.runtime.proc import (
    add_common_args,
    install_stop_handlers,
    watch_parent,
    zenoh_options,
)
from swarmrt.runtime.zconfig import (
    ZenohOptions,
    declare_publisher,
    direct,
    open_session,
    report_failure,
)
from swarmrt.topology import Topology, load_topology

STATS_EVERY_S = 1.0
LINGER_S = 0.05
MAIN_WAKE_S = 0.1
REJOIN_WAIT_S = 1.0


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
    ):
        self.topology = topology
        self.id = robot_id
        self.run_id = keys.check_run_id(run_id)
        self.zopts = zopts
        self.clock = clock
        self.stop = stop or threading.Event()
        spec = topology.robot(robot_id)
        # the network faults of the topology, applied on the receiving side exactly as in `sim`;
        # in-neighbours are every *potential* link (topology switches may bring links in)
        links = FaultyLinks(topology)
        nbrs = links.in_neighbours()[robot_id]
        # a ``file.py:Class`` agent is found relative to the topology file (as in ``sim``)
        agent = make_agent(spec, topology, base_dir)
        self.node = RobotNode(agent, robot_id, nbrs, link_filter or links)
        # a restarted robot waits only for in-neighbours it has heard since it joined: one that
        # died before it subscribed (no liveliness event will come) would block it for good
        self.expected: dict[str, bool] = dict.fromkeys(nbrs, not rejoin)
        # every handler runs under this lock (Zenoh threads and the main thread); reentrant in
        # case a put ever delivers to this session's own subscribers synchronously
        self._lock = threading.RLock()
        self._closing = False
        self.failures: list[BaseException] = []  # raised in a Zenoh callback: exit 1
        self.counters: dict[str, Any] = {
            "pid": os.getpid(),
            "sent": 0,
            "received": 0,
            "dropped_bad": 0,
            "dropped_stale": 0,
            "ticks": 0,
            "answered_again": 0,
        }
        self._first_cmd: bytes | None = None  # the answer to tick 0 (real time may ask again)
        self._pending_pose: tuple[int, float, tuple[float, float, float]] | None = None
        self._last_k = -1
        self._pose_k: int | None = None  # newest pose tick accepted
        self._est_k: dict[str, int] = {}  # per in-neighbour: newest estimate tick accepted
        # wall-clock one-way latency per in-link [ms]: arrival time − the publisher's Zenoh
        # timestamp (HLC, wall clock; zconfig turns timestamping on). Meaningful on one machine
        # (network namespaces) or clock-synchronised hosts; a measurement only, never used
        # by the control. Reported in stats links[...]["wall_latency_ms"] (p50, p99, max, mean and
        # n = estimates that reached the process, before the tick checks: the transport's count).
        self._wall_lat: dict[str, tuple[Histogram, list[float]]] = {}
        self._started = False
        self.rejoin = rejoin  # restarted mid-run: initialise from what the neighbours say
        self._heard: dict[str, tuple[float, ...]] = {}
        self._born = time.monotonic()

    def subscriptions(self) -> list[str]:
        """Every key expression this robot subscribes to (liveliness keys included)."""
        run, rid = self.run_id, self.id
        subs = [keys.pose(run, rid)]
        for j in self.node.in_neighbours:
            subs += [keys.estimate(run, j), keys.alive(run, j)]
        return [*subs, keys.control(run)]

    # -- callbacks: run to completion on the receiving Zenoh thread ------------------------------

    def _deliver(self, handle, *args) -> None:
        """Handle one sample and step if the tick is now complete (a pose, the last estimate
        awaited, or the token of the neighbour it was waiting for going away)."""
        with self._lock:
            if not self._closing:
                handle(*args)
                self._try_step()

    def _on_pose(self, sample) -> None:
        self._deliver(self._handle_pose, sample.payload.to_bytes())

    def _on_estimate(self, sample) -> None:
        ts = sample.timestamp
        lat = None if ts is None else (time.time() - ts.get_time().timestamp()) * 1e3
        self._deliver(self._handle_estimate, str(sample.key_expr), sample.payload.to_bytes(), lat)

    def _on_alive(self, sample) -> None:
        self._deliver(self._handle_alive, keys.last_chunk(str(sample.key_expr)), sample.kind)

    def _on_control(self, sample) -> None:
        data = sample.payload.to_bytes()
        with self._lock:
            if self._handle_control(data):
                self.stop.set()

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
                self._born = time.monotonic()
            run, rid = self.run_id, self.id
            # publishers first: a sample may be handled (and the agent step) as soon as its
            # subscriber is declared
            self._pub_est = declare_publisher(session, keys.estimate(run, rid), self.zopts)
            self._pub_cmd = declare_publisher(session, keys.cmd(run, rid), self.zopts)
            self._pub_stats = declare_publisher(session, keys.stats(run, rid), self.zopts)
            self._delete = zenoh.SampleKind.DELETE
            fail = report_failure(f"robot {rid}", self.stop, self.failures)
            subs = []
            for key in self.subscriptions():
                if key == keys.pose(run, rid):
                    subs.append(session.declare_subscriber(key, direct(self._on_pose, fail)))
                elif key == keys.control(run):
                    subs.append(session.declare_subscriber(key, direct(self._on_control, fail)))
                elif key.endswith("/estimate"):
                    subs.append(session.declare_subscriber(key, direct(self._on_estimate, fail)))
                else:
                    subs.append(session.liveliness().declare_subscriber(
                        key, direct(self._on_alive, fail)))
            token = session.liveliness().declare_token(keys.alive(run, rid))
            try:
                self._loop()
            finally:
                self._publish_stats(final=True)
                time.sleep(LINGER_S)  # let the final counters leave before the session closes
                token.undeclare()
                for s in subs:
                    s.undeclare()
        finally:
            session.close()
        return 1 if self.failures else 0

    def _loop(self) -> None:
        """Samples are handled by the Zenoh threads (see the module docstring); this thread
        publishes the counters and retries a step that waits for time (a rejoin listening)."""
        next_stats = time.monotonic() + STATS_EVERY_S
        while not self.stop.wait(MAIN_WAKE_S):
            with self._lock:
                self._try_step()
                now = time.monotonic()
                if now >= next_stats:
                    self._publish_stats(final=False)
                    next_stats = now + STATS_EVERY_S
        with self._lock:
            self._closing = True  # samples still arriving are ignored from now on

    def _handle_pose(self, payload: bytes) -> None:
        try:
            m = messages.decode(payload, "pose")
        except BadMessage:
            self.counters["dropped_bad"] += 1
            return
        if m["id"] != self.id:  # another robot's pose on this robot's key
            self.counters["dropped_bad"] += 1
            return
        k, newest = m["k"], self._pose_k
        if k == 0 == self._last_k and self.clock == "realtime":  # _first_cmd is set
            # the real-time plant repeats tick 0 until it has this robot's answer: the answer
            # was lost, send it again (the same command: the agent does not step twice)
            self._pub_cmd.put(self._first_cmd)
            self.counters["answered_again"] += 1
            return
        if newest is not None and (k <= newest or (self.clock == "lockstep" and k != newest + 1)):
            self.counters["dropped_stale"] += 1
            return
        self.counters["received"] += 1
        self._pose_k = k
        self._pending_pose = (k, m["t"], m["pose"])

    def _handle_estimate(self, key: str, payload: bytes, latency_ms: float | None = None) -> None:
        try:
            m = messages.decode(payload, "estimate")
        except BadMessage:
            self.counters["dropped_bad"] += 1
            return
        src = keys.robot_of(key)
        if m["id"] != src:  # a valid message on the wrong key
            self.counters["dropped_bad"] += 1
            return
        if latency_ms is not None:  # every estimate that reached this process, whatever its tick
            lat = self._wall_lat.get(src)
            if lat is None:
                lat = self._wall_lat[src] = (Histogram(0.05, 2000.0), [0.0])
            h, total = lat
            h.add(latency_ms)
            total[0] += latency_ms
        k, last = m["k"], self._est_k.get(src)
        if (last is not None and k <= last) or (self._pose_k is not None and k > self._pose_k + 1):
            self.counters["dropped_stale"] += 1  # a duplicate, an old tick or one from the future
            return
        self.counters["received"] += 1
        self._heard[src] = m["z"]
        if self.node.receive(src, k, m["z"]):
            self._est_k[src] = k
            self.expected[src] = True

    def _handle_alive(self, src: str, kind) -> None:
        if kind == self._delete:
            self.expected[src] = False
            self.node.forget(src)
            self._est_k.pop(src, None)  # a restarted process may repeat the ticks it joins at

    def _handle_control(self, payload: bytes) -> bool:
        try:
            m = messages.decode(payload, "event")
        except BadMessage:
            self.counters["dropped_bad"] += 1
            return False
        if m["what"] == "stop":
            return True
        self.counters["dropped_bad"] += 1  # "stop" is the only order
        return False

    def _try_step(self) -> None:
        pend = self._pending_pose
        if pend is None:
            return
        k, t, pose = pend
        first = not self._started
        if first:
            if self.rejoin:
                # a restarted robot listens (up to REJOIN_WAIT_S) before it speaks again
                if not self._heard and time.monotonic() - self._born < REJOIN_WAIT_S:
                    return
                z0 = self.node.agent.rejoin(pose, self._heard)
            else:
                # tick −1: every robot publishes its initial message when the run starts (a
                # robot that joins late publishes it as tick k−1 of the first tick it sees)
                z0 = self.node.agent.initial_message(pose)
            self._started = True
            self._pub_est.put(messages.estimate(self.id, k - 1, z0))
            self.counters["sent"] += 1
        # a late joiner cannot wait for messages of k−1: they were sent before it subscribed
        if self.clock == "lockstep" and not (first and k > 0):
            expected = [j for j, e in self.expected.items() if e]
            if self.node.missing(k, expected):
                return
        out = self.node.step(k, t, pose)
        self._pending_pose = None
        self._last_k = k
        self._pub_est.put(messages.estimate(self.id, k, out.publish))
        cmd = messages.cmd(self.id, k, out.cmd, out.diag)
        if k == 0:
            self._first_cmd = cmd
        self._pub_cmd.put(cmd)
        self.counters["sent"] += 2
        self.counters["ticks"] += 1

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
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    if ns.robot not in topo.robot_ids:
        print(f"error: robot {ns.robot!r} is not in {ns.topology}", file=sys.stderr)
        return 2
    proc = RobotProcess(topo, ns.robot, ns.run_id, zenoh_options(ns), ns.clock, stop=stop,
                        rejoin=ns.rejoin or ns.standby, base_dir=Path(ns.topology).resolve().parent)
    return proc.run(standby=ns.standby)


if __name__ == "__main__":
    sys.exit(main())

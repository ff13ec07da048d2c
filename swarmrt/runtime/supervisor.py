"""The supervisor process: owns the run on the bus.

It watches every process's liveliness token, collects their counters, announces the end of the
run to the robots, and writes ``summary.json`` from the plant's record and the counters. It
publishes an ``event`` for every process that appears or disappears.

Membership (``--membership launcher``, as ``swarmrt up`` starts it): the launcher, which knows
its children's pids, writes a line ``exit ROBOT PID PLANNED HOW…`` to this process's standard
input when a robot process has exited; the supervisor relays it to plant and robots as a
``member_exit`` order on the control key (the one key every robot hears) and records an
unplanned loss: the summary then says ``"degraded": true`` with ``lost`` = who, how, at which
tick and how many ticks it missed.

Hostile input (counted, never fatal): ``dropped_bad`` — not a valid message, a valid message of
another kind than its key carries, stats whose ``id`` is not the process its key names (or no
process that publishes stats: a robot or the plant) or whose counters cannot be written to
``summary.json`` (NaN, bytes), a clock tick beyond the run;
``dropped_stale`` — a clock tick not after the last one.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import sys
import threading
import time
from pathlib import Path
from typing import Any

from swarmrt import keys, messages
from swarmrt.chaos import crash_schedule
from swarmrt.linkfault import FaultyLinks, fault_summary, sum_link_counters
from swarmrt.messages import BadMessage
from swarmrt.recorder import TIMESERIES
from swarmrt.run import RUN_INFO, SUMMARY, build_summary, write_json_atomic, write_run_start
from swarmrt.runtime.proc import (
    add_common_args,
    exit_now,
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

FINAL_STATS_WAIT_S = 1.5


def _json_safe(value: Any) -> bool:
    """True when ``value`` can go into summary.json as it is (strict JSON: no NaN, no bytes)."""
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError, RecursionError):
        return False
    return True


def _by_source(conflicts: dict[str, dict[str, int]]) -> dict[str, int]:
    total: dict[str, int] = {}
    for per_src in conflicts.values():
        for src, n in per_src.items():
            total[src] = total.get(src, 0) + n
    return total


class SupervisorProcess:
    def __init__(
        self,
        topology: Topology,
        topology_path: Path | None,
        run_id: str,
        run_dir: Path,
        zopts: ZenohOptions,
        clock: str = "lockstep",
        stop: threading.Event | None = None,
        membership: str = "liveliness",
    ):
        self.topology = topology
        self.membership = membership
        self.lost: list[dict[str, Any]] = []  # robots whose process died without a planned restart
        self.topology_path = topology_path
        self.run_id = keys.check_run_id(run_id)
        self.run_dir = Path(run_dir)
        self.zopts = zopts
        self.clock = clock
        self.stop = stop or threading.Event()
        self.q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.stats: dict[str, dict[str, Any]] = {}
        self.alive: set[str] = set()
        self.events: list[dict[str, Any]] = []
        self.counters = {"pid": os.getpid(), "dropped_bad": 0, "dropped_stale": 0}
        self.stat_sources = {*topology.robot_ids, "plant"}  # the processes that publish stats
        self.stats_by_pid: dict[tuple[str, int], dict[str, Any]] = {}
        self.crashes: list[dict[str, Any]] = []
        self.ordered: dict[str, float] = {}  # robot → sim time its crash was ordered
        self.crashed: dict[str, float] = {}  # robot → wall (monotonic) time its token went
        self.restarts: list[dict[str, Any]] = []
        # crash faults and the expanded chaos faults (swarmrt.chaos), in time order
        self.pending_crashes = crash_schedule(topology)
        self.down_for_good: set[str] = set()  # crashed without restart
        self.last_k = -1
        self.first_tick_at: float | None = None
        self.last_t = 0.0
        self._lock = threading.RLock()  # the clock's Zenoh thread and the main thread
        self._pub_event = None
        self.failures: list[BaseException] = []  # raised in a Zenoh callback

    def _on_clock(self, sample) -> None:
        key, data = str(sample.key_expr), sample.payload.to_bytes()
        with self._lock:
            self._handle("clock", key, data, sample.kind, None, None)
            if self.pending_crashes:  # _pub_event is declared before this subscriber
                self._crash_orders(self._pub_event)

    def _on(self, kind: str):
        def cb(sample) -> None:
            self.q.put((kind, (str(sample.key_expr), sample.payload.to_bytes(), sample.kind)))

        return cb

    def run(self) -> int:
        import zenoh

        delete = zenoh.SampleKind.DELETE
        session = open_session(self.zopts)
        try:
            run = self.run_id
            pub_control = declare_publisher(session, keys.control(run), self.zopts)
            pub_event = self._pub_event = declare_publisher(session, keys.event(run), self.zopts)
            subs = [
                session.liveliness().declare_subscriber(keys.all_alive(run), self._on("alive"),
                                                        history=True),
                session.declare_subscriber(keys.all_stats(run), self._on("stats")),
                session.declare_subscriber(keys.event(run), self._on("event")),
                # the clock comes every tick: handled on the Zenoh thread, no hand-over
                session.declare_subscriber(
                    keys.clock(run), direct(self._on_clock, report_failure(
                        "supervisor", self.stop, self.failures))),
            ]
            topo_json = json.dumps(self.topology.model_dump(mode="json"))
            # monitors ask for the topology as run (after --set and --fault)
            subs.append(session.declare_queryable(
                keys.topology(run), lambda q: q.reply(keys.topology(run), topo_json)))
            token = session.liveliness().declare_token(keys.alive(run, "supervisor"))
            if self.membership == "launcher":
                threading.Thread(target=self._relay_exits, args=(pub_control,),
                                 name="member-exits", daemon=True).start()
            end: dict[str, Any] | None = None
            try:
                end = self._loop(delete, pub_event)
                pub_control.put(self._event_bytes("stop", None, {}))
                self._collect_final_stats(delete, end)
                self._write_summary(end)
            finally:
                token.undeclare()
                for s in subs:
                    s.undeclare()
        finally:
            session.close()
        return 0

    def _relay_exits(self, pub_control) -> None:
        """The launcher's word on its children (standard input), relayed as ``member_exit``."""
        for line in sys.stdin:
            parts = line.split(maxsplit=4)
            if len(parts) < 4 or parts[0] != "exit" or parts[1] not in self.topology.robot_ids:
                continue
            robot, pid, planned = parts[1], int(parts[2]), parts[3] == "1"
            how = parts[4].strip() if len(parts) > 4 else "exited"
            with self._lock:
                if not planned:
                    self.lost.append({"robot": robot, "pid": pid, "how": how, "t": self.last_t,
                                      "tick": max(0, self.last_k)})
                pub_control.put(self._event_bytes(
                    "member_exit", robot, {"pid": pid, "planned": planned, "how": how}))

    def _event_bytes(self, what: str, robot: str | None, detail: dict) -> bytes:
        return messages.encode({"v": messages.SCHEMA_VERSION, "kind": "event", "t": self.last_t,
                                "what": what, "robot": robot, "detail": detail})

    def _handle(self, kind: str, key: str, payload: bytes, sample_kind, delete,
                pub_event) -> dict | None:
        if kind == "alive":
            proc = keys.last_chunk(key)
            self._crash_bookkeeping(proc, lost=sample_kind == delete)
            if sample_kind == delete:
                self.alive.discard(proc)
                ev = {"t": self.last_t, "what": "process_lost", "robot": proc}
            else:
                self.alive.add(proc)
                ev = {"t": self.last_t, "what": "process_up", "robot": proc}
            self.events.append(ev)
            if pub_event is not None:
                pub_event.put(self._event_bytes(ev["what"], proc, {}))
            return None
        try:
            m = messages.decode(payload)
        except BadMessage:
            self.counters["dropped_bad"] += 1
            return None
        if m["kind"] != kind:  # a valid message on a key of another kind
            self.counters["dropped_bad"] += 1
        elif kind == "stats":
            if (m["id"] != keys.last_chunk(key) or m["id"] not in self.stat_sources
                    or not _json_safe(m["counters"])):
                self.counters["dropped_bad"] += 1
            else:
                self.stats[m["id"]] = m["counters"]
                pid = m["counters"].get("pid")
                if isinstance(pid, int):
                    self.stats_by_pid[(m["id"], pid)] = m["counters"]
        elif kind == "clock":
            if m["k"] > self.topology.ticks:
                self.counters["dropped_bad"] += 1
            elif m["k"] <= self.last_k:
                self.counters["dropped_stale"] += 1
            else:
                if self.first_tick_at is None:
                    self.first_tick_at = time.perf_counter()
                self.last_k, self.last_t = m["k"], m["t"]
        elif kind == "event" and m["what"] == "run_end":
            return m
        return None

    def _crash_bookkeeping(self, proc: str, lost: bool) -> None:
        """A robot ordered to crash: its token going is the crash, coming back the restart."""
        now = time.monotonic()
        if lost and proc in self.ordered:
            self.ordered.pop(proc)
            self.crashed[proc] = now
            self.crashes.append({"t": self.last_t, "robot": proc})
        elif not lost and proc in self.crashed:
            down = self.crashed.pop(proc)
            self.restarts.append({"t": self.last_t, "robot": proc, "down_wall_s": now - down})

    def _crash_orders(self, pub_event) -> None:
        """The fault schedule's crashes are due at sim time ``at``: order them (``up`` kills)."""
        due = [f for f in self.pending_crashes if f.at <= self.last_t]
        for f in due:
            if f.robot in self.down_for_good:  # crashed before without restart: nothing to kill
                self.pending_crashes.remove(f)
                continue
            if f.robot in self.ordered or f.robot in self.crashed:
                continue  # still down from its last crash: this one waits until it is back
            self.pending_crashes.remove(f)
            if not f.restart:
                self.down_for_good.add(f.robot)
            self.ordered[f.robot] = self.last_t
            pub_event.put(self._event_bytes(
                "crash_order", f.robot,
                {"restart": bool(f.restart), "restart_after": f.restart_after}))

    def _loop(self, delete, pub_event) -> dict | None:
        while not self.stop.is_set():
            try:
                kind, (key, payload, sk) = self.q.get(timeout=0.2)
            except queue.Empty:
                continue
            with self._lock:
                end = self._handle(kind, key, payload, sk, delete, pub_event)
            if end is not None:
                self.end_at = time.perf_counter()
                return end
        self.end_at = time.perf_counter()
        return None

    def _collect_final_stats(self, delete, end: dict | None = None) -> None:
        deadline = time.monotonic() + FINAL_STATS_WAIT_S
        # not those the plant waited for in vain (a stall): they are silent
        silent = set((end or {}).get("detail", {}).get("waiting") or [])
        robots = set(self.topology.robot_ids) - silent - {x["robot"] for x in self.lost}
        while time.monotonic() < deadline:
            waiting = [r for r in robots & self.alive if not self.stats.get(r, {}).get("final")]
            if not waiting:
                return
            try:
                kind, (key, payload, sk) = self.q.get(timeout=0.05)
            except queue.Empty:
                continue
            with self._lock:
                self._handle(kind, key, payload, sk, delete, None)

    def _link_counters(self):
        """Every robot's incoming-link counters, summed over its process instances (a crashed
        process counts with its last report, at most a second old)."""
        return sum_link_counters(self.stats_by_pid)

    def _conflicts(self) -> dict[str, dict[str, int]]:
        """Receiver → source → second messages of a tick that differed from the first (the
        tick protocol keeps the first), summed over each process's instances."""
        out: dict[str, dict[str, int]] = {}
        for (proc, _), c in sorted(self.stats_by_pid.items()):
            got = c.get("conflicts")
            if not isinstance(got, dict):
                continue
            for src, n in got.items():
                if isinstance(n, int) and n > 0:
                    mine = out.setdefault(proc, {})
                    mine[str(src)] = mine.get(str(src), 0) + n
        return out

    def _lost_report(self, plant: dict[str, Any]) -> list[dict[str, Any]]:
        """Each unplanned loss with the plant's word on it: the first tick recorded without the
        robot and how many ticks were recorded without it."""
        lost_at = plant.get("lost_at_tick") or {}
        absent = plant.get("absent_ticks_by_robot") or {}
        out = []
        for x in self.lost:
            r = dict(x)
            if isinstance(lost_at.get(x["robot"]), int):
                r["tick"] = lost_at[x["robot"]]
                r["t"] = r["tick"] * self.topology.sim.dt
            r["missed_ticks"] = absent.get(x["robot"])
            out.append(r)
        return out

    def _write_summary(self, end: dict | None) -> None:
        if not (self.run_dir / TIMESERIES).exists():
            return
        complete = bool(end and end["detail"].get("complete"))
        reason = (end or {}).get("detail", {}).get("reason")
        wall = (self.end_at - self.first_tick_at) if self.first_tick_at else None
        plant = self.stats.get("plant", {})
        faults = fault_summary(
            self.topology, self._link_counters(), FaultyLinks(self.topology),
            crashes=self.crashes, restarts=self.restarts,
            disturbances=plant.get("disturbances") or [],
        )
        extra: dict[str, Any] = {
            "faults": faults,
            "run_id": self.run_id,
            # every process's counters, the supervisor's own included
            "processes": {**dict(sorted(self.stats.items())), "supervisor": dict(self.counters)},
            "pids": {r: self.stats.get(r, {}).get("pid") for r in self.topology.robot_ids},
            "events": self.events,
            "degraded": bool(self.lost),
            "lost": self._lost_report(plant),
        }
        if self.clock == "lockstep":
            # estimates that never arrived (swarmrt.tick.robot): the record is not sim's
            gaps = sum(int(c.get("gaps") or 0) for (proc, _), c in self.stats_by_pid.items()
                       if proc in self.topology.robot_ids)
            extra["lockstep_gaps"] = gaps
            if gaps and not reason:
                reason = (f"lockstep: {gaps} estimate message(s) never arrived (lost in "
                          "transit): this record is not the simulator's")
        conflicts = self._conflicts()
        extra["conflicts"] = conflicts
        if conflicts and not reason:
            n = sum(sum(c.values()) for c in conflicts.values())
            who = ", ".join(f"{src} ({n_src})" for src, n_src in
                            sorted(_by_source(conflicts).items()))
            reason = (f"forgery: {n} message(s) contradicted the first of their tick (conflicts "
                      f"from {who}): someone else publishes on this run's keys (--secure)")
        # every role must run the same clock: the plant's is the one the record was made with
        clock = plant.get("clock") or self.clock
        clocks = {proc: c.get("clock") for proc, c in self.stats.items() if c.get("clock")}
        odd = sorted(f"{proc} {c}" for proc, c in clocks.items() if c != self.clock)
        if odd and not reason:
            reason = (f"the roles disagree on --clock (supervisor {self.clock}; {', '.join(odd)}): "
                      "start every role with the same --clock")
        if reason:
            extra["error"] = reason
        if self.clock == "realtime":
            extra["realtime"] = {
                "deadline_misses": plant.get("deadline_misses"),
                "deadline_miss_rate": plant.get("deadline_miss_rate"),
                "tick_jitter_ms": plant.get("tick_jitter_ms"),
                "cmd_latency_ms": plant.get("cmd_latency_ms"),
                # the cmd_vel watchdog's stops, the clock's slips, the robots' pose
                # timeouts (and the largest delay from a robot's last pose to its (0, 0))
                "watchdog_stops": plant.get("watchdog_stops"),
                "clock_slips": plant.get("clock_slips"),
                "slipped_s": plant.get("slipped_s"),
                "pose_timeouts": sum(int(self.stats.get(r, {}).get("pose_timeouts") or 0)
                                     for r in self.topology.robot_ids),
            }
        summary = build_summary(self.run_dir, self.topology, self.topology_path, mode="up",
                                clock=clock, wall_time_s=wall, complete=complete, extra=extra)
        write_json_atomic(self.run_dir / SUMMARY, summary)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt supervisor",
                                description="Supervise a swarm run on Zenoh.")
    add_common_args(p)
    p.add_argument("--run-dir", type=Path, required=True, metavar="DIR",
                   help="run folder: summary.json (and, with the plant, timeseries.csv)")
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="the run's clock; the same for every role (default lockstep)")
    p.add_argument("--membership", choices=["liveliness", "launcher"], default="liveliness",
                   help="launcher: relay the launcher's exit lines (standard input) to the run")
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    if not (ns.run_dir / RUN_INFO).exists():  # started by hand, not by `swarmrt up`: for summarize
        write_run_start(ns.run_dir, topo, ns.topology, mode="up", clock=ns.clock,
                        overrides=ns.overrides, run_id=ns.run_id)
    proc = SupervisorProcess(topo, ns.topology, ns.run_id, ns.run_dir, zenoh_options(ns), ns.clock,
                             stop, membership=ns.membership)
    return proc.run()


if __name__ == "__main__":
    exit_now(main())

"""The plant process: owns the kinematics, the clock and the record.

Lockstep (default): publish every robot's pose of tick k, wait until every expected robot has
sent its command of tick k, record the row, integrate, go on — deterministic and as fast as the
swarm answers. Real time: tick on wall time at 1/dt, from the moment every robot has answered
tick 0 (its pose is published again every 0.2 s to a robot that has not: on a lossy link the
pose or the answer may be lost); a command of tick k that has not arrived when tick k+1 is due
is a *deadline miss*, and the plant holds the robot's last command.

Expected robots: all of them at the start (the plant waits for every robot's liveliness token
and the supervisor's before tick 0, up to ``--start-timeout`` seconds, then fails naming who is
missing); a robot whose
token disappears is no longer waited for and its command becomes (0, 0) (a motor watchdog); a
robot that sends a command again is expected again from then on.

Hostile input (counted, never fatal): ``dropped_bad`` — not a valid cmd message, or a cmd whose
``id`` is not the robot its key names (or no robot of the run); ``dropped_stale`` — a valid cmd
of a tick other than the one being waited for (lockstep), a second cmd of a robot for the same
tick (the first one counts), or a tick the plant has not published yet (real time).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import queue
import sys
import threading
import time
from pathlib import Path
from typing import Any

from swarmrt import keys, messages
from swarmrt.agent import Output
from swarmrt.messages import BadMessage
from swarmrt.plant import Plant
from swarmrt.recorder import Recorder, diag_keys_by_robot
from swarmrt.runtime.histogram import Histogram
from swarmrt.runtime.proc import add_common_args, install_stop_handlers, watch_parent, zenoh_options
from swarmrt.runtime.zconfig import (
    ZenohOptions,
    declare_publisher,
    direct,
    open_session,
    report_failure,
    unreliable_links,
)
from swarmrt.topology import Topology, load_topology

EXIT_START_TIMEOUT = 3
FIRST_POSE_RESEND_S = 0.2  # real time: tick 0's pose again to a robot that has not answered it
SUPERVISOR = "supervisor"  # its liveliness token's name (keys.alive(run, "supervisor"))


class PlantProcess:
    def __init__(
        self,
        topology: Topology,
        run_id: str,
        run_dir: Path,
        zopts: ZenohOptions,
        clock: str = "lockstep",
        start_timeout: float = 30.0,
        stop: threading.Event | None = None,
        base_dir: Path | None = None,
    ):
        self.topology = topology
        self.base_dir = base_dir  # where ``file.py:Class`` agents are found (the topology's folder)
        self.run_id = keys.check_run_id(run_id)
        self.run_dir = Path(run_dir)
        self.zopts = zopts
        self.clock = clock
        self.start_timeout = start_timeout
        self.stop = stop or threading.Event()
        self.ids = topology.robot_ids
        self.plant = Plant(topology)
        self.q: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.alive: set[str] = set()
        self.supervisor_up = False
        self.expected: set[str] = set()
        self.counters: dict[str, Any] = {
            "pid": os.getpid(),
            "ticks": 0,
            "received": 0,
            "dropped_bad": 0,
            "dropped_stale": 0,
            "deadline_misses": 0,
            "deadline_misses_by_robot": dict.fromkeys(self.ids, 0),
            "first_pose_resent": 0,
        }
        # bounded memory and constant cost over hours of real time (see runtime/histogram.py)
        self.tick_jitter_ms = Histogram()
        self.cmd_latency_ms = Histogram()
        # lockstep (see _run_lockstep): Zenoh threads and the main thread hold this lock while
        # they touch the tick's state
        self._lock = threading.RLock()
        self._lockstep = False
        self._closing = False
        self._finished = threading.Event()
        self.failures: list[BaseException] = []  # raised in a Zenoh callback: exit 1

    def _on_cmd(self, sample) -> None:
        at = time.perf_counter()
        key, data = str(sample.key_expr), sample.payload.to_bytes()
        if self._lockstep:
            with self._lock:
                if self._lockstep and not self._closing:  # (checked again: under the lock)
                    self._lockstep_cmd(key, data)
                    return
        self.q.put(("cmd", (key, data, at)))

    def _on_alive(self, sample) -> None:
        self.q.put(("alive", (keys.last_chunk(str(sample.key_expr)), sample.kind)))

    def run(self) -> int:
        import zenoh

        self._delete = zenoh.SampleKind.DELETE
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.clock == "lockstep" and unreliable_links(self.zopts):
            print("plant: warning: lockstep over UDP stops for good at the first message the "
                  "link loses (Zenoh does not retransmit on UDP); use TCP, TLS or QUIC, or "
                  "--clock realtime", file=sys.stderr, flush=True)
        session = open_session(self.zopts)
        recorder = None
        complete = False
        try:
            run = self.run_id
            fail = report_failure("plant", self.stop, self.failures)
            sub_cmd = session.declare_subscriber(keys.all_cmds(run), direct(self._on_cmd, fail))
            sub_alive = session.liveliness().declare_subscriber(
                keys.all_alive(run), direct(self._on_alive, fail), history=True
            )
            self._pub_pose = {rid: declare_publisher(session, keys.pose(run, rid), self.zopts)
                              for rid in self.ids}
            self._pub_clock = declare_publisher(session, keys.clock(run), self.zopts)
            self._pub_event = declare_publisher(session, keys.event(run), self.zopts)
            self._pub_stats = declare_publisher(session, keys.stats(run, "plant"), self.zopts)
            token = session.liveliness().declare_token(keys.alive(run, "plant"))
            try:
                if not self._wait_for_robots():
                    return EXIT_START_TIMEOUT if not self.stop.is_set() else 0
                recorder = Recorder(self.run_dir, self.topology,
                                    diag_keys_by_robot(self.topology, self.base_dir))
                if self.clock == "realtime":
                    complete = self._run_realtime(recorder)
                else:
                    complete = self._run_lockstep(recorder)
            finally:
                if recorder is not None:
                    recorder.close()
                self._publish_stats(final=True, complete=complete)
                self._event("run_end",
                            detail={"complete": complete, "ticks": self.counters["ticks"]})
                time.sleep(0.05)  # let the last messages leave before the session closes
                token.undeclare()
                sub_cmd.undeclare()
                sub_alive.undeclare()
        finally:
            session.close()
        return 1 if self.failures else 0

    # -- helpers -----------------------------------------------------------------------------

    def _event(self, what: str, robot: str | None = None, detail: dict | None = None,
               t: float = 0.0):
        self._pub_event.put(
            messages.encode(
                {"v": messages.SCHEMA_VERSION, "kind": "event", "t": t, "what": what,
                 "robot": robot, "detail": detail or {}}
            )
        )

    def _handle_alive(self, rid: str, kind) -> None:
        if rid == SUPERVISOR:
            self.supervisor_up = kind != self._delete
            return
        if rid not in self.plant.poses:
            return
        if kind == self._delete:
            self.alive.discard(rid)
            self.expected.discard(rid)
            self.plant.set_command(rid, 0.0, 0.0)
        else:
            self.alive.add(rid)

    def _wait_for_robots(self) -> bool:
        deadline = time.monotonic() + self.start_timeout
        while not self.stop.is_set():
            # the supervisor too: it declares its token after its subscriptions, so from then on
            # it hears the clock (the run's wall time) and run_end (the summary). A supervisor
            # slower to start than the robots missed both and waited for ever (short runs).
            missing = [r for r in self.ids if r not in self.alive]
            missing += [] if self.supervisor_up else [SUPERVISOR]
            if not missing:
                self.expected = set(self.ids)
                return True
            if time.monotonic() > deadline:
                robots = [r for r in missing if r != SUPERVISOR]
                msg = (f"plant: no robot process for {', '.join(robots)} after "
                       f"{self.start_timeout:g} s (run {self.run_id}); start them with "
                       f"`swarmrt agent {self.topology.name} --robot ID --run-id {self.run_id}`"
                       if robots else
                       f"plant: no supervisor after {self.start_timeout:g} s (run {self.run_id}); "
                       f"start it with `swarmrt supervisor {self.topology.name} --run-id "
                       f"{self.run_id} --run-dir DIR`")
                if robots and SUPERVISOR in missing:
                    msg += " (and no supervisor either)"
                print(msg, file=sys.stderr, flush=True)
                self._event("start_timeout", detail={"missing": missing})
                return False
            try:
                kind, payload = self.q.get(timeout=0.1)
            except queue.Empty:
                continue
            if kind == "alive":
                self._handle_alive(*payload)
        return False

    def _decode_cmd(self, key: str, payload: bytes) -> dict | None:
        try:
            m = messages.decode(payload, "cmd")
        except BadMessage:
            self.counters["dropped_bad"] += 1
            return None
        if m["id"] != keys.robot_of(key) or m["id"] not in self.plant.poses:
            self.counters["dropped_bad"] += 1
            return None
        self.counters["received"] += 1
        return m

    def _publish_tick(self, k: int, t: float) -> None:
        self._pub_clock.put(
            messages.encode({"v": messages.SCHEMA_VERSION, "kind": "clock", "k": k, "t": t,
                             "live": sorted(self.expected)})
        )
        self._publish_poses(self.ids, k, t)

    def _publish_poses(self, rids, k: int, t: float) -> None:
        for rid in rids:
            self._pub_pose[rid].put(messages.pose(rid, k, t, self.plant.poses[rid]))

    # -- lockstep ----------------------------------------------------------------------------
    #
    # Run to completion: the Zenoh thread that receives the last expected command of tick k
    # records row k, integrates and publishes tick k+1 (under self._lock), so a tick costs no
    # hand-over to another thread per command. The main thread handles liveliness changes (a
    # robot gone may complete the tick), the counters once a second and stop.

    def _run_lockstep(self, recorder: Recorder) -> bool:
        last_stats = time.monotonic()
        with self._lock:
            self._recorder = recorder
            self._lockstep = True
            self._begin_tick(0)
        q = self.q
        while not self._finished.is_set():
            if self.stop.is_set():
                with self._lock:
                    self._closing = True
                return False
            try:
                kind, payload = q.get(timeout=0.05)
            except queue.Empty:
                kind = ""
            with self._lock:
                if kind == "alive":
                    self._handle_alive(*payload)
                    self._finish_ticks()
                elif kind == "cmd":  # queued before lockstep began
                    self._lockstep_cmd(*payload[:2])
                now = time.monotonic()
                if now - last_stats > 1.0:
                    self._publish_stats(final=False, complete=False)
                    last_stats = now
        with self._lock:
            self._closing = True
        return True

    def _begin_tick(self, k: int) -> None:
        self._k = k
        self._got: set[str] = set()
        self._outs: dict[str, Output | None] = dict.fromkeys(self.ids)
        self.plant.disturb(k)
        self._publish_tick(k, k * self.topology.sim.dt)

    def _lockstep_cmd(self, key: str, data: bytes) -> None:
        m = self._decode_cmd(key, data)
        if m is None:
            return
        rid = m["id"]
        if m["k"] != self._k or rid in self._got:  # another tick, or a duplicate of this one
            self.counters["dropped_stale"] += 1
            return
        self.expected.add(rid)
        self._got.add(rid)
        self._outs[rid] = Output(cmd=m["u"], publish=(0.0,) * 5, diag=m["diag"])
        self._finish_ticks()

    def _finish_ticks(self) -> None:
        """Record and integrate every tick whose expected commands are all in; begin the next."""
        ticks = self.topology.ticks
        while self.expected <= self._got and not self._finished.is_set():
            if self.stop.is_set():
                return
            k, outs = self._k, self._outs
            self._recorder.write(k, self.plant.poses, outs)
            self.counters["ticks"] = k + 1
            if k == ticks:
                self._finished.set()
                return
            for rid, out in outs.items():
                if out is not None:
                    self.plant.set_command(rid, *out.cmd)
                elif rid not in self.expected:
                    self.plant.set_command(rid, 0.0, 0.0)
            self.plant.advance()
            self._begin_tick(k + 1)

    # -- real time ---------------------------------------------------------------------------

    def _run_realtime(self, recorder: Recorder) -> bool:
        """Tick k is due at start + k·dt. At that moment the commands of tick k−1 that arrived
        are applied (a robot whose command did not arrive is a deadline miss and keeps its last
        command), row k−1 is recorded, the plant integrates and publishes the poses of tick k.
        ``start`` is the moment every expected robot has answered tick 0 (at most
        ``start_timeout`` s after tick 0 went out): the first answer is a start-up, not a tick."""
        dt, ticks = self.topology.sim.dt, self.topology.ticks
        start = time.perf_counter() + 0.05
        last_stats = time.monotonic()
        misses = self.counters["deadline_misses_by_robot"]
        latest: dict[str, Output | None] = dict.fromkeys(self.ids)
        arrived_k: dict[str, int] = {}
        prev_poses = dict(self.plant.poses)
        sent_at = start
        for k in range(ticks + 2):
            due = start + k * dt
            while (now := time.perf_counter()) < due:
                self._drain_realtime(due - now, latest, arrived_k, sent_at, k - 1)
            self._drain_realtime(0.0, latest, arrived_k, sent_at, k - 1)
            if k > 0:
                self.tick_jitter_ms.add((time.perf_counter() - due) * 1e3)
                for rid in self.expected:
                    if arrived_k.get(rid, -1) < k - 1:
                        misses[rid] += 1
                        self.counters["deadline_misses"] += 1
                # a robot no longer expected (its process is gone) drives with (0, 0): its row
                # says unknown (nan), as in lockstep, not the last command it sent
                recorder.write(k - 1, prev_poses,
                               {r: latest[r] if r in self.expected else None for r in self.ids})
                self.counters["ticks"] = k
                if k - 1 == ticks:
                    break
                for rid in self.ids:
                    out = latest[rid]
                    if rid not in self.expected:
                        self.plant.set_command(rid, 0.0, 0.0)
                    elif out is not None:
                        self.plant.set_command(rid, *out.cmd)  # held when no new command came
                self.plant.advance()
            if self.stop.is_set():
                return False
            self.plant.disturb(k)
            prev_poses = dict(self.plant.poses)
            sent_at = time.perf_counter()
            self._publish_tick(k, k * dt)
            if k == 0:
                # the clock starts once every robot has answered tick 0: a robot's first answer
                # also sets up its routes and warms its code (15 of 16 robots missed it, here)
                self._await_first_commands(latest, arrived_k, sent_at)
                start = time.perf_counter()
            now_m = time.monotonic()
            if now_m - last_stats > 1.0:
                self._publish_stats(final=False, complete=False)
                last_stats = now_m
        return True

    def _await_first_commands(self, latest, arrived_k: dict[str, int], sent_at: float) -> None:
        """Wait (up to ``start_timeout`` s) until every expected robot has answered tick 0,
        publishing tick 0's pose again every FIRST_POSE_RESEND_S to those that have not: on a
        link that loses messages the first pose or its answer may be lost, and a robot answers
        a repeated pose with the same command (it does not step twice)."""
        deadline = time.monotonic() + self.start_timeout
        resend_at = time.monotonic() + FIRST_POSE_RESEND_S
        while not self.stop.is_set() and (now := time.monotonic()) < deadline:
            waiting = [rid for rid in self.expected if arrived_k.get(rid, -1) < 0]
            if not waiting:
                return
            if now >= resend_at:
                self._publish_poses(waiting, 0, 0.0)
                self.counters["first_pose_resent"] += len(waiting)
                resend_at = now + FIRST_POSE_RESEND_S
            self._drain_realtime(0.01, latest, arrived_k, sent_at, 0)

    def _drain_realtime(
        self, timeout: float, latest, arrived_k: dict[str, int], sent_at: float, newest: int
    ) -> None:
        """Take every queued message; wait up to ``timeout`` s for the first one. ``newest``:
        the last tick published (a command of a later tick cannot be genuine)."""
        try:
            kind, payload = self.q.get(timeout=timeout) if timeout > 0 else self.q.get_nowait()
        except queue.Empty:
            return
        while True:
            if kind == "alive":
                self._handle_alive(*payload)
            else:
                key, data, arrived_at = payload
                m = self._decode_cmd(key, data)
                if m is not None:
                    rid = m["id"]
                    if arrived_k.get(rid, -1) < m["k"] <= newest:
                        arrived_k[rid] = m["k"]
                        self.expected.add(rid)
                        latest[rid] = Output(cmd=m["u"], publish=(0.0,) * 5, diag=m["diag"])
                        self.cmd_latency_ms.add((arrived_at - sent_at) * 1e3)
                    else:
                        self.counters["dropped_stale"] += 1
            try:
                kind, payload = self.q.get_nowait()
            except queue.Empty:
                return

    def _publish_stats(self, final: bool, complete: bool) -> None:
        counters = dict(self.counters, final=final, complete=complete, clock=self.clock,
                        disturbances=self.plant.applied)
        if self.clock == "realtime":
            n = max(1, self.counters["ticks"] * max(1, len(self.ids)))
            counters["deadline_miss_rate"] = self.counters["deadline_misses"] / n
            counters["tick_jitter_ms"] = self.tick_jitter_ms.percentiles()
            counters["cmd_latency_ms"] = self.cmd_latency_ms.percentiles()
        with contextlib.suppress(Exception):  # best effort while shutting down
            self._pub_stats.put(
                messages.encode({"v": messages.SCHEMA_VERSION, "kind": "stats", "id": "plant",
                                 "counters": counters})
            )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt plant",
                                description="Run the simulated plant on Zenoh.")
    add_common_args(p)
    p.add_argument("--run-dir", type=Path, required=True, metavar="DIR",
                   help="run folder: timeseries.csv is written here")
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="the run's clock; the same for every role (default lockstep)")
    p.add_argument("--start-timeout", type=float, default=30.0, metavar="S",
                   help="seconds to wait for every robot and the supervisor (default 30)")
    ns = p.parse_args(argv)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    proc = PlantProcess(topo, ns.run_id, ns.run_dir, zenoh_options(ns), ns.clock,
                        ns.start_timeout, stop, base_dir=Path(ns.topology).resolve().parent)
    return proc.run()


if __name__ == "__main__":
    sys.exit(main())

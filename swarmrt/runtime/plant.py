"""The plant process: owns the kinematics, the clock and the record.

Lockstep (default): publish every robot's pose of tick k, wait until every expected robot has
sent its command of tick k, record the row, integrate, go on — deterministic and as fast as the
swarm answers. That protocol is :class:`~swarmrt.tick.plant.PlantTicker`, the same code that
runs in ``swarmrt sim``; this module gives it a :class:`~swarmrt.runtime.zbus.ZenohBus`, says
which robots are gone, watches for stalls and publishes the counters.

Real time: tick on wall time at 1/dt, from the moment every robot has answered tick 0 (its
pose is published again every 0.2 s to a robot that has not: on a lossy link the pose or the
answer may be lost); a command of tick k that has not arrived when tick k+1 is due is a
*deadline miss*, and the plant holds the robot's latest command (zero-order hold) for at most
``[sim] cmd_timeout_ticks`` ticks: an older one stops the robot (a ``cmd_vel`` watchdog). A tick
more than SLIP_TICKS late moves the clock (the wall time lost is not replayed in a burst).

Expected robots: all of them at the start (the plant waits for every robot's liveliness token
and the supervisor's before tick 0, up to ``--start-timeout`` seconds, then fails naming who is
missing). A robot is no longer waited for, and its command becomes (0, 0) (a motor watchdog),
once its process is known to be gone: with ``--membership liveliness`` (roles started by hand)
when its liveliness token disappears — its process exited, or was silent for a whole lease
(10 min in lockstep) — and with ``--membership launcher`` (``swarmrt up``, which knows its
children's pids) only when the supervisor relays the launcher's word that the process exited
(``member_exit`` on the control key). A robot that sends a command again is expected again from
then on.

Stalls: a lockstep tick that waits longer than ``--stall-timeout`` seconds for its commands ends
the run — a ``stall`` event naming the robots waited for, ``run_end`` with ``complete: false``
and that reason, exit code :data:`EXIT_STALLED`. A slow or frozen robot is never dropped from a
lockstep run: it is waited for, or the run says it could not be.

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
from swarmrt.bus import CONTROL, Message, Topic
from swarmrt.faults import PLANT, stall_windows
from swarmrt.plant import Plant
from swarmrt.recorder import Recorder, diag_keys_by_robot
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
    unreliable_links,
)
from swarmrt.tick.plant import (
    NO_ESTIMATE,
    PlantTicker,
    apply_commands,
    command_age,
    publish_tick,
)
from swarmrt.tick.robot import POSE_TIMEOUT
from swarmrt.topology import Topology, load_topology

EXIT_START_TIMEOUT = 3
EXIT_STALLED = 5
EXIT_NO_SPACE = 6  # the record could not be written: the disk (or quota) is full


def no_space(failures: list[BaseException]) -> bool:
    import errno

    return any(isinstance(e, OSError) and e.errno in (errno.ENOSPC, errno.EDQUOT)
               for e in failures)
DEFAULT_STALL_TIMEOUT_S = 120.0
#: real time: a tick this many ticks late moves the plant's clock instead of being caught up
SLIP_TICKS = 3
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
        membership: str = "liveliness",
        stall_timeout: float = DEFAULT_STALL_TIMEOUT_S,
        plant: Any = None,  # in place of the kinematic Plant (an object with its interface)
    ):
        self.topology = topology
        self.base_dir = base_dir  # where ``file.py:Class`` agents are found (the topology's folder)
        self.run_id = keys.check_run_id(run_id)
        self.run_dir = Path(run_dir)
        self.zopts = zopts
        self.clock = clock
        self.membership = membership  # who says a robot's process is gone (module docstring)
        self.stall_timeout = stall_timeout  # 0: wait for ever
        self.start_timeout = start_timeout
        self.stop = stop or threading.Event()
        self.ids = topology.robot_ids
        self.plant = plant if plant is not None else Plant(topology)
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
            # real time: ticks a robot was stopped by the cmd_vel watchdog (its latest command
            # older than [sim] cmd_timeout_ticks), and the wall time the plant did not replay
            "watchdog_stops": 0,
            "watchdog_stops_by_robot": {},
            "clock_slips": 0,
            "slipped_s": 0.0,
            # robot → ticks recorded without its command (its process gone), and the first such
            # tick of its latest loss
            "absent_ticks_by_robot": dict.fromkeys(self.ids, 0),
            "lost_at_tick": {},
        }
        self.stalled: dict[str, Any] | None = None  # why the run ended early, if it stalled
        # bounded memory and constant cost over hours of real time (see runtime/histogram.py)
        self.tick_jitter_ms = Histogram()
        self.cmd_latency_ms = Histogram()
        # lockstep (see _run_lockstep): Zenoh threads and the main thread hold this lock while
        # they touch the tick's state
        self._lock = threading.RLock()
        self.ticker: PlantTicker | None = None  # lockstep, once ticking
        self._closing = False
        self.failures: list[BaseException] = []  # raised in a Zenoh callback: exit 1

    # -- callbacks (Zenoh threads; the bus holds the lock) -----------------------------------------

    def _on_cmd(self, topic: Topic, m: Message) -> None:
        if m["id"] not in self.plant.poses:  # a cmd key of no robot of the run
            self.counters["dropped_bad"] += 1
            return
        ticker = self.ticker
        if ticker is not None:
            ticker.on_cmd(topic, m)
        else:
            self.q.put(("cmd", (topic, m, time.perf_counter())))

    def _on_alive(self, sample) -> None:
        self.q.put(("alive", (keys.last_chunk(str(sample.key_expr)), sample.kind)))

    def _on_control(self, topic: Topic, m: Message) -> None:
        if m["what"] == "member_exit":
            if m["robot"] in self.plant.poses:
                self.q.put(("exit", m["robot"]))
        elif m["what"] != "stop":  # "stop" is for the robots: the plant ends on its own
            self.counters["dropped_bad"] += 1  # the only orders, as for a robot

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
            bus = ZenohBus(session, run, self.zopts, self._lock, self.counters,
                           lambda: self._closing, fail)
            if self.topology.runtime.robots_per_process > 1:  # robots in hosts: batches
                from swarmrt.runtime.host import PlantHostsBus, host_map

                bus = PlantHostsBus(bus, host_map(self.topology),
                                    flush_on_receive=self.clock == "lockstep")
            self.bus = bus
            for rid in self.ids:  # publishers first (a handler may publish at once)
                bus.publisher(("pose", rid))
            bus.publisher(("clock",))
            self._pub_event = declare_publisher(session, keys.event(run), self.zopts)
            self._pub_stats = declare_publisher(session, keys.stats(run, "plant"), self.zopts)
            bus.subscribe(("cmd", "*"), self._on_cmd)
            if self.membership == "launcher":
                bus.subscribe(CONTROL, self._on_control)
            sub_alive = session.liveliness().declare_subscriber(
                keys.all_alive(run), direct(self._on_alive, fail), history=True
            )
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
                    try:
                        recorder.close()
                    except OSError as exc:  # a full disk: the run's end is still announced
                        self.failures.append(exc)
                self._publish_stats(final=True, complete=complete)
                end = {"complete": complete, "ticks": self.counters["ticks"]}
                if self.stalled is not None:
                    end.update(reason=self.stalled["reason"], waiting=self.stalled["waiting"])
                self._event("run_end", detail=end)
                time.sleep(0.05)  # let the last messages leave before the session closes
                token.undeclare()
                bus.undeclare()
                sub_alive.undeclare()
        finally:
            session.close()
        if self.failures:
            return EXIT_NO_SPACE if no_space(self.failures) else 1
        return EXIT_STALLED if self.stalled is not None else 0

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
            if self.membership == "liveliness":
                self._robot_gone(rid)
        else:
            self.alive.add(rid)

    def _robot_gone(self, rid: str) -> None:
        """``rid``'s process is gone: no longer waited for, driven with (0, 0)."""
        if self.ticker is not None:
            self.ticker.robot_gone(rid)
            return
        if rid in self.expected:  # real time (or before the first tick)
            self.expected.discard(rid)
            self.counters["lost_at_tick"][rid] = self.counters["ticks"]
        self.plant.set_command(rid, 0.0, 0.0)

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

    # -- lockstep ----------------------------------------------------------------------------
    #
    # Run to completion: the Zenoh thread that receives the last expected command of tick k
    # records row k, integrates and publishes tick k+1 (the ticker, under self._lock), so a tick
    # costs no hand-over to another thread per command. The main thread handles liveliness and
    # exits (a robot gone may complete the tick), stalls, the counters once a second and stop.

    def _run_lockstep(self, recorder: Recorder) -> bool:
        last_stats = time.monotonic()
        dt, ticks = self.topology.sim.dt, self.topology.ticks
        ticker = PlantTicker(self.plant, recorder, self.bus, self.ids, dt, ticks,
                             counters=self.counters,
                             cmd_timeout=self.topology.sim.cmd_timeout_ticks,
                             sleeps={k: secs for k, _, secs in stall_windows(self.topology, PLANT)})
        with self._lock:
            ticker.expected = set(self.expected)
            self.ticker = ticker
            ticker.begin(0)
        q = self.q
        while not ticker.finished:
            if self.stop.is_set():
                with self._lock:
                    self._closing = True
                    ticker.halted = True
                return False
            try:
                kind, payload = q.get(timeout=0.05)
            except queue.Empty:
                kind = ""
            with self._lock:
                if kind == "alive":
                    self._handle_alive(*payload)
                elif kind == "exit":
                    self._robot_gone(payload)
                elif kind == "cmd":  # queued before lockstep began
                    ticker.on_cmd(*payload[:2])
                now = time.monotonic()
                if ticker.stalled(self.stall_timeout, now):
                    self._stall(ticker)
                    self._closing = True
                    ticker.halted = True
                    return False
                if now - last_stats > 1.0:
                    self._publish_stats(final=False, complete=False)
                    last_stats = now
        with self._lock:
            self._closing = True
        return True

    def _stall(self, ticker: PlantTicker) -> None:
        """Tick k waited longer than the stall timeout: say so, loudly (the run ends)."""
        waiting = ticker.waiting_for()
        reason = (f"stall: no command of tick {ticker.k} from {', '.join(waiting) or 'nobody'} "
                  f"in {self.stall_timeout:g} s (--stall-timeout); the run is incomplete")
        self.stalled = {"reason": reason, "waiting": waiting, "tick": ticker.k}
        print(f"plant: {reason}", file=sys.stderr, flush=True)
        self._event("stall", detail=dict(self.stalled), t=ticker.k * self.topology.sim.dt)

    # -- real time ---------------------------------------------------------------------------

    def _run_realtime(self, recorder: Recorder) -> bool:
        """Tick k is due at start + k·dt. At that moment each robot's latest command is applied
        (zero-order hold: a robot whose command of tick k−1 did not arrive is a deadline miss and
        drives with the newest command it sent), unless that command is ``cmd_timeout_ticks``
        ticks old or older: the ``cmd_vel`` watchdog then stops the robot (v = ω = 0) until a
        newer one arrives. Row k−1 is recorded (the commands as applied), the plant integrates
        and publishes the poses of tick k. ``start`` is the moment every expected robot has
        answered tick 0 (at most ``start_timeout`` s after tick 0 went out): the first answer is
        a start-up, not a tick. A tick that comes more than :data:`SLIP_TICKS` ticks late (the
        plant was stopped or starved of CPU) moves the clock: the plant's world does not replay
        the wall time it lost in a burst of ticks (counted ``clock_slips``, ``slipped_s``)."""
        dt, ticks = self.topology.sim.dt, self.topology.ticks
        timeout = self.topology.sim.cmd_timeout_ticks
        sleeps = {k: secs for k, _, secs in stall_windows(self.topology, PLANT)}
        slip_s = SLIP_TICKS * dt
        start = time.perf_counter() + 0.05
        last_stats = time.monotonic()
        c = self.counters
        misses = c["deadline_misses_by_robot"]
        stops = c["watchdog_stops_by_robot"]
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
                late = time.perf_counter() - due
                self.tick_jitter_ms.add(late * 1e3)
                if late > slip_s:
                    start += late
                    c["clock_slips"] += 1
                    c["slipped_s"] += late
                fresh: dict[str, Output | None] = {}
                stopped: list[str] = []
                for rid in self.ids:
                    got = arrived_k.get(rid, -1)
                    out = latest[rid] if rid in self.expected else None
                    if rid in self.expected and got < k - 1:
                        misses[rid] += 1
                        c["deadline_misses"] += 1
                    if out is not None and (k - 1 - got) + command_age(out) >= timeout:
                        stopped.append(rid)
                        stops[rid] = stops.get(rid, 0) + 1
                        c["watchdog_stops"] += 1
                        out = Output(cmd=(0.0, 0.0), publish=NO_ESTIMATE, diag=out.diag)
                    fresh[rid] = out
                # a robot no longer expected (its process is gone) drives with (0, 0): its row
                # says unknown (nan), as in lockstep, not the last command it sent
                recorder.write(k - 1, prev_poses, fresh)
                c["ticks"] = k
                if k - 1 == ticks:
                    break
                apply_commands(self.plant, fresh, self.expected, stopped)
                self.plant.advance()
            if self.stop.is_set():
                return False
            if k in sleeps:  # a ``stall plant`` fault: the process really sleeps
                time.sleep(sleeps[k])
            self.plant.disturb(k)
            prev_poses = dict(self.plant.poses)
            sent_at = time.perf_counter()
            publish_tick(self.bus, k, k * dt, self.plant.poses, self.expected)
            if k == 0:
                # the clock starts once every robot has answered tick 0: a robot's first answer
                # also sets up its routes and warms its code (15 of 16 robots missed it, here)
                self.await_first_commands(latest, arrived_k, sent_at)
                start = time.perf_counter()
            now_m = time.monotonic()
            if now_m - last_stats > 1.0:
                self._publish_stats(final=False, complete=False)
                last_stats = now_m
        return True

    def await_first_commands(self, latest, arrived_k: dict[str, int], sent_at: float) -> None:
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
                publish_tick(self.bus, 0, 0.0, self.plant.poses, None, waiting)
                getattr(self.bus, "flush", lambda: None)()  # hosts: a partial batch goes now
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
            elif kind == "exit":
                self._robot_gone(payload)
            else:
                _, m, arrived_at = payload
                rid = m["id"]
                self.counters["received"] += 1
                if (m["k"] == arrived_k.get(rid, -1) and m["diag"].get(POSE_TIMEOUT)
                        and rid in self.expected):
                    # the robot heard no pose for its pose timeout and commands (0, 0) until
                    # poses return (swarmrt.tick.robot): held as its latest command
                    latest[rid] = Output(cmd=m["u"], publish=NO_ESTIMATE, diag=m["diag"])
                elif arrived_k.get(rid, -1) < m["k"] <= newest:
                    arrived_k[rid] = m["k"]
                    self.expected.add(rid)
                    latest[rid] = Output(cmd=m["u"], publish=NO_ESTIMATE, diag=m["diag"])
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
        counters.update(getattr(self.plant, "extra_stats", dict)())  # e.g. a plant's watchdog
        ticker = self.ticker
        if ticker is not None:  # what the tick in progress waits for (a stall names them)
            with self._lock:
                counters["k"] = ticker.k
                counters["waiting_for"] = ticker.waiting_for()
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


def add_plant_args(p: argparse.ArgumentParser) -> None:
    """The flags of every plant process (the simulated one, the ROS 2 one)."""
    p.add_argument("--start-timeout", type=float, default=30.0, metavar="S",
                   help="seconds to wait for every robot and the supervisor (default 30)")
    p.add_argument("--stall-timeout", type=float, default=DEFAULT_STALL_TIMEOUT_S, metavar="S",
                   help="lockstep: end the run (exit 5) when a tick waits this long "
                        f"(default {DEFAULT_STALL_TIMEOUT_S:g}; 0: never)")
    p.add_argument("--membership", choices=["liveliness", "launcher"], default="liveliness",
                   help="who says a robot's process is gone: its liveliness token (default), or "
                        "the launcher that started it (swarmrt up), relayed by the supervisor")


def check_plant_args(p: argparse.ArgumentParser, ns: argparse.Namespace) -> None:
    if ns.stall_timeout < 0 or ns.start_timeout < 0:
        p.error("--stall-timeout and --start-timeout must be ≥ 0")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="swarmrt plant",
                                description="Run the simulated plant on Zenoh.")
    add_common_args(p)
    p.add_argument("--run-dir", type=Path, required=True, metavar="DIR",
                   help="run folder: timeseries.csv is written here")
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="the run's clock; the same for every role (default lockstep)")
    add_plant_args(p)
    ns = p.parse_args(argv)
    check_plant_args(p, ns)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    proc = PlantProcess(topo, ns.run_id, ns.run_dir, zenoh_options(ns), ns.clock,
                        ns.start_timeout, stop, base_dir=Path(ns.topology).resolve().parent,
                        membership=ns.membership, stall_timeout=ns.stall_timeout)
    return proc.run()


if __name__ == "__main__":
    exit_now(main())

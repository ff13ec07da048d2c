"""``swarmrt up``: the local composition of router, supervisor, plant and one process per robot.

Children are started with :mod:`subprocess` (never ``fork`` after Zenoh is open), share one
process group, carry ``$SWARMRT_PARENT_PID`` so that they stop when this process dies (even by
SIGKILL: parent-death signal plus a watchdog), and write their output to ``<run>/logs/``.

Shutdown: at the end of the run the plant announces ``run_end``, the supervisor tells the robots
to stop, gathers their final counters and writes ``summary.json``. On SIGINT/SIGTERM the plant
is stopped first (so the record ends cleanly), then the same path runs, marked incomplete;
whatever has not exited after a grace period is killed.

What this process knows and the bus does not: its children's pids and whether they exited. So
it is the one that says a robot is gone (``--membership launcher``): when a robot process exits
it writes ``exit ROBOT PID PLANNED HOW`` to the supervisor's standard input, the supervisor
relays it to the run; a slow or frozen process is waited for (lockstep) however long, up to
``stall_timeout``. Outcomes:

* a robot killed by a signal with no restart planned: the run goes on without it and ends
  *degraded* (``summary.json``: ``"degraded": true``, ``lost``), ``swarmrt up`` exits
  :data:`EXIT_DEGRADED`; a planned ``crash`` fault is not a loss;
* a robot that exits with an error code (an agent that raised), the plant, the router or the
  supervisor dying, a stall beyond ``stall_timeout`` (the plant names whom it waits for; this
  process names what is frozen when the plant itself or the router is): the run ends with an
  error naming it, ``"complete": false`` and the error in ``summary.json`` (rebuilt from the
  record when the supervisor could not write it), exit 1.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from swarmrt.run import SUMMARY, write_json_atomic, write_run_start
from swarmrt.runtime.plant import DEFAULT_STALL_TIMEOUT_S, EXIT_NO_SPACE, EXIT_STALLED
from swarmrt.runtime.proc import PARENT_ENV
from swarmrt.runtime.robot import EXIT_STOPPED_EARLY
from swarmrt.runtime.zconfig import (
    DEFAULT_LEASE_MS,
    ZenohOptions,
    child_env,
    default_lease_ms,
    direct,
    free_port,
)
from swarmrt.topology import Topology

STOP_GRACE_S = 2.5
MONITOR_FLUSH_S = 10.0
MONITOR_READY_S = 60.0
READY_TIMEOUT_S = 15.0
TOKEN_GONE_WAIT_S = 2.0  # a killed robot's liveliness token must be gone before its spare starts
EXIT_DEGRADED = 3  # `swarmrt up`: the run completed without a robot that died unplanned
INTERRUPTED_AT_START = "interrupted during start-up, before the first tick: nothing was recorded"
# the launcher's own stall watch (plant or router frozen): this much beyond the plant's own
STALL_MARGIN_S = 2.0

Progress = Callable[[float, float], None]


class UpError(RuntimeError):
    """The run could not start or ended abnormally; the message is for the user."""


class RunIdTaken(UpError):
    """Another run holds this run id on the router: refused before any process starts."""


LEASE_QUERY_S = 2.0  # how long the launcher listens for the tokens of a run id already live


@dataclass
class UpOptions:
    clock: str = "lockstep"
    run_id: str | None = None
    zenoh: ZenohOptions = field(default_factory=ZenohOptions)
    start_timeout: float = 30.0
    overrides: tuple[str, ...] = ()
    faults: tuple[str, ...] = ()  # --fault strings, added to the topology's [[faults]]
    monitor: str | None = None  # a Rerun monitor: save | spawn | web | connect=URL
    monitor_every: int = 1
    secure_dir: Path | None = None  # closed swarm: certificates of `swarmrt certs` (mTLS + ACL)
    # robots, plant and supervisor as Zenoh peers: they find each other through the run's router
    # (gossip) and then exchange samples directly, one hop instead of two
    peers: bool = False
    # a tick (lockstep) or the plant (both clocks) silent this long ends the run; 0: never
    stall_timeout: float = DEFAULT_STALL_TIMEOUT_S
    # "mirror": `swarmrt ros2-mirror` as a child (README "ROS 2"), with ros2_args (--domain …)
    ros2: str | None = None
    ros2_args: tuple[str, ...] = ()
    # "ros2": robots driven through cmd_vel / odom (swarmrt.ros2.plant), with plant_args
    plant: str = "sim"
    plant_args: tuple[str, ...] = ()


@dataclass
class Child:
    name: str
    role: str
    argv: list[str]
    proc: subprocess.Popen
    log: Path
    killed_by_order: bool = False  # a `crash` fault: its death is not an error
    exit_reported: bool = False  # its exit was told to the supervisor (member_exit)


@dataclass
class UpResult:
    run_dir: Path
    run_id: str
    summary: dict[str, Any] | None
    pids: dict[str, int]
    error: str | None = None


def _stop_line(log: Path) -> str:
    """"at tick k of N" from a robot's log line about an early stop order."""
    import re

    with contextlib.suppress(OSError):
        m = re.search(r"a stop order at tick (-?\d+) of (\d+), before the end of the run"
                      r"(?:, from (.+))?", log.read_text(errors="replace"))
        if m:
            source = f" from {m.group(3).strip()}" if m.group(3) else ""
            if m.group(1) == "-1":
                return f"at start-up (before tick 0 of {m.group(2)}){source}"
            return f"at tick {m.group(1)} of {m.group(2)}{source}"
    return "(see its log)"


def _last_words(log: Path, limit: int = 300) -> str:
    """": <the last line of ``log``>" (an exception's type and message), or ""."""
    try:
        with log.open("rb") as fh:
            fh.seek(max(0, log.stat().st_size - 4096))
            lines = [ln.strip() for ln in fh.read().decode(errors="replace").splitlines()]
    except OSError:
        return ""
    last = next((ln for ln in reversed(lines) if ln), "")
    return f": {last[:limit]}" if last else ""


def describe_exit(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


def hosts_refusal(topology: Topology, opts: UpOptions) -> str | None:
    """Why this run cannot put several robots in one process (``[runtime] robots_per_process``
    > 1), or None. Hosts carry batches on their own keys (swarmrt.runtime.host), so what reads or
    guards the per-robot keys cannot work with them yet."""
    k = topology.runtime.robots_per_process
    if k <= 1:
        return None
    what = f"robots_per_process = {k}"
    if opts.secure_dir is not None:
        return (f"{what} with --secure: the access control admits each robot's certificate to "
                "its own keys only, and a host of several robots has no certificate of its own "
                "yet — run a closed swarm with one process per robot (robots_per_process = 1)")
    if opts.monitor or opts.ros2:
        return (f"{what}: --monitor and --ros2 read the per-robot keys, which hosts do not "
                "publish — drop them, or use one process per robot")
    if opts.plant != "sim":
        return f"{what}: the ROS 2 plant speaks per-robot keys — use --plant sim"
    from swarmrt.chaos import crash_schedule

    if crash_schedule(topology):
        return (f"{what}: crash faults kill and restart one robot's process — not with hosts "
                "(use one process per robot)")
    from swarmrt.faults import PLANT, StallFault

    if opts.clock != "lockstep" and any(isinstance(f, StallFault) and f.robot != PLANT
                                        for f in topology.faults):
        return (f"{what}: in real time a robot's stall sleeps its process, which would stall "
                "every robot of its host — use --clock lockstep or one process per robot")
    return None


#: roles that watch a run and are not waited for by it
OBSERVERS = ("monitor", "ros2")


class Launcher:
    def __init__(self, topology: Topology, topology_path: Path, run_dir: Path, opts: UpOptions):
        self.topology = topology
        self.topology_path = Path(topology_path)
        self.run_dir = Path(run_dir)
        self.opts = opts
        self.run_id = opts.run_id or f"{topology.name}-{uuid.uuid4().hex[:8]}".replace(".", "-")
        self.children: dict[str, Child] = {}
        self.host_robots: dict[str, list[str]] = {}  # robots_per_process > 1: host → robots
        self.pgid: int | None = None
        self.stop = threading.Event()
        self.retired: list[Child] = []  # robot processes killed by a crash fault
        self.orders: queue.SimpleQueue[tuple[str, str | None, dict]] = queue.SimpleQueue()
        # robot → set when its liveliness token is reported gone (see _carry_out_orders)
        self.token_gone = {rid: threading.Event() for rid in topology.robot_ids}
        self._zopts: ZenohOptions | None = None
        self._clock_t = [0.0]  # sim time of the newest clock message (progress)
        self.show_progress = False  # run_up sets it: subscribe to the clock for a progress display
        self._bus: tuple[Any, list] | None = None  # this process's own session and subscribers
        # the plant's counters (once a second): the launcher's heartbeat of the run
        self._plant_stats: dict[str, Any] = {}
        self._plant_seen_at: float | None = None
        self._progress_at: float | None = None  # when the plant's tick count last grew
        self._stall: dict[str, Any] | None = None  # the plant's `stall` event
        self._run_ended = False  # the plant's `run_end` event came
        self.exit_relayed = {rid: threading.Event() for rid in topology.robot_ids}
        # where a `swarmrt monitor` attaches: the run's own router, else the given --connect
        self.endpoints: tuple[str, ...] = tuple(opts.zenoh.connect)
        (self.run_dir / "logs").mkdir(parents=True, exist_ok=True)

    # -- spawning ------------------------------------------------------------------------------

    def _spawn(self, name: str, role: str, module: str, args: list[str],
               stdin=subprocess.DEVNULL) -> Child:
        log = self.run_dir / "logs" / f"{name}.log"
        # the lockstep Zenoh runtime is for the processes of the loop; the observers (a monitor,
        # the ROS 2 mirror) keep Zenoh's thread pools: they republish every tick to others and
        # nobody waits for them (with one thread the mirror lost samples of a lockstep run)
        env = child_env(dict(os.environ), None if role in OBSERVERS else self.opts.clock)
        env[PARENT_ENV] = str(os.getpid())
        env.setdefault("RUST_LOG", "error")
        argv = [sys.executable, "-m", module, *args]
        fh = log.open("ab")
        try:
            proc = subprocess.Popen(
                argv,
                stdin=stdin,
                stdout=fh,
                stderr=subprocess.STDOUT,
                env=env,
                process_group=0 if self.pgid is None else self.pgid,
            )
        finally:
            fh.close()
        if self.pgid is None:
            self.pgid = proc.pid
        child = Child(name, role, argv, proc, log)
        self.children[name] = child
        return child

    def _common(self, zopts: ZenohOptions) -> list[str]:
        args = [str(self.topology_path), "--run-id", self.run_id, *zopts.as_args()]
        for ov in self.opts.overrides:
            args += ["--set", ov]
        for f in self.opts.faults:
            args += ["--fault", f]
        return args

    def _wait_for_line(self, child: Child, line: str) -> None:
        self._wait_for_any(child, (line,), READY_TIMEOUT_S)

    def start(self) -> ZenohOptions:
        refusal = hosts_refusal(self.topology, self.opts)
        if refusal is not None:
            raise UpError(refusal)
        z = self.opts.zenoh
        secure = self.opts.secure_dir
        if not z.connect and z.config_file is None and z.mode == "client":
            port = free_port()
            endpoint = f"{'tls' if secure else 'tcp'}/127.0.0.1:{port}"
            # --listen: where else the run's router listens (other hosts, monitors)
            args = [a for e in (endpoint, *z.listen) for a in ("--listen", e)]
            self.endpoints = (endpoint, *z.listen)
            if secure is not None:
                # mutual TLS on every link; the router admits only what this run's ACL allows
                from swarmrt.runtime.acl import run_access_control, write_access_control

                acl = write_access_control(self.run_dir / "access_control.json5",
                                           run_access_control(self.topology, self.run_id))
                args += ["--secure", str(secure), "--access-control", str(acl)]
            router = self._spawn("router", "router", "swarmrt.runtime.router", args)
            self._wait_for_line(router, "router ready")
            # identity "monitor" (read-only) is this process's own session (progress display);
            # each child picks its own certificate from secure_dir by its role
            z = ZenohOptions(mode="client", connect=(endpoint,), lease_ms=z.lease_ms,
                             secure_dir=secure, identity="monitor" if secure else None)
        if z.lease_ms == DEFAULT_LEASE_MS:  # not chosen by the caller: the clock's (zconfig)
            z = replace(z, lease_ms=default_lease_ms(self.opts.clock))
        monitor = z  # the monitor (`swarmrt monitor`) is always a client of the router
        if self.opts.peers:
            if secure is not None:
                raise UpError("peers bypass the router's access control: no peers with --secure")
            z = z.with_mode("peer")  # each listens on a free loopback port (zconfig)
        clock = ["--clock", self.opts.clock, "--membership", "launcher"]
        run_dir = ["--run-dir", str(self.run_dir)]
        # this process's session listens before the plant can tick (a crash order at t = 0.1 s
        # must not go out before anyone carries it out) and holds the run id's lease
        self._bus = self._bus_session(z, self._clock_t)
        if secure is None:  # a closed swarm's router is its own: no other run can be on it
            self._claim_run_id(self._bus[0])
        self._spawn("supervisor", "supervisor", "swarmrt.runtime.supervisor",
                    self._common(z) + run_dir + clock, stdin=subprocess.PIPE)
        self._zopts = z
        if self.topology.runtime.robots_per_process > 1:  # hosts: K robots per process
            from swarmrt.runtime.host import host_map

            self.host_robots = host_map(self.topology)
            for h in self.host_robots:
                self._spawn(h, "robot", "swarmrt.runtime.host",
                            [*self._common(z), "--host", h, "--clock", self.opts.clock,
                             "--membership", "launcher"])
        else:
            for rid in self.topology.robot_ids:
                self._spawn_robot(rid)
        self._spare_budget = self._spares_needed()
        for rid in self._spare_budget:
            self._spawn_spare(rid)
        if self.opts.monitor:
            self._start_monitor(monitor)
        if self.opts.ros2 == "mirror":
            self._start_ros2_mirror(monitor)
        self._spawn("plant", "plant",
                    "swarmrt.ros2.plant" if self.opts.plant == "ros2" else "swarmrt.runtime.plant",
                    self._common(z) + run_dir + clock
                    + ["--start-timeout", str(self.opts.start_timeout),
                       "--stall-timeout", str(self.opts.stall_timeout), *self.opts.plant_args])
        return z

    def _claim_run_id(self, session) -> None:
        """A run id is a lease on its key space: declare this launcher's claim (a liveliness
        token held as long as ``session``), then look for any other token of the run id — a
        process of a live run, or another launcher's claim. Of two launchers that claim at the
        same moment the older claim wins (the stamps are ordered); the other refuses."""
        from swarmrt import keys

        stamp = f"{time.time_ns():020d}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        mine = keys.lease(self.run_id, stamp)
        self._lease = session.liveliness().declare_token(mine)
        holders = []
        for reply in session.liveliness().get(keys.all_tokens(self.run_id),
                                               timeout=LEASE_QUERY_S):
            sample = reply.ok
            if sample is None:
                continue
            key = str(sample.key_expr)
            if key == mine:
                continue
            if "/lease/" in key and keys.last_chunk(key) > stamp:
                continue  # a younger claim: that launcher refuses
            holders.append(key.split(f"/{self.run_id}/", 1)[-1])
        if holders:
            where = ", ".join(self.endpoints) or "the router"
            raise RunIdTaken(f"--run-id {self.run_id}: a run with this id is live on {where} "
                             f"({', '.join(sorted(holders)[:4])}) — fix: give another run id "
                             "(or none: a random one)")

    def _spawn_robot(self, rid: str, rejoin: bool = False) -> Child:
        assert self._zopts is not None
        args = [*self._common(self._zopts), "--robot", rid, "--clock", self.opts.clock,
                "--membership", "launcher"]
        return self._spawn(rid, "robot", "swarmrt.runtime.robot",
                           args + (["--rejoin"] if rejoin else []))

    def _start_monitor(self, z: ZenohOptions) -> None:
        """``swarmrt monitor`` as a child, subscribed before the plant starts ticking. It only
        listens (and drops frames when Rerun is slow), so the run is the same with or without it."""
        args = ["monitor", "--run-id", self.run_id, "--topology", str(self.topology_path),
                "--mode", str(self.opts.monitor), "--every", str(self.opts.monitor_every),
                "--out", str(self.run_dir / "monitor.rrd")]
        for e in z.connect:
            args += ["--connect", e]
        for ov in self.opts.overrides:
            args += ["--set", ov]
        for f in self.opts.faults:
            args += ["--fault", f]
        child = self._spawn("monitor", "monitor", "swarmrt.cli", args)
        # importing Rerun takes seconds on a busy machine: wait longer than for the router
        self._wait_for_any(child, ("recording:", "logging to", "web viewer:"), MONITOR_READY_S)

    def _start_ros2_mirror(self, z: ZenohOptions) -> None:
        """``swarmrt ros2-mirror`` as a child, subscribed before the plant ticks (read-only)."""
        from swarmrt.ros2.mirror import READY_LINE

        args = ["ros2-mirror", "--run-id", self.run_id, "--topology", str(self.topology_path),
                *self.opts.ros2_args, *(a for e in z.connect for a in ("--connect", e))]
        if self.opts.secure_dir is not None:
            args += ["--secure", str(self.opts.secure_dir)]
        for ov in self.opts.overrides:
            args += ["--set", ov]
        child = self._spawn("ros2-mirror", "ros2", "swarmrt.cli", args)
        self._wait_for_any(child, (READY_LINE,), MONITOR_READY_S)

    def _wait_for_any(self, child: Child, lines: tuple[str, ...], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.stop.is_set():  # Ctrl-C while starting: stop now, not after the start-up
                raise UpError(INTERRUPTED_AT_START)
            text = child.log.read_text(errors="replace") if child.log.exists() else ""
            if any(line in text for line in lines):
                return
            if child.proc.poll() is not None:
                raise UpError(f"{child.name} {describe_exit(child.proc.returncode)} at start; "
                              f"see {child.log}")
            time.sleep(0.02)
        raise UpError(f"{child.name} not ready after {timeout:g} s; see {child.log}")

    def _spawn_spare(self, rid: str) -> None:
        """A warm spare for a robot that a ``crash`` fault will restart: loaded and connected in
        advance, it takes over within milliseconds instead of a cold start (~1 s of imports)."""
        assert self._zopts is not None
        n = sum(1 for c in [*self.children.values(), *self.retired] if c.name.startswith(f"{rid}~"))
        args = [*self._common(self._zopts), "--robot", rid, "--clock", self.opts.clock,
                "--membership", "launcher", "--standby"]
        self._spawn(f"{rid}~spare{n + 1}", "spare", "swarmrt.runtime.robot", args,
                    stdin=subprocess.PIPE)

    def _spares_needed(self) -> dict[str, int]:
        """Robot → how many times it will be restarted (``crash`` faults and expanded ``chaos``
        faults): its spare budget. One spare per robot is ready at a time; each takeover starts
        the next while the budget lasts."""
        from swarmrt.chaos import crash_schedule

        need: dict[str, int] = {}
        for f in crash_schedule(self.topology):
            if f.restart:
                need[f.robot] = need.get(f.robot, 0) + 1
        return need

    def _take_over(self, rid: str) -> None:
        """Start robot ``rid`` again: a spare takes over if one is ready, else a cold start."""
        old = self.children[rid]
        self.retired.append(old)
        if old.proc.stdin is not None:  # a spare's pipe: no fd left open per restart
            with contextlib.suppress(OSError):
                old.proc.stdin.close()
        spare = next((c for n, c in self.children.items()
                      if c.role == "spare" and n.startswith(f"{rid}~")
                      and c.proc.poll() is None), None)
        if spare is None or spare.proc.stdin is None:
            self._spawn_robot(rid, rejoin=True)
            return
        del self.children[spare.name]
        spare.proc.stdin.write(b"go\n")
        spare.proc.stdin.flush()
        spare.role = "robot"
        self.children[rid] = spare
        self._spare_budget[rid] -= 1
        if self._spare_budget[rid] > 0:
            self._spawn_spare(rid)

    # -- crash faults (ordered by the supervisor on the bus, carried out here) -----------------

    def _carry_out_orders(self, restarts: list[tuple[float, str]]) -> None:
        while True:
            try:
                what, robot, detail = self.orders.get_nowait()
            except queue.Empty:
                break
            child = self.children.get(robot or "")
            if (what != "crash_order" or child is None or child.role != "robot"
                    or child.killed_by_order):  # already killed, not yet restarted
                continue
            child.killed_by_order = True
            self.token_gone[str(robot)].clear()
            self.exit_relayed[str(robot)].clear()
            with contextlib.suppress(ProcessLookupError):
                child.proc.send_signal(signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.proc.wait(timeout=1.0)
            self._report_exit(str(robot), child, planned=True)
            if detail.get("restart"):
                after = float(detail.get("restart_after") or 0.0)
                # the robot id, not child.name: a spare that took over keeps its own name
                restarts.append((time.monotonic() + after, str(robot)))
        due = [r for r in restarts if r[0] <= time.monotonic()]
        for r in due:
            restarts.remove(r)
            old = self.children[r[1]]
            with contextlib.suppress(subprocess.TimeoutExpired):
                old.proc.wait(timeout=1.0)
            # the old token must be gone (on the router) before the spare declares the same
            # key: else no one is told of the crash — the plant waits in lockstep for a command
            # the spare, which missed that tick's pose, never sends
            self.token_gone[r[1]].wait(TOKEN_GONE_WAIT_S)
            # and the run must have been told it is gone: a member_exit arriving after the
            # spare's first messages would make its neighbours forget the spare
            self.exit_relayed[r[1]].wait(TOKEN_GONE_WAIT_S)
            self._take_over(r[1])

    # -- supervision ---------------------------------------------------------------------------

    def _report_exit(self, rid: str, child: Child, planned: bool) -> None:
        """Tell the run (through the supervisor) that robot ``rid``'s process has exited."""
        if child.exit_reported:
            return
        child.exit_reported = True
        how = describe_exit(child.proc.returncode)
        stdin = self.children["supervisor"].proc.stdin
        if stdin is None:
            return
        robots = self.host_robots.get(rid, [rid])  # a host's exit is each of its robots'
        try:
            for r in robots:
                stdin.write(f"exit {r} {child.proc.pid} {int(planned)} {how}\n".encode())
            stdin.flush()
        except (BrokenPipeError, ValueError):  # the supervisor is gone: the run is ending
            pass

    def _check_children(self) -> str | None:
        """An error that ends the run, or None. A robot killed by a signal (no restart planned)
        is a loss the run survives, degraded; one that exits with an error code is a fault of its
        program (an agent that raised) and ends the run, as the plant or the router dying does."""
        if self.children["plant"].proc.poll() == EXIT_NO_SPACE:  # robots stopped after it
            return (f"no space left on the device of {self.run_dir}: the record stops at tick "
                    f"{self._plant_stats.get('ticks', '?')} — fix: free space, or --out on "
                    "another disk")
        for c in [c for c in self.children.values() if c.role == "robot"]:
            code = c.proc.poll()
            if c.killed_by_order or code is None or code == 0 or c.exit_reported:
                continue
            if code == EXIT_STOPPED_EARLY and not self._run_ended:  # (after run_end: genuine)
                return (f"robot {c.name} (pid {c.proc.pid}) obeyed a stop order "
                        f"{_stop_line(c.log)} before the run's end — not from the supervisor: "
                        f"something else publishes on swarmrt/{self.run_id}/control (a closed "
                        "swarm, --secure, admits only the run's processes)")
            if code == EXIT_STOPPED_EARLY:
                continue
            if code < 0:
                self._report_exit(c.name, c, planned=False)
                print(f"swarmrt up: robot {c.name} (pid {c.proc.pid}) {describe_exit(code)}; "
                      "the run goes on without it (degraded)", file=sys.stderr, flush=True)
                continue
            return (f"robot {c.name} (pid {c.proc.pid}) {describe_exit(code)}"
                    f"{_last_words(c.log)}; see {c.log}")
        router = self.children.get("router")
        if router is not None and router.proc.poll() is not None:
            return (f"the run's router (pid {router.proc.pid}) "
                    f"{describe_exit(router.proc.returncode)}; no process can reach another")
        plant = self.children["plant"]
        code = plant.proc.poll()
        if code not in (None, 0, EXIT_STALLED):
            return f"plant {describe_exit(code)}; see {plant.log}"
        return None

    def stopped_children(self) -> list[str]:
        """Children the OS has stopped (SIGSTOP, a debugger), as ``name (pid N)``."""
        import psutil

        out = []
        for c in self.children.values():
            try:
                if psutil.Process(c.proc.pid).status() in (psutil.STATUS_STOPPED,
                                                            psutil.STATUS_TRACING_STOP):
                    out.append(f"{c.name} (pid {c.proc.pid})")
            except psutil.Error:
                continue
        return out

    def _frozen_note(self) -> str:
        stopped = self.stopped_children()
        return f" — stopped by the OS: {', '.join(stopped)}" if stopped else ""

    def _check_stall(self, now: float) -> str | None:
        """The launcher's own stall watch, for what the plant cannot say itself: the plant (or
        the router between us) silent, or the run's end not coming after the plant finished."""
        limit = self.opts.stall_timeout
        if not limit:
            return None
        plant, sup = self.children["plant"], self.children["supervisor"]
        if plant.proc.poll() is not None:  # finished (or stalled): the supervisor writes the end
            ended = getattr(self, "_plant_ended_at", None)
            if ended is None:
                self._plant_ended_at = ended = now
            if now - ended > limit and sup.proc.poll() is None:
                return (f"stall: the supervisor has not ended the run {limit:g} s after the "
                        f"plant did{self._frozen_note()}")
            return None
        if self._progress_at is None:
            return None  # not ticking yet: the plant's --start-timeout is in charge
        if now - self._progress_at > limit + STALL_MARGIN_S:
            ticks = self._plant_stats.get("ticks")
            return (f"stall: the run has not advanced for {limit:g} s (at tick {ticks}; no word "
                    f"from the plant for {now - (self._plant_seen_at or now):.0f} s)"
                    f"{self._frozen_note()}")
        return None

    def _signal(self, names, sig) -> None:
        for n in names:
            c = self.children.get(n)
            if c is not None and c.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    c.proc.send_signal(sig)

    def watch(self, progress: Progress | None) -> str | None:
        """Block until the supervisor exits; return an error message or None."""
        sup = self.children["supervisor"]
        plant = self.children["plant"]
        error: str | None = None
        restarts: list[tuple[float, str]] = []
        stopping_since: float | None = None
        clock_t = self._clock_t
        assert self._bus is not None, "start() opens this process's session"
        session, subs = self._bus
        self._bus = None
        try:
            while True:
                if sup.proc.poll() is not None:
                    if error is None and sup.proc.returncode != 0:
                        # what made it fail may be a child's (a full disk: the plant's word)
                        with contextlib.suppress(subprocess.TimeoutExpired):
                            plant.proc.wait(timeout=1.0)
                        error = (self._check_children() or f"supervisor "
                                 f"{describe_exit(sup.proc.returncode)}; see {sup.log}")
                    break
                now = time.monotonic()
                if stopping_since is None:
                    if self.stop.is_set():
                        error = error or "interrupted"
                    else:
                        self._carry_out_orders(restarts)
                        error = self._check_children() or self._check_stall(now)
                    if error is not None:
                        self._signal(["plant"], signal.SIGTERM)
                        stopping_since = now
                    elif self._stall is not None:
                        # the plant ended the run (run_end sent): the supervisor writes the
                        # summary and exits by itself, as at a normal end
                        error = self._stall_error()
                        stopping_since = now
                elif (now - stopping_since > STOP_GRACE_S
                      or plant.proc.poll() not in (None, 0, EXIT_STALLED)):
                    # a plant that died will not end the record: no grace to wait for
                    self._signal(["supervisor"], signal.SIGTERM)
                    if now - stopping_since > STOP_GRACE_S + 0.4:
                        break
                if progress is not None:
                    progress(clock_t[0], self.topology.sim.duration)
                time.sleep(0.05)
        finally:
            for sub in subs:
                sub.undeclare()
            session.close()
        if error is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                plant.proc.wait(timeout=1.0)  # its exit code says whether it stalled
            if self._stall is not None or plant.proc.poll() == EXIT_STALLED:
                error = self._stall_error() or "stall: the plant ended the run (see its log)"
        return error

    def _stall_error(self) -> str | None:
        """The plant's stall event, with what the OS says of the robots it waited for."""
        if self._stall is None:
            return None
        reason = str(self._stall.get("reason") or "stall")
        waiting = set(self._stall.get("waiting") or [])
        stopped = [s for s in self.stopped_children() if s.split(" ", 1)[0] in waiting]
        if stopped:
            reason += f" — stopped by the OS: {', '.join(stopped)}"
        return reason

    def _bus_session(self, zopts: ZenohOptions, clock_t: list[float]):
        """This process's own (read-only) session: the clock for progress, the supervisor's
        crash orders, the robots' liveliness (a killed robot's token gone). Callbacks only
        record or enqueue."""
        import zenoh

        from swarmrt import keys, messages
        from swarmrt.runtime.zconfig import open_session

        try:
            session = open_session(zopts)
        except zenoh.ZError as exc:  # e.g. the router not answering in time on a loaded machine
            raise UpError(f"cannot open a Zenoh session to the run ({', '.join(zopts.connect)}): "
                          f"{exc}") from None

        def on_clock(sample) -> None:
            with contextlib.suppress(messages.BadMessage):
                clock_t[0] = messages.decode(sample.payload.to_bytes(), "clock")["t"]

        def on_event(sample) -> None:
            try:
                m = messages.decode(sample.payload.to_bytes(), "event")
            except messages.BadMessage:
                return
            if m["what"] == "crash_order":
                self.orders.put((m["what"], m["robot"], m["detail"]))
            elif m["what"] == "stall":
                self._stall = m["detail"]
            elif m["what"] == "run_end":  # the supervisor's stop follows: robots end early
                self._run_ended = True

        def on_control(sample) -> None:
            try:
                m = messages.decode(sample.payload.to_bytes(), "event")
            except messages.BadMessage:
                return
            relayed = self.exit_relayed.get(m["robot"] or "")
            if m["what"] == "member_exit" and relayed is not None:
                relayed.set()

        def on_plant_stats(sample) -> None:
            try:
                m = messages.decode(sample.payload.to_bytes(), "stats")
            except messages.BadMessage:
                return
            now = time.monotonic()
            ticks = m["counters"].get("ticks")
            if ticks != self._plant_stats.get("ticks") or self._progress_at is None:
                self._progress_at = now
            self._plant_stats, self._plant_seen_at = m["counters"], now

        def on_alive(sample) -> None:
            gone = self.token_gone.get(keys.last_chunk(str(sample.key_expr)))
            if gone is not None and sample.kind == zenoh.SampleKind.DELETE:
                gone.set()

        subs = [session.declare_subscriber(keys.event(self.run_id), on_event),
                session.declare_subscriber(keys.control(self.run_id), on_control),
                session.declare_subscriber(keys.stats(self.run_id, "plant"), on_plant_stats),
                session.liveliness().declare_subscriber(keys.all_alive(self.run_id), on_alive)]
        if self.show_progress:
            # the clock comes every tick (a delivery per tick, ~0.1 ms of CPU here): only for a
            # progress display, read on the Zenoh thread, no hand-over to a Python thread
            subs.append(session.declare_subscriber(keys.clock(self.run_id), direct(on_clock)))
        return session, subs

    def shutdown(self) -> None:
        """Stop every child still running: SIGTERM, a grace period, then SIGKILL to the group."""
        if self._bus is not None:  # start() opened it, watch() never ran
            session, subs = self._bus
            self._bus = None
            for sub in subs:
                sub.undeclare()
            session.close()
        for mon in filter(None, (self.children.get("monitor"), self.children.get("ros2-mirror"))):
            try:  # it ends by itself after the last tick; give it a moment to flush the recording
                mon.proc.wait(timeout=0.5 if self.stop.is_set() else MONITOR_FLUSH_S)
            except subprocess.TimeoutExpired:
                mon.proc.send_signal(signal.SIGTERM)
        for c in self.children.values():
            if c.role == "spare" and c.proc.stdin is not None:
                with contextlib.suppress(OSError):
                    c.proc.stdin.close()  # an unused spare ends on end of input
        order = [n for n, c in self.children.items() if c.role in ("robot", "spare")]
        order += ["plant", "supervisor", "monitor", "ros2-mirror"]
        # a process the OS has stopped would hold every wait below: it is ended first
        stopped = {s.split(" ", 1)[0] for s in self.stopped_children()}
        self._signal([n for n in self.children if n in stopped], signal.SIGKILL)
        self._signal(order, signal.SIGTERM)
        deadline = time.monotonic() + 1.5
        for n in order:
            c = self.children.get(n)
            if c is None:
                continue
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=max(0.01, deadline - time.monotonic()))
        router = self.children.get("router")
        if router is not None and router.proc.poll() is None:
            router.proc.send_signal(signal.SIGTERM)
            with contextlib.suppress(subprocess.TimeoutExpired):
                router.proc.wait(timeout=1.0)
        if self.pgid is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(self.pgid, signal.SIGKILL)
        for c in [*self.children.values(), *self.retired]:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=1.0)


def run_up(
    topology: Topology,
    topology_path: Path,
    run_dir: Path,
    opts: UpOptions | None = None,
    progress: Progress | None = None,
    on_start: Callable[[str, tuple[str, ...]], None] | None = None,
) -> UpResult:
    """Run ``topology`` as separate processes and wait for the summary. ``on_start(run_id,
    endpoints)`` is called once every process is started (the endpoints a monitor attaches to)."""
    opts = opts or UpOptions()
    launcher = Launcher(topology, topology_path, run_dir, opts)
    launcher.show_progress = progress is not None
    write_run_start(run_dir, topology, topology_path, mode="up", clock=opts.clock,
                    overrides=opts.overrides, run_id=launcher.run_id)
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda s, f: launcher.stop.set())
    error: str | None = None
    try:
        launcher.start()
        if on_start is not None:
            on_start(launcher.run_id, launcher.endpoints)
        error = launcher.watch(progress)
    except RunIdTaken:
        _unwrite_run_start(Path(run_dir))  # nothing was started: no run folder is left
        raise
    except UpError as exc:
        error = str(exc)
    finally:
        launcher.shutdown()
        for sig, h in previous.items():
            signal.signal(sig, h)
    summary = None
    path = Path(run_dir) / SUMMARY
    if path.exists():
        summary = json.loads(path.read_text())
    pids = {n: c.proc.pid for n, c in launcher.children.items()}
    if summary is None and error is None:
        error = f"the run ended without a summary; see {Path(run_dir) / 'logs'}"
    if summary is not None and error is None and summary.get("error"):
        error = str(summary["error"])  # the supervisor's word: a stall, lost messages
    if error is not None and error != "interrupted":
        summary = _record_error(Path(run_dir), summary, error)
    return UpResult(run_dir=Path(run_dir), run_id=launcher.run_id, summary=summary, pids=pids,
                    error=error)


def _unwrite_run_start(run_dir: Path) -> None:
    """A run refused before it started leaves no run folder behind (what run_up wrote)."""
    from swarmrt.run import RUN_INFO, TOPOLOGY_COPY

    for name in (RUN_INFO, TOPOLOGY_COPY):
        with contextlib.suppress(OSError):
            (run_dir / name).unlink()
    for d in (run_dir / "logs", run_dir):
        with contextlib.suppress(OSError):
            d.rmdir()  # only when empty


def _record_error(run_dir: Path, summary: dict[str, Any] | None,
                  error: str) -> dict[str, Any] | None:
    """The error that ended the run, in ``summary.json`` (``complete: false``); the summary is
    rebuilt from the record when the supervisor could not write one (router or supervisor
    gone or frozen)."""
    from swarmrt.run import RunFolderError, summarize_run

    if summary is None:
        try:
            summary = summarize_run(run_dir)
        except (RunFolderError, OSError, ValueError):
            return None  # nothing was recorded: nothing to summarise
    summary["complete"] = False
    summary["error"] = error
    try:
        write_json_atomic(run_dir / SUMMARY, summary)
    except OSError:
        return None  # a full disk: the error is said on the terminal, nothing half-written
    return summary

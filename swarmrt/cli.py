"""The ``swarmrt`` command line: a thin typer layer over ``run_*`` functions."""

from __future__ import annotations

import contextlib
import signal
import sys


def _interrupted_while_loading(signum, frame):  # Ctrl-C before the command runs: no traceback
    import os

    os.write(2, b"interrupted\n")  # not sys.stderr: the signal may come in the middle of its use
    raise SystemExit(130)


# the imports below take a second on a loaded host; main() handles Ctrl-C from then on (a
# handler can only be set from the main thread: elsewhere nothing changes)
_default_sigint = None
with contextlib.suppress(ValueError):
    _default_sigint = signal.signal(signal.SIGINT, _interrupted_while_loading)

import time  # noqa: E402 (after the handler: Ctrl-C during these imports is one line)
from pathlib import Path  # noqa: E402
from typing import Annotated  # noqa: E402

import typer  # noqa: E402
from rich.console import Console  # noqa: E402
from rich.text import Text  # noqa: E402

from swarmrt import __version__  # noqa: E402
from swarmrt.helpstyle import conventional_help  # noqa: E402
from swarmrt.topology import Topology, TopologyError, load_topology  # noqa: E402

app = typer.Typer(
    name="swarmrt",
    help="Distributed leader–follower formation control of unicycle robots over Zenoh.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain help: help texts quote units and paths ("[s]", "swarmrt[bench]") that Rich markup
    # would swallow
    rich_markup_mode=None,
)
# wide enough for the metrics table when output is not a terminal (pipes, CI logs). No markup:
# what is printed quotes paths, ids, errors and units ("[m]") that Rich would take for tags;
# styled text is built as rich.text.Text
console = Console(width=None if sys.stdout.isatty() else 160, markup=False)
err_console = Console(stderr=True, width=None if sys.stderr.isatty() else 160, markup=False)

EXIT_INVALID = 2

TopologyArg = Annotated[
    Path,
    typer.Argument(help="Scenario file (TOML), e.g. topologies/triangle.toml"),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set", help="Override a topology key, KEY=VALUE (repeatable), e.g. estimator.gamma=5"
    ),
]

ImportOpt = Annotated[
    list[str] | None,
    typer.Option("--import", help="Import MODULE (a dotted name, or a .py file) whose "
                 "@register_agent classes the topology names (repeatable); adds to [agents] "
                 "modules, in every process of the run"),
]


def with_imports(overrides: list[str] | None, imports: list[str] | None) -> list[str]:
    """``--set`` overrides followed by those of ``--import`` (appends to ``[agents] modules``)."""
    from swarmrt.topology import import_override

    return [*(overrides or []), *(import_override(m) for m in imports or ())]


ReportFlag = Annotated[
    bool,
    typer.Option("--report", help="At the end, write figures and report.md into the run folder"),
]
RecordOpt = Annotated[
    list[str] | None,
    typer.Option("--record", help="At the end, also write the record as mcap, rosbag2 or "
                 "parquet into the run folder (repeatable; as `swarmrt export`)"),
]


def _check_record(formats: list[str] | None) -> list[str]:
    """``--record`` values, checked before anything runs."""
    from swarmrt.export import FORMATS

    for fmt in formats or ():
        if fmt not in FORMATS:
            raise fail(f"--record {fmt!r}: use one of {', '.join(FORMATS)}")
    return list(formats or ())


def fail(message: str, code: int = EXIT_INVALID) -> typer.Exit:
    """Print a one-line error and return the Exit to raise."""
    # a Text, not markup: messages quote user input, which may contain "[/]" or ":emoji:"
    err_console.print(Text.assemble(("error:", "bold red"), " ", message), soft_wrap=True)
    return typer.Exit(code)


MonitorOpt = Annotated[
    str | None,
    typer.Option(help="Log to Rerun: save (monitor.rrd in the run folder), spawn, web, connect=URL"),  # noqa: E501
]
MonitorEveryOpt = Annotated[int, typer.Option(help="Monitor: log every n-th tick (and the last)")]


def _monitor_mode(text: str | None, every: int = 1):
    """Parse ``--monitor`` (None: no monitor); exits with a one-line error when it is invalid."""
    if every < 1:
        raise fail(f"--monitor-every {every}: must be ≥ 1")
    if text is None:
        return None
    from swarmrt.monitor import MonitorMode

    try:
        return MonitorMode.parse(text)
    except ValueError as exc:
        raise fail(str(exc)) from None


def load_or_exit(path: Path, overrides: list[str] | None = None, duration: float | None = None,
                 faults: list[str] | None = None) -> Topology:
    ov = list(overrides or [])
    if duration is not None:
        ov.append(duration_override(duration))
    try:
        return load_topology(path, ov, faults or (), agents=True)
    except TopologyError as exc:
        msg = str(exc)
        if duration is not None:  # the user typed --duration, not --set
            msg = msg.replace(f"--set {duration_override(duration)}", f"--duration {duration:g}")
        raise fail(msg) from None


#: what a run writes into its folder (``--force`` removes exactly these before a new run)
RUN_FILES = ("summary.json", "timeseries.csv", "run.json", "topology.toml", "report.md",
             "monitor.rrd", "access_control.json5")
RUN_FOLDERS = ("figures", "logs")

OutOpt = Annotated[Path | None, typer.Option(
    help="Run folder (default runs/<timestamp>-<name>/); refused if it holds a run, see --force")]
ForceOpt = Annotated[bool, typer.Option(
    "--force", help="Reuse an --out folder that holds a run: its files are removed first")]


def prepare_out(out: Path | None, topo: Topology, force: bool) -> Path:
    """The run folder: ``out`` (created), or a new ``runs/<timestamp>-<name>/``. One-line errors
    for a file, a folder that cannot be created, or one holding a run (unless ``force``, which
    removes that run's files — and only those — so no stale figure is left)."""
    import shutil

    from swarmrt.run import default_run_dir

    if out is None:
        return default_run_dir(topo)
    if out.exists() and not out.is_dir():
        raise fail(f"--out {out}: is a file, not a folder — fix: give a folder")
    held = [n for n in (*RUN_FILES, *RUN_FOLDERS) if (out / n).exists()]
    if held and not force:
        raise fail(f"--out {out}: holds a run already ({', '.join(held)}) — fix: give a new "
                   "folder, or --force to replace that run")
    try:
        for n in held:
            if (out / n).is_dir():
                shutil.rmtree(out / n)
            else:
                (out / n).unlink()
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".swarmrt-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise fail(f"--out {out}: cannot write there ({exc.strerror or exc}) — fix: give a "
                   "folder you can write to") from None
    return out


def duration_override(duration: float) -> str:
    """``--duration S`` as the ``--set`` override it is (what child processes are given)."""
    return f"sim.duration={duration!r}"


FaultOpt = Annotated[
    list[str] | None,
    typer.Option("--fault", help="Inject a fault, 'KIND key=value …' (repeatable), e.g. "
                 "'loss links=* rate=0.3', 'delay links=R1->R2 ms=100 start=10 end=30'"),
]


def warn_faults(topo: Topology) -> None:
    """Print the fault schedule's warnings (e.g. a switch that breaks the spanning tree)."""
    from swarmrt.faults import fault_warnings

    for w in fault_warnings(topo):
        err_console.print(Text.assemble(("warning:", "bold yellow"), " ", w), highlight=False,
                          soft_wrap=True)


def _version(value: bool) -> None:
    if value:
        console.print(f"swarmrt {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit")] = False,
) -> None:
    """swarmrt: each robot its own process, a plant, a supervisor — or all in one (`sim`)."""


@app.command()
def validate(topology: TopologyArg, set_: SetOpt = None, fault: FaultOpt = None,
             import_: ImportOpt = None) -> None:
    """Check a scenario file: exit 0 when valid, 2 with one line naming the problem.

    Fault schedules that break the spanning tree are warnings (stderr), not errors."""
    topo = load_or_exit(topology, with_imports(set_, import_), faults=fault)
    warn_faults(topo)
    console.print(
        f"{topology}: ok — {len(topo.robots)} robots ({topo.leader_id} leads), "
        f"{len(topo.graph.edges)} edges, {topo.sim.duration:g} s at dt = {topo.sim.dt:g} s",
        highlight=False,
        markup=False,
    )


@app.command()
def sim(
    topology: TopologyArg,
    duration: Annotated[float | None, typer.Option(help="Override sim.duration [s]")] = None,
    out: OutOpt = None,
    set_: SetOpt = None,
    fault: FaultOpt = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
    report_: ReportFlag = False,
    monitor: MonitorOpt = None,
    monitor_every: MonitorEveryOpt = 1,
    import_: ImportOpt = None,
    force: ForceOpt = False,
    record: RecordOpt = None,
) -> None:
    """Run the scenario in one process (the reference for every other runtime)."""
    import traceback
    from contextlib import ExitStack

    from swarmrt.agent import AgentError
    from swarmrt.console import metrics_table, sim_progress
    from swarmrt.sim import run_sim

    topo = load_or_exit(topology, with_imports(set_, import_), duration, fault)
    warn_faults(topo)
    from swarmrt.faults import PROCESS_KINDS

    crash = [f for f in topo.faults if f.kind in PROCESS_KINDS]
    if crash:
        raise fail(f"{crash[0].kind} faults stop and restart robot processes; "
                   "run them with `swarmrt up`")
    mode = _monitor_mode(monitor, monitor_every)
    formats = _check_record(record)
    run_dir = prepare_out(out, topo, force)
    started = time.perf_counter()
    show = progress and sys.stderr.isatty()
    with ExitStack() as stack:
        on_tick = None
        if mode is not None:
            from swarmrt.monitor import sim_monitor

            try:
                on_tick = stack.enter_context(sim_monitor(
                    topo, mode, run_dir, every=monitor_every,
                    report=lambda s: err_console.print(s, highlight=False)))
            except (RuntimeError, TimeoutError, OSError) as exc:
                raise fail(f"--monitor {monitor}: {exc}") from None
        with sim_progress(err_console, f"sim {topo.name}", topo.sim.duration, show) as update:

            def progress_cb(k: int, ticks: int) -> None:
                if time.perf_counter() - started > 1.0:
                    update(k, ticks)

            try:
                result = run_sim(topo, run_dir, topology_path=topology, progress=progress_cb,
                                 base_dir=topology.parent, on_tick=on_tick)
            except AgentError as exc:
                log = run_dir / "logs" / f"{exc.robot}.log"
                log.parent.mkdir(parents=True, exist_ok=True)
                log.write_text("".join(traceback.format_exception(exc.__cause__)),
                               encoding="utf-8")
                raise fail(f"{exc} — its traceback: {log}", code=1) from None
            except OSError as exc:  # the run folder's disk filled (or went away) mid-run
                raise fail(f"cannot write the run folder {run_dir} ({exc.strerror or exc}) — "
                           "fix: free space, or --out on another disk", code=1) from None
            except KeyboardInterrupt:
                interrupted = _summarize_interrupted(run_dir, time.perf_counter() - started)
                console.print(metrics_table(interrupted, topo))
                console.print(f"run folder: {run_dir}", highlight=False)
                raise fail(f"interrupted at t = {interrupted['recorded_until_s']:g} s of "
                           f"{topo.sim.duration:g} s; the summary is of what was recorded",
                           code=130) from None
    console.print(metrics_table(result.summary, topo))
    if topo.faults:
        console.print(fault_line(result.summary), highlight=False)
    console.print(f"run folder: {result.run_dir}", highlight=False)
    if report_:
        write_report(result.run_dir, topo)
    for fmt in formats:
        write_export(result.run_dir, fmt)


def _summarize_interrupted(run_dir: Path, wall_s: float) -> dict:
    """The summary of a ``sim`` stopped by Ctrl-C, from its record (``"complete": false``)."""
    from swarmrt.run import summarize_run

    return summarize_run(run_dir, force=True, wall_time_s=wall_s)


def fault_line(summary: dict) -> str:
    """One line of ``summary.faults``: estimate messages sent, delivered, dropped, delayed."""
    f = summary.get("faults") or {}
    t = f.get("total") or {}
    frac = t.get("drop_fraction")
    line = (f"faults: {len(f.get('specs', []))} — estimates sent {t.get('sent')}, delivered "
            f"{t.get('delivered')}, dropped {t.get('dropped')}"
            + (f" ({100 * frac:.1f} %)" if frac is not None else "")
            + f", delayed {t.get('delayed')}")
    if f.get("topology_switches"):
        line += f", {len(f['topology_switches'])} topology switch(es)"
    if f.get("disturbances"):
        line += f", {len(f['disturbances'])} disturbance(s)"
    return line


@app.command(name="monitor")
def monitor_cmd(
    run_id: Annotated[str, typer.Option(help="Run id of the swarm to watch")],
    connect: Annotated[list[str] | None, typer.Option(
        help="Zenoh endpoint (repeatable); default tcp/127.0.0.1:7447")] = None,
    mode: Annotated[str, typer.Option(
        help="save (an .rrd), spawn (native viewer), web (web viewer on 127.0.0.1), connect=URL",
    )] = "save",
    out: Annotated[Path | None, typer.Option(
        help="save: the .rrd path (default runs/monitor-<run id>.rrd)")] = None,
    topology: Annotated[Path | None, typer.Option(
        help="Scenario file; default: ask the swarm (swarmrt/<run>/topology)")] = None,
    set_: SetOpt = None,
    fault: FaultOpt = None,
    every: Annotated[int, typer.Option(help="Log every n-th tick (and the last)")] = 1,
    queue: Annotated[int, typer.Option(
        help="Frames buffered before the monitor drops (and counts) new ones")] = 512,
    zmode: Annotated[str, typer.Option(help="Zenoh mode of this session: client, peer")] = "client",
    zenoh_config: Annotated[Path | None, typer.Option(
        help="Zenoh JSON5 config file used as the base")] = None,
    idle_timeout: Annotated[float | None, typer.Option(
        help="Stop after this many seconds without a message")] = None,
    wait: Annotated[float, typer.Option(
        help="Seconds to wait for the router and the swarm to appear (the monitor may start "
        "first)")] = 300.0,
) -> None:
    """Watch a running swarm over Zenoh (subscriber only) and log it to Rerun.

    `swarmrt up` prints the run id and the endpoint to give here when it starts."""
    import threading

    from swarmrt.keys import check_run_id
    from swarmrt.monitor import run_monitor
    from swarmrt.runtime.proc import install_stop_handlers

    try:
        check_run_id(run_id)
    except ValueError as exc:
        raise fail(str(exc)) from None
    parsed = _monitor_mode(mode, every)
    assert parsed is not None
    if zmode not in ("client", "peer"):
        raise fail(f"--zmode {zmode!r}: use client or peer")
    if zenoh_config is not None and not zenoh_config.is_file():
        raise fail(f"--zenoh-config {zenoh_config}: file not found")
    if wait < 0:
        raise fail(f"--wait {wait:g}: must be ≥ 0 seconds")
    topo = load_or_exit(topology, set_, faults=fault) if topology is not None else None
    if parsed.kind == "save" and out is None:
        out = Path("runs") / f"monitor-{run_id}.rrd"
    stop = threading.Event()
    install_stop_handlers(stop)
    try:
        counters = run_monitor(
            run_id, parsed, topology=topo, connect=connect or (), zmode=zmode,
            zenoh_config=zenoh_config, out=out, every=every, queue_frames=queue, stop=stop,
            idle_timeout_s=idle_timeout, report=lambda s: err_console.print(s, highlight=False),
            wait_s=wait,
        )
    except LookupError as exc:
        raise fail(str(exc), code=1) from None
    except TimeoutError as exc:
        raise fail(str(exc), code=1) from None
    except (RuntimeError, OSError) as exc:
        raise fail(f"--mode {mode}: {exc}") from None
    c = counters
    span = ("" if c.first_tick is None else
            f" (ticks {c.first_tick}…{c.last_tick}"
            + (f"; attached at tick {c.first_tick}: earlier ticks were not seen"
               if c.first_tick > 0 else "") + ")")
    console.print(
        f"monitor {run_id}: {c.frames_logged} frames logged{span}, {c.frames_dropped} dropped, "
        f"{c.frames_incomplete} incomplete, {c.events} events, {c.bad_messages} bad messages "
        f"(stopped by {c.stopped_by or 'error'})",
        highlight=False,
    )


ClockOpt = Annotated[
    str,
    typer.Option("--clock", help="lockstep (deterministic) or realtime (wall clock at 1/dt)"),
]
JobsOpt = Annotated[
    int | None,
    typer.Option(help="Runs at once (default: core count for sim, 1 for up)"),
]


@app.command(name="ros2-mirror")
def ros2_mirror_cmd(
    run_id: Annotated[str, typer.Option(help="Run id of the swarm to mirror")],
    connect: Annotated[list[str] | None, typer.Option(
        help="Zenoh endpoint (repeatable); default tcp/127.0.0.1:7447")] = None,
    topology: Annotated[Path | None, typer.Option(
        help="Scenario file; default: ask the swarm (swarmrt/<run>/topology)")] = None,
    set_: SetOpt = None,
    domain: Annotated[int, typer.Option(help="ROS_DOMAIN_ID of the ROS 2 side")] = 0,
    distro: Annotated[str, typer.Option(
        help="jazzy (keys carry RIHS01 type hashes) or humble (TypeHashNotSupported)")] = "jazzy",
    key_style: Annotated[str, typer.Option(
        help="rmw_zenoh (domain/topic/type/hash, attachments, graph tokens) or ros2dds "
             "(zenoh-bridge-ros2dds: bare topic keys)")] = "rmw_zenoh",
    cmd_type: Annotated[str, typer.Option(
        help="/<id>/cmd_vel as TwistStamped (Jazzy's diff-drive controller, Nav2) or Twist")
    ] = "TwistStamped",
    robot_topics: Annotated[bool, typer.Option(
        help="Publish /<id>/odom and /<id>/cmd_vel (off when real robots own them: --plant ros2)",
    )] = True,
    zmode: Annotated[str, typer.Option(help="Zenoh mode of this session: client, peer")] = "client",
    zenoh_config: Annotated[Path | None, typer.Option(
        help="Zenoh JSON5 config file used as the base")] = None,
    secure: Annotated[Path | None, typer.Option(
        help="Closed swarm: the folder of `swarmrt certs` (this process: `ros2`)")] = None,
) -> None:
    """Mirror a running swarm as ROS 2 topics over Zenoh (rmw_zenoh conventions), read-only."""
    import threading

    import zenoh

    from swarmrt.keys import check_run_id
    from swarmrt.monitor import fetch_topology
    from swarmrt.ros2.mirror import MirrorOptions, run_mirror
    from swarmrt.runtime.proc import install_stop_handlers, watch_parent
    from swarmrt.runtime.zconfig import ZenohOptions, open_session

    opts = MirrorOptions(domain=domain, distro=distro, key_style=key_style, cmd_type=cmd_type,
                         robot_topics=robot_topics)
    try:
        check_run_id(run_id)
        opts.check()
    except ValueError as exc:
        raise fail(str(exc)) from None
    if zmode not in ("client", "peer"):
        raise fail(f"--zmode {zmode!r}: use client or peer")
    if zenoh_config is not None and not zenoh_config.is_file():
        raise fail(f"--zenoh-config {zenoh_config}: file not found")
    topo = load_or_exit(topology, set_) if topology is not None else None
    zopts = ZenohOptions(mode=zmode, connect=tuple(connect or ("tcp/127.0.0.1:7447",)),  # type: ignore[arg-type]
                         config_file=zenoh_config, secure_dir=secure,
                         identity="ros2" if secure is not None else None)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    try:
        session = open_session(zopts)
    except (zenoh.ZError, OSError, ValueError) as exc:
        raise fail(f"cannot open a Zenoh session ({', '.join(zopts.connect)}): {exc}",
                   code=1) from None
    try:
        topo = topo or fetch_topology(session, run_id)
        counters = run_mirror(session, run_id, topo, opts, stop,
                              report=lambda s: console.print(s, highlight=False))
    except LookupError as exc:
        raise fail(str(exc), code=1) from None
    except ValueError as exc:
        raise fail(str(exc)) from None
    finally:
        session.close()
    console.print(f"ros2-mirror {run_id}: {counters['published']} messages published, "
                  f"{counters['dropped_bad']} bad, {counters['tf_incomplete']} incomplete /tf, "
                  f"{counters['odom_twist_inferred']} odometry twists inferred", highlight=False)


@app.command()
def up(
    topology: TopologyArg,
    duration: Annotated[float | None, typer.Option(help="Override sim.duration [s]")] = None,
    out: OutOpt = None,
    set_: SetOpt = None,
    clock: ClockOpt = "lockstep",
    run_id: Annotated[str | None, typer.Option(
        help="Run id (namespaces every key); default <name>-<random>")] = None,
    connect: Annotated[list[str] | None, typer.Option(help=(
        "Zenoh endpoint to connect to (repeatable); default: a private router on a free "
        "loopback port"))] = None,
    listen: Annotated[list[str] | None, typer.Option(
        help="Another endpoint for the run's router to listen on (repeatable), e.g. "
        "tcp/127.0.0.1:7447 (where a monitor or other hosts attach)")] = None,
    zenoh_config: Annotated[Path | None, typer.Option(
        help="Zenoh JSON5 config file used as the base")] = None,
    zmode: Annotated[str, typer.Option(help=(
        "client: every process talks through the run's router (default); peer: robots, plant "
        "and supervisor exchange samples directly (found through the router); measured no "
        "faster on a 2-core machine (docs/benchmarks.md)"))] = "client",
    start_timeout: Annotated[float, typer.Option(
        help="Seconds the plant waits for every robot at the start")] = 30.0,
    stall_timeout: Annotated[float, typer.Option(
        help="End the run (exit 1, complete false) when it has not advanced for this many "
             "seconds (a frozen or hung process); 0: wait for ever")] = 120.0,
    secure: Annotated[Path | None, typer.Option(
        help="Closed swarm: certificates of `swarmrt certs DIR` (mutual TLS + access control)",
    )] = None,
    fault: FaultOpt = None,
    report: Annotated[bool, typer.Option(
        "--report", help="Write figures and report.md at the end")] = False,
    monitor: Annotated[str | None, typer.Option(
        help="Watch the swarm in Rerun: save (RUN/monitor.rrd), spawn, web, connect=URL")] = None,
    monitor_every: Annotated[int, typer.Option(help="Monitor: log every n-th tick")] = 1,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
    ros2: Annotated[str | None, typer.Option(
        help="mirror: the swarm as ROS 2 topics (`swarmrt ros2-mirror` as a child)")] = None,
    ros2_domain: Annotated[int, typer.Option(help="ROS 2 side: ROS_DOMAIN_ID")] = 0,
    ros2_distro: Annotated[str, typer.Option(help="ROS 2 side: jazzy or humble")] = "jazzy",
    ros2_key_style: Annotated[str, typer.Option(
        help="ROS 2 side: rmw_zenoh or ros2dds keys")] = "rmw_zenoh",
    ros2_cmd_type: Annotated[str, typer.Option(
        help="ROS 2 side: /<id>/cmd_vel as TwistStamped or Twist")] = "TwistStamped",
    plant: Annotated[str, typer.Option(
        help="sim (the kinematic plant) or ros2: ROS 2 robots driven through /<id>/cmd_vel, "
             "observed through /<id>/odom (real time only)")] = "sim",
    ros2_pose_topic: Annotated[str, typer.Option(
        help="--plant ros2: the pose topic, {id} = robot id")] = "/{id}/odom",
    ros2_pose_type: Annotated[str, typer.Option(
        help="--plant ros2: Odometry or PoseStamped (motion capture)")] = "Odometry",
    ros2_frame_offset: Annotated[list[str] | None, typer.Option(
        help="--plant ros2: ID=x,y,theta, the robot's odometry frame in the world (repeatable)",
    )] = None,
    ros2_anchor: Annotated[str, typer.Option(
        help="--plant ros2: start = place each odometry frame so that the first odometry is "
             "the robot's scenario pose; none = odometry is in the world frame")] = "none",
    ros2_watchdog: Annotated[float, typer.Option(
        help="--plant ros2: odometry older than this many seconds → cmd_vel (0, 0)")] = 0.5,
    import_: ImportOpt = None,
    force: ForceOpt = False,
    record: RecordOpt = None,
    robots_per_process: Annotated[int | None, typer.Option(
        help="Run K robots' agents in each robot process, one batched message per flush "
             "(the topology's [runtime] robots_per_process; default 1: a process per robot)")
    ] = None,
) -> None:
    """Run the swarm as separate OS processes over Zenoh: router, supervisor, plant, one per robot.
    """
    from swarmrt.console import metrics_table, sim_progress
    from swarmrt.keys import check_run_id
    from swarmrt.runtime.up import RunIdTaken, UpOptions, run_up
    from swarmrt.runtime.zconfig import ZenohOptions

    if clock not in ("lockstep", "realtime"):
        raise fail(f"--clock {clock!r}: use lockstep or realtime")
    formats = _check_record(record)
    if robots_per_process is not None and robots_per_process < 1:
        raise fail(f"--robots-per-process {robots_per_process}: give K ≥ 1")
    if robots_per_process is not None:  # an override: every child loads the same topology
        set_ = [*(set_ or []), f"runtime.robots_per_process={robots_per_process}"]
    overrides = with_imports(set_, import_)
    topo = load_or_exit(topology, overrides, duration, fault)
    if duration is not None:
        overrides.append(duration_override(duration))
    warn_faults(topo)
    if run_id is not None:
        try:
            check_run_id(run_id)
        except ValueError as exc:
            raise fail(str(exc)) from None
    if zenoh_config is not None and not zenoh_config.is_file():
        raise fail(f"--zenoh-config {zenoh_config}: file not found")
    if zmode not in ("client", "peer"):
        raise fail(f"--zmode {zmode!r}: use client or peer")
    if start_timeout < 0 or stall_timeout < 0:
        raise fail("--start-timeout and --stall-timeout are seconds ≥ 0")
    if listen and (connect or zenoh_config is not None):
        raise fail("--listen is for the run's own router: with --connect/--zenoh-config there "
                   "is none (start `swarmrt router --listen …` yourself and --connect to it)")
    if listen and secure is not None and any(not e.startswith("tls/") for e in listen):
        raise fail(f"--listen {', '.join(listen)}: a closed swarm (--secure) listens on tls/ "
                   "endpoints only, e.g. --listen tls/10.0.0.1:7447")
    if zmode == "peer" and (secure is not None or connect or zenoh_config is not None):
        raise fail("--zmode peer is for the run's own router: drop --secure/--connect/"
                   "--zenoh-config (peers would bypass the router's access control)")
    if secure is not None:
        secure = _check_secure_dir(secure, topo)
        if connect or zenoh_config is not None:
            raise fail("--secure starts its own TLS router: drop --connect/--zenoh-config "
                       "(for several machines, start the roles one by one, see the README)")
        if monitor is not None:
            raise fail("--monitor does not speak TLS yet: run a closed swarm without it")
    ros2_args = _ros2_args(ros2, topo, ros2_domain, ros2_distro, ros2_key_style, ros2_cmd_type)
    plant_args = _ros2_plant_args(plant, clock, secure, topo, ros2_domain, ros2_distro,
                                  ros2_key_style, ros2_cmd_type, ros2_pose_topic, ros2_pose_type,
                                  ros2_frame_offset or [], ros2_anchor, ros2_watchdog)
    if plant == "ros2" and ros2 is not None:
        ros2_args += ("--no-robot-topics",)  # the robots and the plant own odom and cmd_vel
    if monitor is not None:
        _monitor_mode(monitor, monitor_every)  # a bad mode is a one-line error before anything runs
    from swarmrt.runtime.up import hosts_refusal

    refusal = hosts_refusal(topo, UpOptions(secure_dir=secure, monitor=monitor, ros2=ros2,
                                            plant=plant, clock=clock))
    if refusal is not None:  # before the run folder is made
        raise fail(refusal)
    run_dir = prepare_out(out, topo, force)
    opts = UpOptions(
        ros2=ros2,
        ros2_args=ros2_args,
        plant=plant,
        plant_args=plant_args,
        secure_dir=secure,
        clock=clock,
        run_id=run_id,
        zenoh=ZenohOptions(connect=tuple(connect or ()), listen=tuple(listen or ()),
                           config_file=zenoh_config),
        peers=zmode == "peer",
        start_timeout=start_timeout,
        stall_timeout=stall_timeout,
        overrides=tuple(overrides),
        faults=tuple(fault or ()),
        monitor=monitor,
        monitor_every=monitor_every,
    )
    show = progress and sys.stderr.isatty()
    def started(rid: str, endpoints: tuple[str, ...]) -> None:
        where = endpoints[0] if endpoints else "tcp/127.0.0.1:7447"
        console.print(f"up {topo.name}: run id {rid}, router {', '.join(endpoints) or where}, "
                      f"run folder {run_dir}; watch it: swarmrt monitor --run-id {rid} "
                      f"--connect {where}", highlight=False, soft_wrap=True)

    k = topo.runtime.robots_per_process
    robots_text = (f"{len(topo.robots)} robot processes" if k == 1 else
                   f"{len(topo.hosts())} processes of up to {k} robots")
    console.print(f"up {topo.name}: starting the router, supervisor, plant and "
                  f"{robots_text} …", highlight=False)
    try:
        with sim_progress(err_console, f"up {topo.name}", topo.sim.duration, show) as update:
            result = run_up(topo, topology, run_dir, opts, on_start=started,
                            progress=(lambda t, total: update(t, total)) if show else None)
    except RunIdTaken as exc:
        raise fail(str(exc)) from None  # exit 2: refused before anything ran
    if result.summary is not None:
        console.print(metrics_table(result.summary, topo))
        rt = result.summary.get("realtime")
        if rt:
            j = rt.get("tick_jitter_ms") or {}
            console.print(
                f"real time: deadline misses {rt.get('deadline_misses')} "
                f"({100 * (rt.get('deadline_miss_rate') or 0):.3f} %), tick jitter p50 "
                f"{j.get('p50', float('nan')):.3f} ms, p99 {j.get('p99', float('nan')):.3f} ms; "
                f"cmd_vel watchdog stops {rt.get('watchdog_stops')}, clock slips "
                f"{rt.get('clock_slips')} ({rt.get('slipped_s') or 0:.2f} s), pose timeouts "
                f"{rt.get('pose_timeouts')}",
                highlight=False,
            )
        if topo.faults:
            console.print(fault_line(result.summary), highlight=False)
        for lost in result.summary.get("lost") or []:
            console.print(
                f"degraded: robot {lost['robot']} (pid {lost.get('pid')}) {lost.get('how')} at "
                f"tick {lost.get('tick')} (t = {lost.get('t', 0):g} s), no restart planned; "
                f"{lost.get('missed_ticks')} ticks recorded without it",
                highlight=False, markup=False,
            )
        for proc, per_src in (result.summary.get("conflicts") or {}).items():
            console.print(  # forgeries: second messages of a tick unlike the first (kept)
                f"conflicts: {proc} got {sum(per_src.values())} message(s) contradicting the "
                f"first of their tick, from {', '.join(sorted(per_src))}",
                highlight=False, markup=False)
        if report:
            write_report(result.run_dir, topo)
    console.print(f"run folder: {result.run_dir} (run id {result.run_id})", highlight=False)
    if result.summary is not None:  # a failed run's record too: every row it made
        for fmt in formats:
            write_export(result.run_dir, fmt)
    if result.error:
        raise fail(result.error, code=1)
    if result.summary is not None and result.summary.get("degraded"):
        from swarmrt.runtime.up import EXIT_DEGRADED

        raise typer.Exit(EXIT_DEGRADED)


def _ros2_args(ros2: str | None, topo: Topology, domain: int, distro: str, key_style: str,
               cmd_type: str) -> tuple[str, ...]:
    """The options of `swarmrt ros2-mirror` for `up --ros2 mirror` (one-line errors)."""
    if ros2 is None:
        return ()
    if ros2 != "mirror":
        raise fail(f"--ros2 {ros2!r}: use mirror")
    from swarmrt.ros2.mirror import MirrorOptions
    from swarmrt.ros2.wire import check_name

    try:
        MirrorOptions(domain=domain, distro=distro, key_style=key_style,
                      cmd_type=cmd_type).check()
        for rid in topo.robot_ids:
            check_name(rid, "robot id")
    except ValueError as exc:
        raise fail(str(exc).replace("--", "--ros2-", 1)) from None
    return ("--domain", str(domain), "--distro", distro, "--key-style", key_style,
            "--cmd-type", cmd_type)


def _ros2_plant_args(plant: str, clock: str, secure: Path | None, topo: Topology, domain: int,
                     distro: str, key_style: str, cmd_type: str, pose_topic: str, pose_type: str,
                     offsets: list[str], anchor: str, watchdog: float) -> tuple[str, ...]:
    """The options of the ROS 2 plant for `up --plant ros2` (one-line errors)."""
    if plant == "sim":
        return ()
    if plant != "ros2":
        raise fail(f"--plant {plant!r}: use sim or ros2")
    if clock != "realtime":
        raise fail("--plant ros2 drives robots in real time: add --clock realtime")
    if secure is not None:
        raise fail("--plant ros2 with --secure: the access control has no rule for the "
                   "plant's ROS keys yet")
    if anchor not in ("none", "start"):
        raise fail(f"--ros2-anchor {anchor!r}: use none or start")
    from swarmrt.disturbance import disturbance_schedule
    from swarmrt.ros2.plant import POSE_TYPES, parse_offset
    from swarmrt.ros2.wire import check_name, fully_qualified

    if disturbance_schedule(topo):
        raise fail("--plant ros2 cannot apply impulse/lateral faults to real robots")
    if pose_type not in POSE_TYPES:
        raise fail(f"--ros2-pose-type {pose_type!r}: use {' or '.join(POSE_TYPES)}")
    if not watchdog > 0:
        raise fail(f"--ros2-watchdog {watchdog}: must be > 0 s")
    try:
        for o in offsets:
            rid, _ = parse_offset(o)
            if rid not in topo.robot_ids:
                raise ValueError(f"--ros2-frame-offset {o!r}: no robot {rid!r}")
        for rid in topo.robot_ids:
            check_name(rid, "robot id")
            fully_qualified(pose_topic.format(id=rid))
    except (KeyError, IndexError):
        raise fail(f"--ros2-pose-topic {pose_topic!r}: the one placeholder is {{id}}") from None
    except ValueError as exc:
        raise fail(str(exc).replace("--frame-offset", "--ros2-frame-offset")) from None
    args = ["--domain", str(domain), "--distro", distro, "--key-style", key_style,
            "--cmd-type", cmd_type, "--pose-topic", pose_topic, "--pose-type", pose_type,
            "--anchor", anchor, "--watchdog", repr(watchdog)]
    for o in offsets:
        args += ["--frame-offset", o]
    return tuple(args)


def _check_secure_dir(secure: Path, topo: Topology) -> Path:
    """The absolute certificate folder, or a one-line error naming what is missing."""
    from swarmrt.certs import CA_CERT, SERVICE_NAMES, cert_path

    missing = [n for n in (*SERVICE_NAMES, *topo.robot_ids) if not cert_path(secure, n).is_file()]
    if not (secure / CA_CERT).is_file() or missing:
        what = (CA_CERT if not (secure / CA_CERT).is_file()
                else "certificates of " + ", ".join(missing))
        raise fail(f"--secure {secure}: no {what} — fix: swarmrt certs {secure} "
                   f"--robots {','.join(topo.robot_ids)}")
    return secure.resolve()


@app.command()
def certs(
    out: Annotated[Path, typer.Argument(help="Folder to write the CA, certificates and keys to")],
    robots: Annotated[str | None, typer.Option(
        help="Robot ids, comma-separated: R0,R1,R2,R3")] = None,
    topology: Annotated[Path | None, typer.Option(
        help="Take the robots (and who hears whom, for the access control) from a scenario",
    )] = None,
    run_id: Annotated[str | None, typer.Option(
        help="Access control for this run id only (default: any run)")] = None,
    host: Annotated[list[str] | None, typer.Option(
        help="DNS name or IP address the router is reached by (repeatable), e.g. router",
    )] = None,
    days: Annotated[int, typer.Option(help="Validity of the certificates [days]")] = 365,
    force: Annotated[bool, typer.Option(
        "--force", help="Replace a CA already in OUT (what it signed stops being trusted)",
    )] = False,
) -> None:
    """Make a closed swarm's certificates (mutual TLS) and access control.

    OUT/ca.pem, OUT/<name>.pem + .key per process, OUT/access_control.json5 (only robots publish
    on their own keys). OUT holds private keys: it gets a .gitignore of its own."""
    from swarmrt.certs import CA_CERT, CA_KEY, check_names, write_certs

    if ((out / CA_CERT).exists() or (out / CA_KEY).exists()) and not force:
        raise fail(f"{out}: holds a CA already ({CA_CERT}) — fix: another folder, or --force to "
                   "replace it (every certificate it signed stops being trusted)")
    from swarmrt.keys import check_run_id
    from swarmrt.runtime.acl import access_control, run_access_control, write_access_control
    from swarmrt.runtime.zconfig import ACL_FILE

    if (robots is None) == (topology is None):
        raise fail("give either --robots R0,R1,… or --topology FILE")
    try:
        if run_id is not None:
            check_run_id(run_id)
        if topology is not None:
            topo = load_or_exit(topology)
            ids = topo.robot_ids
            section = run_access_control(topo, run_id)
        else:
            ids = check_names([r for r in (robots or "").split(",") if r.strip()])
            section = access_control(ids, None, run_id)
        written = write_certs(out, ids, hosts=host or (), days=days)
    except ValueError as exc:
        raise fail(str(exc)) from None
    acl = write_access_control(out / ACL_FILE, section)
    # private keys: never committed by accident, wherever the folder is
    (out / ".gitignore").write_text("# private keys (swarmrt certs)\n*\n", encoding="utf-8")
    console.print(f"{written.out}: CA {written.ca.name}, certificates and keys of "
                  f"{', '.join(written.names)}; access control {acl.name} "
                  f"(run {run_id or 'any'})", highlight=False, markup=False)


def _run_role(main_fn, args: list[str]) -> int:
    """A role's own ``main``; a Zenoh session that cannot open (no router at ``--connect``) is a
    one-line error, not a traceback."""
    import re

    import zenoh

    try:
        return main_fn(args)
    except zenoh.ZError as exc:
        endpoints = [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--connect"]
        why = re.sub(r"\s+at \S+\.rs:\d+\.?\s*$", "", str(exc)).strip()
        raise fail(f"Zenoh: {why} — fix: start the router first (swarmrt router --listen "
                   f"{endpoints[0] if endpoints else 'tcp/127.0.0.1:7447'}), check --connect, or "
                   "wait longer with --connect-timeout S", code=1) from None


_PASSTHROUGH = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []}


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def agent(ctx: typer.Context) -> None:
    """One robot's process: `swarmrt agent TOPOLOGY --robot ID --run-id RUN` (--help for all)."""
    from swarmrt.runtime.robot import main as robot_main

    raise typer.Exit(_run_role(robot_main, list(ctx.args)))


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def plant(ctx: typer.Context) -> None:
    """The plant process: `swarmrt plant TOPOLOGY --run-id RUN --run-dir DIR` (--help for all)."""
    from swarmrt.runtime.plant import main as plant_main

    raise typer.Exit(_run_role(plant_main, list(ctx.args)))


@app.command(name="ros2-plant", context_settings=_PASSTHROUGH, add_help_option=False)
def ros2_plant(ctx: typer.Context) -> None:
    """The plant of ROS 2 robots (cmd_vel / odom): `swarmrt ros2-plant TOPOLOGY --run-id RUN
    --run-dir DIR --clock realtime` (--help for all)."""
    from swarmrt.ros2.plant import main as ros2_plant_main

    raise typer.Exit(ros2_plant_main(list(ctx.args)))


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def supervisor(ctx: typer.Context) -> None:
    """The supervisor: `swarmrt supervisor TOPOLOGY --run-id RUN --run-dir DIR` (--help for all)."""
    from swarmrt.runtime.supervisor import main as supervisor_main

    raise typer.Exit(_run_role(supervisor_main, list(ctx.args)))


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def router(ctx: typer.Context) -> None:
    """A Zenoh router: `swarmrt router --listen tcp/127.0.0.1:7447` (--help for all)."""
    from swarmrt.runtime.router import main as router_main

    raise typer.Exit(_run_role(router_main, list(ctx.args)))


def write_report(run_dir: Path, topology: Topology | None = None) -> Path:
    """:func:`swarmrt.report.run_report` for the commands (``report``, ``sim --report``,
    ``up --report``): prints the page's path; a one-line error and exit 2 when it cannot."""
    from swarmrt.report import ReportError, run_report

    try:
        page = run_report(run_dir, topology)
    except ReportError as exc:
        raise fail(str(exc)) from None
    console.print(f"report: {page}", highlight=False)
    return page


@app.command(name="report")
def report_cmd(
    run_dir: Annotated[Path, typer.Argument(help="Run folder written by swarmrt sim/up")],
    topology: Annotated[Path | None, typer.Option(
        help="Scenario file; default: the one recorded in summary.json")] = None,
    set_: SetOpt = None,
) -> None:
    """Write a finished run's figures and report page.

    RUN_DIR/figures/*.png (like the paper's Figs. 6–15) and RUN_DIR/report.md."""
    if set_ and topology is None:
        raise fail("--set needs --topology (the topology recorded in the run has its overrides)")
    write_report(run_dir, load_or_exit(topology, set_) if topology is not None else None)


@app.command()
def summarize(
    run_dir: Annotated[Path, typer.Argument(help="Folder of a run that ended without a summary")],
    force: Annotated[bool, typer.Option(help="Rebuild even if summary.json exists")] = False,
) -> None:
    """Rebuild RUN_DIR/summary.json from what a killed run recorded.

    Reads timeseries.csv and the topology.toml written at the run's start; the summary is marked
    "complete": false unless every tick is there."""
    from swarmrt.run import RunFolderError, summarize_run

    try:
        s = summarize_run(run_dir, force=force)
    except RunFolderError as exc:
        raise fail(str(exc), code=1) from None
    except TopologyError as exc:
        raise fail(str(exc)) from None
    until = s["recorded_until_s"]
    span = f"t = 0 … {until:g} s" if until is not None else "no tick"
    console.print(
        f"{run_dir / 'summary.json'}: rebuilt from {s['recorded_ticks']} recorded ticks ({span} "
        f"of {s['duration_s']:g} s), complete: {str(s['complete']).lower()}"
        + "".join(f"; {rid} missing from {n} ticks (no command recorded)"
                  for rid, n in (s.get("missing_robot_ticks") or {}).items())
        + (f"; kept from the run's own summary: {', '.join(s['kept_from_run_summary'])}"
           if s.get("kept_from_run_summary") else ""),
        highlight=False, markup=False, soft_wrap=True,
    )


FormatOpt = Annotated[str, typer.Option(
    "--format", help="mcap (one .mcap file, Foxglove), rosbag2 (a folder for `ros2 bag`), "
    "parquet (one table, the CSV's columns)")]


@app.command(name="export")
def export_cmd(
    run_dir: Annotated[Path, typer.Argument(help="Run folder written by swarmrt sim/up")],
    format_: FormatOpt = "mcap",
    out: Annotated[Path | None, typer.Option(help=(
        "Where to write (default: RUN_DIR/recording.mcap, RUN_DIR/rosbag2/, "
        "RUN_DIR/timeseries.parquet)"))] = None,
    distro: Annotated[str, typer.Option(
        help="ROS 2 distribution of the message definitions: jazzy or humble")] = "jazzy",
) -> None:
    """Write a run's record (timeseries.csv) as MCAP, a rosbag2 folder or Parquet: ROS 2
    messages of standard types on simulation time (see swarmrt/export.py). A killed run exports
    every complete row."""
    write_export(run_dir, format_, out, distro)


def write_export(run_dir: Path, fmt: str, out: Path | None = None, distro: str = "jazzy") -> Path:
    """:func:`swarmrt.export.export_run` for the commands (``export``, ``--record`` on sim/up):
    prints what was written; a one-line error and exit 2 when it cannot."""
    from swarmrt.export import ExportError, export_run

    try:
        path = export_run(run_dir, fmt, out, distro)
    except ExportError as exc:
        raise fail(str(exc)) from None
    console.print(f"{fmt}: {path}", highlight=False, markup=False)
    return path


@app.command()
def sweep(
    topology: TopologyArg,
    param: Annotated[list[str] | None, typer.Option(
        "--param", help="KEY=V1,V2,… (repeatable): a --set key, fault.KIND.KEY, or a {NAME} "
        "placeholder of a --fault template; the sweep runs the cross product")] = None,
    fault: Annotated[list[str] | None, typer.Option(
        "--fault", help="A fault for every run, 'KIND key=value …'; may hold {NAME} "
        "placeholders filled by --param NAME=…")] = None,
    set_: SetOpt = None,
    runtime: Annotated[str, typer.Option(
        help="sim (in-process) or up (processes over Zenoh)")] = "sim",
    repeat: Annotated[int, typer.Option(help="Runs per point; repeat r uses sim.seed + r")] = 1,
    jobs: JobsOpt = None,
    out: Annotated[Path | None, typer.Option(
        help="Sweep folder (default runs/sweep-<time>-<name>/)")] = None,
    plots: Annotated[bool, typer.Option(
        help="Write PNG plots of each metric against each parameter")] = True,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
    import_: ImportOpt = None,
) -> None:
    """Run a parameter sweep and write sweep.json, sweep.csv and plots (see swarmrt/sweep.py)."""
    from swarmrt.console import count_progress
    from swarmrt.sweep import SweepError, run_sweep

    if runtime not in ("sim", "up"):
        raise fail(f"--runtime {runtime!r}: use sim or up")
    set_ = with_imports(set_, import_)
    topo = load_or_exit(topology, set_)
    folder = out or Path("runs") / f"sweep-{time.strftime('%Y%m%d-%H%M%S')}-{topo.name}"
    show = progress and sys.stderr.isatty()
    with count_progress(err_console, "sweep", show) as update:

        def on_done(done: int, total: int, run) -> None:
            status = "ok" if run.ok else f"FAILED: {run.error}"
            update(done, total, f"run {run.index} {run.params} {status}" if not show
                   else f"#{run.index} {status}")

        try:
            result = run_sweep(topology, param or [], faults=fault or [], sets=set_ or [],
                               runtime=runtime, repeat=repeat, out=folder, jobs=jobs,
                               plots=plots, progress=on_done)
        except SweepError as exc:
            raise fail(str(exc)) from None
    n, bad = len(result.runs), len(result.failed)
    console.print(f"sweep: {n} runs, {n - bad} ok, {bad} failed; {len(result.plots)} plots",
                  highlight=False)
    console.print(f"sweep folder: {result.out} (sweep.json, sweep.csv, plots/)", highlight=False)
    if bad:
        raise fail(f"{bad} of {n} runs failed; first: run {result.failed[0].index}: "
                   f"{result.failed[0].error}", code=1)


@app.command()
def experiments(
    out: Annotated[Path, typer.Option(help="Report folder (README.md + PNG figures)")] = Path(
        "docs/experiments"),
    runtime: Annotated[str, typer.Option(
        help="sim (in-process) or up (every run as processes: slow)")] = "sim",
    quick: Annotated[bool, typer.Option(help=(
        "Short runs, few points: a smoke test of the whole pipeline, not the figures"))] = False,
    folder: Annotated[Path, typer.Option(
        "--experiments", help="Folder of experiment files (*.toml)")] = Path("experiments"),
    runs: Annotated[Path | None, typer.Option(
        help="Where the run folders go (default runs/experiments-<time>/)")] = None,
    jobs: JobsOpt = None,
    keep_runs: Annotated[bool, typer.Option(
        help="Keep every run's timeseries.csv (~5 MB per 60 s run)")] = False,
    up_check: Annotated[bool | None, typer.Option(
        help="Also run the process-runtime checks (files with up_check = true); "
        "default: yes, except with --quick")] = None,
    only: Annotated[list[str] | None, typer.Option(
        help="Run only this experiment (file stem, repeatable); a partial report")] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
) -> None:
    """Run the paper's experiments (experiments/*.toml) and write the report with a verdict per
    claim: OUT/README.md and its figures (see swarmrt/experiments.py)."""
    from swarmrt.console import count_progress
    from swarmrt.experiments import ExperimentError, run_experiments

    if runtime not in ("sim", "up"):
        raise fail(f"--runtime {runtime!r}: use sim or up")
    show = progress and sys.stderr.isatty()
    with count_progress(err_console, "experiments", show) as update:

        def on_done(done: int, total: int, label: str) -> None:
            update(done, total, label[:60] if show else label)

        try:
            res = run_experiments(
                folder, out, runtime=runtime, quick=quick, runs_dir=runs, jobs=jobs,  # type: ignore[arg-type]
                keep_runs=keep_runs, up_check=up_check, only=only or (), progress=on_done,
                log=lambda s: err_console.print(f"experiments: {s}", highlight=False,
                                                markup=False))
        except ExperimentError as exc:
            raise fail(str(exc)) from None
    failed = [r for r in res.all_runs() if not r.ok]
    console.print(f"experiments: {res.unique_runs} runs in {res.wall_s:.0f} s; report "
                  f"{out / 'README.md'}; run folders {res.runs_dir}", highlight=False)
    if failed:
        raise fail(f"{len(failed)} run(s) failed; first: {failed[0].experiment}/"
                   f"{failed[0].case}: {failed[0].error}", code=1)


@app.command()
def bench(
    robots: Annotated[str | None, typer.Option(
        help="Robot counts, comma-separated (default 4,16,64,128; with --quick 4)")] = None,
    json_out: Annotated[Path | None, typer.Option(
        "--json", help="Write the results as JSON here")] = None,
    markdown: Annotated[Path | None, typer.Option(
        help="Refresh the generated section of this Markdown file (docs/benchmarks.md)")] = None,
    quick: Annotated[bool, typer.Option(
        help="Tiny durations, one 4-robot swarm (a smoke test of the plumbing, ~1 min; its "
        "figures are not the benchmark's)")] = False,
    realtime_robots: Annotated[str | None, typer.Option(
        help="Robot counts of the real-time runs (default: those of --robots ≤ 64)")] = None,
    alternatives: Annotated[bool, typer.Option(
        help="Also ZeroMQ and Cyclone DDS when installed (pip install 'swarmrt[bench]')")] = True,
    sim_targets: Annotated[bool, typer.Option(
        help="Also time 100 robots × 60 s and a 100-run sweep on 2 workers (in-process)")] = False,
    triangle: Annotated[Path, typer.Option(
        help="The sweep's scenario (--sim-targets)")] = Path("topologies/triangle.toml"),
    keep: Annotated[Path | None, typer.Option(
        help="Keep every run folder under this folder")] = None,
    only: Annotated[str | None, typer.Option(help=(
        "Run only these parts, comma-separated: inprocess, lockstep, peers (lockstep with "
        "--zmode peer), skeleton (the bare "
        "pattern, interleaved with lockstep), hosts (lockstep, and real time with realtime, "
        "with K robots per process), realtime, latency"))] = None,
    robots_per_process: Annotated[int, typer.Option(
        help="The hosts part's K (0: half the swarm, two host processes)")] = 0,
) -> None:
    """Measure lockstep/in-process speed, real-time jitter, latency and memory."""
    import json

    from swarmrt.bench.report import print_report, update_markdown
    from swarmrt.bench.suite import PARTS, BenchConfig, default_robots, run_bench

    def counts(text: str, opt: str) -> list[int]:
        try:
            values = [int(x) for x in text.split(",") if x.strip()]
        except ValueError:
            raise fail(f"{opt} {text!r}: give robot counts like 4,16,64") from None
        if not values or min(values) < 2:
            raise fail(f"{opt} {text!r}: every count must be ≥ 2 (a leader and a follower)")
        return values

    rt = counts(realtime_robots, "--realtime-robots") if realtime_robots is not None else None
    parts = PARTS if only is None else frozenset(p.strip() for p in only.split(",") if p.strip())
    if not parts or not parts <= PARTS:
        raise fail(f"--only {only!r}: choose from {', '.join(sorted(PARTS))}")
    n = counts(robots, "--robots") if robots is not None else default_robots(quick)
    if robots_per_process < 0:
        raise fail(f"--robots-per-process {robots_per_process}: give K ≥ 1 (0: half the swarm)")
    cfg = BenchConfig(robots=n, realtime_robots=rt, quick=quick,
                      alternatives=alternatives, sim_targets=sim_targets, triangle=triangle,
                      workdir=keep, parts=parts, robots_per_process=robots_per_process)
    results = run_bench(
        cfg, log=lambda s: err_console.print(f"bench: {s}", highlight=False, markup=False))
    print_report(results, console)
    if json_out is not None:
        json_out.parent.mkdir(parents=True, exist_ok=True)
        json_out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
        console.print(f"results: {json_out}", highlight=False)
    if markdown is not None:
        update_markdown(markdown, results)
        console.print(f"markdown: {markdown}", highlight=False)
    if results.get("errors"):
        raise fail(f"{len(results['errors'])} benchmark run(s) failed; first: "
                   f"{results['errors'][0]}", code=1)


conventional_help(app)  # usual help style: TOPOLOGY, FLOAT, PATH; no <bool> (swarmrt/helpstyle.py)


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        _say_interrupted()
        sys.exit(130)
    except SystemExit as exc:
        # typer turns a KeyboardInterrupt that no command handled into a silent exit 130 (a
        # SystemExit over its Exit, caused by the interrupt): say it, as main() does
        inner = exc.__context__
        if exc.code == 130 and inner is not None and isinstance(inner.__cause__, KeyboardInterrupt):
            _say_interrupted()
        raise


def _say_interrupted() -> None:
    import os

    os.write(2, b"interrupted\n")  # not the console: the signal may have cut it mid-write


# the module is loaded: Ctrl-C is KeyboardInterrupt again (main() and the commands handle it)
if _default_sigint is not None:
    signal.signal(signal.SIGINT, _default_sigint)

if __name__ == "__main__":
    main()

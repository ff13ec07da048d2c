"""The ``swarmrt`` command line: a thin typer layer over ``run_*`` functions."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.text import Text

from swarmrt import __version__
from swarmrt.topology import Topology, TopologyError, load_topology

app = typer.Typer(
    name="swarmrt",
    help="Distributed leader–follower formation control of unicycle robots over Zenoh.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
# wide enough for the metrics table when output is not a terminal (pipes, CI logs)
console = Console(width=None if sys.stdout.isatty() else 160)
err_console = Console(stderr=True, width=None if sys.stderr.isatty() else 160)

EXIT_INVALID = 2

TopologyArg = Annotated[Path, typer.Argument(help="Scenario file (TOML), e.g. topologies/triangle.toml")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="Override a topology key, KEY=VALUE (repeatable), e.g. estimator.gamma=5"),
]


def fail(message: str, code: int = EXIT_INVALID) -> typer.Exit:
    """Print a one-line error and return the Exit to raise."""
    # a Text, not markup: messages quote user input, which may contain "[/]" or ":emoji:"
    err_console.print(Text.assemble(("error:", "bold red"), " ", message), soft_wrap=True)
    return typer.Exit(code)


def load_or_exit(path: Path, overrides: list[str] | None = None, duration: float | None = None) -> Topology:
    ov = list(overrides or [])
    if duration is not None:
        ov.append(f"sim.duration={duration!r}")
    try:
        return load_topology(path, ov, agents=True)
    except TopologyError as exc:
        raise fail(str(exc)) from None


def _version(value: bool) -> None:
    if value:
        console.print(f"swarmrt {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True)] = False,
) -> None:
    """swarmrt: each robot its own process, a plant, a supervisor — or all in one (`sim`)."""


@app.command()
def validate(topology: TopologyArg, set_: SetOpt = None) -> None:
    """Check a scenario file: exit 0 when valid, exit 2 with one line naming the problem."""
    topo = load_or_exit(topology, set_)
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
    out: Annotated[Path | None, typer.Option(help="Run folder (default runs/<timestamp>-<name>/)")] = None,
    set_: SetOpt = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
) -> None:
    """Run the scenario in one process (the reference for every other runtime)."""
    from swarmrt.console import metrics_table, sim_progress
    from swarmrt.run import default_run_dir
    from swarmrt.sim import run_sim

    topo = load_or_exit(topology, set_, duration)
    run_dir = out or default_run_dir(topo)
    started = time.perf_counter()
    show = progress and sys.stderr.isatty()
    with sim_progress(err_console, f"sim {topo.name}", topo.sim.duration, show) as update:

        def progress_cb(k: int, ticks: int) -> None:
            if time.perf_counter() - started > 1.0:
                update(k, ticks)

        result = run_sim(topo, run_dir, topology_path=topology, progress=progress_cb,
                         base_dir=topology.parent)
    console.print(metrics_table(result.summary, topo))
    console.print(f"run folder: {result.run_dir}", highlight=False)


ClockOpt = Annotated[str, typer.Option("--clock", help="lockstep (deterministic) or realtime (wall clock at 1/dt)")]


@app.command()
def up(
    topology: TopologyArg,
    duration: Annotated[float | None, typer.Option(help="Override sim.duration [s]")] = None,
    out: Annotated[Path | None, typer.Option(help="Run folder (default runs/<timestamp>-<name>/)")] = None,
    set_: SetOpt = None,
    clock: ClockOpt = "lockstep",
    run_id: Annotated[str | None, typer.Option(help="Run id (namespaces every key); default <name>-<random>")] = None,
    connect: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to connect to (repeatable); default: a private router on a free loopback port")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="Zenoh endpoint to listen on (repeatable)")] = None,
    zenoh_config: Annotated[Path | None, typer.Option(help="Zenoh JSON5 config file used as the base")] = None,
    start_timeout: Annotated[float, typer.Option(help="Seconds the plant waits for every robot at the start")] = 30.0,
    progress: Annotated[bool, typer.Option(help="Show a progress bar")] = True,
) -> None:
    """Run the swarm as separate OS processes over Zenoh: router, supervisor, plant, one per robot."""
    from swarmrt.console import metrics_table, sim_progress
    from swarmrt.keys import check_run_id
    from swarmrt.run import default_run_dir
    from swarmrt.runtime.up import UpOptions, run_up
    from swarmrt.runtime.zconfig import ZenohOptions

    if clock not in ("lockstep", "realtime"):
        raise fail(f"--clock {clock!r}: use lockstep or realtime")
    overrides = list(set_ or [])
    if duration is not None:
        overrides.append(f"sim.duration={duration!r}")
    topo = load_or_exit(topology, overrides)
    if run_id is not None:
        try:
            check_run_id(run_id)
        except ValueError as exc:
            raise fail(str(exc)) from None
    if zenoh_config is not None and not zenoh_config.is_file():
        raise fail(f"--zenoh-config {zenoh_config}: file not found")
    run_dir = out or default_run_dir(topo)
    opts = UpOptions(
        clock=clock,
        run_id=run_id,
        zenoh=ZenohOptions(connect=tuple(connect or ()), listen=tuple(listen or ()), config_file=zenoh_config),
        start_timeout=start_timeout,
        overrides=tuple(overrides),
    )
    show = progress and sys.stderr.isatty()
    with sim_progress(err_console, f"up {topo.name}", topo.sim.duration, show) as update:
        result = run_up(topo, topology, run_dir, opts,
                        progress=(lambda t, total: update(t, total)) if show else None)
    if result.summary is not None:
        console.print(metrics_table(result.summary, topo))
        rt = result.summary.get("realtime")
        if rt:
            j = rt.get("tick_jitter_ms") or {}
            console.print(
                f"real time: deadline misses {rt.get('deadline_misses')} "
                f"({100 * (rt.get('deadline_miss_rate') or 0):.3f} %), tick jitter p50 "
                f"{j.get('p50', float('nan')):.3f} ms, p99 {j.get('p99', float('nan')):.3f} ms",
                highlight=False,
            )
    console.print(f"run folder: {result.run_dir} (run id {result.run_id})", highlight=False)
    if result.error:
        raise fail(result.error, code=1)


_PASSTHROUGH = {"allow_extra_args": True, "ignore_unknown_options": True, "help_option_names": []}


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def agent(ctx: typer.Context) -> None:
    """One robot's process: `swarmrt agent TOPOLOGY --robot ID --run-id RUN [--connect E]` (--help for all)."""
    from swarmrt.runtime.robot import main as robot_main

    raise typer.Exit(robot_main(list(ctx.args)))


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def plant(ctx: typer.Context) -> None:
    """The plant process: `swarmrt plant TOPOLOGY --run-id RUN --run-dir DIR [--clock …]` (--help for all)."""
    from swarmrt.runtime.plant import main as plant_main

    raise typer.Exit(plant_main(list(ctx.args)))


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def supervisor(ctx: typer.Context) -> None:
    """The supervisor: `swarmrt supervisor TOPOLOGY --run-id RUN --run-dir DIR` (--help for all)."""
    from swarmrt.runtime.supervisor import main as supervisor_main

    raise typer.Exit(supervisor_main(list(ctx.args)))


@app.command(context_settings=_PASSTHROUGH, add_help_option=False)
def router(ctx: typer.Context) -> None:
    """A Zenoh router: `swarmrt router --listen tcp/127.0.0.1:7447` (--help for all)."""
    from swarmrt.runtime.router import main as router_main

    raise typer.Exit(router_main(list(ctx.args)))


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()

"""The ``swarmrt`` command line: a thin typer layer over ``run_*`` functions."""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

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
    err_console.print(f"[bold red]error:[/] {message}", highlight=False, soft_wrap=True)
    return typer.Exit(code)


def load_or_exit(path: Path, overrides: list[str] | None = None, duration: float | None = None) -> Topology:
    ov = list(overrides or [])
    if duration is not None:
        ov.append(f"sim.duration={duration!r}")
    try:
        return load_topology(path, ov)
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


def main() -> None:
    try:
        app()
    except KeyboardInterrupt:
        err_console.print("interrupted")
        sys.exit(130)


if __name__ == "__main__":
    main()

"""Terminal output shared by the commands: the per-robot metrics table and progress bars."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table
from rich.text import Text

from swarmrt.topology import Topology


def _num(x: Any, fmt: str = ".4f") -> str:
    return "—" if x is None else format(x, fmt)


def recorded_length(summary: dict[str, Any]) -> float:
    """Simulated seconds the run recorded (its last row's t): an interrupted run's length, not
    the configured ``duration_s``."""
    until = summary.get("recorded_until_s")
    return float(summary["duration_s"] if until is None else until)


def metrics_table(summary: dict[str, Any], topology: Topology) -> Table:
    """Per-robot metrics, with the paper's RMSE beside ours where the scenario has it."""
    paper = topology.paper.rmse
    until = recorded_length(summary)
    length = (f"{summary['duration_s']:g} s" if summary.get("complete", True)
              else f"{until:g} of {summary['duration_s']:g} s (incomplete)")
    title = (
        f"{topology.name}: {summary['mode']} ({summary['clock']}), {length}, "
        f"leader {summary['leader_form']}, estimator {summary['estimator']}, "
        f"follower {summary['follower_controller']}"
    )
    # every text is a Text, never markup: "[m]" would be read as a style tag and vanish, and the
    # title holds the scenario's name
    table = Table(title=Text(title), title_justify="left")

    def column(header: str, justify: Any = "right") -> None:
        table.add_column(Text(header), justify=justify)

    column("robot", "left")
    column("role", "left")
    column("RMSE pos [m]")
    if paper:
        column("paper RMSE [m]")
        column("ours/paper")
    column("final err [m]")
    column("RMSE θ [rad]")
    column("est. err |x,y| [m]")
    column("1/Ω guard")
    for rid, m in summary["robots"].items():
        row = [rid, m["role"], _num(m["rmse_position"])]
        if paper:
            p = paper.get(rid)
            ratio = (m["rmse_position"] / p) if (p and m["rmse_position"] is not None) else None
            row += [_num(p), _num(ratio, ".2f")]
        row += [_num(m["final_position_error"]), _num(m["rmse_heading"])]
        est = m.get("estimator_final_error")
        if est and est["x"] is not None and est["y"] is not None:
            row.append(_num((est["x"] ** 2 + est["y"] ** 2) ** 0.5))
        else:
            row.append("—")
        g = m.get("pd_guard")
        row.append(f"{100 * g['active_fraction']:.1f} %"
                   if g and g["active_fraction"] is not None else "—")
        table.add_row(*(Text(c) for c in row))
    ct = summary.get("convergence_time_s")
    table.caption = Text(
        f"E_final = {_num(summary['E_final'])}; convergence "
        f"(E < {summary['convergence_threshold']:g})"
        f" at {_num(ct, '.2f')} s; RMSE over t = 0…{until:g} s incl. t = 0"
        + (f"; {summary['real_time_factor']:.1f}× real time"
           if summary.get("real_time_factor") else "")
        # the paper prints its RMSE without its run length: say what the ratio compares
        + (f"\nours/paper: ours over t = 0…{until:g} s, the paper's over a run whose length it "
           "does not print" if paper else "")
    )
    table.caption_justify = "left"
    return table


@contextmanager
def sim_progress(console: Console, label: str, total_s: float, enabled: bool) -> Iterator[Any]:
    """A progress bar in simulation seconds; yields ``update(k, ticks)`` (a no-op when disabled)."""
    if not enabled:
        yield lambda k, ticks: None
        return
    prog = Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.1f} s sim"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )
    with prog:
        task = prog.add_task(label, total=total_s)

        def update(k: int, ticks: int) -> None:
            prog.update(task, completed=total_s * k / max(ticks, 1))

        yield update

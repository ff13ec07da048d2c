"""Terminal output shared by the commands: the per-robot metrics table and progress bars."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from swarmrt.topology import Topology


def _num(x: Any, fmt: str = ".4f") -> str:
    return "—" if x is None else format(x, fmt)


def choices_text(summary: dict[str, Any]) -> str:
    """The law choices of a summary as title text: ``" (reading paper), follower pd (Ω …)"``."""
    out = ""
    if summary["estimator"] == "distributed" and summary.get("estimator_reading"):
        out += f" (reading {summary['estimator_reading']})"
    law = summary["follower_controller"]
    out += f", follower {law}"
    parts = []
    if law in ("pd", "p") and summary.get("follower_omega"):
        parts.append(f"Ω {summary['follower_omega']}")
    lim = summary.get("follower_limits")
    if lim is not None:
        v, w = lim.get("v_max"), lim.get("omega_max")
        parts.append("no limits" if v is None and w is None else
                     f"|v| ≤ {'∞' if v is None else format(v, 'g')}, "
                     f"|ω| ≤ {'∞' if w is None else format(w, 'g')}")
    if parts:
        out += f" ({', '.join(parts)})"
    if summary.get("leader_heard"):
        out += f", leader heard {summary['leader_heard']}"
    return out


def metrics_table(summary: dict[str, Any], topology: Topology) -> Table:
    """Per-robot metrics, with the paper's RMSE beside ours where the scenario has it."""
    paper = topology.paper.rmse
    title = (
        f"{topology.name}: {summary['mode']} ({summary['clock']}), {summary['duration_s']:g} s, "
        f"leader {summary['leader_form']}, estimator {summary['estimator']}"
        + choices_text(summary)
    )
    table = Table(title=title, title_justify="left")
    table.add_column("robot")
    table.add_column("role")
    table.add_column("RMSE pos [m]", justify="right")
    if paper:
        table.add_column("paper RMSE", justify="right")
        table.add_column("ours/paper", justify="right")
    table.add_column("final err [m]", justify="right")
    table.add_column("RMSE θ [rad]", justify="right")
    table.add_column("est. err |x,y| [m]", justify="right")
    table.add_column("1/Ω guard", justify="right")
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
        table.add_row(*row)
    ct = summary.get("convergence_time_s")
    table.caption = (
        f"E_final = {_num(summary['E_final'])}; convergence "
        f"(E < {summary['convergence_threshold']:g})"
        f" at {_num(ct, '.2f')} s; RMSE over t = 0…{summary['duration_s']:g} s incl. t = 0"
        + (f"; {summary['real_time_factor']:.1f}× real time"
           if summary.get("real_time_factor") else "")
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

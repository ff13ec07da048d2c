"""Terminal output shared by the commands: the per-robot metrics table and progress bars."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from swarmrt.topology import Topology


def _num(x: Any, fmt: str = ".4f") -> str:
    return "—" if x is None else format(x, fmt)


def metrics_table(summary: dict[str, Any], topology: Topology) -> Table:
    """Per-robot metrics, with the paper's RMSE beside ours where the scenario has it."""
    paper = topology.paper.rmse
    title = (
        f"{topology.name}: {summary['mode']} ({summary['clock']}), {summary['duration_s']:g} s, "
        f"leader {summary['leader_form']}, estimator {summary['estimator']}, "
        f"follower {summary['follower_controller']}"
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


def eta_s(done: int, total: int, elapsed_s: float) -> float | None:
    """Seconds left when ``done`` of ``total`` jobs took ``elapsed_s``: the mean time per finished
    job times the jobs left (None before the first one finishes)."""
    if done <= 0 or total < done:
        return None
    return elapsed_s / done * (total - done)


def clock_text(seconds: float | None) -> str:
    """``h:mm:ss`` (``-:--:--`` when unknown), as rich's time columns print it."""
    if seconds is None:
        return "-:--:--"
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


@contextmanager
def count_progress(console: Console, label: str, enabled: bool
                   ) -> Iterator[Callable[[int, int, str], None]]:
    """Progress over a count of jobs (sweep runs, experiment runs): yields ``update(done, total,
    last)``. A bar with done/total, the last job's label, elapsed and remaining time; when not
    enabled (not a terminal), one line per finished job with the same figures. Remaining = the
    mean time per finished job of the current batch × its jobs left (``done`` starting again, as
    the experiments' second batch does, starts a batch at the previous one's last job)."""
    prog = Progress(TextColumn(f"[bold]{label}"), BarColumn(), MofNCompleteColumn(),
                    TextColumn("{task.fields[last]}"), TimeElapsedColumn(),
                    TextColumn("{task.fields[left]} left"),
                    console=console, transient=True, disable=not enabled)
    start = time.perf_counter()
    batch = {"t0": start, "last": start, "done": 0}
    with prog:
        task = prog.add_task(label, total=None, last="", left=clock_text(None))

        def update(done: int, total: int, last: str) -> None:
            now = time.perf_counter()
            if done < batch["done"]:
                batch["t0"] = batch["last"]
            batch["done"], batch["last"] = done, now
            left = clock_text(eta_s(done, total, now - batch["t0"]))
            prog.update(task, completed=done, total=total, last=last, left=left)
            if not enabled:
                console.print(f"[{done}/{total}] {last} ({clock_text(now - start)} elapsed, "
                              f"{left} left)", highlight=False, markup=False)

        yield update

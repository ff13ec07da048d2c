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
from rich.text import Text

from swarmrt.topology import Topology


def _num(x: Any, fmt: str = ".4f") -> str:
    return "—" if x is None else format(x, fmt)


def recorded_length(summary: dict[str, Any]) -> float:
    """Simulated seconds the run recorded (its last row's t): an interrupted run's length, not
    the configured ``duration_s``."""
    until = summary.get("recorded_until_s")
    return float(summary["duration_s"] if until is None else until)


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
    until = recorded_length(summary)
    length = (f"{summary['duration_s']:g} s" if summary.get("complete", True)
              else f"{until:g} of {summary['duration_s']:g} s (incomplete)")
    title = (
        f"{topology.name}: {summary['mode']} ({summary['clock']}), {length}, "
        f"leader {summary['leader_form']}, estimator {summary['estimator']}"
        + choices_text(summary)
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

"""``swarmrt report``: PNG figures of a run (like the paper's Figs. 6–15) and a Markdown page.

:func:`run_report` reads a run folder (``summary.json`` + ``timeseries.csv``) and writes
``RUN_DIR/figures/*.png`` and ``RUN_DIR/report.md`` (title, scenario, run facts, the per-robot
metrics table with the paper's RMSE beside ours, every figure linked relatively). It is the one
entry point for ``swarmrt report``, ``swarmrt sim --report`` and ``swarmrt up --report``.

The topology: when not given, the file named by ``summary.json``'s ``"topology"`` (an absolute path)
is loaded; if it is gone the report fails with one line (:class:`ReportError`). ``summary.json``
also records the topology as run (``"topology_effective"``, after ``--set``/``--duration``
overrides); where it differs from the file, the recorded one is used and the page says so.

Every number comes from :mod:`swarmrt.metrics` (metrics are defined there, once); this module only
draws. Figures use matplotlib's object API (``matplotlib.figure.Figure``, rendered by Agg) with a
fixed layout, so no pyplot state, no display, and a few seconds for a 60 s run. Drawing choices,
each stated on the figure it affects:

* angle differences (θ_e0, θ̂_i − θ0) are made continuous in t and end wrapped to (−π, π]
  (:func:`continuous_angle`); estimator headings are drawn as θ0 + (θ̂_i − θ0), i.e. modulo 2π;
  robot heading errors as |wrap(θ_i − θ_r)| on a log axis;
* a signal that chatters tick to tick (v0 under sgn(S), and what inherits it) is drawn pale with
  a 0.2 s moving average over it (:func:`chatters`);
* velocity axes are scaled to the settled second half of the run when transient spikes would
  flatten it; the clipped peak is named and a log panel of |v_i| shows the full range;
* lines are reduced to a per-bucket min/max envelope of at most MAX_POINTS points (chatter and
  spikes stay visible); with more than MAX_LEGEND_FOLLOWERS followers they share one legend entry.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from swarmrt import metrics as M
from swarmrt.recorder import TIMESERIES
from swarmrt.run import SUMMARY, TOPOLOGY_COPY
from swarmrt.topology import Topology, TopologyError, load_topology, validate_raw

REPORT = "report.md"
FIGURES_DIR = "figures"
DPI = 110
# beyond this many followers, followers share one legend entry (colour = index along a colormap)
MAX_LEGEND_FOLLOWERS = 8
# lines longer than this are reduced to a per-bucket min/max envelope before drawing
MAX_POINTS = 2000
LOG_FLOOR = 1e-7  # log axes span at most 7 decades below their top
SMOOTH_S = 0.2  # moving-average window of the overlays drawn over chattering signals [s]
REF_STYLE: dict[str, Any] = {"color": "black", "ls": "--", "lw": 1.4}
LEADER_COLOR = "#d62728"


class ReportError(ValueError):
    """A run folder that cannot be reported on; ``str`` is one line: where, what, and the fix."""


@dataclass
class RunData:
    """Everything the figures and the page draw on."""

    run_dir: Path
    summary: dict[str, Any]
    ts: dict[str, np.ndarray]
    topology: Topology
    metrics: dict[str, Any]
    notes: list[str] = field(default_factory=list)

    @property
    def t(self) -> np.ndarray:
        return self.ts["t"]

    @property
    def label(self) -> str:
        """Scenario and duration, for figure titles."""
        s = self.summary
        dur = s.get("recorded_until_s")
        dur = self.t[-1] if dur is None else dur
        dt = self.topology.sim.dt
        return f"{self.topology.name} — {s.get('mode', '?')}, 0–{dur:g} s, dt = {dt:g} s"

    def colors(self) -> dict[str, str]:
        """A colour per robot: the leader red, followers from tab10 (or viridis when many)."""
        fids = self.topology.follower_ids
        out = {self.topology.leader_id: LEADER_COLOR}
        if len(fids) <= MAX_LEGEND_FOLLOWERS:
            palette = ["#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
                       "#17becf", "#bcbd22"]
            out.update({rid: palette[n % len(palette)] for n, rid in enumerate(fids)})
        else:
            from matplotlib import colormaps

            cmap = colormaps["viridis"]
            scale = 0.9 / max(1, len(fids) - 1)
            out.update({rid: to_hex(cmap(n * scale)) for n, rid in enumerate(fids)})
        return out

    @property
    def many(self) -> bool:
        return len(self.topology.follower_ids) > MAX_LEGEND_FOLLOWERS


# ----------------------------------------------------------------------------------------------
# loading


def load_run(run_dir: str | Path, topology: Topology | None = None) -> RunData:
    """Read ``summary.json`` and ``timeseries.csv`` of ``run_dir`` and find its topology."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReportError(
            f"{run_dir}: no such run folder — fix: give a folder written by swarmrt sim/up"
        )
    spath = run_dir / SUMMARY
    tpath = run_dir / TIMESERIES
    for p in (spath, tpath):
        if not p.is_file():
            raise ReportError(
                f"{run_dir}: not a complete run folder (no {p.name}) — fix: give a folder written "
                "by swarmrt sim/up, after the run ended"
            )
    try:
        summary = json.loads(spath.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ReportError(f"{spath}: cannot read it ({exc})") from None
    notes: list[str] = []
    if topology is None and (run_dir / TOPOLOGY_COPY).is_file():
        # the topology exactly as run, written into the folder at the run's start
        try:
            topology = load_topology(run_dir / TOPOLOGY_COPY)
        except TopologyError as exc:
            raise ReportError(f"{run_dir / TOPOLOGY_COPY}: does not load: {exc}") from None
        source = Path(summary.get("topology") or "")
        with contextlib.suppress(TopologyError, OSError):
            if source.is_file() and load_topology(source) != topology:
                notes.append(f"the topology as run differs from the file {source} (overrides "
                             "such as --set/--duration, or the file was edited since the run); "
                             "this report uses the one the run recorded (topology.toml in the "
                             "run folder)")
    elif topology is None:
        topology = _topology_from_summary(spath, summary, notes)
    else:
        _compare_with_recorded(spath, summary, topology, "the topology given", notes)
    ts = M.load_timeseries(tpath)
    if len(ts.get("t", ())) == 0:
        raise ReportError(f"{tpath}: no recorded ticks — fix: report on a run that recorded data")
    missing = [f"{rid}.x" for rid in topology.robot_ids if f"{rid}.x" not in ts]
    if missing:
        raise ReportError(
            f"{tpath}: no column {missing[0]!r} — the topology ({topology.name}, robots "
            f"{', '.join(topology.robot_ids)}) is not the one of this run — fix: pass the scenario "
            "the run used"
        )
    if summary.get("complete") is False:
        notes.append("the run did not complete; figures show the recorded prefix")
    return RunData(run_dir, summary, ts, topology, M.run_metrics(ts, topology), notes)


def _topology_from_summary(spath: Path, summary: dict[str, Any], notes: list[str]) -> Topology:
    recorded = summary.get("topology")
    if not recorded:
        raise ReportError(
            f"{spath}: no topology path recorded — fix: pass the scenario file "
            "(swarmrt report RUN_DIR --topology PATH)"
        )
    path = Path(recorded)
    if not path.is_file():
        raise ReportError(
            f"{spath}: topology file {recorded} not found (moved or deleted?) — fix: pass it "
            "with swarmrt report RUN_DIR --topology PATH"
        )
    try:
        topo = load_topology(path)
    except TopologyError as exc:
        raise ReportError(f"{spath}: recorded topology no longer loads: {exc}") from None
    ran = _compare_with_recorded(spath, summary, topo, f"the file {recorded}", notes)
    return ran if ran is not None else topo


def _compare_with_recorded(
    spath: Path, summary: dict[str, Any], topo: Topology, what: str, notes: list[str]
) -> Topology | None:
    """The topology recorded in summary.json (None if absent); a note when ``topo`` differs."""
    snap = summary.get("topology_effective")
    if snap is None:
        return None
    try:
        ran = validate_raw(snap, spath)
    except TopologyError as exc:
        raise ReportError(f"{spath}: topology_effective does not validate: {exc}") from None
    if ran != topo:
        if what.startswith("the file"):
            notes.append(
                f"the topology as run differs from {what} (overrides such as --set/--duration, "
                "or the file was edited since the run); this report uses the topology recorded "
                "in summary.json"
            )
        else:
            notes.append(
                f"{what} differs from the topology recorded in summary.json (overrides, or a "
                "different file); this report uses the one given"
            )
    return ran


# ----------------------------------------------------------------------------------------------
# drawing helpers


def _envelope(
    t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """At most ~``max_points`` points, keeping each bucket's min and max (chatter stays visible)."""
    n = len(t)
    if n <= max_points:
        return t, y
    b = max_points // 2
    edges = np.linspace(0, n, b + 1).astype(int)
    starts = edges[:-1]
    filled_lo = np.where(np.isfinite(y), y, np.inf)
    filled_hi = np.where(np.isfinite(y), y, -np.inf)
    lo = np.minimum.reduceat(filled_lo, starts)
    hi = np.maximum.reduceat(filled_hi, starts)
    lo[~np.isfinite(lo)] = np.nan
    hi[~np.isfinite(hi)] = np.nan
    tt = np.empty(2 * b)
    yy = np.empty(2 * b)
    tt[0::2] = t[starts]
    tt[1::2] = t[edges[1:] - 1]
    yy[0::2] = lo
    yy[1::2] = hi
    return tt, yy


def _line(ax: Axes, t: np.ndarray, y: np.ndarray, **kw: Any) -> Line2D:
    tt, yy = _envelope(t, y)
    return ax.plot(tt, yy, **kw)[0]


def chatters(y: np.ndarray) -> bool:
    """True when, over the second (settled) half of the run, a signal flips by about its own spread
    from one tick to the next (the sgn(S) chattering of v0) and the flips are a visible part of
    its range there. Such a signal is drawn thin and pale, with a moving-average overlay."""
    y = y[len(y) // 2 :]
    y = y[np.isfinite(y)]
    if len(y) < 10:
        return False
    step = float(np.median(np.abs(np.diff(y))))
    spread = float(np.median(np.abs(y - np.median(y))))
    lo, hi = np.percentile(y, [1, 99])
    return bool(step > 0.5 * spread and step > 0.02 * float(hi - lo))


def _signal(
    ax: Axes, t: np.ndarray, y: np.ndarray, color: str, label: str, dt: float, lw: float = 1.3
) -> None:
    """Draw y(t); a chattering signal as a pale raw line plus its moving average (see _legend)."""
    if chatters(y):
        raw = _line(ax, t, y, color=color, lw=0.4, alpha=0.3, label="_raw")
        raw.set_gid("raw")
        n = max(1, round(SMOOTH_S / dt))
        _line(ax, t, M.moving_average(y, n), color=color, lw=lw, label=label)
    else:
        _line(ax, t, y, color=color, lw=lw, label=label)


def continuous_angle(d: np.ndarray) -> np.ndarray:
    """An angle difference made continuous in time (``np.unwrap`` over the finite samples) and
    shifted by a multiple of 2π so that its last value lies in (−π, π]: no ±π jumps while a heading
    turns through the branch cut, and the end value is the wrapped error of the metrics."""
    out = np.full(len(d), np.nan)
    ok = np.isfinite(d)
    if ok.any():
        u = np.unwrap(d[ok])
        out[ok] = u - 2.0 * np.pi * np.round(u[-1] / (2.0 * np.pi))
    return out


def _legend(ax: Axes, run: RunData, extra: Sequence[Line2D] = (), **kw: Any) -> None:
    """Legend; with many followers their lines share one proxy entry; one entry explains the pale
    raw lines of chattering signals."""
    handles, labels = ax.get_legend_handles_labels()
    if run.many:
        fids = set(run.topology.follower_ids)
        keep = [(h, lab) for h, lab in zip(handles, labels, strict=True)
                if lab.split(" ")[0] not in fids]
        handles = [h for h, _ in keep]
        labels = [lab for _, lab in keep]
        first, last = run.topology.follower_ids[0], run.topology.follower_ids[-1]
        handles.append(Line2D([], [], color="#3b528b", lw=1.3))
        labels.append(f"followers {first}…{last} (viridis, by index)")
    if any(line.get_gid() == "raw" for line in ax.get_lines()):
        handles.append(Line2D([], [], color="0.5", lw=4.0, alpha=0.3))
        labels.append(f"pale: raw (chatters tick to tick); solid: {SMOOTH_S:g} s moving average")
    for h in extra:
        handles.append(h)
        labels.append(str(h.get_label()))
    kw.setdefault("fontsize", 8)
    kw.setdefault("loc", "best")
    kw.setdefault("framealpha", 0.9)
    ax.legend(handles, labels, **kw)


def _rows(
    fig: Figure, rows_in: Sequence[float], width: float, top_in: float = 0.85,
    gap_in: float | Sequence[float] = 0.3, bottom_in: float = 0.55,
) -> list[tuple[float, float]]:
    """Size ``fig`` for stacked rows of the given heights [in], separated by ``gap_in`` [in] (one
    value, or one per gap); (bottom, height) of each row as figure fractions. A fixed layout: far
    cheaper than matplotlib's constrained layout."""
    gaps = [gap_in] * (len(rows_in) - 1) if isinstance(gap_in, int | float) else list(gap_in)
    total = top_in + bottom_in + sum(rows_in) + sum(gaps)
    fig.set_size_inches(width, total)
    out, y = [], total - top_in
    for n, h in enumerate(rows_in):
        y -= h
        out.append((y / total, h / total))
        y -= gaps[n] if n < len(gaps) else 0.0
    return out


def _fig(rows: int, height: float = 2.6, width: float = 10.0, gap: float = 0.3,
         ) -> tuple[Figure, list[Axes]]:
    """A figure of ``rows`` stacked axes sharing the t axis."""
    fig = Figure()
    left, right = 1.05 / width, 1.0 - 0.25 / width
    axes: list[Axes] = []
    for b, h in _rows(fig, [height] * rows, width, gap_in=gap):
        axes.append(fig.add_axes((left, b, right - left, h), sharex=axes[0] if axes else None))
    for ax in axes[:-1]:
        ax.tick_params(labelbottom=False)
    return fig, axes


def _finish(fig: Figure, run: RunData, title: str, axes: Sequence[Axes]) -> Figure:
    fig.suptitle(f"{title}\n{run.label}", fontsize=11, y=1.0 - 0.08 / fig.get_figheight())
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[-1].set_xlim(float(run.t[0]), float(run.t[-1]))
    return fig


def _settled_limits(
    run: RunData, arrays: Sequence[np.ndarray], keep: Sequence[np.ndarray] = ()
) -> tuple[float, float, bool]:
    """y-limits holding 98 % of the samples of the run's second half (the settled part) and all of
    ``keep``, padded by half their span; and whether any sample of the run lies beyond them."""
    late = run.t >= 0.5 * float(run.t[-1])
    vals = np.concatenate([a[late][np.isfinite(a[late])] for a in arrays])
    every = np.concatenate([a[np.isfinite(a)] for a in arrays])
    if len(vals) == 0 or len(every) == 0:
        return -1.0, 1.0, False
    lo, hi = (float(v) for v in np.percentile(vals, [1, 99]))
    for k in keep:
        fk = k[np.isfinite(k)]
        if len(fk):
            lo, hi = min(lo, float(fk.min())), max(hi, float(fk.max()))
    pad = 0.5 * max(hi - lo, 1e-6)
    lo, hi = lo - pad, hi + pad
    if every.min() >= lo and every.max() <= hi:  # nothing to clip: show everything
        span = float(every.max() - every.min())
        return float(every.min()) - 0.08 * span, float(every.max()) + 0.08 * span, False
    return lo, hi, True


def _peak(run: RunData, key: str) -> tuple[float, str, float]:
    """Largest |value| of ``<id>.<key>`` over the robots: (value, robot id, time [s])."""
    best = (0.0, "", 0.0)
    for rid in run.topology.robot_ids:
        y = np.abs(run.ts[f"{rid}.{key}"])
        if np.isfinite(y).any():
            k = int(np.nanargmax(y))
            if y[k] > best[0]:
                best = (float(y[k]), rid, float(run.t[k]))
    return best


def fault_events(topo: Topology) -> list[tuple[float, str]]:
    """(time [s], label) of every scheduled fault instant: ``at`` times, window starts (> 0) and
    ends, as written in ``[[faults]]``, and each crash of ``crash``/``chaos`` faults (what was
    scheduled, not what a host reported)."""
    from swarmrt.chaos import crash_schedule

    out: list[tuple[float, str]] = []
    # chaos faults have no times of their own: their crashes, expanded from the seed as `up`
    # carries them out (crash faults too, named by robot)
    out += [(float(c.at), f"crash {c.robot}") for c in crash_schedule(topo)]
    for f in topo.faults:
        d = f.model_dump() if hasattr(f, "model_dump") else dict(f)
        kind = str(d.get("kind", "fault"))
        if kind in ("crash", "chaos"):
            if d.get("start") and kind == "chaos":
                out.append((float(d["start"]), "chaos starts"))
            if d.get("end") is not None and kind == "chaos":
                out.append((float(d["end"]), "chaos ends"))
            continue
        at = d.get("at")
        for t in at if isinstance(at, list | tuple) else ([] if at is None else [at]):
            out.append((float(t), kind))
        if d.get("start"):
            out.append((float(d["start"]), f"{kind} starts"))
        if d.get("end") is not None:
            out.append((float(d["end"]), f"{kind} ends"))
    return sorted(out)


def _mark_faults(axes: Sequence[Axes], run: RunData) -> None:
    """Dotted vertical lines at the fault instants, labelled on the first axes."""
    events = [(t, lab) for t, lab in fault_events(run.topology) if t <= float(run.t[-1])]
    for n, (t, lab) in enumerate(events):
        for ax in axes:
            ax.axvline(t, color="#7f7f7f", ls=":", lw=1.1, zorder=1)
        if len(events) <= 12:
            axes[0].annotate(lab, (t, 1.0), xycoords=("data", "axes fraction"),
                             xytext=(2, -10 - 9 * (n % 3)), textcoords="offset points",
                             fontsize=7, color="0.3")


# ----------------------------------------------------------------------------------------------
# figures (each returns None when the run has nothing to show for it)


def _formation_order(topo: Topology) -> tuple[list[str], np.ndarray]:
    """Robot ids ordered by the angle of their desired offset about the formation's centroid
    (the leader's offset is 0), so that the desired polygon does not cross itself; offsets [m]."""
    offs = np.array([(0.0, 0.0) if r.role == "leader" else r.offset for r in topo.robots])
    c = offs.mean(axis=0)
    order = np.argsort(np.arctan2(offs[:, 1] - c[1], offs[:, 0] - c[0]))
    return [topo.robots[i].id for i in order], offs[order]


def _draw_snapshot(ax: Axes, run: RunData, k: int, ids: list[str], offs: np.ndarray,
                   col: dict[str, str], ms: float = 22.0) -> tuple[np.ndarray, np.ndarray]:
    """Robots (filled, solid polygon) and desired points p_r + Δ_i (x, dotted polygon) at tick k."""
    ts = run.ts
    px = np.array([ts[f"{rid}.x"][k] for rid in ids])
    py = np.array([ts[f"{rid}.y"][k] for rid in ids])
    dx = ts["ref.x"][k] + offs[:, 0]
    dy = ts["ref.y"][k] + offs[:, 1]
    if len(ids) > 2:
        ax.fill(dx, dy, fc="none", ec="0.3", ls=":", lw=1.2, zorder=4)
        ax.fill(px, py, fc="0.55", alpha=0.18, ec="0.15", lw=0.9, zorder=4)
    ax.scatter(dx, dy, s=ms * 1.3, marker="x", c="0.2", lw=1.2, zorder=6)
    ax.scatter(px, py, s=ms, c=[col[rid] for rid in ids], edgecolors="black", lw=0.5, zorder=6)
    return np.concatenate([px, dx]), np.concatenate([py, dy])


def fig_trajectories(run: RunData, snapshots: int = 5) -> Figure:
    """Paths in the world frame (paper Figs. 6, 10): a full view when robots stray far, a view
    around the reference path with formation snapshots, and a zoom on each snapshot."""
    ts, topo, col = run.ts, run.topology, run.colors()
    ids, offs = _formation_order(topo)
    n = len(run.t)
    snaps = sorted({round(i) for i in np.linspace(0, n - 1, snapshots)})
    # the view around the reference path, and whether robots leave it
    margin = float(np.max(np.abs(offs))) + 3.0
    rx, ry = ts["ref.x"], ts["ref.y"]
    view = (np.nanmin(rx) - margin, np.nanmax(rx) + margin, np.nanmin(ry) - margin,
            np.nanmax(ry) + margin)
    allx = np.concatenate([ts[f"{rid}.x"] for rid in ids])
    ally = np.concatenate([ts[f"{rid}.y"] for rid in ids])
    out_by = float(np.nanmax(np.concatenate([
        view[0] - allx, allx - view[1], view[2] - ally, ally - view[3], [0.0]])))
    full = out_by > 0.15 * max(view[1] - view[0], view[3] - view[2])

    width = 11.0
    inner = width - 1.05 - 0.25
    strip_h = float(np.clip(inner * (view[3] - view[2]) / (view[1] - view[0]), 1.8, 4.5))
    rows = ([4.2] if full else []) + [strip_h, 2.2]
    fig = Figure()
    place = _rows(fig, rows, width, top_in=0.85, gap_in=[0.75] * (len(rows) - 2) + [1.05])
    left = 1.05 / width
    axw = inner / width

    def paths(ax: Axes, label: bool) -> None:
        ax.plot(rx, ry, **REF_STYLE, label="reference R_r" if label else "_", zorder=2)
        for r in topo.robots:
            x, y = ts[f"{r.id}.x"], ts[f"{r.id}.y"]
            ax.plot(x, y, color=col[r.id], lw=1.5 if r.role == "leader" else 0.9,
                    label=f"{r.id} ({r.role})" if label else "_", zorder=3)
            ax.plot(x[0], y[0], marker="s", ms=7, mfc="white", mec=col[r.id], mew=1.8, zorder=5)
        ax.plot(rx[0], ry[0], marker="s", ms=7, mfc="white", mec="black", mew=1.8, zorder=5)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)

    # swatches as drawn: starts edged in each robot's colour (the reference's black), robots
    # at a snapshot filled in their colour inside a grey polygon
    some = col[topo.follower_ids[0]] if topo.follower_ids else col[topo.leader_id]
    extra = [
        Line2D([], [], ls="none", marker="s", mfc="white", mec=some, mew=1.5,
               label="start (t = 0), in each robot's colour; black: the reference"),
        Line2D([], [], color="0.15", lw=0.9, marker="o", ms=5, mfc=some, mec="black", mew=0.5,
               label="robots at a snapshot instant (their colours; grey: their polygon)"),
        Line2D([], [], color="0.3", ls=":", lw=1.2, marker="x", ms=5, mec="0.2",
               label="desired points p_r + Δ_i (leader: p_r)"),
    ]
    row = 0
    if full:
        b, h = place[0]
        ax_full = fig.add_axes((left, b, axw, h))
        paths(ax_full, True)
        ax_full.set_aspect("equal", adjustable="datalim")
        ax_full.add_patch(Rectangle((view[0], view[2]), view[1] - view[0], view[3] - view[2],
                                    fc="none", ec="0.4", ls="--", lw=0.8, zorder=1))
        ax_full.set_title("whole run (dashed box: the view below)", fontsize=9)
        _legend(ax_full, run, extra, loc="best", ncol=2)
        row = 1
    b, h = place[row]
    ax = fig.add_axes((left, b, axw, h))
    paths(ax, not full)
    for k in snaps[1:]:  # t = 0 is the start markers; its polygon is in the first zoom
        xs, ys = _draw_snapshot(ax, run, k, ids, offs, col, ms=14.0)
        ax.annotate(f"t = {run.t[k]:g} s", (float(np.nanmean(xs)), float(np.nanmax(ys))),
                    xytext=(0, 5), textcoords="offset points", fontsize=8,
                    ha="right" if k == snaps[-1] else "center",
                    color="0.15", zorder=7)
    # widen the view to the box's aspect, so that equal axes need no further adjustment
    box = h * fig.get_figheight() / (axw * fig.get_figwidth())
    cx, cy = 0.5 * (view[0] + view[1]), 0.5 * (view[2] + view[3])
    hw = 0.5 * max(view[1] - view[0], (view[3] - view[2]) / box)
    ax.set_xlim(cx - hw, cx + hw)
    ax.set_ylim(cy - hw * box, cy + hw * box)
    ax.set_aspect("equal", adjustable="box")
    title = "around the reference path, with the formation at the snapshot instants"
    if out_by > 0:
        title += f" (paths leave this view by up to {out_by:.0f} m)"
    ax.set_title(title, fontsize=9)
    if not full:
        _legend(ax, run, extra, loc="best", ncol=2)
    # one zoom per snapshot: the last second of motion as trails
    b, h = place[row + 1]
    gap = 0.45 / width
    w = (axw - gap * (len(snaps) - 1)) / len(snaps)
    trail = max(1, round(1.0 / topo.sim.dt))
    for j, k in enumerate(snaps):
        axs = fig.add_axes((left + j * (w + gap), b, w, h))
        lo = max(0, k - trail)
        axs.plot(rx[lo : k + 1] + 0.0, ry[lo : k + 1], **{**REF_STYLE, "lw": 1.0})
        for rid, (ox, oy) in zip(ids, offs, strict=True):
            axs.plot(ts[f"{rid}.x"][lo : k + 1], ts[f"{rid}.y"][lo : k + 1], color=col[rid], lw=0.9)
            axs.plot(rx[lo : k + 1] + ox, ry[lo : k + 1] + oy, color="0.55", lw=0.6, ls=":")
        xs, ys = _draw_snapshot(axs, run, k, ids, offs, col)
        cx = float(np.nanmean(ts["ref.x"][k] + offs[:, 0]))
        cy = float(np.nanmean(ts["ref.y"][k] + offs[:, 1]))
        half = 1.12 * float(np.nanmax(np.abs(np.concatenate([xs - cx, ys - cy])))) + 0.5
        axs.set_xlim(cx - half, cx + half)
        axs.set_ylim(cy - half, cy + half)
        axs.set_aspect("equal", adjustable="box")
        axs.set_title(f"t = {run.t[k]:.1f} s", fontsize=9)
        axs.tick_params(labelsize=7)
        axs.set_xlabel("x [m]", fontsize=8)
        if j == 0:
            axs.set_ylabel("y [m]", fontsize=8)
        axs.grid(True, alpha=0.3)
    fig.text(left, b + h + 0.4 / fig.get_figheight(),
             "snapshots, zoomed (trails: the last 1 s; dotted: the desired points' last 1 s)",
             fontsize=9)
    fig.suptitle(f"Trajectories and formation (cf. paper Figs. 6, 10)\n{run.label}", fontsize=11,
                 y=1.0 - 0.08 / fig.get_figheight())
    return fig


def fig_leader_errors(run: RunData) -> Figure:
    """x_e0, y_e0, θ_e0 vs t (paper Fig. 7)."""
    e = M.leader_tracking_errors(run.ts, run.topology)
    lead = run.topology.leader_id
    fig, axes = _fig(3)
    series = (
        (e["x_e0"], "x_e0 [m]"),
        (e["y_e0"], "y_e0 [m]"),
        (continuous_angle(e["theta_e0"]), "θ_e0 = θ_r − θ0 [rad]"),
    )
    for ax, (y, lab) in zip(axes, series, strict=True):
        _line(ax, run.t, y, color=LEADER_COLOR, lw=1.3)
        ax.axhline(0.0, color="black", lw=0.6)
        ax.set_ylabel(lab)
        ax.text(0.99, 0.93, f"at t = {run.t[-1]:g} s: {y[-1]:+.4f}", transform=ax.transAxes,
                ha="right", va="top", fontsize=8,
                bbox={"fc": "white", "ec": "0.8", "alpha": 0.9})
    axes[0].set_title("in the leader's body frame: [x_e0, y_e0] = R(θ0)ᵀ (p_r − p_0); "
                      "θ_e0 continuous in t, final value wrapped to (−π, π]", fontsize=9)
    return _finish(fig, run, f"Leader tracking error, reference − {lead} (cf. paper Fig. 7)",
                   axes)


def fig_leader_velocities(run: RunData) -> Figure:
    """v_r, v0 and ω_r, ω0 vs t (paper Fig. 8)."""
    lead = run.topology.leader_id
    dt = run.topology.sim.dt
    fig, axes = _fig(2, height=3.0)
    for ax, f, unit, sym in zip(axes, ("v", "omega"), ("m/s", "rad/s"), ("v", "ω"), strict=True):
        _signal(ax, run.t, run.ts[f"{lead}.{f}"], LEADER_COLOR, f"{sym}0 ({lead})", dt)
        _line(ax, run.t, run.ts[f"ref.{f}"], **REF_STYLE, label=f"{sym}_r (reference)")
        ax.set_ylabel(f"{sym} [{unit}]")
        _legend(ax, run, loc="lower right")
    return _finish(fig, run, f"Linear and angular velocity of the reference and {lead} "
                   "(cf. paper Fig. 8)", axes)


def fig_leader_velocity_errors(run: RunData) -> Figure:
    """v_r − v0 and ω_r − ω0 vs t (paper Fig. 9)."""
    e = M.leader_velocity_errors(run.ts, run.topology)
    dt = run.topology.sim.dt
    lead = run.topology.leader_id
    fig, axes = _fig(2, height=3.0)
    for ax, key, lab in zip(axes, ("v_e0", "omega_e0"),
                            ("v_r − v0 [m/s]", "ω_r − ω0 [rad/s]"), strict=True):
        _signal(ax, run.t, e[key], LEADER_COLOR, lab.split(" [")[0], dt)
        ax.axhline(0.0, color="black", lw=0.6)
        ax.set_ylabel(lab)
        _legend(ax, run, loc="upper right")
    return _finish(fig, run, f"Velocity error, reference − {lead} (cf. paper Fig. 9)", axes)


def fig_estimates(run: RunData) -> Figure | None:
    """x̂_i, ŷ_i, θ̂_i of each follower beside the leader's x0, y0, θ0 (paper Fig. 12)."""
    errs = M.estimator_errors(run.ts, run.topology)
    if not errs:
        return None
    lead = run.topology.leader_id
    col = run.colors()
    fig, axes = _fig(3, gap=0.45)
    th0 = run.ts[f"{lead}.theta"]
    for ax, f, sym, unit in zip(axes, ("x", "y", "theta"), ("x", "y", "θ"), ("m", "m", "rad"),
                                strict=True):
        _line(ax, run.t, run.ts[f"{lead}.{f}"], color=LEADER_COLOR, lw=3.0, alpha=0.45,
              label=f"{lead}: {sym}0 (true)")
        for rid, e in errs.items():
            y = th0 + continuous_angle(e["theta"]) if f == "theta" else run.ts[f"{rid}.est_{f}"]
            _line(ax, run.t, y, color=col[rid], lw=1.0, label=f"{rid} {sym}̂ (estimate)")
        ax.set_ylabel(f"{sym} [{unit}]")
        _legend(ax, run, loc="upper right", ncol=2)
    axes[2].set_title("θ̂_i drawn as θ0 + (θ̂_i − θ0), the difference continuous in t and ending "
                      "in (−π, π]: the estimate modulo 2π", fontsize=9)
    return _finish(fig, run, "Leader state and each follower's estimate of it (cf. paper Fig. 12)",
                   axes)


def fig_estimator_errors(run: RunData) -> Figure | None:
    """x̂ − x0, ŷ − y0, θ̂ − θ0, v̂ − v0, ω̂ − ω0 of each follower (paper Figs. 11, 13)."""
    errs = M.estimator_errors(run.ts, run.topology)
    if not errs:
        return None
    col = run.colors()
    dt = run.topology.sim.dt
    fig, axes = _fig(5, height=2.0, gap=0.4)
    labels = ("x̂ − x0 [m]", "ŷ − y0 [m]", "θ̂ − θ0 [rad]", "v̂ − v0 [m/s]", "ω̂ − ω0 [rad/s]")
    for ax, f, lab in zip(axes, ("x", "y", "theta", "v", "omega"), labels, strict=True):
        for rid, e in errs.items():
            y = continuous_angle(e[f]) if f == "theta" else e[f]
            _signal(ax, run.t, y, col[rid], rid, dt, lw=1.0)
        ax.axhline(0.0, color="black", lw=0.6)
        ax.set_ylabel(lab)
        _legend(ax, run, loc="upper right", ncol=4)
        if not run.many:
            # a chattering error's last tick is ± its chatter: give its mean over SMOOTH_S instead
            if any(chatters(e[f]) for e in errs.values()):
                n = max(1, round(SMOOTH_S / dt))
                vals = {rid: float(np.nanmean(e[f][-n:])) for rid, e in errs.items()}
                when = f"mean over the last {SMOOTH_S:g} s"
            else:
                vals = {rid: float(e[f][-1]) for rid, e in errs.items()}
                when = f"at t = {run.t[-1]:g} s"
            finals = ", ".join(f"{rid} {v:+.3g}" for rid, v in vals.items())
            ax.text(0.99, 0.05, f"{when}: {finals}", transform=ax.transAxes,
                    ha="right", va="bottom", fontsize=8,
                    bbox={"fc": "white", "ec": "0.8", "alpha": 0.9})
    axes[2].set_title("θ̂ − θ0 continuous in t, final value wrapped to (−π, π]", fontsize=9)
    return _finish(fig, run, "Estimation error of each follower against the leader's true state "
                   "(cf. paper Figs. 11, 13)", axes)


def fig_tracking_errors(run: RunData) -> Figure:
    """|p_i − p_i*| and θ_i − θ_r of every robot (paper Fig. 14)."""
    pe = M.formation_errors(run.ts, run.topology)
    he = M.heading_errors(run.ts, run.topology)
    col = run.colors()
    fig, axes = _fig(2, height=3.2, gap=0.45)
    for r in run.topology.robots:
        lw = 1.6 if r.role == "leader" else 1.0
        _line(axes[0], run.t, pe[r.id], color=col[r.id], lw=lw, label=f"{r.id} ({r.role})")
        _line(axes[1], run.t, np.abs(he[r.id]), color=col[r.id], lw=lw,
              label=f"{r.id} ({r.role})")
    axes[0].set_ylabel("|p_i − p_i*| [m] (log)")
    axes[0].set_title("position error: p_0* = p_r (leader), p_i* = p_r + Δ_i (followers)",
                      fontsize=9)
    for ax, unit in zip(axes, ("m", "rad"), strict=True):
        ax.set_yscale("log")
        lo, hi = ax.get_ylim()
        if lo < LOG_FLOOR * hi:  # e.g. the leader's heading error reaches 1e-16 rad
            ax.set_ylim(LOG_FLOOR * hi, hi)
            ax.text(0.005, 0.02, f"axis floor {LOG_FLOOR * hi:.0e} {unit}", fontsize=7,
                    transform=ax.transAxes, color="0.3")
    axes[1].set_ylabel("|wrap(θ_i − θ_r)| [rad] (log)")
    axes[1].set_title("heading error, wrapped to (−π, π]", fontsize=9)
    _legend(axes[0], run, loc="upper right", ncol=4)
    _mark_faults(axes, run)
    return _finish(fig, run, "Tracking error of every robot against its desired point "
                   "(cf. paper Fig. 14)", axes)


def fig_velocities(run: RunData) -> Figure:
    """v_i and ω_i of every robot (paper Fig. 15). Linear axes holding 99 % of the samples; when
    spikes go beyond, they are marked and a log panel of |v_i| shows the full range."""
    col = run.colors()
    dt = run.topology.sim.dt
    ids = run.topology.robot_ids
    lims = {f: _settled_limits(run, [run.ts[f"{r}.{f}"] for r in ids], [run.ts[f"ref.{f}"]])
            for f in ("v", "omega")}
    vclip = lims["v"][2]
    fig, axes = _fig(3 if vclip else 2, height=3.0, gap=0.45)
    half = 0.5 * float(run.t[-1])
    for ax, f, unit, sym in zip(axes, ("v", "omega"), ("m/s", "rad/s"), ("v", "ω"), strict=False):
        _line(ax, run.t, run.ts[f"ref.{f}"], **REF_STYLE, label=f"{sym}_r (reference)")
        for r in run.topology.robots:
            _signal(ax, run.t, run.ts[f"{r.id}.{f}"], col[r.id], r.id, dt,
                    lw=1.6 if r.role == "leader" else 1.0)
        lo, hi, clipped = lims[f]
        ax.set_ylim(lo, hi)
        ax.set_ylabel(f"{sym}_i [{unit}]")
        if clipped:
            peak, rid, tp = _peak(run, f)
            ax.set_title(f"axis scaled to the settled half (t ≥ {half:g} s); values beyond are "
                         f"clipped — the largest, |{sym}| = {peak:.4g} {unit} ({rid}, "
                         f"t = {tp:.2f} s)" + (", see the panel below" if f == "v" else ""),
                         fontsize=9)
        _legend(ax, run, loc="upper right", ncol=3)
    if vclip:
        ax = axes[2]
        for r in run.topology.robots:
            _line(ax, run.t, np.abs(run.ts[f"{r.id}.v"]), color=col[r.id],
                  lw=1.2 if r.role == "leader" else 0.8)
        ax.set_yscale("log")
        ax.set_ylabel("|v_i| [m/s] (log)")
        ax.set_title("full range of |v_i| (raw)", fontsize=9)
    return _finish(fig, run, "Linear and angular velocity commands of every robot "
                   "(cf. paper Fig. 15)", axes)


def fig_total_error(run: RunData) -> Figure | None:
    """E(t) of §4.4 with the convergence threshold and time."""
    if not run.topology.follower_ids:
        return None
    e = M.total_error(run.ts, run.topology)
    thr = run.metrics["convergence_threshold"]
    tc = run.metrics["convergence_time_s"]
    fig, axes = _fig(1, height=4.0)
    ax = axes[0]
    _line(ax, run.t, e, color="#1f77b4", lw=1.3, label="E(t)")
    ax.axhline(thr, color="#d62728", ls="--", lw=1.0, label=f"threshold {thr:g}")
    if tc is not None:
        ax.axvline(tc, color="#2ca02c", ls="-.", lw=1.2,
                   label=f"convergence time {tc:.2f} s (E stays below the threshold after it)")
    else:
        ax.text(0.99, 0.97, "E(t) does not settle below the threshold in this run",
                transform=ax.transAxes, ha="right", va="top", fontsize=9, color="#d62728")
    fin = e[np.isfinite(e) & (e > 0)]
    log = len(fin) > 0 and float(np.max(fin)) / max(float(np.min(fin)), 1e-12) > 30
    if log:
        ax.set_yscale("log")
    ax.set_ylabel("E(t) [m, rad mixed]" + (" (log)" if log else ""))
    ax.set_title("E(t) = (Σ_followers |x_i − x_r − Δx_i|² + |y_i − y_r − Δy_i|² + "
                 "wrap(θ_i − θ_r)²)^½  (§4.4)", fontsize=9)
    ax.legend(fontsize=8, loc="best" if run.topology.faults else "upper right", framealpha=0.9)
    _mark_faults(axes, run)
    return _finish(fig, run, "Total formation error E(t)", axes)


def fig_guard(run: RunData) -> Figure | None:
    """When the 1/Ω guard of eq. (69) acted: per-follower raster and its 1 s rolling fraction."""
    act = M.guard_activity(run.ts, run.topology, window_s=1.0)
    if not act or run.topology.follower.controller == "kanayama":  # no 1/Ω in that law
        return None
    col = run.colors()
    rids = list(act)
    fig, axes = _fig(2, height=max(2.4, min(0.25 * len(rids), 5.0)), gap=0.45)
    raster = np.array([run.ts[f"{rid}.guard"] for rid in rids])
    raster = np.where(np.isfinite(raster), (raster > 0.5).astype(float), 0.0)
    t = run.t
    if raster.shape[1] > MAX_POINTS:  # max over buckets keeps every active tick visible
        edges = np.linspace(0, raster.shape[1], MAX_POINTS + 1).astype(int)
        raster = np.maximum.reduceat(raster, edges[:-1], axis=1)
    axes[0].imshow(raster, aspect="auto", interpolation="nearest", cmap="Greys", vmin=0, vmax=1,
                   extent=(float(t[0]), float(t[-1]), len(rids) - 0.5, -0.5))
    for j in range(1, len(rids)):
        axes[0].axhline(j - 0.5, color="white", lw=1.0)
    step = max(1, len(rids) // 12)
    axes[0].set_yticks(range(0, len(rids), step), rids[::step])
    axes[0].set_ylabel("follower\n(black: guard active)")
    for rid in rids:
        frac = run.metrics["robots"][rid].get("pd_guard", {}).get("active_fraction")
        lab = rid + (f" ({100 * frac:.1f} % of ticks)" if frac is not None else "")
        _line(axes[1], t, 100 * act[rid], color=col[rid], lw=1.0, label=lab)
    if not np.any(raster):
        axes[0].text(0.5, 0.5, "the guard never acted in this run", transform=axes[0].transAxes,
                     ha="center", va="center", fontsize=10, color="0.3")
    axes[1].set_ylabel("ticks active [%]\n(1 s centred window)")
    axes[1].set_ylim(-3, 103)
    _legend(axes[1], run, loc="upper right", ncol=4)
    fol = run.topology.follower
    axes[0].set_title(f"guard = {fol.guard!r}: |Ω| floored at ω_min = {fol.omega_min:g} rad/s "
                      "in the division of eq. (69)", fontsize=9)
    fig = _finish(fig, run, "Activity of the 1/Ω guard of the PD law", axes)
    axes[0].grid(False)
    return fig


# name, heading on the page, figure function
FIGURES: list[tuple[str, str, Callable[[RunData], Figure | None]]] = [
    ("trajectories", "Trajectories and formation snapshots", fig_trajectories),
    ("leader_tracking_errors", "Leader tracking error (Fig. 7)", fig_leader_errors),
    ("leader_velocities", "Leader and reference velocities (Fig. 8)", fig_leader_velocities),
    ("leader_velocity_errors", "Leader velocity errors (Fig. 9)", fig_leader_velocity_errors),
    ("estimates", "Estimator trajectories (Fig. 12)", fig_estimates),
    ("estimator_errors", "Estimation errors (Figs. 11, 13)", fig_estimator_errors),
    ("tracking_errors", "Tracking errors of every robot (Fig. 14)", fig_tracking_errors),
    ("velocities", "Velocities of every robot (Fig. 15)", fig_velocities),
    ("total_error", "Total formation error E(t) (§4.4)", fig_total_error),
    ("pd_guard", "1/Ω guard activity", fig_guard),
]


# ----------------------------------------------------------------------------------------------
# the page


def _num(x: Any, fmt: str = ".4f") -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def metrics_markdown(run: RunData) -> str:
    """The per-robot metrics table (Markdown), the paper's RMSE beside ours where it is printed."""
    paper = run.topology.paper.rmse
    head = ["robot", "role", "RMSE pos [m]"]
    if paper:
        head += ["paper RMSE [m]", "ours/paper"]
    head += ["final err [m]", "RMSE θ [rad]", "final est. err \\|x̂−x0, ŷ−y0\\| [m]", "v RMS [m/s]",
             "1/Ω guard active"]
    align = ["---"] * 2 + ["---:"] * (len(head) - 2)
    rows = ["| " + " | ".join(head) + " |", "|" + "|".join(align) + "|"]
    for rid, m in run.metrics["robots"].items():
        row = [rid, m["role"], _num(m["rmse_position"])]
        if paper:
            p = paper.get(rid)
            ratio = m["rmse_position"] / p if p and m["rmse_position"] is not None else None
            row += [_num(p), _num(ratio, ".2f")]
        row += [_num(m["final_position_error"]), _num(m["rmse_heading"])]
        est = m.get("estimator_final_error")
        if est and est["x"] is not None and est["y"] is not None:
            row.append(_num(math.hypot(est["x"], est["y"])))
        else:
            row.append("—")
        row.append(_num(m["v_rms"], ".3f"))
        g = m.get("pd_guard")
        row.append(f"{100 * g['active_fraction']:.1f} %" if g and g["active_fraction"] is not None
                   else "—")
        rows.append("| " + " | ".join(row) + " |")
    return "\n".join(rows)


def _facts(run: RunData) -> list[str]:
    s, topo = run.summary, run.topology
    wall = s.get("wall_time_s")
    rtf = s.get("real_time_factor")
    until = run.metrics["recorded_until_s"]
    facts = [
        ("mode", f"{s.get('mode', '?')}"),
        ("clock", f"{s.get('clock', '?')}"),
        ("duration", f"{s.get('duration_s', topo.sim.duration):g} s (recorded 0–{until:g} s, "
                     f"{run.metrics['recorded_ticks']} ticks)"),
        ("dt", f"{topo.sim.dt:g} s, integrator {topo.sim.integrator}"),
        ("wall time", (f"{wall:.2f} s" if wall is not None else "—")
         + (f" ({rtf:.1f}× real time)" if rtf else "")),
        ("complete", "yes" if s.get("complete", True) else "no"),
        ("leader", f"form {topo.leader.form}, k0 = {topo.leader.k0:g}, k3 = {topo.leader.k3:g}, "
                   f"α = {topo.leader.alpha:g}, φ = {topo.leader.phi:g}"),
        ("estimator", f"{topo.estimator.kind}, γ = {topo.estimator.gamma:g}, μ = "
                      f"({topo.estimator.mu1:g}, {topo.estimator.mu2:g}, {topo.estimator.mu3:g}, "
                      f"{topo.estimator.mu4:g}), reading {topo.estimator.reading}"),
        ("follower", f"{topo.follower.controller}, K = ({topo.follower.k1:g}, {topo.follower.k2:g},"
                     f" {topo.follower.k3:g}), guard {topo.follower.guard} "
                     f"(ω_min = {topo.follower.omega_min:g} rad/s), Ω {topo.follower.omega}"
                     + _limits_text(topo)),
        ("graph", ", ".join(f"{a}→{b}" for a, b in topo.effective_edges()) or "—"),
        ("seed", f"{topo.sim.seed}"),
        ("faults", "; ".join(_fault_text(f) for f in topo.faults) or "none"),
    ]
    from swarmrt.chaos import crash_schedule

    crashes = crash_schedule(topo)
    if crashes:  # chaos faults expand into these (from the seed); the figures mark them too
        facts.append(("crashes", ", ".join(
            f"{c.robot} at t = {c.at:g} s" + (" (restarted)" if c.restart else "")
            for c in crashes)))
    return [f"- **{k}**: {v}" for k, v in facts]


def _limits_text(topo: Any) -> str:
    """``", limits 10 m/s, 10 rad/s"`` (or ``", no limits"``): the follower's command limits."""
    v, w = topo.follower.limits()
    if math.isinf(v) and math.isinf(w):
        return ", no limits"
    return (f", limits {'∞' if math.isinf(v) else format(v, 'g')} m/s, "
            f"{'∞' if math.isinf(w) else format(w, 'g')} rad/s")


def _fault_text(f: Any) -> str:
    d = f.model_dump() if hasattr(f, "model_dump") else dict(f)
    kind = d.pop("kind", "fault")
    def fmt(v: Any) -> str:
        if isinstance(v, list | tuple):
            return "[" + ",".join(fmt(x) for x in v) + "]"
        return format(v, "g") if isinstance(v, float) else str(v)

    shown = {k: v for k, v in d.items() if v not in (None, False, [], (), "", 0.0)}
    args = " ".join(f"{k}={fmt(v)}" for k, v in shown.items())
    return f"{kind} {args}".strip()


def write_page(run: RunData, figures: Sequence[tuple[str, str, Path]]) -> Path:
    """Write ``RUN_DIR/report.md`` linking ``figures`` (name, heading, path) relatively."""
    s, topo, m = run.summary, run.topology, run.metrics
    lines = [f"# swarmrt report: {topo.name}", ""]
    if topo.description:
        lines += [topo.description, ""]
    lines += [f"Scenario file: `{s.get('topology') or '—'}`  ", f"Run folder: `{run.run_dir}`", ""]
    if run.notes:
        lines += [f"> **Note:** {n}" for n in run.notes] + [""]
    lines += ["## Run", "", *_facts(run), "", "## Metrics", "", metrics_markdown(run), ""]
    ct = m["convergence_time_s"]
    lines.append(
        f"E_final = {_num(m['E_final'])}, E_max = {_num(m['E_max'])}; convergence "
        f"(E < {m['convergence_threshold']:g}) at {_num(ct, '.2f')} s"
        + ("" if ct is not None else " (never settles)")
        + f". RMSE over t = 0…{m['recorded_until_s']:g} s, t = 0 included."
    )
    if topo.paper.rmse:
        lines.append(f"Paper RMSE: {topo.paper.source or 'the paper'} (its run length is not "
                     "printed, so the ratio compares runs of possibly different lengths).")
    lines += ["", "## Figures", ""]
    for name, heading, path in figures:
        rel = path.relative_to(run.run_dir).as_posix()
        lines += [f"### {heading}", "", f"![{name}]({rel})", ""]
    page = run.run_dir / REPORT
    tmp = page.with_suffix(".md.tmp")
    tmp.write_text("\n".join(lines), encoding="utf-8")
    tmp.replace(page)
    return page


def run_report(run_dir: Path, topology: Topology | None = None) -> Path:
    """Write ``RUN_DIR/figures/*.png`` and ``RUN_DIR/report.md``; return the page's path.

    ``topology``: the scenario as run (``swarmrt sim --report`` passes it); when None it is
    loaded from ``summary.json`` (see the module docstring). Raises :class:`ReportError`.
    """
    run = load_run(run_dir, topology)
    out = run.run_dir / FIGURES_DIR
    out.mkdir(exist_ok=True)
    written: list[tuple[str, str, Path]] = []
    for name, heading, make in FIGURES:
        fig = make(run)
        path = out / f"{name}.png"
        if fig is None:
            path.unlink(missing_ok=True)  # a stale figure of an earlier report
            continue
        fig.savefig(path, dpi=DPI, pil_kwargs={"compress_level": 1})  # fast; files ~10 % larger
        written.append((name, heading, path))
    return write_page(run, written)

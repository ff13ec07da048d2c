"""Every metric of a run, defined once (DIGEST §8), computed from the recorded time series.

* Position RMSE of robot i: sqrt(mean_t |p_i − p_i*|²) with p_0* = reference and
  p_i* = reference + Δ_i (objective 19), over every recorded tick *including t = 0*.
* Heading RMSE: sqrt(mean_t wrap(θ_i − θ_r)²).
* Final position error: |p_i − p_i*| at the last recorded tick.
* Estimator error of follower i: (x̂_i − x0, ŷ_i − y0, wrap(θ̂_i − θ0), v̂_i − v0, ω̂_i − ω0) at the
  last tick, against the leader's true state at the same tick.
* E(t) = (Σ_followers |x_i − x_r − Δx_i|² + |y_i − y_r − Δy_i|² + wrap(θ_i − θ_r)²)^½ (§4.4);
  convergence time = first t after which E stays below ``[metrics] convergence_threshold``.
* Control effort and chattering per robot: RMS and total variation of v and ω.
* For experiments (:mod:`swarmrt.experiments`): the followers' shape error (:func:`shape_error`,
  the pattern's distortion wherever it is) and its margin (:func:`shape_margin`), RMSE over a
  time window (:func:`window_rmse`), and the answer of an error to an event (:func:`recovery`).

Time series of the same quantities (for figures): :func:`formation_errors`, :func:`heading_errors`,
:func:`leader_tracking_errors` (x_e0, y_e0, θ_e0 of DIGEST §3), :func:`leader_velocity_errors`,
:func:`estimator_errors`, :func:`total_error`, :func:`guard_activity`.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from swarmrt.topology import Topology


def load_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``timeseries.csv`` into columns. A partial last line (a killed run) is dropped."""
    text = Path(path).read_text(encoding="utf-8")
    lines = text.split("\n")
    header = lines[0].split(",")
    body = [ln for ln in lines[1:] if ln]
    if body and (not text.endswith("\n") or body[-1].count(",") != len(header) - 1):
        body = body[:-1]
    body = [ln for ln in body if ln.count(",") == len(header) - 1]
    if not body:
        return {h: np.zeros(0) for h in header}
    data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
    return {h: data[:, n] for n, h in enumerate(header)}


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def formation_errors(ts: dict[str, np.ndarray], topology: Topology) -> dict[str, np.ndarray]:
    """Position error |p_i − p_i*| of every robot at every tick."""
    out = {}
    for r in topology.robots:
        dx = ts[f"{r.id}.x"] - ts["ref.x"] - r.offset[0]
        dy = ts[f"{r.id}.y"] - ts["ref.y"] - r.offset[1]
        out[r.id] = np.hypot(dx, dy)
    return out


def heading_errors(ts: dict[str, np.ndarray], topology: Topology) -> dict[str, np.ndarray]:
    """Heading error wrap(θ_i − θ_r) of every robot at every tick [rad, in (−π, π]]."""
    return {r.id: wrap(ts[f"{r.id}.theta"] - ts["ref.theta"]) for r in topology.robots}


def leader_tracking_errors(ts: dict[str, np.ndarray], topology: Topology) -> dict[str, np.ndarray]:
    """The leader's tracking error in its own body frame (DIGEST §3, paper Fig. 7).

    x_e0 = cos θ0 (x_r − x0) + sin θ0 (y_r − y0), y_e0 = −sin θ0 (x_r − x0) + cos θ0 (y_r − y0)
    [m], θ_e0 = wrap(θ_r − θ0) [rad]; keys ``x_e0``, ``y_e0``, ``theta_e0``.
    """
    lead = topology.leader_id
    th0 = ts[f"{lead}.theta"]
    dx = ts["ref.x"] - ts[f"{lead}.x"]
    dy = ts["ref.y"] - ts[f"{lead}.y"]
    c, s = np.cos(th0), np.sin(th0)
    return {
        "x_e0": c * dx + s * dy,
        "y_e0": -s * dx + c * dy,
        "theta_e0": wrap(ts["ref.theta"] - th0),
    }


def leader_velocity_errors(ts: dict[str, np.ndarray], topology: Topology) -> dict[str, np.ndarray]:
    """Velocity errors of the leader (paper Fig. 9).

    ``v_e0`` = v_r − v0 [m/s], ``omega_e0`` = ω_r − ω0 [rad/s].
    """
    lead = topology.leader_id
    return {
        "v_e0": ts["ref.v"] - ts[f"{lead}.v"],
        "omega_e0": ts["ref.omega"] - ts[f"{lead}.omega"],
    }


def estimator_errors(
    ts: dict[str, np.ndarray], topology: Topology
) -> dict[str, dict[str, np.ndarray]]:
    """Estimator error of each follower that records an estimate (DIGEST §8, paper Figs. 11, 13).

    Per follower id: ``x`` = x̂_i − x0, ``y`` = ŷ_i − y0 [m], ``theta`` = wrap(θ̂_i − θ0) [rad],
    ``v`` = v̂_i − v0 [m/s], ``omega`` = ω̂_i − ω0 [rad/s], against the leader's true state at the
    same tick.
    """
    lead = topology.leader_id
    out: dict[str, dict[str, np.ndarray]] = {}
    for rid in topology.follower_ids:
        if f"{rid}.est_x" not in ts:
            continue
        e = {f: ts[f"{rid}.est_{f}"] - ts[f"{lead}.{f}"] for f in ("x", "y", "theta", "v", "omega")}
        e["theta"] = wrap(e["theta"])
        out[rid] = e
    return out


def moving_average(y: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over ``n`` samples; nan samples are left out of each window
    (a window with no finite sample gives nan)."""
    y = np.asarray(y, dtype=float)
    n = max(1, min(int(n), len(y)))
    if len(y) == 0 or n == 1:
        return y.copy()
    ok = np.isfinite(y)
    kernel = np.ones(n)
    total = np.convolve(np.where(ok, y, 0.0), kernel, mode="same")
    count = np.convolve(ok.astype(float), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1.0), np.nan)


def guard_activity(
    ts: dict[str, np.ndarray], topology: Topology, window_s: float = 1.0
) -> dict[str, np.ndarray]:
    """Fraction of ticks on which each follower's 1/Ω guard acted, over a centred window of
    ``window_s`` seconds (followers that record ``guard`` only; nan ticks are left out)."""
    n = max(1, round(window_s / topology.sim.dt))
    out = {}
    for rid in topology.follower_ids:
        g = ts.get(f"{rid}.guard")
        if g is None:
            continue
        active = np.where(np.isfinite(g), (g > 0.5).astype(float), np.nan)
        out[rid] = moving_average(active, n)
    return out


def total_error(ts: dict[str, np.ndarray], topology: Topology) -> np.ndarray:
    """E(t) of §4.4 over the followers."""
    acc = np.zeros_like(ts["t"])
    for r in topology.robots:
        if r.role != "follower":
            continue
        dx = ts[f"{r.id}.x"] - ts["ref.x"] - r.offset[0]
        dy = ts[f"{r.id}.y"] - ts["ref.y"] - r.offset[1]
        dth = wrap(ts[f"{r.id}.theta"] - ts["ref.theta"])
        acc = acc + dx * dx + dy * dy + dth * dth
    return np.sqrt(acc)


def relative_error(ts: dict[str, np.ndarray], topology: Topology) -> np.ndarray:
    """E(t) of §4.4 with the leader's *actual* pose in place of the reference:
    sqrt(Σ_i |p_i − p_0 − Δ_i|² + wrap(θ_i − θ_0)²) over the followers. It measures the
    followers' own convergence to the formation around the leader (E(t) also holds the leader's
    tracking error, so its convergence time is at least the leader's)."""
    lead = topology.leader_id
    acc = np.zeros_like(ts["t"])
    for r in topology.robots:
        if r.role != "follower":
            continue
        dx = ts[f"{r.id}.x"] - ts[f"{lead}.x"] - r.offset[0]
        dy = ts[f"{r.id}.y"] - ts[f"{lead}.y"] - r.offset[1]
        dth = wrap(ts[f"{r.id}.theta"] - ts[f"{lead}.theta"])
        acc = acc + dx * dx + dy * dy + dth * dth
    return np.sqrt(acc)


def convergence_time(t: np.ndarray, e: np.ndarray, threshold: float) -> float | None:
    """First time after which ``e`` stays below ``threshold`` (None: it never settles)."""
    if len(e) == 0:
        return None
    above = ~(e < threshold)  # nan counts as above
    if above[-1]:
        return None
    idx = np.nonzero(above)[0]
    return float(t[0]) if len(idx) == 0 else float(t[idx[-1] + 1])


def after_settling(t: np.ndarray, e: np.ndarray, threshold: float = 1.0,
                   hold_s: float = 1.0) -> dict[str, Any]:
    """How ``e`` behaves once it first settled: the first time it stayed below ``threshold`` for
    ``hold_s`` s (``settled_s``, None: never), then its largest value (``late_max``), how often it
    rose above the threshold again (``excursions``) and for how long in all (``above_s``)."""
    below = e < threshold  # nan counts as above
    n = len(e)
    if n < 2:
        return {"settled_s": None, "late_max": None, "excursions": 0, "above_s": 0.0}
    dt = float(t[1] - t[0])
    need = max(1, round(hold_s / dt))
    run = 0
    first = None
    for i in range(n):
        run = run + 1 if below[i] else 0
        if run >= need:
            first = i - need + 1
            break
    if first is None:
        return {"settled_s": None, "late_max": None, "excursions": 0, "above_s": 0.0}
    tail = below[first:]
    rises = int(np.count_nonzero(tail[:-1] & ~tail[1:]))
    return {"settled_s": float(t[first]), "late_max": float(np.nanmax(e[first:])),
            "excursions": rises, "above_s": float(np.count_nonzero(~tail) * dt)}


def shape_error(ts: dict[str, np.ndarray], topology: Topology) -> np.ndarray:
    """Distortion of the followers' formation, wherever it is [m]:
    s(t) = max over follower pairs (i, j) of |(p_i − p_j) − (Δ_i − Δ_j)|.

    Independent of the reference and of the leader: a formation that is intact but displaced
    (e.g. behind a leader that does not track its reference) has s = 0. One follower: s = 0.
    """
    fol = [r for r in topology.robots if r.role == "follower"]
    out = np.zeros_like(ts["t"])
    for n, a in enumerate(fol):
        for b in fol[n + 1 :]:
            dx = ts[f"{a.id}.x"] - ts[f"{b.id}.x"] - (a.offset[0] - b.offset[0])
            dy = ts[f"{a.id}.y"] - ts[f"{b.id}.y"] - (a.offset[1] - b.offset[1])
            out = np.maximum(out, np.hypot(dx, dy))  # nan (a run that blew up) propagates
    return out


def shape_margin(topology: Topology) -> float:
    """Half the smallest distance between two followers' desired positions [m] (Δ_i − Δ_j).

    A shape error (:func:`shape_error`) beyond it lets two followers be nearer each other's slot
    than their own: the pattern is no longer recognisable. inf with fewer than two followers.
    """
    offs = [r.offset for r in topology.robots if r.role == "follower"]
    d = [math.hypot(a[0] - b[0], a[1] - b[1]) for n, a in enumerate(offs) for b in offs[n + 1 :]]
    return 0.5 * min(d) if d else math.inf


def window_rmse(
    t: np.ndarray, e: np.ndarray, start: float, end: float | None = None
) -> float | None:
    """sqrt(mean |e|²) over the ticks with start ≤ t (< end); None when no finite sample."""
    sel = t >= start - 1e-9
    if end is not None:
        sel &= t < end - 1e-9
    x = e[sel]
    if len(x) == 0:
        return None
    return _f(np.sqrt(np.mean(x**2))) if np.isfinite(x).all() else None


def recovery(
    t: np.ndarray, y: np.ndarray, t_event: float, t_until: float, pre_s: float = 2.0
) -> dict[str, float | None]:
    """How a signal y(t) (an error) answers an event at ``t_event``, up to ``t_until`` [s].

    ``pre``: max of y over [t_event − pre_s, t_event); ``peak``: max over [t_event, t_until);
    ``level`` = pre + max(0.5·pre, 0.05); ``recovery_s``: time from t_event to the first instant
    after which y stays ≤ level until t_until (0 when y never leaves it; None when it never comes
    back); ``at``: y at the first tick at or after t_event (a pose disturbance already shows
    there); ``after``: max of y over the last second before t_until.
    """
    before = (t >= t_event - pre_s - 1e-9) & (t < t_event - 1e-9)
    win = (t >= t_event - 1e-9) & (t < t_until - 1e-9)
    if not before.any() or not win.any():
        return {"pre": None, "at": None, "peak": None, "level": None, "recovery_s": None,
                "after": None}
    pre = float(np.max(y[before]))
    level = pre + max(0.5 * pre, 0.05)
    yw, tw = y[win], t[win]
    bad = ~(yw <= level)  # nan counts as not recovered
    if not bad.any():
        rec: float | None = 0.0
    elif bad[-1]:
        rec = None
    else:
        rec = float(tw[np.nonzero(bad)[0][-1] + 1] - t_event)
    tail = win & (t >= t_until - 1.0 - 1e-9)
    return {"pre": _f(pre), "at": _f(yw[0]), "peak": _f(np.max(yw)), "level": _f(level),
            "recovery_s": rec,
            "after": _f(np.max(y[tail])) if tail.any() else None}


def robot_metrics(ts: dict[str, np.ndarray], topology: Topology) -> dict[str, dict[str, Any]]:
    errs = formation_errors(ts, topology)
    herrs = heading_errors(ts, topology)
    eerrs = estimator_errors(ts, topology)
    out: dict[str, dict[str, Any]] = {}
    for r in topology.robots:
        rid = r.id
        e = errs[rid]
        ok = np.isfinite(e)
        dth = herrs[rid]
        v, w = ts[f"{rid}.v"], ts[f"{rid}.omega"]
        m: dict[str, Any] = {
            "role": r.role,
            "rmse_position": _f(np.sqrt(np.mean(e[ok] ** 2))) if ok.any() else None,
            "final_position_error": _f(e[-1]) if len(e) else None,
            "rmse_heading": _f(np.sqrt(np.nanmean(dth**2))) if len(dth) else None,
            "v_rms": _f(np.sqrt(np.nanmean(v**2))) if len(v) else None,
            "omega_rms": _f(np.sqrt(np.nanmean(w**2))) if len(w) else None,
            "v_total_variation": _f(np.nansum(np.abs(np.diff(v)))),
            "omega_total_variation": _f(np.nansum(np.abs(np.diff(w)))),
        }
        if rid in eerrs and len(e):
            m["estimator_final_error"] = {f: _f(a[-1]) for f, a in eerrs[rid].items()}
        if f"{rid}.guard" in ts:
            g = ts[f"{rid}.guard"]
            active = int(np.nansum(g > 0.5))
            m["pd_guard"] = {
                "active_ticks": active,
                "active_fraction": _f(active / len(g)) if len(g) else None,
            }
        if f"{rid}.sat" in ts:
            sat = int(np.nansum(ts[f"{rid}.sat"] > 0.5))
            m["limits"] = {
                "active_ticks": sat,
                "active_fraction": _f(sat / len(ts[f"{rid}.sat"])) if len(ts["t"]) else None,
                "v_peak": _f(np.nanmax(np.abs(v))) if len(v) else None,
                "omega_peak": _f(np.nanmax(np.abs(w))) if len(w) else None,
            }
        out[rid] = m
    return out


def run_metrics(ts: dict[str, np.ndarray], topology: Topology) -> dict[str, Any]:
    """The metric part of ``summary.json``."""
    e = total_error(ts, topology)
    thr = topology.metrics.convergence_threshold
    return {
        "robots": robot_metrics(ts, topology),
        "E_final": _f(e[-1]) if len(e) else None,
        "E_max": _f(np.nanmax(e)) if len(e) else None,
        "convergence_threshold": thr,
        "convergence_time_s": convergence_time(ts["t"], e, thr),
        "rmse_includes_t0": True,
        "recorded_ticks": len(ts["t"]),
        "recorded_until_s": _f(ts["t"][-1]) if len(ts["t"]) else None,
    }


def speed_bound_rmse(topology: Topology, v_max: float, duration: float | None = None
                     ) -> dict[str, float | None]:
    """The smallest position RMSE any robot whose speed is at most ``v_max`` can have [m].

    Robot i starts at its pose p_i(0) and must be at p_i*(t) = reference(t) + Δ_i (the leader:
    Δ = 0). Whatever its law, even knowing p_i* exactly, |p_i(t) − p_i*(t)| ≥
    max(0, |p_i*(t) − p_i(0)| − v_max t); the RMSE of that bound, over the same ticks as a run
    (t = 0 included), is returned per robot. A law's RMSE below it needs speeds above ``v_max``.
    """
    from swarmrt.reference import ReferenceRobot, rates_from_spec

    ref = topology.reference
    robot = ReferenceRobot(ref.start, rates_from_spec(ref.model_dump()), topology.sim.dt,
                           topology.sim.integrator)
    ticks = round((duration if duration is not None else topology.sim.duration) / topology.sim.dt)
    pts = np.array([robot.state(k)[0][:2] for k in range(ticks + 1)])
    t = np.arange(ticks + 1) * topology.sim.dt
    out: dict[str, float | None] = {}
    for r in topology.robots:
        target = pts + np.array(r.offset)
        gap = np.hypot(target[:, 0] - r.pose[0], target[:, 1] - r.pose[1])
        out[r.id] = _f(np.sqrt(np.mean(np.maximum(0.0, gap - v_max * t) ** 2)))
    return out

"""Live monitoring with Rerun: one logger, fed tick by tick, from the simulator or from Zenoh.

:class:`RerunLogger` knows nothing of the transport. A host hands it one :class:`Frame` per
tick (true poses, commands with their diagnostics, published estimates) and the supervisor's
events; it logs them to a :class:`rerun.RecordingStream` with simulation time as the timeline
(``sim_time``, a duration in seconds; ``tick`` is the same index as a sequence). Hosts:

* the in-process simulator: ``swarmrt sim … --monitor MODE`` (:func:`sim_monitor`, through the
  ``on_tick`` hook of :func:`swarmrt.sim.run_sim`);
* a Zenoh subscriber: ``swarmrt monitor --run-id ID`` (:func:`run_monitor`), a session that only
  reads — started separately, from any terminal or host, or by ``swarmrt up --monitor MODE``.

Entity paths (metres, radians, world frame; 2-D views show y up, see ``world`` below)
========================================================================================
``world``                          a static ``Transform3D`` scale (1, −1, 1): Rerun's 2-D views
                                   draw y down, this flips the world so that y points up
``world/reference/path``           static: the reference path R_r over the whole run (eq. 21)
``world/reference/robot``          the reference robot at t (grey triangle)
``world/robots/<id>``              each robot at t, a triangle pointing along θ, labelled
``world/robots/<id>/trail``        its last ``trail_s`` seconds, fading with age
``world/estimates/<id>``           a follower's estimate (x̂, ŷ, θ̂) of the leader: a ghost
                                   triangle in that follower's colour
``world/targets/<id>``             a follower's formation target p_r + Δ_i (objective 19): a cross
``world/formation``                the desired formation polygon, p_r + Δ_i around the robots
``world/edges/<src>-\\><dst>``      each communication edge at t, an arrow coloured by link state
``formation_frame/...``            the same robots relative to the reference (p_i − p_r) with the
                                   fixed offsets Δ_i as targets: convergence at a glance
``plots/position_error/<id>``      |p_i − p_i*| [m]       (:func:`swarmrt.metrics.formation_errors`)
``plots/heading_error/<id>``       wrap(θ_i − θ_r) [rad]  (:func:`swarmrt.metrics.heading_errors`)
``plots/estimator_error/<c>/<id>`` c ∈ x, y [m], theta [rad], v [m/s], omega [rad/s]
                                   (:func:`swarmrt.metrics.estimator_errors`)
``plots/E``                        E(t) of §4.4           (:func:`swarmrt.metrics.total_error`)
``plots/cmd/v/<id>``, ``plots/cmd/omega/<id>``  the commands [m/s], [rad/s]
``plots/guard/<id>``               1 when the follower's 1/Ω guard acted at that tick, else 0
``plots/leader/S``                 the leader's sliding variable (when its agent reports ``S``)
``plots/monitor/dropped_frames``   frames the Zenoh monitor dropped so far (Zenoh host only)
``events``                         supervisor and fault events (crash, restart, topology_switch,
                                   fault, link_state, …) as a text log on the timeline
``legend``                         static: what the shapes and colours mean
=================================  ==============================================================

Link state (healthy / delayed / dropping / down) of an edge ``src -> dst`` at a frame: the worst of

1. the latest ``link_state`` event for that link (``{what: "link_state", detail: {link:
   "R1->R2", state: …}}``), applied from the first frame whose time is ≥ the event's ``t``;
2. what the monitor can derive from ``src``'s published estimates: *down* when ``src`` is not in
   the plant's live list or has published nothing for ``down_after_s``; *dropping* when one of
   its estimates was missing in the last ``window_s``; *delayed* when its estimate of tick k
   arrived after the plant had announced tick k + ``delay_ticks`` (Zenoh host only);
3. the receiver's own counters (``stats`` messages of robot ``dst``: ``links["src->dst"]``
   ``dropped`` / ``delayed``): *dropping* / *delayed* while the last report shows an increase;
4. the topology's network faults (``delay``, ``loss``, ``link_down``/``link_up``, ``topology``),
   through the same seeded schedule the receivers use (:class:`swarmrt.linkfault.FaultyLinks`,
   a pure function of seed, faults, link and tick): *down* while the link is down, *dropping*
   when a message published on it in the last ``window_s`` is lost, *delayed* when the message
   published at this tick is delivered later than the next tick. The edges drawn are the edge
   set in force at each tick (a ``topology`` switch shows).

Faults are applied on the receiver's side (:class:`swarmrt.node.LinkFilter`); what a monitor
sees on the bus are the published messages, so (2) only shows what happens at the publisher;
(4) needs the topology the swarm runs — with its faults (the ``swarmrt/<run>/topology`` query,
or ``--topology FILE`` plus the same ``--fault`` options). In the in-process simulator (1), (4)
and the publication part of (2) apply.

Cost and decimation. Frames are buffered and sent with ``rr.send_columns`` every ``batch`` logged
frames or ``flush_s`` seconds of wall time, whichever comes first (one ``rr.log`` call costs
~50 µs; a column of 50 rows ~0.2 ms). ``every = n`` logs ticks 0, n, 2n, … and the run's last
tick (``topology.ticks``), so a recording holds ``len(range(0, ticks + 1, n) ∪ {ticks})`` samples
per robot; trails still use every tick received. The Zenoh host never blocks the swarm: Zenoh
callbacks only decode and assemble, complete frames go through a bounded queue, and when the
logger (or the viewer behind it) is slower than the swarm the newest frames are dropped and
counted (``dropped_frames``) — the plant never waits for the monitor; the link states still
take every dropped frame (before the next frame logged). In lockstep a run's
trajectories are identical with and without a monitor.

Modes: ``save`` (an ``.rrd`` file), ``spawn`` (a native viewer started with ``rerun --bind
127.0.0.1``), ``web`` (``rerun --serve-web --bind 127.0.0.1``: the web viewer on loopback, its
URL printed), ``connect=URL`` (an existing viewer or server, ``rerun+http://HOST:PORT/proxy``).
The Python API's own servers bind 0.0.0.0, so swarmrt starts the ``rerun`` CLI instead.

Analytics. Rerun 0.41 has no environment variable for it; the viewer and the web-viewer server
read ``$XDG_CONFIG_HOME/rerun/analytics.json``. :func:`isolated_rerun_env` writes a private
config with analytics disabled and returns the environment that points Rerun at it (tests and CI
use it, so nothing is written under ``~/.config/rerun``).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import shutil
import signal
import socket
import subprocess
import threading
import time
import urllib.parse
import uuid
from bisect import insort
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarmrt import keys, messages, metrics
from swarmrt.control.kinematics import Pose
from swarmrt.messages import BadMessage
from swarmrt.reference import ReferenceRobot, rates_from_spec
from swarmrt.topology import Topology, parse_edge, validate_raw

if TYPE_CHECKING:
    from swarmrt.agent import Output
    from swarmrt.runtime.zconfig import ZenohOptions

APP_ID = "swarmrt"
TIMELINE = "sim_time"
TICK_TIMELINE = "tick"
MONITOR_RRD = "monitor.rrd"
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
EARLY_MAX = 100_000  # samples kept while the monitor waits for the topology
CONNECT_CHECK_S = 3.0  # --monitor connect=URL: how long the viewer's port is tried before failing

LinkState = Literal["healthy", "delayed", "dropping", "down"]
LINK_STATES: tuple[LinkState, ...] = ("healthy", "delayed", "dropping", "down")
_SEVERITY = {s: n for n, s in enumerate(LINK_STATES)}
LINK_COLORS: dict[str, tuple[int, int, int, int]] = {
    "healthy": (110, 200, 120, 200),
    "delayed": (240, 210, 40, 255),
    "dropping": (245, 130, 30, 255),
    "down": (225, 40, 40, 255),
}
LEADER_COLOR = (240, 160, 0, 255)
FOLLOWER_COLORS = [
    (60, 140, 230, 255),
    (40, 180, 130, 255),
    (210, 110, 180, 255),
    (150, 110, 230, 255),
    (120, 200, 230, 255),
    (220, 90, 60, 255),
    (180, 180, 60, 255),
    (100, 160, 100, 255),
]
REFERENCE_COLOR = (170, 170, 170, 255)
EST_FIELDS = ("x", "y", "theta", "v", "omega")
MAX_PATH_POINTS = 20_000  # the static reference path is sampled down to at most this many points


def edge_name(src: str, dst: str) -> str:
    return f"{src}->{dst}"


def robot_path(rid: str) -> str:
    return f"world/robots/{rid}"


def estimate_path(rid: str) -> str:
    return f"world/estimates/{rid}"


def target_path(rid: str) -> str:
    return f"world/targets/{rid}"


def edge_path(link: str) -> str:
    return "world/edges/" + rr.escape_entity_path_part(link)


# ----------------------------------------------------------------------------------------------
# frames


@dataclass(slots=True)
class Frame:
    """Everything the monitor knows about tick k.

    poses: robot id → true (x [m], y [m], θ [rad]) from the plant; cmds: id → (v [m/s], ω
    [rad/s]) the robot chose at k (absent: it did not answer); diag: id → the agent's diagnostics
    at k; estimates: id → the 5-vector it published at k; live: the plant's live robots (None:
    all); lag: id → ticks between the plant announcing k and that robot's estimate of k
    arriving (Zenoh host); dropped: frames the monitor dropped before this one.
    """

    k: int
    t: float
    poses: dict[str, Pose]
    cmds: dict[str, tuple[float, float]] = field(default_factory=dict)
    diag: dict[str, dict[str, float]] = field(default_factory=dict)
    estimates: dict[str, tuple[float, ...]] = field(default_factory=dict)
    live: frozenset[str] | None = None
    lag: dict[str, int] = field(default_factory=dict)
    dropped: int | None = None

    @classmethod
    def from_outputs(
        cls, k: int, t: float, poses: Mapping[str, Pose], outputs: Mapping[str, Output | None]
    ) -> Frame:
        """A frame from the simulator's tick (copies what it keeps: the caller may reuse maps)."""
        cmds, diag, est = {}, {}, {}
        for rid, out in outputs.items():
            if out is None:
                continue
            cmds[rid] = (float(out.cmd[0]), float(out.cmd[1]))
            diag[rid] = dict(out.diag)
            est[rid] = tuple(out.publish)
        return cls(k=k, t=t, poses=dict(poses), cmds=cmds, diag=diag, estimates=est)


# ----------------------------------------------------------------------------------------------
# link states


class LinkStates:
    """Link state of every edge, from events, from estimate arrival and from receiver counters.

    See the module docstring for the rules. Feed :meth:`event` / :meth:`stats` as they come and
    :meth:`observe` once per frame in tick order, then ask :meth:`state`.
    """

    def __init__(
        self,
        robot_ids: Iterable[str],
        dt: float,
        *,
        down_after_s: float = 1.0,
        window_s: float = 1.0,
        delay_ticks: int = 2,
        schedule: Any = None,
        links: Iterable[tuple[str, str]] = (),
    ):
        self._ids = list(robot_ids)
        # the fault schedule (a LinkFilter with link_state, e.g. swarmrt.linkfault.FaultyLinks):
        # the fate of every message, computed exactly as the receivers compute it
        self.schedule = schedule
        self._links = list(links)
        self._sched: dict[str, LinkState] = {}
        self._active: dict[str, bool] = {}
        self._sched_drops: dict[str, deque[int]] = {edge_name(*e): deque() for e in self._links}
        self.down_ticks = max(1, round(down_after_s / dt))
        self.window_ticks = max(1, round(window_s / dt))
        self.delay_ticks = delay_ticks
        self._pending: list[tuple[float, int, str, LinkState]] = []  # (t, seq, link, state)
        self._seq = 0
        self._explicit: dict[str, LinkState] = {}
        self._counters: dict[str, tuple[int, int]] = {}
        self._from_stats: dict[str, LinkState] = {}
        self._last_seen = dict.fromkeys(self._ids, -1)  # tick −1: the initial message
        self._misses: dict[str, deque[int]] = {rid: deque() for rid in self._ids}
        self._source: dict[str, LinkState] = dict.fromkeys(self._ids, "healthy")

    def event(self, t: float, link: str, state: str) -> None:
        """An explicit ``link_state`` event; applies to frames with time ≥ ``t``."""
        if state not in _SEVERITY:
            raise ValueError(f"link state {state!r} is not one of {', '.join(LINK_STATES)}")
        self._seq += 1
        insort(self._pending, (float(t), self._seq, link, state))  # type: ignore[arg-type]

    def stats(self, link: str, dropped: int, delayed: int) -> None:
        """The receiver's cumulative counters for ``link`` (from its ``stats`` message)."""
        prev = self._counters.get(link)
        self._counters[link] = (dropped, delayed)
        if prev is None:
            self._from_stats[link] = "healthy"
        elif dropped > prev[0]:
            self._from_stats[link] = "dropping"
        elif delayed > prev[1]:
            self._from_stats[link] = "delayed"
        else:
            self._from_stats[link] = "healthy"

    def observe(self, frame: Frame) -> None:
        """Update the publication-derived state of every source from one frame."""
        while self._pending and self._pending[0][0] <= frame.t + 1e-12:
            _, _, link, state = self._pending.pop(0)
            self._explicit[link] = state
        k = frame.k
        for rid in self._ids:
            misses = self._misses[rid]
            if rid in frame.estimates:
                self._last_seen[rid] = k
            else:
                misses.append(k)
            while misses and misses[0] <= k - self.window_ticks:
                misses.popleft()
            if frame.live is not None and rid not in frame.live:
                s: LinkState = "down"
            elif k - self._last_seen[rid] >= self.down_ticks:
                s = "down"
            elif misses:
                s = "dropping"
            elif frame.lag.get(rid, 0) >= self.delay_ticks:
                s = "delayed"
            else:
                s = "healthy"
            self._source[rid] = s
        if self.schedule is not None:
            self._observe_schedule(k)

    def _observe_schedule(self, k: int) -> None:
        from swarmrt.node import LINK_ABSENT, LINK_DOWN

        for src, dst in self._links:
            link = edge_name(src, dst)
            st = self.schedule.link_state(src, dst, k)
            self._active[link] = st != LINK_ABSENT
            drops = self._sched_drops[link]
            while drops and drops[0] <= k - self.window_ticks:
                drops.popleft()
            if st == LINK_DOWN:
                self._sched[link] = "down"
                continue
            deliver = self.schedule.admit(src, dst, k)
            if deliver is None and st != LINK_ABSENT:
                drops.append(k)
            if drops:
                self._sched[link] = "dropping"
            elif deliver is not None and deliver > k + 1:
                self._sched[link] = "delayed"
            else:
                self._sched[link] = "healthy"

    def active(self, src: str, dst: str) -> bool:
        """Whether the link is in the edge set in force (per the schedule; True without one)."""
        return self._active.get(edge_name(src, dst), True)

    def state(self, src: str, dst: str) -> LinkState:
        link = edge_name(src, dst)
        cands = (
            self._explicit.get(link, "healthy"),
            self._source.get(src, "healthy"),
            self._from_stats.get(link, "healthy"),
            self._sched.get(link, "healthy"),
        )
        return max(cands, key=_SEVERITY.__getitem__)


def fault_schedule(topology: Topology) -> Any:
    """The topology's network-fault schedule (:class:`swarmrt.linkfault.FaultyLinks`), or None
    when it declares no network fault. It is a pure function of (seed, faults, link, tick), so
    the monitor knows the fate of every message exactly as the receivers do, in any process."""
    from swarmrt.faults import NETWORK_KINDS

    if not any(getattr(f, "kind", None) in NETWORK_KINDS for f in topology.faults):
        return None
    from swarmrt.linkfault import FaultyLinks

    return FaultyLinks(topology)


# ----------------------------------------------------------------------------------------------
# geometry (pure numpy; world frame, metres)


def _triangle(size: float) -> np.ndarray:
    """Closed triangle pointing along +x, centred on the robot: (4, 2)."""
    length, width = size, 0.6 * size
    return np.array(
        [[0.6 * length, 0.0], [-0.4 * length, 0.5 * width], [-0.4 * length, -0.5 * width],
         [0.6 * length, 0.0]]
    )


def oriented(shape: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``shape`` (P, 2) placed at each pose (n, 3): (n, P, 2)."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    x = poses[:, 0:1] + c * shape[None, :, 0] - s * shape[None, :, 1]
    y = poses[:, 1:2] + s * shape[None, :, 0] + c * shape[None, :, 1]
    return np.stack([x, y], axis=-1)


def _cross(centres: np.ndarray, half: float) -> np.ndarray:
    """A '+' at each centre (n, 2): (n, 2 strips, 2 points, 2)."""
    dx = np.array([[-half, 0.0], [half, 0.0]])
    dy = np.array([[0.0, -half], [0.0, half]])
    return np.stack([centres[:, None, :] + dx, centres[:, None, :] + dy], axis=1)


def polygon_order(offsets: np.ndarray) -> np.ndarray:
    """Indices of the offsets in angular order around their centroid (a simple polygon)."""
    c = offsets.mean(axis=0)
    ang = np.arctan2(offsets[:, 1] - c[1], offsets[:, 0] - c[0])
    return np.argsort(ang, kind="stable")


def default_robot_size(topology: Topology) -> float:
    """Triangle length [m]: half the smallest distance between formation offsets, in [0.3, 3]."""
    off = np.array([r.offset for r in topology.robots], dtype=float)
    d = np.hypot(*(off[:, None, :] - off[None, :, :]).transpose(2, 0, 1))
    d = d[d > 1e-9]
    return float(np.clip(0.5 * d.min(), 0.3, 3.0)) if d.size else 1.0


def trail_indices(points: int, step: int, pieces: int) -> tuple[np.ndarray, np.ndarray]:
    """How a trail is sampled: ``back`` (points+1,) = ticks back from now of each trail point
    (newest first) and ``index`` (pieces, q+1) = which points make each fading piece (adjacent
    pieces share a point, so the trail is continuous)."""
    q = points // pieces
    back = np.arange(points + 1) * step
    index = np.arange(pieces)[:, None] * q + np.arange(q + 1)[None, :]
    return back, index


def _ffill(h: np.ndarray) -> np.ndarray:
    """Carry the last finite position forward over missing ones, along axis 0 of (T, N, 2)."""
    ok = np.isfinite(h).all(axis=2)  # (T, N)
    if ok.all():
        return h
    t = np.where(ok, np.arange(len(h))[:, None], 0)
    t = np.maximum.accumulate(t, axis=0)
    return h[t, np.arange(h.shape[1])[None, :]]


# ----------------------------------------------------------------------------------------------
# the logger


def make_blueprint(
    topology: Topology, world_bounds: tuple[float, float, float, float] | None = None
) -> rrb.Blueprint:
    """The layout shown on open: world view, formation frame, plots in tabs, the event log.

    world_bounds: (x_min, x_max, y_min, y_max) [m] to zoom the world view (default: fit all).
    """
    est_tabs = [
        rrb.TimeSeriesView(origin=f"plots/estimator_error/{c}", name=f"est. error {c}")
        for c in EST_FIELDS
    ]
    plots = rrb.Tabs(
        rrb.TimeSeriesView(origin="plots/position_error", name="position error [m]"),
        rrb.TimeSeriesView(origin="plots/heading_error", name="heading error [rad]"),
        rrb.TimeSeriesView(origin="plots/E", name="E(t)"),
        *est_tabs,
        rrb.TimeSeriesView(origin="plots/cmd/v", name="v [m/s]"),
        rrb.TimeSeriesView(origin="plots/cmd/omega", name="ω [rad/s]"),
        rrb.TimeSeriesView(origin="plots/guard", name="1/Ω guard"),
        rrb.TimeSeriesView(origin="plots/leader", name="leader S"),
        rrb.TimeSeriesView(origin="plots/monitor", name="monitor"),
        active_tab=0,
    )
    bounds = None
    if world_bounds is not None:
        x0, x1, y0, y1 = world_bounds
        bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])  # y is flipped
    world = rrb.Spatial2DView(
        origin="/", contents=["world/**"], name=f"world — {topology.name}", visual_bounds=bounds
    )
    rel = rrb.Spatial2DView(
        origin="/", contents=["formation_frame/**"], name="formation frame (p − p_r)"
    )
    right = rrb.Vertical(
        rel,
        rrb.Tabs(rrb.TextLogView(origin="events", name="events"),
                 rrb.TextDocumentView(origin="legend", name="legend")),
        row_shares=[3, 2],
    )
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(world, right, column_shares=[3, 2]),
            plots,
            row_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        collapse_panels=False,
    )


def _legend(topology: Topology) -> str:
    rows = "\n".join(
        f"| `{r.id}` | {r.role} | ({r.offset[0]:g}, {r.offset[1]:g}) |" for r in topology.robots
    )
    return f"""# swarmrt monitor — {topology.name}

World frame, metres, y up. Time: `sim_time` (simulation seconds).

* **thick triangle** — a robot at its true pose, pointing along θ; the fading line is its trail
* **outline triangle** in a follower's colour — that follower's *estimate of the leader*
* **cross** — a follower's formation target p_r + Δ_i; **grey polygon** — the desired formation
* **grey triangle / line** — the reference robot R_r and its path
* **arrows** — communication edges `src → dst` (dst receives from src), coloured by link state:
  green healthy, yellow delayed, orange dropping, red down

| robot | role | offset Δ [m] |
|---|---|---|
{rows}
"""


class RerunLogger:
    """Log a swarm's ticks to a Rerun recording (transport-independent).

    topology: the scenario; recording: where to log. every: log every n-th tick (and the last);
    batch / flush_s: send buffered frames every ``batch`` logged frames or ``flush_s`` seconds;
    robot_size: triangle length [m] (default :func:`default_robot_size`); trail_s: trail length
    [s] of simulation time. Call :meth:`log_frame` per tick in increasing k, :meth:`log_event`
    when something happens, :meth:`close` at the end.
    """

    def __init__(
        self,
        topology: Topology,
        recording: rr.RecordingStream,
        *,
        every: int = 1,
        batch: int = 50,
        flush_s: float = 0.25,
        robot_size: float | None = None,
        trail_s: float = 4.0,
        trail_points: int = 40,
        trail_pieces: int = 8,
        link_states: LinkStates | None = None,
    ):
        if every < 1:
            raise ValueError("every must be ≥ 1")
        self.topology = topology
        self.rec = recording
        self.every = every
        self.batch = max(1, batch)
        self.flush_s = flush_s
        self.ids = topology.robot_ids
        self.followers = topology.follower_ids
        self.leader = topology.leader_id
        self.dt = topology.sim.dt
        self.ticks = topology.ticks
        self.size = robot_size if robot_size is not None else default_robot_size(topology)
        schedule = fault_schedule(topology)
        self.edges: list[tuple[str, str]] = list(topology.effective_edges())
        # every link that can carry messages during the run (a topology switch brings in more)
        self._known_edges: list[tuple[str, str]] = list(
            dict.fromkeys([*self.edges, *(schedule.edges if schedule is not None else ())]))
        self.links = link_states or LinkStates(self.ids, self.dt, schedule=schedule,
                                               links=self._known_edges)
        self._shape = _triangle(self.size)
        step = max(1, round(trail_s / self.dt / trail_points))
        trail_points -= trail_points % trail_pieces
        self._back, self._pieces = trail_indices(trail_points, step, trail_pieces)
        self._trail_pieces = trail_pieces
        # positions of every frame received (not only logged ones), trimmed at each flush to
        # what the next trails can reach back to
        self._hist: list[list[tuple[float, float]]] = []
        self._hist_start = 0
        self._received = 0
        ref = topology.reference
        self._ref = ReferenceRobot(
            ref.start, rates_from_spec(ref.model_dump()), self.dt, topology.sim.integrator
        )
        self._offsets = np.array([topology.robot(r).offset for r in self.ids], dtype=float)
        self._poly = polygon_order(self._offsets)
        self._colors = self._robot_colors()
        self._buf: list[dict[str, Any]] = []
        self._last_send = time.monotonic()
        self._last_k = -1
        self.samples = 0  # frames logged
        self.frames_seen = 0
        self._closed = False
        self.log_static()

    # -- static ----------------------------------------------------------------------------

    def _robot_colors(self) -> dict[str, tuple[int, int, int, int]]:
        out, n = {}, 0
        for rid in self.ids:
            if rid == self.leader:
                out[rid] = LEADER_COLOR
            else:
                out[rid] = FOLLOWER_COLORS[n % len(FOLLOWER_COLORS)]
                n += 1
        return out

    def _reference_path(self) -> np.ndarray:
        ref = self.topology.reference
        robot = ReferenceRobot(
            ref.start, rates_from_spec(ref.model_dump()), self.dt, self.topology.sim.integrator
        )
        ticks = min(self.ticks, 50 * MAX_PATH_POINTS)
        stride = max(1, math.ceil((ticks + 1) / MAX_PATH_POINTS))
        pts = []
        for k in range(ticks + 1):
            (x, y, _), _, _ = robot.state(k)
            if k % stride == 0 or k == ticks:
                pts.append((x, y))
        return np.array(pts)

    def log_static(self) -> None:
        """Everything that never changes, with ``static=True``."""
        log = self.rec.log
        # negative radii are UI points: lines stay visible at any zoom
        log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        log("formation_frame", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
        log("world/reference/path",
            rr.LineStrips2D([self._reference_path()], colors=[(120, 120, 120, 160)], radii=-1.0),
            static=True)
        log("world/reference/robot",
            rr.LineStrips2D.from_fields(colors=[REFERENCE_COLOR], radii=-1.0, labels=["R_r"],
                                        show_labels=False, draw_order=[5.0]),
            static=True)
        log("world/formation",
            rr.LineStrips2D.from_fields(colors=[(200, 200, 200, 110)], radii=-1.0,
                                        draw_order=[4.0]),
            static=True)
        alphas = np.linspace(200, 25, self._trail_pieces).astype(int)
        for rid in self.ids:
            c = self._colors[rid]
            log(robot_path(rid),
                rr.LineStrips2D.from_fields(colors=[c], radii=-2.5, labels=[rid],
                                            show_labels=True, draw_order=[30.0]),
                static=True)
            log(f"{robot_path(rid)}/trail",
                rr.LineStrips2D.from_fields(colors=[(*c[:3], int(a)) for a in alphas],
                                            radii=-1.5, draw_order=[10.0]),
                static=True)
            log(f"formation_frame/robots/{rid}",
                rr.Points2D.from_fields(colors=[c], radii=-5.0, labels=[rid], show_labels=True),
                static=True)
        for rid in self.followers:
            c = self._colors[rid]
            log(estimate_path(rid),
                rr.LineStrips2D.from_fields(colors=[(*c[:3], 150)], radii=-1.0,
                                            labels=[f"{self.leader} as seen by {rid}"],
                                            show_labels=False, draw_order=[20.0]),
                static=True)
            log(target_path(rid),
                rr.LineStrips2D.from_fields(colors=[c], radii=-1.0, draw_order=[15.0]),
                static=True)
        log("formation_frame/targets",
            rr.LineStrips2D(_cross(self._offsets, 0.35 * self.size).reshape(-1, 2, 2),
                            colors=[self._colors[r] for r in self.ids for _ in (0, 1)],
                            radii=-1.0),
            static=True)
        for src, dst in self._known_edges:
            self._log_edge_static(src, dst)
        # series styles: every plot entity gets a name and its robot's colour
        for rid in self.ids:
            c = self._colors[rid]
            for group in ("position_error", "heading_error", "cmd/v", "cmd/omega"):
                log(f"plots/{group}/{rid}", rr.SeriesLines(colors=[c], names=[rid]), static=True)
        for rid in self.followers:
            c = self._colors[rid]
            for comp in EST_FIELDS:
                log(f"plots/estimator_error/{comp}/{rid}",
                    rr.SeriesLines(colors=[c], names=[rid]), static=True)
            log(f"plots/guard/{rid}", rr.SeriesLines(colors=[c], names=[rid]), static=True)
        log("plots/E", rr.SeriesLines(colors=[(230, 230, 230)], names=["E(t)"]), static=True)
        log("plots/leader/S", rr.SeriesLines(colors=[LEADER_COLOR], names=["S"]), static=True)
        log("plots/monitor/dropped_frames",
            rr.SeriesLines(colors=[(225, 40, 40)], names=["dropped frames"]), static=True)
        log("legend", rr.TextDocument(_legend(self.topology), media_type="text/markdown"),
            static=True)

    def _log_edge_static(self, src: str, dst: str) -> None:
        self.rec.log(edge_path(edge_name(src, dst)),
                     rr.Arrows2D.from_fields(radii=-1.5, draw_order=[8.0]), static=True)

    # -- per tick --------------------------------------------------------------------------

    def log_frame(self, frame: Frame) -> None:
        """Take tick ``frame.k`` (ticks must come in increasing order; older ones are ignored)."""
        if frame.k <= self._last_k:
            return
        self._last_k = frame.k
        self.frames_seen += 1
        nan2 = (math.nan, math.nan)
        self._hist.append([frame.poses[r][:2] if r in frame.poses else nan2 for r in self.ids])
        self._received += 1
        self.links.observe(frame)
        if frame.k % self.every != 0 and frame.k != self.ticks:
            return
        (rx, ry, rth), rv, rw = self._ref.state(frame.k)
        nan3 = (math.nan, math.nan, math.nan)
        row: dict[str, Any] = {
            "k": frame.k,
            "t": frame.t,
            "ref": (rx, ry, rth, rv, rw),
            "pose": [frame.poses.get(r, nan3) for r in self.ids],
            "cmd": [frame.cmds.get(r, (math.nan, math.nan)) for r in self.ids],
            "est": [self._estimate_of(frame, r) for r in self.followers],
            "guard": [frame.diag.get(r, {}).get("guard", math.nan) for r in self.followers],
            "S": frame.diag.get(self.leader, {}).get("S", math.nan),
            "h": self._received - 1,
            "edges": self._edge_states(),
            "dropped": frame.dropped,
        }
        self._buf.append(row)
        self.samples += 1
        if len(self._buf) >= self.batch or time.monotonic() - self._last_send >= self.flush_s:
            self.flush()

    def observe(self, frame: Frame) -> None:
        """A frame that is not logged (the host dropped it: the viewer is behind): the link
        states still take it, so a loss is seen even when the frames that show it are dropped."""
        if frame.k <= self._last_k:
            return
        self._last_k = frame.k
        self.links.observe(frame)

    def _edge_states(self) -> dict[tuple[str, str], LinkState]:
        """State of every link in force now: the schedule's edge set when there is one, else
        the topology's (or the last ``topology_switch`` event's)."""
        if self.links.schedule is not None:
            edges = [e for e in self._known_edges if self.links.active(*e)]
        else:
            edges = self.edges
        return {(s, d): self.links.state(s, d) for s, d in edges}

    def _estimate_of(self, frame: Frame, rid: str) -> tuple[float, ...]:
        d = frame.diag.get(rid)
        if d is not None and "est_x" in d:
            return tuple(d.get(f"est_{f}", math.nan) for f in EST_FIELDS)
        z = frame.estimates.get(rid)  # an agent without est_* diagnostics: what it published
        return tuple(z) if z is not None else (math.nan,) * 5

    def log_event(self, t: float, what: str, robot: str | None = None,
                  detail: Mapping[str, Any] | None = None) -> None:
        """A supervisor or fault event at simulation time ``t`` [s], shown in ``events``."""
        detail = dict(detail or {})
        if what == "link_state" and "link" in detail and "state" in detail:
            with contextlib.suppress(ValueError):
                self.links.event(t, str(detail["link"]), str(detail["state"]))
        if what == "topology_switch" and isinstance(detail.get("edges"), list):
            self._switch_edges(detail["edges"])
        level = {"crash": "ERROR", "fault": "WARN", "link_state": "WARN"}.get(what, "INFO")
        text = what + (f" {robot}" if robot else "")
        if detail:
            text += " " + json.dumps(detail, sort_keys=True, default=str)
        self.rec.send_columns(
            "events", indexes=self._index([t], [max(0, round(t / self.dt))]),
            columns=rr.TextLog.columns(text=[text], level=[level]),
        )

    def _switch_edges(self, edges: list[Any]) -> None:
        new: list[tuple[str, str]] = []
        for e in edges:
            with contextlib.suppress(ValueError, TypeError):
                s, d = parse_edge(str(e))
                if s in self.ids and d in self.ids:
                    new.append((s, d))
        for e in new:
            if e not in self._known_edges:
                self._known_edges.append(e)
                self._log_edge_static(*e)
        self.edges = new

    def log_stats(self, rid: str, counters: Mapping[str, Any]) -> None:
        """A robot's ``stats`` counters: its incoming links' dropped/delayed counts."""
        links = counters.get("links")
        if not isinstance(links, dict):
            return
        for link, c in links.items():
            if isinstance(c, dict):
                with contextlib.suppress(TypeError, ValueError):
                    self.links.stats(str(link), int(c.get("dropped", 0)), int(c.get("delayed", 0)))

    # -- sending ---------------------------------------------------------------------------

    def _index(self, t: Iterable[float], k: Iterable[int]) -> list[rr.TimeColumn]:
        ns = np.round(np.asarray(list(t), dtype=float) * 1e9).astype(np.int64)  # nearest ns
        return [
            rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]")),
            rr.TimeColumn(TICK_TIMELINE, sequence=np.asarray(list(k), dtype=np.int64)),
        ]

    def _strips(self, path: str, idx, strips: np.ndarray, valid: np.ndarray) -> None:
        """Send ``strips`` (n, S, L, 2): row i holds S strips, or none where ``valid`` is False."""
        s = strips.shape[1]
        flat = strips[valid].reshape(-1, strips.shape[2], 2)
        lengths = np.where(valid, s, 0)
        cols = rr.LineStrips2D.columns(strips=flat).partition(lengths)
        self.rec.send_columns(path, indexes=idx, columns=cols)

    def _scalars(self, path: str, idx, values: np.ndarray) -> None:
        self.rec.send_columns(path, indexes=idx,
                              columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))

    def flush_if_due(self) -> None:
        """Send buffered frames if the oldest waited ``flush_s`` (call when idle)."""
        if self._buf and time.monotonic() - self._last_send >= self.flush_s:
            self.flush()

    def flush(self) -> None:
        """Send every buffered frame as columns."""
        rows, self._buf = self._buf, []
        self._last_send = time.monotonic()
        if not rows:
            return
        n = len(rows)
        idx = self._index([r["t"] for r in rows], [r["k"] for r in rows])
        ref = np.array([r["ref"] for r in rows])  # (n, 5)
        pose = np.array([r["pose"] for r in rows])  # (n, N, 3)
        cmd = np.array([r["cmd"] for r in rows])  # (n, N, 2)
        ok = np.isfinite(pose).all(axis=2)  # (n, N)
        trails = self._trail_strips(rows)  # (n, N, M, q+1, 2)
        # world: reference robot, formation polygon, robots, trails
        self._strips("world/reference/robot", idx,
                     oriented(self._shape, ref[:, :3])[:, None], np.ones(n, bool))
        targets = ref[:, None, :2] + self._offsets[None, :, :]  # (n, N, 2)
        ring = np.concatenate([self._poly, self._poly[:1]])
        self._strips("world/formation", idx, targets[:, ring][:, None], np.ones(n, bool))
        for j, rid in enumerate(self.ids):
            valid = ok[:, j]
            p = np.where(valid[:, None], pose[:, j], 0.0)
            self._strips(robot_path(rid), idx, oriented(self._shape, p)[:, None], valid)
            self._strips(f"{robot_path(rid)}/trail", idx, trails[:, j], valid)
            rel = np.where(valid[:, None], p[:, :2] - ref[:, :2], 0.0)
            self.rec.send_columns(
                f"formation_frame/robots/{rid}", indexes=idx,
                columns=rr.Points2D.columns(positions=rel[valid]).partition(valid.astype(int)))
        if self.followers:
            est = np.array([r["est"] for r in rows])  # (n, F, 5)
            for j, rid in enumerate(self.followers):
                e = est[:, j]
                valid = np.isfinite(e[:, :3]).all(axis=1)
                g = oriented(self._shape, np.where(valid[:, None], e[:, :3], 0.0))
                self._strips(estimate_path(rid), idx, g[:, None], valid)
                jj = self.ids.index(rid)
                self._strips(target_path(rid), idx, _cross(targets[:, jj], 0.35 * self.size),
                             np.ones(n, bool))
        self._send_edges(rows, idx, pose, ok)
        # time series, through the metric definitions of swarmrt.metrics
        ts = self._timeseries(rows, ref, pose, cmd)
        for rid, e in metrics.formation_errors(ts, self.topology).items():
            self._scalars(f"plots/position_error/{rid}", idx, e)
        for rid, e in metrics.heading_errors(ts, self.topology).items():
            self._scalars(f"plots/heading_error/{rid}", idx, e)
        for rid, comps in metrics.estimator_errors(ts, self.topology).items():
            for comp, e in comps.items():
                self._scalars(f"plots/estimator_error/{comp}/{rid}", idx, e)
        self._scalars("plots/E", idx, metrics.total_error(ts, self.topology))
        for j, rid in enumerate(self.ids):
            self._scalars(f"plots/cmd/v/{rid}", idx, cmd[:, j, 0])
            self._scalars(f"plots/cmd/omega/{rid}", idx, cmd[:, j, 1])
        if self.followers:
            guard = np.array([r["guard"] for r in rows])
            for j, rid in enumerate(self.followers):
                if np.isfinite(guard[:, j]).any():
                    self._scalars(f"plots/guard/{rid}", idx, (guard[:, j] > 0.5).astype(float))
        s = np.array([r["S"] for r in rows], dtype=float)
        if np.isfinite(s).any():
            self._scalars("plots/leader/S", idx, s)
        dropped = [r["dropped"] for r in rows]
        if any(d is not None for d in dropped):
            self._scalars("plots/monitor/dropped_frames", idx,
                          np.array([math.nan if d is None else d for d in dropped], dtype=float))

    def _timeseries(self, rows, ref, pose, cmd) -> dict[str, np.ndarray]:
        """The batch as columns named like ``timeseries.csv`` (for :mod:`swarmrt.metrics`)."""
        ts: dict[str, np.ndarray] = {"t": np.array([r["t"] for r in rows], dtype=float)}
        for n, f in enumerate(("x", "y", "theta", "v", "omega")):
            ts[f"ref.{f}"] = ref[:, n]
        for j, rid in enumerate(self.ids):
            ts[f"{rid}.x"], ts[f"{rid}.y"], ts[f"{rid}.theta"] = pose[:, j].T
            ts[f"{rid}.v"], ts[f"{rid}.omega"] = cmd[:, j].T
        if self.followers:
            est = np.array([r["est"] for r in rows])
            for j, rid in enumerate(self.followers):
                for n, f in enumerate(EST_FIELDS):
                    ts[f"{rid}.est_{f}"] = est[:, j, n]
        return ts

    def _trail_strips(self, rows) -> np.ndarray:
        """Fading trail pieces of every robot at every row: (n, N, M, q+1, 2)."""
        hist = _ffill(np.array(self._hist, dtype=float).reshape(len(self._hist), len(self.ids), 2))
        h = np.array([r["h"] for r in rows]) - self._hist_start  # rows' places in hist
        at = np.maximum(h[:, None] - self._back[None, :], 0)  # (n, P+1)
        pts = hist[at]  # (n, P+1, N, 2)
        pieces = pts[:, self._pieces]  # (n, M, q+1, N, 2)
        keep = int(self._back[-1]) + 1
        if len(self._hist) > keep:
            del self._hist[:-keep]
        self._hist_start = self._received - len(self._hist)
        return pieces.transpose(0, 3, 1, 2, 4)

    def _send_edges(self, rows, idx, pose, ok) -> None:
        shrink = 0.6 * self.size
        col = {rid: j for j, rid in enumerate(self.ids)}
        for src, dst in self._known_edges:
            a, b = col[src], col[dst]
            states = [r["edges"].get((src, dst)) for r in rows]
            valid = np.array([st is not None for st in states]) & ok[:, a] & ok[:, b]
            p, q = pose[valid, a, :2], pose[valid, b, :2]
            v = q - p
            dist = np.hypot(v[:, 0], v[:, 1])[:, None]
            u = np.divide(v, dist, out=np.zeros_like(v), where=dist > 1e-9)
            cut = np.minimum(shrink, 0.3 * dist)
            kept = [st for st, ok_ in zip(states, valid, strict=True) if ok_]
            colors = np.array([LINK_COLORS[st] for st in kept], dtype=np.uint8).reshape(-1, 4)
            cols = rr.Arrows2D.columns(
                origins=p + u * cut, vectors=v - 2 * u * cut, colors=colors,
                labels=["" if st == "healthy" else st for st in kept],
            ).partition(valid.astype(int))
            self.rec.send_columns(edge_path(edge_name(src, dst)), indexes=idx, columns=cols)

    def close(self) -> None:
        """Send what is buffered (the recording's sinks stay open: :meth:`Sink.close`)."""
        if self._closed:
            return
        self._closed = True
        self.flush()


# ----------------------------------------------------------------------------------------------
# sinks: save / spawn / web / connect


@dataclass(frozen=True)
class MonitorMode:
    """Where the recording goes: ``save``, ``spawn``, ``web`` or ``connect`` (with ``url``)."""

    kind: Literal["save", "spawn", "web", "connect"]
    url: str | None = None

    @classmethod
    def parse(cls, text: str) -> MonitorMode:
        text = text.strip()
        if text in ("save", "spawn", "web"):
            return cls(text)  # type: ignore[arg-type]
        if text.startswith("connect="):
            url = text.partition("=")[2].strip()
            if not url.startswith(("rerun://", "rerun+http://", "rerun+https://")):
                raise ValueError(
                    f"monitor mode {text!r}: the URL must look like rerun+http://HOST:PORT/proxy"
                )
            return cls("connect", url)
        raise ValueError(f"monitor mode {text!r}: use save, spawn, web or connect=URL")


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def rerun_executable() -> str:
    """The ``rerun`` binary of the installed rerun-sdk wheel (``rerun_cli/rerun``), else the
    ``rerun`` on PATH. Not the ``bin/rerun`` console script: that is a Python wrapper that runs
    the binary as its child, so stopping the wrapper would leave the viewer running."""
    import importlib.util

    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        binary = Path(spec.origin).parent / "rerun"
        if binary.is_file() and os.access(binary, os.X_OK):
            return str(binary)
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI (from rerun-sdk) is not on PATH")
    return found


def isolated_rerun_env(config_dir: Path, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """An environment in which Rerun's viewer and servers read a private config with analytics
    disabled (``config_dir/config/rerun/analytics.json``) and keep their data under
    ``config_dir``: nothing is written to ``~/.config/rerun`` and nothing is sent."""
    config_dir = Path(config_dir)
    cfg, data, cache = config_dir / "config", config_dir / "data", config_dir / "cache"
    (cfg / "rerun").mkdir(parents=True, exist_ok=True)
    (data / "rerun" / "analytics").mkdir(parents=True, exist_ok=True)
    cache.mkdir(parents=True, exist_ok=True)
    (cfg / "rerun" / "analytics.json").write_text(json.dumps({
        "analytics_enabled": False,
        "analytics_id": uuid.uuid4().hex,
        "metadata": {},
        "config_file_path": str(cfg / "rerun" / "analytics.json"),
        "data_dir_path": str(data / "rerun" / "analytics"),
    }))
    env = dict(os.environ if base is None else base)
    env.update(XDG_CONFIG_HOME=str(cfg), XDG_DATA_HOME=str(data), XDG_CACHE_HOME=str(cache))
    return env


def wait_for_port(
    host: str, port: int, timeout_s: float, proc: subprocess.Popen | None = None
) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise RuntimeError(f"the rerun viewer exited with code {proc.returncode}")
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise TimeoutError(f"nothing listens on {host}:{port} after {timeout_s:g} s")


@dataclass
class Viewer:
    """A ``rerun`` CLI process swarmrt started (``spawn``/``web``/a headless viewer for tests)."""

    proc: subprocess.Popen
    grpc_url: str
    web_url: str | None = None

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the viewer's process group (SIGTERM, then SIGKILL after ``timeout_s``)."""
        if self.proc.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout_s)


def start_viewer(
    kind: Literal["spawn", "web", "headless"],
    *,
    bind: str = "127.0.0.1",
    env: Mapping[str, str] | None = None,
    log_path: Path | None = None,
    timeout_s: float = 20.0,
    extra_args: Iterable[str] = (),
) -> Viewer:
    """Start the ``rerun`` CLI bound to ``bind`` on free ports and wait until it listens.

    ``spawn``: the native viewer; ``web``: a gRPC proxy plus the web viewer over HTTP (no browser
    is opened); ``headless``: the native viewer without a window (screenshots; needs a Vulkan or
    GL adapter such as Mesa's lavapipe). The viewer runs in its own session (process group)
    and outlives this process unless stopped with :meth:`Viewer.stop` (``spawn`` and ``web``
    leave it running for the user to look at the run).
    """
    port = free_port(bind)
    args = [rerun_executable(), "--bind", bind, "--port", str(port), *extra_args]
    web_url = None
    if kind == "web":
        web_port = free_port(bind)
        args += ["--serve-web", "--web-viewer-port", str(web_port)]
        grpc = f"rerun+http://{bind}:{port}/proxy"
        web_url = f"http://{bind}:{web_port}/?url={urllib.parse.quote(grpc, safe='')}"
    elif kind == "headless":
        args += ["--headless", "--hide-welcome-screen"]
    else:
        args += ["--hide-welcome-screen"]
    if kind == "spawn" and not (os.environ if env is None else env).get("DISPLAY") and not (
        os.environ if env is None else env
    ).get("WAYLAND_DISPLAY"):
        raise RuntimeError("the native viewer needs a display (neither DISPLAY nor "
                           "WAYLAND_DISPLAY is set): use --monitor web, save or connect=URL")
    out = open(log_path, "ab") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    try:
        proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=out, stderr=out,
            env=dict(env) if env is not None else None, start_new_session=True,
        )
    finally:
        if out is not subprocess.DEVNULL:
            out.close()
    try:
        wait_for_port(bind, port, timeout_s, proc)
        if kind != "web":  # a viewer opens its gRPC port before its window, which may fail
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and proc.poll() is None:
                time.sleep(0.05)
            if proc.poll() is not None:
                raise RuntimeError(f"the rerun viewer exited with code {proc.returncode}"
                                   + (f"; see {log_path}" if log_path is not None else ""))
    except BaseException:
        Viewer(proc, "").stop()
        raise
    return Viewer(proc, f"rerun+http://{bind}:{port}/proxy", web_url)


@dataclass
class Sink:
    """An open recording and what to do when it is finished."""

    recording: rr.RecordingStream
    mode: MonitorMode
    path: Path | None = None
    viewer: Viewer | None = None
    message: str = ""
    dead: bool = False

    def alive(self, k: int) -> bool:
        """False once the viewer is gone (checked every 100 ticks: the process swarmrt started
        has exited, or nothing accepts connections at ``connect=URL`` any more). Logging to a
        viewer that is gone costs milliseconds per call, so the host stops logging."""
        if self.dead or self.mode.kind == "save" or k % 100 != 0:
            return not self.dead
        if self.viewer is not None:
            gone = self.viewer.proc.poll() is not None
        else:
            u = urllib.parse.urlsplit((self.mode.url or "").replace("rerun+", "", 1))
            try:
                with socket.create_connection((u.hostname or "127.0.0.1", u.port or 9876), 1.0):
                    gone = False
            except OSError:
                gone = True
        if gone:
            self.dead = True
            self.message = "monitor: the viewer went away; logging stopped"
        return not self.dead

    def close(self, timeout_s: float = 10.0) -> None:
        """Flush (at most ``timeout_s``: a viewer that went away must not hang the run) and
        disconnect, which writes the ``.rrd`` footer and closes gRPC connections."""
        try:
            self.recording.flush(timeout_sec=timeout_s)
        except Exception as exc:  # rerun raises a plain RuntimeError-like error on timeout
            if not self.dead:
                self.dead = True
                self.message = f"monitor: could not flush the recording ({exc})"
        self.recording.disconnect()


def open_sink(
    topology: Topology,
    mode: MonitorMode,
    *,
    recording_id: str,
    out: Path | None = None,
    env: Mapping[str, str] | None = None,
    bind: str = "127.0.0.1",
    blueprint: rrb.Blueprint | None = None,
) -> Sink:
    """A recording (application ``swarmrt``, id ``recording_id``) sent where ``mode`` says.

    Processes that share both ids merge into one recording in the viewer. ``blueprint``: the
    default layout (:func:`make_blueprint` when None).
    """
    rec = rr.RecordingStream(APP_ID, recording_id=recording_id, make_default=False,
                             make_thread_default=False)
    bp = blueprint if blueprint is not None else make_blueprint(topology)
    if mode.kind == "save":
        if out is None:
            raise ValueError("save mode needs an output path")
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        rec.save(out, default_blueprint=bp)
        return Sink(rec, mode, path=out, message=f"recording: {out}")
    if mode.kind == "connect":
        assert mode.url is not None
        # Rerun connects lazily and drops what it cannot send: a viewer that is not there would
        # go unnoticed for the whole run — check that something listens first
        where = urllib.parse.urlsplit(mode.url.replace("rerun+", "", 1).replace("rerun:", "http:"))
        host, port = where.hostname or "127.0.0.1", where.port or 9876
        try:
            wait_for_port(host, port, CONNECT_CHECK_S)
        except TimeoutError:
            raise TimeoutError(f"no Rerun viewer at {mode.url} (nothing listens on {host}:{port}"
                               f" after {CONNECT_CHECK_S:g} s) — fix: start the viewer first "
                               "(rerun), or use --monitor save") from None
        rec.connect_grpc(mode.url, default_blueprint=bp)
        return Sink(rec, mode, message=f"logging to {mode.url}")
    viewer = start_viewer(mode.kind, bind=bind, env=env)
    rec.connect_grpc(viewer.grpc_url, default_blueprint=bp)
    if mode.kind == "web":
        msg = f"web viewer: {viewer.web_url}  (pid {viewer.proc.pid}; kill it when done)"
    else:
        msg = f"native viewer pid {viewer.proc.pid} on {viewer.grpc_url}"
    return Sink(rec, mode, viewer=viewer, message=msg)


# ----------------------------------------------------------------------------------------------
# in-process host


OnTick = Callable[[int, float, Mapping[str, Pose], Mapping[str, "Output"]], None]


@contextlib.contextmanager
def sim_monitor(
    topology: Topology,
    mode: MonitorMode,
    run_dir: Path,
    *,
    every: int = 1,
    recording_id: str | None = None,
    env: Mapping[str, str] | None = None,
    report: Callable[[str], None] | None = None,
    blueprint: rrb.Blueprint | None = None,
    batch: int = 250,
    flush_s: float = 2.0,
) -> Iterator[OnTick]:
    """Monitor an in-process run: yields the ``on_tick`` callback for :func:`run_sim`.

    ``save`` writes ``run_dir/monitor.rrd``. The logger runs in the simulator's thread; it only
    reads what the simulator hands it, so the run's trajectories do not change. The simulator
    is not real-time, so frames go out in bigger batches (``batch``, ``flush_s``) than live.
    """
    sink = open_sink(topology, mode, recording_id=recording_id or Path(run_dir).name,
                     out=Path(run_dir) / MONITOR_RRD, env=env, blueprint=blueprint)
    if report is not None:
        report(sink.message)
    logger = RerunLogger(topology, sink.recording, every=every, batch=batch, flush_s=flush_s)

    def on_tick(k: int, t: float, poses: Mapping[str, Pose], outputs: Mapping[str, Output]) -> None:
        if sink.alive(k):
            logger.log_frame(Frame.from_outputs(k, t, poses, outputs))

    try:
        yield on_tick
    finally:
        try:
            logger.close()
        finally:
            sink.close()
            if sink.dead and report is not None:
                report(sink.message)


# ----------------------------------------------------------------------------------------------
# pictures of the viewer


SCREENSHOT_TRIES = 4


def screenshot(viewer_url: str, png: Path) -> None:
    """Ask the viewer at ``viewer_url`` (``rerun+http://…/proxy``) to save its window to ``png``
    (a path on the viewer's machine)."""
    from rerun.experimental import ViewerClient

    # a software renderer on a busy machine can miss the client's deadline: try a few times
    for attempt in range(SCREENSHOT_TRIES):
        try:
            ViewerClient.connect(viewer_url).save_screenshot(str(Path(png).resolve()))
            return
        except TimeoutError:
            if attempt == SCREENSHOT_TRIES - 1:
                raise
            time.sleep(1.0)


def zoom_bounds(topology: Topology, t: float, margin: float = 5.0) -> tuple[float, ...]:
    """World-view bounds (x_min, x_max, y_min, y_max) [m] around the desired formation at t,
    16:10 for a wide view."""
    ref = topology.reference
    robot = ReferenceRobot(ref.start, rates_from_spec(ref.model_dump()), topology.sim.dt,
                           topology.sim.integrator)
    (x, y, _), _, _ = robot.state(round(t / topology.sim.dt))
    off = np.array([r.offset for r in topology.robots], dtype=float)
    cx, cy = x + off[:, 0].mean(), y + off[:, 1].mean()
    half_h = margin + 0.5 * float(np.ptp(off[:, 1]))
    half_w = max(margin + 0.5 * float(np.ptp(off[:, 0])), 1.6 * half_h)
    return (cx - half_w, cx + half_w, cy - half_h, cy + half_h)


def capture_running_swarm(
    topology: Topology,
    viewer: Viewer,
    png: Path,
    run_dir: Path,
    *,
    at_s: float,
    speed: float = 1.0,
    settle_s: float = 1.0,
) -> float:
    """Run ``topology`` in process at ``speed`` × real time, streaming into ``viewer``, and take a
    screenshot once simulation time passes ``at_s`` (the world view zoomed on the swarm there).
    Returns the simulation time [s] reached when the screenshot was taken."""
    from swarmrt.sim import run_sim

    rid = f"picture-{uuid.uuid4().hex[:8]}"
    bp = make_blueprint(topology, world_bounds=zoom_bounds(topology, at_s))
    now = {"t": 0.0}
    errors: list[BaseException] = []
    with sim_monitor(topology, MonitorMode("connect", viewer.grpc_url), run_dir,
                     recording_id=rid, blueprint=bp, batch=10, flush_s=0.1) as on_tick:
        t0 = time.monotonic()

        def paced(k, t, poses, outputs) -> None:
            on_tick(k, t, poses, outputs)
            now["t"] = t
            ahead = t / speed - (time.monotonic() - t0)
            if ahead > 0:
                time.sleep(ahead)

        def work() -> None:
            try:
                run_sim(topology, run_dir, on_tick=paced)
            except BaseException as exc:  # re-raised in the caller's thread
                errors.append(exc)

        th = threading.Thread(target=work, name="picture-sim")
        th.start()
        while now["t"] < at_s and th.is_alive():
            time.sleep(0.01)
        time.sleep(settle_s / speed)
        shot_t = now["t"]
        screenshot(viewer.grpc_url, png)
        th.join()
    if errors:
        raise errors[0]
    return shot_t


# ----------------------------------------------------------------------------------------------
# reading a recording back (tests of every host use this)


@dataclass
class EntityStats:
    rows: int = 0
    static: bool = False
    t_min: float = math.inf
    t_max: float = -math.inf
    times: set[int] = field(default_factory=set)


def read_recording(path: str | Path) -> dict[str, EntityStats]:
    """Per entity path: rows logged on ``sim_time`` and their time range [s], with Rerun's own
    chunk reader (``rerun.chunk.RrdReader``)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    out: dict[str, EntityStats] = {}
    for chunk in reader.stream():
        st = out.setdefault(chunk.entity_path, EntityStats())
        if chunk.is_static:
            st.static = True
            continue
        if TIMELINE not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        ns = batch.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
        st.rows += len(ns)
        st.times.update(int(x) for x in ns)
        if len(ns):
            st.t_min = min(st.t_min, float(ns.min()) / 1e9)
            st.t_max = max(st.t_max, float(ns.max()) / 1e9)
    return out


def expected_ticks(topology: Topology, every: int = 1) -> list[int]:
    """The ticks a logger with decimation ``every`` logs over a complete run."""
    ticks = topology.ticks
    ks = list(range(0, ticks + 1, every))
    if ks[-1] != ticks:
        ks.append(ticks)
    return ks


def verify_recording(path: str | Path, topology: Topology, *, every: int = 1) -> list[str]:
    """Problems with a monitor recording of a complete run of ``topology`` (empty: none).

    Checks: an entity for every robot, estimate ghost, formation target and edge; per robot,
    exactly one sample per logged tick (:func:`expected_ticks`); the time range 0 … duration.
    """
    stats = read_recording(path)
    problems: list[str] = []
    ks = expected_ticks(topology, every)
    t_end = topology.ticks * topology.sim.dt
    want: list[str] = [robot_path(r) for r in topology.robot_ids]
    want += [estimate_path(r) for r in topology.follower_ids]
    want += [target_path(r) for r in topology.follower_ids]
    want += [edge_path(edge_name(s, d)) for s, d in topology.effective_edges()]
    for ent in want:
        st = stats.get("/" + ent)
        if st is None or st.rows == 0:
            problems.append(f"{ent}: no samples on {TIMELINE}")
            continue
        if st.rows != len(ks) or len(st.times) != len(ks):
            problems.append(f"{ent}: {st.rows} samples ({len(st.times)} distinct times), "
                            f"expected {len(ks)} (ticks 0…{topology.ticks}, every {every})")
        if abs(st.t_min) > 1e-9 or abs(st.t_max - t_end) > 1e-6:
            problems.append(f"{ent}: time range {st.t_min:g}…{st.t_max:g} s, expected 0…{t_end:g}")
    for ent in ("world/reference/path", "legend"):
        if not stats.get("/" + ent, EntityStats()).static:
            problems.append(f"{ent}: missing static data")
    return problems


# ----------------------------------------------------------------------------------------------
# Zenoh host


class FrameAssembler:
    """Collects pose/cmd/estimate/clock messages of each tick into :class:`Frame` objects.

    Thread-safe and cheap (called from Zenoh callbacks). A frame is emitted, in tick order,
    when every expected robot (the clock's live list, else all) has its pose, command and
    estimate in, or — incomplete — once the plant has announced tick k + ``horizon``; an
    earlier tick still pending is emitted first. Messages of ticks already emitted are counted
    as ``late`` and ignored.
    """

    def __init__(self, robot_ids: Iterable[str], emit: Callable[[Frame], None], *,
                 horizon: int = 10, max_pending: int = 256):
        self.ids = list(robot_ids)
        self._set = set(self.ids)
        self.emit = emit
        self.horizon = horizon
        self.max_pending = max_pending
        self._lock = threading.Lock()
        self._pending: dict[int, Frame] = {}
        self._emitted = -1
        self._clock_k = -1
        self.late = 0
        self.incomplete = 0
        self.emitted = 0

    def _frame(self, k: int, t: float | None = None) -> Frame | None:
        if k <= self._emitted:
            self.late += 1
            return None
        f = self._pending.get(k)
        if f is None:
            f = Frame(k=k, t=math.nan if t is None else t, poses={})
            self._pending[k] = f
        elif t is not None and math.isnan(f.t):
            f.t = t
        return f

    def pose(self, rid: str, k: int, t: float, pose: Pose) -> None:
        with self._lock:
            f = self._frame(k, t)
            if f is not None and rid in self._set:
                f.poses[rid] = pose
                self._check(k)

    def cmd(self, rid: str, k: int, u: tuple[float, float], diag: dict[str, float]) -> None:
        with self._lock:
            f = self._frame(k)
            if f is not None and rid in self._set:
                f.cmds[rid] = u
                f.diag[rid] = diag
                self._check(k)

    def estimate(self, rid: str, k: int, z: tuple[float, ...]) -> None:
        with self._lock:
            if k < 0:
                return  # the initial message (tick −1)
            f = self._frame(k)
            if f is not None and rid in self._set:
                f.estimates[rid] = z
                f.lag[rid] = max(0, self._clock_k - k)
                self._check(k)

    def clock(self, k: int, t: float, live: Iterable[str]) -> None:
        with self._lock:
            self._clock_k = max(self._clock_k, k)
            f = self._frame(k, t)
            if f is not None:
                f.live = frozenset(live)
            stale = [j for j in self._pending if j <= k - self.horizon]
            if stale:
                self._emit_until(max(stale), complete=False)

    def _complete(self, f: Frame) -> bool:
        want = f.live if f.live is not None else self._set
        return (not math.isnan(f.t) and all(r in f.poses and r in f.cmds and r in f.estimates
                                             for r in want))

    def _check(self, k: int) -> None:
        f = self._pending[k]
        if self._complete(f):
            self._emit_until(k, complete=True)
        elif len(self._pending) > self.max_pending:
            self._emit_until(min(self._pending), complete=False)

    def _emit_until(self, k: int, complete: bool) -> None:
        for j in sorted(x for x in self._pending if x <= k):
            f = self._pending.pop(j)
            if math.isnan(f.t):
                continue  # nothing but commands/estimates of a tick the plant never announced
            if not (complete and j == k) and not self._complete(f):
                self.incomplete += 1
            self._emitted = j
            self.emitted += 1
            self.emit(f)

    def finish(self) -> None:
        """Emit everything still pending (end of run)."""
        with self._lock:
            if self._pending:
                self._emit_until(max(self._pending), complete=False)


@dataclass
class MonitorCounters:
    frames_received: int = 0
    frames_logged: int = 0
    frames_dropped: int = 0
    frames_incomplete: int = 0
    messages: int = 0
    bad_messages: int = 0
    late_messages: int = 0
    events: int = 0
    stopped_by: str = ""
    first_tick: int | None = None  # the first tick logged: > 0 when attached to a running swarm
    last_tick: int | None = None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def fetch_topology(session, run_id: str, timeout_s: float = 5.0) -> Topology:
    """Ask the swarm for its topology: a query on ``swarmrt/<run>/topology`` answered with the
    JSON of ``Topology.model_dump(mode="json")`` (the topology as run, after overrides)."""
    deadline = time.monotonic() + timeout_s
    last = "no reply"
    while time.monotonic() < deadline:
        for reply in session.get(keys.topology(run_id), timeout=min(2.0, timeout_s)):
            ok = getattr(reply, "ok", None)
            if ok is None:
                last = "error reply"
                continue
            try:
                return validate_raw(json.loads(ok.payload.to_bytes()), f"<{keys.topology(run_id)}>")
            except (ValueError, TypeError) as exc:
                last = str(exc)
        time.sleep(0.2)
    raise LookupError(f"no topology from {keys.topology(run_id)} within {timeout_s:g} s ({last}); "
                      "pass --topology FILE")


def _zenoh_options(connect: Iterable[str], mode: str, config_file: Path | None,
                   connect_timeout_s: float | None = None) -> ZenohOptions:
    from swarmrt.runtime.zconfig import DEFAULT_CONNECT_TIMEOUT_S, ZenohOptions

    return ZenohOptions(mode=mode, connect=tuple(connect) or (DEFAULT_ENDPOINT,),  # type: ignore[arg-type]
                        config_file=config_file,
                        connect_timeout_s=(DEFAULT_CONNECT_TIMEOUT_S if connect_timeout_s is None
                                           else connect_timeout_s))


def run_monitor(
    run_id: str,
    mode: MonitorMode,
    *,
    topology: Topology | None = None,
    connect: Iterable[str] = (),
    zmode: str = "client",
    zenoh_config: Path | None = None,
    out: Path | None = None,
    every: int = 1,
    queue_frames: int = 512,
    stop: threading.Event | None = None,
    idle_timeout_s: float | None = None,
    env: Mapping[str, str] | None = None,
    report: Callable[[str], None] | None = None,
    slow_s: float = 0.0,
    wait_s: float = 300.0,
) -> MonitorCounters:
    """Attach to run ``run_id`` over Zenoh (subscriber only) and log it to Rerun until the run
    ends (its last tick is logged, or the supervisor publishes ``stop``), ``stop`` is set, or
    nothing arrived for ``idle_timeout_s``. ``slow_s``: extra seconds per logged frame (to test
    the drop policy). Returns the counters, also logged as ``plots/monitor/dropped_frames``.

    A monitor may start before the swarm: it retries its endpoints and asks for the topology
    for up to ``wait_s`` seconds. It subscribes before it asks, so that a swarm starting
    meanwhile is seen from its first tick. Processes come and go as ``process_up`` /
    ``process_lost`` events from the run's liveliness tokens (with history: the processes
    already up when the monitor attaches are logged too); a swarm joined mid-run is logged from
    the tick the monitor first saw (``counters.first_tick``)."""
    import zenoh

    from swarmrt.runtime.zconfig import open_session

    run = keys.check_run_id(run_id)
    stop = stop or threading.Event()
    say = report or (lambda s: None)
    counters = MonitorCounters()
    frames: queue.Queue[Frame] = queue.Queue(maxsize=max(1, queue_frames))
    side: queue.SimpleQueue[tuple[str, Any, str]] = queue.SimpleQueue()  # events: never dropped
    last_msg = [time.monotonic()]

    # frames dropped because the queue is full, in tick order: not logged, but the link states
    # still observe them (RerunLogger.observe) before the next frame that is logged
    skipped: deque[Frame] = deque()

    def emit(f: Frame) -> None:
        counters.frames_received += 1
        f.dropped = counters.frames_dropped
        try:
            frames.put_nowait(f)
        except queue.Full:
            counters.frames_dropped += 1
            skipped.append(f)

    def log(f: Frame) -> None:
        while skipped and skipped[0].k < f.k:
            logger.observe(skipped.popleft())
        logger.log_frame(f)

    zopts = _zenoh_options(connect, zmode, zenoh_config, connect_timeout_s=wait_s)
    say(f"monitor: run {run} at {', '.join(zopts.connect)}: waiting for the swarm "
        f"(up to {wait_s:g} s)")
    try:
        session = open_session(zopts)
    except zenoh.ZError as exc:
        raise TimeoutError(f"no Zenoh router at {', '.join(zopts.connect)} within {wait_s:g} s "
                           f"({exc})") from None
    subs = []
    sink: Sink | None = None
    asm: FrameAssembler | None = None
    early: list[Any] = []  # samples that came before the topology did (replayed in order)
    attach = threading.Lock()
    clock_t = [0.0]
    try:

        def handle(sample) -> None:
            assert asm is not None
            key = str(sample.key_expr)
            last_msg[0] = time.monotonic()
            counters.messages += 1
            try:
                m = messages.decode(sample.payload.to_bytes())
            except BadMessage:
                counters.bad_messages += 1
                return
            kind = m["kind"]
            if kind == "pose":
                asm.pose(m["id"], m["k"], m["t"], m["pose"])
            elif kind == "cmd":
                asm.cmd(m["id"], m["k"], m["u"], m["diag"])
            elif kind == "estimate":
                if keys.robot_of(key) == m["id"]:
                    asm.estimate(m["id"], m["k"], m["z"])
            elif kind == "clock":
                clock_t[0] = m["t"]
                asm.clock(m["k"], m["t"], m["live"])
            elif kind in ("event", "stats"):
                side.put((kind, m, key))

        def on_sample(sample) -> None:
            if asm is None:
                with attach:
                    if asm is None:
                        if len(early) < EARLY_MAX:  # bounded: a swarm that never answers
                            early.append(sample)
                        else:
                            counters.late_messages += 1
                        return
            handle(sample)

        def on_alive(sample) -> None:
            what = "process_lost" if sample.kind == zenoh.SampleKind.DELETE else "process_up"
            side.put(("alive", {"t": clock_t[0], "what": what, "robot":
                                keys.last_chunk(str(sample.key_expr)), "detail": {}}, ""))

        # one subscriber (one callback thread) for the whole run: messages keep the order in
        # which the router forwards them, so a tick's commands come before later clock ticks.
        # Declared before the topology is asked for: nothing of a swarm starting meanwhile is
        # lost (what comes first is replayed once the topology is known)
        subs.append(session.declare_subscriber(keys.root(run) + "/**", on_sample))
        topo = topology or fetch_topology(session, run, timeout_s=wait_s)
        with attach:
            asm = FrameAssembler(topo.robot_ids, emit)
            for sample in early:
                handle(sample)
            early.clear()
        # processes up when the monitor attached (history), then every change
        subs.append(session.liveliness().declare_subscriber(keys.all_alive(run), on_alive,
                                                            history=True))
        sink = open_sink(topo, mode, recording_id=run, out=out, env=env)
        say(sink.message)
        logger = RerunLogger(topo, sink.recording, every=every)
        ending_at: float | None = None
        alive: set[str] = set()  # processes whose liveliness token is up (as this monitor saw)
        while True:
            while True:
                try:
                    kind, m, key = side.get_nowait()
                except queue.Empty:
                    break
                if kind == "stats":
                    logger.log_stats(m["id"], m["counters"])
                    continue
                if kind == "event" and m["what"] in ("process_up", "process_lost"):
                    continue  # the supervisor's view of the tokens this monitor reads itself
                if kind == "alive":
                    proc, lost = m["robot"], m["what"] == "process_lost"
                    if lost and (ending_at is not None or counters.stopped_by
                                 or clock_t[0] >= topo.ticks * topo.sim.dt - 1e-9):
                        continue  # the processes ending with the run: not losses
                    if (proc in alive) != lost:
                        continue  # history and a live change may both report a token
                    (alive.discard if lost else alive.add)(proc)
                if key != keys.control(run):
                    counters.events += 1
                    logger.log_event(m["t"], m["what"], m["robot"], m["detail"])
                # the supervisor's stop order or the plant's end of run: the last frames follow
                if m["what"] in ("stop", "run_end") and ending_at is None:
                    ending_at = time.monotonic() + 0.5
            try:
                f = frames.get(timeout=0.05)
            except queue.Empty:
                f = None
            if f is not None and not sink.alive(f.k):
                counters.stopped_by = "viewer gone"
                break
            if f is not None:
                log(f)
                if counters.first_tick is None:
                    counters.first_tick = f.k
                counters.last_tick = f.k
                if slow_s:
                    time.sleep(slow_s)
                if f.k >= topo.ticks:
                    counters.stopped_by = "last tick"
                    # the plant's run_end (and the last process events) follow the last tick
                    ending_at = min(ending_at or math.inf, time.monotonic() + 1.0)
                    continue
            else:
                logger.flush_if_due()
            now = time.monotonic()
            if stop.is_set():
                counters.stopped_by = "stop"
                break
            if ending_at is not None and now >= ending_at:
                asm.finish()
                if frames.empty():
                    counters.stopped_by = counters.stopped_by or "supervisor stop"
                    break
            if idle_timeout_s is not None and now - last_msg[0] > idle_timeout_s:
                asm.finish()
                if frames.empty():
                    counters.stopped_by = "idle"
                    break
        while counters.stopped_by != "viewer gone":
            try:
                log(frames.get_nowait())
            except queue.Empty:
                break
        counters.frames_logged = logger.samples
        counters.frames_incomplete = asm.incomplete
        counters.late_messages += asm.late
        logger.close()
    finally:
        for s in subs:
            with contextlib.suppress(Exception):
                s.undeclare()
        session.close()
        if sink is not None:
            sink.close()
    return counters

"""Network faults as a seeded :class:`~swarmrt.node.LinkFilter`: the same answer in every process.

:class:`FaultyLinks` implements the node's ``LinkFilter`` (``admit``) and ``LinkSchedule``
(``link_state``, ``epoch``) for the ``delay``, ``loss``, ``link_down``/``link_up`` and
``topology`` faults of a topology (:mod:`swarmrt.faults`). It sits on the *receiving* side of a
link, inside :class:`~swarmrt.node.RobotNode`, in the in-process simulator and in every robot
process alike.

Determinism. The fate of the message published on link ``src -> dst`` at tick ``k`` is a pure
function of (``sim.seed``, the fault list, the link, k) — never of call order or of which process
asks. Each link's fates are computed once, for every k of the run, into a table:

* random numbers come from :func:`swarmrt.faults.rng_for` — a Philox stream keyed by
  (seed, purpose, fault index, src, dst) — and the k-th message uses element k + 1 of that
  stream (drawn as one array, so it does not depend on how many other messages were asked about);
* the Gilbert–Elliott chain starts in the good state at the first message of its window and steps
  once per message published on the link, in k order, over the precomputed stream (so the chain
  is a function of k as well);
* keep-order: the deliver tick of message k is ``max(own tick, deliver tick of every earlier
  delivered message on the link)``, a running maximum over k — again a function of k only.

Time. A message published at tick k is usable at ``k + 1 + ceil(delay_ms / (1000·dt))`` (the delay
is rounded *up* to whole ticks, so it is never shortened; 100 ms at dt = 0.01 s is 10 ticks).
Jitter is uniform in [−jitter_ms, +jitter_ms], each fault's delay clipped at 0; the delays of
overlapping delay faults add. A message belongs to the fault windows of its publish time; the
initial message (tick −1) counts as published at t = 0. Loss faults that overlap drop a message if
any of them drops it. A link that is down (``link_down``) drops what is published on it; a link
absent from the current edge set carries nothing (the node counts those messages ``absent``).
When a link goes down or away the node forgets what it held from it (in-flight messages too).

Counters come from the nodes (:class:`~swarmrt.node.LinkCounters`), not from this class: they
are what was actually delivered. :func:`fault_summary` turns them into ``summary.json["faults"]``.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from swarmrt.control import graph as graphs
from swarmrt.faults import (
    DelayFault,
    Edge,
    LossFault,
    edge_str,
    network_timeline,
    rng_for,
    select_links,
    tick_of,
)
from swarmrt.node import LINK_ABSENT, LINK_DOWN, LINK_UP, LinkCounters

if TYPE_CHECKING:
    import numpy as np

    from swarmrt.topology import Topology

DELAY_ROUNDING = "ceil(ms / (1000·dt)) ticks; a message published at tick k is usable at k+1+that"


@dataclass(frozen=True, slots=True)
class LinkTable:
    """One link's fate table. ``state[k]`` for ticks 0…T; ``deliver[k + 1]`` for publish ticks
    −1…T: the deliver tick, or −1 = dropped. Plain lists: indexing them is the hot path."""

    state: list[int]
    deliver: list[int]


class FaultyLinks:
    """The network faults of ``topology`` as a LinkFilter + LinkSchedule (see the module doc).

    ``in_neighbours()`` / ``out_neighbours()`` are over every *potential* link (all edge sets a
    switch can bring in): a host builds its nodes and subscriptions from them.
    """

    def __init__(self, topology: Topology):
        self.dt = topology.sim.dt
        self.seed = topology.sim.seed
        self.ticks = topology.ticks
        self.robot_ids = topology.robot_ids
        self.timeline = network_timeline(topology)
        self.edges: list[Edge] = list(self.timeline.universe)
        self._edge_set = set(self.edges)
        self._faults = [
            (n, f) for n, f in enumerate(topology.faults) if isinstance(f, DelayFault | LossFault)
        ]
        self._switch_ticks = [s.tick for s in self.timeline.switches]
        self._tables: dict[Edge, LinkTable] = {}

    # -- topology of the potential links --------------------------------------------------------

    def in_neighbours(self) -> dict[str, list[str]]:
        return graphs.in_neighbours(self.edges, self.robot_ids)

    def out_neighbours(self) -> dict[str, list[str]]:
        return graphs.out_neighbours(self.edges, self.robot_ids)

    # -- LinkFilter / LinkSchedule ---------------------------------------------------------------

    def admit(self, src: str, dst: str, k_msg: int) -> int | None:
        """Tick from which the message published at ``k_msg`` on ``src -> dst`` is usable."""
        table = self.table(src, dst)
        if table is None:
            return None
        i = k_msg + 1
        if i < 0:
            i = 0
        if i >= len(table.deliver):  # past the run's end: no random faults, only the link state
            return k_msg + 1 if table.state[-1] == LINK_UP else None
        d = table.deliver[i]
        return None if d < 0 else d

    def link_state(self, src: str, dst: str, k: int) -> int:
        table = self.table(src, dst)
        if table is None:
            return LINK_ABSENT
        st = table.state
        return st[0 if k < 0 else (k if k < len(st) else -1)]

    def epoch(self, k: int) -> int:
        return bisect.bisect_right(self._switch_ticks, k) - 1 if k >= 0 else 0

    # -- tables -----------------------------------------------------------------------------------

    def table(self, src: str, dst: str) -> LinkTable | None:
        """The fate table of a potential link (built on first use), None for any other pair."""
        e = (src, dst)
        t = self._tables.get(e)
        if t is None and e in self._edge_set:
            t = self._tables[e] = self._build(e)
        return t

    def _state(self, e: Edge) -> list[int]:
        T = self.ticks
        changes = [k for k in self.timeline.change_ticks() if k <= T]
        bounds = [*changes, T + 1]
        first = LINK_UP if e in self.timeline.switches[0].edges else LINK_ABSENT
        state = [first] * bounds[0]
        for a, b in itertools.pairwise(bounds):
            existing, down = self.timeline.state_at(a)
            now = LINK_ABSENT if e not in existing else (LINK_DOWN if e in down else LINK_UP)
            state += [now] * (b - a)
        return state

    def _build(self, e: Edge) -> LinkTable:
        state = self._state(e)
        faults = [(idx, f) for idx, f in self._faults if e in select_links(f.links, self.edges)]
        if not faults:
            # no random fault on this link: a message published at k (−1…T) is usable at k + 1
            # while the link is up at max(k, 0), dropped otherwise (what the general path below
            # computes, without numpy: robot processes of fault-free runs never import it)
            if state.count(LINK_UP) == len(state):  # up throughout (built inside the run)
                deliver = list(range(0, self.ticks + 2))
            else:
                deliver = [k + 1 if state[max(k, 0)] == LINK_UP else -1
                           for k in range(-1, self.ticks + 1)]
            return LinkTable(state=state, deliver=deliver)
        return self._build_faulty(e, state, faults)

    def _build_faulty(self, e: Edge, state_list: list[int], faults) -> LinkTable:
        import numpy as np

        src, dst = e
        T, dt = self.ticks, self.dt
        n = T + 2
        kk = np.arange(-1, T + 1, dtype=np.int64)  # publish ticks −1…T
        keff = np.maximum(kk, 0)  # the initial message belongs to t = 0
        state = np.asarray(state_list, dtype=np.int8)
        drop = state[keff] != LINK_UP
        delay_ms = np.zeros(n)
        unordered = np.zeros(n, dtype=bool)
        for idx, f in faults:
            k0 = tick_of(f.start, dt)
            k1 = T + 1 if f.end is None else tick_of(f.end, dt)
            win = (keff >= k0) & (keff < k1)
            if isinstance(f, LossFault):
                rng = rng_for(self.seed, "loss", idx, src, dst)
                if f.mode == "bernoulli":
                    lost = rng.random(n) < f.rate
                else:
                    u, v = rng.random(n), rng.random(n)
                    lost = _gilbert_elliott(u, v, np.flatnonzero(win), *f.ge)
                drop |= win & lost
            else:
                d = np.full(n, f.ms)
                if f.jitter_ms > 0:
                    rng = rng_for(self.seed, "jitter", idx, src, dst)
                    d = np.maximum(d + rng.uniform(-f.jitter_ms, f.jitter_ms, n), 0.0)
                delay_ms += np.where(win, d, 0.0)
                if f.reorder:
                    unordered |= win
        dticks = np.ceil(delay_ms / (1000.0 * dt) - 1e-6).astype(np.int64)
        raw = kk + 1 + np.maximum(dticks, 0)
        running = np.maximum.accumulate(np.where(drop, -1, raw))
        before = np.concatenate(([-1], running[:-1]))
        deliver = np.where(unordered, raw, np.maximum(raw, before))
        deliver[drop] = -1
        return LinkTable(state=state_list, deliver=deliver.tolist())


def _gilbert_elliott(
    u: np.ndarray, v: np.ndarray, idx: np.ndarray, p_gb: float, p_bg: float, lg: float, lb: float
) -> np.ndarray:
    """Two-state burst loss over the messages ``idx`` (in k order), starting in the good state.

    Message i is lost when ``v[i] <`` the loss probability of the current state (``lg`` good,
    ``lb`` bad); then the state moves good→bad when ``u[i] < p_gb``, bad→good when ``u[i] < p_bg``.
    """
    import numpy as np

    lost = np.zeros(len(u), dtype=bool)
    bad = False
    for i in idx.tolist():
        lost[i] = v[i] < (lb if bad else lg)
        bad = (u[i] >= p_bg) if bad else (u[i] < p_gb)
    return lost


# ----------------------------------------------------------------------------------------------
# summary.json["faults"]


def _link_record(c: LinkCounters, dt: float) -> dict[str, Any]:
    sent = c.arrived - c.absent
    hist = dict(sorted(c.latency.items()))
    n = sum(hist.values())
    lat: dict[str, Any] = {"ticks": {str(k): v for k, v in hist.items()}}
    if n:
        lat["min_s"] = min(hist) * dt
        lat["max_s"] = max(hist) * dt
        lat["mean_s"] = sum(k * v for k, v in hist.items()) / n * dt
    else:
        lat["min_s"] = lat["max_s"] = lat["mean_s"] = None
    return {
        "sent": sent,
        "delivered": c.delivered,
        "dropped": c.dropped,
        "delayed": c.delayed,
        "absent": c.absent,
        "pending": sent - c.delivered - c.dropped,
        "drop_fraction": c.dropped / sent if sent else None,
        "latency": lat,
    }


def _carried(counters: Mapping[Edge, LinkCounters], epoch: int) -> list[str]:
    """Links that delivered at least one message during edge-set epoch ``epoch``."""
    return sorted(edge_str(e) for e, c in counters.items() if c.epochs.get(epoch))


def link_counters(nodes: Iterable[Any]) -> dict[Edge, LinkCounters]:
    """Every node's per-incoming-link counters as ``{(src, dst): LinkCounters}``."""
    return {(src, node.id): c for node in nodes for src, c in node.links.items()}


def fault_summary(
    topology: Topology,
    counters: Mapping[Edge, LinkCounters],
    links: FaultyLinks | None = None,
    *,
    crashes: Sequence[Mapping[str, Any]] = (),
    restarts: Sequence[Mapping[str, Any]] = (),
    disturbances: Sequence[Mapping[str, Any]] = (),
) -> dict[str, Any]:
    """``summary.json["faults"]``.

    ``total`` and ``links["A->B"]``: {sent, delivered, dropped, delayed} estimate messages (plus
    absent, pending = sent − delivered − dropped, drop_fraction, and latency = histogram of
    deliver tick − publish tick with min/max/mean in seconds); ``topology_switches``: [{t, edges,
    to, carried_before, carried_after}] — the links that delivered messages in the epoch before
    and after the switch; ``link_events``: [{t, kind, links}]; ``crashes``/``restarts``:
    [{t, robot}] as given by the host; ``disturbances``: what the plant applied.
    """
    dt = topology.sim.dt
    records = {edge_str(e): _link_record(c, dt) for e, c in counters.items()}
    total: dict[str, Any] = {
        key: sum(r[key] for r in records.values())
        for key in ("sent", "delivered", "dropped", "delayed", "absent", "pending")
    }
    total["drop_fraction"] = total["dropped"] / total["sent"] if total["sent"] else None
    switches: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    if links is not None:
        sw = links.timeline.switches
        for i in range(1, len(sw)):
            s = sw[i]
            switches.append({
                "t": s.t,
                "to": s.name,
                "edges": [edge_str(e) for e in s.edges],
                "carried_before": _carried(counters, i - 1),
                "carried_after": _carried(counters, i),
            })
        events = [{"t": ev.t, "kind": ev.kind, "links": [edge_str(e) for e in ev.links]}
                  for ev in links.timeline.events]
    return {
        "specs": [f.model_dump(mode="json") for f in topology.faults],
        "seed": topology.sim.seed,
        "delay_rounding": DELAY_ROUNDING,
        "total": total,
        "links": records,
        "topology_switches": switches,
        "link_events": events,
        "crashes": [dict(c) for c in crashes],
        "restarts": [dict(r) for r in restarts],
        "disturbances": [dict(d) for d in disturbances],
    }


# ----------------------------------------------------------------------------------------------
# counters across processes (robot stats messages)


def counters_to_wire(c: LinkCounters) -> dict[str, Any]:
    """A link's counters as a msgpack-able map (histogram keys as strings)."""
    return {
        "arrived": c.arrived,
        "delivered": c.delivered,
        "dropped": c.dropped,
        "delayed": c.delayed,
        "absent": c.absent,
        "latency": {str(k): v for k, v in c.latency.items()},
        "epochs": {str(k): v for k, v in c.epochs.items()},
    }


def counters_from_wire(d: dict[str, Any]) -> LinkCounters:
    """Inverse of :func:`counters_to_wire` (tolerates missing fields)."""
    return LinkCounters(
        arrived=int(d.get("arrived", 0)),
        delivered=int(d.get("delivered", 0)),
        dropped=int(d.get("dropped", 0)),
        delayed=int(d.get("delayed", 0)),
        absent=int(d.get("absent", 0)),
        latency={int(k): int(v) for k, v in (d.get("latency") or {}).items()},
        epochs={int(k): int(v) for k, v in (d.get("epochs") or {}).items()},
    )


def sum_link_counters(
    stats_by_process: Mapping[tuple[str, int], Mapping[str, Any]],
) -> dict[Edge, LinkCounters]:
    """Add up the ``links`` counters that robot processes reported, per link ``(src, dst)``.

    ``stats_by_process`` maps (robot id, pid) to that process's last stats counters; a robot that
    was restarted has several processes, whose counts add.
    """
    out: dict[Edge, LinkCounters] = {}
    for counters in stats_by_process.values():
        for name, wire in (counters.get("links") or {}).items():
            src, _, dst = name.partition("->")
            c = counters_from_wire(wire)
            acc = out.setdefault((src, dst), LinkCounters())
            acc.arrived += c.arrived
            acc.delivered += c.delivered
            acc.dropped += c.dropped
            acc.delayed += c.delayed
            acc.absent += c.absent
            for k, v in c.latency.items():
                acc.latency[k] = acc.latency.get(k, 0) + v
            for k, v in c.epochs.items():
                acc.epochs[k] = acc.epochs.get(k, 0) + v
    return out

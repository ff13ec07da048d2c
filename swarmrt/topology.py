"""Scenario files (TOML): loading, ``--set`` overrides and validation.

Every check that ``swarmrt validate`` performs lives here; errors are :class:`TopologyError`,
whose ``str`` is one line naming the file, the key (and line where it can be found) and the fix.
See ``topologies/triangle.toml`` for a commented example of every section.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from swarmrt.control import graph as graphs
from swarmrt.control.estimator import EstimatorGains
from swarmrt.control.follower import OmegaGuard
from swarmrt.control.leader import LeaderGains
from swarmrt.expr import ExprError, compile_expr

ROBOT_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
EDGE = re.compile(r"^\s*([^\s\->]+)\s*->\s*([^\s\->]+)\s*$")

NonNeg = Annotated[float, Field(ge=0.0)]
Pos = Annotated[float, Field(gt=0.0)]


class TopologyError(ValueError):
    """A topology that cannot run. ``str(err)`` is a single line: where, what, and the fix."""

    def __init__(self, path: str | Path | None, where: str, problem: str, fix: str = ""):
        self.path = str(path) if path is not None else "<topology>"
        self.where = where
        self.problem = problem
        self.fix = fix
        super().__init__(self.line())

    def line(self) -> str:
        loc = f"{self.path}: {self.where}: " if self.where else f"{self.path}: "
        return loc + self.problem + (f" — fix: {self.fix}" if self.fix else "")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class SimSection(_Strict):
    """``[sim]``: sampling time Ts [s], run length [s], seed, and the plant's integrator."""

    dt: Annotated[float, Field(gt=0.0, le=1.0)] = 0.01
    duration: Annotated[float, Field(gt=0.0, le=86400.0)] = 60.0
    seed: Annotated[int, Field(ge=0, lt=2**63)] = 0
    integrator: Literal["euler", "arc"] = "euler"


class ReferenceSection(_Strict):
    """``[reference]``: start pose and either expressions of t (shape = "expr") or a named shape."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    shape: Literal["expr", "line", "circle", "sinusoid", "figure-eight"] = "expr"
    v: str | float | None = None
    omega: str | float | None = None
    speed: Annotated[float, Field(gt=0.0)] | None = None
    radius: Pos | None = None
    amplitude: float | None = None
    frequency: Pos | None = None
    size: Pos | None = None
    period: Pos | None = None


class LeaderSection(_Strict):
    """``[leader]``: gains of the sliding-mode leader law (eqs. 25, 33, 35, 37)."""

    agent: str = "leader"
    form: Literal["paper", "exact"] = "exact"
    k0: Pos = 1.0
    k3: NonNeg = 5.0
    alpha: NonNeg = 5.0
    phi: NonNeg = 0.0

    def gains(self) -> LeaderGains:
        return LeaderGains(k0=self.k0, k3=self.k3, alpha=self.alpha, phi=self.phi, form=self.form)


class EstimatorSection(_Strict):
    """``[estimator]``: which leader-state estimate the followers use, and its gains (eq. 43)."""

    kind: Literal["distributed", "centralized", "consensus"] = "distributed"
    gamma: Pos = 10.0
    mu1: NonNeg = 5.0
    mu2: NonNeg = 2.0
    mu3: NonNeg = 2.0
    mu4: NonNeg = 2.0
    gamma_on_neighbours: bool = True
    init: Literal["self", "zero"] = "self"

    def gains(self) -> EstimatorGains:
        return EstimatorGains(
            gamma=self.gamma,
            mu1=self.mu1,
            mu2=self.mu2,
            mu3=self.mu3,
            mu4=self.mu4,
            gamma_on_neighbours=self.gamma_on_neighbours,
        )


class FollowerSection(_Strict):
    """``[follower]``: the follower tracking law and its gains.

    controller: ``"pd"`` (eqs. 61 + 69), ``"p"`` (the same with K2 = 0, the P-only ablation),
    ``"kanayama"`` (non-singular comparison law). guard/omega_min: the 1/Ω guard of eq. (69).
    """

    agent: str = "follower"
    controller: Literal["pd", "p", "kanayama"] = "pd"
    k1: NonNeg = 5.0
    k2: NonNeg = 2.0
    k3: NonNeg = 20.0
    guard: Literal["floor", "none"] = "floor"
    omega_min: Pos = 0.2
    kx: NonNeg = 3.0
    ky: NonNeg = 1.0
    ktheta: NonNeg = 3.0

    def omega_guard(self) -> OmegaGuard:
        return OmegaGuard(kind=self.guard, omega_min=self.omega_min)


class RobotSpec(_Strict):
    """One ``[[robots]]`` entry: id, role, initial pose (x m, y m, θ rad), formation offset (m)."""

    id: str
    role: Literal["leader", "follower"]
    pose: tuple[float, float, float]
    offset: tuple[float, float] = (0.0, 0.0)
    agent: str | None = None

    @field_validator("id")
    @classmethod
    def _id_shape(cls, v: str) -> str:
        if not ROBOT_ID.match(v):
            raise ValueError(
                "robot id must start with a letter and hold only letters, digits, '_' or '-'"
                " (at most 32 characters)"
            )
        return v


class GraphSection(_Strict):
    """``[graph]``: directed edges ``"A->B"`` meaning B receives from A."""

    edges: list[str] = Field(default_factory=list)


class MetricsSection(_Strict):
    """``[metrics]``: E(t) threshold [m, rad mixed as in §4.4] for the convergence time."""

    convergence_threshold: Pos = 0.5


class PaperSection(_Strict):
    """``[paper]``: the paper's printed figures for this scenario, shown beside ours."""

    source: str = ""
    rmse: dict[str, float] = Field(default_factory=dict)


class Topology(_Strict):
    """A whole scenario. Build it with :func:`load_topology` or :func:`parse_topology`."""

    name: str
    description: str = ""
    sim: SimSection = SimSection()
    reference: ReferenceSection
    leader: LeaderSection = LeaderSection()
    estimator: EstimatorSection = EstimatorSection()
    follower: FollowerSection = FollowerSection()
    robots: list[RobotSpec]
    graph: GraphSection = GraphSection()
    metrics: MetricsSection = MetricsSection()
    paper: PaperSection = PaperSection()
    faults: list[dict[str, Any]] = Field(default_factory=list)

    # --- derived views, computed on demand (the model stays the single source of truth) ---

    @property
    def robot_ids(self) -> list[str]:
        return [r.id for r in self.robots]

    @property
    def leader_id(self) -> str:
        return next(r.id for r in self.robots if r.role == "leader")

    @property
    def follower_ids(self) -> list[str]:
        return [r.id for r in self.robots if r.role == "follower"]

    def robot(self, rid: str) -> RobotSpec:
        for r in self.robots:
            if r.id == rid:
                return r
        raise KeyError(rid)

    @property
    def edge_list(self) -> list[tuple[str, str]]:
        """Parsed edges as (source, destination)."""
        return [parse_edge(e) for e in self.graph.edges]

    def effective_edges(self) -> list[tuple[str, str]]:
        """The edges the estimator kind actually uses: *centralized* reads the leader directly."""
        if self.estimator.kind == "centralized":
            return [(self.leader_id, f) for f in self.follower_ids]
        return self.edge_list

    def in_neighbours(self) -> dict[str, list[str]]:
        return graphs.in_neighbours(self.effective_edges(), self.robot_ids)

    @property
    def ticks(self) -> int:
        """Number of plant steps: the run covers t = 0, dt, …, ticks·dt."""
        return round(self.sim.duration / self.sim.dt)


def parse_edge(text: str) -> tuple[str, str]:
    m = EDGE.match(text)
    if not m:
        raise ValueError(f"edge {text!r} is not of the form \"A->B\"")
    return m.group(1), m.group(2)


# ----------------------------------------------------------------------------------------------
# loading


def load_topology(path: str | Path, overrides: Sequence[str] = ()) -> Topology:
    """Read, override (``KEY=VALUE`` strings, see :func:`apply_override`) and validate a file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TopologyError(p, "", "file not found", "check the path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TopologyError(p, "", f"cannot read the file ({exc})", "") from None
    return parse_topology(text, p, overrides)


def parse_topology(
    text: str, path: str | Path | None = None, overrides: Sequence[str] = ()
) -> Topology:
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"line {m.group(1)}, column {m.group(2)}" if m else ""
        problem = re.sub(r"\s*\(at line \d+, column \d+\)", "", msg)
        raise TopologyError(path, where, f"TOML syntax error: {problem}", "fix the TOML syntax")
    for ov in overrides:
        apply_override(raw, ov, path)
    return validate_raw(raw, path, text)


def apply_override(raw: dict, assignment: str, path: str | Path | None = None) -> None:
    """Apply ``KEY=VALUE`` to the raw table, e.g. ``estimator.gamma=5``, ``robots.R1.pose=[0,0,1]``.

    VALUE is read as a TOML value (numbers, booleans, strings, arrays); a bare word that is not
    valid TOML is taken as a string. ``robots.<id>.<key>`` addresses a robot by its id.
    """
    key, sep, value = assignment.partition("=")
    key = key.strip()
    if not sep or not key:
        raise TopologyError(path, f"--set {assignment}", "expected KEY=VALUE", "e.g. --set sim.dt=0.02")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value.strip()
    parts = key.split(".")
    node: Any = raw
    for n, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            match = [r for r in node if isinstance(r, dict) and r.get("id") == part]
            if not match:
                ids = [r.get("id") for r in node if isinstance(r, dict)]
                raise TopologyError(
                    path, f"--set {key}", f"no robot with id {part!r}", _did_you_mean(part, ids)
                )
            node = match[0]
        elif isinstance(node, dict):
            node = node.setdefault(part, [] if part == "robots" else {})
        else:
            raise TopologyError(path, f"--set {key}", f"{'.'.join(parts[: n + 1])} is not a table")
    if not isinstance(node, dict):
        raise TopologyError(path, f"--set {key}", f"{'.'.join(parts[:-1])} is not a table")
    node[parts[-1]] = parsed


def _did_you_mean(word: str, options: Iterable[Any]) -> str:
    close = difflib.get_close_matches(str(word), [str(o) for o in options if o is not None], n=1)
    return f"did you mean {close[0]!r}?" if close else ""


def _find_line(text: str | None, key: str) -> int | None:
    if not text:
        return None
    pat = re.compile(rf"^\s*\"?{re.escape(key)}\"?\s*=", re.M)
    m = pat.search(text)
    if m is None:
        pat = re.compile(rf"^\s*\[+\s*{re.escape(key)}\s*\]+", re.M)
        m = pat.search(text)
    return text.count("\n", 0, m.start()) + 1 if m else None


def _loc_text(loc: Sequence[Any], raw: dict) -> str:
    out = ""
    node: Any = raw
    for part in loc:
        if isinstance(part, int):
            rid = node[part].get("id") if isinstance(node, list) and isinstance(node[part], dict) else None
            out += f"[{part}]" + (f" (id {rid!r})" if rid else "")
        else:
            out += ("." if out else "") + str(part)
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            node = None
    return out


_MODELS: dict[str, type[BaseModel]] = {
    "": Topology,
    "sim": SimSection,
    "reference": ReferenceSection,
    "leader": LeaderSection,
    "estimator": EstimatorSection,
    "follower": FollowerSection,
    "robots": RobotSpec,
    "graph": GraphSection,
    "metrics": MetricsSection,
    "paper": PaperSection,
}


def _pydantic_error(exc: ValidationError, raw: dict, path, text) -> TopologyError:
    err = exc.errors()[0]
    loc = [p for p in err["loc"] if not (isinstance(p, str) and p.startswith("function-"))]
    kind = err["type"]
    where = _loc_text(loc, raw)
    last = next((p for p in reversed(loc) if isinstance(p, str)), "")
    line = _find_line(text, str(last)) if last else None
    if line:
        where += f" (line {line})"
    if kind == "extra_forbidden":
        section = next((p for p in loc[:-1] if isinstance(p, str)), "")
        model = _MODELS.get(section, Topology)
        return TopologyError(
            path, where, f"unknown key {last!r}",
            _did_you_mean(last, model.model_fields) or f"remove it; known keys: {', '.join(model.model_fields)}",
        )
    if kind == "missing":
        return TopologyError(path, where, f"missing required key {last!r}", f"add {last} = …")
    if kind in ("finite_number",):
        return TopologyError(path, where, "must be a finite number (not inf or nan)", "give a finite value")
    ctx = err.get("ctx") or {}
    got = err.get("input")
    got_s = f", got {got!r}" if not isinstance(got, dict | list) else ""
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        bound = {"greater_than": "> ", "greater_than_equal": ">= ", "less_than": "< ",
                 "less_than_equal": "<= "}[kind] + str(next(iter(ctx.values()), ""))
        return TopologyError(path, where, f"must be {bound}{got_s}", f"use a value {bound}")
    if kind == "literal_error":
        return TopologyError(path, where, f"must be one of {ctx.get('expected', '')}{got_s}",
                             _did_you_mean(got, re.findall(r"'([^']+)'", str(ctx.get('expected', '')))))
    if kind in ("too_short", "too_long", "tuple_type"):
        return TopologyError(path, where, f"wrong number of items{got_s}: {err['msg']}",
                             "pose = [x, y, theta], offset = [dx, dy], start = [x, y, theta]")
    return TopologyError(path, where, f"{err['msg'].rstrip('.')}{got_s}", "")


def validate_raw(raw: dict, path: str | Path | None = None, text: str | None = None) -> Topology:
    """Validate a raw (already parsed) TOML table into a :class:`Topology`."""
    if isinstance(raw.get("robots"), list):
        for n, r in enumerate(raw["robots"]):
            if not isinstance(r, dict):
                raise TopologyError(path, f"robots[{n}]", "each robot must be a table", "use [[robots]] tables")
    try:
        topo = Topology.model_validate(raw)
    except ValidationError as exc:
        raise _pydantic_error(exc, raw, path, text) from None
    _check_semantics(topo, path, text)
    return topo


def _check_semantics(topo: Topology, path, text) -> None:
    ids = topo.robot_ids
    if not ids:
        raise TopologyError(path, "robots", "no robots", "add [[robots]] tables with id, role, pose")
    seen: set[str] = set()
    for n, rid in enumerate(ids):
        if rid in seen:
            raise TopologyError(path, f"robots[{n}].id", f"duplicate robot id {rid!r}", "give every robot its own id")
        seen.add(rid)
    leaders = [r.id for r in topo.robots if r.role == "leader"]
    if len(leaders) == 0:
        raise TopologyError(path, "robots", "no leader", 'set role = "leader" on exactly one robot')
    if len(leaders) > 1:
        raise TopologyError(path, "robots", f"{len(leaders)} leaders ({', '.join(leaders)})",
                            'exactly one robot may have role = "leader"')
    if not topo.follower_ids:
        raise TopologyError(path, "robots", "no followers", 'add robots with role = "follower"')
    for r in topo.robots:
        if r.role == "leader" and r.offset != (0.0, 0.0):
            raise TopologyError(path, f"robots (id {r.id!r}).offset", "the leader's offset must be [0, 0]",
                                "remove offset from the leader")
    # edges
    edges: list[tuple[str, str]] = []
    for n, e in enumerate(topo.graph.edges):
        line = _find_edge_line(text, e)
        where = f"graph.edges[{n}]" + (f" (line {line})" if line else "")
        try:
            src, dst = parse_edge(e)
        except ValueError as exc:
            raise TopologyError(path, where, str(exc), 'write edges as "R0->R1"') from None
        for end in (src, dst):
            if end not in seen:
                raise TopologyError(path, where, f"edge {e!r} names unknown robot {end!r}",
                                    _did_you_mean(end, ids) or f"known robots: {', '.join(ids)}")
        if src == dst:
            raise TopologyError(path, where, f"self-loop {e!r}", "remove it (a_ii = 0)")
        if dst == topo.leader_id:
            raise TopologyError(path, where, f"edge {e!r} points into the leader",
                                "the leader listens to no one; remove the edge")
        edges.append((src, dst))
    if topo.estimator.kind != "centralized":
        missing = graphs.unreachable_from(topo.leader_id, edges, ids)
        if missing:
            raise TopologyError(
                path, "graph.edges",
                f"no directed spanning tree rooted at the leader {topo.leader_id!r}: "
                f"unreachable followers {', '.join(missing)}",
                f"add an edge into each of them from a robot the leader reaches, e.g. \"{topo.leader_id}->{missing[0]}\"",
            )
    if topo.estimator.kind == "consensus":
        nb = graphs.in_neighbours(edges, ids)
        lonely = [f for f in topo.follower_ids if not nb[f]]
        if lonely:
            raise TopologyError(path, "graph.edges", f"followers without neighbours: {', '.join(lonely)}",
                                "consensus needs at least one in-neighbour per follower")
    _check_reference(topo.reference, path, text)


def _find_edge_line(text: str | None, edge: str) -> int | None:
    if not text:
        return None
    i = text.find(f'"{edge}"')
    return text.count("\n", 0, i) + 1 if i >= 0 else None


_SHAPE_KEYS = {
    "expr": ("v", "omega"),
    "line": ("speed",),
    "circle": ("speed", "radius"),
    "sinusoid": ("speed", "amplitude", "frequency"),
    "figure-eight": ("size", "period"),
}


def _check_reference(ref: ReferenceSection, path, text) -> None:
    for key in _SHAPE_KEYS[ref.shape]:
        if getattr(ref, key) is None:
            raise TopologyError(path, f"reference.{key}", f"shape {ref.shape!r} needs {key!r}",
                                f"add {key} = … under [reference]")
    if ref.shape != "expr":
        return
    for key in ("v", "omega"):
        value = getattr(ref, key)
        line = _find_line(text, key)
        where = f"reference.{key}" + (f" (line {line})" if line else "")
        try:
            fn = compile_expr(str(value))
        except ExprError as exc:
            raise TopologyError(path, where, f"bad expression: {exc}",
                                "use t, numbers, + - * / ** and math functions such as cos(t)") from None
        for t in (0.0, 0.5, 1.0, 10.0):
            try:
                val = fn(t)
            except (ValueError, ZeroDivisionError, OverflowError) as exc:
                raise TopologyError(path, where, f"expression fails at t = {t}: {exc}",
                                    "make it defined for every t ≥ 0") from None
            if not math.isfinite(val):
                raise TopologyError(path, where, f"expression is not finite at t = {t}",
                                    "make it finite for every t ≥ 0")

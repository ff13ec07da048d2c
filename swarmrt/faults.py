"""Fault specifications: what goes wrong in a run, when, and on which links or robots.

Faults are declared in a topology as ``[[faults]]`` tables, or on the command line as
``--fault 'KIND key=value …'`` with the same keys. A command-line value is read as a TOML value
(``ms=100``, ``restart=true``, ``magnitude=[0.5, 1.0]``); a bare word that is not TOML is a
string (``links=*``, ``links=R1->R2``, ``to=ring``), and a bracketed list of bare words is a list
of strings (``links=[R1->R2, R2->R3]``).

Kinds (times in simulation seconds; a message belongs to the time it was *published*):

================  ==========================================================================
``delay``         ``links``, ``start``, ``end``, ``ms``, ``jitter_ms``, ``reorder``: every message
                  published in [start, end) arrives ``ms`` (± uniform ``jitter_ms``) later. Order
                  on a link is kept unless ``reorder = true``.
``loss``          ``links``, ``start``, ``end``, ``mode`` = ``"bernoulli"`` (``rate``) or
                  ``"gilbert-elliott"`` (``p_gb``, ``p_bg`` transition probabilities per message,
                  ``loss_good`` = 0, ``loss_bad`` = 1 loss probabilities in each state).
``link_down``     ``links``, ``at``, optional ``end``: the links drop everything from ``at``
                  (until ``end``, or a later ``link_up``).
``link_up``       ``links``, ``at``: the links carry messages again.
``topology``      ``at``, ``to``: from ``at`` the links that exist are the edge set ``to`` — the
                  name of a ``[graph.sets]`` entry, ``"graph"`` for ``[graph] edges``, or an
                  inline list of edges.
``crash``         ``robot``, ``at``, ``restart``, ``restart_after`` [s]: kill the robot's process
                  (applied by ``swarmrt up``; parsed and validated here).
``chaos``         ``rate`` (crashes per minute of simulation time: a number or ``"N/min"``,
                  ``"N/s"``, ``"N/h"``) or ``every`` [s] (the mean interval), ``mode`` =
                  ``"poisson"`` (default; exponential intervals) or ``"periodic"`` (every
                  interval, each time ± uniform ``jitter`` s), ``robots`` (``"*"`` = every
                  follower, or a list), ``leader`` (true: the leader may be a victim too),
                  ``start``, ``end``, ``restart`` (default true), ``restart_after`` [s]: random
                  crashes, expanded from the seed into ``crash`` faults (:mod:`swarmrt.chaos`).
``stall``         ``robot`` (an id, or ``plant``: ``'stall plant ms=300 at=20'``), ``ms``,
                  ``at``, optional ``every`` [s] (again every S s, until ``end`` or the run's
                  end) and ``jitter_ms`` (each stall's length drawn uniformly in
                  ms ± jitter_ms, seeded): the process does not step for that long — a robot
                  skips its steps (lockstep: it repeats its last estimate and command, marked
                  held, and the plant's ``cmd_vel`` watchdog stops it once the command is
                  ``[sim] cmd_timeout_ticks`` old; real time: the process really sleeps); the
                  plant process sleeps (real time: its clock slips; lockstep: the run waits and
                  the record is unchanged).
``impulse``       ``robot``, ``at`` (a time or a list), ``dx``, ``dy`` [m], ``dtheta`` [rad]:
                  the plant moves the robot instantly.
``lateral``       ``robots`` (``"*"`` = every follower, an id, or a list), ``at`` (a time or a
                  list), ``magnitude`` (``[lo, hi]`` m, default [0.5, 1.0], or one number): the
                  plant moves each robot sideways, perpendicular to its heading, by a seeded
                  random magnitude in [lo, hi] and a seeded random side.
================  ==========================================================================

``links`` is ``"*"`` (every link that exists at the time), one edge ``"A->B"`` or a list of
edges; ``delay`` and ``loss`` default to ``"*"``, ``link_down``/``link_up`` must name it. ``end``
omitted = until the run ends. Time t maps to the first tick at or after it,
``ceil(t / dt)`` (see :func:`tick_of`).

Named edge sets for ``topology`` faults live in the topology file::

    [graph]
    edges = ["R0->R1", "R1->R2", "R2->R3"]       # the edge set at t = 0 (name "graph")
    [graph.sets]
    star = ["R0->R1", "R0->R2", "R0->R3"]

Every edge any set (or an inline ``to``) names is a *potential* link: a robot subscribes to all
its potential in-neighbours, and the link filter (:mod:`swarmrt.linkfault`) decides which links
exist at each tick. Validation (:func:`check_faults`) rejects unknown robots, links and sets;
:func:`fault_warnings` runs the spanning-tree check on every edge set the schedule can produce
(after each switch, ``link_down`` and ``link_up``) and names when and which followers the leader
no longer reaches — a warning, not an error, because that is an experiment one may want to run.

This module is pure: no I/O, no randomness (the seeded parts are :mod:`swarmrt.linkfault` and
:mod:`swarmrt.disturbance`, both built on :func:`rng_for`).
"""

from __future__ import annotations

import difflib
import hashlib
import math
import re
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    Strict,
    ValidationError,
    model_validator,
)

from swarmrt.control import graph as graphs

if TYPE_CHECKING:
    import numpy as np

    from swarmrt.topology import Topology

Edge = tuple[str, str]

_EDGE = re.compile(r"^\s*([^\s\->]+)\s*->\s*([^\s\->]+)\s*$")
#: name of the edge set ``[graph] edges`` in ``topology`` faults
GRAPH_SET = "graph"


class FaultError(ValueError):
    """A fault that cannot run: ``where`` (e.g. ``faults[2]`` or ``--fault '…'``), problem, fix."""

    def __init__(self, where: str, problem: str, fix: str = "", index: int | None = None):
        self.where = where
        self.problem = problem
        self.fix = fix
        self.index = index
        super().__init__(f"{where}: {problem}" + (f" — fix: {fix}" if fix else ""))


# ----------------------------------------------------------------------------------------------
# value types


def _edge_text(text: str) -> str:
    m = _EDGE.match(text)
    if not m:
        raise ValueError(f'link {text!r} is not "*" or of the form "A->B"')
    return f"{m.group(1)}->{m.group(2)}"


def _norm_links(v: Any) -> Any:
    """``"*"`` stays ``"*"``; an edge or a list of edges becomes a tuple of ``"A->B"`` strings."""
    if isinstance(v, str):
        return "*" if v.strip() == "*" else (_edge_text(v),)
    if isinstance(v, list | tuple):
        if not v:
            raise ValueError('empty list of links; give "*", "A->B" or a list of edges')
        out = []
        for item in v:
            if not isinstance(item, str):
                raise ValueError(f"link {item!r} is not a string \"A->B\"")
            if item.strip() == "*":
                return "*"
            out.append(_edge_text(item))
        return tuple(out)
    raise ValueError(f'links must be "*", "A->B" or a list of edges, got {v!r}')


def _as_tuple(v: Any) -> Any:
    return tuple(v) if isinstance(v, list | tuple) else (v,)


def _norm_robots(v: Any) -> Any:
    if isinstance(v, str):
        return "*" if v.strip() == "*" else (v.strip(),)
    if isinstance(v, list | tuple):
        if not v:
            raise ValueError('empty list of robots; give "*", an id or a list of ids')
        return tuple(v)
    raise ValueError(f'robots must be "*", an id or a list of ids, got {v!r}')


def _norm_magnitude(v: Any) -> Any:
    if isinstance(v, list | tuple):
        if len(v) != 2:
            raise ValueError(f"magnitude must be one number or [lo, hi], got {list(v)!r}")
        return tuple(v)
    return (v, v)


# Numbers are strict, as in the topology: ints and floats are accepted, strings and booleans not.
Real = Annotated[float, Strict()]
NonNeg = Annotated[float, Strict(), Field(ge=0.0)]
Prob = Annotated[float, Strict(), Field(ge=0.0, le=1.0)]
Flag = Annotated[bool, Strict()]
Links = Annotated[str | tuple[str, ...], BeforeValidator(_norm_links)]
Times = Annotated[tuple[NonNeg, ...], BeforeValidator(_as_tuple), Field(min_length=1)]
Robots = Annotated[str | tuple[str, ...], BeforeValidator(_norm_robots)]


class _Fault(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class _Window(_Fault):
    """Faults with a time window [start, end) in simulation seconds (end None = to the end)."""

    start: NonNeg = 0.0
    end: NonNeg | None = None

    @model_validator(mode="after")
    def _window(self) -> _Window:
        if self.end is not None and self.end <= self.start:
            raise ValueError(f"end ({self.end:g}) must be after start ({self.start:g})")
        return self


class DelayFault(_Window):
    """Fixed delay ``ms`` plus uniform jitter in [−jitter_ms, +jitter_ms] (total clipped at 0)."""

    kind: Literal["delay"]
    links: Links = "*"
    ms: NonNeg
    jitter_ms: NonNeg = 0.0
    reorder: Flag = False


class LossFault(_Window):
    """Bernoulli loss (``rate``) or the two-state Gilbert–Elliott burst model."""

    kind: Literal["loss"]
    links: Links = "*"
    mode: Literal["bernoulli", "gilbert-elliott"] = "bernoulli"
    rate: Prob | None = None
    p_gb: Prob | None = None
    p_bg: Prob | None = None
    loss_good: Prob | None = None
    loss_bad: Prob | None = None

    @model_validator(mode="after")
    def _mode_keys(self) -> LossFault:
        ge_keys = ("p_gb", "p_bg", "loss_good", "loss_bad")
        if self.mode == "bernoulli":
            extra = [k for k in ge_keys if getattr(self, k) is not None]
            if extra:
                verb = "is" if len(extra) == 1 else "are"
                raise ValueError(f"{', '.join(extra)} {verb} for mode gilbert-elliott; "
                                 "mode bernoulli takes only rate")
            if self.rate is None:
                raise ValueError("mode bernoulli needs rate (the loss probability, 0…1)")
        else:
            if self.rate is not None:
                raise ValueError("rate belongs to mode bernoulli; gilbert-elliott takes "
                                 "p_gb, p_bg, loss_good, loss_bad")
            missing = [k for k in ("p_gb", "p_bg") if getattr(self, k) is None]
            if missing:
                raise ValueError(f"mode gilbert-elliott needs {' and '.join(missing)} "
                                 "(per-message transition probabilities good→bad, bad→good)")
        return self

    @property
    def ge(self) -> tuple[float, float, float, float]:
        """(p_gb, p_bg, loss_good, loss_bad) with the defaults loss_good = 0, loss_bad = 1."""
        return (self.p_gb or 0.0, self.p_bg or 0.0,
                0.0 if self.loss_good is None else self.loss_good,
                1.0 if self.loss_bad is None else self.loss_bad)


class LinkDownFault(_Fault):
    """The links drop every message published from ``at`` (until ``end`` or a ``link_up``)."""

    kind: Literal["link_down"]
    links: Links
    at: NonNeg
    end: NonNeg | None = None

    @model_validator(mode="after")
    def _window(self) -> LinkDownFault:
        if self.end is not None and self.end <= self.at:
            raise ValueError(f"end ({self.end:g}) must be after at ({self.at:g})")
        return self


class LinkUpFault(_Fault):
    """The links carry messages again from ``at``."""

    kind: Literal["link_up"]
    links: Links
    at: NonNeg


class TopologyFault(_Fault):
    """From ``at`` the existing links are the edge set ``to`` (a set name or a list of edges)."""

    kind: Literal["topology"]
    at: NonNeg
    to: str | tuple[str, ...]

    @model_validator(mode="before")
    @classmethod
    def _to(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("to"), list | tuple):
            to = data["to"]
            if not to:
                raise ValueError("to = [] is an empty edge set; name a set or list edges")
            data = {**data, "to": tuple(_edge_text(str(e)) for e in to)}
        return data


class CrashFault(_Fault):
    """Kill a robot's process at ``at``; ``restart`` starts it again after ``restart_after`` s.

    Applied by ``swarmrt up`` (the supervisor); the in-process simulator refuses it.
    """

    kind: Literal["crash"]
    robot: str
    at: NonNeg
    restart: Flag = False
    restart_after: NonNeg = 0.0


class StallFault(_Fault):
    """``robot`` (an id, or ``"plant"``) does not step for ``ms`` from ``at`` (and every
    ``every`` s after, until ``end``); each length is ms ± uniform ``jitter_ms``, seeded
    (:func:`stall_windows`)."""

    kind: Literal["stall"]
    robot: str
    ms: Annotated[float, Strict(), Field(gt=0.0)]
    at: NonNeg
    every: Annotated[float, Strict(), Field(gt=0.0)] | None = None
    end: NonNeg | None = None
    jitter_ms: NonNeg = 0.0

    @model_validator(mode="after")
    def _window(self) -> StallFault:
        if self.end is not None and self.end <= self.at:
            raise ValueError(f"end ({self.end:g}) must be after at ({self.at:g})")
        if self.jitter_ms >= self.ms:
            raise ValueError(f"jitter_ms ({self.jitter_ms:g}) must be below ms ({self.ms:g})")
        if self.every is not None and self.every * 1e3 <= self.ms + self.jitter_ms:
            raise ValueError(f"every ({self.every:g} s) must be longer than a stall "
                             f"({self.ms + self.jitter_ms:g} ms at most)")
        return self


def _norm_rate(v: Any) -> Any:
    """Crashes per minute: a number, or ``"N/min"``, ``"N/s"``, ``"N/h"`` (e.g. ``rate=1/min``)."""
    if isinstance(v, str):
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*/\s*(s|min|h)\s*", v)
        if not m:
            raise ValueError(f'rate {v!r} is not a number (per minute) or "N/min", "N/s", "N/h"')
        return float(m.group(1)) * {"s": 60.0, "min": 1.0, "h": 1.0 / 60.0}[m.group(2)]
    return v


class ChaosFault(_Window):
    """Random crashes of robot processes in [start, end), seeded (see :mod:`swarmrt.chaos`).

    ``rate`` crashes per minute of simulation time, or ``every`` seconds on average (give one).
    ``mode = "poisson"``: exponential intervals of mean 60 / rate s; ``"periodic"``: a crash at
    start + i·interval (i = 1, 2, …), each moved by a uniform ±``jitter`` s (jitter ≤ interval/2,
    so the order is kept). Victims are drawn uniformly from ``robots`` (``"*"`` = every
    follower, plus the leader when ``leader = true``); with ``restart = false`` each robot dies
    at most once. ``restart_after``: seconds of wall time before the robot is started again.
    """

    kind: Literal["chaos"]
    rate: Annotated[float, Strict(), Field(gt=0.0), BeforeValidator(_norm_rate)] | None = None
    every: Annotated[float, Strict(), Field(gt=0.0)] | None = None
    mode: Literal["poisson", "periodic"] = "poisson"
    jitter: NonNeg = 0.0
    robots: Robots = "*"
    leader: Flag = False
    restart: Flag = True
    restart_after: NonNeg = 0.0

    @model_validator(mode="after")
    def _interval(self) -> ChaosFault:
        if (self.rate is None) == (self.every is None):
            raise ValueError("give exactly one of rate (crashes per minute, e.g. rate=1/min) "
                             "or every (the mean interval in s)")
        if self.jitter and self.mode != "periodic":
            raise ValueError("jitter belongs to mode periodic (poisson intervals are random)")
        if self.jitter > self.interval / 2:
            raise ValueError(f"jitter ({self.jitter:g} s) must be at most half the interval "
                             f"({self.interval:g} s)")
        return self

    @property
    def interval(self) -> float:
        """The mean time between crashes [s of simulation time]."""
        return self.every if self.every is not None else 60.0 / (self.rate or 1.0)


class ImpulseFault(_Fault):
    """Displace ``robot`` by (dx, dy) [m, world frame] and dθ [rad] at each time in ``at``."""

    kind: Literal["impulse"]
    robot: str
    at: Times
    dx: Real = 0.0
    dy: Real = 0.0
    dtheta: Real = 0.0


class LateralFault(_Fault):
    """Push robots sideways (perpendicular to their heading) by a seeded random amount.

    ``robots = "*"`` means every follower; ``magnitude`` = [lo, hi] in m (uniform), the side
    (left or right of the heading) is a seeded coin flip, per robot and per time.
    """

    kind: Literal["lateral"]
    robots: Robots = "*"
    at: Times
    magnitude: Annotated[tuple[NonNeg, NonNeg], BeforeValidator(_norm_magnitude)] = (0.5, 1.0)

    @model_validator(mode="after")
    def _range(self) -> LateralFault:
        lo, hi = self.magnitude
        if lo > hi:
            raise ValueError(f"magnitude [lo, hi] needs lo ≤ hi, got [{lo:g}, {hi:g}]")
        return self


FaultSpec = Annotated[
    DelayFault | LossFault | LinkDownFault | LinkUpFault | TopologyFault | CrashFault
    | ChaosFault | ImpulseFault | LateralFault | StallFault,
    Field(discriminator="kind"),
]

KINDS: dict[str, type[_Fault]] = {
    "delay": DelayFault,
    "loss": LossFault,
    "link_down": LinkDownFault,
    "link_up": LinkUpFault,
    "topology": TopologyFault,
    "crash": CrashFault,
    "chaos": ChaosFault,
    "impulse": ImpulseFault,
    "lateral": LateralFault,
    "stall": StallFault,
}
NETWORK_KINDS = ("delay", "loss", "link_down", "link_up", "topology")
PLANT_KINDS = ("impulse", "lateral")
PROCESS_KINDS = ("crash", "chaos")


# ----------------------------------------------------------------------------------------------
# parsing


def _did_you_mean(word: str, options: Iterable[str]) -> str:
    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f"did you mean {close[0]!r}?" if close else ""


def split_top_level(text: str, sep: str) -> list[str]:
    """Split at ``sep`` (a comma, or whitespace for ``" "``) outside brackets and quotes."""
    out, buf, depth, quote = [], [], 0, ""
    for ch in text:
        if quote:
            buf.append(ch)
            if ch == quote:
                quote = ""
            continue
        if ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth = max(0, depth - 1)
        if depth == 0 and (ch.isspace() if sep == " " else ch == sep):
            out.append("".join(buf))
            buf = []
            continue
        buf.append(ch)
    out.append("".join(buf))
    return [s.strip() for s in out if s.strip()]


def parse_value(text: str) -> Any:
    """A command-line value: a TOML value, else a list of bare words ``[a, b]``, else a string."""
    text = text.strip()
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        pass
    if len(text) >= 2 and text[0] == "[" and text[-1] == "]":
        return [parse_value(item) for item in split_top_level(text[1:-1], ",")]
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
        return text[1:-1]
    return text


def parse_fault_string(text: str) -> dict[str, Any]:
    """``'KIND key=value …'`` → the raw table ``{"kind": KIND, key: value, …}`` (not validated)."""
    where = f"--fault {' '.join(text.split())!r}"
    tokens = split_top_level(text, " ")
    if not tokens:
        raise FaultError(where, "empty fault",
                         "write 'KIND key=value …', e.g. 'loss links=* rate=0.3'")
    kind, rest = tokens[0], tokens[1:]
    if "=" in kind:
        k, _, v = kind.partition("=")
        if k.strip() != "kind":
            raise FaultError(where, "the first word must be the fault kind",
                             f"start with one of {', '.join(KINDS)}, e.g. 'delay links=* ms=100'")
        kind = v.strip()
    table: dict[str, Any] = {"kind": kind}
    for tok in rest:
        if kind == "stall" and tok == "plant" and "robot" not in table:
            table["robot"] = "plant"  # 'stall plant ms=300 at=20'
            continue
        key, sep, value = tok.partition("=")
        key = key.strip()
        if not sep or not key or not value.strip():
            raise FaultError(where, f"{tok!r} is not key=value",
                             "write key=value without spaces around '=' (quote values with spaces)")
        if key in table:
            raise FaultError(where, f"key {key!r} given twice", "give each key once")
        table[key] = parse_value(value)
    return table


def _one_line(s: str) -> str:
    return " ".join(str(s).split())


def validate_fault(table: Any, where: str) -> _Fault:
    """One raw table → its typed spec, or :class:`FaultError` with a one-line message."""
    if not isinstance(table, dict):
        raise FaultError(where, "each fault must be a table", "use [[faults]] tables with kind = …")
    kind = table.get("kind")
    if kind is None:
        raise FaultError(where, "missing key 'kind'", f"add kind = one of {', '.join(KINDS)}")
    model = KINDS.get(str(kind))
    if model is None:
        raise FaultError(where, f"unknown fault kind {kind!r}",
                         _did_you_mean(str(kind), KINDS) or f"use one of {', '.join(KINDS)}")
    where = f"{where} ({kind})" if f"({kind})" not in where else where
    try:
        return model.model_validate(table)
    except ValidationError as exc:
        raise _fault_error(exc, model, where) from None


def _fault_error(exc: ValidationError, model: type[_Fault], where: str) -> FaultError:
    errors = exc.errors()
    # an unknown key first: a misspelt key also shows up as "missing required key"
    err = next((e for e in errors if e["type"] == "extra_forbidden"), errors[0])
    loc = [p for p in err["loc"] if isinstance(p, str)]
    key = loc[0] if loc else ""
    kind = err["type"]
    got = err.get("input")
    got_s = f", got {got!r}" if not isinstance(got, dict) else ""
    keys = [k for k in model.model_fields if k != "kind"]
    if kind == "extra_forbidden":
        return FaultError(where, f"unknown key {key!r}",
                          _did_you_mean(key, keys) or f"known keys: {', '.join(keys)}")
    if kind == "missing":
        return FaultError(where, f"missing required key {key!r}", f"add {key}=…")
    ctx = err.get("ctx") or {}
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        bound = {"greater_than": "> ", "greater_than_equal": ">= ", "less_than": "< ",
                 "less_than_equal": "<= "}[kind] + str(next(iter(ctx.values()), ""))
        return FaultError(where, f"{key} must be {bound}{got_s}", f"use a value {bound}")
    if kind == "literal_error":
        opts = re.findall(r"'([^']+)'", str(ctx.get("expected", "")))
        return FaultError(where, f"{key} must be one of {', '.join(opts)}{got_s}",
                          _did_you_mean(str(got), opts))
    if kind == "too_short":
        return FaultError(where, f"{key} must list at least one value", f"e.g. {key}=[20, 25]")
    if kind == "finite_number":
        return FaultError(where, f"{key} must be a finite number", "give a finite value")
    msg = _one_line(err["msg"]).removeprefix("Value error, ").rstrip(".")
    from swarmrt.topology import _EXPECTED  # the same words as the topology's errors

    if kind in _EXPECTED:
        expected = _EXPECTED[kind]
        example = {"a number": f"{key}=0.3", "an integer": f"{key}=2",
                   "true or false": f"{key}=true"}.get(expected, "")
        return FaultError(where, f"{key} must be {expected}{got_s}",
                          f"write it without quotes, e.g. {example}" if example else "")
    prefix = f"{key}: " if key else ""
    return FaultError(where, prefix + msg, "")


def parse_fault_tables(tables: Any) -> list[_Fault]:
    """The topology's ``faults`` array → typed specs (errors name ``faults[n]``)."""
    if not isinstance(tables, list):
        raise FaultError("faults", "must be an array of tables", "use [[faults]] tables")
    out = []
    for n, t in enumerate(tables):
        if isinstance(t, _Fault):
            out.append(t)
            continue
        try:
            out.append(validate_fault(t, f"faults[{n}]"))
        except FaultError as exc:
            exc.index = n
            raise
    return out


# ----------------------------------------------------------------------------------------------
# time, edges, and the network timeline


#: the ``robot`` of a ``stall`` fault that stalls the plant process
PLANT = "plant"


def stall_windows(topology: Topology, who: str) -> list[tuple[int, int, float]]:
    """Every stall of ``who`` (a robot id or :data:`PLANT`), in order: (first tick, ticks,
    seconds). A stall of length L s starting at time t covers ticks tick_of(t) … +
    max(1, round(L / dt)) − 1. With ``jitter_ms`` each length is drawn from the stream
    ``rng_for(seed, "stall", n, i)`` (fault index n, occurrence i): the same seed, the same
    stalls, in sim and in every process of ``up``."""
    dt, duration = topology.sim.dt, topology.sim.duration
    out: list[tuple[int, int, float]] = []
    for n, f in enumerate(topology.faults):
        if not isinstance(f, StallFault) or f.robot != who:
            continue
        end = duration if f.end is None else min(f.end, duration)
        t, i = f.at, 0
        while t <= end:
            ms = f.ms
            if f.jitter_ms:
                ms += float(rng_for(topology.sim.seed, "stall", n, i).uniform(-f.jitter_ms,
                                                                               f.jitter_ms))
            out.append((tick_of(t, dt), max(1, round(ms / 1e3 / dt)), ms / 1e3))
            if f.every is None:
                break
            i += 1
            t = f.at + i * f.every
    out.sort()
    return out


def tick_of(t: float, dt: float) -> int:
    """The first tick at or after time t: ``ceil(t / dt)`` (a 1e-6-tick tolerance for rounding)."""
    return max(0, math.ceil(t / dt - 1e-6))


def parse_edge(text: str) -> Edge:
    m = _EDGE.match(text)
    if not m:
        raise ValueError(f"edge {text!r} is not of the form \"A->B\"")
    return m.group(1), m.group(2)


def edge_str(e: Edge) -> str:
    return f"{e[0]}->{e[1]}"


def edge_sets(topology: Topology) -> dict[str, list[Edge]]:
    """Every named edge set: ``"graph"`` (= ``[graph] edges``) and each ``[graph.sets]`` entry."""
    sets = {GRAPH_SET: topology.effective_edges()}
    if topology.estimator.kind == "centralized":
        return sets  # the centralized baseline reads the leader directly; no graph to switch
    for name, edges in topology.graph.sets.items():
        sets[name] = [parse_edge(e) for e in edges]
    return sets


def _switch_edges(topology: Topology, f: TopologyFault) -> tuple[str, list[Edge]]:
    if isinstance(f.to, str):
        return f.to, edge_sets(topology)[f.to]
    return "inline", [parse_edge(e) for e in f.to]


def potential_edges(topology: Topology) -> list[Edge]:
    """Every link that can exist during the run: ``[graph] edges``, every set, inline switches.

    A robot host subscribes to its in-neighbours over these links (the link filter drops the
    messages of links that do not exist at the time). Without sets and switches this is exactly
    :meth:`Topology.effective_edges`.
    """
    out: list[Edge] = []
    seen: set[Edge] = set()
    groups = list(edge_sets(topology).values())
    groups += [_switch_edges(topology, f)[1] for f in topology.faults
               if isinstance(f, TopologyFault)]
    for group in groups:
        for e in group:
            if e not in seen:
                seen.add(e)
                out.append(e)
    return out


def select_links(sel: str | tuple[str, ...], universe: Sequence[Edge]) -> list[Edge]:
    """The links a selector names (``"*"`` = every potential link)."""
    if sel == "*":
        return list(universe)
    return [parse_edge(e) for e in sel]


@dataclass(frozen=True, slots=True)
class Switch:
    """A topology switch: from ``tick`` (time ``t``) the existing links are ``edges``."""

    tick: int
    t: float
    name: str
    edges: tuple[Edge, ...]


@dataclass(frozen=True, slots=True)
class LinkEvent:
    """``link_down`` / ``link_up`` of ``links`` from ``tick``."""

    tick: int
    t: float
    kind: Literal["link_down", "link_up"]
    links: tuple[Edge, ...]


@dataclass(frozen=True)
class NetworkTimeline:
    """The deterministic part of the network schedule: which links exist and which are down.

    ``switches[0]`` is the initial edge set (tick 0, name ``"graph"``). Events at the same tick
    apply in file order (``[[faults]]`` first, then ``--fault`` options).
    """

    universe: tuple[Edge, ...]
    switches: tuple[Switch, ...]
    events: tuple[LinkEvent, ...]

    def change_ticks(self) -> list[int]:
        return sorted({s.tick for s in self.switches} | {e.tick for e in self.events})

    def epoch(self, k: int) -> int:
        """Index of the edge set in force at tick k (0 before the first switch)."""
        n = 0
        for i, s in enumerate(self.switches):
            if s.tick <= k:
                n = i
        return n

    def state_at(self, k: int) -> tuple[frozenset[Edge], frozenset[Edge]]:
        """(links that exist, links that are down) at tick k, after every event at k."""
        existing = frozenset(self.switches[self.epoch(k)].edges)
        down: set[Edge] = set()
        for ev in self.events:
            if ev.tick <= k:
                if ev.kind == "link_down":
                    down.update(ev.links)
                else:
                    down.difference_update(ev.links)
        return existing, frozenset(down)

    def usable_at(self, k: int) -> list[Edge]:
        existing, down = self.state_at(k)
        return [e for e in self.universe if e in existing and e not in down]


def network_timeline(topology: Topology) -> NetworkTimeline:
    dt = topology.sim.dt
    universe = potential_edges(topology)
    switches = [Switch(0, 0.0, GRAPH_SET, tuple(topology.effective_edges()))]
    tops = [(tick_of(f.at, dt), n, f) for n, f in enumerate(topology.faults)
            if isinstance(f, TopologyFault)]
    for tick, _, f in sorted(tops, key=lambda x: (x[0], x[1])):
        name, edges = _switch_edges(topology, f)
        switches.append(Switch(tick, tick * dt, name, tuple(edges)))
    events: list[tuple[int, int, LinkEvent]] = []
    for n, f in enumerate(topology.faults):
        if isinstance(f, LinkDownFault | LinkUpFault):
            links = tuple(select_links(f.links, universe))
            tick = tick_of(f.at, dt)
            events.append((tick, n, LinkEvent(tick, tick * dt, f.kind, links)))
            if isinstance(f, LinkDownFault) and f.end is not None:
                t_up = tick_of(f.end, dt)
                events.append((t_up, n, LinkEvent(t_up, t_up * dt, "link_up", links)))
    events.sort(key=lambda x: (x[0], x[1]))
    return NetworkTimeline(tuple(universe), tuple(switches), tuple(e for _, _, e in events))


# ----------------------------------------------------------------------------------------------
# validation against the topology


def check_faults(topology: Topology) -> None:
    """Semantic checks of ``topology.faults`` and ``[graph.sets]``: unknown robots, links, sets.

    Raises :class:`FaultError` (``where`` names the fault, ``index`` its position).
    """
    ids = topology.robot_ids
    idset = set(ids)
    leader = topology.leader_id
    for name, edges in topology.graph.sets.items():
        where = f"graph.sets.{name}"
        if name == GRAPH_SET:
            raise FaultError(where, f"the set name {GRAPH_SET!r} is reserved for [graph] edges",
                             "choose another name")
        _check_edge_list(edges, where, ids, leader)
    sets = edge_sets(topology)
    centralized = topology.estimator.kind == "centralized"
    # edge sets first: the potential links (needed by the link checks) are built from them
    for n, f in enumerate(topology.faults):
        if not isinstance(f, TopologyFault):
            continue
        where = f"faults[{n}] ({f.kind})"
        if centralized:
            raise FaultError(
                where, "estimator.kind = \"centralized\" reads the leader directly; "
                "it has no graph to switch", "remove the topology fault", index=n)
        if isinstance(f.to, str):
            if f.to not in sets:
                raise FaultError(
                    where, f"unknown edge set {f.to!r}",
                    _did_you_mean(f.to, sets)
                    or f"declare it under [graph.sets]; known: {', '.join(sets)}", index=n)
        else:
            try:
                _check_edge_list(list(f.to), f"{where}.to", ids, leader)
            except FaultError as exc:
                exc.index = n
                raise
    universe = potential_edges(topology)
    uset = set(universe)
    for n, f in enumerate(topology.faults):
        where = f"faults[{n}] ({f.kind})"
        links = getattr(f, "links", "*")
        for e in () if links == "*" else links:
            src, dst = parse_edge(e)
            for end in (src, dst):
                if end not in idset:
                    raise FaultError(
                        where, f"link {e!r} names unknown robot {end!r}",
                        _did_you_mean(end, ids) or f"known robots: {', '.join(ids)}", index=n)
            if (src, dst) not in uset:
                known = ", ".join(edge_str(x) for x in universe)
                raise FaultError(
                    where, f"link {e!r} is in no edge set, it never carries messages",
                    f"use one of {known} or \"*\"", index=n)
        robots: Iterable[str] = ()
        if isinstance(f, CrashFault | ImpulseFault) or (
                isinstance(f, StallFault) and f.robot != PLANT):
            robots = (f.robot,)
        elif isinstance(f, LateralFault | ChaosFault) and f.robots != "*":
            robots = f.robots
        for r in robots:
            if r not in idset:
                raise FaultError(where, f"unknown robot {r!r}",
                                 _did_you_mean(r, ids) or f"known robots: {', '.join(ids)}",
                                 index=n)
        if isinstance(f, ChaosFault):
            if f.robots != "*" and leader in f.robots and not f.leader:
                raise FaultError(where, f"{leader} is the leader; chaos spares it unless told",
                                 f"add leader=true to crash it, or leave {leader} out", index=n)
            if f.robots == "*" and len(ids) == 1 and not f.leader:
                raise FaultError(where, "no follower to crash", "add leader=true", index=n)


def _check_edge_list(edges: Sequence[str], where: str, ids: Sequence[str], leader: str) -> None:
    for m, e in enumerate(edges):
        w = f"{where}[{m}]"
        try:
            src, dst = parse_edge(e)
        except ValueError as exc:
            raise FaultError(w, str(exc), 'write edges as "R0->R1"') from None
        for end in (src, dst):
            if end not in ids:
                raise FaultError(w, f"edge {e!r} names unknown robot {end!r}",
                                 _did_you_mean(end, ids) or f"known robots: {', '.join(ids)}")
        if src == dst:
            raise FaultError(w, f"self-loop {e!r}", "remove it (a_ii = 0)")
        if dst == leader:
            raise FaultError(w, f"edge {e!r} points into the leader",
                             "the leader listens to no one; remove the edge")


def fault_warnings(topology: Topology) -> list[str]:
    """One-line warnings: edge sets the schedule produces without a spanning tree, and faults
    that never take effect because they start after the run ends."""
    out: list[str] = []
    dt, duration = topology.sim.dt, topology.sim.duration
    tl = network_timeline(topology)
    leader, ids = topology.leader_id, topology.robot_ids
    changes = [k for k in tl.change_ticks() if k <= topology.ticks]
    spans: list[tuple[int, list[str]]] = []  # (first tick, followers the leader does not reach)
    for k in changes:
        missing = graphs.unreachable_from(leader, tl.usable_at(k), ids)
        if not spans or spans[-1][1] != missing:
            spans.append((k, missing))
    for i, (k, missing) in enumerate(spans):
        if not missing or (k == 0 and len(changes) == 1):
            continue  # the initial graph alone is checked (as an error) by the topology itself
        what = [f"topology → {s.name}" for s in tl.switches if s.tick == k and s.tick > 0]
        what += [f"{e.kind} {', '.join(edge_str(x) for x in e.links)}"
                 for e in tl.events if e.tick == k]
        until = f"t = {spans[i + 1][0] * dt:g} s" if i + 1 < len(spans) else "the end of the run"
        out.append(
            f"faults: from t = {k * dt:g} s ({'; '.join(what) or 'start'}) to {until} the leader "
            f"{leader} has no path to {', '.join(missing)} (no directed spanning tree)"
        )
    for n, f in enumerate(topology.faults):
        t0 = getattr(f, "start", None)
        if t0 is None:
            at = getattr(f, "at", None)
            t0 = min(at) if isinstance(at, tuple) else at
        if t0 is not None and tick_of(t0, dt) > topology.ticks:
            out.append(f"faults[{n}] ({f.kind}): starts at t = {t0:g} s, after the run ends "
                       f"({duration:g} s); it has no effect")
        elif isinstance(f, DelayFault) and (f.ms - f.jitter_ms) / 1e3 >= duration:
            out.append(f"faults[{n}] (delay): ms = {f.ms:g} is at least the whole run "
                       f"({duration:g} s): no message on these links arrives before the end")
        elif isinstance(f, ChaosFault) and f.interval < max(f.restart_after, RESTART_TAKES_S):
            out.append(f"faults[{n}] (chaos): a crash every {f.interval:g} s on average is "
                       f"faster than a restart (restart_after {f.restart_after:g} s, and up to "
                       f"{RESTART_TAKES_S:g} s to start): crashes queue behind restarts, the "
                       "run is mostly robots down")
    return out


# what a restart takes at most on a loaded machine (README "Chaos": < 1 s in lockstep)
RESTART_TAKES_S = 1.0


def has_kind(topology: Topology, kinds: Sequence[str]) -> bool:
    return any(f.kind in kinds for f in topology.faults)


# ----------------------------------------------------------------------------------------------
# seeded randomness, identical in every process


def stable_key(*labels: str | int) -> list[int]:
    """A list of 32-bit words from a stable hash of ``labels`` (never Python's salted hash())."""
    h = hashlib.blake2b("\x1f".join(map(str, labels)).encode(), digest_size=16).digest()
    return [int.from_bytes(h[i : i + 4], "little") for i in range(0, 16, 4)]


def rng_for(seed: int, *labels: str | int) -> np.random.Generator:
    """A counter-based generator (Philox) keyed by the run's seed and ``labels``.

    Two processes asking for the same (seed, labels) draw the same numbers, whatever else either
    of them drew before: every stream is its own key, nothing depends on call order.
    """
    import numpy as np  # only seeded runs need it (a robot process without faults never does)

    ss = np.random.SeedSequence([seed & 0xFFFFFFFF, seed >> 32, *stable_key(*labels)])
    return np.random.Generator(np.random.Philox(ss))

"""Scenario files (TOML): loading, ``--set`` overrides and validation.

Every check that ``swarmrt validate`` performs lives here; errors are :class:`TopologyError`,
whose ``str`` is one line naming the file, the key (and line where it can be found) and the fix.
See ``topologies/triangle.toml`` for a commented example of every section.
"""

from __future__ import annotations

import difflib
import json
import math
import re
import tomllib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator

from swarmrt.control import graph as graphs
from swarmrt.control.estimator import EstimatorGains
from swarmrt.control.follower import OmegaGuard
from swarmrt.control.leader import LeaderGains
from swarmrt.expr import ExprError, compile_expr
from swarmrt.faults import (
    FaultError,
    FaultSpec,
    check_faults,
    parse_fault_string,
    parse_fault_tables,
)
from swarmrt.messages import MAX_ABS

ROBOT_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
# a scenario name is part of a run folder's name (runs/<timestamp>-<name>) and of the default
# run id (<name>-<8 hex>, keys.RUN_ID): no '/', no '..', nothing a run id cannot hold but '.'
NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,47}$")
MAX_FILE_BYTES = 1 << 20  # a scenario file is a few kB: anything beyond 1 MiB is not one
EDGE = re.compile(r"^\s*([^\s\->]+)\s*->\s*([^\s\->]+)\s*$")

# Numbers are strict: TOML ints and floats are accepted, strings ("5") and booleans are not.
# One set of bounds: no magnitude beyond what the wire carries (swarmrt.messages.MAX_ABS drops
# larger values as corrupt), so what validate accepts, sim and up both run.
Real = Annotated[float, Strict(), Field(ge=-MAX_ABS, le=MAX_ABS)]
NonNeg = Annotated[float, Strict(), Field(ge=0.0, le=MAX_ABS)]
Pos = Annotated[float, Strict(), Field(gt=0.0, le=MAX_ABS)]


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
        text = loc + self.problem + (f" — fix: {self.fix}" if self.fix else "")
        return " ".join(text.splitlines())  # one line, whatever the parts contain


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class SimSection(_Strict):
    """``[sim]``: sampling time Ts [s], run length [s], seed, and the plant's integrator.

    The two watchdogs of a real base (in ticks of Ts; they act in real time, and on ``stall``
    faults in lockstep, never on a lockstep run without stalls):

    * ``cmd_timeout_ticks`` — the plant holds each robot's latest command (zero-order hold) for
      at most this many ticks after the tick it was computed for; an older command stops that
      robot (v = ω = 0) until a newer one arrives (a ``cmd_vel`` watchdog);
    * ``pose_timeout_ticks`` — a robot that has heard no pose for this long (wall time,
      ``pose_timeout_ticks · Ts``) commands (0, 0) and steps again, over the time that passed,
      when poses return.
    """

    dt: Annotated[float, Strict(), Field(gt=0.0, le=1.0)] = 0.01
    duration: Annotated[float, Strict(), Field(gt=0.0, le=86400.0)] = 60.0
    seed: Annotated[int, Strict(), Field(ge=0, lt=2**63)] = 0
    integrator: Literal["euler", "arc"] = "euler"
    cmd_timeout_ticks: Annotated[int, Strict(), Field(ge=1, le=100_000)] = 5
    pose_timeout_ticks: Annotated[int, Strict(), Field(ge=1, le=100_000)] = 5


class ReferenceSection(_Strict):
    """``[reference]``: start pose and either expressions of t (shape = "expr") or a named shape."""

    start: tuple[Real, Real, Real] = (0.0, 0.0, 0.0)
    shape: Literal["expr", "line", "circle", "sinusoid", "figure-eight"] = "expr"
    v: str | Real | None = None
    omega: str | Real | None = None
    speed: Pos | None = None
    radius: Pos | None = None
    amplitude: Real | None = None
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
    """``[estimator]``: which leader-state estimate the followers use, and its gains (eq. 43).

    reading: where γ sits in (43) — ``"paper"`` (as printed: on the leader term of every line),
    ``"uniform"`` (on the whole disagreement of 43a–c; the former default),
    ``"leader-pose"`` (on the leader term of 43a–c only); see
    :data:`swarmrt.control.estimator.EstimatorReading`.
    """

    kind: Literal["distributed", "centralized", "consensus"] = "distributed"
    gamma: Pos = 10.0
    mu1: NonNeg = 5.0
    mu2: NonNeg = 2.0
    mu3: NonNeg = 2.0
    mu4: NonNeg = 2.0
    reading: Literal["paper", "uniform", "leader-pose"] = "paper"
    init: Literal["self", "zero"] = "self"

    def gains(self) -> EstimatorGains:
        return EstimatorGains(
            gamma=self.gamma,
            mu1=self.mu1,
            mu2=self.mu2,
            mu3=self.mu3,
            mu4=self.mu4,
            reading=self.reading,
        )


#: the command limits of the lookahead law when the topology sets none [m/s], [rad/s]
LOOKAHEAD_LIMITS = (10.0, 10.0)


class FollowerSection(_Strict):
    """``[follower]``: the follower tracking law and its gains.

    controller: ``"pd"`` (eqs. 61 + 69), ``"p"`` (the same with K2 = 0, the P-only ablation),
    ``"kanayama"`` (non-singular comparison law), ``"lookahead"`` (ours: a look-ahead point
    ``lookahead`` m ahead of the robot tracks the estimated goal with feed-forward plus ``kp``).
    guard/omega_min: the 1/Ω guard of eq. (69). omega: the Ω of (65)–(69) — ``"estimate"`` (the
    paper's ω̂ − Hθ̃, the estimate's heading rate) or ``"own"`` (the follower's commanded ω).
    v_max/omega_max: actuator limits [m/s], [rad/s] applied to every law's command (absent: no
    limit, except for ``lookahead``, which is clipped at :data:`LOOKAHEAD_LIMITS` then).
    """

    agent: str = "follower"
    controller: Literal["pd", "p", "kanayama", "lookahead"] = "pd"
    k1: NonNeg = 5.0
    k2: NonNeg = 2.0
    k3: NonNeg = 20.0
    guard: Literal["floor", "none"] = "floor"
    omega_min: Pos = 0.2
    omega: Literal["estimate", "own"] = "estimate"
    kx: NonNeg = 3.0
    ky: NonNeg = 1.0
    ktheta: NonNeg = 3.0
    lookahead: Pos = 0.5
    kp: Pos = 4.0
    v_max: Pos | None = None
    omega_max: Pos | None = None

    def omega_guard(self) -> OmegaGuard:
        return OmegaGuard(kind=self.guard, omega_min=self.omega_min)

    def limits(self) -> tuple[float, float]:
        """(v_max, omega_max) as applied: inf where there is no limit."""
        dv, dw = LOOKAHEAD_LIMITS if self.controller == "lookahead" else (math.inf, math.inf)
        return (dv if self.v_max is None else self.v_max,
                dw if self.omega_max is None else self.omega_max)


class RobotSpec(_Strict):
    """One ``[[robots]]`` entry: id, role, initial pose (x m, y m, θ rad), formation offset (m)."""

    id: str
    role: Literal["leader", "follower"]
    pose: tuple[Real, Real, Real]
    offset: tuple[Real, Real] = (0.0, 0.0)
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
    """``[graph]``: directed edges ``"A->B"`` meaning B receives from A.

    ``[graph.sets]``: named edge sets that ``topology`` faults switch to (:mod:`swarmrt.faults`).
    """

    edges: list[str] = Field(default_factory=list)
    sets: dict[str, list[str]] = Field(default_factory=dict)


class MetricsSection(_Strict):
    """``[metrics]``: E(t) threshold [m, rad mixed as in §4.4] for the convergence time."""

    convergence_threshold: Pos = 0.5


class PaperSection(_Strict):
    """``[paper]``: the paper's printed figures for this scenario, shown beside ours."""

    source: str = ""
    rmse: dict[str, Real] = Field(default_factory=dict)


class AgentsSection(_Strict):
    """``[agents]``: modules imported before agents are looked up, so that the classes they
    register (``@swarmrt.agent.register_agent("name")``) can be named by ``agent = "name"``.
    Each entry is a dotted module name (installed, or on ``PYTHONPATH``) or a ``.py`` file
    relative to the topology file's folder; ``--import`` adds entries from the command line."""

    modules: list[str] = Field(default_factory=list)


class RuntimeSection(_Strict):
    """``[runtime]``: how ``swarmrt up`` lays the robots out in processes. ``robots_per_process``
    K: each robot process (a *host*) runs K robots' agents, in topology order, and exchanges one
    batched message per flush instead of one per robot and topic (1: a process per robot, the
    default). ``swarmrt sim`` ignores it: the trajectories are the same either way."""

    robots_per_process: int = Field(default=1, ge=1, le=4096)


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
    faults: list[FaultSpec] = Field(default_factory=list)
    agents: AgentsSection = AgentsSection()
    runtime: RuntimeSection = RuntimeSection()

    @field_validator("name")
    @classmethod
    def _name_shape(cls, v: str) -> str:
        if not NAME.match(v) or ".." in v:
            raise ValueError("name must start with a letter or digit and hold only letters, "
                             "digits, '_', '-' or '.' (no '..', at most 48 characters): it "
                             "names the run folder and the run id")
        return v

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

    def hosts(self) -> list[list[str]]:
        """The robots of each robot process: consecutive runs of ``runtime.robots_per_process``
        robots in topology order (one robot each by default)."""
        k, ids = self.runtime.robots_per_process, self.robot_ids
        return [ids[i:i + k] for i in range(0, len(ids), k)]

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


def load_topology(
    path: str | Path,
    overrides: Sequence[str] = (),
    faults: Sequence[str] = (),
    *,
    agents: bool = False,
) -> Topology:
    """Read, override (``KEY=VALUE`` strings, see :func:`apply_override`) and validate a file.

    ``agents``: also resolve every robot's agent (:func:`check_agents`; imports ``file.py:Class``
    agents, relative to the file's folder).

    ``faults``: ``--fault 'KIND key=value …'`` strings, appended to the file's ``[[faults]]``.
    """
    p = Path(path)
    try:
        text = _read_capped(p)
    except FileNotFoundError:
        raise TopologyError(p, "", "file not found", "check the path") from None
    except UnicodeDecodeError as exc:
        raise TopologyError(p, "", f"cannot read the file ({exc})", "save it as UTF-8") from None
    except OSError as exc:
        raise TopologyError(p, "", f"cannot read the file ({exc})",
                            "check the path and its permissions") from None
    topo = parse_topology(text, p, overrides, faults)
    if agents:
        check_agents(topo, p, text, p.parent)
    return topo


def _read_capped(p: Path) -> str:
    """The text of scenario file ``p``: a regular file (a FIFO or a device would block or never
    end) of at most MAX_FILE_BYTES; a byte-order mark (some editors) is dropped."""
    import os
    import stat

    st = os.stat(p)
    if not stat.S_ISREG(st.st_mode):
        raise TopologyError(p, "", "not a regular file (a FIFO, a device or a folder)",
                            "give the path of a .toml file")
    with p.open("rb") as fh:  # read at most the cap: the size may change after stat
        data = fh.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise TopologyError(p, "", f"larger than {MAX_FILE_BYTES // 1024} KiB: not a scenario "
                            "file", "give the path of a .toml file")
    return data.decode("utf-8-sig")


#: tomllib's message (start) → how to fix it
_TOML_FIXES = (
    ("Cannot declare", "a [table] may appear only once: merge the two (robots are [[robots]])"),
    ("Cannot overwrite a value", "a key is set twice in the same table: keep one"),
    ("Cannot mutate", "a table is defined twice (inline and as [table]): keep one"),
    ("Unclosed array", "close the array with ']' (it opens on this line or above)"),
    ("Unclosed inline table", "close the inline table with '}' on the same line"),
    ("Unterminated string", "close the string with the same quote on the same line"),
    ("Invalid value", 'quote strings (shape = "expr"); write numbers as 0.5, not .5'),
    ("Expected '=' after a key", "write key = value"),
    ("Invalid initial character for a key part", "keys are bare words (A-Z a-z 0-9 _ -) or quoted"),
    ("Expected ']' at the end of a table", "write the header as [name]"),
    ("Expected ']]' at the end of an array", "write the header as [[robots]]"),
    ("Invalid statement", "each line is key = value, a [table] header or a # comment"),
)


def parse_topology(
    text: str,
    path: str | Path | None = None,
    overrides: Sequence[str] = (),
    faults: Sequence[str] = (),
) -> Topology:
    """Parse TOML ``text``, apply ``overrides`` and validate (``path`` names it in messages)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        where = f"line {m.group(1)}, column {m.group(2)}" if m else ""
        if "(at end of document)" in msg:
            where = f"end of file (line {text.count(chr(10)) + 1})"
        problem = re.sub(r"\s*\(at (line \d+, column \d+|end of document)\)", "", msg)
        fix = next((f for start, f in _TOML_FIXES if problem.startswith(start)),
                   "fix the TOML syntax (https://toml.io)")
        problem = re.sub(r"^Cannot declare \('([^']*)',\) twice", r"[\1] is declared twice",
                         problem)
        raise TopologyError(path, where, f"TOML syntax error: {problem}", fix) from None
    except RecursionError:
        raise TopologyError(path, "", "TOML syntax error: arrays or tables nested too deeply",
                            "nest at most a few levels") from None
    except ValueError as exc:  # e.g. an integer literal of more than 4300 digits
        raise TopologyError(path, "", f"TOML value cannot be read: {exc}".split(";")[0],
                            "use numbers of ordinary size") from None
    for ov in overrides:
        apply_override(raw, ov, path)
    return validate_raw(raw, path, text, overrides, cli_faults=faults)


def apply_override(raw: dict, assignment: str, path: str | Path | None = None) -> None:
    """Apply ``KEY=VALUE`` to the raw table, e.g. ``estimator.gamma=5``, ``robots.R1.pose=[0,0,1]``.

    VALUE is read as a TOML value (numbers, booleans, strings, arrays); a bare word that is not
    valid TOML is taken as a string. ``robots.<id>.<key>`` addresses a robot by its id.
    ``KEY+=VALUE`` appends to the array KEY (an array VALUE: each item), e.g.
    ``agents.modules+="my_agents.py"`` (what ``--import`` gives).
    """
    key, sep, value = assignment.partition("=")
    key = key.strip()
    append = key.endswith("+")
    key = key.removesuffix("+").strip()
    if not sep or not key:
        raise TopologyError(path, f"--set {assignment}", "expected KEY=VALUE",
                            "e.g. --set sim.dt=0.02")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except (ValueError, RecursionError):  # not a TOML value: taken as a string
        parsed = value.strip()
    parts = key.split(".")
    node: Any = raw
    for n, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            match = [r for r in node if isinstance(r, dict) and r.get("id") == part]
            if not match:
                ids = [r.get("id") for r in node if isinstance(r, dict)]
                raise TopologyError(
                    path, f"--set {key}", f"no robot with id {part!r}",
                    _did_you_mean(part, ids) or f"known robots: {', '.join(map(str, ids))}",
                )
            node = match[0]
        elif isinstance(node, dict):
            node = node.setdefault(part, [] if part == "robots" else {})
        else:
            raise TopologyError(path, f"--set {key}", f"{'.'.join(parts[: n + 1])} is not a table",
                                "address a key inside a table, e.g. --set sim.dt=0.02")
    if not isinstance(node, dict):
        raise TopologyError(path, f"--set {key}", f"{'.'.join(parts[:-1])} is not a table",
                            "robots are addressed by id, e.g. --set robots.R1.pose=[0,0,1]")
    if append:
        current = node.setdefault(parts[-1], [])
        if not isinstance(current, list):
            raise TopologyError(path, f"--set {key}+=", f"{key} is not an array",
                                f"+= appends to arrays; write --set {key}=VALUE")
        current.extend(parsed if isinstance(parsed, list) else [parsed])
        return
    node[parts[-1]] = parsed


def import_override(entry: str) -> str:
    """The ``--set`` override of ``--import ENTRY``: appended to ``[agents] modules``. A file
    path is made absolute (it was relative to the working directory, where the entries of the
    file are relative to the topology's folder)."""
    from swarmrt.agent import is_module_path

    if is_module_path(entry):
        entry = str(Path(entry).resolve())
    return "agents.modules+=" + json.dumps([entry])


def _did_you_mean(word: str, options: Iterable[Any]) -> str:
    close = difflib.get_close_matches(str(word), [str(o) for o in options if o is not None], n=1)
    return f"did you mean {close[0]!r}?" if close else ""


# --- where an error is: tomllib keeps no positions, so the text is scanned for key paths ---

_KEY_PART = r"""(?:[A-Za-z0-9_-]+|"(?:[^"\\\n]|\\.)*"|'[^'\n]*')"""
_DOTTED = rf"{_KEY_PART}(?:[ \t]*\.[ \t]*{_KEY_PART})*"
_HEADER_RE = re.compile(rf"^[ \t]*(\[\[?)[ \t]*({_DOTTED})[ \t]*\]\]?[ \t]*(?:#.*)?$")
_KEYLINE_RE = re.compile(rf"^[ \t]*({_DOTTED})[ \t]*=")
_PART_RE = re.compile(_KEY_PART)
KeyPath = tuple[str | int, ...]


def _key_parts(dotted: str) -> list[str]:
    return [p[1:-1] if p[0] in "\"'" else p for p in _PART_RE.findall(dotted)]


def _statements(text: str) -> list[tuple[KeyPath, int]]:
    """(key path, line) of every table header and ``key =`` line, e.g. (("robots", 1, "pose"), 19).

    ``[[robots]]`` headers are counted, so the n-th one is ("robots", n). Lines inside multi-line
    strings are skipped; a line inside a multi-line array never looks like ``key =`` or a header.
    """
    out: list[tuple[KeyPath, int]] = []
    header: KeyPath = ()
    arrays: dict[KeyPath, int] = {}
    open_ml = ""
    for n, line in enumerate(text.split("\n"), 1):
        if open_ml:
            if line.count(open_ml) % 2:
                open_ml = ""
            continue
        m = _HEADER_RE.match(line)
        if m:
            names = _key_parts(m.group(2))
            path: list[str | int] = []
            for i, part in enumerate(names):
                path.append(part)
                key = tuple(path)
                if i == len(names) - 1 and m.group(1) == "[[":
                    arrays[key] = arrays.get(key, -1) + 1
                    path.append(arrays[key])
                elif key in arrays:
                    path.append(arrays[key])
            header = tuple(path)
            out.append((header, n))
            continue
        m = _KEYLINE_RE.match(line)
        if m:
            out.append(((*header, *_key_parts(m.group(1))), n))
            rest = line[m.end() :]
            open_ml = next((q for q in ('"""', "'''") if rest.count(q) % 2), "")
    return out


def _line_of(text: str | None, loc: Sequence[str | int]) -> int | None:
    """Line of the statement sharing the longest key-path prefix with ``loc`` (None: not found)."""
    if not text or not loc:
        return None
    target = tuple(loc)
    best, best_len = None, 0
    for path, line in _statements(text):
        k = 0
        while k < min(len(path), len(target)) and path[k] == target[k]:
            k += 1
        if k > best_len:
            best, best_len = line, k
    return best


def _clean_loc(loc: Sequence[Any], raw: Any, keep_last: bool) -> list[str | int]:
    """A pydantic error location as a key path into ``raw``, without pydantic's own tags
    (union members such as ``str``/``float``, ``function-after[…]``, ``[key]``).
    ``keep_last``: the last part names a key absent from ``raw`` (a missing or unknown key)."""
    out: list[str | int] = []
    node: Any = raw
    for n, part in enumerate(loc):
        if isinstance(node, dict) and isinstance(part, str) and (
            part in node or (keep_last and n == len(loc) - 1)
        ):
            out.append(part)
            node = node.get(part)
        elif isinstance(node, list) and isinstance(part, int):
            out.append(part)
            node = node[part] if 0 <= part < len(node) else None
    return out


def _loc_text(loc: Sequence[str | int], raw: Any) -> str:
    """``robots[1] (id 'R1').pose`` for the key path ("robots", 1, "pose")."""
    out = ""
    node: Any = raw
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
            node = node[part] if isinstance(node, list) and 0 <= part < len(node) else None
            rid = node.get("id") if isinstance(node, dict) else None
            if isinstance(rid, str) and ROBOT_ID.match(rid):
                out += f" (id {rid!r})"
        else:
            out += ("." if out else "") + _short(part, quote=False)
            node = node.get(part) if isinstance(node, dict) else None
    return out


def _short(value: str, quote: bool = True, limit: int = 60) -> str:
    """A user string for a message: repr'd (so one line), cut to ``limit`` characters."""
    r = repr(value) if quote else (value if value.isprintable() else repr(value))
    return r if len(r) <= limit else r[: limit - 2] + "…" + r[-1]


def _describe(value: Any) -> str:
    """A TOML value as written: ``the string 'ten'``, ``true``, ``an array of 2 items``."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"the string {_short(value)}"
    if isinstance(value, int) and abs(value) >= 10**18:
        return f"an integer of {value.bit_length()} bits"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return f"an array of {len(value)} item" + ("" if len(value) == 1 else "s")
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__} value"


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
    "agents": AgentsSection,
    "runtime": RuntimeSection,
}
_SECTIONS = ("sim", "reference", "leader", "estimator", "follower", "robots", "graph", "metrics",
             "paper", "faults", "agents", "runtime")
_TUPLE_LEN = {"pose": 3, "start": 3, "offset": 2}
_EXAMPLES = {
    "name": 'name = "my-scenario" at the top of the file',
    "reference": "a [reference] table with start, shape, v and omega "
    "(see topologies/triangle.toml)",
    "robots": "[[robots]] tables, each with id, role and pose",
    "id": 'id = "R1" (a letter, then letters, digits, _ or -; at most 32 characters)',
    "role": 'role = "leader" or role = "follower"',
    "pose": "pose = [x, y, theta] (m, m, rad)",
    "offset": "offset = [dx, dy] (m, world frame)",
    "start": "start = [x, y, theta] (m, m, rad)",
    "edges": 'edges = ["R0->R1", "R1->R2"]',
    "v": 'v = "3 - 0.25*cos(0.24*t)" (an expression of t, or a number)',
    "omega": 'omega = "0.5*cos(t)" (an expression of t, or a number)',
    "speed": "speed = 1.0 (m/s)",
    "radius": "radius = 5.0 (m)",
    "amplitude": "amplitude = 0.5 (rad/s)",
    "frequency": "frequency = 1.0 (rad/s)",
    "size": "size = 10.0 (m)",
    "period": "period = 60.0 (s)",
    "rmse": "rmse = { R0 = 1.66, R1 = 2.64 }",
    "faults": "[[faults]] tables",
    "modules": 'modules = ["my_package.agents", "my_agents/wanderer.py"]',
}


def _example(model: type[BaseModel], key: str) -> str:
    """``key = <typical value>`` for a fix."""
    if key in _EXAMPLES and not (model is FollowerSection and key == "omega"):
        return _EXAMPLES[key]
    field = model.model_fields.get(key)
    default = field.default if field is not None else None
    if isinstance(default, bool):
        return f"{key} = {str(default).lower()}"
    if isinstance(default, str):
        return f'{key} = "{default}"'
    if isinstance(default, int | float):
        return f"{key} = {default!r}"
    if key in _MODELS:
        return f"a [{key}] table with keys {', '.join(_MODELS[key].model_fields)}"
    return f"{key} = …"


_EXPECTED = {
    "float_type": "a number",
    "float_parsing": "a number",
    "int_type": "an integer",
    "int_parsing": "an integer",
    "int_from_float": "an integer",
    "string_type": "a string",
    "bool_type": "true or false",
    "bool_parsing": "true or false",
    "list_type": "an array",
    "tuple_type": "an array",
    "dict_type": "a table",
    "model_type": "a table",
    "model_attributes_type": "a table",
}
_BOUNDS = {
    "greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<=",
}


def _override_paths(raw: dict, overrides: Sequence[str]) -> list[tuple[list[str | int], str]]:
    """Key paths (robot ids turned into indices) of ``--set`` assignments, for error messages."""
    out: list[tuple[list[str | int], str]] = []
    robots = raw.get("robots")
    for ov in overrides:
        parts: list[str | int] = list(ov.partition("=")[0].strip().split("."))
        if len(parts) > 1 and parts[0] == "robots" and isinstance(robots, list):
            ids = [r.get("id") if isinstance(r, dict) else None for r in robots]
            if parts[1] in ids:
                parts[1] = ids.index(parts[1])
        out.append((parts, ov))
    return out


def _pydantic_error(
    exc: ValidationError, raw: dict, path, text, overrides: Sequence[str] = ()
) -> TopologyError:
    """The first validation error as one line: where (key, line or --set), what, and the fix."""
    errors = exc.errors()
    err = errors[0]
    kind = err["type"]
    loc = _clean_loc(err["loc"], raw, keep_last=kind in ("missing", "extra_forbidden"))
    where = _loc_text(loc, raw)
    from_set = next((ov for p, ov in _override_paths(raw, overrides) if loc[: len(p)] == p), None)
    line = None if from_set else _line_of(text, loc)
    if from_set:
        where += f" (from --set {from_set})"
    elif line:
        where += f" (line {line})"
    key = next((p for p in reversed(loc) if isinstance(p, str)), "")
    section = loc[0] if len(loc) > 1 and isinstance(loc[0], str) else ""
    model = _MODELS.get(section, Topology)
    got = err.get("input")
    ctx = err.get("ctx") or {}
    if kind == "extra_forbidden":
        if not section:
            if isinstance(got, dict):
                return TopologyError(path, where, f"unknown section [{_short(key, quote=False)}]",
                                     _did_you_mean(key, _SECTIONS)
                                     or f"remove it; known sections: {', '.join(_SECTIONS)}")
            return TopologyError(path, where, f"unknown top-level key {_short(key)}",
                                 _did_you_mean(key, Topology.model_fields)
                                 or f"remove it; known keys: {', '.join(Topology.model_fields)}")
        if key in Topology.model_fields and key not in model.model_fields:
            head = "[[robots]]" if section == "robots" else f"[{section}]"
            return TopologyError(path, where, f"unknown key {key!r} in {head}",
                                 f"keys after a {head} header belong to it; {key!r} is a top-level "
                                 "key: move it above the first [table] header")
        return TopologyError(path, where, f"unknown key {_short(key)}",
                             _did_you_mean(key, model.model_fields)
                             or f"remove it; known keys: {', '.join(model.model_fields)}")
    if kind == "missing":
        if loc and isinstance(loc[-1], int) and key in _TUPLE_LEN:
            return TopologyError(path, where.replace(f"{key}[{loc[-1]}]", key),
                                 f"{key} needs {_TUPLE_LEN[key]} numbers, got {loc[-1]}",
                                 _example(model, key))
        what = f"missing [{key}] table" if key in _MODELS or key == "robots" else (
            f"missing required key {key!r}")
        return TopologyError(path, where, what, "add " + _example(model, key))
    if kind == "finite_number":
        return TopologyError(path, where, f"must be a finite number, got {_describe(got)}",
                             "give a finite value (inf and nan are not allowed)")
    if kind in _BOUNDS:
        limit = next(iter(ctx.values()), "")
        bound = f"{_BOUNDS[kind]} {limit:g}" if isinstance(limit, int | float) else _BOUNDS[kind]
        return TopologyError(path, where, f"must be {bound}, got {_describe(got)}",
                             f"use a value {bound}, e.g. {_example(model, key)}")
    if kind == "literal_error":
        options = re.findall(r"'([^']+)'", str(ctx.get("expected", "")))
        return TopologyError(path, where, f"must be one of {', '.join(map(repr, options))}, "
                             f"got {_describe(got)}",
                             (_did_you_mean(got, options) if isinstance(got, str) else "")
                             or f"use one of {', '.join(map(repr, options))}")
    if kind in ("too_short", "too_long") and key in _TUPLE_LEN:
        return TopologyError(path, where, f"{key} needs {_TUPLE_LEN[key]} numbers, "
                             f"got {ctx.get('actual_length', '?')}", _example(model, key))
    if kind in _EXPECTED:
        # a union (v = an expression or a number) reports one error per member, same place
        same = [e["type"] for e in errors if _clean_loc(e["loc"], raw, False) == loc]
        expected = " or ".join(dict.fromkeys(_EXPECTED.get(k, k) for k in same))
        if expected == "a number":
            fix = f"write a number without quotes, e.g. {_example(model, key)}"
        elif expected == "an integer":
            fix = f"write a whole number, e.g. {_example(model, key)}"
        elif expected == "a string":
            fix = f"put it in double quotes, e.g. {_example(model, key)}"
        elif expected == "a table" and key in _MODELS:
            fix = f"write it as {_example(model, key)}"
        else:
            fix = _example(model, key)
        return TopologyError(path, where, f"must be {expected}, got {_describe(got)}", fix)
    msg = str(err.get("msg", kind)).removeprefix("Value error, ").rstrip(".")
    return TopologyError(path, where, f"{msg}, got {_describe(got)}",
                         _example(model, key) if key else "see topologies/triangle.toml")


def validate_raw(
    raw: dict,
    path: str | Path | None = None,
    text: str | None = None,
    overrides: Sequence[str] = (),
    *,
    cli_faults: Sequence[str] = (),
) -> Topology:
    """Validate a raw (already parsed) TOML table into a :class:`Topology`.

    ``text`` (the file's text) lets messages give line numbers; ``overrides`` (the ``--set``
    assignments already applied to ``raw``) lets them say when a bad value came from the
    command line.
    ``cli_faults``: ``--fault`` strings, appended to ``faults`` (their errors name the option).
    """
    if isinstance(raw.get("robots"), list):
        for n, r in enumerate(raw["robots"]):
            if not isinstance(r, dict):
                line = _line_of(text, ["robots"])
                raise TopologyError(path, f"robots[{n}]" + (f" (line {line})" if line else ""),
                                    f"each robot must be a table, got {_describe(r)}",
                                    "write one [[robots]] table per robot with id, role and pose")
    n_file = len(raw["faults"]) if isinstance(raw.get("faults"), list) else 0
    try:
        if cli_faults:
            raw = {**raw, "faults": [*raw.get("faults", []), *map(parse_fault_string, cli_faults)]}
        if "faults" in raw:
            raw = {**raw, "faults": parse_fault_tables(raw["faults"])}
    except FaultError as exc:
        raise _fault_error(exc, path, text, cli_faults, n_file) from None
    try:
        topo = Topology.model_validate(raw)
    except ValidationError as exc:
        raise _pydantic_error(exc, raw, path, text, overrides) from None
    _check_semantics(topo, path, text)
    try:
        check_faults(topo)
    except FaultError as exc:
        raise _fault_error(exc, path, text, cli_faults, n_file) from None
    return topo


def _fault_error(
    exc: FaultError, path, text, cli_faults: Sequence[str], n_file: int
) -> TopologyError:
    """A :class:`FaultError` as a one-line TopologyError naming the fault's line or option."""
    where, i = exc.where, exc.index
    if i is not None and i >= n_file:
        cli = " ".join(cli_faults[i - n_file].split())
        where = re.sub(rf"^faults\[{i}\]( \([a-z_]+\))?", lambda _: f"--fault {cli!r}", where)
    elif i is not None:
        line = _line_of(text, ["faults", i])
        if line:
            where += f" (line {line})"
    return TopologyError(path, where, exc.problem, exc.fix)


def _at(text: str | None, loc: Sequence[str | int], label: str | None = None) -> str:
    """``label`` (default: the key path) followed by `` (line N)`` when the text shows it."""
    line = _line_of(text, loc)
    out = label if label is not None else ".".join(map(str, loc)).replace(".[", "[")
    return out + (f" (line {line})" if line else "")


MAX_TICKS = 10**8


def _check_semantics(topo: Topology, path, text) -> None:
    ids = topo.robot_ids
    if not ids:
        raise TopologyError(path, _at(text, ["robots"]), "no robots", "add " + _EXAMPLES["robots"])
    first: dict[str, int] = {}
    for n, rid in enumerate(ids):
        if rid in first:
            raise TopologyError(path, _at(text, ["robots", n, "id"], f"robots[{n}].id"),
                                f"duplicate robot id {rid!r} (also robots[{first[rid]}])",
                                "give every robot its own id")
        first[rid] = n
    leaders = [n for n, r in enumerate(topo.robots) if r.role == "leader"]
    if len(leaders) == 0:
        raise TopologyError(path, _at(text, ["robots", 0], "robots"), "no leader",
                            'set role = "leader" on exactly one robot')
    if len(leaders) > 1:
        n2 = leaders[1]
        raise TopologyError(path, _at(text, ["robots", n2, "role"], f"robots[{n2}].role"),
                            f"{len(leaders)} leaders ({', '.join(ids[n] for n in leaders)})",
                            'exactly one robot may have role = "leader": '
                            f'make {ids[n2]} a "follower"')
    if not topo.follower_ids:
        raise TopologyError(path, _at(text, ["robots", 0], "robots"),
                            f"no followers (only the leader {ids[leaders[0]]!r})",
                            'add [[robots]] tables with role = "follower", id, pose and offset')
    for n, r in enumerate(topo.robots):
        if r.role == "leader" and r.offset != (0.0, 0.0):
            raise TopologyError(path, _at(text, ["robots", n, "offset"], f"robots[{n}].offset"),
                                f"the leader's offset must be [0, 0], got {list(r.offset)}",
                                "remove offset from the leader (offsets place followers around it)")
    if topo.sim.duration < topo.sim.dt:
        raise TopologyError(path, _at(text, ["sim", "duration"]),
                            f"duration {topo.sim.duration:g} s is shorter than one step dt = "
                            f"{topo.sim.dt:g} s", "make duration at least dt")
    if topo.ticks > MAX_TICKS:
        raise TopologyError(path, _at(text, ["sim", "dt"]),
                            f"{topo.ticks} steps (duration / dt) is more than {MAX_TICKS}",
                            "increase dt or shorten duration")
    # edges
    edges: list[tuple[str, str]] = []
    for n, e in enumerate(topo.graph.edges):
        line = _find_edge_line(text, e) or _line_of(text, ["graph", "edges"])
        where = f"graph.edges[{n}]" + (f" (line {line})" if line else "")
        try:
            src, dst = parse_edge(e)
        except ValueError:
            raise TopologyError(path, where, f"edge {_short(e)} is not of the form \"A->B\"",
                                'write edges as "R0->R1" (R1 receives from R0)') from None
        for end in (src, dst):
            if end not in first:
                raise TopologyError(path, where,
                                    f"edge {_short(e)} names unknown robot {_short(end)}",
                                    _did_you_mean(end, ids) or f"known robots: {', '.join(ids)}")
        if src == dst:
            raise TopologyError(path, where, f"self-loop {e!r}",
                                "remove it (a robot does not receive from itself, a_ii = 0)")
        if dst == topo.leader_id:
            raise TopologyError(path, where, f"edge {e!r} points into the leader",
                                "the leader listens to no one; remove the edge")
        edges.append((src, dst))
    if topo.estimator.kind != "centralized":
        missing = graphs.unreachable_from(topo.leader_id, edges, ids)
        if missing:
            raise TopologyError(
                path, _at(text, ["graph", "edges"]),
                f"no directed spanning tree rooted at the leader {topo.leader_id!r}: "
                f"unreachable followers {', '.join(missing)}",
                "add an edge into each of them from a robot the leader reaches, "
                f'e.g. "{topo.leader_id}->{missing[0]}"',
            )
    if topo.estimator.kind == "consensus":
        nb = graphs.in_neighbours(edges, ids)
        lonely = [f for f in topo.follower_ids if not nb[f]]
        if lonely:
            raise TopologyError(path, _at(text, ["graph", "edges"]),
                                f"followers without neighbours: {', '.join(lonely)}",
                                "consensus needs at least one in-neighbour per follower")
    _check_reference(topo, path, text)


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
#: at most this many tick times t = k·dt are evaluated per reference expression
# v_r(t), ω_r(t) are checked at every tick time the run uses (so a pole between probe points,
# 1/(t-1), is found) up to this many ticks; longer runs are probed at this many evenly spaced ticks
MAX_PROBES = 200_000


def _check_reference(topo: Topology, path, text) -> None:
    """Shape parameters present; v_r(t), ω_r(t) parse and are finite at the run's tick times."""
    ref = topo.reference
    for key in _SHAPE_KEYS[ref.shape]:
        if getattr(ref, key) is None:
            raise TopologyError(path, _at(text, ["reference", "shape"], f"reference.{key}"),
                                f"shape {ref.shape!r} needs {key!r}",
                                f"add {_EXAMPLES[key]} under [reference]")
    if ref.shape != "expr":
        return
    stride = max(1, topo.ticks // MAX_PROBES)
    times = [k * topo.sim.dt for k in range(0, topo.ticks + 1, stride)]
    for key in ("v", "omega"):
        value = getattr(ref, key)
        where = _at(text, ["reference", key])
        try:
            fn = compile_expr(str(value))
        except ExprError as exc:
            raise TopologyError(path, where, f"bad expression: {exc}",
                                "use t, numbers, + - * / ** % and math functions, "
                                'e.g. "2 - 0.3*cos(t)"') from None
        for t in times:
            try:
                val = fn(t)
            except (ValueError, ZeroDivisionError, OverflowError, TypeError) as exc:
                reason = "overflows" if isinstance(exc, OverflowError) else str(exc)
                raise TopologyError(path, where, f"expression fails at t = {t:g} s: {reason}",
                                    "make it defined for every t in [0, duration]") from None
            if not isinstance(val, int | float) or not abs(val) <= MAX_ABS:  # NaN, inf too
                raise TopologyError(path, where,
                                    f"expression is not a finite number of magnitude ≤ "
                                    f"{MAX_ABS:g} at t = {t:g} s (got {val!r})",
                                    "make it finite for every t in [0, duration]")


def check_agents(
    topo: Topology, path: str | Path | None = None, text: str | None = None,
    base_dir: Path | None = None,
) -> None:
    """Every robot's agent resolves (registry name, or ``file.py:Class`` relative to ``base_dir``).

    Resolving a ``file.py:Class`` agent imports that file, so this is a separate step that the
    CLI runs, not part of :func:`validate_raw`.
    """
    from swarmrt.agent import (
        AgentLookupError,
        agent_name_for,
        available_agents,
        import_agent_modules,
        resolve_agent,
    )

    try:
        import_agent_modules(topo.agents.modules, base_dir)
    except AgentLookupError as exc:
        raise TopologyError(path, _at(text, ["agents", "modules"], "agents.modules"), str(exc),
                            exc.fix) from None
    except Exception as exc:  # the user's module itself failed to import
        raise TopologyError(path, _at(text, ["agents", "modules"], "agents.modules"),
                            f"an agent module failed to import: {type(exc).__name__}: {exc}",
                            "fix that module") from None
    checked: set[str] = set()
    for n, r in enumerate(topo.robots):
        name = agent_name_for(r, topo)
        if name in checked:
            continue
        checked.add(name)
        loc: list[str | int] = ["robots", n, "agent"] if r.agent else [r.role, "agent"]
        where = _at(text, loc, f"robots[{n}].agent" if r.agent else f"{r.role}.agent")
        try:
            resolve_agent(name, base_dir)
        except AgentLookupError as exc:
            if ":" in name:
                raise TopologyError(path, where, str(exc), exc.fix) from None
            known = available_agents()
            hint = _did_you_mean(name, known)
            raise TopologyError(path, where, f"unknown agent {_short(name)}",
                                (hint + " " if hint else "") + f"known agents: {', '.join(known)}"
                                " — a class of your own: 'path/to/file.py:ClassName', or list "
                                "the module that registers it in [agents] modules (or "
                                "--import MODULE)") from None
        except Exception as exc:  # the user's agent module itself failed to import
            raise TopologyError(path, where, f"agent {_short(name)} failed to load: "
                                f"{type(exc).__name__}: {exc}", "fix the agent's module") from None

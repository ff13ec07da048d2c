"""``swarmrt experiments``: the paper's experiments (Section 4.2–4.6) as files, run and reported.

``swarmrt experiments [--runtime sim|up] [--out docs/experiments] [--quick] [--runs DIR]``

Experiment files: ``experiments/*.toml`` (format: ``experiments/README.md``). A file is a list of
``[[case]]`` tables; each case is exactly one ``swarmrt sweep`` (topology, ``--set``, ``--fault``
templates, ``--param`` cross product, ``--repeat``), and the report prints that command beside
its results, so any case can be re-run on its own.

Running. Every run of every case is planned by :func:`swarmrt.sweep.plan_sweep` (so every run is
validated before the first starts); runs that are the same (same topology file, overrides,
faults and runtime) run once and are shared by the cases that name them; all of them run in one
``spawn`` process pool (default: the core count for ``sim``, 1 for ``--runtime up``) through
:func:`swarmrt.sweep.run_point`, the function a sweep runs. After its run, the worker reads the
record once (:func:`analyse_run`: the settled-window metrics, the answer to every scheduled
event, down-sampled curves for the figures, a SHA-256 of ``timeseries.csv``) and deletes
``timeseries.csv`` unless ``keep_runs`` (60 s of the triangle is ~5 MB). Analyses may ask for
more runs once the first ones are in (the delay search bisects its boundary); those run the
same way, in rounds.

Report. :mod:`swarmrt.paperclaims` turns the results into sections, figures (PNG, matplotlib Agg)
and one verdict per claim of DIGEST §7; :func:`write_page` writes ``OUT/README.md`` with them.

Windows (fractions of the run, so a ``--quick`` run of a few seconds uses the same definitions):
*settled* = t ≥ T/3 (20–60 s of the 60 s scenario), *late* = the last third (40–60 s).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import multiprocessing
import os
import re
import resource
import shlex
import signal
import subprocess
import threading
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from swarmrt import metrics as M
from swarmrt.recorder import TIMESERIES
from swarmrt.run import SUMMARY, TOPOLOGY_COPY, write_json_atomic
from swarmrt.sweep import SweepError, SweepRun, flat_metrics, plan_sweep, run_point
from swarmrt.topology import load_topology

Runtime = Literal["sim", "up"]
DEFAULT_FOLDER = Path("experiments")
DEFAULT_OUT = Path("docs/experiments")
PAGE = "README.md"
RESULTS_JSON = "experiments.json"
#: settled window: t ≥ SETTLE_FRACTION·T; late window: t ≥ (1 − LATE_FRACTION)·T
SETTLE_FRACTION = 1.0 / 3.0
LATE_FRACTION = 1.0 / 3.0
#: a run has diverged when its largest robot error over the late window exceeds DIVERGED_M [m]
#: and is still growing: more than GROWTH × its maximum over the middle third of the run
DIVERGED_M = 10.0
GROWTH = 1.5
#: curves for the figures: one point per CURVE_S seconds, the maximum over that bucket
CURVE_S = 0.1
#: at most this many refinement rounds (analyses asking for more runs)
MAX_ROUNDS = 4
#: an ``up`` run whose record does not grow for this long is stopped [s]; and any after UP_CAP_S
UP_STALL_S = 90.0
UP_CAP_S = 1800.0
_NAME = re.compile(r"^[a-z0-9][a-z0-9_-]*$")


class ExperimentError(ValueError):
    """An experiment file or option that cannot run; ``str`` is one line with the fix."""


# ----------------------------------------------------------------------------------------------
# experiment files


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


Texts = list[str]


class CaseSpec(_Spec):
    """One ``[[case]]``: one ``swarmrt sweep``. Lists extend the file's; a ``param`` replaces the
    file's param of the same key (``--param KEY=…``) or adds one."""

    name: Annotated[str, Field(pattern=_NAME.pattern)]
    label: str = ""
    set: Texts = Field(default_factory=list)
    fault: Texts = Field(default_factory=list)
    param: Texts = Field(default_factory=list)
    repeat: Annotated[int, Field(ge=1)] | None = None
    runtime: Runtime | None = None
    quick: bool = True
    quick_set: Texts = Field(default_factory=list)
    quick_param: Texts = Field(default_factory=list)


class ExperimentSpec(_Spec):
    """A whole experiment file (see ``experiments/README.md``)."""

    title: str
    paper: str = ""
    about: str = ""
    topology: str
    up_check: bool = False
    set: Texts = Field(default_factory=list)
    fault: Texts = Field(default_factory=list)
    param: Texts = Field(default_factory=list)
    repeat: Annotated[int, Field(ge=1)] = 1
    quick_set: Texts = Field(default_factory=list)
    quick_param: Texts = Field(default_factory=list)
    quick_repeat: Annotated[int, Field(ge=1)] | None = None
    case: list[CaseSpec] = Field(default_factory=lambda: [CaseSpec(name="main")])


@dataclass(frozen=True)
class Experiment:
    id: str
    path: Path
    spec: ExperimentSpec

    @property
    def topology_path(self) -> Path:
        return (self.path.parent / self.spec.topology).resolve()

    def case(self, name: str) -> CaseSpec:
        return next(c for c in self.spec.case if c.name == name)


@dataclass(frozen=True)
class SweepDef:
    """The ``swarmrt sweep`` of one case, as run."""

    topology: Path
    sets: tuple[str, ...]
    faults: tuple[str, ...]
    params: tuple[str, ...]
    repeat: int
    runtime: Runtime

    def command(self, root: Path | None = None) -> str:
        """The equivalent ``swarmrt sweep`` command line (paths relative to ``root``)."""
        topo = self.topology
        if root is not None:
            with contextlib.suppress(ValueError):
                topo = topo.relative_to(root.resolve())
        parts = ["swarmrt", "sweep", str(topo)]
        for s in self.sets:
            parts += ["--set", s]
        for f in self.faults:
            parts += ["--fault", f]
        for p in self.params:
            parts += ["--param", p]
        if self.repeat > 1:
            parts += ["--repeat", str(self.repeat)]
        if self.runtime != "sim":
            parts += ["--runtime", self.runtime]
        return " ".join(shlex.quote(p) for p in parts)


def _key(param: str) -> str:
    return param.partition("=")[0].strip()


def merge_params(base: Sequence[str], over: Sequence[str], *, add: bool = True) -> list[str]:
    """``base`` with each param of ``over`` replacing the one of the same key (else appended
    when ``add``)."""
    out = list(base)
    for p in over:
        keys = [_key(q) for q in out]
        if _key(p) in keys:
            out[keys.index(_key(p))] = p
        elif add:
            out.append(p)
    return out


def load_experiment(path: Path) -> Experiment:
    """Read and validate one experiment file (its topology and runs are checked at planning)."""
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ExperimentError(f"{path}: cannot read it ({exc})") from None
    try:
        spec = ExperimentSpec.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"]) or "(file)"
        raise ExperimentError(f"{path}: {where}: {err['msg']} — fix: see experiments/README.md "
                              "for the keys of an experiment file") from None
    names = [c.name for c in spec.case]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ExperimentError(f"{path}: case {dup!r} is defined twice — fix: name cases uniquely")
    exp = Experiment(id=path.stem, path=path, spec=spec)
    if not exp.topology_path.is_file():
        raise ExperimentError(f"{path}: topology {spec.topology!r} not found (relative to the "
                              "experiment file) — fix: correct the path")
    return exp


def load_experiments(folder: Path, only: Sequence[str] = ()) -> list[Experiment]:
    """Every ``*.toml`` of ``folder`` in name order (``only``: just these ids)."""
    if not folder.is_dir():
        raise ExperimentError(f"{folder}: no such folder — fix: run from the repository root or "
                              "pass --experiments DIR")
    exps = [load_experiment(p) for p in sorted(folder.glob("*.toml"))]
    if not exps:
        raise ExperimentError(f"{folder}: no experiment files (*.toml)")
    if only:
        known = {e.id for e in exps}
        bad = [o for o in only if o not in known]
        if bad:
            raise ExperimentError(f"--only {bad[0]}: no experiments/{bad[0]}.toml — known: "
                                  f"{', '.join(sorted(known))}")
        exps = [e for e in exps if e.id in only]
    return exps


def case_definition(exp: Experiment, case: CaseSpec, *, quick: bool, runtime: Runtime) -> SweepDef:
    """The sweep a case runs (quick: the file's and the case's quick_* applied)."""
    s = exp.spec
    sets = [*s.set, *case.set]
    params = merge_params(s.param, case.param)
    repeat = case.repeat or s.repeat
    if quick:
        sets += [*s.quick_set, *case.quick_set]
        params = merge_params(params, s.quick_param, add=False)
        params = merge_params(params, case.quick_param, add=False)
        repeat = s.quick_repeat or 1
    return SweepDef(topology=exp.topology_path, sets=tuple(sets), faults=(*s.fault, *case.fault),
                    params=tuple(params), repeat=repeat, runtime=case.runtime or runtime)


# ----------------------------------------------------------------------------------------------
# results


@dataclass
class RunResult:
    """One run as the analyses see it: sweep parameters, metrics, events, curves."""

    experiment: str
    case: str
    params: dict[str, Any]
    repeat: int
    seed: int | None
    runtime: Runtime
    overrides: list[str]
    faults: list[str]
    run_dir: str
    ok: bool = False
    error: str | None = None
    wall_s: float | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    curves: dict[str, Any] = field(default_factory=dict)
    sha256: str | None = None
    fault_summary: dict[str, Any] = field(default_factory=dict)
    shared_with: str | None = None  # "experiment/case" that ran it first (a shared run)

    def m(self, key: str) -> Any:
        return self.metrics.get(key) if self.ok else None

    def p(self, key: str) -> Any:
        return self.params.get(key)


@dataclass
class CaseResults:
    name: str
    label: str
    definition: SweepDef
    runs: list[RunResult] = field(default_factory=list)

    def find(self, match: Mapping[str, Any] | None = None, **kw: Any) -> list[RunResult]:
        """Runs whose params include ``match`` (and ``kw``, for keys without dots)."""
        want = {**(match or {}), **kw}
        return [r for r in self.runs if all(_same(r.params.get(k), v) for k, v in want.items())]

    def one(self, match: Mapping[str, Any] | None = None, **kw: Any) -> RunResult | None:
        """The first run (repeat 0 first) matching, or None."""
        hits = sorted(self.find(match, **kw), key=lambda r: r.repeat)
        return hits[0] if hits else None


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, int | float) and isinstance(b, int | float) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=0.0, abs_tol=1e-9)
    return a == b


@dataclass
class ExperimentResults:
    experiment: Experiment
    cases: dict[str, CaseResults] = field(default_factory=dict)

    def case(self, name: str) -> CaseResults | None:
        return self.cases.get(name)


@dataclass
class Results:
    experiments: dict[str, ExperimentResults]
    runtime: Runtime
    quick: bool
    out: Path
    runs_dir: Path
    root: Path
    wall_s: float = 0.0
    cpu_s: float = 0.0  # this process and every finished child (pool workers, up processes)
    unique_runs: int = 0
    rounds: int = 1
    jobs: int = 1
    skipped: list[str] = field(default_factory=list)

    def get(self, exp: str) -> ExperimentResults | None:
        return self.experiments.get(exp)

    def all_runs(self) -> Iterable[RunResult]:
        for e in self.experiments.values():
            for c in e.cases.values():
                yield from c.runs


# ----------------------------------------------------------------------------------------------
# one run's analysis (in the worker)


def _bucket_max(y: np.ndarray, n: int) -> list[float | None]:
    m = len(y) // n * n
    head = y[:m].reshape(-1, n)
    with np.errstate(invalid="ignore"):
        out = list(np.max(head, axis=1)) + ([float(np.max(y[m:]))] if len(y) > m else [])
    return [float(v) if math.isfinite(v) else None for v in out]


def _bucket_pick(y: np.ndarray, n: int) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in y[::n]]


def event_times(topology: Any) -> list[tuple[float, str]]:
    """(t, kind) of every scheduled instant that disturbs a run: pushes, link changes, crashes."""
    out: list[tuple[float, str]] = []
    for f in topology.faults:
        if f.kind in ("impulse", "lateral"):
            out += [(float(t), f.kind) for t in f.at]
        elif f.kind in ("link_down", "link_up", "topology", "crash"):
            out.append((float(f.at), f.kind))
            if f.kind == "link_down" and f.end is not None:
                out.append((float(f.end), "link_up"))
    return sorted(set(out))


def analyse_run(run_dir: Path) -> dict[str, Any]:
    """The numbers and curves the experiment report needs from one finished run folder.

    Metrics (beside :func:`swarmrt.sweep.flat_metrics` of its summary), all from
    :mod:`swarmrt.metrics`: ``rmse_settled.<id>`` and ``rmse_settled_followers_mean`` (position
    RMSE over the settled window), ``E_transient_max`` (max E before it), ``E_late_max``,
    ``shape_late_max`` (followers' shape error), ``track_late_max`` (largest robot error),
    ``leader_late_max`` over the late window, ``track_mid_max`` over the middle third,
    ``v_peak`` / ``v_peak_early`` (largest |v| of a follower over the run / its first 5 s),
    ``held`` (finite and shape_late_max < the shape margin), ``diverged`` (non-finite, or
    track_late_max > DIVERGED_M and > GROWTH × track_mid_max: large *and* still growing — a
    large constant lag is not a divergence), ``converged`` (E stays below the convergence
    threshold from some time to the end), ``follower_convergence_s`` (the same for
    :func:`swarmrt.metrics.relative_error`, the followers' error to the leader's actual pose),
    ``final_position_error_max`` (largest follower error at the end).
    """
    topo = load_topology(run_dir / TOPOLOGY_COPY)
    summary = json.loads((run_dir / SUMMARY).read_text(encoding="utf-8"))
    path = run_dir / TIMESERIES
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    ts = M.load_timeseries(path)
    t = ts["t"]
    T = float(t[-1])
    settle, late = SETTLE_FRACTION * T, (1.0 - LATE_FRACTION) * T
    E = M.total_error(ts, topo)
    track = M.formation_errors(ts, topo)
    shape = M.shape_error(ts, topo)
    margin = M.shape_margin(topo)
    fol = topo.follower_ids
    lead = topo.leader_id
    lw, ew = t >= late - 1e-9, t < settle - 1e-9
    finite = bool(np.isfinite(E).all() and np.isfinite(shape).all())

    def mx(y: np.ndarray, sel: np.ndarray) -> float | None:
        if not sel.any():
            return None
        v = float(np.max(y[sel]))
        return v if math.isfinite(v) else None

    m: dict[str, Any] = dict(flat_metrics(summary))
    for rid in topo.robot_ids:
        m[f"rmse_settled.{rid}"] = M.window_rmse(t, track[rid], settle)
    vals = [m[f"rmse_settled.{f}"] for f in fol]
    m["rmse_settled_followers_mean"] = (None if any(v is None for v in vals)
                                        else float(np.mean(vals)))
    m["E_transient_max"] = mx(E, ew)
    m["E_late_max"] = mx(E, lw)
    m["shape_late_max"] = mx(shape, lw)
    m["shape_max"] = mx(shape, np.ones_like(lw))
    mid = ~ew & ~lw
    m["track_late_max"] = (None if not finite else
                           max(float(np.max(track[r][lw])) for r in topo.robot_ids))
    m["track_mid_max"] = (None if not finite or not mid.any() else
                          max(float(np.max(track[r][mid])) for r in topo.robot_ids))
    m["leader_late_max"] = mx(track[lead], lw)
    speeds = np.max(np.abs(np.vstack([ts[f"{f}.v"] for f in fol])), axis=0)
    m["v_peak"] = mx(speeds, np.ones_like(lw))
    m["v_peak_early"] = mx(speeds, t < 5.0)
    m["finite"] = finite
    m["shape_margin"] = margin
    m["held"] = bool(finite and m["shape_late_max"] is not None and m["shape_late_max"] < margin)
    late_max, mid_max = m["track_late_max"] or 0.0, m["track_mid_max"] or 0.0
    m["diverged"] = bool(not finite or (late_max > DIVERGED_M and late_max > GROWTH * mid_max))
    m["converged"] = summary.get("convergence_time_s") is not None
    m["convergence_threshold"] = summary.get("convergence_threshold")
    m["follower_convergence_s"] = M.convergence_time(t, M.relative_error(ts, topo),
                                                     topo.metrics.convergence_threshold)
    finals = [m.get(f"final_position_error.{f}") for f in fol]
    m["final_position_error_max"] = (None if any(v is None for v in finals) else max(finals))
    m["duration_s"] = T

    events: list[dict[str, Any]] = []
    evs = [(te, k) for te, k in event_times(topo) if te <= T]
    starts = sorted({te for te, _ in evs})
    for te, kind in evs:
        nxt = [s for s in starts if s > te + 1e-9]
        until = nxt[0] if nxt else T + topo.sim.dt
        events.append({
            "t": te, "kind": kind, "until": until,
            "E": M.recovery(t, E, te, until),
            "leader": M.recovery(t, track[lead], te, until),
            "shape": M.recovery(t, shape, te, until),
        })

    n = max(1, round(CURVE_S / topo.sim.dt))
    curves = {
        "t": _bucket_pick(t, n),
        "E": _bucket_max(E, n),
        "shape": _bucket_max(shape, n),
        "track": {rid: _bucket_max(track[rid], n) for rid in topo.robot_ids},
        "speed": _bucket_max(speeds, n),
        "xy": {rid: (_bucket_pick(ts[f"{rid}.x"], n), _bucket_pick(ts[f"{rid}.y"], n))
               for rid in topo.robot_ids},
        "ref": (_bucket_pick(ts["ref.x"], n), _bucket_pick(ts["ref.y"], n)),
    }
    f = summary.get("faults") or {}
    fsum = {"total": f.get("total"), "crashes": f.get("crashes", []),
            "restarts": f.get("restarts", []), "disturbances": len(f.get("disturbances", [])),
            "topology_switches": len(f.get("topology_switches", []))}
    return {"metrics": m, "events": events, "curves": curves, "sha256": digest,
            "faults": fsum, "robots": {rid: summary["robots"][rid] for rid in topo.robot_ids}}


def _watch_up_run(run_dir: Path, done: threading.Event, stalled: list[str]) -> None:
    """SIGTERM this worker (``run_up`` then stops its processes and returns) when the run's
    record has not grown for UP_STALL_S seconds, or the run is older than UP_CAP_S."""
    t0 = last_change = time.monotonic()
    last_size = -1
    while not done.wait(1.0):
        path = run_dir / TIMESERIES
        size = path.stat().st_size if path.exists() else -1
        now = time.monotonic()
        if size != last_size:
            last_size, last_change = size, now
        if now - last_change > UP_STALL_S or now - t0 > UP_CAP_S:
            stalled.append(f"stopped by the experiments watchdog: the record did not grow for "
                           f"{now - last_change:.0f} s (run age {now - t0:.0f} s)")
            os.kill(os.getpid(), signal.SIGTERM)
            return


def run_and_analyse(job: dict[str, Any]) -> dict[str, Any]:
    """A pool worker: :func:`swarmrt.sweep.run_point`, then :func:`analyse_run`; never raises.

    An ``up`` run is watched (:func:`_watch_up_run`): a run whose processes stop making progress
    is stopped and reported failed instead of blocking the report.
    """
    run_dir = Path(job["run_dir"])
    if job["runtime"] == "up" and threading.current_thread() is threading.main_thread():
        done, stalled = threading.Event(), []
        previous = signal.signal(signal.SIGTERM, lambda s, f: None)  # run_up installs its own
        watch = threading.Thread(target=_watch_up_run, args=(run_dir, done, stalled),
                                 daemon=True)
        watch.start()
        try:
            res = run_point(job)
        finally:
            done.set()
            watch.join()
            signal.signal(signal.SIGTERM, previous)
        if stalled:
            res["ok"], res["error"] = False, f"{res.get('error')}; {stalled[0]}"
    else:
        res = run_point(job)
    if res["ok"]:
        try:
            res["analysis"] = analyse_run(run_dir)
        except Exception as exc:  # reported as a failed run
            res["ok"] = False
            res["error"] = f"analysis: {type(exc).__name__}: {exc}"
    if not job.get("keep"):
        (run_dir / TIMESERIES).unlink(missing_ok=True)
    return res


# ----------------------------------------------------------------------------------------------
# planning and running


@dataclass
class _Pending:
    key: tuple
    job: dict[str, Any]
    owners: list[RunResult]


def _run_key(d: SweepDef, run: SweepRun) -> tuple:
    return (str(d.topology), tuple(run.overrides), tuple(run.faults), d.runtime)


class _Planner:
    """Turns cases into unique jobs; results are filled into every RunResult that shares one."""

    def __init__(self, runs_dir: Path, keep: bool):
        self.runs_dir = runs_dir
        self.keep = keep
        self.done: dict[tuple, dict[str, Any]] = {}
        self.pending: dict[tuple, _Pending] = {}
        self.first: dict[tuple, str] = {}
        self.count = 0

    def add(self, exp: str, case: CaseResults, d: SweepDef, params: Sequence[str],
            folder: Path) -> list[RunResult]:
        try:
            _, runs = plan_sweep(d.topology, params, faults=d.faults, sets=d.sets,
                                 repeat=d.repeat, runtime=d.runtime, out=folder)
        except SweepError as exc:
            raise ExperimentError(f"experiments/{exp}.toml, case {case.name}: {exc}") from None
        added: list[RunResult] = []
        for run in runs:
            key = _run_key(d, run)
            rr = RunResult(experiment=exp, case=case.name, params=run.params, repeat=run.repeat,
                           seed=run.seed, runtime=d.runtime, overrides=run.overrides,
                           faults=run.faults, run_dir=run.run_dir)
            if key in self.first:
                rr.shared_with = self.first[key]
            else:
                self.first[key] = f"{exp}/{case.name}"
            if key in self.done:
                _fill(rr, self.done[key])
            elif key in self.pending:
                self.pending[key].owners.append(rr)
            else:
                job = {"index": self.count, "topology": str(d.topology),
                       "overrides": run.overrides, "faults": run.faults, "run_dir": run.run_dir,
                       "runtime": d.runtime, "keep": self.keep}
                self.count += 1
                self.pending[key] = _Pending(key, job, [rr])
            case.runs.append(rr)
            added.append(rr)
        return added

    def execute(self, workers: int, progress: Callable[[int, int, str], None] | None) -> int:
        """Run every pending job (``up`` jobs first: they are the longest); returns the count."""
        todo = sorted(self.pending.values(), key=lambda p: p.job["runtime"] != "up")
        self.pending = {}
        if not todo:
            return 0
        by_index = {p.job["index"]: p for p in todo}
        total, done = len(todo), 0

        def finish(res: dict[str, Any]) -> None:
            nonlocal done
            p = by_index[res["index"]]
            self.done[p.key] = res
            for rr in p.owners:
                _fill(rr, res)
            done += 1
            if progress is not None:
                o = p.owners[0]
                label = f"{o.experiment}/{o.case} {_label(o.params)}"
                progress(done, total, label + ("" if res["ok"] else f" FAILED: {res['error']}"))

        workers = max(1, min(workers, total))
        if workers == 1:
            for p in todo:
                finish(run_and_analyse(p.job))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                futs = {pool.submit(run_and_analyse, p.job) for p in todo}
                while futs:
                    ready, futs = wait(futs, return_when=FIRST_COMPLETED)
                    for fut in ready:
                        finish(fut.result())
        return total


def _label(params: Mapping[str, Any]) -> str:
    return " ".join(f"{k.removeprefix('fault.')}={v}" for k, v in params.items()) or "base"


def _fill(rr: RunResult, res: Mapping[str, Any]) -> None:
    rr.ok, rr.error, rr.wall_s = bool(res["ok"]), res.get("error"), res.get("wall_s")
    a = res.get("analysis")
    if a:
        rr.metrics = a["metrics"]
        rr.events = a["events"]
        rr.curves = a["curves"]
        rr.sha256 = a["sha256"]
        rr.fault_summary = a["faults"]
    else:
        rr.metrics = dict(res.get("metrics") or {})


def run_experiments(
    folder: Path = DEFAULT_FOLDER,
    out: Path = DEFAULT_OUT,
    *,
    runtime: Runtime = "sim",
    quick: bool = False,
    runs_dir: Path | None = None,
    jobs: int | None = None,
    keep_runs: bool = False,
    up_check: bool | None = None,
    only: Sequence[str] = (),
    progress: Callable[[int, int, str], None] | None = None,
    log: Callable[[str], None] | None = None,
) -> Results:
    """Run every experiment of ``folder`` and write the report into ``out`` (see module doc).

    ``up_check``: also run the files marked ``up_check = true`` (processes; default: not in
    ``quick`` mode). Returns the results (``out/README.md`` is written).
    """
    from swarmrt import paperclaims

    if runtime not in ("sim", "up"):
        raise ExperimentError(f"--runtime {runtime!r}: use sim or up")
    if up_check is None:
        up_check = not quick
    root = Path.cwd()
    exps = load_experiments(folder, only)
    skipped = [e.id for e in exps if e.spec.up_check and not up_check]
    exps = [e for e in exps if e.id not in skipped]
    runs_dir = runs_dir or Path("runs") / f"experiments-{time.strftime('%Y%m%d-%H%M%S')}"
    runs_dir.mkdir(parents=True, exist_ok=True)
    planner = _Planner(runs_dir, keep_runs)
    results = Results(experiments={}, runtime=runtime, quick=quick, out=out, runs_dir=runs_dir,
                      root=root, skipped=skipped)
    for exp in exps:
        er = ExperimentResults(exp)
        results.experiments[exp.id] = er
        for case in exp.spec.case:
            if quick and not case.quick:
                continue
            d = case_definition(exp, case, quick=quick, runtime=runtime)
            cr = CaseResults(case.name, case.label, d)
            er.cases[case.name] = cr
            planner.add(exp.id, cr, d, d.params, runs_dir / exp.id / case.name)
    workers = jobs or (1 if runtime == "up" else max(1, os.cpu_count() or 1))
    results.jobs = workers
    t0, c0 = time.perf_counter(), _cpu_s()
    n = len(planner.pending)
    if log:
        shared = sum(len(c.runs) for e in results.experiments.values() for c in e.cases.values())
        log(f"{n} runs ({shared} with shared ones) on {workers} worker(s); run folders in "
            f"{runs_dir}")
    unique = planner.execute(workers, progress)
    rounds = 1
    while rounds < MAX_ROUNDS:
        extra = paperclaims.refinements(results)
        if not extra:
            break
        rounds += 1
        for exp_id, case_name, point in extra:
            cr = results.experiments[exp_id].cases[case_name]
            params = merge_params(cr.definition.params, [f"{k}={v}" for k, v in point.items()])
            planner.add(exp_id, cr, cr.definition, params,
                        runs_dir / exp_id / case_name / f"round{rounds}-{len(cr.runs)}")
        if log:
            log(f"round {rounds}: {len(planner.pending)} more runs")
        unique += planner.execute(workers, progress)
    results.wall_s = time.perf_counter() - t0
    results.cpu_s = _cpu_s() - c0
    results.unique_runs = unique
    results.rounds = rounds
    out.mkdir(parents=True, exist_ok=True)
    sections, verdicts, checks = paperclaims.build(results)
    write_page(out, results, sections, verdicts, checks)
    write_results_json(runs_dir / RESULTS_JSON, results, verdicts, checks)
    return results


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended (pool workers are reaped
    when the pool closes; the processes of an ``up`` run by their worker)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


# ----------------------------------------------------------------------------------------------
# the page


def _git_commit(root: Path) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, check=True,
                             capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "swarmrt", "agents",
                                "experiments", "topologies"], cwd=root, capture_output=True,
                               text=True, timeout=10).stdout.strip()
        return out.stdout.strip() + (" + uncommitted changes" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def write_page(out: Path, results: Results, sections: Sequence[Any], verdicts: Sequence[Any],
               checks: Sequence[Any]) -> Path:
    """``out/README.md``: verdict table, definitions, each experiment's section, the checks."""
    from swarmrt import paperclaims

    runs = list(results.all_runs())
    failed = [r for r in runs if not r.ok]
    cmd = "swarmrt experiments" + (" --quick" if results.quick else "") + (
        f" --runtime {results.runtime}" if results.runtime != "sim" else "")
    if results.out.resolve() != (results.root / DEFAULT_OUT).resolve():
        cmd += f" --out {results.out}"
    lines = [
        "# The paper's experiments, re-run",
        "",
        f"Generated by `{cmd}` — do not edit by hand; run the command again. "
        f"{time.strftime('%Y-%m-%d %H:%M')}, swarmrt at git {_git_commit(results.root)}; "
        f"{results.unique_runs} distinct runs ({len(runs)} with the ones experiments share) in "
        f"{results.wall_s:.0f} s wall on {results.jobs} worker(s) of a "
        f"{os.cpu_count()}-core machine ({results.cpu_s:.0f} CPU-seconds, so ≈ "
        f"{_span(results.cpu_s / max(1, results.jobs))} on {results.jobs} idle cores); "
        f"runtime `{results.runtime}`"
        + (" (the process-runtime checks as processes, `swarmrt up`)"
           if results.runtime == "sim" and any(r.runtime == "up" for r in runs) else "")
        + (", **QUICK MODE: short runs and few points, the numbers below are not the "
           "experiments' figures**" if results.quick else "") + ".",
        "",
    ]
    if results.skipped:
        lines += [f"Not run here: {', '.join(results.skipped)} (processes; `--up-check`).", ""]
    if failed:
        lines += [f"**{len(failed)} run(s) failed**: "
                  + "; ".join(f"{r.experiment}/{r.case} {_label(r.params)}: {r.error}"
                              for r in failed[:5]), ""]
    lines += paperclaims.summary_lines(verdicts, checks)
    lines += paperclaims.definitions_lines(results)
    for sec in sections:
        lines += ["", f"## {sec.title}", ""]
        lines += sec.lines
    page = out / PAGE
    previous = page.read_text(encoding="utf-8") if page.is_file() else None
    lines += ["", *paperclaims.changes_lines(previous, verdicts)]
    lines += ["", "## Re-running one experiment", "",
              "Each case above is one `swarmrt sweep` (its command is printed with it); the "
              f"files are in [`experiments/`]({paperclaims.experiments_link(results)}) (format: "
              f"[`experiments/README.md`]({paperclaims.experiments_link(results, 'README.md')}))."
              " The whole page: `"
              + cmd + "`.", ""]
    page.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return page


def _span(seconds: float) -> str:
    """A duration for a reader: seconds under 2 min, else minutes."""
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


def write_results_json(path: Path, results: Results, verdicts: Sequence[Any],
                       checks: Sequence[Any]) -> None:
    """Every run's parameters and metrics, and the verdicts, beside the run folders."""
    doc = {
        "runtime": results.runtime, "quick": results.quick, "wall_s": results.wall_s,
        "unique_runs": results.unique_runs,
        "verdicts": [v.as_dict() for v in verdicts],
        "checks": [c.as_dict() for c in checks],
        "runs": [{"experiment": r.experiment, "case": r.case, "params": r.params,
                  "repeat": r.repeat, "seed": r.seed, "runtime": r.runtime, "ok": r.ok,
                  "error": r.error, "run_dir": r.run_dir, "shared_with": r.shared_with,
                  "sha256": r.sha256, "metrics": _jsonable(r.metrics), "events": r.events}
                 for r in results.all_runs()],
    }
    write_json_atomic(path, _jsonable(doc))


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


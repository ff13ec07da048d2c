"""Parameter sweeps: the cross product of ``--param`` values, run in parallel, tabulated, plotted.

``swarmrt sweep TOPOLOGY --param KEY=V1,V2,… [--param …] [--fault TEMPLATE …] [--set K=V …]
[--runtime sim|up] [--repeat N] [--jobs J] [--out DIR]``

A ``--param`` KEY is one of (values are TOML values, split at top-level commas, so
``robots.R1.pose=[0,0,1],[1,1,0]`` gives two poses):

* any ``--set`` key: ``estimator.gamma=5,10,20``, ``follower.controller=pd,kanayama``;
* ``fault.KIND.KEY``: sets KEY on every ``--fault`` of kind KIND given to the sweep, or, when the
  sweep has none of that kind, adds ``KIND KEY=value`` (links = ``"*"``):
  ``fault.delay.ms=0,50,100,200``, ``fault.loss.rate=0,0.1,0.2``. (``[[faults]]`` of the file are
  left as they are.)
* a NAME without dots used as ``{NAME}`` in a ``--fault`` template:
  ``--fault 'delay links=R1->R2 ms={d}' --param d=0,100``.

``--repeat N`` runs each point N times, repeat r with ``sim.seed`` = the point's seed + r (repeat 0
is the point itself). Points run in parallel in a ``spawn`` process pool, up to ``--jobs``
(default: the core count for ``sim``; 1 for ``up``, whose every run is already one process per
robot). ``--runtime up`` uses :func:`swarmrt.runtime.up.run_up`.

Output folder: ``sweep.json`` (the definition, every run's parameters, seed, folder, status and
metrics), ``sweep.csv`` (one row per run), ``plots/<metric>__<param>.png`` (each metric against
each parameter: one line per combination of the other parameters, the mean over repeats with
min–max bars), ``runs/<nnn>-<point>/`` (each run's own folder with ``summary.json``).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import multiprocessing
import os
import re
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

from swarmrt.faults import KINDS, PROCESS_KINDS, parse_value, split_top_level
from swarmrt.run import SUMMARY, write_json_atomic
from swarmrt.topology import TopologyError, load_topology

Runtime = Literal["sim", "up"]
SWEEP_JSON = "sweep.json"
SWEEP_CSV = "sweep.csv"
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class SweepError(ValueError):
    """A sweep that cannot run; ``str`` is one line naming the option and the fix."""


@dataclass(frozen=True)
class Param:
    """One ``--param``: its key, the value texts as given, and what it sets.

    target: ``"set"`` (a ``--set`` key), ``"fault"`` (``fault.KIND.KEY``) or ``"placeholder"``.
    """

    key: str
    texts: tuple[str, ...]
    target: str

    @property
    def values(self) -> list[Any]:
        return [parse_value(t) for t in self.texts]


@dataclass
class SweepRun:
    """One run of the sweep (a point of the cross product, one repeat)."""

    index: int
    point: int
    repeat: int
    params: dict[str, Any]
    overrides: list[str]
    faults: list[str]
    run_dir: str
    seed: int | None = None
    ok: bool = False
    error: str | None = None
    wall_s: float | None = None
    metrics: dict[str, float | None] = field(default_factory=dict)


@dataclass
class SweepResult:
    out: Path
    runs: list[SweepRun]
    plots: list[Path]

    @property
    def failed(self) -> list[SweepRun]:
        return [r for r in self.runs if not r.ok]


# ----------------------------------------------------------------------------------------------
# definition


def parse_param(text: str, templates: Sequence[str] = ()) -> Param:
    """``KEY=V1,V2,…`` → :class:`Param` (see the module doc for the three kinds of KEY)."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    where = f"--param {text!r}"
    if not sep or not key:
        raise SweepError(f"{where}: expected KEY=V1,V2,… — fix: e.g. --param estimator.gamma=5,10")
    texts = tuple(split_top_level(rest, ","))
    if not texts:
        raise SweepError(f"{where}: no values — fix: give at least one value after '='")
    if any("{" + key + "}" in t for t in templates):
        if not _NAME.match(key):
            raise SweepError(f"{where}: a placeholder name is letters, digits and '_' only")
        return Param(key, texts, "placeholder")
    if key.startswith("fault."):
        parts = key.split(".")
        if len(parts) != 3 or parts[1] not in KINDS or not parts[2]:
            raise SweepError(f"{where}: a fault parameter is fault.KIND.KEY with KIND one of "
                             f"{', '.join(KINDS)} — fix: e.g. --param fault.delay.ms=0,50,100")
        return Param(key, texts, "fault")
    if "." not in key:
        raise SweepError(f"{where}: {key!r} is neither a --set key (section.key) nor a "
                         f"placeholder {{{key}}} of a --fault template — fix: use e.g. "
                         f"estimator.gamma, fault.delay.ms, or add {{{key}}} to a --fault")
    return Param(key, texts, "set")


def _set_fault_key(fault: str, key: str, value: str) -> str:
    """``fault`` with ``key=value`` replaced (or appended)."""
    tokens = split_top_level(fault, " ")
    out, done = tokens[:1], False
    for tok in tokens[1:]:
        k = tok.partition("=")[0].strip()
        if k == key:
            out.append(f"{key}={value}")
            done = True
        else:
            out.append(tok)
    if not done:
        out.append(f"{key}={value}")
    return " ".join(out)


def _fault_kind(fault: str) -> str:
    tokens = split_top_level(fault, " ")
    first = tokens[0] if tokens else ""
    return first.partition("=")[2].strip() if first.startswith("kind=") else first


def point_inputs(
    params: Sequence[Param], choice: Sequence[str], sets: Sequence[str], templates: Sequence[str]
) -> tuple[list[str], list[str]]:
    """(``--set`` overrides, ``--fault`` strings) of one point (``choice``: one text per param)."""
    overrides = list(sets)
    faults = list(templates)
    for p, text in zip(params, choice, strict=True):
        if p.target == "set":
            overrides.append(f"{p.key}={text}")
        elif p.target == "placeholder":
            faults = [f.replace("{" + p.key + "}", text) for f in faults]
    for p, text in zip(params, choice, strict=True):
        if p.target != "fault":
            continue
        _, kind, key = p.key.split(".")
        hits = [i for i, f in enumerate(faults) if _fault_kind(f) == kind]
        if hits:
            for i in hits:
                faults[i] = _set_fault_key(faults[i], key, text)
        else:
            faults.append(f"{kind} {key}={text}")
    return overrides, faults


def _slug(params: Mapping[str, str]) -> str:
    s = "_".join(f"{k.removeprefix('fault.')}={v}" for k, v in params.items()) or "base"
    return re.sub(r"[^A-Za-z0-9_.=+-]+", "-", s)[:80]


def plan_sweep(
    topology_path: Path,
    params: Sequence[str],
    *,
    faults: Sequence[str] = (),
    sets: Sequence[str] = (),
    repeat: int = 1,
    runtime: Runtime = "sim",
    out: Path,
) -> tuple[list[Param], list[SweepRun]]:
    """Expand and validate every run before any starts (a bad point fails the whole sweep)."""
    if repeat < 1:
        raise SweepError(f"--repeat {repeat}: must be ≥ 1")
    parsed = [parse_param(p, faults) for p in params]
    keys = [p.key for p in parsed]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise SweepError(f"--param {dup}: given twice — fix: give each parameter once")
    for t in faults:
        left = re.findall(r"\{([A-Za-z_][A-Za-z0-9_]*)\}", t)
        unknown = [n for n in left if n not in keys]
        if unknown:
            raise SweepError(f"--fault {t!r}: placeholder {{{unknown[0]}}} has no --param "
                             f"— fix: add --param {unknown[0]}=V1,V2,…")
    runs: list[SweepRun] = []
    combos = list(itertools.product(*[p.texts for p in parsed])) if parsed else [()]
    for point, choice in enumerate(combos):
        overrides, fs = point_inputs(parsed, choice, sets, faults)
        label = dict(zip(keys, choice, strict=True))
        try:
            topo = load_topology(topology_path, overrides, fs)
        except TopologyError as exc:
            at = ", ".join(f"{k}={v}" for k, v in label.items()) or "the base point"
            raise SweepError(f"at {at}: {exc}") from None
        if runtime == "sim" and any(f.kind in PROCESS_KINDS for f in topo.faults):
            raise SweepError("crash faults need processes — fix: use --runtime up")
        base_seed = topo.sim.seed
        for r in range(repeat):
            ov = overrides + ([f"sim.seed={base_seed + r}"] if r else [])
            idx = len(runs)
            name = f"{idx:03d}-{_slug(label)}" + (f"-r{r}" if repeat > 1 else "")
            runs.append(SweepRun(
                index=idx, point=point, repeat=r,
                params={k: parse_value(v) for k, v in label.items()},
                overrides=ov, faults=fs, run_dir=str(out / "runs" / name), seed=base_seed + r,
            ))
    return parsed, runs


# ----------------------------------------------------------------------------------------------
# running


def flat_metrics(summary: Mapping[str, Any]) -> dict[str, float | None]:
    """The scalar metrics of a ``summary.json`` that a sweep tabulates and plots."""
    out: dict[str, float | None] = {}
    for key in ("E_final", "E_max", "convergence_time_s"):
        out[key] = summary.get(key)
    robots = summary.get("robots") or {}
    fol = [m["rmse_position"] for m in robots.values()
           if m.get("role") == "follower" and m.get("rmse_position") is not None]
    out["rmse_followers_mean"] = sum(fol) / len(fol) if fol else None
    for rid, m in robots.items():
        out[f"rmse_position.{rid}"] = m.get("rmse_position")
        out[f"final_position_error.{rid}"] = m.get("final_position_error")
    total = (summary.get("faults") or {}).get("total") or {}
    out["faults.drop_fraction"] = total.get("drop_fraction")
    out["faults.delivered"] = total.get("delivered")
    links = (summary.get("faults") or {}).get("links") or {}
    n = sum(lk["delivered"] for lk in links.values() if lk["latency"].get("mean_s") is not None)
    if n:
        out["faults.latency_mean_s"] = sum(
            lk["latency"]["mean_s"] * lk["delivered"] for lk in links.values()
            if lk["latency"].get("mean_s") is not None) / n
    else:
        out["faults.latency_mean_s"] = None
    return {k: (float(v) if v is not None and math.isfinite(float(v)) else None)
            for k, v in out.items()}


def _up_available() -> Callable[..., Any]:
    try:
        from swarmrt.runtime.up import run_up
    except ImportError as exc:
        raise SweepError(f"--runtime up: swarmrt.runtime.up.run_up is not available ({exc}) "
                         "— fix: use --runtime sim") from None
    return run_up


def run_point(job: dict[str, Any]) -> dict[str, Any]:
    """Run one sweep run (in a pool worker); never raises — errors come back as text."""
    t0 = time.perf_counter()
    out: dict[str, Any] = {"index": job["index"], "ok": False, "error": None, "metrics": {}}
    try:
        path = Path(job["topology"])
        topo = load_topology(path, job["overrides"], job["faults"])
        run_dir = Path(job["run_dir"])
        if job["runtime"] == "sim":
            from swarmrt.sim import run_sim

            summary = run_sim(topo, run_dir, topology_path=path, base_dir=path.parent).summary
        else:
            summary = _run_up(topo, path, run_dir, job)
        out["metrics"] = flat_metrics(summary)
        out["ok"] = bool(summary.get("complete", True))
        if not out["ok"]:
            out["error"] = "run incomplete"
    except Exception as exc:  # a failed point is reported, the sweep goes on
        out["error"] = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    out["wall_s"] = time.perf_counter() - t0
    return out


def _up_takes_faults() -> bool:
    import dataclasses

    from swarmrt.runtime.up import UpOptions

    return "faults" in {f.name for f in dataclasses.fields(UpOptions)}


def _run_up(topo: Any, path: Path, run_dir: Path, job: Mapping[str, Any]) -> dict[str, Any]:
    run_up = _up_available()
    from swarmrt.runtime.up import UpOptions

    kw: dict[str, Any] = {"overrides": tuple(job["overrides"])}
    if job["faults"]:
        if not _up_takes_faults():
            raise SweepError("swarmrt up does not take --fault yet (UpOptions has no 'faults')")
        kw["faults"] = tuple(job["faults"])
    res = run_up(topo, path, run_dir, UpOptions(**kw))
    if getattr(res, "error", None):
        raise RuntimeError(res.error)
    summary = getattr(res, "summary", None)
    if summary is None:
        summary = json.loads((run_dir / SUMMARY).read_text())
    return summary


def default_jobs(runtime: Runtime) -> int:
    return 1 if runtime == "up" else max(1, os.cpu_count() or 1)


def run_sweep(
    topology_path: str | Path,
    params: Sequence[str],
    *,
    faults: Sequence[str] = (),
    sets: Sequence[str] = (),
    runtime: Runtime = "sim",
    repeat: int = 1,
    out: str | Path,
    jobs: int | None = None,
    plots: bool = True,
    progress: Callable[[int, int, SweepRun], None] | None = None,
) -> SweepResult:
    """Plan, run (in parallel), and write ``sweep.json``, ``sweep.csv`` and the plots."""
    path = Path(topology_path)
    out = Path(out)
    if runtime not in ("sim", "up"):
        raise SweepError(f"--runtime {runtime!r}: use sim or up")
    if runtime == "up":
        _up_available()
    parsed, runs = plan_sweep(path, params, faults=faults, sets=sets, repeat=repeat,
                              runtime=runtime, out=out)
    if runtime == "up" and any(r.faults for r in runs) and not _up_takes_faults():
        raise SweepError("--runtime up: swarmrt up does not take --fault faults yet "
                         "(UpOptions has no 'faults') — fix: use --runtime sim")
    (out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = max(1, min(jobs or default_jobs(runtime), len(runs)))
    started = time.time()
    t0 = time.perf_counter()
    todo = [{"index": r.index, "topology": str(path), "overrides": r.overrides,
             "faults": r.faults, "run_dir": r.run_dir, "runtime": runtime} for r in runs]
    done = 0

    def finish(res: dict[str, Any]) -> None:
        nonlocal done
        run = runs[res["index"]]
        run.ok, run.error, run.metrics, run.wall_s = (res["ok"], res["error"], res["metrics"],
                                                       res["wall_s"])
        done += 1
        if progress is not None:
            progress(done, len(runs), run)

    if jobs == 1:
        for job in todo:
            finish(run_point(job))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            pending = {pool.submit(run_point, job) for job in todo}
            while pending:
                ready, pending = wait(pending, return_when=FIRST_COMPLETED)
                for fut in ready:
                    finish(fut.result())
    wall = time.perf_counter() - t0
    metric_names = _metric_names(runs)
    pngs = plot_sweep(out / "plots", parsed, runs, metric_names) if plots else []
    doc = {
        "topology": str(path.resolve()),
        "runtime": runtime,
        "repeat": repeat,
        "jobs": jobs,
        "params": [{"key": p.key, "target": p.target, "values": p.values} for p in parsed],
        "faults": list(faults),
        "sets": list(sets),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(started)),
        "wall_time_s": wall,
        "metrics": metric_names,
        "runs": [asdict(r) for r in runs],
        "plots": [str(p.relative_to(out)) for p in pngs],
    }
    write_json_atomic(out / SWEEP_JSON, doc)
    write_csv(out / SWEEP_CSV, parsed, runs, metric_names)
    return SweepResult(out=out, runs=runs, plots=pngs)


def _metric_names(runs: Sequence[SweepRun]) -> list[str]:
    names: list[str] = []
    for r in runs:
        for k in r.metrics:
            if k not in names:
                names.append(k)
    return names


def write_csv(path: Path, params: Sequence[Param], runs: Sequence[SweepRun],
              metrics: Sequence[str]) -> None:
    cols = ["index", "point", "repeat", "seed", *[p.key for p in params], "ok", "error",
            *metrics, "wall_s", "run_dir"]
    tmp = path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in runs:
            w.writerow([r.index, r.point, r.repeat, r.seed,
                        *[json.dumps(r.params[p.key]) if isinstance(r.params[p.key], list | dict)
                          else r.params[p.key] for p in params],
                        int(r.ok), r.error or "",
                        *["" if r.metrics.get(m) is None else repr(r.metrics[m]) for m in metrics],
                        "" if r.wall_s is None else f"{r.wall_s:.3f}", r.run_dir])
    os.replace(tmp, path)


# ----------------------------------------------------------------------------------------------
# plots


def _num(v: Any) -> float | None:
    if isinstance(v, bool):
        return None
    return float(v) if isinstance(v, int | float) else None


#: flat metric names (see :func:`flat_metrics`) → axis label with units; ``{}`` = the robot
METRIC_LABELS = {
    "E_final": "E at the end of the run [m, rad mixed]",
    "E_max": "largest E(t) [m, rad mixed]",
    "convergence_time_s": "convergence time [s]",
    "rmse_followers_mean": "followers' mean RMSE of position [m]",
    "rmse_position": "RMSE of position, {} [m]",
    "final_position_error": "final position error, {} [m]",
    "faults.drop_fraction": "fraction of estimates dropped",
    "faults.delivered": "estimates delivered",
    "faults.latency_mean_s": "mean estimate latency [s]",
}
#: the unit of a sweep parameter, by the last part of its key
PARAM_UNITS = {"ms": "ms", "jitter_ms": "ms", "duration": "s", "dt": "s", "start": "s",
               "end": "s", "at": "s", "restart_after": "s", "every": "s"}


def metric_label(name: str) -> str:
    """The axis label of a flat metric, with its unit (the name itself when unknown)."""
    if name in METRIC_LABELS:
        return METRIC_LABELS[name]
    head, _, rid = name.rpartition(".")
    return METRIC_LABELS[head].format(rid) if head in METRIC_LABELS else name


def param_label(key: str) -> str:
    """A sweep parameter's axis label: its key, and its unit when the key says (``ms``, s)."""
    unit = PARAM_UNITS.get(key.rsplit(".", 1)[-1])
    return f"{key} [{unit}]" if unit else key


def plot_sweep(folder: Path, params: Sequence[Param], runs: Sequence[SweepRun],
               metrics: Sequence[str]) -> list[Path]:
    """One PNG per (metric, parameter) that has data; nothing when the sweep has no parameter.
    Series of the other parameters' values are drawn with decreasing marker sizes and their
    own line styles, so that coinciding series stay visible."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not params:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for p in params:
        xs_text = list(p.texts)
        xs_num = [_num(v) for v in p.values]
        numeric = all(x is not None for x in xs_num)
        others = [q for q in params if q is not p]
        for m in metrics:
            fig = Figure(figsize=(6.4, 4.2), dpi=100)
            FigureCanvasAgg(fig)
            ax = fig.add_subplot()
            groups: dict[tuple, dict[str, list[float]]] = {}
            for r in runs:
                key = tuple(json.dumps(r.params[q.key]) for q in others)
                x = json.dumps(r.params[p.key])
                val = r.metrics.get(m) if r.ok else None
                groups.setdefault(key, {}).setdefault(x, []).append(
                    math.nan if val is None else val)
            any_data = False
            styles = ("-", "--", "-.", ":")
            for i, (key, by_x) in enumerate(groups.items()):
                xs, ys, lo, hi = [], [], [], []
                for n in range(len(xs_text)):
                    vals = by_x.get(json.dumps(p.values[n]), [])
                    good = [v for v in vals if not math.isnan(v)]
                    xs.append(xs_num[n] if numeric else n)
                    if good:
                        mean = sum(good) / len(good)
                        ys.append(mean)
                        lo.append(mean - min(good))
                        hi.append(max(good) - mean)
                        any_data = True
                    else:
                        ys.append(math.nan)
                        lo.append(0.0)
                        hi.append(0.0)
                label = ", ".join(f"{q.key}={json.loads(k)}"
                                  for q, k in zip(others, key, strict=True))
                ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=label or None,
                            ms=4 + 3 * (len(groups) - 1 - i), mfc="none" if i else None,
                            ls=styles[i % len(styles)], alpha=0.85)
            if not any_data:
                continue  # no run gave this metric: no empty plot
            if not numeric:
                ax.set_xticks(range(len(xs_text)), xs_text)
            ax.set_xlabel(param_label(p.key))
            ax.set_ylabel(metric_label(m))
            ax.set_title(f"{m} vs {p.key}")
            ax.grid(True, alpha=0.3)
            if others:
                ax.legend(fontsize="small")
            fig.tight_layout()
            name = re.sub(r"[^A-Za-z0-9_.=-]+", "-", f"{m}__{p.key}") + ".png"
            target = folder / name
            fig.savefig(target)
            written.append(target)
    return written

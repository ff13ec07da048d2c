"""Run folders and ``summary.json``: shared by ``swarmrt sim`` and ``swarmrt up``.

A run folder holds, from the moment the run starts, ``topology.toml`` (the topology exactly as
run: the file after ``--set``/``--duration`` overrides, re-validated) and ``run.json`` (mode,
clock, run id, source file, overrides); then ``timeseries.csv`` as the run goes and
``summary.json`` at its end. A run killed before its end leaves no summary (or one marked
incomplete): :func:`summarize_run` (``swarmrt summarize RUN_DIR``) rebuilds it from what was
recorded, marked ``"complete": false`` unless every tick was recorded.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmrt import __version__
from swarmrt.metrics import load_timeseries, run_metrics
from swarmrt.recorder import TIMESERIES
from swarmrt.topology import Topology

SUMMARY = "summary.json"
TOPOLOGY_COPY = "topology.toml"
RUN_INFO = "run.json"


class RunFolderError(ValueError):
    """A run folder cannot be summarized; the message says why and what to do."""


def default_run_dir(topology: Topology, root: str | Path = "runs") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{stamp}-{topology.name}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}")
    return path


def _absolute_agents(data: Any, base: Path) -> Any:
    """``agent = "file.py:Class"`` and ``[agents] modules`` file entries made absolute (they were
    relative to the source file's folder; the copy lives in the run folder)."""
    if isinstance(data, dict):
        out = {}
        for key, value in data.items():
            if key == "agent" and isinstance(value, str) and ":" in value:
                file, _, cls = value.rpartition(":")
                if file.endswith(".py") and not Path(file).is_absolute():
                    value = f"{(base / file).resolve()}:{cls}"
            elif key == "modules" and isinstance(value, list):  # [agents] modules: files too
                from swarmrt.agent import is_module_path

                value = [str((base / v).resolve())
                         if isinstance(v, str) and is_module_path(v) and not Path(v).is_absolute()
                         else v for v in value]
            out[key] = _absolute_agents(value, base)
        return out
    if isinstance(data, list):
        return [_absolute_agents(v, base) for v in data]
    return data


def write_run_start(
    run_dir: Path,
    topology: Topology,
    topology_path: str | Path | None,
    *,
    mode: str,
    clock: str,
    overrides: Sequence[str] = (),
    run_id: str | None = None,
) -> None:
    """Write ``topology.toml`` (the validated model, None fields left out) and ``run.json`` into
    ``run_dir`` at the start of a run, so that a run killed at any moment can be summarized."""
    import tomli_w

    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    source = str(Path(topology_path).resolve()) if topology_path is not None else None
    data = topology.model_dump(mode="json", exclude_none=True)
    if topology_path is not None:
        data = _absolute_agents(data, Path(topology_path).resolve().parent)
    header = [f"# The topology of this run as it ran (swarmrt {__version__}, {mode}, {clock}).",
              f"# Source: {source or '(built in memory)'}"]
    header += [f"# --set {ov}" for ov in overrides]
    header.append("# `swarmrt summarize RUN_DIR` reads it to rebuild summary.json after a crash.")
    text = "\n".join(header) + "\n\n" + tomli_w.dumps(data)
    tmp = run_dir / (TOPOLOGY_COPY + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, run_dir / TOPOLOGY_COPY)
    write_json_atomic(run_dir / RUN_INFO, {
        "swarmrt_version": __version__,
        "mode": mode,
        "clock": clock,
        "run_id": run_id,
        "topology": source,
        "overrides": list(overrides),
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    })


def summarize_run(run_dir: str | Path, *, force: bool = False,
                  wall_time_s: float | None = None) -> dict[str, Any]:
    """Rebuild ``summary.json`` of ``run_dir`` from its ``timeseries.csv`` and write it.

    The summary holds the metrics of what was recorded (a killed run's last, partial line is
    dropped), ``"complete"`` = every tick of the run was recorded, ``"rebuilt": true`` and
    ``"recorded_until_s"``. Per-process counters are not in the record: absent, unless ``force``
    replaces a ``summary.json`` the run wrote (kept otherwise), whose entries the record cannot
    give (faults, events, processes, wall time …) are carried over and listed in
    ``"kept_from_run_summary"``.
    """
    from swarmrt.topology import load_topology

    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunFolderError(f"{run_dir}: no such run folder")
    previous: dict[str, Any] = {}
    if (run_dir / SUMMARY).exists():
        if not force:
            raise RunFolderError(f"{run_dir / SUMMARY} exists (the run wrote it); "
                                 "--force rebuilds it from the record")
        try:
            previous = json.loads((run_dir / SUMMARY).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            previous = {}  # unreadable: rebuilt from the record alone
        if not isinstance(previous, dict):
            previous = {}
    ts_path, topo_path = run_dir / TIMESERIES, run_dir / TOPOLOGY_COPY
    if not topo_path.exists():
        raise RunFolderError(f"{topo_path} is missing (a run of an older swarmrt, or not a run "
                             "folder): nothing says which topology was run")
    if not ts_path.exists() or not ts_path.read_text(encoding="utf-8").startswith("k,"):
        raise RunFolderError(f"{ts_path}: nothing was recorded (the run stopped before its "
                             "first tick)")
    info: dict[str, Any] = {}
    if (run_dir / RUN_INFO).exists():
        info = json.loads((run_dir / RUN_INFO).read_text(encoding="utf-8"))
    topology = load_topology(topo_path)
    ts = load_timeseries(ts_path)
    extra: dict[str, Any] = {"rebuilt": True, "run_id": info.get("run_id")}
    missing = missing_robot_ticks(ts, topology)
    if missing:
        extra["missing_robot_ticks"] = missing
    # complete: every tick recorded, with every robot's command (robots whose crash the
    # scenario plans excepted), and no error said by the run's own summary
    complete = (len(ts["t"]) == topology.ticks + 1 and not missing
                and not previous.get("error"))
    if wall_time_s is None and isinstance(previous.get("wall_time_s"), int | float):
        wall_time_s = previous["wall_time_s"]
    summary = build_summary(run_dir, topology, None, mode=info.get("mode", "unknown"),
                            clock=info.get("clock", "unknown"), wall_time_s=wall_time_s,
                            complete=complete, extra=extra)
    summary["topology"] = info.get("topology")
    # what the record does not hold (faults, events, processes, real-time figures) is kept from
    # the summary the run wrote, and listed
    kept = [k for k in previous if k not in summary]
    summary.update({k: previous[k] for k in kept})
    if previous:
        summary["kept_from_run_summary"] = kept
    write_json_atomic(run_dir / SUMMARY, summary)
    return summary


def missing_robot_ticks(ts: dict[str, Any], topology: Topology) -> dict[str, int]:
    """Robot → rows recorded without its command (``R.v`` is nan: its process was gone or
    silent), for robots whose crash the scenario does not plan."""
    import math

    from swarmrt.chaos import crash_schedule

    planned = {f.robot for f in crash_schedule(topology)}
    out = {}
    for rid in topology.robot_ids:
        col = ts.get(f"{rid}.v")
        if rid in planned or col is None:
            continue
        n = sum(1 for v in col if math.isnan(float(v)))
        if n:
            out[rid] = n
    return out


def write_json_atomic(path: Path, data: Any) -> None:
    """Write ``path`` whole or not at all (no ``.tmp`` left when the disk is full)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def law_choices(topology: Topology) -> dict[str, Any]:
    """The readings of the paper a run made, named in summary.json and in the table's title:
    where γ sits in (43), which Ω (69) divides by, the command limits (None = none), and when a
    pinned follower hears the leader (always the previous tick: the hosts' timing rule)."""
    v_max, w_max = topology.follower.limits()
    return {
        "estimator_reading": topology.estimator.reading,
        "follower_omega": topology.follower.omega,
        "follower_limits": {"v_max": v_max if math.isfinite(v_max) else None,
                            "omega_max": w_max if math.isfinite(w_max) else None},
        "leader_heard": "previous tick",
    }


def build_summary(
    run_dir: Path,
    topology: Topology,
    topology_path: str | Path | None,
    *,
    mode: str,
    clock: str,
    wall_time_s: float | None,
    complete: bool = True,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Summary of a run folder from its time series (and ``extra`` counters)."""
    ts = load_timeseries(run_dir / TIMESERIES)
    summary: dict[str, Any] = {
        "swarmrt_version": __version__,
        # absolute, so that `swarmrt report` finds the file from any working directory
        "topology": str(Path(topology_path).resolve()) if topology_path is not None else None,
        "name": topology.name,
        "mode": mode,
        "clock": clock,
        "complete": complete,
        "duration_s": topology.sim.duration,
        "dt": topology.sim.dt,
        "ticks": topology.ticks,
        "integrator": topology.sim.integrator,
        "wall_time_s": wall_time_s,
        "seed": topology.sim.seed,
        "leader_form": topology.leader.form,
        "estimator": topology.estimator.kind,
        "follower_controller": topology.follower.controller,
        **law_choices(topology),
        "timeseries": TIMESERIES,
    }
    summary.update(run_metrics(ts, topology))
    # the topology exactly as run (after --set/--duration overrides), for `swarmrt report`
    summary["topology_effective"] = topology.model_dump(mode="json")
    if wall_time_s and summary.get("recorded_until_s") is not None:
        # simulated seconds recorded per wall second: an interrupted run covered less than
        # sim.duration in that wall time
        summary["real_time_factor"] = summary["recorded_until_s"] / wall_time_s
    if extra:
        summary.update(extra)
    return summary

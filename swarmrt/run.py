"""Run folders and ``summary.json``: shared by ``swarmrt sim`` and ``swarmrt up``."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

from swarmrt import __version__
from swarmrt.metrics import load_timeseries, run_metrics
from swarmrt.recorder import TIMESERIES
from swarmrt.topology import Topology

SUMMARY = "summary.json"


def default_run_dir(topology: Topology, root: str | Path = "runs") -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{stamp}-{topology.name}"
    path, n = base, 1
    while path.exists():
        n += 1
        path = Path(f"{base}-{n}")
    return path


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")
    os.replace(tmp, path)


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
        "timeseries": TIMESERIES,
    }
    summary.update(run_metrics(ts, topology))
    # the topology exactly as run (after --set/--duration overrides), for `swarmrt report`
    summary["topology_effective"] = topology.model_dump(mode="json")
    if wall_time_s:
        summary["real_time_factor"] = topology.sim.duration / wall_time_s
    if extra:
        summary.update(extra)
    return summary

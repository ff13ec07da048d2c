"""The figures of a run that say whether real time held the formation.

    python scripts/rtcheck.py RUN_DIR [RUN_DIR …] [--mark T] [--threshold 1.0] [--json]

Per run folder (``swarmrt sim`` or ``swarmrt up``): E_final, E_max, the first time E stayed below
the threshold for 1 s (``settled_s``), E's largest value after it (``late_max``), how often E rose
above the threshold again (``excursions``); for ``up``: the plant's deadline misses, tick jitter,
``cmd_vel`` watchdog stops and clock slips, and the robots' pose timeouts (the largest delay from
their last pose to the (0, 0) they commanded). ``--mark T``: E at simulation time T, its largest
value in [T, T + 10 s] and the first time after T that E is below 0.5 (a fault at T).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from swarmrt.metrics import after_settling, load_timeseries, total_error
from swarmrt.topology import load_topology


def figures(run: Path, threshold: float = 1.0, mark: float | None = None) -> dict:
    summary = json.loads((run / "summary.json").read_text())
    topo = load_topology(run / "topology.toml")
    ts = load_timeseries(run / "timeseries.csv")
    t, e = ts["t"], total_error(ts, topo)
    out: dict = {"run": str(run), "clock": summary.get("clock"),
                 "controller": summary.get("follower_controller"),
                 "E_final": float(e[-1]), "E_max": float(np.nanmax(e)),
                 **after_settling(t, e, threshold)}
    procs = summary.get("processes") or {}
    plant = procs.get("plant") or {}
    if summary.get("clock") == "realtime":
        rt = summary.get("realtime") or {}
        out["deadline_miss_rate"] = rt.get("deadline_miss_rate")
        out["tick_jitter_ms"] = rt.get("tick_jitter_ms")
    for key in ("watchdog_stops", "clock_slips", "slipped_s"):
        if key in plant:
            out[key] = plant[key]
    delays = [d for rid in topo.robot_ids for d in (procs.get(rid) or {}).get(
        "pose_timeout_after_ms", [])]
    if procs:
        out["pose_timeouts"] = sum(int((procs.get(r) or {}).get("pose_timeouts", 0))
                                   for r in topo.robot_ids)
        out["pose_timeout_after_ms_max"] = max(delays) if delays else None
    if mark is not None:
        i = int(np.searchsorted(t, mark))
        win = (t >= mark) & (t <= mark + 10.0)
        below = np.nonzero((t >= mark) & (e < 0.5))[0]
        out["mark"] = {"t": mark, "E_at": float(e[min(i, len(e) - 1)]),
                       "E_max_10s": float(np.nanmax(e[win])) if win.any() else None,
                       "below_0.5_at": float(t[below[0]]) if len(below) else None}
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path)
    p.add_argument("--mark", type=float, default=None)
    p.add_argument("--threshold", type=float, default=1.0)
    p.add_argument("--json", action="store_true")
    ns = p.parse_args(argv)
    for run in ns.runs:
        f = figures(run, ns.threshold, ns.mark)
        if ns.json:
            print(json.dumps(f))
            continue
        print(f"{run}:")
        for k, v in f.items():
            if k != "run":
                print(f"  {k}: {v:.4g}" if isinstance(v, float) else f"  {k}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Reading a run's record: Parquet (``swarmrt export --format parquet``) against the CSV.

One invocation: simulates the triangle for ``--duration`` s (60) into a temporary folder,
exports ``timeseries.parquet``, then reads each form ``--runs`` times (15), interleaved
(CSV, Parquet, CSV, …) so that a change in machine load hits both alike, and prints the median
wall time of each reader and the ratios. Every reader yields the same columns (float64) and the
values are checked equal before timing. CPU time (``time.process_time``) is printed beside wall
time, as the machine may be shared.

Readers:

* CSV, ``swarmrt.metrics.load_timeseries`` — what every swarmrt command uses (``numpy.loadtxt``);
* CSV, ``pandas.read_csv`` — the fastest CSV parser at hand (its values are checked exact);
* Parquet, ``swarmrt.export.read_parquet`` (``pyarrow.parquet.read_table(...).to_pandas()``).

Run from the repository root::

    python benchmarks/parquet_read.py
    python benchmarks/parquet_read.py --duration 600 --runs 7
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from swarmrt.export import read_parquet, read_run, write_parquet
from swarmrt.metrics import load_timeseries
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn: Callable[[], Any]) -> tuple[float, float]:
    w, c = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--topology", type=Path, default=ROOT / "topologies" / "triangle.toml")
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=15)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="swarmrt-bench-") as tmp:
        run = Path(tmp)
        run_sim(load_topology(args.topology, [f"sim.duration={args.duration!r}"]), run)
        csv, pq = run / "timeseries.csv", run / "timeseries.parquet"
        write_parquet(read_run(run), pq)
        readers: dict[str, Callable[[], Any]] = {
            "CSV, load_timeseries (numpy.loadtxt)": lambda: load_timeseries(csv),
            "CSV, pandas.read_csv": lambda: pd.read_csv(csv, dtype=np.float64),
            "Parquet, read_parquet (pyarrow)": lambda: read_parquet(pq),
        }
        ref = load_timeseries(csv)
        for name, fn in readers.items():  # same data from every reader, before any timing
            got = fn()
            cols = list(got.keys() if isinstance(got, dict) else got.columns)
            assert cols == list(ref), name
            for c in cols:
                assert np.array_equal(np.asarray(got[c], dtype=np.float64), ref[c],
                                      equal_nan=True), (name, c)
        times: dict[str, list[tuple[float, float]]] = {n: [] for n in readers}
        for _ in range(args.runs):
            for name, fn in readers.items():
                times[name].append(_timed(fn))
        rows, cols = len(ref["t"]), len(ref)
        print(f"{args.topology.name}, {args.duration:g} s: {rows} rows × {cols} columns; "
              f"CSV {csv.stat().st_size / 1e6:.2f} MB, Parquet {pq.stat().st_size / 1e6:.2f} MB; "
              f"median of {args.runs} reads each")
        print()
        print("| reader | wall [ms] | CPU [ms] | load_timeseries / this, wall | … CPU |")
        print("|---|---:|---:|---:|---:|")
        first = times[next(iter(readers))]
        base_w = statistics.median(w for w, _ in first)
        base_c = statistics.median(c for _, c in first)
        for name, ts in times.items():
            w = statistics.median(x for x, _ in ts)
            c = statistics.median(y for _, y in ts)
            print(f"| {name} | {1e3 * w:.1f} | {1e3 * c:.1f} | {base_w / w:.1f}× | "
                  f"{base_c / c:.1f}× |")


if __name__ == "__main__":
    main()

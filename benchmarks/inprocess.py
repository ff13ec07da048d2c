"""Real-time factor of the in-process simulator (simulated seconds per wall-clock second).

Measures :func:`swarmrt.sim.run_sim` — every agent inside its RobotNode, the plant, the recorder
writing ``timeseries.csv`` into a temporary folder, then the metrics and ``summary.json`` — on

* ``topologies/triangle.toml`` as shipped (4 robots), ``--triangle-duration`` seconds (60);
* generated scenarios of N robots (``--sizes``, default 16, 64, 100): the triangle's reference,
  gains and laws, one leader and N − 1 followers on a grid with world-frame offsets, graph a
  binary tree rooted at the leader (follower i hears robot ⌊(i − 1)/2⌋, robot 0 = the leader),
  built in memory and validated with :func:`swarmrt.topology.validate_raw`;
  ``--duration`` seconds each (10).

Each case runs ``--runs`` times (3) in this one process and the median is printed, both for the
tick loop alone (``summary.wall_time_s``, which includes recording) and end to end (agent
construction + loop + metrics + summary), and end to end per *CPU* second of this process
(``time.process_time``), which stays meaningful when other work shares the cores. Output is a
Markdown table.

Run from the repository root, on an otherwise idle machine::

    /work/venv/bin/python benchmarks/inprocess.py
    /work/venv/bin/python benchmarks/inprocess.py --runs 5 --sizes 16 64 100 256 --duration 20
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import tempfile
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmrt.sim import run_sim
from swarmrt.topology import Topology, load_topology, validate_raw

TRIANGLE = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"


def generated_topology(n_robots: int, duration: float) -> Topology:
    """The triangle's sections with ``n_robots`` robots on a binary-tree graph (in memory)."""
    raw: dict[str, Any] = tomllib.loads(TRIANGLE.read_text(encoding="utf-8"))
    raw["name"] = f"tree-{n_robots}"
    raw["description"] = f"benchmark: {n_robots} robots, binary tree rooted at the leader"
    raw["sim"]["duration"] = duration
    raw.pop("paper", None)
    cols = max(1, math.ceil(math.sqrt(n_robots - 1)))
    robots = [{"id": "R0", "role": "leader", "pose": [20.0, 30.0, 1.0]}]
    edges = []
    for i in range(1, n_robots):
        row, col = divmod(i - 1, cols)
        dx, dy = 2.0 * (col - cols / 2.0), -2.0 * (row + 1)
        robots.append(
            {
                "id": f"R{i}",
                "role": "follower",
                "pose": [20.0 + dx, 25.0 + dy, 0.0],
                "offset": [dx, dy],
            }
        )
        edges.append(f"R{(i - 1) // 2}->R{i}")
    raw["robots"] = robots
    raw["graph"] = {"edges": edges}
    return validate_raw(raw, f"<generated {n_robots} robots>")


def measure(topology: Topology, runs: int) -> tuple[float, float, float]:
    """Median real-time factors (loop only, end to end, end to end per CPU s) over ``runs`` runs."""
    loop, total, cpu = [], [], []
    with tempfile.TemporaryDirectory(prefix="swarmrt-bench-") as tmp:
        for n in range(runs):
            t0, c0 = time.perf_counter(), time.process_time()
            res = run_sim(topology, Path(tmp) / f"run{n}")
            wall, used = time.perf_counter() - t0, time.process_time() - c0
            loop.append(topology.sim.duration / res.summary["wall_time_s"])
            total.append(topology.sim.duration / wall)
            cpu.append(topology.sim.duration / used)
    return statistics.median(loop), statistics.median(total), statistics.median(cpu)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="runs per case; the median is reported")
    ap.add_argument("--triangle-duration", type=float, default=60.0)
    ap.add_argument(
        "--sizes", type=int, nargs="*", default=[16, 64, 100], help="robots per generated case"
    )
    ap.add_argument(
        "--duration", type=float, default=10.0, help="seconds simulated per generated case"
    )
    args = ap.parse_args(argv)

    cases = [load_topology(TRIANGLE, overrides=[f"sim.duration={args.triangle_duration!r}"])]
    cases += [generated_topology(n, args.duration) for n in args.sizes]
    print(
        f"in-process simulator, median of {args.runs} runs, Python {platform.python_version()}, "
        f"{platform.machine()}"
    )
    print()
    print(
        "| scenario | robots | simulated [s] | ticks | RTF loop | RTF end to end"
        " | RTF per CPU s | robot-ticks/s (loop) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for topo in cases:
        rtf_loop, rtf_total, rtf_cpu = measure(topo, args.runs)
        n = len(topo.robots)
        rate = rtf_loop * n / topo.sim.dt
        print(
            f"| {topo.name} | {n} | {topo.sim.duration:g} | {topo.ticks} | {rtf_loop:.1f} | "
            f"{rtf_total:.1f} | {rtf_cpu:.1f} | {rate:,.0f} |"
        )


if __name__ == "__main__":
    main()

"""In-process simulator speed of two commits, measured back to back in one invocation.

    python benchmarks/sim_ab.py BEFORE AFTER [--rounds 7] [--topology topologies/triangle.toml]

Each commit is checked out in a temporary git worktree; the rounds alternate (before, after,
before, …) so that a change in the machine's load hits both alike; each round is a fresh
process running ``swarmrt.sim.run_sim`` on the topology (imports and agent construction are
not timed: the wall time is the simulator's own, ``summary.json["wall_time_s"]``, and its CPU
time is measured around it). Prints the median real-time factor and CPU time of each and their
ratios (on a shared machine the CPU-time ratio is the steadier of the two), and checks that both
wrote the same record.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# the worktree's swarmrt, and its top-level agents/ as swarmrt.agents (what the installed
# package maps it to): the package path gets the worktree root appended
CHILD = """
import sys, json
tree, topo, out = sys.argv[1:4]
sys.path.insert(0, tree)
import swarmrt
swarmrt.__path__.append(tree)
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
import time
topology = load_topology(topo)
cpu = time.process_time()
res = run_sim(topology, out)
cpu = time.process_time() - cpu
print(json.dumps({"wall": res.summary["wall_time_s"], "duration": res.summary["duration_s"],
                  "cpu": cpu, "file": swarmrt.__file__}))
"""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--topology", type=Path, default=ROOT / "topologies" / "triangle.toml")
    ns = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for name in ("before", "after"):
            rev = getattr(ns, name)
            tree = Path(tmp) / name
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                            str(tree), rev], check=True)
            trees[name] = tree
        try:
            rtf: dict[str, list[float]] = {"before": [], "after": []}
            cpu: dict[str, list[float]] = {"before": [], "after": []}
            for r in range(ns.rounds):
                for name, tree in trees.items():
                    out = Path(tmp) / f"{name}-{r}"
                    # each commit's own copy of the scenario (its format may have changed)
                    topo = tree / ns.topology.resolve().relative_to(ROOT)
                    res = subprocess.run([sys.executable, "-c", CHILD, str(tree), str(topo),
                                          str(out)],
                                         capture_output=True, text=True, check=True)
                    m = json.loads(res.stdout.strip().splitlines()[-1])
                    assert m["file"].startswith(str(tree)), m["file"]
                    rtf[name].append(m["duration"] / m["wall"])
                    cpu[name].append(m["cpu"])
            same = ((Path(tmp) / "before-0" / "timeseries.csv").read_bytes()
                    == (Path(tmp) / "after-0" / "timeseries.csv").read_bytes())
        finally:
            for tree in trees.values():
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                                str(tree)], check=False)
    med = {k: statistics.median(v) for k, v in rtf.items()}
    mcpu = {k: statistics.median(v) for k, v in cpu.items()}
    for name in ("before", "after"):
        print(f"{name:6s} {getattr(ns, name):>12s}: real-time factor median {med[name]:.1f}× "
              f"(rounds: {', '.join(f'{x:.1f}' for x in rtf[name])}); CPU median "
              f"{mcpu[name]:.3f} s")
    print(f"after/before: real-time factor {med['after'] / med['before']:.3f}, CPU time "
          f"{mcpu['after'] / mcpu['before']:.3f}; records identical: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

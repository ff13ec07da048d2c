"""Our position RMSEs beside the paper's, for every law combination swarmrt offers (Markdown).

Runs the in-process simulator (:func:`swarmrt.sim.run_sim`) on a scenario — by default
``topologies/triangle.toml``, the paper's Section 4 — once for every combination of

* leader velocity law ``[leader] form``: ``paper`` (eq. 37 as printed), ``exact``;
* follower law ``[follower] controller``: ``pd`` (eqs. 61 + 69, 1/Ω guard as in the file),
  ``p`` (K2 = 0), ``kanayama`` (non-singular comparison law);
* leader-state estimate ``[estimator] kind``: ``distributed`` (eq. 43), ``centralized``,
  ``consensus``;

everything else as in the file, and prints one Markdown table: the paper's printed RMSEs first,
then ours, per robot, plus the largest final follower error and the share of ticks on which the
1/Ω guard acted. RMSE = sqrt(mean_t |p_i − p_i*|²) over every tick *including t = 0*
(DIGEST §8); the duration is printed with the table.

Run from the repository root::

    /work/venv/bin/python benchmarks/paper_table.py                 # triangle, 60 s, 18 runs
    /work/venv/bin/python benchmarks/paper_table.py --duration 30 --set leader.phi=0.5
    /work/venv/bin/python benchmarks/paper_table.py topologies/other.toml

Each 60 s triangle run takes about a second on one core.
"""

from __future__ import annotations

import argparse
import itertools
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmrt.sim import run_sim
from swarmrt.topology import Topology, load_topology

FORMS = ("paper", "exact")
CONTROLLERS = ("pd", "p", "kanayama")
ESTIMATORS = ("distributed", "centralized", "consensus")
DEFAULT_TOPOLOGY = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"


def fmt(x: float | None, spec: str = ".4g") -> str:
    return "—" if x is None else format(x, spec)


def run_combination(
    path: Path,
    duration: float,
    form: str,
    controller: str,
    estimator: str,
    extra: Sequence[str],
    root: Path,
) -> tuple[Topology, dict[str, Any]]:
    """One simulator run; returns the topology as run and its summary."""
    overrides = [
        *extra,
        f"sim.duration={duration!r}",
        f"leader.form={form}",
        f"follower.controller={controller}",
        f"estimator.kind={estimator}",
    ]
    topo = load_topology(path, overrides=overrides)
    res = run_sim(topo, root / f"{form}-{controller}-{estimator}", topology_path=path)
    return topo, res.summary


def table(path: Path, duration: float, extra: Sequence[str]) -> str:
    """The Markdown table (and a heading line) for every combination."""
    base = load_topology(path, overrides=[*extra, f"sim.duration={duration!r}"])
    ids = base.robot_ids
    paper = base.paper.rmse
    head = ["leader form", "follower law", "estimator", *(f"RMSE {r} [m]" for r in ids)]
    head += ["max final follower err [m]", "1/Ω guard active"]
    lines = [
        f"{base.name}: {duration:g} s at dt = {base.sim.dt:g} s ({base.sim.integrator}), "
        f"RMSE over every tick including t = 0; leader φ = {base.leader.phi:g}, "
        f"guard {base.follower.guard} (ω_min = {base.follower.omega_min:g} rad/s)",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] * 3 + ["---:"] * (len(head) - 3)) + "|",
    ]
    if paper:
        source = "paper (duration not printed)"
        cells = [source, "", "", *(fmt(paper.get(r), ".5g") for r in ids), "", ""]
        lines.append("| " + " | ".join(cells) + " |")
    with tempfile.TemporaryDirectory(prefix="swarmrt-paper-table-") as tmp:
        for form, controller, estimator in itertools.product(FORMS, CONTROLLERS, ESTIMATORS):
            topo, s = run_combination(path, duration, form, controller, estimator, extra, Path(tmp))
            robots = s["robots"]
            finals = [robots[f]["final_position_error"] for f in topo.follower_ids]
            worst = None if any(f is None for f in finals) else max(finals)
            guard = [robots[f].get("pd_guard") for f in topo.follower_ids]
            if controller == "kanayama" or not all(guard):
                guard_txt = "—"
            else:
                frac = [
                    g["active_fraction"] for g in guard if g and g["active_fraction"] is not None
                ]
                guard_txt = f"{100 * max(frac):.0f} %" if frac else "—"
            cells = [form, controller, estimator, *(fmt(robots[r]["rmse_position"]) for r in ids)]
            cells += [fmt(worst, ".3g"), guard_txt]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("topology", nargs="?", type=Path, default=DEFAULT_TOPOLOGY)
    ap.add_argument("--duration", type=float, default=60.0, help="seconds simulated per run")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra topology override applied to every run (repeatable)",
    )
    args = ap.parse_args(argv)
    print(table(args.topology, args.duration, args.overrides))


if __name__ == "__main__":
    main()

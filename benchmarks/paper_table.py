"""Our position RMSEs beside the paper's, for every law and reading swarmrt offers (Markdown).

Runs the in-process simulator (:func:`swarmrt.sim.run_sim`) on a scenario — by default
``topologies/triangle.toml``, the paper's Section 4 — for each duration (default 60 s and 70 s:
the paper does not print its own) and, at each,

* the distributed estimator (43) in both readings of where γ sits (``[estimator] reading``:
  ``paper`` = as printed, γ on the leader term of every line; ``uniform`` = γ on the whole
  disagreement of (43a–c), the project's former default) × every follower law
  (``[follower] controller``: ``pd`` — eqs. 61 + 69 with the 1/Ω guard as in the file; ``p`` —
  K2 = 0; ``kanayama`` — non-singular comparison law; ``lookahead`` — ours, commands limited);
* the baselines ``centralized`` and ``consensus`` (no estimator, so no reading) × every law;
* the exact leader law (``[leader] form = "exact"``) × every law, printed reading;

everything else as in the file (leader form ``paper`` unless said). Above them: the paper's
printed RMSEs, and the smallest RMSE any robot that is never faster than 10 m/s can have, even
knowing its slot exactly (:func:`swarmrt.metrics.speed_bound_rmse`) — a law below that row
needs higher speeds. RMSE = sqrt(mean_t |p_i − p_i*|²) over every tick *including t = 0*
(DIGEST §8). Per row also: the followers' mean, the largest final follower error, the share of
ticks on which the 1/Ω guard acted and the largest follower speed.

Run from the repository root::

    python benchmarks/paper_table.py                        # triangle, 60 s and 70 s, 40 runs
    python benchmarks/paper_table.py --duration 30 --set leader.phi=0.5
    python benchmarks/paper_table.py topologies/other.toml

Each 60 s triangle run takes about a second on one core.
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swarmrt.metrics import speed_bound_rmse
from swarmrt.sim import run_sim
from swarmrt.topology import Topology, load_topology

CONTROLLERS = ("pd", "p", "kanayama", "lookahead")
READINGS = ("paper", "uniform")
BASELINES = ("centralized", "consensus")
SPEED_BOUND = 10.0  # m/s
DEFAULT_DURATIONS = (60.0, 70.0)
DEFAULT_TOPOLOGY = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"


def fmt(x: float | None, spec: str = ".4g") -> str:
    return "—" if x is None else format(x, spec)


def combinations() -> list[tuple[str, str, str | None, str]]:
    """(leader form, estimator kind, reading or None, controller) of every row, in order."""
    rows: list[tuple[str, str, str | None, str]] = []
    rows += [("paper", "distributed", rd, c) for rd in READINGS for c in CONTROLLERS]
    rows += [("paper", kind, None, c) for kind in BASELINES for c in CONTROLLERS]
    rows += [("exact", "distributed", "paper", c) for c in CONTROLLERS]
    return rows


def run_combination(
    path: Path,
    duration: float,
    form: str,
    estimator: str,
    reading: str | None,
    controller: str,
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
        *([f"estimator.reading={reading}"] if reading else []),
    ]
    topo = load_topology(path, overrides=overrides)
    name = f"{duration:g}-{form}-{estimator}-{reading}-{controller}"
    res = run_sim(topo, root / name, topology_path=path)
    return topo, res.summary


def table(path: Path, duration: float, extra: Sequence[str]) -> str:
    """The Markdown table (and a heading line) of one duration."""
    base = load_topology(path, overrides=[*extra, f"sim.duration={duration!r}"])
    ids = base.robot_ids
    fol = base.follower_ids
    paper = base.paper.rmse
    head = ["leader law", "estimate", "reading (43)", "follower law",
            *(f"{r} [m]" for r in ids), "followers' mean", "max final err [m]",
            "1/Ω guard active", "peak follower speed [m/s]"]
    lines = [
        f"{base.name}: {duration:g} s at dt = {base.sim.dt:g} s ({base.sim.integrator}), "
        f"RMSE over every tick including t = 0; leader φ = {base.leader.phi:g}; guard "
        f"{base.follower.guard} (ω_min = {base.follower.omega_min:g} rad/s); Ω of (69) = "
        f"{base.follower.omega}; pinned followers hear the leader's state of the previous tick",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---"] * 4 + ["---:"] * (len(head) - 4)) + "|",
    ]

    def mean(vals: Sequence[float | None]) -> float | None:
        return None if any(v is None for v in vals) or not vals else sum(vals) / len(vals)

    if paper:
        vals = [paper.get(r) for r in ids]
        cells = ["**paper (printed; duration not printed)**", "", "", "",
                 *(fmt(v, ".5g") for v in vals), fmt(mean([paper.get(f) for f in fol])),
                 "", "", ""]
        lines.append("| " + " | ".join(cells) + " |")
    bound = speed_bound_rmse(base, SPEED_BOUND, duration)
    cells = [f"bound: any robot never faster than {SPEED_BOUND:g} m/s, slot known", "", "", "",
             *(fmt(bound[r]) for r in ids), fmt(mean([bound[f] for f in fol])), "", "",
             f"≤ {SPEED_BOUND:g}"]
    lines.append("| " + " | ".join(cells) + " |")
    with tempfile.TemporaryDirectory(prefix="swarmrt-paper-table-") as tmp:
        for form, estimator, reading, controller in combinations():
            topo, s = run_combination(path, duration, form, estimator, reading, controller,
                                      extra, Path(tmp))
            robots = s["robots"]
            finals = [robots[f]["final_position_error"] for f in topo.follower_ids]
            worst = None if any(f is None for f in finals) else max(finals)
            if controller in ("pd", "p"):
                frac = [robots[f]["pd_guard"]["active_fraction"] for f in topo.follower_ids
                        if robots[f].get("pd_guard")]
                guard_txt = f"{100 * max(frac):.0f} %" if frac and None not in frac else "—"
            else:
                guard_txt = "—"
            peaks = [robots[f].get("limits", {}).get("v_peak") for f in topo.follower_ids]
            peak = None if any(p is None for p in peaks) else max(peaks)
            law = controller + (" (≤ 10 m/s, 10 rad/s)" if controller == "lookahead" else "")
            cells = [form, estimator, reading or "—", law,
                     *(fmt(robots[r]["rmse_position"]) for r in ids),
                     fmt(mean([robots[f]["rmse_position"] for f in topo.follower_ids])),
                     fmt(worst, ".3g"), guard_txt, fmt(peak, ".3g")]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("topology", nargs="?", type=Path, default=DEFAULT_TOPOLOGY)
    ap.add_argument("--duration", type=float, action="append", default=None,
                    help="seconds simulated per run (repeatable; default 60 and 70)")
    ap.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="extra topology override applied to every run (repeatable)",
    )
    args = ap.parse_args(argv)
    for n, duration in enumerate(args.duration or DEFAULT_DURATIONS):
        if n:
            print()
        print(table(args.topology, duration, args.overrides))


if __name__ == "__main__":
    main()

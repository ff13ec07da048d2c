"""Behavioural tests: the whole formation (leader SMC + distributed estimator + Kanayama followers)
over a grid of initial follower headings and several reference shapes.

Scenario: ``topologies/triangle.toml`` as shipped (leader form "paper", φ = 0, the chain
R0 → R1 → R2 → R3, γ = 10, followers at the paper's start positions) with
``follower.controller = "kanayama"`` (the non-singular law), the reference shape replaced, and
every follower's initial heading set to one of 8 values 0, π/4, …, 7π/4. Runs of 25 s.

The estimator runs in the reading ``estimator.reading = "uniform"`` (γ on the whole
disagreement of 43a–c), for which the bounds below were measured. With the printed reading (the
shipped default since issue 18) the estimate of R3, three hops down the chain, is the weak part,
not the law: R3 ends 0.30 m from its point on the triangle expression (reference-relative) and
0.157 m from the leader's slot on the figure-eight; the lookahead law's test in
``tests/test_control_laws.py`` shows the law's own part of that error (≤ 0.013 m).

Asserted (for each of the 5 × 8 runs):

* the formation error of every follower, |p_i − (p_ref + Δ_i)| (the paper's objective (19),
  relative to the *reference*), stays below 0.15 m for t ≥ 20 s;
* the same relative to the *leader*, |p_i − (p_0 + Δ_i)| (isolates the follower law and the
  estimator from the leader's own tracking), stays below 0.15 m for t ≥ 20 s.

Seen (max over the 8 headings, t ≥ 20 s), reference-relative / leader-relative, in m:
line 0.022 / 0.045, circle 0.067 / 0.046, sinusoid 0.026 / 0.048, figure-eight 0.051 / 0.080,
triangle expression 0.077 / 0.074. The leader-relative floor of ≈ 0.02–0.05 m is the one-tick
information age of the estimate (v·dt) plus the leader's sgn(S) chatter.

The straight line is the leader's known weak case (ω_r = 0: its lateral error is not driven).
For that shape the leader starts *on* the line, parallel to it, 3 m behind the reference
((20, 25, 0) for a reference starting at (23, 25, 0)), so only its along-track error has to close
and the reference-relative bound is meaningful; the test also asserts that the leader's lateral
error stays 0 there.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from swarmrt.metrics import formation_errors, load_timeseries
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

TRIANGLE = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"

DURATION = 25.0
SETTLE = 20.0
BOUND_REFERENCE = 0.15  # m
BOUND_LEADER = 0.15  # m

SHAPES: dict[str, list[str]] = {
    "line": [
        "reference.shape=line",
        "reference.speed=2.0",
        "robots.R0.pose=[20.0, 25.0, 0.0]",
    ],
    "circle": ["reference.shape=circle", "reference.speed=2.0", "reference.radius=8.0"],
    "sinusoid": [
        "reference.shape=sinusoid",
        "reference.speed=2.0",
        "reference.amplitude=0.8",
        "reference.frequency=1.0",
    ],
    "figure-eight": [
        "reference.shape=figure-eight",
        "reference.size=10.0",
        "reference.period=30.0",
    ],
    "triangle-expr": [],  # the file's own v_r = 3 − 0.25 cos(0.24 t), ω_r = 0.5 cos t
}
HEADINGS = [k * math.pi / 4.0 for k in range(8)]
START_XY = {"R1": (20.0, 50.0), "R2": (10.0, 30.0), "R3": (10.0, 10.0)}


@pytest.mark.parametrize("heading", HEADINGS, ids=[f"h{k}pi4" for k in range(8)])
@pytest.mark.parametrize("shape", list(SHAPES))
def test_kanayama_formation_converges(shape: str, heading: float, tmp_path: Path) -> None:
    overrides = [
        "follower.controller=kanayama",
        "estimator.reading=uniform",
        f"sim.duration={DURATION}",
        *SHAPES[shape],
        *(f"robots.{rid}.pose=[{x}, {y}, {heading!r}]" for rid, (x, y) in START_XY.items()),
    ]
    topo = load_topology(TRIANGLE, overrides=overrides)
    assert topo.follower.controller == "kanayama"
    res = run_sim(topo, tmp_path / "run")
    ts = load_timeseries(res.run_dir / "timeseries.csv")
    assert len(ts["t"]) == topo.ticks + 1
    late = ts["t"] >= SETTLE
    to_ref = formation_errors(ts, topo)
    for rid in topo.follower_ids:
        dx, dy = topo.robot(rid).offset
        assert math.isclose(topo.robot(rid).pose[2], heading)
        err_ref = float(np.max(to_ref[rid][late]))
        err_lead = float(
            np.max(
                np.hypot(ts[f"{rid}.x"] - ts["R0.x"] - dx, ts[f"{rid}.y"] - ts["R0.y"] - dy)[late]
            )
        )
        assert err_ref < BOUND_REFERENCE, f"{rid}: {err_ref:.3f} m from its point (reference)"
        assert err_lead < BOUND_LEADER, f"{rid}: {err_lead:.3f} m from its point (leader)"
    if shape == "line":
        # the leader's lateral error (reference frame: y − y_ref, heading 0) is never driven, and
        # it starts at 0, so it must stay at 0 (to rounding + the Euler drift of a heading of 0)
        assert float(np.max(np.abs(ts["R0.y"] - ts["ref.y"]))) < 1e-9

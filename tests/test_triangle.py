"""Issue acceptance: ``swarmrt sim topologies/triangle.toml --duration 60`` reproduces the headline.

Asserted from :func:`swarmrt.sim.run_sim` on the file *as shipped* (leader form "paper", φ = 0;
distributed estimator (43) as printed, ``reading = "paper"``, γ = 10; follower law ``pd`` —
eqs. (61) + (69) dividing by the estimate's heading rate, with the ``floor`` 1/Ω guard,
ω_min = 0.2 rad/s; Euler, dt = 0.01 s), duration 60 s, RMSE over every tick including t = 0:

* the leader's position RMSE is within ±25 % of the paper's 1.6572 (seen: 1.795, +8.3 %);
* every follower ends within 0.25 m of its formation point (seen: 0.018, 0.111, 0.172 m; the
  reading "uniform" ends within 0.03 m: with γ on the leader term of (43d) the pinned R1's v̂
  follows half of the leader's ±5 m/s chatter every tick, and R2, R3 inherit it), with the
  follower law named above; the summary names every reading.

The followers' RMSEs are *not* the paper's (seen 8.40, 3.44, 9.10 m against 2.64, 3.01, 4.21):
the start-up transient of the PD law is large. ``benchmarks/paper_table.py`` prints every law.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

TRIANGLE = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"
PAPER_LEADER_RMSE = 1.6572


def test_triangle_60s_reproduces_the_leader_rmse_and_the_formation(tmp_path: Path) -> None:
    topo = load_topology(TRIANGLE, overrides=["sim.duration=60"])
    # the acceptance is stated for the file as shipped: pin what it ships
    assert topo.follower.controller == "pd" and topo.follower.guard == "floor"
    assert topo.estimator.kind == "distributed" and topo.leader.form == "paper"
    assert topo.paper.rmse[topo.leader_id] == PAPER_LEADER_RMSE
    res = run_sim(topo, tmp_path / "run", topology_path=TRIANGLE)
    s = res.summary
    assert (
        s["complete"] and s["duration_s"] == 60.0 and s["recorded_until_s"] == pytest.approx(60.0)
    )
    assert s["follower_controller"] == "pd"
    assert s["estimator_reading"] == "paper" and s["follower_omega"] == "estimate"
    assert s["follower_limits"] == {"v_max": None, "omega_max": None}
    robots = s["robots"]
    leader_rmse = robots[topo.leader_id]["rmse_position"]
    assert 0.75 * PAPER_LEADER_RMSE <= leader_rmse <= 1.25 * PAPER_LEADER_RMSE, leader_rmse
    for rid in topo.follower_ids:
        final = robots[rid]["final_position_error"]
        assert final is not None and final < 0.25, f"{rid} ends {final} m from its point"

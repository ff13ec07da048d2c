"""Faults on real processes: the supervisor's schedule, the robots' link filters, the plant's
disturbances — the same seeded faults give the same answer as the in-process simulator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmrt.metrics import load_timeseries, total_error
from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import run_processes

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"

pytestmark = pytest.mark.processes

METRIC_KEYS = ("rmse_position", "final_position_error", "rmse_heading")


def _up(tmp: Path, overrides: list[str], faults: list[str]):
    topo = load_topology(TRIANGLE, overrides, faults)
    res = run_up(topo, TRIANGLE, tmp, UpOptions(overrides=tuple(overrides), faults=tuple(faults)))
    assert res.error is None, res.error
    assert not run_processes(res.run_id)
    return topo, res.summary


def _metrics(summary: dict) -> dict:
    return {rid: {k: m[k] for k in METRIC_KEYS} for rid, m in summary["robots"].items()}


def test_loss_on_real_processes_matches_sim_and_repeats(tmp_path):
    ov, faults = ["sim.duration=20"], ["loss links=* rate=0.3"]
    topo, s1 = _up(tmp_path / "a", ov, faults)
    _, s2 = _up(tmp_path / "b", ov, faults)
    total = s1["faults"]["total"]
    frac = total["dropped"] / total["sent"]
    assert 0.27 <= frac <= 0.33, frac
    # same seed twice → identical metrics (and identical records)
    assert _metrics(s1) == _metrics(s2)
    assert s1["faults"]["total"] == s2["faults"]["total"]
    sim = run_sim(topo, tmp_path / "sim").summary
    assert ((tmp_path / "a" / "timeseries.csv").read_bytes()
            == (tmp_path / "sim" / "timeseries.csv").read_bytes())
    assert s1["faults"]["links"] == sim["faults"]["links"]
    # another seed gives other losses
    _topo3, s3 = _up(tmp_path / "c", [*ov, "sim.seed=2"], faults)
    assert s3["faults"]["total"]["dropped"] != total["dropped"]


def test_delay_and_topology_switch_on_real_processes(tmp_path):
    ov = ["sim.duration=20", 'graph.sets.star=["R0->R1","R0->R2","R0->R3"]']
    faults = ["delay links=* ms=100", "topology to=star at=10"]
    topo, s = _up(tmp_path / "up", ov, faults)
    for link, rec in s["faults"]["links"].items():
        if rec["delivered"]:
            # published at k, usable at k+1 without faults: +10 ticks = +100 ms of simulation time
            assert set(rec["latency"]["ticks"]) == {"11"}, (link, rec["latency"])
    (switch,) = s["faults"]["topology_switches"]
    assert switch["t"] == pytest.approx(10.0)
    assert switch["carried_before"] == ["R0->R1", "R1->R2", "R2->R3"]
    assert switch["carried_after"] == ["R0->R1", "R0->R2", "R0->R3"]
    run_sim(topo, tmp_path / "sim")
    assert ((tmp_path / "up" / "timeseries.csv").read_bytes()
            == (tmp_path / "sim" / "timeseries.csv").read_bytes())


def test_crash_and_restart_of_a_follower(tmp_path):
    ov, faults = ["sim.duration=40"], ["crash robot=R2 at=20 restart=true"]
    topo, s = _up(tmp_path, ov, faults)
    f = s["faults"]
    assert [c["robot"] for c in f["crashes"]] == ["R2"] and f["crashes"][0]["t"] >= 20.0
    assert len(f["restarts"]) == 1 and f["restarts"][0]["robot"] == "R2"
    assert f["restarts"][0]["down_wall_s"] < 1.0  # restarted within 1 s of wall time
    ts = load_timeseries(tmp_path / "timeseries.csv")
    e = total_error(ts, topo)
    t = ts["t"]
    crash_t = f["crashes"][0]["t"]
    # the same scenario without the crash, as reference
    ref_topo = load_topology(TRIANGLE, ov)
    run_sim(ref_topo, tmp_path / "ref")
    e_ref = total_error(load_timeseries(tmp_path / "ref" / "timeseries.csv"), ref_topo)
    hit = (t >= crash_t) & (t < crash_t + 2.0)
    # the crash did disturb the formation
    assert float(np.nanmax(np.abs(e[hit] - e_ref[hit]))) > 0.01
    tail = t >= t[-1] - 5.0
    # the formation error returns to the crash-free run's. (Not "below its pre-crash level": with
    # the printed reading of (43), the default since issue 18, E over 15–20 s is 0.422 and over
    # 35–40 s 0.427 in the crash-free run itself; with the former reading 0.341 and 0.108.)
    assert float(np.nanmax(np.abs(e[tail] - e_ref[tail]))) < 0.01
    assert "R2" in s["processes"]

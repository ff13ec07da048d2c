"""Fault injection (issue 4) in the in-process simulator: specs, the seeded link filter, plant
disturbances, summary counters, and sweeps."""

from __future__ import annotations

import itertools
import json
import math
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmrt.agent import Agent, Output
from swarmrt.faults import (
    DelayFault,
    LateralFault,
    LossFault,
    fault_warnings,
    parse_fault_string,
    parse_value,
)
from swarmrt.linkfault import FaultyLinks
from swarmrt.metrics import load_timeseries
from swarmrt.node import LINK_ABSENT, LINK_DOWN, LINK_UP, PassThrough, RobotNode
from swarmrt.sim import run_sim
from swarmrt.sweep import SweepError, plan_sweep, run_sweep
from swarmrt.topology import TopologyError, load_topology, parse_topology

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
SETS = '[graph.sets]\nstar = ["R0->R1", "R0->R2", "R0->R3"]\nbroken = ["R0->R1", "R2->R3"]\n\n'


def triangle(faults=(), overrides=(), sets: bool = False):
    text = TRIANGLE.read_text()
    if sets:
        text = text.replace("[metrics]", SETS + "[metrics]")
    return parse_topology(text, TRIANGLE, list(overrides), list(faults))


def sim(tmp_path: Path, name: str, topo, **kw):
    return run_sim(topo, tmp_path / name, **kw)


def _metrics_only(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_time_s", "real_time_factor")}


# --- parsing and validation -----------------------------------------------------------------------


def test_cli_values_parse_robustly():
    assert parse_value("R1->R2") == "R1->R2"
    assert parse_value("*") == "*"
    assert parse_value("[R1->R2, R2->R3]") == ["R1->R2", "R2->R3"]
    assert parse_value('["R1->R2"]') == ["R1->R2"]
    assert parse_value("[20,25]") == [20, 25]
    assert parse_value("true") is True
    t = triangle(["delay links=[R1->R2, R2->R3] ms=100 start=10 end=30",
                  "loss links=* rate=0.3",
                  "loss links=R0->R1 mode=gilbert-elliott p_gb=0.1 p_bg=0.5",
                  "lateral robots=[R1,R3] at=[20,25] magnitude=[0.5,1.0]"])
    d, lb, ge, lat = t.faults
    assert isinstance(d, DelayFault) and d.links == ("R1->R2", "R2->R3") and d.ms == 100.0
    assert (d.start, d.end, d.reorder) == (10.0, 30.0, False)
    assert isinstance(lb, LossFault) and lb.links == "*" and lb.rate == 0.3
    assert ge.mode == "gilbert-elliott" and ge.ge == (0.1, 0.5, 0.0, 1.0)
    assert isinstance(lat, LateralFault) and lat.robots == ("R1", "R3") and lat.at == (20.0, 25.0)
    # spaces inside brackets stay one value
    assert parse_fault_string("delay links=[R1->R2, R2->R3] ms=5")["links"] == ["R1->R2", "R2->R3"]


def test_toml_fault_tables_and_errors_name_the_line(tmp_path):
    text = TRIANGLE.read_text() + (
        '\n[[faults]]\nkind = "loss"\nrate = 0.1\n\n[[faults]]\nkind = "delay"\nmss = 5\n')
    p = tmp_path / "t.toml"
    p.write_text(text)
    with pytest.raises(TopologyError) as e:
        load_topology(p)
    msg = str(e.value)
    line = text.split("\n").index("kind = \"delay\"")  # 0-based index of the key line
    assert "\n" not in msg and "faults[1]" in msg and "unknown key 'mss'" in msg
    assert "did you mean 'ms'" in msg
    assert f"line {line}" in msg  # the [[faults]] header just above the key
    p.write_text(text.replace("mss = 5", "ms = 5"))
    topo = load_topology(p)
    assert [f.kind for f in topo.faults] == ["loss", "delay"]


@pytest.mark.parametrize("bad,needle", [
    ("delay mss=100", "unknown key 'mss'"),
    ("delay ms=-1", "ms must be >= 0"),
    ("delay ms=abc", "ms must be a number"),
    ("delay ms", "is not key=value"),
    ("foo x=1", "unknown fault kind 'foo'"),
    ("loss", "needs rate"),
    ("loss rate=1.5", "rate must be <= 1"),
    ("loss rate=0.1 p_gb=0.2", "p_gb is for mode gilbert-elliott"),
    ("loss mode=gilbert-elliott p_gb=0.1", "needs p_bg"),
    ("loss mode=bursty rate=0.1", "mode must be one of"),
    ("delay links=R1-R2 ms=1", 'not "*" or of the form'),
    ("delay links=R1->R9 ms=1", "unknown robot 'R9'"),
    ("delay links=R1->R3 ms=1", "in no edge set"),
    ("delay ms=1 start=5 end=2", "must be after start"),
    ("crash robot=R7 at=1", "unknown robot 'R7'"),
    ("topology at=3 to=ring", "unknown edge set 'ring'"),
    ("topology at=3 to=[R0->R0]", "self-loop"),
    ("impulse robot=R0 at=[]", "at least one"),
    ("lateral at=1 magnitude=[1,0.5]", "lo ≤ hi"),
    ("ms=3", "first word must be the fault kind"),
])
def test_fault_string_errors_are_one_line(bad, needle):
    with pytest.raises(TopologyError) as e:
        triangle([bad])
    msg = str(e.value)
    assert "\n" not in msg
    assert msg.startswith(f"{TRIANGLE}: --fault {bad!r}")
    assert needle in msg


def test_cli_fault_error_exits_2_with_one_line():
    r = subprocess.run([sys.executable, "-m", "swarmrt.cli", "sim", str(TRIANGLE),
                        "--fault", "delay mss=1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "unknown key 'mss'" in lines[0], r.stderr


def test_validate_warns_on_broken_spanning_tree_but_exits_0(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(TRIANGLE.read_text().replace("[metrics]", SETS + "[metrics]"))
    r = subprocess.run([sys.executable, "-m", "swarmrt.cli", "validate", str(p),
                        "--fault", "topology at=30 to=broken",
                        "--fault", "link_down links=R0->R1 at=40 end=45"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 3, r.stderr  # the link_up at 45 s brings R1 back, not R2 and R3
    assert "from t = 30 s (topology → broken) to t = 40 s" in warn[0] and "R2, R3" in warn[0]
    assert "from t = 40 s (link_down R0->R1) to t = 45 s" in warn[1] and "R1, R2, R3" in warn[1]
    assert "from t = 45 s (link_up R0->R1) to the end" in warn[2] and "to R2, R3" in warn[2]
    t = triangle(["topology at=30 to=star"], sets=True)
    assert fault_warnings(t) == []  # a star keeps a spanning tree


def test_topology_faults_need_a_graph():
    with pytest.raises(TopologyError, match="centralized"):
        triangle(["topology at=3 to=star"], ["estimator.kind=centralized"], sets=True)


# --- the link filter --------------------------------------------------------------------------


def test_filter_is_a_function_of_the_message_not_of_call_order():
    t = triangle(["loss rate=0.3", "delay ms=50 jitter_ms=40", "loss links=R1->R2 "
                  "mode=gilbert-elliott p_gb=0.05 p_bg=0.3"], ["sim.duration=20"])
    queries = [(s, d, k) for (s, d) in FaultyLinks(t).edges for k in range(-1, t.ticks + 1)]
    a = FaultyLinks(t)
    forward = {q: a.admit(*q) for q in queries}
    shuffled = queries[:]
    random.Random(7).shuffle(shuffled)
    b = FaultyLinks(t)  # another "process", asked in another order
    assert {q: b.admit(*q) for q in shuffled} == forward
    assert any(v is None for v in forward.values()) and any(v is not None for v in forward.values())
    c = FaultyLinks(triangle(["loss rate=0.3", "delay ms=50 jitter_ms=40"],
                             ["sim.duration=20", "sim.seed=2"]))
    assert {q: c.admit(*q) for q in queries} != forward


def test_keep_order_unless_reorder():
    for reorder, monotone in (("false", True), ("true", False)):
        t = triangle([f"delay ms=100 jitter_ms=60 reorder={reorder}"], ["sim.duration=20"])
        links = FaultyLinks(t)
        ticks = [links.admit("R0", "R1", k) for k in range(-1, t.ticks + 1)]
        pubs = range(-1, t.ticks + 1)
        assert all(x is not None and x >= k + 1 + 4 for k, x in zip(pubs, ticks, strict=True))
        inversions = sum(1 for a, b in itertools.pairwise(ticks) if b < a)
        assert (inversions == 0) is monotone, (reorder, inversions)


def test_gilbert_elliott_is_bursty_at_its_stationary_rate():
    p_gb, p_bg = 0.05, 0.3
    t = triangle([f"loss mode=gilbert-elliott p_gb={p_gb} p_bg={p_bg}"], ["sim.duration=600"])
    links = FaultyLinks(t)
    lost = np.array([links.admit("R0", "R1", k) is None for k in range(t.ticks)])
    expected = p_gb / (p_gb + p_bg)  # loss_good = 0, loss_bad = 1
    assert abs(lost.mean() - expected) < 0.02, lost.mean()
    # mean burst length of a two-state chain: 1 / p_bg
    edges = np.flatnonzero(np.diff(np.concatenate(([0], lost.astype(int), [0]))))
    bursts = edges[1::2] - edges[0::2]
    assert abs(bursts.mean() - 1 / p_bg) < 0.4, bursts.mean()


class _Echo(Agent):
    """Records which neighbours it was given; publishes nothing useful."""

    def __init__(self):
        self.seen: list[tuple[int, tuple[str, ...]]] = []

    def initial_message(self, pose):
        return (0.0,) * 5

    def step(self, obs):
        self.seen.append((obs.k, tuple(sorted(obs.inputs))))
        return Output(cmd=(0.0, 0.0), publish=(float(obs.k),) * 5)


def test_node_sees_only_links_that_are_up():
    t = triangle(["link_down links=R0->R1 at=1 end=2", "topology at=3 to=star"],
                 ["sim.duration=4"], sets=True)
    links = FaultyLinks(t)
    assert links.in_neighbours()["R2"] == ["R0", "R1"]  # potential: chain ∪ star
    assert links.link_state("R0", "R1", 150) == LINK_DOWN
    assert links.link_state("R0", "R2", 100) == LINK_ABSENT
    assert links.link_state("R0", "R2", 300) == LINK_UP
    agent = _Echo()
    node = RobotNode(agent, "R2", links.in_neighbours()["R2"], links)
    node.receive("R0", -1, (0.0,) * 5)
    node.receive("R1", -1, (0.0,) * 5)
    for k in range(t.ticks + 1):
        node.step(k, k * t.sim.dt, (0.0, 0.0, 0.0))
        node.receive("R0", k, (float(k),) * 5)
        node.receive("R1", k, (float(k),) * 5)
    seen = dict(agent.seen)
    assert seen[0] == ("R1",) and seen[299] == ("R1",)  # chain: R2 hears R1 only
    assert seen[300] == ()  # the switch: R1's link went away, R0's first message is in flight
    assert seen[301] == ("R0",) and seen[400] == ("R0",)  # star: R2 is pinned
    c = node.links
    assert c["R0"].absent == 301 and c["R0"].epochs == {1: 100}
    assert c["R1"].dropped == 1 and c["R1"].epochs == {0: 300}  # one in flight at the switch


# --- acceptance: runs -------------------------------------------------------------------------


def test_loss_rate_measured_within_tolerance(tmp_path):
    """Issue 4: loss rate=0.3 on all links → measured drop fraction 0.3 ± 0.03 (60 s, 3 links)."""
    topo = triangle(["loss links=* rate=0.3"])
    s = sim(tmp_path, "loss", topo).summary
    f = s["faults"]
    assert f["total"]["sent"] == 3 * (topo.ticks + 2)  # ticks −1…6000 on each of 3 links
    assert abs(f["total"]["drop_fraction"] - 0.3) <= 0.03, f["total"]
    for name, lk in f["links"].items():
        assert abs(lk["drop_fraction"] - 0.3) <= 0.03, (name, lk)
        assert lk["sent"] == lk["delivered"] + lk["dropped"] + lk["pending"]
    # the report says whether it still converges (measured, not assumed)
    assert "convergence_time_s" in s and math.isfinite(s["E_final"])


def test_delay_100ms_shifts_every_delivery_by_10_ticks(tmp_path):
    """Issue 4: 100 ms on all links shifts the delivery of every estimate by 100 ms of sim time."""
    base = sim(tmp_path, "base", triangle(overrides=["sim.duration=20"])).summary["faults"]
    late_topo = triangle(["delay links=* ms=100"], ["sim.duration=20"])
    late = sim(tmp_path, "late", late_topo).summary["faults"]
    assert set(base["links"]) == set(late["links"]) == {"R0->R1", "R1->R2", "R2->R3"}
    for name in base["links"]:
        b, d = base["links"][name], late["links"][name]
        assert b["latency"]["ticks"] == {"1": b["delivered"]}  # published k, used at k+1
        assert d["latency"]["ticks"] == {"11": d["delivered"]}  # every one: 10 ticks later
        assert d["latency"]["min_s"] - b["latency"]["min_s"] == pytest.approx(0.100, abs=1e-12)
        assert d["latency"]["max_s"] - b["latency"]["max_s"] == pytest.approx(0.100, abs=1e-12)
        assert d["delivered"] == b["delivered"] - 10  # the last 10 are still in flight at the end
        assert d["dropped"] == 0 and d["delayed"] == d["sent"]


def test_same_seed_same_result_other_seed_differs(tmp_path):
    faults = ["loss rate=0.2", "delay links=R1->R2 ms=30 jitter_ms=20 start=5",
              "lateral at=[8,12]", "loss links=R2->R3 mode=gilbert-elliott p_gb=0.1 p_bg=0.4"]
    ov = ["sim.duration=20"]
    a = sim(tmp_path, "a", triangle(faults, ov))
    b = sim(tmp_path, "b", triangle(faults, ov))
    c = sim(tmp_path, "c", triangle(faults, [*ov, "sim.seed=99"]))
    assert _metrics_only(a.summary)["faults"] == _metrics_only(b.summary)["faults"]
    assert {k: v for k, v in _metrics_only(a.summary).items() if k != "topology"} == \
           {k: v for k, v in _metrics_only(b.summary).items() if k != "topology"}
    ts = "timeseries.csv"
    assert (a.run_dir / ts).read_bytes() == (b.run_dir / ts).read_bytes()
    assert a.summary["faults"]["total"] != c.summary["faults"]["total"]
    assert a.summary["faults"]["disturbances"] != c.summary["faults"]["disturbances"]
    assert a.summary["E_final"] != c.summary["E_final"]


def test_topology_switch_at_30s_is_in_the_record(tmp_path):
    topo = triangle(["topology at=30 to=star"], ["sim.duration=40"], sets=True)
    f = sim(tmp_path, "switch", topo).summary["faults"]
    (sw,) = f["topology_switches"]
    assert sw["t"] == pytest.approx(30.0) and sw["to"] == "star"
    assert sw["edges"] == ["R0->R1", "R0->R2", "R0->R3"]
    assert sw["carried_before"] == ["R0->R1", "R1->R2", "R2->R3"]
    assert sw["carried_after"] == ["R0->R1", "R0->R2", "R0->R3"]
    links = f["links"]
    # R0->R2 absent for publish ticks −1…2999, present for 3000…4000; R1->R2 the other way round
    assert links["R0->R2"]["absent"] == 3001 and links["R0->R2"]["sent"] == 1001
    assert links["R1->R2"]["sent"] == 3001 and links["R1->R2"]["absent"] == 1001


def test_link_down_drops_and_forgets(tmp_path):
    topo = triangle(["link_down links=R0->R1 at=10 end=12"], ["sim.duration=20"])
    s = sim(tmp_path, "down", topo).summary
    lk = s["faults"]["links"]["R0->R1"]
    assert lk["dropped"] == 200 + 1  # published at ticks 1000…1199, plus one in flight at t = 10
    assert s["faults"]["link_events"] == [
        {"t": 10.0, "kind": "link_down", "links": ["R0->R1"]},
        {"t": 12.0, "kind": "link_up", "links": ["R0->R1"]},
    ]
    ts = load_timeseries(tmp_path / "down" / "timeseries.csv")
    # while R1 hears no one its estimate dead-reckons: no consensus correction in x̂ (43a)
    k = 1100
    x, v, th = ts["R1.est_x"], ts["R1.est_v"], ts["R1.est_theta"]
    dt = topo.sim.dt
    assert x[k + 1] - x[k] == pytest.approx(dt * v[k] * math.cos(th[k]), abs=1e-12)


def test_impulse_at_15s_shows_in_the_leader_pose(tmp_path):
    ov = ["sim.duration=20"]
    base = load_timeseries(sim(tmp_path, "base", triangle(overrides=ov)).run_dir / "timeseries.csv")
    r = sim(tmp_path, "kick", triangle(["impulse robot=R0 at=15 dx=2 dy=-1 dtheta=0.5"], ov))
    kick = load_timeseries(r.run_dir / "timeseries.csv")
    k = 1500
    for col in base:
        assert np.array_equal(base[col][:k], kick[col][:k]), col  # nothing changes before t = 15
    assert kick["R0.x"][k] - base["R0.x"][k] == pytest.approx(2.0, abs=1e-9)
    assert kick["R0.y"][k] - base["R0.y"][k] == pytest.approx(-1.0, abs=1e-9)
    assert kick["R0.theta"][k] - base["R0.theta"][k] == pytest.approx(0.5, abs=1e-9)
    assert r.summary["faults"]["disturbances"] == [
        {"t": 15.0, "robot": "R0", "kind": "impulse", "dx": 2.0, "dy": -1.0, "dtheta": 0.5}]


def test_lateral_pushes_are_sideways_and_in_range(tmp_path):
    ov = ["sim.duration=21"]
    base = load_timeseries(sim(tmp_path, "base", triangle(overrides=ov)).run_dir / "timeseries.csv")
    r = sim(tmp_path, "lat", triangle(["lateral robots=* at=20 magnitude=[0.5,1.0]"], ov))
    lat = load_timeseries(r.run_dir / "timeseries.csv")
    d = r.summary["faults"]["disturbances"]
    assert [x["robot"] for x in d] == ["R1", "R2", "R3"]  # "*" = every follower
    k = 2000
    for x in d:
        rid = x["robot"]
        dx, dy = lat[f"{rid}.x"][k] - base[f"{rid}.x"][k], lat[f"{rid}.y"][k] - base[f"{rid}.y"][k]
        th = base[f"{rid}.theta"][k]
        assert 0.5 - 1e-9 <= math.hypot(dx, dy) <= 1.0 + 1e-9
        assert abs(dx * math.cos(th) + dy * math.sin(th)) < 1e-9  # perpendicular to the heading
    assert np.array_equal(lat["R0.x"], base["R0.x"])  # the leader is not pushed


def test_crash_is_refused_by_the_simulator(tmp_path):
    topo = triangle(["crash robot=R2 at=5 restart=true"])
    assert topo.faults[0].restart is True
    with pytest.raises(ValueError, match="swarmrt up"):
        run_sim(topo, tmp_path / "x")


def test_no_fault_paths_are_bit_identical(tmp_path):
    """The filter without faults, and faults with no effect, change nothing at all."""
    ov = ["sim.duration=20"]
    # the pre-fault code path: the topology's own in-neighbours and PassThrough
    old = sim(tmp_path, "old", triangle(overrides=ov), link_filter=PassThrough())
    new = sim(tmp_path, "new", triangle(overrides=ov))
    nil = sim(tmp_path, "nil", triangle(["delay links=* ms=0", "loss links=* rate=0"], ov))
    ref = (old.run_dir / "timeseries.csv").read_bytes()
    assert (new.run_dir / "timeseries.csv").read_bytes() == ref
    assert (nil.run_dir / "timeseries.csv").read_bytes() == ref
    assert new.summary["faults"]["total"]["dropped"] == 0


# --- sweeps -----------------------------------------------------------------------------------


def test_sweep_param_kinds_and_errors(tmp_path):
    params, runs = plan_sweep(TRIANGLE, ["fault.delay.ms=0,100", "estimator.gamma=5,10"],
                              sets=["sim.duration=1"], repeat=2, out=tmp_path)
    assert [p.target for p in params] == ["fault", "set"] and len(runs) == 8
    assert runs[0].faults == ["delay ms=0"] and runs[1].overrides[-1] == "sim.seed=2"
    _, runs = plan_sweep(TRIANGLE, ["d=0,50"], faults=["delay links=R1->R2 ms={d}"], out=tmp_path)
    assert [r.faults for r in runs] == [["delay links=R1->R2 ms=0"], ["delay links=R1->R2 ms=50"]]
    for bad, needle in ((["x=1"], "neither a --set key"), (["fault.nope.ms=1"], "fault.KIND.KEY"),
                        (["fault.loss.rate=2"], "rate must be <= 1"),
                        (["estimator.gama=3"], "gama")):
        with pytest.raises(SweepError, match=needle) as e:
            plan_sweep(TRIANGLE, bad, out=tmp_path)
        assert "\n" not in str(e.value)
    with pytest.raises(SweepError, match="placeholder"):
        plan_sweep(TRIANGLE, [], faults=["delay ms={d}"], out=tmp_path)
    with pytest.raises(SweepError, match="runtime up"):
        plan_sweep(TRIANGLE, [], faults=["crash robot=R1 at=1"], out=tmp_path)


def test_sweep_runs_in_parallel_and_writes_json_csv_plots(tmp_path):
    res = run_sweep(TRIANGLE, ["fault.delay.ms=0,100"], sets=["sim.duration=1"], out=tmp_path,
                    jobs=2)
    assert not res.failed
    doc = json.loads((tmp_path / "sweep.json").read_text())
    lat = {r["params"]["fault.delay.ms"]: r["metrics"]["faults.latency_mean_s"]
           for r in doc["runs"]}
    assert lat[0] == pytest.approx(0.01) and lat[100] == pytest.approx(0.11)
    rows = (tmp_path / "sweep.csv").read_text().splitlines()
    assert len(rows) == 3 and "fault.delay.ms" in rows[0] and "E_final" in rows[0]
    assert (tmp_path / "plots" / "E_final__fault.delay.ms.png").stat().st_size > 1000
    for r in doc["runs"]:
        assert (Path(r["run_dir"]) / "summary.json").exists()


def test_sweep_plots_name_units_and_skip_metrics_without_data(tmp_path):
    from swarmrt.sweep import metric_label, param_label

    assert metric_label("rmse_position.R1") == "RMSE of position, R1 [m]"
    assert metric_label("convergence_time_s") == "convergence time [s]"
    assert param_label("fault.delay.ms") == "fault.delay.ms [ms]"
    res = run_sweep(TRIANGLE, ["fault.delay.ms=0,100"], sets=["sim.duration=0.5"],
                    out=tmp_path, jobs=1)
    names = {p.name for p in res.plots}
    # 0.5 s never converges: no convergence-time plot saying "(no data)"
    assert "convergence_time_s__fault.delay.ms.png" not in names
    assert "E_final__fault.delay.ms.png" in names

"""Chaos: random crashes and restarts of robot processes, from the run's seed (issue 8 item 3).

The schedule tests are pure (no processes); two runs of ``swarmrt up`` check that every crash is
followed by a restart, nothing is left behind and the formation recovers (lockstep), and that a
crashed robot stands still while its neighbours go on and its spare rejoins (real time).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarmrt.chaos import chaos_times, crash_schedule
from swarmrt.faults import ChaosFault, CrashFault, FaultError, parse_fault_string, validate_fault
from swarmrt.metrics import load_timeseries, total_error
from swarmrt.runtime.histogram import Histogram
from swarmrt.runtime.up import Launcher, UpOptions, run_up
from swarmrt.sim import run_sim
from swarmrt.topology import TopologyError, load_topology
from tests.proctools import run_processes

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
FOLLOWERS = {"R1", "R2", "R3"}


def _schedule(faults: list[str], overrides: tuple[str, ...] = ()) -> list[tuple[float, str]]:
    topo = load_topology(TRIANGLE, ["sim.duration=600", *overrides], faults)
    return [(c.at, c.robot) for c in crash_schedule(topo)]


# ----------------------------------------------------------------------------------------------
# the schedule (pure)


def test_same_seed_same_schedule_other_seed_other_schedule():
    f = ["chaos rate=2/min"]
    a, b = _schedule(f), _schedule(f)
    assert a == b and len(a) > 5
    assert {r for _, r in a} <= FOLLOWERS and len({r for _, r in a}) == 3  # followers only
    c = _schedule(f, ("sim.seed=2",))
    assert [t for t, _ in c] != [t for t, _ in a]
    # periodic: the same, and each time within the jitter of its slot
    p = ["chaos every=30 mode=periodic jitter=5 start=10 end=310"]
    s1, s2 = _schedule(p), _schedule(p, ("sim.seed=2",))
    assert _schedule(p) == s1 != s2
    assert len(s1) == 9  # slots 40, 70, …, 280 (310 is the end, not in [start, end))
    for i, (t, _) in enumerate(s1, 1):
        assert abs(t - (10 + 30 * i)) <= 5
    # the victims' stream is separate from the times: another pool keeps the times
    q = _schedule(["chaos rate=2/min robots=[R1, R2]"])
    assert [t for t, _ in q] == [t for t, _ in a] and {r for _, r in q} <= {"R1", "R2"}


def test_poisson_rate_window_leader_and_no_restart():
    times = chaos_times(ChaosFault(kind="chaos", rate=1.0), seed=7, n=0, duration=60_000.0)
    gaps = np.diff([0.0, *times])
    assert len(times) == pytest.approx(1000, rel=0.1)  # 1 per minute over 1000 minutes
    assert float(np.mean(gaps)) == pytest.approx(60.0, rel=0.1)
    assert float(np.std(gaps)) == pytest.approx(60.0, rel=0.15)  # exponential: sd = mean
    w = _schedule(["chaos rate=6/min start=100 end=200"])
    assert w and all(100 <= t < 200 for t, _ in w)
    assert "R0" in {r for _, r in _schedule(["chaos rate=6/min leader=true"])}
    once = _schedule(["chaos rate=6/min restart=false"])
    assert sorted(r for _, r in once) == sorted(FOLLOWERS)  # each follower dies once, then done
    topo = load_topology(TRIANGLE, [], ["chaos rate=6/min restart=false", "crash robot=R1 at=3"])
    crashes = crash_schedule(topo)
    assert all(isinstance(c, CrashFault) for c in crashes)
    assert [c.at for c in crashes] == sorted(c.at for c in crashes)
    assert any(c.at == 3 and c.robot == "R1" for c in crashes)


def test_chaos_spec_errors_are_one_line():
    good = validate_fault(parse_fault_string("chaos rate=1/min restart_after=0.5"), "x")
    toml = validate_fault({"kind": "chaos", "rate": "1/min", "restart_after": 0.5}, "x")
    assert good == toml and good.interval == 60.0 and good.restart is True
    assert validate_fault(parse_fault_string("chaos rate=2/s"), "x").interval == 0.5
    bad = {
        "chaos": "exactly one of rate",
        "chaos rate=1/min every=60": "exactly one of rate",
        "chaos rate=fast": "is not a number",
        "chaos rate=-1": "rate must be > 0",
        "chaos every=60 jitter=5": "jitter belongs to mode periodic",
        "chaos every=60 mode=periodic jitter=40": "at most half the interval",
        "chaos rate=1 robot=R1": "did you mean 'robots'",
        "chaos rate=1 mode=bursty": "mode must be one of poisson, periodic",
    }
    for text, want in bad.items():
        with pytest.raises(FaultError) as exc:
            validate_fault(parse_fault_string(text), "x")
        assert want in str(exc.value) and "\n" not in str(exc.value), (text, str(exc.value))
    for text, want in {"chaos rate=1 robots=[R0, R1]": "add leader=true",
                       "chaos rate=1 robots=[R9]": "unknown robot 'R9'"}.items():
        with pytest.raises(TopologyError) as exc:
            load_topology(TRIANGLE, [], [text])
        assert want in str(exc.value) and "\n" not in str(exc.value)


def test_sim_refuses_chaos_and_up_counts_spares(tmp_path):
    topo = load_topology(TRIANGLE, ["sim.duration=30"], ["chaos every=4 mode=periodic"])
    with pytest.raises(ValueError, match="chaos faults stop and start robot processes"):
        run_sim(topo, tmp_path / "sim")
    need = Launcher(topo, TRIANGLE, tmp_path / "up", UpOptions())._spares_needed()
    per_robot: dict[str, int] = {}
    for c in crash_schedule(topo):
        per_robot[c.robot] = per_robot.get(c.robot, 0) + 1
    assert need == per_robot and sum(need.values()) == 7  # 4, 8, …, 28


def test_histogram_percentiles_match_the_exact_ones():
    rng = np.random.default_rng(3)
    xs = rng.exponential(2.0, 20_000)
    h = Histogram()
    for x in xs:
        h.add(float(x))
    v = np.sort(xs)
    got = h.percentiles()
    assert got["max"] == float(v[-1])
    assert abs(got["p50"] - v[len(v) // 2]) <= 0.01
    assert abs(got["p99"] - v[int(np.ceil(0.99 * len(v))) - 1]) <= 0.01
    assert Histogram().percentiles() == {"p50": None, "p99": None, "max": None}


# ----------------------------------------------------------------------------------------------
# real processes


@pytest.mark.processes
def test_chaos_on_real_processes_lockstep(tmp_path):
    # the reading whose recovery the tail bound (+0.01) was measured with: under the printed
    # reading, now the default, E settles more slowly and the crash-free tail itself drifts
    ov = ["sim.duration=34", "estimator.reading=uniform"]
    faults = ["chaos every=4 mode=periodic jitter=1 end=26"]
    topo = load_topology(TRIANGLE, ov, faults)
    planned = crash_schedule(topo)
    assert len(planned) == 6
    opts = UpOptions(overrides=tuple(ov), faults=tuple(faults))
    res = run_up(topo, TRIANGLE, tmp_path / "up", opts)
    assert res.error is None, res.error
    assert not run_processes(res.run_id)
    s = res.summary
    assert s["complete"] is True and s["recorded_ticks"] == topo.ticks + 1
    f = s["faults"]
    assert [c["robot"] for c in f["crashes"]] == [c.robot for c in planned]
    for c, p in zip(f["crashes"], planned, strict=True):
        assert c["t"] >= p.at - 1e-9
    assert len(f["restarts"]) == len(f["crashes"]) == 6
    for c, r in zip(f["crashes"], f["restarts"], strict=True):
        assert r["robot"] == c["robot"] and r["t"] >= c["t"]
        assert r["down_wall_s"] < 1.0, r
    # the formation recovers after the last crash: back to the crash-free run's error
    ts = load_timeseries(tmp_path / "up" / "timeseries.csv")
    e, t = total_error(ts, topo), ts["t"]
    ref = load_topology(TRIANGLE, ov)
    run_sim(ref, tmp_path / "ref")
    e_ref = total_error(load_timeseries(tmp_path / "ref" / "timeseries.csv"), ref)
    last = f["crashes"][-1]["t"]
    hit = (t >= last) & (t < last + 2.0)
    assert float(np.nanmax(np.abs(e[hit] - e_ref[hit]))) > 0.01  # the crash did disturb it
    # E has a ripple (≈ 0.06…0.10 here) that the restarted estimators rejoin with a small phase
    # error: compare levels (not above the crash-free run's) and the mean distance
    tail = t >= t[-1] - 3.0
    assert float(np.nanmax(e[tail])) <= float(np.nanmax(e_ref[tail])) + 0.01
    assert float(np.nanmean(np.abs(e[tail] - e_ref[tail]))) < 0.01


@pytest.mark.processes
def test_crash_in_real_time_robot_stops_neighbours_go_on(tmp_path):
    """Real time: the crashed robot's command becomes (0, 0) in the plant (it stands still),
    the robot downstream keeps moving, the spare rejoins after restart_after."""
    ov = ["sim.duration=12"]
    faults = ["crash robot=R2 at=4 restart=true restart_after=1.5"]
    topo = load_topology(TRIANGLE, ov, faults)
    res = run_up(topo, TRIANGLE, tmp_path, UpOptions(clock="realtime", overrides=tuple(ov),
                                                     faults=tuple(faults)))
    assert res.error is None, res.error
    assert not run_processes(res.run_id)
    f = res.summary["faults"]
    assert [c["robot"] for c in f["crashes"]] == ["R2"] and len(f["restarts"]) == 1
    assert 1.4 < f["restarts"][0]["down_wall_s"] < 3.0
    ts = load_timeseries(tmp_path / "timeseries.csv")
    t = ts["t"]
    down = (t > f["crashes"][0]["t"] + 0.2) & (t < f["crashes"][0]["t"] + 1.2)
    pose = np.stack([ts["R2.x"][down], ts["R2.y"][down], ts["R2.theta"][down]])
    assert down.sum() > 50 and np.all(pose == pose[:, :1])  # stands still: (0, 0) applied
    assert np.all(np.isnan(ts["R2.v"][down]))  # and the record does not show a stale command
    assert np.ptp(ts["R3.x"][down]) > 0.5  # R3 (listening to R2) does not wait for it
    after = t > f["restarts"][0]["t"] + 0.5
    assert np.ptp(ts["R2.x"][after]) > 1.0  # R2 moves again: the spare took over

"""`swarmrt bench --quick`: a smoke test of the benchmark's plumbing (the figures are not checked
against any limit — on a shared 2-core machine they are not reproducible enough for a test)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import uuid

import psutil
import pytest

from swarmrt.bench.report import MD_BEGIN, MD_END
from swarmrt.bench.scenarios import swarm_edges, swarm_toml
from swarmrt.bench.suite import fit_exponent
from swarmrt.topology import parse_topology
from tests.proctools import kill_all

MARK = "SWARMRT_BENCH_TEST"


def _marked(token: str) -> list[psutil.Process]:
    """Live processes started with ``$SWARMRT_BENCH_TEST == token`` in their environment."""
    found = []
    for p in psutil.process_iter():
        try:
            if p.status() != psutil.STATUS_ZOMBIE and p.environ().get(MARK) == token:
                found.append(p)
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
    return found


def _number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def test_generated_swarm_is_a_valid_connected_topology():
    for n in (2, 4, 16, 128):
        topo = parse_topology(swarm_toml(n, 2.0), f"bench-{n}.toml")
        assert len(topo.robots) == n and topo.robot_ids[0] == "R0"
        edges = swarm_edges(n)
        assert all(a < b for a, b in edges)  # acyclic: every edge goes to a later robot
        # every follower has an in-neighbour, so every one reaches the leader
        assert {b for _, b in edges} == set(range(1, n))
        if n >= 4:
            assert sum(1 for _, b in edges if b == 3) == 2  # a cross link beside the tree edge
    with pytest.raises(ValueError):
        swarm_toml(1, 1.0)


def test_fit_exponent_recovers_a_power_law():
    points = {n: 2.0 * n**1.5 for n in (4, 16, 64)}
    assert fit_exponent(points) == pytest.approx(1.5)
    assert fit_exponent({4: 1.0}) is None


@pytest.mark.processes
@pytest.mark.slow
def test_bench_quick_writes_every_required_key(tmp_path):
    out = tmp_path / "bench.json"
    md = tmp_path / "benchmarks.md"
    md.write_text("# Benchmarks\n\nhand-written text stays\n", encoding="utf-8")
    token = uuid.uuid4().hex
    env = dict(os.environ, **{MARK: token})
    cmd = [sys.executable, "-m", "swarmrt.cli", "bench", "--quick", "--robots", "4",
           "--json", str(out), "--markdown", str(md)]
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240,
                              cwd=tmp_path)
    finally:
        left = _marked(token)
        kill_all([p.pid for p in left])
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert not left, f"processes outlived swarmrt bench: {[p.cmdline() for p in left]}"
    r = json.loads(out.read_text())
    assert r["errors"] == [], r["errors"]
    for key in ("rtf", "tick_ms", "startup_s", "rss_mb_max"):
        assert _number(r["lockstep"]["4"][key]), ("lockstep", key, r["lockstep"]["4"])
    assert _number(r["inprocess"]["4"]["rtf"])
    assert _number(r["ratio"]["4"])
    assert _number(r["realtime"]["4"]["deadline_miss_rate"])
    assert _number(r["realtime"]["4"]["jitter_p99_ms"])
    assert _number(r["realtime"]["4"]["jitter_p50_ms"])
    for key in ("swarmrt_p50_us", "swarmrt_p99_us", "zenoh_p50_us", "zenoh_p99_us",
                "overhead_ratio_p50"):
        assert _number(r["latency"][key]), (key, r["latency"])
    assert r["latency"]["messages"] > 0
    assert _number(r["rss_mb_max"]) and r["rss_mb_max"] > 1.0
    assert r["lockstep"]["4"]["rtf"] > 0 and r["inprocess"]["4"]["rtf"] > 0
    for name in ("zmq", "cyclonedds"):  # measured, or skipped with a reason — never silent
        alt = r["transports"][name]
        assert alt.get("skipped") or _number(alt["latency"]["p50_us"]), (name, alt)
    assert r["machine"]["cores"] and r["machine"]["eclipse_zenoh"]
    text = md.read_text()
    assert "hand-written text stays" in text and MD_BEGIN in text and MD_END in text
    assert "| 4 |" in text
    assert _number(r["lockstep_peer"]["4"]["rtf"])  # --zmode peer beside the router
    sk = r["skeleton"]["4"]  # the bare skeleton beside swarmrt, and the ratio of their CPU
    assert _number(sk["cpu_ms_per_tick"]["total"]) and sk["cpu_ms_per_tick"]["total"] > 0
    assert _number(sk["ratio"]) and sk["ratio"] > 0
    assert "bare skeleton" in text
    h = r["hosts"]["4"]  # lockstep with hosts (2 robots per process), checked against sim
    assert h["robots_per_process"] == 2 and h["identical_to_sim"] is True and _number(h["rtf"])
    assert len(r["realtime_hosts"]["4"]["runs"]) == 1  # --quick: one run (three in a full one)


@pytest.mark.processes
def test_skeleton_runs_every_tick_and_leaves_no_process():
    """The skeleton's plant reaches its last tick with every robot process answering; CPU is
    counted for every role, and the router, plant and robots are all gone afterwards."""
    from swarmrt.bench.skeleton import run_skeleton

    before = {c.pid for c in psutil.Process().children(recursive=True)}
    r = run_skeleton(3, 60)
    left = [c for c in psutil.Process().children(recursive=True)
            if c.pid not in before and c.status() != psutil.STATUS_ZOMBIE]
    kill_all([c.pid for c in left])
    assert not left, [c.cmdline() for c in left]
    assert r.ticks == 60 and r.wall_s > 0
    assert set(r.cpu_s) == {"robot", "plant", "router"}
    assert all(v > 0 for v in r.cpu_s.values()), r.cpu_s
    assert len(r.rss_mb) == 3 and all(mb > 1 for mb in r.rss_mb)


@pytest.mark.processes
def test_ctrl_c_stops_the_whole_bench(tmp_path):
    """SIGINT during a `swarmrt up` run ends the bench (exit 130), not only that run, and leaves
    no process behind."""
    token = uuid.uuid4().hex
    env = dict(os.environ, **{MARK: token})
    cmd = [sys.executable, "-m", "swarmrt.cli", "bench", "--robots", "4", "--only", "lockstep",
           "--json", str(tmp_path / "bench.json")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=tmp_path, start_new_session=True)
    try:
        deadline = time.monotonic() + 120  # until the first swarm's plant is running
        while time.monotonic() < deadline and not any(
                "swarmrt.runtime.plant" in " ".join(p.cmdline()) for p in _marked(token)):
            time.sleep(0.1)
        time.sleep(1.0)
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 130, err[-2000:]
        assert "lockstep, peers" not in err and "robots, 10 s × 3" in err, err[-2000:]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        left = _marked(token)
        kill_all([p.pid for p in left])
    assert not left, f"processes outlived swarmrt bench: {[p.cmdline() for p in left]}"
    assert not (tmp_path / "bench.json").exists()


def test_quick_bench_is_one_small_swarm_and_prints_only_what_ran(tmp_path):
    """``--quick`` without ``--robots`` runs one 4-robot swarm (it ran 4/16/64/128 robots, 9.5 min
    at load 80), and ``--only`` prints the tables of the parts it ran, no empty ones."""
    out = tmp_path / "bench.json"
    proc = subprocess.run(
        [sys.executable, "-m", "swarmrt.cli", "bench", "--quick", "--only", "inprocess",
         "--json", str(out)], capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(out.read_text())
    assert r["config"]["robots"] == [4] and list(r["inprocess"]) == ["4"]
    assert "in-process: 4 robots" in proc.stderr and "16 robots" not in proc.stderr
    assert "Lockstep (swarmrt up) vs in-process simulator" in proc.stdout  # its in-process column
    for absent in ("Real time at Ts", "Estimate latency", "Per-tick time vs N", "Targets on"):
        assert absent not in proc.stdout, proc.stdout
    assert "issue" not in proc.stdout.lower()

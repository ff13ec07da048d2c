"""Hosts (``[runtime] robots_per_process`` K > 1): K robots' agents per process, one batch per
flush — real processes over Zenoh on loopback, compared byte for byte with the simulator."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from swarmrt import keys, messages
from swarmrt.bench.scenarios import write_swarm
from swarmrt.messages import BadMessage
from swarmrt.runtime.host import HostProcess, _decode_batch, host_map
from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.runtime.zconfig import ZenohOptions
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"


def _up_equals_sim(path: Path, tmp: Path, overrides: list[str],
                   faults: tuple[str, ...] = ()) -> dict:
    topo = load_topology(path, overrides, faults)
    res = run_up(topo, path, tmp / "up", UpOptions(overrides=tuple(overrides), faults=faults))
    pids = list(res.pids.values())
    try:
        assert res.error is None, res.error
        run_sim(topo, tmp / "sim")
        assert ((tmp / "up" / "timeseries.csv").read_bytes()
                == (tmp / "sim" / "timeseries.csv").read_bytes())
    finally:
        assert wait_gone(pids, 5.0) == [], "a process outlived swarmrt up"
        assert not run_processes(res.run_id)
    return res.summary


def test_hosts_split_the_robots_in_topology_order():
    topo = load_topology(TRIANGLE, ["runtime.robots_per_process=3"])
    assert host_map(topo) == {"host0": ["R0", "R1", "R2"], "host1": ["R3"]}
    assert load_topology(TRIANGLE).hosts() == [["R0"], ["R1"], ["R2"], ["R3"]]


def test_a_host_subscribes_to_its_own_poses_and_the_hosts_it_hears_only(tmp_path):
    path = write_swarm(tmp_path, 16, 1.0)
    topo = load_topology(path, ["runtime.robots_per_process=4"])
    h = HostProcess(topo, "host3", "r1", ZenohOptions())  # R12…R15: hear R5…R14
    subs = h.subscriptions()
    assert subs[0] == keys.host_poses("r1", "host3")
    assert keys.host_out("r1", "host3") not in subs  # its own robots are heard in the process
    heard = {j for rid in h.ids for j in h.nodes[rid].in_neighbours}
    want = {hh for hh, ids in host_map(topo).items() if hh != "host3" and heard & set(ids)}
    assert {s for s in subs if "/host/" in s} == {keys.host_out("r1", hh) for hh in want}
    # each agent's own inbox: its in-neighbours only (the ticker subscribes to nothing else)
    assert all(set(h.nodes[rid].in_neighbours) < set(topo.robot_ids) - {rid} for rid in h.ids)


def test_a_batch_is_checked_item_by_item_and_by_the_host_its_key_names():
    ok = {"v": 1, "kind": "batch", "host": "host0",
          "items": [{"kind": "cmd", "id": "R1", "k": 3, "u": [1.0, 0.5], "diag": {}}]}
    assert _decode_batch(messages.encode(ok), frozenset({"R0", "R1"}))[0]["u"] == (1.0, 0.5)
    with pytest.raises(BadMessage):  # R1 is not a robot of this host: the whole batch goes
        _decode_batch(messages.encode(ok), frozenset({"R2", "R3"}))
    bad = dict(ok, items=[{"kind": "cmd", "id": "R1", "k": 3, "u": [float("nan"), 0.0]}])
    with pytest.raises(BadMessage):
        _decode_batch(messages.encode(bad), frozenset({"R1"}))
    with pytest.raises(BadMessage):
        _decode_batch(messages.encode(dict(ok, items=[{"kind": "stats"}])), frozenset({"R1"}))


@pytest.mark.processes
def test_lockstep_with_two_robots_per_process_equals_sim(tmp_path):
    s = _up_equals_sim(TRIANGLE, tmp_path, ["sim.duration=5", "runtime.robots_per_process=2"])
    assert s["complete"] is True
    assert len(set(s["pids"].values())) == 2  # 4 robots in 2 processes


def test_a_stalled_robot_in_a_host_equals_sim(tmp_path):
    """A lockstep stall of one robot of a host is that robot's alone, as in sim."""
    s = _up_equals_sim(TRIANGLE, tmp_path, ["sim.duration=4", "runtime.robots_per_process=2"],
                       ("stall robot=R2 ms=500 at=1",))
    assert s["complete"] is True and s["processes"]["R2"]["stalled_ticks"] == 50


def test_a_real_time_robot_stall_in_a_host_is_refused(tmp_path):
    out = subprocess.run([sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE),
                          "--robots-per-process", "2", "--clock", "realtime",
                          "--fault", "stall robot=R2 ms=300 at=1", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert "would stall every robot of its host" in " ".join(out.stderr.split())
    assert not (tmp_path / "run").exists()


@pytest.mark.processes
def test_64_robots_in_hosts_equal_sim(tmp_path):
    path = write_swarm(tmp_path / "topo", 64, 0.5)
    s = _up_equals_sim(path, tmp_path, ["runtime.robots_per_process=16"])
    assert s["complete"] is True and len(set(s["pids"].values())) == 4


@pytest.mark.processes
def test_hosts_with_secure_are_refused_in_one_line(tmp_path):
    certs = tmp_path / "certs"
    subprocess.run([sys.executable, "-m", "swarmrt.cli", "certs", str(certs), "--topology",
                    str(TRIANGLE)], check=True, capture_output=True, timeout=120)
    out = subprocess.run([sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE),
                          "--robots-per-process", "2", "--secure", str(certs),
                          "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    err = " ".join(out.stderr.split())
    assert "robots_per_process = 2 with --secure" in err and "one process per robot" in err
    assert not (tmp_path / "run").exists()  # refused before anything was made or started

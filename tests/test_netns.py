"""The triangle across real (virtual) hosts: Linux network namespaces on one bridge.

Hosts (tests/netlab.py, 10.77.0.0/24 inside the lab's namespaces only): ``router`` (.1) runs
`swarmrt router`, ``ctl`` (.2) the plant, the supervisor and a stats tap, ``r0``…``r3``
(.10–.13) one `swarmrt agent` each — every process started with `ip netns exec HOST swarmrt …`,
a Zenoh client of the router's address. The plant is started last, once every robot is up.

* lockstep: the record is byte-identical to the in-process simulator's (which `swarmrt up`
  equals, tests/test_up.py);
* real time: across the namespaces and locally alike, properties that survive a loaded host
  (issue 13), never a match of two real-time runs (a 2 % match of the leader's RMSE failed at
  load average ≈ 25): every tick recorded, E bounded by the lockstep run's E_max (the start
  transient) times REALTIME_E_FACTOR (5: a diverging run is 1e3–1e7 ×), the leader's RMSE
  within REALTIME_RMSE_FACTOR of the lockstep run's, the counters consistent (deadline misses ≤
  ticks, every robot stepped), and link R2->R3 loses nothing;
* 30 % packet loss on R3's input (nftables `numgen random mod 100 < 30 drop`, inside r3's
  namespace), R3 on Zenoh's UDP transport: swarmrt's measured drop fraction of link R2->R3
  (1 − estimates that reached R3 / estimates R2 published) is 0.30 ± 0.05 (at least 0.25 on a
  host so loaded that the other robots miss more than 20 % of their deadlines: a starved R3 then
  loses datagrams in its own socket buffer too), as is the one of the same fault injected by
  swarmrt's own fault injector (`loss links=R2->R3 rate=0.3`); R3's commands
  all reach the plant (its deadline misses are the lost poses, on top of the misses the host's
  load causes every robot: 1 − (1 − m)(1 − 0.30) ± 0.10, m = the other robots' mean miss rate)
  and the run starts
  without waiting out a lost first pose (tests/test_lossy_links.py);
* the same loss with R3 on TCP: the loss becomes latency — R2->R3's wall-clock latency (robot
  stats ``wall_latency_ms``) grows by hundreds of ms (retransmissions). Whether messages are also
  lost is not fixed: when a retransmission stall fills the router's queue towards R3, Zenoh drops
  (its default congestion control for publications). Eight runs of this test gave drop fractions
  0 (five times), 0.22, 0.40 and 0.69 (the last in CI), with the code before and after the
  run-to-completion change alike, so the test reports the drop and does not bound it;
* a userspace relay (tests/netrelay.py) delaying R3's TCP link by 100 ms each way: R2->R3's
  measured latency is at least 100 ms (less RELAY_TOL_MS) and at most 100 ms + the undelayed
  baseline's p99 + RELAY_TOL_MS (a loaded host adds its scheduling delay to both runs).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.netlab import NetLab, missing_capability
from tests.proctools import wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
HOSTS = {"router": 1, "ctl": 2, "r0": 10, "r1": 11, "r2": 12, "r3": 13}
PORT, RELAY_PORT = 7447, 7448
LOSS_PERCENT = 30
LOSS_TOL = 0.05
OVERLOADED = 0.2  # the robots' deadline-miss rate above which the host itself drops datagrams
RELAY_MS = 100.0
RELAY_TOL_MS = 15.0
RELAY_DROP_MAX = 0.05  # what a loaded host may cost the relayed link (see the relay test)
# real time: E_max at most this × the lockstep run's (the start transient): a diverging run is
# 1e3–1e7 × (issue 13's table, before its fixes); timing noise alone gave 2.6× in a 60 s run at
# load average ≈ 24 (263.5 against 102.6)
REALTIME_E_FACTOR = 5.0
REALTIME_RMSE_FACTOR = 2.0  # real time: the leader's RMSE within this factor of lockstep's

pytestmark = [pytest.mark.processes, pytest.mark.slow]


@pytest.fixture(scope="module")
def lab():
    why = missing_capability(need_nft=True)
    if why is not None:
        pytest.skip(why)
    net = NetLab(HOSTS).open()
    try:
        yield net
    finally:
        net.close()
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert net.prefix not in out, f"namespaces left behind:\n{out}"


@dataclass
class NetRun:
    run_dir: Path
    summary: dict
    tap: list[dict] = field(default_factory=list)
    nft_dropped: int | None = None

    def final(self, proc: str) -> dict:
        """The last counters ``proc`` published (its final ones when it stopped cleanly)."""
        recs = [r["counters"] for r in self.tap if r["kind"] == "stats" and r["id"] == proc]
        assert recs, f"no stats of {proc} on the bus"
        return recs[-1]


class Swarm:
    """The processes of one run across the lab; :meth:`close` ends every one of them."""

    def __init__(self, lab: NetLab, tmp: Path, run_id: str):
        self.lab, self.tmp, self.run_id = lab, tmp, run_id
        self.procs: dict[str, subprocess.Popen] = {}
        (tmp / "logs").mkdir(parents=True, exist_ok=True)

    def start(self, name: str, host: str, argv: list[str]) -> subprocess.Popen:
        log = (self.tmp / "logs" / f"{name}.log").open("wb")
        env = dict(os.environ, RUST_LOG=os.environ.get("NETLAB_RUST_LOG", "error"))
        env.pop("SWARMRT_PARENT_PID", None)
        p = subprocess.Popen(self.lab.exec_argv(host, [sys.executable, "-m", *argv]),
                             stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                             env=env, start_new_session=True, cwd=ROOT)
        log.close()
        self.procs[name] = p
        return p

    def log(self, name: str) -> str:
        return (self.tmp / "logs" / f"{name}.log").read_text(errors="replace")

    def wait_for(self, what, timeout: float = 30.0, name: str = "") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if what():
                return
            if name and self.procs[name].poll() is not None:
                break
            time.sleep(0.05)
        logs = "\n".join(f"--- {n}\n{self.log(n)[-1500:]}" for n in self.procs)
        raise AssertionError(f"timed out waiting ({name or what})\n{logs}")

    def stop(self, name: str, timeout: float = 3.0) -> None:
        p = self.procs[name]
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
            try:
                p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=3)

    def close(self) -> list[int]:
        for name in self.procs:
            self.stop(name)
        return wait_gone([p.pid for p in self.procs.values()], 3.0)


def _run_across(lab: NetLab, tmp: Path, clock: str, duration: float, r3_connect: str | None = None,
                before_plant=None, relay_ms: float | None = None) -> NetRun:
    """The triangle across the lab; ``r3_connect``: R3's endpoint (default the router's TCP)."""
    run_id = f"net-{clock}-{os.getpid()}-{int(time.monotonic() * 1000) % 100000}"
    router_ip = lab.ip("router")
    tcp, udp = f"tcp/{router_ip}:{PORT}", f"udp/{router_ip}:{PORT}"
    common = [str(TRIANGLE), "--run-id", run_id, "--set", f"sim.duration={duration}",
              "--clock", clock]
    sw = Swarm(lab, tmp, run_id)
    impaired = False
    tap_file = tmp / "tap.jsonl"
    try:
        # a 10 s lease: a client on a lossy link drops the router's session when it hears
        # nothing from it for the router's lease (keep-alives every lease/4 are lost too)
        sw.start("router", "router", ["swarmrt.cli", "router", "--listen", tcp, "--listen", udp,
                                      "--lease-ms", "10000"])
        sw.wait_for(lambda: "router ready" in sw.log("router"), name="router")
        if relay_ms is not None:
            sw.start("relay", "router", ["tests.netrelay", f"{router_ip}:{RELAY_PORT}",
                                         f"{router_ip}:{PORT}", "--delay-ms", str(relay_ms)])
            sw.wait_for(lambda: "relay ready" in sw.log("relay"), name="relay")
        sw.start("tap", "ctl", ["tests.zenohtap", "--run-id", run_id, "--connect", tcp,
                                "--out", str(tap_file)])
        sw.wait_for(lambda: "tap ready" in sw.log("tap"), name="tap")
        run_dir = tmp / "run"
        sw.start("supervisor", "ctl", ["swarmrt.cli", "supervisor", *common, "--connect", tcp,
                                       "--run-dir", str(run_dir)])
        for i in range(4):
            ep = r3_connect if (i == 3 and r3_connect) else tcp
            sw.start(f"R{i}", f"r{i}", ["swarmrt.cli", "agent", *common, "--connect", ep,
                                        "--robot", f"R{i}"])

        def all_up() -> bool:
            text = tap_file.read_text() if tap_file.exists() else ""
            return all(f'"alive", "id": "{p}"' in text for p in
                       ("supervisor", "R0", "R1", "R2", "R3"))

        sw.wait_for(all_up, timeout=60)
        if before_plant is not None:
            before_plant()
            impaired = True
        sw.start("plant", "ctl", ["swarmrt.cli", "plant", *common, "--connect", tcp,
                                  "--run-dir", str(run_dir), "--start-timeout", "30"])
        for name in ("plant", "supervisor"):
            rc = sw.procs[name].wait(timeout=duration * 10 + 60)
            assert rc == 0, f"{name} exited with {rc}:\n{sw.log(name)}"
        # a robot that lost the stop order (loss on its link) is stopped here: its final counters
        # still leave (only its input is impaired) and the tap records them
        for i in range(4):
            try:
                sw.procs[f"R{i}"].wait(timeout=3)
            except subprocess.TimeoutExpired:
                sw.stop(f"R{i}")
        time.sleep(0.5)
        nft_dropped = lab.dropped_counter("r3")[0] if impaired else None
    finally:
        survivors = sw.close()
        if impaired:
            lab.nft_flush("r3")  # the lab is shared by the module's tests
    assert survivors == [], f"processes survived: {survivors}"
    summary = json.loads((run_dir / "summary.json").read_text())
    tap = [json.loads(ln) for ln in tap_file.read_text().splitlines() if ln.strip()]
    return NetRun(run_dir, summary, tap, nft_dropped)


def _link(run: NetRun, src: str = "R2", dst: str = "R3") -> tuple[float, dict]:
    """(drop fraction, wall latency) of link src->dst from the final stats on the bus.

    Arrived = ``wall_latency_ms.n``: every estimate of ``src`` that reached ``dst``'s process
    (the link counter ``arrived`` counts only those that also pass the tick checks: with its
    poses lost too, a robot drops an estimate more than one tick ahead of its newest pose)."""
    src_c, dst_c = run.final(src), run.final(dst)
    # counters of a moment before the end would count a second of messages as lost
    assert src_c["final"] and dst_c["final"], f"the final counters of {src} or {dst} never came"
    published = src_c["ticks"] + 1  # tick −1 (initial message) and one per step
    lat = dst_c["links"][f"{src}->{dst}"]["wall_latency_ms"]
    return 1.0 - lat["n"] / published, lat


def _fmt(lat: dict) -> str:
    return (f"mean {lat['mean']:.2f} ms, p50 {lat['p50']:.2f}, p99 {lat['p99']:.2f}, "
            f"max {lat['max']:.2f} (n = {lat['n']})")


def test_lockstep_across_namespaces_equals_sim(lab, tmp_path):
    run = _run_across(lab, tmp_path / "net", "lockstep", 4.0)
    topo = load_topology(TRIANGLE, ["sim.duration=4.0"])
    run_sim(topo, tmp_path / "sim")
    assert run.summary["complete"] is True
    assert (run.run_dir / "timeseries.csv").read_bytes() == \
        (tmp_path / "sim" / "timeseries.csv").read_bytes()


@pytest.fixture(scope="module")
def realtime_baseline(lab, tmp_path_factory) -> NetRun:
    return _run_across(lab, tmp_path_factory.mktemp("rt"), "realtime", 4.0)


def _check_realtime(run_summary: dict, ref: dict, ticks: int, what: str) -> None:
    """Properties of a real-time run that hold on a loaded host (module docstring)."""
    assert run_summary["recorded_ticks"] == ticks + 1, what
    assert run_summary["E_max"] <= REALTIME_E_FACTOR * ref["E_max"], (what, run_summary["E_max"])
    a, b = run_summary["robots"]["R0"]["rmse_position"], ref["robots"]["R0"]["rmse_position"]
    assert b / REALTIME_RMSE_FACTOR <= a <= REALTIME_RMSE_FACTOR * b, (what, a, b)
    plant = run_summary["processes"]["plant"]
    assert plant["ticks"] == ticks + 1, what
    assert 0 <= plant["deadline_misses"] <= plant["ticks"] * 4, what
    for rid in ("R0", "R1", "R2", "R3"):
        r = run_summary["processes"][rid]
        assert 0 < r["ticks"] <= ticks + 1, (what, rid, r["ticks"])
        assert plant["deadline_misses_by_robot"][rid] <= plant["ticks"], (what, rid)


def test_realtime_across_namespaces_holds_like_local(realtime_baseline, tmp_path):
    net = realtime_baseline
    topo = load_topology(TRIANGLE, ["sim.duration=4.0"])
    ref = run_sim(topo, tmp_path / "sim").summary
    local = run_up(topo, TRIANGLE, tmp_path / "local",
                   UpOptions(clock="realtime", overrides=("sim.duration=4.0",)))
    assert local.error is None, local.error
    drop, lat = _link(net)
    print(f"real time across namespaces: R0 RMSE {net.summary['robots']['R0']['rmse_position']:.4f}"
          f" vs local {local.summary['robots']['R0']['rmse_position']:.4f} (lockstep "
          f"{ref['robots']['R0']['rmse_position']:.4f}); E_max {net.summary['E_max']:.2f} / "
          f"{local.summary['E_max']:.2f} (lockstep {ref['E_max']:.2f}); deadline misses "
          f"{net.summary['realtime']['deadline_miss_rate']:.4f} vs "
          f"{local.summary['realtime']['deadline_miss_rate']:.4f}; R2->R3 drop {drop:.4f}, "
          f"latency {_fmt(lat)}")
    _check_realtime(net.summary, ref, topo.ticks, "across namespaces")
    _check_realtime(local.summary, ref, topo.ticks, "local")
    assert drop <= 0.01, drop
    assert lat["n"] > 0


def test_udp_loss_is_measured_as_drop_fraction(lab, tmp_path):
    r3_udp = f"udp/{lab.ip('router')}:{PORT}"
    run = _run_across(lab, tmp_path / "net", "realtime", 8.0, r3_connect=r3_udp,
                      before_plant=lambda: lab.drop_input("r3", LOSS_PERCENT))
    drop, _ = _link(run)
    plant = run.final("plant")
    by = plant["deadline_misses_by_robot"]
    r3_misses = by["R3"] / plant["ticks"]
    # what the host's load costs every robot (R0–R2 hear everything): a tick R3 misses is a lost
    # pose or answer, or a late one as anyone's
    load = sum(by[r] for r in ("R0", "R1", "R2")) / 3 / plant["ticks"]
    expect = 1 - (1 - load) * (1 - LOSS_PERCENT / 100)
    print(f"UDP, {LOSS_PERCENT} % input loss: measured drop fraction R2->R3 = {drop:.3f}, "
          f"(R3's input rule dropped {run.nft_dropped} packets); R3's deadline misses "
          f"{r3_misses:.3f} (expected {expect:.3f}: the others miss {load:.3f}), tick 0 "
          f"repeated {plant.get('first_pose_resent')} times; wall time "
          f"{run.summary['wall_time_s']:.1f} s")
    # the rule drops 30 % of R3's input: a floor. On a host so loaded that the robots miss
    # more than OVERLOADED of their deadlines, a starved R3 also loses datagrams in its own
    # socket buffer (UDP: measured 0.404 with the others missing 56 %, the rule's share 30 %),
    # so the ceiling is asserted only below that load (and printed always)
    assert drop >= LOSS_PERCENT / 100 - LOSS_TOL, drop
    if load < OVERLOADED:
        assert drop <= LOSS_PERCENT / 100 + LOSS_TOL, (drop, load)
    # R3's commands reach the plant (only R3's input is impaired): it misses the ticks whose pose
    # was lost. Before the processes published with undeclared puts on UDP, 3 runs of 10 lost
    # every command (Zenoh's writer-side filtering waits for a declaration, lost here).
    assert abs(r3_misses - expect) <= 2 * LOSS_TOL, (r3_misses, expect, load)
    # a lost first pose (or its answer) is asked again, not waited out for --start-timeout
    # (--start-timeout is 30 s; a loaded host's clock slips lengthen the run by a few seconds)
    assert run.summary["wall_time_s"] < 8.0 + 15.0, run.summary["wall_time_s"]
    # the same fault from swarmrt's own injector (lockstep: deterministic, seeded)
    topo = load_topology(TRIANGLE, ["sim.duration=8.0"])
    inj = run_up(topo, TRIANGLE, tmp_path / "inj",
                 UpOptions(overrides=("sim.duration=8.0",),
                           faults=(f"loss links=R2->R3 rate={LOSS_PERCENT / 100}",)))
    assert inj.error is None, inj.error
    c = inj.summary["processes"]["R3"]["links"]["R2->R3"]
    injected = c["dropped"] / c["arrived"]
    print(f"swarmrt's injector, rate {LOSS_PERCENT / 100}: drop fraction R2->R3 = {injected:.3f}")
    assert abs(injected - LOSS_PERCENT / 100) <= LOSS_TOL, injected
    if load < OVERLOADED:
        assert abs(injected - drop) <= 2 * LOSS_TOL, (injected, drop)


def test_tcp_loss_becomes_latency(lab, tmp_path, realtime_baseline):
    run = _run_across(lab, tmp_path / "net", "realtime", 6.0,
                      before_plant=lambda: lab.drop_input("r3", LOSS_PERCENT))
    drop, lat = _link(run)
    _, base = _link(realtime_baseline)
    print(f"TCP, {LOSS_PERCENT} % input loss: drop {drop:.4f}; latency R2->R3 {_fmt(lat)}; "
          f"without loss {_fmt(base)}")
    # TCP retransmits: what arrives is late (what Zenoh drops when a stall fills the router's
    # queue varies from run to run, 0 to 0.69 seen: reported above, not bounded)
    assert lat["n"] > 0
    assert lat["mean"] > base["mean"] + 5.0 and lat["p99"] > 100.0, (lat, base)


def test_relay_delay_is_measured_as_latency(lab, tmp_path, realtime_baseline):
    relay = f"tcp/{lab.ip('router')}:{RELAY_PORT}"
    run = _run_across(lab, tmp_path / "net", "realtime", 6.0, r3_connect=relay, relay_ms=RELAY_MS)
    drop, lat = _link(run)
    _, base = _link(realtime_baseline)
    print(f"relay {RELAY_MS:g} ms: drop {drop:.4f}; latency R2->R3 {_fmt(lat)}; "
          f"without relay {_fmt(base)}")
    # 0 on a quiet host; on a loaded one a starved relay lets the router's queue towards R3
    # fill and Zenoh drops (its congestion control, as in test_tcp_loss_becomes_latency):
    # 0.013 measured at load average ≈ 25 plus two busy loops
    assert drop <= RELAY_DROP_MAX, drop
    # the relay's delay is a floor; what the host's load adds shows in the baseline's tail
    assert RELAY_MS - RELAY_TOL_MS <= lat["p50"] <= RELAY_MS + base["p99"] + RELAY_TOL_MS, \
        (lat, base)
    assert RELAY_MS - RELAY_TOL_MS <= lat["mean"] <= RELAY_MS + base["p99"] + RELAY_TOL_MS, \
        (lat, base)

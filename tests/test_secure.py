"""A closed swarm (`swarmrt up --secure DIR`: mutual TLS + access control) keeps strangers out,
and the same attacks succeed on an open swarm — so the tests prove the protection.

The rogue is a Zenoh session in this test process, acting while a run is ticking:

* it subscribes to the run's keys (reading) and puts estimates on R0's key (injecting);
* with a valid certificate (R2's, or R3's), it tries another robot's keys.

Injected estimates carry tick 10⁶ (no genuine message has it: the robot counts and drops them,
the trajectories stay those of the run). What arrived at a robot is
``received + dropped_bad + dropped_stale``; R1, R2 and R3 each hear one neighbour over the same
number of ticks, so "R1's arrivals − R2's arrivals" is the number of injected estimates R1 got.

Every listening socket of a running `swarmrt up` (open or closed) is on 127.0.0.1, and both
runs record exactly what the in-process simulator does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from swarmrt import keys, messages
from swarmrt.certs import write_certs
from swarmrt.runtime.up import UpOptions, UpResult, run_up
from swarmrt.runtime.zconfig import TlsFiles, ZenohOptions, open_session
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import kill_all, run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
DURATION = "sim.duration=20"
N_INJECT = 20
FAKE_K = 10**6

pytestmark = pytest.mark.processes


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory) -> Path:
    """The in-process simulator's record of the same run (``swarmrt up`` equals it, test_up)."""
    out = tmp_path_factory.mktemp("sim")
    run_sim(load_topology(TRIANGLE, [DURATION]), out)
    return out / "timeseries.csv"


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    write_certs(out, ["R0", "R1", "R2", "R3"])
    return out


class Run:
    """`run_up` in a thread; the router endpoint read from the router's command line."""

    def __init__(self, tmp: Path, secure: Path | None):
        self.topo = load_topology(TRIANGLE, [DURATION])
        self.run_id = f"t-sec-{'on' if secure else 'off'}-{os.getpid()}"
        self.dir = tmp / "run"
        self.opts = UpOptions(run_id=self.run_id, overrides=(DURATION,), secure_dir=secure)
        self.result: UpResult | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        self.result = run_up(self.topo, TRIANGLE, self.dir, self.opts)

    def __enter__(self) -> Run:
        self.thread.start()
        deadline = time.monotonic() + 60
        csv = self.dir / "timeseries.csv"
        while time.monotonic() < deadline:  # ticking: a few rows recorded
            if csv.exists() and csv.read_text().count("\n") > 20:
                break
            time.sleep(0.05)
        else:
            raise AssertionError(f"the run did not start ticking; see {self.dir / 'logs'}")
        router = next(p for p in psutil.Process().children(recursive=True)
                      if "swarmrt.runtime.router" in p.cmdline())
        cmd = router.cmdline()
        self.endpoint = cmd[cmd.index("--listen") + 1]
        children = [p.pid for p in psutil.Process().children(recursive=True)]
        self.listening = _listening(children)
        return self

    def __exit__(self, *exc) -> None:
        self.thread.join(timeout=120)
        kill_all([p.pid for p in run_processes(self.run_id)])
        assert not self.thread.is_alive(), "swarmrt up did not end"
        assert not run_processes(self.run_id)

    def same_as_sim(self, sim_csv: Path) -> bool:
        return (self.dir / "timeseries.csv").read_bytes() == sim_csv.read_bytes()

    def arrivals(self, rid: str) -> int:
        assert self.result is not None and self.result.error is None, self.result
        c = self.result.summary["processes"][rid]
        return c["received"] + c["dropped_bad"] + c["dropped_stale"]


class Rogue:
    """A Zenoh client that reads and injects; ``None`` as session when it could not connect."""

    def __init__(self, opts: ZenohOptions):
        self.heard: dict[str, int] = {}
        self.subs = []
        self.error: str | None = None
        try:
            self.session = open_session(opts)
        except Exception as exc:  # zenoh.ZError: the link was refused
            self.session, self.error = None, str(exc)

    def listen(self, key: str) -> None:
        def on(sample) -> None:
            k = str(sample.key_expr)
            self.heard[k] = self.heard.get(k, 0) + 1

        self.subs.append(self.session.declare_subscriber(key, on))

    def inject(self, key: str, rid: str) -> None:
        for _ in range(N_INJECT):
            self.session.put(key, messages.estimate(rid, FAKE_K, (0.0, 0.0, 0.0, 0.0, 0.0)))
            time.sleep(0.01)

    def heard_on(self, key: str) -> int:
        return self.heard.get(key, 0)

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        if self.session is not None:
            self.session.close()


def _client(endpoint: str, tls: TlsFiles | None = None, timeout: float = 2.0) -> ZenohOptions:
    return ZenohOptions(connect=(endpoint,), connect_timeout_s=timeout, tls=tls)


def test_open_swarm_lets_the_rogue_in(tmp_path, sim_csv):
    """Without TLS and ACL a stranger reads every key and its estimates reach the robots."""
    with Run(tmp_path, secure=None) as run:
        assert run.endpoint.startswith("tcp/127.0.0.1:")
        rogue = Rogue(_client(run.endpoint))
        try:
            assert rogue.session is not None, rogue.error
            rogue.listen(f"{keys.root(run.run_id)}/**")
            time.sleep(0.3)
            rogue.inject(keys.estimate(run.run_id, "R0"), "R0")
            time.sleep(0.3)
        finally:
            rogue.close()
    est_r0 = keys.estimate(run.run_id, "R0")
    assert rogue.heard_on(est_r0) > 0 and rogue.heard_on(keys.pose(run.run_id, "R1")) > 0
    # R1 received every injected estimate (and counted it as not genuine)
    assert run.arrivals("R1") - run.arrivals("R2") == N_INJECT
    assert run.same_as_sim(sim_csv)  # tick 10⁶ is dropped: the run is undisturbed
    _assert_loopback(run.listening)


def test_closed_swarm_keeps_the_rogue_out(tmp_path, certs, sim_csv):
    with Run(tmp_path, secure=certs) as run:
        ep = run.endpoint
        assert ep.startswith("tls/127.0.0.1:")
        # 1. R2's valid certificate: its own key reaches R3, R0's key reaches nobody
        r2 = Rogue(_client(ep, TlsFiles.from_dir(certs, "R2")))
        # 2. R3's valid certificate: hears R2 (its in-neighbour), not R0 (not its neighbour)
        r3 = Rogue(_client(ep, TlsFiles.from_dir(certs, "R3")))
        try:
            assert r2.session is not None and r3.session is not None, (r2.error, r3.error)
            r3.listen(keys.estimate(run.run_id, "R2"))
            r3.listen(keys.estimate(run.run_id, "R0"))
            r3.listen(keys.pose(run.run_id, "R0"))
            time.sleep(0.3)
            r2.inject(keys.estimate(run.run_id, "R0"), "R0")
            r2.inject(keys.estimate(run.run_id, "R2"), "R2")  # the control: this one gets in
            time.sleep(0.3)
        finally:
            r2.close()
            r3.close()
        # 3. no certificate: plain TCP, TLS, TLS that trusts the run's CA, another CA's
        # certificate — no link (one attempt each, while the router runs)
        other = tmp_path / "other-ca"
        write_certs(other, ["R0"])
        trusting = ZenohOptions(connect=(ep,), connect_timeout_s=0, extra=(
            ("transport/link/tls/root_ca_certificate", json.dumps(str(certs / "ca.pem"))),))
        attempts = [_client(ep.replace("tls/", "tcp/"), timeout=0), _client(ep, None, timeout=0),
                    trusting, _client(ep, TlsFiles.from_dir(other, "R0"), timeout=0)]
        for opts in attempts:
            rogue = Rogue(opts)
            rogue.close()
            assert rogue.session is None and "Unable to connect" in (rogue.error or ""), opts
        # the router was there all along: a valid certificate still gets in now
        late = Rogue(_client(ep, TlsFiles.from_dir(certs, "monitor"), timeout=0))
        late.close()
        assert late.session is not None, f"the router is gone (the run ended early?): {late.error}"
    assert r3.heard_on(keys.estimate(run.run_id, "R2")) > 0  # the subscription works …
    assert r3.heard_on(keys.estimate(run.run_id, "R0")) == 0  # … but not on another's keys
    assert r3.heard_on(keys.pose(run.run_id, "R0")) == 0
    assert run.arrivals("R1") - run.arrivals("R2") == 0  # nothing injected reached R1
    assert run.arrivals("R3") - run.arrivals("R2") == N_INJECT  # R2's own key did reach R3
    assert run.result.summary["complete"] is True
    # TLS + ACL change nothing in what the swarm computes (lockstep, byte for byte)
    assert run.same_as_sim(sim_csv)
    acl = (run.dir / "access_control.json5").read_text()
    assert '"default_permission": "deny"' in acl and run.run_id in acl
    _assert_loopback(run.listening)


def _listening(pids: list[int]) -> list[tuple[int, str, int]]:
    out = []
    for pid in pids:
        try:
            conns = psutil.Process(pid).net_connections(kind="inet")
        except psutil.NoSuchProcess:
            continue
        for c in conns:
            if c.status == psutil.CONN_LISTEN or (c.type == 2 and c.laddr):  # TCP listen, UDP bound
                out.append((pid, c.laddr.ip, c.laddr.port))
    return out


def _assert_loopback(socks: list[tuple[int, str, int]]) -> None:
    assert socks, "no listening socket found: the check is blind"
    assert all(ip == "127.0.0.1" for _, ip, _ in socks), socks


def test_every_listening_socket_is_loopback(tmp_path):
    """`swarmrt up` as a user types it (the rogue tests check `--secure` runs the same way)."""
    run_id = f"t-listen-{os.getpid()}"
    cmd = [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(tmp_path),
           "--run-id", run_id, "--duration", "600", "--no-progress"]
    up = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                          start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "timeseries.csv").exists():
            time.sleep(0.1)
        assert (tmp_path / "timeseries.csv").exists(), "the run did not start"
        time.sleep(0.5)
        procs = [up.pid, *(c.pid for c in psutil.Process(up.pid).children(recursive=True))]
        assert len(procs) >= 8  # up, router, supervisor, plant, 4 robots
        _assert_loopback(_listening(procs))
    finally:
        up.terminate()
        try:
            up.wait(timeout=10)
        finally:
            kill_all([p.pid for p in run_processes(run_id)])
            if up.poll() is None:
                up.kill()
    assert wait_gone(procs, 5.0) == []


def test_certs_refuses_to_replace_a_ca_and_ignores_its_keys(tmp_path):
    from typer.testing import CliRunner

    from swarmrt.cli import app

    out = tmp_path / "certs"
    first = CliRunner().invoke(app, ["certs", str(out), "--robots", "R0,R1"])
    assert first.exit_code == 0, first.output
    assert (out / ".gitignore").read_text().splitlines()[-1] == "*"  # keys never committed
    ca = (out / "ca.pem").read_bytes()
    again = CliRunner().invoke(app, ["certs", str(out), "--robots", "R0,R1"])
    assert again.exit_code == 2 and "holds a CA already" in again.output
    assert (out / "ca.pem").read_bytes() == ca
    forced = CliRunner().invoke(app, ["certs", str(out), "--robots", "R0,R1", "--force"])
    assert forced.exit_code == 0 and (out / "ca.pem").read_bytes() != ca

"""Estimate latency and throughput: swarmrt's receive path beside bare zenoh-python, ZeroMQ and
Cyclone DDS, each between two OS processes on this machine.

What is measured (one publisher process, one subscriber process, loopback only):

* ``swarmrt`` — the publisher encodes an estimate (:func:`swarmrt.messages.estimate`) and puts it
  on ``keys.estimate(run, "R0")``; the subscriber is a real
  :class:`~swarmrt.runtime.robot.RobotProcess` of follower R1 (whose in-neighbour is R0): its own
  Zenoh callback enqueues the sample, the main thread decodes, checks and hands it to
  :meth:`RobotNode.receive` — the stamp is taken when ``receive`` returns, i.e. when the agent
  could use the estimate. ``swarmrt_callback`` is the stamp right after the callback enqueued it.
* ``zenoh`` — bare zenoh-python in the same two processes and sessions (client mode through the
  same ``swarmrt router``, as ``swarmrt up`` runs), a payload of the same size; the stamp is taken
  in the subscriber callback once the bytes are in hand. Bare and swarmrt messages alternate, so
  both see the same load.
* ``zmq`` — pyzmq PUB/SUB over TCP on 127.0.0.1 (no broker: one hop instead of two).
* ``cyclonedds`` — one DDS topic (a ``sequence<octet>`` of the same size, reliable, keep-all),
  unicast discovery on loopback, multicast off; stamp in the reader's ``on_data_available``.

Clock: ``time.perf_counter_ns`` is ``CLOCK_MONOTONIC`` on Linux, one clock for every process, so
a latency is the receiver's stamp minus the sender's stamp taken just before encoding/put.
Latency mode sends one message every ``gap_us`` (alternating kinds), discards the first
``WARMUP`` of each kind, and reports p50/p99 over the rest. Throughput mode sends ``burst``
messages back to back and reports messages delivered per second at the subscriber (first to last
arrival) and how many were lost (each transport's default flow control; DDS reliable keep-all).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmrt import keys, messages

WARMUP = 50
PAYLOAD_Z = (23.123456789, 25.987654321, 0.123456789, 2.751234567, 0.512345678)
IDLE_S = 1.5
MATCH_TIMEOUT_S = 10.0
WORKER_TIMEOUT_S = 120.0
ROBOT_SRC, ROBOT_DST = "R0", "R1"


def now_ns() -> int:
    return time.perf_counter_ns()


def estimate_size(k: int = 10_000) -> int:
    """Bytes of one estimate message on the wire (msgpack; k changes it by a byte or two)."""
    return len(messages.estimate(ROBOT_SRC, k, PAYLOAD_Z))


def bare_payload(seq: int, size: int) -> bytes:
    return struct.pack("<q", seq) + bytes(max(0, size - 8))


def bare_seq(data: bytes | bytearray | memoryview) -> int:
    return struct.unpack_from("<q", data)[0]


def percentiles_us(lat_ns: list[int]) -> dict[str, float | None]:
    if not lat_ns:
        return {"p50_us": None, "p99_us": None, "max_us": None}
    v = sorted(lat_ns)
    n = len(v)
    return {"p50_us": v[n // 2] / 1e3, "p99_us": v[min(n - 1, math.ceil(0.99 * n) - 1)] / 1e3,
            "max_us": v[-1] / 1e3}


# ------------------------------------------------------------------------------------------------
# worker processes: `python -m swarmrt.bench.transport ROLE --transport T …`, one JSON line out


@dataclass
class WorkerArgs:
    role: str
    transport: str
    mode: str
    endpoint: str
    count: int
    gap_us: int
    burst: int
    size: int
    run_id: str
    topology: Path | None
    domain: int


def _expected(a: WorkerArgs) -> int:
    return a.count + WARMUP if a.mode == "latency" else a.burst


def _kinds(a: WorkerArgs) -> list[str]:
    return ["bare", "swarmrt"] if a.transport == "zenoh" else ["bare"]


def _pace(a: WorkerArgs, t_next: float) -> float:
    """Sleep until ``t_next`` (perf_counter seconds); return the next due time."""
    delay = t_next - time.perf_counter()
    if delay > 0:
        time.sleep(delay)
    return t_next + a.gap_us / 1e6


class _Recv:
    """Receive stamps per kind; done when every kind has its expected count or on idle."""

    def __init__(self, a: WorkerArgs):
        self.expected = _expected(a)
        self.stamps: dict[str, list[tuple[int, int]]] = {k: [] for k in _kinds(a)}
        self.extra: dict[str, list[int]] = {}
        self.last = time.monotonic()

    def add(self, kind: str, seq: int, t: int) -> None:
        self.stamps[kind].append((seq, t))
        self.last = time.monotonic()

    def done(self, started: float) -> bool:
        if all(len(v) >= self.expected for v in self.stamps.values()):
            return True
        got = any(self.stamps.values())
        now = time.monotonic()
        return (got and now - self.last > IDLE_S) or now - started > WORKER_TIMEOUT_S

    def wait(self, step_s: float = 0.05) -> None:
        started = time.monotonic()
        while not self.done(started):
            time.sleep(step_s)

    def result(self) -> dict[str, Any]:
        return {"recv": self.stamps, **self.extra}


def _zenoh_opts(a: WorkerArgs):
    from swarmrt.runtime.zconfig import ZenohOptions

    return ZenohOptions(mode="client", connect=(a.endpoint,))


def _zenoh_sub(a: WorkerArgs) -> dict[str, Any]:
    from swarmrt.runtime.robot import RobotProcess
    from swarmrt.runtime.zbus import ZenohBus
    from swarmrt.runtime.zconfig import open_session
    from swarmrt.tick.robot import RobotTicker
    from swarmrt.topology import load_topology

    assert a.topology is not None
    rec = _Recv(a)
    cb_stamps: list[int] = []
    rec.extra["swarmrt_callback"] = cb_stamps  # type: ignore[assignment]
    robot = RobotProcess(load_topology(a.topology), ROBOT_DST, a.run_id, _zenoh_opts(a))
    node_receive = robot.node.receive

    def receive(src: str, k_msg: int, z) -> bool:  # RobotNode.receive, stamped on return
        ok = node_receive(src, k_msg, z)
        rec.add("swarmrt", k_msg, now_ns())
        return ok

    robot.node.receive = receive  # type: ignore[method-assign]

    def on_estimate(topic, m) -> None:  # what the robot process's bus hands its ticker
        ticker.on_estimate(topic, m)
        cb_stamps.append(now_ns())

    def on_bare(sample) -> None:
        data = sample.payload.to_bytes()
        rec.add("bare", bare_seq(data), now_ns())

    session = open_session(_zenoh_opts(a))
    try:
        # the estimate subscription as a robot process declares it (its Zenoh bus: a direct
        # callback that decodes, checks and hands the message to the robot's ticker); the bare pair
        # as zenoh-python's examples do (a plain callable: run on a Python thread of its own)
        bus = ZenohBus(session, a.run_id, _zenoh_opts(a), threading.RLock(), robot.counters,
                       lambda: False)
        ticker = RobotTicker(robot.node, bus, "lockstep")
        bus.subscribe(("estimate", ROBOT_SRC), on_estimate)
        subs = [*bus.subscribers, session.declare_subscriber(_bare_key(a.run_id), on_bare)]
        print("ready", flush=True)
        # the robot handles each estimate on the Zenoh thread (run to completion), as it does
        # in a swarm: this thread only waits for the end
        rec.wait()
        for s in subs:
            s.undeclare()
    finally:
        session.close()
    out = rec.result()
    out["dropped_bad"] = robot.counters["dropped_bad"]
    return out


def _bare_key(run_id: str) -> str:
    return f"{keys.root(run_id)}/bench/bare"


def _zenoh_pub(a: WorkerArgs) -> dict[str, Any]:
    from swarmrt.runtime.zconfig import open_session

    session = open_session(_zenoh_opts(a))
    sent: dict[str, list[tuple[int, int]]] = {"bare": [], "swarmrt": []}
    try:
        pub_bare = session.declare_publisher(_bare_key(a.run_id))
        pub_est = session.declare_publisher(keys.estimate(a.run_id, ROBOT_SRC))
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while time.monotonic() < deadline and not (
            pub_bare.matching_status.matching and pub_est.matching_status.matching
        ):
            time.sleep(0.01)
        time.sleep(0.1)
        n = _expected(a)
        if a.mode == "latency":
            t_next = time.perf_counter()
            for i in range(n):
                t_next = _pace(a, t_next)
                t = now_ns()
                pub_bare.put(bare_payload(i, a.size))
                sent["bare"].append((i, t))
                t_next = _pace(a, t_next)
                t = now_ns()
                pub_est.put(messages.estimate(ROBOT_SRC, i, PAYLOAD_Z))
                sent["swarmrt"].append((i, t))
        else:
            for kind in ("bare", "swarmrt"):
                t0 = now_ns()
                if kind == "bare":
                    for i in range(n):
                        pub_bare.put(bare_payload(i, a.size))
                else:
                    for i in range(n):
                        pub_est.put(messages.estimate(ROBOT_SRC, i, PAYLOAD_Z))
                sent[kind] = [(0, t0), (n - 1, now_ns())]
                time.sleep(0.5)
        time.sleep(0.2)
        pub_bare.undeclare()
        pub_est.undeclare()
    finally:
        session.close()
    return {"sent": sent}


def _zmq_sub(a: WorkerArgs) -> dict[str, Any]:
    import zmq

    ctx = zmq.Context()
    sock = ctx.socket(zmq.SUB)
    sock.setsockopt(zmq.SUBSCRIBE, b"")
    sock.setsockopt(zmq.LINGER, 0)
    sock.connect(a.endpoint)
    rec = _Recv(a)
    print("ready", flush=True)
    started = time.monotonic()
    try:
        while not rec.done(started):
            if sock.poll(50):
                data = sock.recv()
                rec.add("bare", bare_seq(data), now_ns())
    finally:
        sock.close()
        ctx.term()
    return rec.result()


def _zmq_pub(a: WorkerArgs) -> dict[str, Any]:
    import zmq

    ctx = zmq.Context()
    sock = ctx.socket(zmq.PUB)
    sock.setsockopt(zmq.LINGER, 1000)
    sock.bind(a.endpoint)
    time.sleep(0.5)  # PUB/SUB "slow joiner": let the subscription reach the publisher
    sent: list[tuple[int, int]] = []
    n = _expected(a)
    try:
        if a.mode == "latency":
            t_next = time.perf_counter()
            for i in range(n):
                t_next = _pace(a, _pace(a, t_next))  # same rate per kind as the zenoh pair
                t = now_ns()
                sock.send(bare_payload(i, a.size))
                sent.append((i, t))
        else:
            t0 = now_ns()
            for i in range(n):
                sock.send(bare_payload(i, a.size))
            sent = [(0, t0), (n - 1, now_ns())]
        time.sleep(0.2)
    finally:
        sock.close()
        ctx.term()
    return {"sent": {"bare": sent}}


def cyclonedds_uri() -> str:
    """Cyclone DDS configuration: loopback only, multicast off, unicast discovery on 127.0.0.1."""
    return ("<CycloneDDS><Domain Id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/>"
            "</Interfaces><AllowMulticast>false</AllowMulticast></General><Discovery>"
            "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>32"
            "</MaxAutoParticipantIndex><Peers><Peer address=\"127.0.0.1\"/></Peers></Discovery>"
            "</Domain></CycloneDDS>")


def _dds_types():
    from swarmrt.bench.ddstypes import QOS, Blob

    return Blob, QOS


def _dds_sub(a: WorkerArgs) -> dict[str, Any]:
    from cyclonedds.core import Listener
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    blob, qos = _dds_types()
    rec = _Recv(a)

    class OnData(Listener):
        def on_data_available(self, reader) -> None:
            for s in reader.take(N=256):
                rec.add("bare", bare_seq(bytes(s.data[:8])), now_ns())

    dp = DomainParticipant(a.domain)
    topic = Topic(dp, f"swarmrt_bench_{a.run_id.replace('-', '_')}", blob)
    reader = DataReader(dp, topic, qos=qos, listener=OnData())
    print("ready", flush=True)
    rec.wait()
    del reader
    return rec.result()


def _dds_pub(a: WorkerArgs) -> dict[str, Any]:
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    blob, qos = _dds_types()
    dp = DomainParticipant(a.domain)
    topic = Topic(dp, f"swarmrt_bench_{a.run_id.replace('-', '_')}", blob)
    writer = DataWriter(dp, topic, qos=qos)
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while time.monotonic() < deadline and not writer.get_matched_subscriptions():
        time.sleep(0.01)
    time.sleep(0.2)
    sent: list[tuple[int, int]] = []
    n = _expected(a)
    if a.mode == "latency":
        t_next = time.perf_counter()
        for i in range(n):
            t_next = _pace(a, _pace(a, t_next))
            t = now_ns()
            writer.write(blob(data=list(bare_payload(i, a.size))))
            sent.append((i, t))
    else:
        payloads = [blob(data=list(bare_payload(i, a.size))) for i in range(n)]
        t0 = now_ns()
        for p in payloads:
            writer.write(p)
        sent = [(0, t0), (n - 1, now_ns())]
    time.sleep(0.5)  # reliable: let the last samples be acknowledged
    return {"sent": {"bare": sent}}


_WORKERS = {
    ("zenoh", "sub"): _zenoh_sub, ("zenoh", "pub"): _zenoh_pub,
    ("zmq", "sub"): _zmq_sub, ("zmq", "pub"): _zmq_pub,
    ("cyclonedds", "sub"): _dds_sub, ("cyclonedds", "pub"): _dds_pub,
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m swarmrt.bench.transport",
                                description="One side of a transport benchmark (swarmrt bench).")
    p.add_argument("role", choices=["sub", "pub"])
    p.add_argument("--transport", choices=["zenoh", "zmq", "cyclonedds"], required=True)
    p.add_argument("--mode", choices=["latency", "throughput"], default="latency")
    p.add_argument("--endpoint", default="")
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--gap-us", type=int, default=1000)
    p.add_argument("--burst", type=int, default=10000)
    p.add_argument("--size", type=int, default=estimate_size())
    p.add_argument("--run-id", default="bench")
    p.add_argument("--topology", type=Path, default=None)
    p.add_argument("--domain", type=int, default=0)
    ns = p.parse_args(argv)
    a = WorkerArgs(ns.role, ns.transport, ns.mode, ns.endpoint, ns.count, ns.gap_us, ns.burst,
                   ns.size, keys.check_run_id(ns.run_id), ns.topology, ns.domain)
    out = _WORKERS[(a.transport, a.role)](a)
    print("RESULT " + json.dumps(out), flush=True)
    return 0


# ------------------------------------------------------------------------------------------------
# the harness (in the bench process)


class TransportError(RuntimeError):
    """A transport benchmark could not run; the message says why."""


@contextlib.contextmanager
def _workers() -> Iterator[list[subprocess.Popen]]:
    """Processes started inside are ended (SIGTERM, then SIGKILL) when the block exits."""
    procs: list[subprocess.Popen] = []
    try:
        yield procs
    finally:
        for pr in procs:
            if pr.poll() is None:
                pr.send_signal(signal.SIGTERM)
        for pr in procs:
            try:
                pr.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                pr.kill()
                pr.wait(timeout=3.0)


def _spawn(procs: list[subprocess.Popen], args: list[str], env: dict[str, str] | None = None,
           module: str = "swarmrt.bench.transport") -> subprocess.Popen:
    from swarmrt.runtime.proc import PARENT_ENV

    e = dict(os.environ if env is None else env)
    e[PARENT_ENV] = str(os.getpid())
    e.setdefault("RUST_LOG", "error")
    pr = subprocess.Popen([sys.executable, "-m", module, *args], stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=e)
    procs.append(pr)
    return pr


def _wait_line(pr: subprocess.Popen, line: str, what: str, timeout: float = 30.0) -> None:
    import selectors

    assert pr.stdout is not None
    sel = selectors.DefaultSelector()
    sel.register(pr.stdout, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sel.select(timeout=0.2):
            got = pr.stdout.readline()
            if got.strip() == line:
                return
            if not got and pr.poll() is not None:
                break
    err = pr.stderr.read() if pr.stderr and pr.poll() is not None else ""
    raise TransportError(f"{what} not ready: {err.strip().splitlines()[-1:] or 'timeout'}")


def _result(pr: subprocess.Popen, what: str) -> dict[str, Any]:
    try:
        out, err = pr.communicate(timeout=WORKER_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        pr.kill()
        out, err = pr.communicate()
    for line in out.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT "):])
    last = (err or "").strip().splitlines()[-1:] or [f"exit {pr.returncode}"]
    raise TransportError(f"{what} failed: {last[0]}")


def _pair(transport: str, mode: str, common: list[str], env: dict[str, str] | None = None
          ) -> tuple[dict[str, Any], dict[str, Any]]:
    with _workers() as procs:
        sub = _spawn(procs, ["sub", "--transport", transport, "--mode", mode, *common], env)
        _wait_line(sub, "ready", f"{transport} subscriber")
        pub = _spawn(procs, ["pub", "--transport", transport, "--mode", mode, *common], env)
        sent = _result(pub, f"{transport} publisher")
        recv = _result(sub, f"{transport} subscriber")
    return sent, recv


def _latency(sent: list, recv: list, count: int) -> dict[str, Any]:
    t_sent = {seq: t for seq, t in sent if seq >= WARMUP}
    lat = [t - t_sent[seq] for seq, t in recv if seq in t_sent]
    out: dict[str, Any] = percentiles_us(lat)
    out["messages"] = len(lat)
    out["lost"] = count - len(lat)
    return out


def _throughput(sent: list, recv: list, burst: int) -> dict[str, Any]:
    out: dict[str, Any] = {"sent": burst, "received": len(recv), "lost": burst - len(recv),
                           "msgs_per_s": None, "send_msgs_per_s": None}
    if len(sent) == 2 and sent[1][1] > sent[0][1]:
        out["send_msgs_per_s"] = (burst - 1) / ((sent[1][1] - sent[0][1]) / 1e9)
    if len(recv) >= 2:
        span = (recv[-1][1] - recv[0][1]) / 1e9
        if span > 0:
            out["msgs_per_s"] = (len(recv) - 1) / span
    return out


@dataclass
class TransportConfig:
    count: int = 2000
    gap_us: int = 1000
    burst: int = 20000
    alternatives: bool = True


def _router(procs: list[subprocess.Popen]) -> str:
    from swarmrt.runtime.zconfig import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = _spawn(procs, ["--listen", endpoint], module="swarmrt.runtime.router")
    _wait_line(router, "router ready", "zenoh router")
    return endpoint


def measure_zenoh(cfg: TransportConfig, topology: Path, run_id: str) -> dict[str, Any]:
    """swarmrt vs bare zenoh through one router: latency and throughput."""
    size = estimate_size(cfg.count + WARMUP)
    with _workers() as procs:
        endpoint = _router(procs)
        common = ["--endpoint", endpoint, "--count", str(cfg.count), "--gap-us", str(cfg.gap_us),
                  "--burst", str(cfg.burst), "--size", str(size), "--run-id", run_id,
                  "--topology", str(topology)]
        sent, recv = _pair("zenoh", "latency", common)
        lat = {k: _latency(sent["sent"][k], recv["recv"][k], cfg.count)
               for k in ("bare", "swarmrt")}
        cb = recv.get("swarmrt_callback", [])
        if len(cb) == cfg.count + WARMUP:  # no loss: the i-th callback carried message i
            cb_pairs = list(enumerate(cb))
            lat["swarmrt_callback"] = _latency(sent["sent"]["swarmrt"], cb_pairs, cfg.count)
        sent_t, recv_t = _pair("zenoh", "throughput", common)
        thr = {k: _throughput(sent_t["sent"][k], recv_t["recv"][k], cfg.burst)
               for k in ("bare", "swarmrt")}
    return {"payload_bytes": size, "latency": lat, "throughput": thr,
            "dropped_bad": recv.get("dropped_bad", 0)}


def measure_zmq(cfg: TransportConfig, size: int) -> dict[str, Any]:
    from swarmrt.runtime.zconfig import free_port

    try:
        import zmq
    except ImportError as exc:
        return {"skipped": f"pyzmq is not installed ({exc}); pip install 'swarmrt[bench]'"}
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    common = ["--endpoint", endpoint, "--count", str(cfg.count), "--gap-us", str(cfg.gap_us),
              "--burst", str(cfg.burst), "--size", str(size)]
    sent, recv = _pair("zmq", "latency", common)
    endpoint = f"tcp://127.0.0.1:{free_port()}"
    common[1] = endpoint
    sent_t, recv_t = _pair("zmq", "throughput", common)
    return {"version": zmq.__version__, "payload_bytes": size,
            "latency": _latency(sent["sent"]["bare"], recv["recv"]["bare"], cfg.count),
            "throughput": _throughput(sent_t["sent"]["bare"], recv_t["recv"]["bare"], cfg.burst)}


def measure_cyclonedds(cfg: TransportConfig, size: int, run_id: str) -> dict[str, Any]:
    from importlib.metadata import PackageNotFoundError, version

    try:
        import cyclonedds.domain  # noqa: F401
        ver = version("cyclonedds")
    except (ImportError, PackageNotFoundError, OSError) as exc:
        return {"skipped": f"cyclonedds is not importable ({type(exc).__name__}: {exc}); "
                           "pip install 'swarmrt[bench]' (needs a wheel for this platform)"}
    env = dict(os.environ, CYCLONEDDS_URI=cyclonedds_uri())
    domain = random.Random(run_id).randrange(1, 200)
    common = ["--count", str(cfg.count), "--gap-us", str(cfg.gap_us), "--burst", str(cfg.burst),
              "--size", str(size), "--run-id", run_id, "--domain", str(domain)]
    sent, recv = _pair("cyclonedds", "latency", common, env)
    sent_t, recv_t = _pair("cyclonedds", "throughput", common, env)
    return {"version": ver, "payload_bytes": size,
            "latency": _latency(sent["sent"]["bare"], recv["recv"]["bare"], cfg.count),
            "throughput": _throughput(sent_t["sent"]["bare"], recv_t["recv"]["bare"], cfg.burst)}


if __name__ == "__main__":
    sys.exit(main())

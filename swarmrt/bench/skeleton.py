"""The bare skeleton of swarmrt's lockstep message pattern, as the floor of the design.

No control logic, no recorder, no supervisor, no checks: a plant process publishes one pose per
robot per tick through a Zenoh router; each robot process (one per robot) answers with an
estimate (for its out-neighbours) and a command (for the plant) once it holds its pose of tick k
and its in-neighbours' estimates of tick k−1; the plant advances when every command of tick k is
in. The graph is the benchmark swarm's (:func:`swarmrt.bench.scenarios.swarm_edges`), payloads
are msgpack maps of swarmrt's shapes (decoded on arrival, as any real receiver must), sessions
are opened with swarmrt's Zenoh configuration (:func:`swarmrt.runtime.zconfig.open_session`:
loopback, multicast scouting off, timestamps on, the lockstep lease) and the router is
``swarmrt router`` itself, so what differs from ``swarmrt up`` is swarmrt's own code only.
``ZENOH_RUNTIME`` and the rest of the environment are inherited; with ``same_runtime`` the
skeleton's processes get the Zenoh runtime threads that ``swarmrt up`` gives a lockstep run's
children (``swarmrt bench`` runs both: the floor as Zenoh ships, and on swarmrt's runtime).

:func:`run_skeleton` runs one skeleton swarm of N robots for a number of ticks and measures every
process's CPU time (user + system, all threads) from the plant's first tick to its last, like
``swarmrt bench`` measures ``swarmrt up`` (:mod:`swarmrt.bench.runs`). Every process is in one
process group, ended (SIGTERM, then SIGKILL) before it returns; each child also watches its
parent (``$SWARMRT_PARENT_PID``). ``python -m swarmrt.bench.skeleton --robots 4,16`` (or
``benchmarks/skeleton.py``) runs it by hand.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import select
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import msgpack
import psutil

KEY = "skeleton/{run}/{what}/{rid}"
READY_WAIT_S = 0.5  # after every process said ready: let the declarations reach everyone
START_TIMEOUT_S = 60.0


def in_neighbours(n: int) -> dict[str, list[str]]:
    from swarmrt.bench.scenarios import swarm_edges

    nbrs: dict[str, list[str]] = {f"R{i}": [] for i in range(n)}
    for a, b in swarm_edges(n):
        nbrs[f"R{b}"].append(f"R{a}")
    return nbrs


def _session(endpoint: str):
    from swarmrt.runtime.zconfig import LOCKSTEP_LEASE_MS, ZenohOptions, open_session

    return open_session(ZenohOptions(connect=(endpoint,), lease_ms=LOCKSTEP_LEASE_MS))


def _direct(fn):
    import zenoh

    return zenoh.handlers.Callback(fn, indirect=False)


def _parent_watch() -> threading.Event:
    from swarmrt.runtime.proc import install_stop_handlers, watch_parent

    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    return stop


def robot_main(endpoint: str, run: str, rid: str, n: int) -> int:
    """One robot: answer pose k once the in-neighbours' estimates of k−1 are in."""
    stop = _parent_watch()
    nbrs = in_neighbours(n)[rid]
    session = _session(endpoint)
    lock = threading.Lock()
    pack, unpack = msgpack.packb, msgpack.unpackb
    est_pub = session.declare_publisher(KEY.format(run=run, what="est", rid=rid))
    cmd_pub = session.declare_publisher(KEY.format(run=run, what="cmd", rid=rid))
    heard: dict[int, dict[str, Any]] = {}  # tick → {neighbour: z}
    pending: list[Any] = []  # [k, pose] of the pose waiting for its estimates

    def step() -> None:
        k, pose = pending
        got = heard.get(k - 1, {})
        if len(got) < len(nbrs):
            return
        heard.pop(k - 1, None)
        pending.clear()
        z = [pose[0], pose[1], pose[2], 1.0, 0.0]
        est_pub.put(pack({"v": 1, "kind": "estimate", "id": rid, "k": k, "z": z}))
        cmd_pub.put(pack({"v": 1, "kind": "cmd", "id": rid, "k": k, "u": [1.0, 0.1],
                          "diag": {}}))

    def on_pose(sample) -> None:
        m = unpack(sample.payload.to_bytes())
        with lock:
            if m["k"] == 0:  # tick −1: the initial estimate, when the run starts
                p = m["pose"]
                est_pub.put(pack({"v": 1, "kind": "estimate", "id": rid, "k": -1,
                                  "z": [p[0], p[1], p[2], 1.0, 0.0]}))
            pending[:] = [m["k"], m["pose"]]
            step()

    def on_est(sample) -> None:
        m = unpack(sample.payload.to_bytes())
        with lock:
            heard.setdefault(m["k"], {})[m["id"]] = m["z"]
            if pending:
                step()

    subs = [session.declare_subscriber(KEY.format(run=run, what="pose", rid=rid),
                                       _direct(on_pose))]
    subs += [session.declare_subscriber(KEY.format(run=run, what="est", rid=j), _direct(on_est))
             for j in nbrs]
    print("ready", flush=True)
    stop.wait()
    for s in subs:
        s.undeclare()
    session.close()
    return 0


def plant_main(endpoint: str, run: str, n: int, ticks: int) -> int:
    """The plant: publish every pose of tick k, advance when every command of k is in."""
    stop = _parent_watch()
    ids = [f"R{i}" for i in range(n)]
    session = _session(endpoint)
    lock = threading.Lock()
    pack, unpack = msgpack.packb, msgpack.unpackb
    pubs = {rid: session.declare_publisher(KEY.format(run=run, what="pose", rid=rid))
            for rid in ids}
    poses = {rid: [float(i), 0.0, 0.0] for i, rid in enumerate(ids)}
    cmds: dict[str, Any] = {}
    state = {"k": 0}
    dt = 0.01
    done = threading.Event()

    def publish(k: int) -> None:
        t = k * dt
        for rid in ids:
            pubs[rid].put(pack({"v": 1, "kind": "pose", "id": rid, "k": k, "t": t,
                                "pose": poses[rid]}))

    def on_cmd(sample) -> None:
        m = unpack(sample.payload.to_bytes())
        with lock:
            k = state["k"]
            if m["k"] != k or done.is_set():
                return
            cmds[m["id"]] = m["u"]
            if len(cmds) < n:
                return
            for rid, (v, w) in cmds.items():  # the kinematics, as little as it takes
                p = poses[rid]
                p[0] += v * dt
                p[2] += w * dt
            cmds.clear()
            if k + 1 >= ticks:
                done.set()
                print("done", flush=True)
                return
            state["k"] = k + 1
            publish(k + 1)

    sub = session.declare_subscriber(KEY.format(run=run, what="cmd", rid="*"), _direct(on_cmd))
    print("ready", flush=True)
    if not sys.stdin.readline():  # the harness says go once every robot is ready
        return 1
    print("start", flush=True)
    with lock:
        publish(0)
    while not stop.wait(0.1):
        pass
    sub.undeclare()
    session.close()
    return 0


@dataclass
class SkeletonRun:
    """One skeleton swarm: CPU seconds per role from tick 0 to the last tick, and its wall."""

    robots: int
    ticks: int
    wall_s: float
    cpu_s: dict[str, float] = field(default_factory=dict)
    rss_mb: list[float] = field(default_factory=list)  # robots' peak RSS

    def cpu_ms_per_tick(self) -> dict[str, float]:
        out = {role: 1e3 * s / max(1, self.ticks) for role, s in sorted(self.cpu_s.items())}
        if out:
            out["total"] = sum(out.values())
        return out

    @property
    def ticks_per_s(self) -> float:
        return self.ticks / self.wall_s if self.wall_s > 0 else 0.0


class SkeletonError(RuntimeError):
    pass


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    if not ready:
        raise SkeletonError(f"skeleton process {proc.args[3:5]} said nothing in {timeout:g} s")
    line = proc.stdout.readline()
    if not line:
        raise SkeletonError(f"skeleton process {proc.args[3:5]} exited "
                            f"(code {proc.poll()})")
    return line.strip()


def _cpu(p: psutil.Process) -> float:
    t = p.cpu_times()
    return t.user + t.system


def run_skeleton(n: int, ticks: int, timeout_s: float | None = None,
                 same_runtime: bool = False) -> SkeletonRun:
    """Run the skeleton with ``n`` robots for ``ticks`` ticks (see the module docstring).
    ``same_runtime``: with the Zenoh runtime threads ``swarmrt up --clock lockstep`` gives its
    children (:func:`swarmrt.runtime.zconfig.child_env`); else this process's environment."""
    import uuid

    from swarmrt.runtime.proc import PARENT_ENV
    from swarmrt.runtime.zconfig import free_port

    run = f"skel{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    from swarmrt.runtime.zconfig import child_env

    env = child_env(dict(os.environ), "lockstep") if same_runtime else dict(os.environ)
    env[PARENT_ENV] = str(os.getpid())
    me = [sys.executable, "-m", "swarmrt.bench.skeleton"]
    procs: dict[str, tuple[subprocess.Popen, str]] = {}
    pgid: int | None = None

    def spawn(name: str, role: str, cmd: list[str], stdin: bool = False) -> subprocess.Popen:
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stdin=subprocess.PIPE if stdin else
                             subprocess.DEVNULL, text=True, env=env,
                             process_group=0 if pgid is None else pgid)
        procs[name] = (p, role)
        return p

    try:
        router = spawn("router", "router", [sys.executable, "-m", "swarmrt.runtime.router",
                                            "--listen", endpoint])
        pgid = router.pid
        if _readline(router, START_TIMEOUT_S) != "router ready":
            raise SkeletonError("the router did not say ready")
        plant = spawn("plant", "plant", [*me, "plant", endpoint, run, str(n), str(ticks)],
                      stdin=True)
        for i in range(n):
            spawn(f"R{i}", "robot", [*me, "robot", endpoint, run, f"R{i}", str(n)])
        for name, (p, _) in procs.items():
            if name != "router" and _readline(p, START_TIMEOUT_S) != "ready":
                raise SkeletonError(f"skeleton {name} did not say ready")
        time.sleep(READY_WAIT_S)
        ps = {name: psutil.Process(p.pid) for name, (p, _) in procs.items()}
        assert plant.stdin is not None
        plant.stdin.write("go\n")
        plant.stdin.flush()
        if _readline(plant, START_TIMEOUT_S) != "start":
            raise SkeletonError("the skeleton plant did not start")
        c0 = {name: _cpu(p) for name, p in ps.items()}
        t0 = time.perf_counter()
        limit = timeout_s if timeout_s is not None else max(60.0, ticks * n * 0.01)
        if _readline(plant, limit) != "done":
            raise SkeletonError("the skeleton plant did not finish")
        wall = time.perf_counter() - t0
        c1 = {name: _cpu(p) for name, p in ps.items()}
        cpu: dict[str, float] = {}
        for name, (_, role) in procs.items():
            cpu[role] = cpu.get(role, 0.0) + c1[name] - c0[name]
        from swarmrt.bench.runs import read_vm_hwm_mb

        rss = sorted(mb for name, (p, role) in procs.items() if role == "robot"
                     and (mb := read_vm_hwm_mb(p.pid)) is not None)
        return SkeletonRun(n, ticks, wall, cpu, rss)
    finally:
        end_all([p for p, _ in procs.values()], pgid)


def end_all(procs: list[subprocess.Popen], pgid: int | None, grace_s: float = 3.0) -> None:
    """SIGTERM the group (and each process), wait up to ``grace_s``, SIGKILL what is left."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        if pgid is not None:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(pgid, sig)
        for p in procs:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(sig)
        deadline = time.monotonic() + grace_s
        while any(p.poll() is None for p in procs) and time.monotonic() < deadline:
            time.sleep(0.02)
        if all(p.poll() is not None for p in procs):
            break
    for p in procs:
        for stream in (p.stdin, p.stdout):
            if stream is not None:
                with contextlib.suppress(OSError):
                    stream.close()


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["robot"]:
        endpoint, run, rid, n = argv[1:5]
        code = robot_main(endpoint, run, rid, int(n))
    elif argv[:1] == ["plant"]:
        endpoint, run, n, ticks = argv[1:5]
        code = plant_main(endpoint, run, int(n), int(ticks))
    else:
        p = argparse.ArgumentParser(prog="python -m swarmrt.bench.skeleton",
                                    description="Run the bare skeleton of swarmrt's lockstep "
                                    "pattern and print its CPU per tick.")
        p.add_argument("--robots", default="4,16", help="robot counts, comma-separated")
        p.add_argument("--ticks", type=int, default=500, help="ticks per run")
        p.add_argument("--repeats", type=int, default=1)
        p.add_argument("--same-runtime", action="store_true",
                       help="with the Zenoh runtime threads swarmrt up gives lockstep children")
        ns = p.parse_args(argv)
        for n in [int(x) for x in ns.robots.split(",")]:
            for _ in range(ns.repeats):
                r = run_skeleton(n, ns.ticks, same_runtime=ns.same_runtime)
                c = r.cpu_ms_per_tick()
                print(f"N = {n}: {c['total']:.2f} CPU ms/tick (robots {c.get('robot', 0):.2f}, "
                      f"plant {c.get('plant', 0):.2f}, router {c.get('router', 0):.2f}), "
                      f"{r.ticks_per_s:.0f} ticks/s, load {os.getloadavg()[0]:.2f}", flush=True)
        return 0
    from swarmrt.runtime.proc import exit_now

    exit_now(code)
    return code


if __name__ == "__main__":
    sys.exit(main())

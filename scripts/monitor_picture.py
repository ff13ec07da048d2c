"""Regenerate the viewer pictures in ``docs/``: the Rerun viewer watching a running swarm.

Everything runs on this machine, on loopback, with a headless Rerun viewer (Mesa's lavapipe is
enough); the picture is taken while the swarm runs. Rerun's analytics are off (a private
config, see :func:`swarmrt.monitor.isolated_rerun_env`).

* default: a Zenoh router, ``swarmrt monitor --mode connect=<viewer>`` and ``swarmrt up --clock
  realtime`` — separate processes (``docs/monitor.png``);
* ``--in-process --fault …``: ``swarmrt sim`` paced to real time with network faults, so that
  the edges show their link states (``docs/monitor-faults.png``).

    python scripts/monitor_picture.py [--out docs/monitor.png] [--at 8] [--duration 20]
    python scripts/monitor_picture.py --in-process --out docs/monitor-faults.png --at 8 \
        --fault 'loss links=R1->R2 rate=0.3 start=6 end=10' \
        --fault 'delay links=R0->R1 ms=100 start=7 end=10' --fault 'link_down links=R2->R3 at=7.5'
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rerun as rr

from swarmrt import monitor as M
from swarmrt.runtime.zconfig import free_port
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]


def _wait_for(proc: subprocess.Popen, path: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and text in path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            raise RuntimeError(f"{proc.args[3]} exited ({proc.returncode}); see {path}")
        time.sleep(0.05)
    raise TimeoutError(f"no {text!r} in {path} after {timeout_s:g} s")


def viewer_time(url: str) -> float:
    """The viewer's time cursor on ``sim_time`` [s] (it follows the newest data while live)."""
    from rerun.experimental import ViewerClient

    state = ViewerClient.connect(url).get_state()
    for r in state.recordings:
        if r.store_id == state.active_recording and r.current_timeline == M.TIMELINE:
            return (r.current_time or 0) / 1e9
    return 0.0


def make_picture(out: Path, topology_path: Path, at_s: float, duration_s: float,
                 size: str = "1600x1000") -> float:
    """Take the picture; returns the simulation time [s] the viewer showed when it was taken."""
    work = Path(tempfile.mkdtemp(prefix="swarmrt-picture-"))
    env = M.isolated_rerun_env(work / "rerun")
    env.update(XDG_RUNTIME_DIR=str(work / "xdg-run"), RUST_LOG="error")
    Path(env["XDG_RUNTIME_DIR"]).mkdir(mode=0o700)
    run = f"picture-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    topo = load_topology(topology_path, [f"sim.duration={duration_s}"])
    exe = [sys.executable, "-m", "swarmrt.cli"]
    viewer = M.start_viewer("headless", env=env, log_path=work / "viewer.log",
                            extra_args=["--window-size", size])
    procs: list[subprocess.Popen] = []

    def spawn(name: str, args: list[str]) -> tuple[subprocess.Popen, Path]:
        log = work / f"{name}.log"
        with log.open("wb") as fh:
            p = subprocess.Popen([*exe, *args], env=env, stdout=fh, stderr=subprocess.STDOUT,
                                 start_new_session=True)
        procs.append(p)
        return p, log

    try:
        router, rlog = spawn("router", ["router", "--listen", endpoint])
        _wait_for(router, rlog, "router ready", 15)
        mon, mlog = spawn("monitor", [
            "monitor", "--run-id", run, "--connect", endpoint, "--topology", str(topology_path),
            "--set", f"sim.duration={duration_s}", "--mode", f"connect={viewer.grpc_url}",
            "--idle-timeout", "30"])
        _wait_for(mon, mlog, "logging to", 20)
        # zoom the world view on where the swarm will be (same application id: same blueprint)
        rec = rr.RecordingStream(M.APP_ID, recording_id=run, make_default=False)
        rec.connect_grpc(viewer.grpc_url)
        rec.send_blueprint(M.make_blueprint(topo, world_bounds=M.zoom_bounds(topo, at_s)),
                           make_active=True)
        rec.flush()
        time.sleep(1.0)
        up, _ = spawn("up", ["up", str(topology_path), "--duration", str(duration_s),
                             "--connect", endpoint, "--run-id", run, "--clock", "realtime",
                             "--out", str(work / "run"), "--no-progress"])
        t0 = time.monotonic()
        sim_t = viewer_time(viewer.grpc_url)
        while sim_t < at_s and up.poll() is None:  # the picture is taken at sim time ≥ at_s
            time.sleep(0.1)
            sim_t = viewer_time(viewer.grpc_url)
        if up.poll() is not None:
            raise RuntimeError(f"swarmrt up ended before the picture ({up.returncode})")
        M.screenshot(viewer.grpc_url, out)
        print(f"picture at sim time {sim_t:.2f} s, {time.monotonic() - t0:.1f} s after "
              "`swarmrt up` was started")
        up.wait(duration_s + 60)
        mon.wait(60)
        print((work / "monitor.log").read_text().strip().splitlines()[-1])
        return sim_t
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(5)
                except subprocess.TimeoutExpired:
                    p.kill()
        viewer.stop()


def make_in_process_picture(out: Path, topology_path: Path, at_s: float, duration_s: float,
                            faults: list[str], size: str = "1600x1000") -> float:
    """The in-process simulator paced to real time (same logger, same blueprint)."""
    work = Path(tempfile.mkdtemp(prefix="swarmrt-picture-"))
    env = M.isolated_rerun_env(work / "rerun")
    env.update(XDG_RUNTIME_DIR=str(work / "xdg-run"))
    Path(env["XDG_RUNTIME_DIR"]).mkdir(mode=0o700)
    topo = load_topology(topology_path, [f"sim.duration={duration_s}"], faults)
    viewer = M.start_viewer("headless", env=env, log_path=work / "viewer.log",
                            extra_args=["--window-size", size])
    try:
        return M.capture_running_swarm(topo, viewer, out, work / "run", at_s=at_s, speed=1.0)
    finally:
        viewer.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "monitor.png")
    p.add_argument("--topology", type=Path, default=ROOT / "topologies" / "triangle.toml")
    p.add_argument("--at", type=float, default=8.0, help="simulation time of the picture [s]")
    p.add_argument("--duration", type=float, default=20.0)
    p.add_argument("--in-process", action="store_true", help="swarmrt sim instead of swarmrt up")
    p.add_argument("--fault", action="append", default=[], help="with --in-process")
    ns = p.parse_args(argv)
    ns.out.parent.mkdir(parents=True, exist_ok=True)
    if ns.in_process:
        taken = make_in_process_picture(ns.out, ns.topology, ns.at, ns.duration, ns.fault)
    else:
        taken = make_picture(ns.out, ns.topology, ns.at, ns.duration)
    print(f"{ns.out}: the viewer at t = {taken:.2f} s of a {ns.duration:g} s real-time run")
    return 0


if __name__ == "__main__":
    sys.exit(main())

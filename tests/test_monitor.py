"""The Rerun monitor: recordings read back with Rerun's reader, the Zenoh host, viewer pictures.

Rerun analytics stay off: every test runs with ``XDG_CONFIG_HOME`` (and data/cache) pointing at a
private folder whose ``rerun/analytics.json`` says ``analytics_enabled: false``
(:func:`swarmrt.monitor.isolated_rerun_env`); Rerun 0.41 has no environment variable for it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
from typer.testing import CliRunner

from swarmrt import keys, messages, metrics
from swarmrt import monitor as M
from swarmrt.cli import app
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import kill_all, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"


@pytest.fixture
def rerun_env(tmp_path, monkeypatch):
    env = M.isolated_rerun_env(tmp_path / "rerun-home")
    for k in ("XDG_CONFIG_HOME", "XDG_DATA_HOME", "XDG_CACHE_HOME"):
        monkeypatch.setenv(k, env[k])
    return env


def _sim_cli(out: Path, *extra: str, duration: float = 10.0):
    res = CliRunner().invoke(
        app, ["sim", str(TRIANGLE), "--duration", str(duration), "--out", str(out),
              "--no-progress", *extra],
    )
    assert res.exit_code == 0, res.output
    return res


def _rows(path: Path, entity: str) -> tuple[np.ndarray, list]:
    """(sim_time [s], values) of one entity's non-static rows, sorted by time."""
    from rerun.chunk import RrdReader

    t, vals = [], []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path != "/" + entity or chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        col = next(n for n in rb.schema.names if ":" in n and n.split(":")[0] != "rerun.controls")
        t += list(rb.column(M.TIMELINE).cast("int64").to_numpy() / 1e9)
        vals += rb.column(col).to_pylist()
    order = np.argsort(t, kind="stable")
    return np.asarray(t)[order], [vals[i] for i in order]


# ---------------------------------------------------------------------------------------------
# the in-process path: `swarmrt sim --monitor save`


def test_sim_monitor_save_reads_back(tmp_path, rerun_env):
    run = tmp_path / "run"
    res = _sim_cli(run, "--monitor", "save")
    rrd = run / M.MONITOR_RRD
    assert f"recording: {rrd}" in res.output
    topo = load_topology(TRIANGLE, ["sim.duration=10.0"])
    assert M.verify_recording(rrd, topo) == []
    stats = M.read_recording(rrd)
    # the check is not vacuous: every robot, ghost and edge is there with one sample per tick
    for rid in topo.robot_ids:
        assert stats["/" + M.robot_path(rid)].rows == topo.ticks + 1 == 1001
    for rid in topo.follower_ids:
        assert stats["/" + M.estimate_path(rid)].rows == 1001
    for s, d in topo.edge_list:
        st = stats["/" + M.edge_path(f"{s}->{d}")]
        assert (st.rows, st.t_min, st.t_max) == (1001, 0.0, 10.0)
    # a decimation the file was not written with is reported
    assert M.verify_recording(rrd, topo, every=2)


def test_logged_values_are_the_run_and_its_metrics(tmp_path, rerun_env):
    run = tmp_path / "run"
    _sim_cli(run, "--monitor", "save", duration=5.0)
    topo = load_topology(TRIANGLE, ["sim.duration=5.0"])
    ts = metrics.load_timeseries(run / "timeseries.csv")
    rrd = run / M.MONITOR_RRD
    t, e = _rows(rrd, "plots/E")
    np.testing.assert_allclose(t, ts["t"], rtol=0, atol=1e-12)  # k·dt to the nearest ns
    np.testing.assert_array_equal(np.array(e).ravel(), metrics.total_error(ts, topo))
    _, ex = _rows(rrd, "plots/estimator_error/x/R2")
    np.testing.assert_array_equal(np.array(ex).ravel(), ts["R2.est_x"] - ts["R0.x"])
    # the formation frame holds p_i − p_r (positions are float32 in Rerun)
    _, rel = _rows(rrd, "formation_frame/robots/R3")
    rel = np.array([r[0] for r in rel])
    np.testing.assert_allclose(rel[:, 0], ts["R3.x"] - ts["ref.x"], atol=1e-4)
    np.testing.assert_allclose(rel[:, 1], ts["R3.y"] - ts["ref.y"], atol=1e-4)
    # the robot's triangle points along θ: nose − tail midpoint ∥ (cos θ, sin θ)
    _, tri = _rows(rrd, "world/robots/R1")
    pts = np.array([s[0] for s in tri])  # (n, 4, 2)
    nose, mid = pts[:, 0], 0.5 * (pts[:, 1] + pts[:, 2])
    ang = np.arctan2(nose[:, 1] - mid[:, 1], nose[:, 0] - mid[:, 0])
    assert np.max(np.abs(metrics.wrap(ang - ts["R1.theta"]))) < 1e-3


def test_decimation(tmp_path, rerun_env):
    run = tmp_path / "run"
    _sim_cli(run, "--monitor", "save", "--monitor-every", "7")
    topo = load_topology(TRIANGLE, ["sim.duration=10.0"])
    ks = M.expected_ticks(topo, 7)
    assert ks[:3] == [0, 7, 14] and ks[-2:] == [994, 1000] and len(ks) == 144
    assert M.verify_recording(run / M.MONITOR_RRD, topo, every=7) == []
    assert M.verify_recording(run / M.MONITOR_RRD, topo, every=1)  # 144 ≠ 1001 samples


def test_lockstep_trajectories_identical_with_and_without_monitor(tmp_path, rerun_env):
    _sim_cli(tmp_path / "plain")
    _sim_cli(tmp_path / "watched", "--monitor", "save")
    a = (tmp_path / "plain" / "timeseries.csv").read_bytes()
    b = (tmp_path / "watched" / "timeseries.csv").read_bytes()
    assert a.count(b"\n") == 1002  # header + ticks 0…1000
    assert a == b


def _edge_states(rrd: Path) -> dict[str, list[tuple[float, str]]]:
    """Per edge: (t, state) where the state changes; "absent" where no arrow is drawn."""
    by_rgb = {c[:3]: name for name, c in M.LINK_COLORS.items()}
    out: dict[str, list[tuple[float, str]]] = {}
    for name in ("R0->R1", "R1->R2", "R2->R3", "R0->R2", "R0->R3"):
        t, cols = _rows(rrd, M.edge_path(name))
        runs: list[tuple[float, str]] = []
        for ti, c in zip(t, cols, strict=True):
            rgb = ((c[0] >> 24) & 255, (c[0] >> 16) & 255, (c[0] >> 8) & 255) if c else None
            st = by_rgb[rgb] if rgb else "absent"
            if not runs or runs[-1][1] != st:
                runs.append((round(float(ti), 2), st))
        out[name] = runs
    return out


def test_edges_show_the_fault_schedule(tmp_path, rerun_env):
    run = tmp_path / "run"
    res = _sim_cli(run, "--monitor", "save",
                   "--fault", "loss links=R1->R2 rate=0.3 start=2 end=4",
                   "--fault", "delay links=R0->R1 ms=100 start=5 end=7",
                   "--fault", "link_down links=R2->R3 at=8 end=9",
                   "--fault", "topology at=10 to=[R0->R1, R0->R2, R0->R3]",
                   duration=12.0)
    assert "dropped" in res.output
    got = _edge_states(run / M.MONITOR_RRD)
    # lost messages from 2 s to 4 s; 'dropping' lasts the 1 s window after the last loss
    assert got["R1->R2"][0] == (0.0, "healthy"), got["R1->R2"]
    assert got["R1->R2"][1][1] == "dropping" and 2.0 <= got["R1->R2"][1][0] < 2.1
    assert got["R1->R2"][2][1] == "healthy" and 4.5 < got["R1->R2"][2][0] <= 5.0
    # 100 ms late from 5 s; kept order holds the next messages until 7.09 s
    assert got["R0->R1"] == [(0.0, "healthy"), (5.0, "delayed"), (7.09, "healthy")]
    assert got["R2->R3"] == [(0.0, "healthy"), (8.0, "down"), (9.0, "healthy"), (10.0, "absent")]
    # the switch at 10 s: the chain goes, the star comes
    assert got["R1->R2"][-1] == (10.0, "absent")
    assert got["R0->R2"] == [(0.0, "absent"), (10.0, "healthy")]
    assert got["R0->R3"] == [(0.0, "absent"), (10.0, "healthy")]


def test_bad_monitor_mode_is_one_line_error(tmp_path):
    res = CliRunner().invoke(app, ["sim", str(TRIANGLE), "--out", str(tmp_path / "x"),
                                   "--monitor", "bogus"])
    assert res.exit_code == 2
    assert "use save, spawn, web or connect=URL" in res.output
    assert not (tmp_path / "x").exists()
    with pytest.raises(ValueError, match="rerun\\+http"):
        M.MonitorMode.parse("connect=http://127.0.0.1:9876")
    assert M.MonitorMode.parse("connect=rerun+http://127.0.0.1:9/proxy").url.endswith("/proxy")


# ---------------------------------------------------------------------------------------------
# pure parts: link states, frame assembly


def _frame(k, est=("R0", "R1", "R2"), live=None, lag=None):
    return M.Frame(k=k, t=k * 0.01, poses={}, estimates={r: (0.0,) * 5 for r in est},
                   live=live, lag=lag or {})


def test_link_states_from_events_arrival_and_counters():
    ls = M.LinkStates(["R0", "R1", "R2"], 0.01, down_after_s=0.5, window_s=0.2, delay_ticks=2)
    ls.observe(_frame(0))
    assert ls.state("R0", "R1") == "healthy"
    ls.event(0.05, "R0->R1", "delayed")  # applies from t = 0.05 s on
    ls.observe(_frame(4))
    assert ls.state("R0", "R1") == "healthy"
    ls.observe(_frame(5))
    assert ls.state("R0", "R1") == "delayed" and ls.state("R1", "R2") == "healthy"
    ls.event(0.06, "R0->R1", "healthy")
    ls.observe(_frame(6, est=("R0", "R2")))  # R1 published nothing at k = 6
    assert ls.state("R0", "R1") == "healthy" and ls.state("R1", "R2") == "dropping"
    for k in range(7, 27):  # 20 ticks without a miss: the window (0.2 s) has forgotten it
        ls.observe(_frame(k))
    assert ls.state("R1", "R2") == "healthy"
    for k in range(27, 78):  # R2 silent for 0.5 s: down
        ls.observe(_frame(k, est=("R0", "R1")))
    assert ls.state("R2", "R0") == "down"
    ls.observe(_frame(78, live=frozenset({"R0", "R2"})))  # R1 not live: down at once
    assert ls.state("R1", "R2") == "down"
    ls.observe(_frame(79, lag={"R0": 3}))  # R0's estimate arrived 3 ticks after the clock
    assert ls.state("R0", "R1") == "delayed"
    ls.observe(_frame(80))
    ls.stats("R0->R1", dropped=0, delayed=0)
    ls.stats("R0->R1", dropped=4, delayed=0)  # the receiver counted losses since its last report
    assert ls.state("R0", "R1") == "dropping"
    ls.stats("R0->R1", dropped=4, delayed=2)
    assert ls.state("R0", "R1") == "delayed"
    with pytest.raises(ValueError):
        ls.event(1.0, "R0->R1", "sideways")


def test_frame_assembler_orders_completes_and_counts():
    got: list[M.Frame] = []
    asm = M.FrameAssembler(["A", "B"], got.append, horizon=3)
    z = (0.0,) * 5
    for rid in ("A", "B"):
        asm.estimate(rid, -1, z)  # the initial message is no frame
    asm.clock(0, 0.0, ["A", "B"])
    asm.pose("A", 0, 0.0, (0, 0, 0))
    asm.pose("B", 0, 0.0, (1, 0, 0))
    asm.cmd("A", 0, (1.0, 0.0), {})
    asm.estimate("A", 0, z)
    asm.cmd("B", 0, (1.0, 0.0), {})
    assert got == []
    asm.estimate("B", 0, z)
    assert [f.k for f in got] == [0] and asm.incomplete == 0
    # tick 1 never completes (B is silent); tick 2 completes first: 1 is emitted before it
    asm.clock(1, 0.01, ["A", "B"])
    asm.pose("A", 1, 0.01, (0, 0, 0))
    asm.pose("B", 1, 0.01, (0, 0, 0))
    asm.clock(2, 0.02, ["A"])  # B dropped out of the live list
    asm.pose("A", 2, 0.02, (0, 0, 0))
    asm.cmd("A", 2, (0.0, 0.0), {})
    asm.estimate("A", 2, z)
    assert [f.k for f in got] == [0, 1, 2] and asm.incomplete == 1
    assert "B" not in got[1].cmds and got[2].live == frozenset({"A"})
    asm.cmd("B", 1, (0.0, 0.0), {})  # too late
    assert asm.late == 1
    # a tick left incomplete goes out once the plant is `horizon` ticks further
    asm.clock(3, 0.03, ["A"])
    asm.pose("A", 3, 0.03, (0, 0, 0))
    asm.clock(6, 0.06, ["A"])
    assert [f.k for f in got] == [0, 1, 2, 3]
    asm.finish()
    assert [f.k for f in got] == [0, 1, 2, 3, 6]


# ---------------------------------------------------------------------------------------------
# the Zenoh host


class _FakeSwarm:
    """A Zenoh peer on a free loopback port that answers the topology query and publishes a
    lockstep-looking run (poses, estimates, commands, clock) as fast as it can."""

    def __init__(self, topo, run: str):
        import zenoh

        from swarmrt.runtime.zconfig import ZenohOptions, free_port, open_session

        self.topo, self.run = topo, run
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.session = open_session(ZenohOptions(mode="peer", listen=(self.endpoint,)))
        payload = json.dumps(topo.model_dump(mode="json")).encode()
        self.queries = 0

        def on_query(q):
            self.queries += 1
            q.reply(keys.topology(run), zenoh.ZBytes(payload))

        self.queryable = self.session.declare_queryable(keys.topology(run), on_query)

    def publish_run(self, pace_s: float = 0.0) -> float:
        """Every tick's messages; ``pace_s``: a pause after each tick (0: as fast as it can)."""
        s, run, ids = self.session, self.run, self.topo.robot_ids
        t0 = time.perf_counter()
        for k in range(self.topo.ticks + 1):
            if pace_s and k:
                time.sleep(pace_s)
            t = k * self.topo.sim.dt
            s.put(keys.clock(run), messages.encode(
                {"v": 1, "kind": "clock", "k": k, "t": t, "live": ids}))
            for n, rid in enumerate(ids):
                pose = (float(n), 0.1 * k, 0.0)
                s.put(keys.pose(run, rid), messages.pose(rid, k, t, pose))
                s.put(keys.estimate(run, rid), messages.estimate(rid, k, (*pose, 1.0, 0.0)))
                s.put(keys.cmd(run, rid), messages.cmd(rid, k, (1.0, 0.0), {}))
        return time.perf_counter() - t0

    def stop_run(self) -> None:
        self.session.put(keys.control(self.run), messages.encode(
            {"v": 1, "kind": "event", "t": 0.0, "what": "stop", "robot": None, "detail": {}}))

    def close(self) -> None:
        self.queryable.undeclare()
        self.session.close()


def test_zenoh_monitor_drops_frames_when_slow_never_blocks(tmp_path, rerun_env):
    # the topology the swarm answers with carries a fault: the monitor learns it from the query
    topo = load_topology(TRIANGLE, ["sim.duration=3"], ["loss links=R1->R2 rate=0.1 start=1"])
    run = f"mon-drop-{os.getpid()}"
    swarm = _FakeSwarm(topo, run)
    ready = threading.Event()
    box: dict = {}

    def watch():
        box["c"] = M.run_monitor(
            run, M.MonitorMode("save"), connect=[swarm.endpoint], out=tmp_path / "m.rrd",
            queue_frames=4, slow_s=0.02, idle_timeout_s=20.0,
            report=lambda s: ready.set(),
        )

    th = threading.Thread(target=watch)
    try:
        th.start()
        assert ready.wait(20), "the monitor did not start"
        time.sleep(0.5)  # let its subscription reach the peer
        # paced at 1 ms a tick (logging takes 20 ms): frames are logged all along the run, not
        # only the first few while a burst of 301 ticks goes by in 0.1 s
        publish_s = swarm.publish_run(pace_s=0.001)
        time.sleep(0.5)
        swarm.stop_run()
        th.join(60)
        assert not th.is_alive()
    finally:
        swarm.close()
    c = box["c"]
    # the monitor asked the swarm for its topology, received every tick, and kept up by dropping
    assert swarm.queries >= 1
    assert c.frames_received == topo.ticks + 1 == 301
    assert c.frames_dropped > 0 and c.frames_logged + c.frames_dropped == c.frames_received
    # logging every frame would have taken ≥ 301 × 20 ms = 6 s; the publisher never waited
    assert publish_s < 0.5 * 301 * 0.02, publish_s
    t, dropped = _rows(tmp_path / "m.rrd", "plots/monitor/dropped_frames")
    assert len(t) == c.frames_logged and dropped[-1][0] <= c.frames_dropped
    assert dropped[-1][0] > 0
    states = _edge_states(tmp_path / "m.rrd")["R1->R2"]
    assert states[0] == (0.0, "healthy") and "dropping" in {st for _, st in states}
    first = min(t for t, st in states if st == "dropping")
    # the link states take the dropped frames too: from the loss's start (t = 1 s, one message in
    # ten lost) the link shows dropping at every frame logged — judged from the logged
    # frames alone (one in ~20) it would go back to healthy between them
    assert 1.0 <= first < 2.0, states
    assert all(st != "healthy" for t, st in states if t >= first), states


@pytest.mark.processes
@pytest.mark.slow
def test_swarmrt_monitor_watches_swarmrt_up(tmp_path, rerun_env):
    """`swarmrt monitor` in another process, through the same router as `swarmrt up`."""
    from swarmrt.runtime.zconfig import free_port

    run = f"mon-up-{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    exe = [sys.executable, "-m", "swarmrt.cli"]
    env = dict(rerun_env, RUST_LOG="error")
    procs: list[subprocess.Popen] = []
    try:
        router = subprocess.Popen([*exe, "router", "--listen", endpoint], env=env,
                                  stdout=subprocess.PIPE, text=True, start_new_session=True)
        procs.append(router)
        assert router.stdout.readline().strip() == "router ready"
        mon = subprocess.Popen(
            [*exe, "monitor", "--run-id", run, "--connect", endpoint, "--topology", str(TRIANGLE),
                   "--set", "sim.duration=3", "--out", str(tmp_path / "m.rrd"),
                   "--idle-timeout", "30"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        procs.append(mon)
        time.sleep(2.0)  # let the monitor subscribe before the plant's first tick
        up = subprocess.run(
            [*exe, "up", str(TRIANGLE), "--duration", "3", "--connect", endpoint, "--run-id", run,
                   "--out", str(tmp_path / "up"), "--no-progress"],
            env=env, capture_output=True, text=True, timeout=120)
        assert up.returncode == 0, up.stderr
        out, err = mon.communicate(timeout=60)
        assert mon.returncode == 0, err
        assert "301 frames logged (ticks 0…300), 0 dropped" in out, out
        assert "stopped by last tick" in out, out
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        pids = [p.pid for p in procs]
        alive = wait_gone(pids, 5.0)
        kill_all(alive)
        assert not alive
    topo = load_topology(TRIANGLE, ["sim.duration=3"])
    assert M.verify_recording(tmp_path / "m.rrd", topo) == []
    # the swarm did the same with a monitor attached as the simulator does alone
    run_sim(topo, tmp_path / "sim")
    assert ((tmp_path / "up" / "timeseries.csv").read_bytes()
            == (tmp_path / "sim" / "timeseries.csv").read_bytes())


# ---------------------------------------------------------------------------------------------
# a picture of the viewer


def _headless_viewer_or_skip(env: dict, log: Path) -> M.Viewer:
    try:
        return M.start_viewer("headless", env=env, log_path=log,
                              extra_args=["--window-size", "1280x800"])
    except (RuntimeError, TimeoutError, FileNotFoundError) as exc:
        text = log.read_text(errors="replace") if log.exists() else ""
        if "graphics adapter" in text or "render context" in text or "render state" in text:
            pytest.skip(f"the headless Rerun viewer found no graphics adapter here ({exc}); "
                        "install Mesa's Vulkan driver (Debian: mesa-vulkan-drivers)")
        raise


@pytest.mark.slow
def test_viewer_picture_of_a_running_swarm(tmp_path, rerun_env):
    from PIL import Image

    env = dict(rerun_env, XDG_RUNTIME_DIR=str(tmp_path / "xdg-run"))
    Path(env["XDG_RUNTIME_DIR"]).mkdir(mode=0o700)
    viewer = _headless_viewer_or_skip(env, tmp_path / "viewer.log")
    png = tmp_path / "shot.png"
    try:
        at = M.capture_running_swarm(
            load_topology(TRIANGLE, ["sim.duration=12"]), viewer, png, tmp_path / "run",
            at_s=6.0, speed=4.0,
        )
    finally:
        viewer.stop()
    assert wait_gone([viewer.proc.pid], 5.0) == []
    assert not psutil.pid_exists(viewer.proc.pid) or viewer.proc.poll() is not None
    assert 5.5 <= at < 12.0  # the swarm was still running when the picture was taken
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape[0] >= 800 and img.shape[1] >= 1280
    # not a blank canvas: the leader's orange and every follower's colour are on screen
    topo = load_topology(TRIANGLE)
    logger_colors = [M.LEADER_COLOR, *M.FOLLOWER_COLORS[: len(topo.follower_ids)]]
    for c in logger_colors:
        near = (np.abs(img - np.array(c[:3])).sum(axis=2) < 40).sum()
        assert near > 50, (c, near)
    # and Rerun kept its analytics off: nothing queued in the private data folder
    data = Path(rerun_env["XDG_DATA_HOME"]) / "rerun" / "analytics"
    assert [p for p in data.rglob("*") if p.is_file()] == []
    cfg = json.loads((Path(rerun_env["XDG_CONFIG_HOME"]) / "rerun" / "analytics.json").read_text())
    assert cfg["analytics_enabled"] is False


def test_web_mode_binds_loopback(tmp_path, rerun_env):
    viewer = M.start_viewer("web", env=rerun_env, log_path=tmp_path / "web.log")
    try:
        conns = psutil.Process(viewer.proc.pid).net_connections(kind="tcp")
        listening = {c.laddr for c in conns if c.status == psutil.CONN_LISTEN}
        assert len(listening) >= 2  # gRPC proxy and web server
        assert {a.ip for a in listening} == {"127.0.0.1"}, listening
        assert viewer.web_url and viewer.web_url.startswith("http://127.0.0.1:")
        assert "url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in viewer.web_url
    finally:
        viewer.stop()
    assert viewer.proc.poll() is not None


def test_a_viewer_that_goes_away_does_not_hold_up_the_run(tmp_path, rerun_env):
    viewer = M.start_viewer("web", env=rerun_env, log_path=tmp_path / "web.log")
    topo = load_topology(TRIANGLE, ["sim.duration=20"])
    said: list[str] = []
    try:
        t0 = time.monotonic()
        with M.sim_monitor(topo, M.MonitorMode("connect", viewer.grpc_url), tmp_path / "run",
                           report=said.append, batch=10, flush_s=0.05) as on_tick:

            def tick(k, t, poses, outputs):
                if k == 300:
                    viewer.stop()
                on_tick(k, t, poses, outputs)

            run_sim(topo, tmp_path / "run", on_tick=tick)
        wall = time.monotonic() - t0
    finally:
        viewer.stop()
    assert said[-1] == "monitor: the viewer went away; logging stopped"
    # the run finished and its record is complete
    assert (tmp_path / "run" / "timeseries.csv").read_bytes().count(b"\n") == topo.ticks + 2
    assert wall < 60, wall


def test_up_monitor_save_reads_back_and_changes_nothing(tmp_path, rerun_env):
    """`swarmrt up --monitor save`: the .rrd holds every robot, ghost and edge for every tick,
    over the run's time range, and the lockstep trajectories equal those without a monitor."""
    env = dict(rerun_env, RUST_LOG="error")
    exe = [sys.executable, "-m", "swarmrt.cli"]
    up = subprocess.run(
        [*exe, "up", str(TRIANGLE), "--duration", "4", "--out", str(tmp_path / "up"),
         "--monitor", "save", "--no-progress"],
        env=env, capture_output=True, text=True, timeout=180)
    assert up.returncode == 0, up.stderr
    topo = load_topology(TRIANGLE, ["sim.duration=4"])
    rrd = tmp_path / "up" / "monitor.rrd"
    assert M.verify_recording(rrd, topo) == []
    stats = M.read_recording(rrd)
    for rid in topo.robot_ids:
        assert "/" + M.robot_path(rid) in stats
    for rid in topo.follower_ids:
        assert "/" + M.estimate_path(rid) in stats
    run_sim(topo, tmp_path / "sim")
    assert ((tmp_path / "up" / "timeseries.csv").read_bytes()
            == (tmp_path / "sim" / "timeseries.csv").read_bytes())


GATE = '''
import os
import time

from swarmrt.agents.follower import FollowerAgent


class Gated(FollowerAgent):
    """A follower that starts only once $SWARMRT_TEST_GATE exists: the plant's first tick waits
    for it, so a monitor started meanwhile sees the run from its start."""

    def __init__(self, robot, topology):
        deadline = time.monotonic() + 120
        while not os.path.exists(os.environ["SWARMRT_TEST_GATE"]) and time.monotonic() < deadline:
            time.sleep(0.05)
        super().__init__(robot, topology)
'''


def _event_texts(path: Path) -> list[str]:
    """The text of every row logged on ``events``."""
    from rerun.chunk import RrdReader

    out: list[str] = []
    for chunk in RrdReader(str(path)).stream():
        if chunk.entity_path == "/events" and not chunk.is_static:
            rb = chunk.to_record_batch()
            col = next(n for n in rb.schema.names if n.endswith(":text"))
            out += [str(v[0] if isinstance(v, list) else v) for v in rb.column(col).to_pylist()]
    return out


def test_monitor_attaches_to_a_default_up_from_what_it_prints(tmp_path, rerun_env):
    """`swarmrt up` (its own router on a free port) prints its run id and endpoint at start;
    `swarmrt monitor --run-id ID --connect ENDPOINT` with those logs every frame and every
    event of the run, and `--listen` gives the router a second endpoint that works too."""
    import re
    import signal

    from swarmrt.runtime.zconfig import free_port
    from tests.proctools import run_processes

    scn = tmp_path / "scn"
    scn.mkdir()
    (scn / "gate.py").write_text(GATE)
    text = TRIANGLE.read_text().replace('id = "R3"', 'id = "R3"\nagent = "gate.py:Gated"', 1)
    (scn / "t.toml").write_text(text)
    gate = tmp_path / "gate"
    extra = f"tcp/127.0.0.1:{free_port()}"
    env = dict(rerun_env, RUST_LOG="error", SWARMRT_TEST_GATE=str(gate))
    exe = [sys.executable, "-m", "swarmrt.cli"]
    run_id = f"mon-attach-{os.getpid()}"
    procs: list[subprocess.Popen] = []
    try:
        up = subprocess.Popen(
            [*exe, "up", str(scn / "t.toml"), "--duration", "3", "--out", str(tmp_path / "up"),
             "--run-id", run_id, "--listen", extra, "--no-progress"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        procs.append(up)
        line = ""
        deadline = time.monotonic() + 60
        while "swarmrt monitor" not in line and time.monotonic() < deadline:
            line = up.stdout.readline()
            assert line or up.poll() is None, up.stderr.read()
        m = re.search(r"run id (\S+), router (tcp/127\.0\.0\.1:\d+), (\S+), run folder .*"
                      r"swarmrt monitor --run-id (\S+) --connect (\S+)", line)
        assert m, line
        assert m.group(1) == m.group(4) == run_id and m.group(2) == m.group(5)
        assert m.group(3) == extra  # --listen: the router's second endpoint
        mons = []
        for i, endpoint in enumerate((m.group(5), extra)):  # the printed one, and --listen's
            mon = subprocess.Popen(
                [*exe, "monitor", "--run-id", run_id, "--connect", endpoint,
                 "--out", str(tmp_path / f"m{i}.rrd"), "--wait", "60"],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                start_new_session=True)
            procs.append(mon)
            mons.append(mon)
        for mon in mons:  # each has its recording open (it subscribed before that)
            deadline = time.monotonic() + 60
            err = ""
            while "recording:" not in err and time.monotonic() < deadline:
                err += mon.stderr.readline()
                assert mon.poll() is None, err
        gate.touch()
        _, err_up = up.communicate(timeout=120)
        assert up.returncode == 0, err_up
        summary = json.loads((tmp_path / "up" / "summary.json").read_text())
        for mon in mons:
            out, err = mon.communicate(timeout=60)
            assert mon.returncode == 0, err
            assert "301 frames logged (ticks 0…300), 0 dropped, 0 incomplete" in out, out
            # every event of the run: each process up (the supervisor's list) and the run's end
            logged = _event_texts(tmp_path / f"m{mons.index(mon)}.rrd")
            # (a process ending with the run is no loss: the monitor does not log it, and the
            # supervisor lists it only when it ends before the supervisor does)
            end = summary["recorded_until_s"]
            want = sorted([f"{e['what']} {e['robot']}" for e in summary["events"]
                           if not (e["what"] == "process_lost" and e["t"] >= end - 1e-9)]
                          + ["run_end"])
            assert sorted(x.split(" {")[0] for x in logged) == want, (logged, want)
            assert f", {len(want)} events" in out, out
    finally:
        gate.touch()
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        alive = wait_gone([p.pid for p in procs], 10.0)
        kill_all(alive)
        kill_all([p.pid for p in run_processes(run_id)])
    assert not alive and not run_processes(run_id)
    topo = load_topology(scn / "t.toml", ["sim.duration=3"])
    assert M.verify_recording(tmp_path / "m0.rrd", topo) == []


def test_monitor_waits_for_a_swarm_that_starts_later(tmp_path, rerun_env):
    """Started before anything listens, the monitor waits (it gave up after 5 s): it attaches
    to a router started 6 s later and then to the swarm."""
    import signal

    from swarmrt.runtime.zconfig import free_port
    from tests.proctools import run_processes

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run_id = f"mon-wait-{os.getpid()}"
    env = dict(rerun_env, RUST_LOG="error")
    exe = [sys.executable, "-m", "swarmrt.cli"]
    procs: list[subprocess.Popen] = []
    try:
        mon = subprocess.Popen(
            [*exe, "monitor", "--run-id", run_id, "--connect", endpoint, "--out",
             str(tmp_path / "m.rrd"), "--wait", "90"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            start_new_session=True)
        procs.append(mon)
        time.sleep(6.0)
        assert mon.poll() is None, mon.communicate()
        up = subprocess.run(
            [*exe, "up", str(TRIANGLE), "--duration", "2", "--out", str(tmp_path / "up"),
             "--run-id", run_id, "--listen", endpoint, "--no-progress"],
            env=env, capture_output=True, text=True, timeout=120)
        assert up.returncode == 0, up.stderr
        out, err = mon.communicate(timeout=60)
        assert mon.returncode == 0, err
        assert "frames logged (ticks" in out and "stopped by last tick" in out, out
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        alive = wait_gone([p.pid for p in procs], 10.0)
        kill_all(alive)
    assert not alive and not run_processes(run_id)


def test_monitor_connect_to_no_viewer_is_an_error(tmp_path, rerun_env):
    """`--monitor connect=URL` with nothing at URL: a one-line error before the run (it ran
    25 s and exited 0, logging nowhere)."""
    from swarmrt.runtime.zconfig import free_port

    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    res = CliRunner().invoke(app, ["sim", str(TRIANGLE), "--duration", "1", "--out",
                                   str(tmp_path / "run"), "--no-progress", "--monitor",
                                   f"connect={url}"])
    assert res.exit_code == 2, res.output
    assert f"no Rerun viewer at {url}" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "run" / "summary.json").exists()

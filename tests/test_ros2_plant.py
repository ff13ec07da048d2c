"""--plant ros2 (issue 21): the controllers drive ROS 2 robots through /<id>/cmd_vel and see them
through /<id>/odom. The robots here are fakes in plain zenoh-python + rosbags
(tests/ros2_fake_robot.py: a unicycle integrated at 100 Hz)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from swarmrt import keys, messages
from swarmrt.ros2 import messages as m
from swarmrt.ros2 import wire
from swarmrt.ros2.plant import Ros2Plant, anchor, compose, parse_offset, unwrap
from swarmrt.runtime.zconfig import ZenohOptions, open_session
from swarmrt.topology import load_topology
from tests.proctools import descendants, kill_all, run_processes, wait_gone
from tests.test_hostile import router  # noqa: F401  (the fixture: a router of the test's own)

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
# the non-singular follower law: no start-up speed bursts (the PD law's reach thousands of m/s)
# the non-singular law, and the estimator reading the 0.5 bound was measured with (the printed
# reading's lockstep E_final is 0.146 against 0.060: less margin for a loaded host's real time)
ROBOT_SETTINGS = ("follower.controller=kanayama", "estimator.reading=uniform")


# -- pieces (no processes) -------------------------------------------------------------------------


def test_frames_and_yaw():
    assert compose((1.0, 2.0, 0.0), (3.0, 4.0, 0.5)) == (4.0, 6.0, 0.5)
    x, y, th = compose((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0))
    assert (x, y, th) == pytest.approx((0.0, 1.0, math.pi / 2))
    start, first = (20.0, 50.0, 5.0), (0.3, -0.2, 0.1)
    assert compose(anchor(start, first), first) == pytest.approx(start)
    assert unwrap(6.2, -0.08) == pytest.approx(-0.08 + 2 * math.pi)
    assert abs(unwrap(-40.0, 0.0) - (-40.0)) <= math.pi
    assert math.remainder(unwrap(-40.0, 0.0), 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert parse_offset("R1=1,2.5,-0.5") == ("R1", (1.0, 2.5, -0.5))
    for bad in ("R1", "R1=1,2", "R1=a,b,c", "R1=1,2,nan"):
        with pytest.raises(ValueError, match="use ID=x,y,theta"):
            parse_offset(bad)


class _Pub:
    def __init__(self) -> None:
        self.sent: list = []

    def publish(self, msg) -> None:
        self.sent.append((msg.twist.linear.x, msg.twist.angular.z))

    def undeclare(self) -> None:
        pass


def test_watchdog_zeroes_and_records():
    """Odometry older than the watchdog: (0, 0) on cmd_vel, a trip in the counters; back: the
    controller's command again, and the recovery recorded. Poses: offset ⊕ odom, yaw unwrapped."""
    topo = load_topology(TRIANGLE)
    now = [100.0]
    session = open_session(ZenohOptions(mode="peer"))  # no router: nothing is received
    try:
        plant = Ros2Plant(topo, session, watchdog_s=0.5, clock=lambda: now[0],
                          offsets={"R1": (1.0, 0.0, 0.0)})
        pubs = {rid: _Pub() for rid in topo.robot_ids}
        plant._pubs = pubs  # type: ignore[assignment]
        store = m.typestore()
        feed = {rid: plant._on_pose(rid) for rid in topo.robot_ids}

        def odom(rid: str, x: float, y: float, th: float) -> None:
            data = m.cdr(store, m.odometry(store, 0, "odom", "base", x, y, th, 0.0, 0.0))
            feed[rid](SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: data)))

        for rid in topo.robot_ids:
            odom(rid, 0.0, 0.0, 3.0)
        feed["R2"](SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: b"\x00\x01junk")))
        assert plant.wait_for_odometry(1.0) == []
        assert plant.poses["R1"] == pytest.approx((1.0, 0.0, 3.0))
        odom("R1", 0.0, 0.0, -3.0)  # yaw crosses ±π: unwrapped to 2π − 3
        plant.disturb(1)
        assert plant.poses["R1"][2] == pytest.approx(2 * math.pi - 3.0)
        for rid in topo.robot_ids:
            plant.set_command(rid, 1.0, 0.25)
        plant.advance()
        assert all(p.sent == [(1.0, 0.25)] for p in pubs.values())
        for k in range(2, 7):  # ticks 0.12 s apart; only R3 keeps sending
            now[0] += 0.12
            odom("R3", 0.0, 0.0, 3.0)
            plant.disturb(k)
            plant.advance()
        # odometry 0.60 s old at tick 6 (0.48 s at tick 5): R0–R2 were sent (0, 0) once
        assert [p.sent[-2:] for p in pubs.values()] == [[(1.0, 0.25), (0.0, 0.0)]] * 3 + [
            [(1.0, 0.25)] * 2]
        for rid in ("R0", "R1", "R2"):
            odom(rid, 0.0, 0.0, 3.0)
        plant.disturb(7)
        plant.advance()
        assert all(p.sent[-1] == (1.0, 0.25) for p in pubs.values())
        # the plant itself held up for 0.7 s: nobody is judged for the next 0.5 s …
        now[0] += 0.7
        plant.disturb(8)
        plant.advance()
        assert all(p.sent[-1] == (1.0, 0.25) for p in pubs.values())
        for k in (9, 10, 11, 12, 13):  # … then robots whose odometry is still old are
            now[0] += 0.12
            odom("R3", 0.0, 0.0, 3.0)
            plant.disturb(k)
            plant.advance()
        assert [p.sent[-1] for p in pubs.values()] == [(0.0, 0.0)] * 3 + [(1.0, 0.25)]
        st = plant.extra_stats()["ros2"]
        assert st["odom_bad"] == 1 and st["cmd_vel_zeroed"] == 3 + 3 and st["plant_stalls"] == 1
        assert st["stale"] == ["R0", "R1", "R2"]
        trips = [(w["robot"], w["what"], w["t"]) for w in st["watchdog"]]
        assert trips == [*((r, "odom_timeout", 0.06) for r in ("R0", "R1", "R2")),
                         *((r, "odom_back", 0.07) for r in ("R0", "R1", "R2")),
                         *((r, "odom_timeout", 0.13) for r in ("R0", "R1", "R2"))]
        plant.close()
    finally:
        session.close()


def test_yaw_across_a_gap_follows_the_robots_own_turn_rate():
    """Half a second without odometry while the robot turns at 10 rad/s (5 rad > π): θ
    continues from the odometry's ω, it does not jump back by 2π."""
    topo = load_topology(TRIANGLE)
    session = open_session(ZenohOptions(mode="peer"))
    try:
        plant = Ros2Plant(topo, session, anchor_start=False)
        store = m.typestore()
        for stamp_ns, th in ((10**9, 0.0), (10**9 + 5 * 10**8, 5.0)):
            data = m.cdr(store, m.odometry(store, stamp_ns, "odom", "base", 0.0, 0.0, th,
                                           0.0, 10.0))
            sample = SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda d=data: d))
            plant._on_pose("R0")(sample)  # R0 starts at θ = 1: the first yaw stays 0
        plant.disturb(0)
        assert plant.poses["R0"][2] == pytest.approx(5.0)
        plant.close()
    finally:
        session.close()


def test_pose_from_motion_capture_with_a_frame_offset():
    """--pose-type PoseStamped on a topic of one's own; --anchor start."""
    topo = load_topology(TRIANGLE)
    session = open_session(ZenohOptions(mode="peer"))
    try:
        plant = Ros2Plant(topo, session, pose_type="PoseStamped", pose_topic="/mocap/{id}",
                          anchor_start=True)
        assert plant.pose_topics["R2"] == "/mocap/R2"
        store = m.typestore()
        for i, rid in enumerate(topo.robot_ids):
            data = m.cdr(store, m.pose_stamped(store, 0, "mocap", 0.5 * i, -1.0, 0.2))
            plant._on_pose(rid)(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda d=data: d)))
        assert plant.wait_for_odometry(1.0) == []
        for r in topo.robots:  # the first pose of each robot is its scenario pose
            assert plant.poses[r.id] == pytest.approx(tuple(r.pose))
        data = m.cdr(store, m.pose_stamped(store, 0, "mocap", 2.5, -1.0, 0.2))
        plant._on_pose("R3")(SimpleNamespace(payload=SimpleNamespace(to_bytes=lambda: data)))
        plant.disturb(1)
        x3, y3, th3 = topo.robots[3].pose
        c, s_ = math.cos(th3 - 0.2), math.sin(th3 - 0.2)  # 1 m along the mocap x axis, rotated
        assert plant.poses["R3"] == pytest.approx((x3 + c * 1.0, y3 + s_ * 1.0, th3))
        plant.close()
    finally:
        session.close()


# -- the loop closed over Zenoh --------------------------------------------------------------------


class Fleet:
    """One fake robot process per robot of the topology, each in its own process group."""

    def __init__(self, topo, endpoint: str):
        self.procs: dict[str, subprocess.Popen] = {}
        for r in topo.robots:
            self.procs[r.id] = subprocess.Popen(
                [sys.executable, "-m", "tests.ros2_fake_robot", "--connect", endpoint,
                 "--robot", r.id, "--pose", *map(str, r.pose)],
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                start_new_session=True, cwd=ROOT)
        for rid, p in self.procs.items():
            assert p.stdout is not None
            line = p.stdout.readline()
            assert f"fake robot {rid} ready" in line, line

    def stop(self) -> dict[str, str]:
        out = {}
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for rid, p in self.procs.items():
            try:
                out[rid] = p.communicate(timeout=10)[0]
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                out[rid] = p.communicate(timeout=10)[0]
        return out


def _up(run_dir: Path, run_id: str, endpoint: str, duration: float,
        *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(run_dir),
         "--run-id", run_id, "--duration", str(duration), "--connect", endpoint, "--no-progress",
         "--clock", "realtime", "--plant", "ros2",
         *(a for kv in ROBOT_SETTINGS for a in ("--set", kv)), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(up: subprocess.Popen, fleet: Fleet, run_id: str, timeout: float):
    children = [p.pid for p in descendants(up.pid)]
    try:
        out, err = up.communicate(timeout=timeout)
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait(timeout=10)
        fleet_out = fleet.stop()
        kill_all([p.pid for p in run_processes(run_id)])
    assert wait_gone([*children, *(p.pid for p in fleet.procs.values())], 5.0) == []
    assert not run_processes(run_id)
    return up.returncode, out, err, fleet_out


@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_ros2_plant_closes_the_loop_and_converges(tmp_path, router):  # noqa: F811
    """60 s of real time: the swarm converges (E_final < 0.5) on fake ROS 2 robots."""
    topo = load_topology(TRIANGLE, list(ROBOT_SETTINGS))
    run_id = f"t-ros2plant-{os.getpid()}"
    fleet = Fleet(topo, router)
    up = _up(tmp_path / "up", run_id, router, 60.0)
    code, out, err, fleet_out = _finish(up, fleet, run_id, 600)
    assert code == 0, (out, err)
    s = json.loads((tmp_path / "up" / "summary.json").read_text())
    ros2 = s["processes"]["plant"]["ros2"]
    print(f"\nros2 plant, 60 s real time: E_final = {s['E_final']:.4f}, deadline misses "
          f"{100 * s['realtime']['deadline_miss_rate']:.2f} %, odometry received "
          f"{ros2['odom_received']}, cmd_vel sent {ros2['cmd_vel_sent']}, zeroed "
          f"{ros2['cmd_vel_zeroed']}, watchdog {ros2['watchdog']}; fakes: {fleet_out}")
    assert s["complete"] is True
    assert ros2["cmd_vel_sent"] == len(topo.robot_ids) * topo.ticks  # one per robot per tick
    assert ros2["odom_bad"] == 0 and ros2["stale"] == []
    # real time on a shared 2-core machine: a starved swarm misses most deadlines and may not
    # converge — the message says how busy the run was
    assert s["E_final"] < 0.5, (
        f"E_final {s['E_final']:.3f} with {100 * s['realtime']['deadline_miss_rate']:.0f} % "
        f"deadline misses, load average {os.getloadavg()[0]:.0f}")


@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_ros2_plant_watchdog_when_a_robot_dies(tmp_path, router):  # noqa: F811
    """A fake robot killed mid-run: its cmd_vel becomes (0, 0) and the summary says so. The
    mirror runs beside the ROS 2 plant, leaving odom and cmd_vel to the robots and the plant."""
    duration, kill_k = 6.0, 250
    topo = load_topology(TRIANGLE, [*ROBOT_SETTINGS, f"sim.duration={duration}"])
    run_id = f"t-ros2wd-{os.getpid()}"
    store = m.typestore()
    session = open_session(ZenohOptions(connect=(router,)))
    lock = threading.Lock()
    seen: list[tuple[float, float, float]] = []  # (monotonic, v, ω) on R3's cmd_vel
    clock_k = [-1]

    def on_cmd(sample) -> None:
        msg = m.decode(store, sample.payload.to_bytes(), m.TWIST_STAMPED)
        with lock:
            seen.append((time.monotonic(), msg.twist.linear.x, msg.twist.angular.z))

    def on_clock(sample) -> None:
        with lock:
            clock_k[0] = max(clock_k[0], messages.decode(sample.payload.to_bytes(), "clock")["k"])

    tokens: set[str] = set()
    tf = [0]

    def on_token(sample) -> None:
        with lock:
            tokens.add(str(sample.key_expr))

    def on_tf(sample) -> None:
        with lock:
            tf[0] += 1

    subs = [session.declare_subscriber(wire.topic_key(store, "/R3/cmd_vel", m.TWIST_STAMPED),
                                       on_cmd),
            session.declare_subscriber(keys.clock(run_id), on_clock),
            session.declare_subscriber(wire.topic_key(store, "/tf", m.TF_MESSAGE), on_tf),
            session.liveliness().declare_subscriber("@ros2_lv/0/**", on_token)]
    fleet = Fleet(topo, router)
    try:
        up = _up(tmp_path / "up", run_id, router, duration, "--ros2", "mirror")
        deadline = time.monotonic() + 300
        while clock_k[0] < kill_k and up.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        fleet.procs["R3"].send_signal(signal.SIGKILL)
        killed_at = time.monotonic()
        code, out, err, _ = _finish(up, fleet, run_id, 300)
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
    assert code == 0, (out, err)
    s = json.loads((tmp_path / "up" / "summary.json").read_text())
    ros2 = s["processes"]["plant"]["ros2"]
    trips = ros2["watchdog"]
    print(f"\nros2 watchdog: {trips}; zeroed {ros2['cmd_vel_zeroed']} of {ros2['cmd_vel_sent']}")
    assert [(w["robot"], w["what"]) for w in trips] == [("R3", "odom_timeout")]
    assert ros2["stale"] == ["R3"]
    assert trips[0]["t"] > kill_k * topo.sim.dt and trips[0]["odom_age_s"] > 0.5
    # what R3 was sent: the controller's commands until the trip, then only zeros to the end
    with lock:
        after = [(v, w) for t, v, w in seen if t > killed_at]
    first_zero = after.index((0.0, 0.0))
    assert set(after[first_zero:]) == {(0.0, 0.0)}
    assert len(after) - first_zero >= ros2["cmd_vel_zeroed"]  # + the stop at the end
    assert ros2["cmd_vel_zeroed"] > 0
    # the graph: the plant publishes cmd_vel and subscribes to odom; the mirror keeps off both
    parts = [t.split("/") for t in tokens]  # @ros2_lv/dom/zid/nid/eid/KIND/encl/ns/node/topic/…
    ours = [(p[5], p[8], p[9]) for p in parts if p[5] in ("MP", "MS")]
    assert {p[8] for p in parts if p[5] == "NN"} == {"swarmrt_plant", "swarmrt_mirror"}
    plant_topics = {(kind, topic) for kind, node, topic in ours if node == "swarmrt_plant"}
    assert plant_topics == {*(("MP", f"%{r}%cmd_vel") for r in topo.robot_ids),
                            *(("MS", f"%{r}%odom") for r in topo.robot_ids)}
    mirror_topics = {topic for kind, node, topic in ours if node == "swarmrt_mirror"
                     and kind == "MP"}
    assert mirror_topics == {"%tf", "%clock", "%R1%leader_estimate", "%R2%leader_estimate",
                             "%R3%leader_estimate"}
    mirror_log = (tmp_path / "up" / "logs" / "ros2-mirror.log").read_text().strip()
    print(f"/tf samples heard: {tf[0]} of {topo.ticks + 1}; {mirror_log.splitlines()[-1]}")
    assert "0 incomplete /tf" in mirror_log  # the mirror had every pose of every tick …
    assert 0 < tf[0] <= topo.ticks + 1  # … (what reached this test: Zenoh drops for a busy
    # subscriber; test_ros2_mirror counts every sample exactly in lockstep)

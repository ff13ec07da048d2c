"""``--plant ros2``: the robots are ROS 2 robots (Gazebo or real), driven through ``cmd_vel`` and
observed through ``odom``.

:class:`Ros2Plant` stands in for the kinematic :class:`swarmrt.plant.Plant` inside the real-time
plant process (:class:`swarmrt.runtime.plant.PlantProcess`, same clock, record, deadlines and
robot processes; the robot processes do not change). At each tick the plant process reads
``poses`` (each robot's latest odometry, mapped into the scenario's world frame), records and
publishes them to the controllers as usual, and :meth:`Ros2Plant.advance` publishes each
controller's latest command on ``/<id>/cmd_vel`` (rmw_zenoh conventions, :mod:`swarmrt.ros2.wire`,
as ROS 2 node ``/swarmrt_plant``).

* **Pose source** — ``/<id>/odom`` (``nav_msgs/Odometry``), or any topic template with
  ``--pose-topic`` (``{id}`` is the robot id) and ``--pose-type PoseStamped`` (a motion-capture
  system). Yaw is unwrapped (continuous, as the controllers expect), around the yaw that the
  odometry's own angular velocity predicts over the time between two stamps. A per-robot frame
  offset (x, y, θ) maps the robot's odometry frame into the world: ``world = offset ⊕ odom``;
  ``--anchor start`` chooses each offset so that the robot's first odometry is its scenario pose.
* **Watchdog** — a robot whose latest odometry is older than ``watchdog_s`` (default 0.5 s) is
  sent (0, 0) on ``cmd_vel`` until its odometry comes back; the controller keeps running on the
  last pose. When the plant process itself was held up (two ticks more than half the watchdog
  apart: a busy machine; counted in ``plant_stalls``) the odometry that came meanwhile is still
  on its way in, and robots are judged again only after the watchdog's time. Each trip and
  recovery (sim time, robot, odometry age) is kept in ``processes.plant.ros2`` of
  ``summary.json``, with the count of zeroed commands.
* Real time only (a robot cannot be stepped in lockstep); no ``impulse`` / ``lateral`` faults
  (nobody can push a real robot from here); not with ``--secure`` yet (the access control has
  no rule for the plant's ROS keys).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from swarmrt.control.kinematics import Pose
from swarmrt.ros2 import messages as rmsg
from swarmrt.ros2.mirror import CMD_TYPES, base_frame
from swarmrt.ros2.wire import KEY_STYLES, Node, check_name
from swarmrt.runtime.zconfig import direct
from swarmrt.topology import Topology

POSE_TYPES = {"Odometry": rmsg.ODOMETRY, "PoseStamped": rmsg.POSE_STAMPED}
DEFAULT_POSE_TOPIC = "/{id}/odom"
DEFAULT_CMD_TOPIC = "/{id}/cmd_vel"
DEFAULT_WATCHDOG_S = 0.5
EXIT_NO_ODOMETRY = 3


def compose(offset: Pose, pose: Pose) -> Pose:
    """``offset ⊕ pose``: ``pose`` (in a frame placed at ``offset``) in the outer frame."""
    ox, oy, oth = offset
    x, y, th = pose
    c, s = math.cos(oth), math.sin(oth)
    return ox + c * x - s * y, oy + s * x + c * y, oth + th


def anchor(start: Pose, first: Pose) -> Pose:
    """The offset that maps ``first`` (a robot's first odometry) onto ``start``."""
    oth = start[2] - first[2]
    c, s = math.cos(oth), math.sin(oth)
    return start[0] - (c * first[0] - s * first[1]), start[1] - (s * first[0] + c * first[1]), oth


def unwrap(previous: float, angle: float) -> float:
    """``angle`` shifted by a multiple of 2π to lie within π of ``previous``."""
    return previous + math.remainder(angle - previous, 2 * math.pi)


class Ros2Plant:
    """The plant interface of :class:`swarmrt.plant.Plant` (``poses``, ``set_command``,
    ``advance``, ``disturb``, ``applied``) over ROS 2 topics; see the module docstring."""

    def __init__(self, topology: Topology, session, *, domain: int = 0, distro: str = "jazzy",
                 key_style: str = "rmw_zenoh", cmd_type: str = "TwistStamped",
                 pose_type: str = "Odometry", pose_topic: str = DEFAULT_POSE_TOPIC,
                 cmd_topic: str = DEFAULT_CMD_TOPIC, offsets: Mapping[str, Pose] | None = None,
                 anchor_start: bool = False, watchdog_s: float = DEFAULT_WATCHDOG_S,
                 clock: Callable[[], float] = time.monotonic):
        if cmd_type not in CMD_TYPES:
            raise ValueError(f"--cmd-type {cmd_type!r}: use {' or '.join(CMD_TYPES)}")
        if pose_type not in POSE_TYPES:
            raise ValueError(f"--pose-type {pose_type!r}: use {' or '.join(POSE_TYPES)}")
        if key_style not in KEY_STYLES:
            raise ValueError(f"--key-style {key_style!r}: use {' or '.join(KEY_STYLES)}")
        if not watchdog_s > 0:
            raise ValueError(f"--watchdog {watchdog_s}: must be > 0 s")
        unknown = set(offsets or {}) - set(topology.robot_ids)
        if unknown:
            raise ValueError(f"--frame-offset for {', '.join(sorted(unknown))}: no such robot")
        self.store = rmsg.typestore(distro)
        self.dt = topology.sim.dt
        self.ids = topology.robot_ids
        self.cmd_type, self.pose_type = cmd_type, POSE_TYPES[pose_type]
        self.watchdog_s = watchdog_s
        self._clock = clock
        self._start = {r.id: tuple(map(float, r.pose)) for r in topology.robots}
        self.poses: dict[str, Pose] = dict(self._start)  # type: ignore[arg-type]
        self.cmds: dict[str, tuple[float, float]] = dict.fromkeys(self.ids, (0.0, 0.0))
        self.applied: list[dict] = []  # disturbances: none on real robots
        self.offsets: dict[str, Pose] = dict(offsets or {})
        self.anchor_start = anchor_start
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[Pose, float]] = {}  # rid → (world pose, arrival)
        self._stamps: dict[str, float] = {}  # rid → header stamp of its latest odometry [s]
        self._tripped: set[str] = set()
        self._last_advance: float | None = None
        self._grace_until = -math.inf
        self._k = 0
        self.counters: dict[str, Any] = {
            "odom_received": 0, "odom_bad": 0, "cmd_vel_sent": 0, "cmd_vel_zeroed": 0,
            "plant_stalls": 0,
            "watchdog_s": watchdog_s, "watchdog": [],
        }
        for rid in self.ids:
            check_name(rid, "robot id")
        self.node = Node(session, "swarmrt_plant", self.store, domain=domain, distro=distro,
                         style=key_style)  # type: ignore[arg-type]
        self.pose_topics = {rid: pose_topic.format(id=rid) for rid in self.ids}
        self._pubs = {rid: self.node.publisher(cmd_topic.format(id=rid), CMD_TYPES[cmd_type])
                      for rid in self.ids}
        self._subs = [self.node.subscription(self.pose_topics[rid], self.pose_type,
                                             direct(self._on_pose(rid)))
                      for rid in self.ids]

    # -- odometry in (Zenoh threads) -----------------------------------------------------------

    def _on_pose(self, rid: str):
        def on_pose(sample) -> None:
            try:
                msg = rmsg.decode(self.store, sample.payload.to_bytes(), self.pose_type)
                p = msg.pose.pose if self.pose_type == rmsg.ODOMETRY else msg.pose
                q = p.orientation
                raw = (float(p.position.x), float(p.position.y),
                       rmsg.quaternion_yaw(q.x, q.y, q.z, q.w))
                stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                omega = (float(msg.twist.twist.angular.z) if self.pose_type == rmsg.ODOMETRY
                         else 0.0)
                if not all(math.isfinite(c) for c in (*raw, omega)):
                    raise ValueError("non-finite pose")
            except Exception:  # malformed CDR of any kind: counted, never fatal
                with self._lock:
                    self.counters["odom_bad"] += 1
                return
            now = self._clock()
            with self._lock:
                if rid not in self.offsets:
                    self.offsets[rid] = anchor(self._start[rid], raw) if self.anchor_start \
                        else (0.0, 0.0, 0.0)
                x, y, th = compose(self.offsets[rid], raw)
                prev = self._latest.get(rid, (self._start[rid], 0.0))[0]
                # the yaw expected from the previous one and the robot's own ω over the time
                # between the two stamps: a gap (a busy machine, lost samples) in which the robot
                # turned by more than π does not flip θ by 2π
                prev_stamp = self._stamps.get(rid)
                gap = stamp - prev_stamp if prev_stamp is not None else 0.0
                expect = prev[2] + (omega * gap if 0.0 < gap < 10.0 else 0.0)
                self._stamps[rid] = stamp
                self._latest[rid] = ((x, y, unwrap(expect, th)), now)
                self.counters["odom_received"] += 1
        return on_pose

    def wait_for_odometry(self, timeout_s: float, stop: threading.Event | None = None) -> list[str]:
        """Wait until every robot has sent odometry; the robots still silent after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            with self._lock:
                missing = [rid for rid in self.ids if rid not in self._latest]
            if not missing or time.monotonic() > deadline or (stop is not None and stop.is_set()):
                self.disturb(0)
                return missing
            time.sleep(0.02)

    # -- the plant interface -------------------------------------------------------------------

    def set_command(self, rid: str, v: float, omega: float) -> None:
        self.cmds[rid] = (v, omega)

    def advance(self) -> None:
        """Send every robot its command (zero while its odometry is stale: the watchdog)."""
        now = self._clock()
        stamp = time.time_ns()
        t = self._k * self.dt
        if self._last_advance is not None and now - self._last_advance > self.watchdog_s / 2:
            # this process itself was held up (a busy machine): the odometry that came meanwhile
            # is still queued on its way in; it gets the watchdog's time before a robot is judged
            self._grace_until = now + self.watchdog_s
            self.counters["plant_stalls"] += 1
        self._last_advance = now
        judging = now >= self._grace_until
        for rid in self.ids:
            with self._lock:
                arrived = self._latest.get(rid, (None, -math.inf))[1]
            age = now - arrived
            if age > self.watchdog_s and (judging or rid in self._tripped):
                if rid not in self._tripped:
                    self._tripped.add(rid)
                    self.counters["watchdog"].append(
                        {"t": t, "robot": rid, "what": "odom_timeout",
                         "odom_age_s": age if math.isfinite(age) else None})
                    print(f"plant: {rid}: no odometry for {age:.2f} s at t = {t:.2f} s: "
                          "cmd_vel (0, 0)", file=sys.stderr, flush=True)
                v, w = 0.0, 0.0
                self.counters["cmd_vel_zeroed"] += 1
            else:
                if rid in self._tripped:  # (odometry is fresh again)
                    self._tripped.discard(rid)
                    self.counters["watchdog"].append({"t": t, "robot": rid,
                                                      "what": "odom_back", "odom_age_s": age})
                v, w = self.cmds[rid]
            if self.cmd_type == "Twist":
                msg = rmsg.twist(self.store, v, w)
            else:
                msg = rmsg.twist_stamped(self.store, stamp, base_frame(rid), v, w)
            self._pubs[rid].publish(msg)
            self.counters["cmd_vel_sent"] += 1

    def disturb(self, k: int) -> None:
        """Tick k begins: the poses become each robot's latest odometry (no disturbances)."""
        self._k = k
        with self._lock:
            for rid, (pose, _) in self._latest.items():
                self.poses[rid] = pose

    def extra_stats(self) -> dict[str, Any]:
        with self._lock:
            return {"ros2": dict(self.counters, watchdog=list(self.counters["watchdog"]),
                                 stale=sorted(self._tripped))}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for rid, pub in self._pubs.items():
            zero = (rmsg.twist(self.store, 0.0, 0.0) if self.cmd_type == "Twist" else
                    rmsg.twist_stamped(self.store, time.time_ns(), base_frame(rid), 0.0, 0.0))
            pub.publish(zero)  # the robots stop when the run ends
            pub.undeclare()
        self.node.close()


def parse_offset(text: str) -> tuple[str, Pose]:
    """``R1=x,y,theta`` → ("R1", (x, y, θ)); ValueError with a one-line message."""
    rid, sep, rest = text.partition("=")
    try:
        vals = tuple(float(v) for v in rest.split(","))
    except ValueError:
        vals = ()
    if not sep or len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"--frame-offset {text!r}: use ID=x,y,theta (metres, radians)")
    return rid.strip(), vals  # type: ignore[return-value]


def add_ros2_plant_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--domain", type=int, default=0)
    p.add_argument("--distro", default="jazzy")
    p.add_argument("--key-style", default="rmw_zenoh")
    p.add_argument("--cmd-type", default="TwistStamped")
    p.add_argument("--pose-type", default="Odometry")
    p.add_argument("--pose-topic", default=DEFAULT_POSE_TOPIC)
    p.add_argument("--cmd-topic", default=DEFAULT_CMD_TOPIC)
    p.add_argument("--frame-offset", action="append", default=[])
    p.add_argument("--anchor", choices=["none", "start"], default="none")
    p.add_argument("--watchdog", type=float, default=DEFAULT_WATCHDOG_S)


def main(argv: list[str] | None = None) -> int:
    """The real-time plant process with :class:`Ros2Plant` (``swarmrt up --plant ros2``)."""
    from pathlib import Path

    from swarmrt.disturbance import disturbance_schedule
    from swarmrt.runtime.plant import PlantProcess, add_plant_args, check_plant_args
    from swarmrt.runtime.proc import (
        add_common_args,
        install_stop_handlers,
        watch_parent,
        zenoh_options,
    )
    from swarmrt.runtime.zconfig import open_session
    from swarmrt.topology import load_topology

    p = argparse.ArgumentParser(prog="swarmrt ros2-plant",
                                description="Drive ROS 2 robots (cmd_vel / odom) over Zenoh.")
    add_common_args(p)
    p.add_argument("--run-dir", type=Path, required=True)
    p.add_argument("--clock", choices=["lockstep", "realtime"], default="realtime")
    add_plant_args(p)
    add_ros2_plant_args(p)
    ns = p.parse_args(argv)
    check_plant_args(p, ns)
    if ns.clock != "realtime":
        print("plant: --plant ros2 runs in real time only (--clock realtime)", file=sys.stderr)
        return 2
    topo = load_topology(ns.topology, ns.overrides, faults=ns.faults)
    if disturbance_schedule(topo):
        print("plant: --plant ros2 cannot apply impulse/lateral faults to real robots",
              file=sys.stderr)
        return 2
    zopts = zenoh_options(ns)
    stop = threading.Event()
    install_stop_handlers(stop)
    watch_parent(stop)
    session = open_session(zopts)
    try:
        try:
            plant = Ros2Plant(topo, session, domain=ns.domain, distro=ns.distro,
                              key_style=ns.key_style, cmd_type=ns.cmd_type,
                              pose_type=ns.pose_type, pose_topic=ns.pose_topic,
                              cmd_topic=ns.cmd_topic,
                              offsets=dict(parse_offset(o) for o in ns.frame_offset),
                              anchor_start=ns.anchor == "start", watchdog_s=ns.watchdog)
        except ValueError as exc:
            print(f"plant: {exc}", file=sys.stderr)
            return 2
        try:
            missing = plant.wait_for_odometry(ns.start_timeout, stop)
            if missing and not stop.is_set():
                where = ", ".join(plant.pose_topics[r] for r in missing)
                print(f"plant: no odometry from {', '.join(missing)} after "
                      f"{ns.start_timeout:g} s on {where}", file=sys.stderr, flush=True)
                return EXIT_NO_ODOMETRY
            print("plant: odometry of every robot in", flush=True)
            proc = PlantProcess(topo, ns.run_id, ns.run_dir, zopts, "realtime", ns.start_timeout,
                                stop, base_dir=Path(ns.topology).resolve().parent, plant=plant,
                                membership=ns.membership, stall_timeout=ns.stall_timeout)
            return proc.run()
        finally:
            plant.close()
    finally:
        session.close()


if __name__ == "__main__":
    sys.exit(main())

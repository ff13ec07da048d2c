"""A fake ROS 2 robot for tests/test_ros2_plant.py, in plain zenoh-python + rosbags (no swarmrt
ROS code): it integrates the unicycle (Euler, over the wall time that passed) at 100 Hz with its
latest ``/<id>/cmd_vel``
(geometry_msgs/TwistStamped) and publishes ``/<id>/odom`` (nav_msgs/Odometry) after every step,
with rmw_zenoh's keys and 33-byte attachment written out here from docs/design.md.

``python -m tests.ros2_fake_robot --connect EP --robot R1 --pose X Y THETA``; prints
``fake robot R1 ready`` once subscribed, and its counters when it ends (SIGTERM, or end of input).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import struct
import sys
import threading
import time

import numpy as np
from rosbags.typesys import Stores, get_typestore

from swarmrt.runtime.zconfig import ZenohOptions, open_session

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types


def key(rid: str, leaf: str, typename: str) -> str:
    pkg, _, name = typename.split("/")
    return f"0/{rid}/{leaf}/{pkg}::msg::dds_::{name}_/{STORE.hash_rihs01(typename)}"


def odometry(stamp_ns: int, rid: str, x: float, y: float, th: float, v: float, w: float):
    sec, ns = divmod(stamp_ns, 10**9)
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns),
                                   frame_id=f"{rid}/odom")
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(th / 2),
                                                      w=math.cos(th / 2)))
    vec = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](linear=vec(x=v, y=0.0, z=0.0),
                                         angular=vec(x=0.0, y=0.0, z=w))
    return T["nav_msgs/msg/Odometry"](
        header=hdr, child_frame_id=f"{rid}/base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--connect", required=True)
    p.add_argument("--robot", required=True)
    p.add_argument("--pose", type=float, nargs=3, required=True)
    p.add_argument("--rate", type=float, default=100.0)
    ns = p.parse_args()
    rid, dt = ns.robot, 1.0 / ns.rate
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    lock = threading.Lock()
    cmd = [0.0, 0.0]
    counts = {"cmd_vel": 0, "cmd_vel_zero": 0, "odom": 0}
    gid = os.urandom(16)

    def on_cmd(sample) -> None:
        msg = STORE.deserialize_cdr(sample.payload.to_bytes(), "geometry_msgs/msg/TwistStamped")
        with lock:
            cmd[:] = [msg.twist.linear.x, msg.twist.angular.z]
            counts["cmd_vel"] += 1
            counts["cmd_vel_zero"] += cmd == [0.0, 0.0]

    session = open_session(ZenohOptions(connect=(ns.connect,)))
    sub = session.declare_subscriber(key(rid, "cmd_vel", "geometry_msgs/msg/TwistStamped"), on_cmd)
    pub = session.declare_publisher(key(rid, "odom", "nav_msgs/msg/Odometry"))
    print(f"fake robot {rid} ready", flush=True)
    x, y, th = ns.pose
    seq = 0
    next_at = last = time.perf_counter()
    try:
        while not stop.is_set():
            with lock:
                v, w = cmd
            # a robot moves in wall time: integrate over the time that really passed (a step
            # of a busy machine can be late; capped, as a robot's motor controller would stop)
            now_s = time.perf_counter()
            h, last = min(now_s - last, 0.1), now_s
            x, y, th = x + v * math.cos(th) * h, y + v * math.sin(th) * h, th + w * h
            seq += 1
            now = time.time_ns()
            data = bytes(STORE.serialize_cdr(odometry(now, rid, x, y, th, v, w),
                                             "nav_msgs/msg/Odometry"))
            pub.put(data, attachment=struct.pack("<qqB", seq, now, 16) + gid)
            counts["odom"] += 1
            next_at += dt
            delay = next_at - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            else:
                next_at = time.perf_counter()  # late: no catching up in a burst
    finally:
        sub.undeclare()
        pub.undeclare()
        session.close()
        print(f"fake robot {rid}: {counts}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

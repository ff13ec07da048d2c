"""ROS 2 messages of the swarm, built and serialized by rosbags (no hand-written CDR).

Why rosbags: it is a maintained, pure-Python library that ships the message definitions of
each ROS 2 distribution (``Stores.ROS2_JAZZY``, ``Stores.ROS2_HUMBLE``) in a *typestore*, and
the typestore does all three things the wire needs — CDR serialization
(:meth:`Typestore.serialize_cdr`), the REP-2016 type hash (``hash_rihs01``, the ``RIHS01_…``
part of rmw_zenoh's key expressions) and the concatenated ``.msg`` text of a type with its
dependencies (``generate_msgdef(…, ros_version=2)``, the ``ros2msg`` schema of MCAP files).
pycdr2 (CycloneDDS's IDL part) needs every type written out as a Python class, and
zenoh-ros-type ships a fixed subset without hashes; both are used only by the tests, as the
independent decoder.

Conventions: poses are planar ``(x, y, θ)``; yaw θ becomes the quaternion (0, 0, sin θ/2,
cos θ/2); a unicycle command ``(v, ω)`` is ``linear.x = v``, ``angular.z = ω``. Stamps are
integer nanoseconds (``builtin_interfaces/Time``: ``sec = ns // 10⁹``, ``nanosec = ns % 10⁹``).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

DISTROS = {"jazzy": Stores.ROS2_JAZZY, "humble": Stores.ROS2_HUMBLE}
NS_PER_S = 1_000_000_000

ODOMETRY = "nav_msgs/msg/Odometry"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
TWIST = "geometry_msgs/msg/Twist"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
CLOCK = "rosgraph_msgs/msg/Clock"
STRING = "std_msgs/msg/String"


@functools.lru_cache(maxsize=4)
def typestore(distro: str = "jazzy"):
    """The rosbags typestore of ROS 2 ``distro`` (``jazzy`` or ``humble``)."""
    try:
        return get_typestore(DISTROS[distro])
    except KeyError:
        raise ValueError(f"ROS 2 distro {distro!r}: use {' or '.join(DISTROS)}") from None


def _t(store, name: str):
    return store.types[name]


def time_msg(store, stamp_ns: int):
    """``builtin_interfaces/msg/Time`` of ``stamp_ns`` (ns since the epoch, or sim time)."""
    sec, nanosec = divmod(int(stamp_ns), NS_PER_S)
    return _t(store, "builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(store, stamp_ns: int, frame_id: str):
    return _t(store, "std_msgs/msg/Header")(stamp=time_msg(store, stamp_ns), frame_id=frame_id)


def yaw_quaternion(theta: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``theta`` about z."""
    return 0.0, 0.0, math.sin(theta / 2.0), math.cos(theta / 2.0)


def quaternion_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rotation about z) of a quaternion, in (−π, π]."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _vector3(store, x: float = 0.0, y: float = 0.0, z: float = 0.0):
    return _t(store, "geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def _quaternion(store, theta: float):
    qx, qy, qz, qw = yaw_quaternion(theta)
    return _t(store, "geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw)


def _pose(store, x: float, y: float, theta: float):
    point = _t(store, "geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0)
    return _t(store, "geometry_msgs/msg/Pose")(position=point,
                                               orientation=_quaternion(store, theta))


def twist(store, v: float, omega: float):
    """``geometry_msgs/msg/Twist`` of a unicycle command (v, ω)."""
    return _t(store, TWIST)(linear=_vector3(store, v), angular=_vector3(store, z=omega))


def twist_stamped(store, stamp_ns: int, frame_id: str, v: float, omega: float):
    return _t(store, TWIST_STAMPED)(header=header(store, stamp_ns, frame_id),
                                    twist=twist(store, v, omega))


def odometry(store, stamp_ns: int, frame_id: str, child_frame_id: str, x: float, y: float,
             theta: float, v: float, omega: float):
    """``nav_msgs/msg/Odometry``: pose in ``frame_id``, twist (v, ω) in ``child_frame_id``;
    covariances zero (unknown)."""
    zeros = np.zeros(36, dtype=np.float64)
    pose = _t(store, "geometry_msgs/msg/PoseWithCovariance")(pose=_pose(store, x, y, theta),
                                                             covariance=zeros)
    tw = _t(store, "geometry_msgs/msg/TwistWithCovariance")(twist=twist(store, v, omega),
                                                            covariance=zeros.copy())
    return _t(store, ODOMETRY)(header=header(store, stamp_ns, frame_id),
                               child_frame_id=child_frame_id, pose=pose, twist=tw)


def pose_stamped(store, stamp_ns: int, frame_id: str, x: float, y: float, theta: float):
    return _t(store, POSE_STAMPED)(header=header(store, stamp_ns, frame_id),
                                   pose=_pose(store, x, y, theta))


def tf_message(store, stamp_ns: int, parent_frame: str,
               frames: Mapping[str, tuple[float, float, float]]):
    """``tf2_msgs/msg/TFMessage``: one transform ``parent_frame`` → child per entry of
    ``frames`` (child frame → (x, y, θ)), in the mapping's order."""
    ts = _t(store, "geometry_msgs/msg/TransformStamped")
    tr = _t(store, "geometry_msgs/msg/Transform")
    out = [ts(header=header(store, stamp_ns, parent_frame), child_frame_id=child,
              transform=tr(translation=_vector3(store, x, y), rotation=_quaternion(store, th)))
           for child, (x, y, th) in frames.items()]
    return _t(store, TF_MESSAGE)(transforms=out)


def clock(store, stamp_ns: int):
    """``rosgraph_msgs/msg/Clock`` (``/clock``, sim time)."""
    return _t(store, CLOCK)(clock=time_msg(store, stamp_ns))


def string(store, text: str):
    return _t(store, STRING)(data=text)


def type_name(msg: Any) -> str:
    """The ROS 2 type name of a message, e.g. ``nav_msgs/msg/Odometry``."""
    return msg.__msgtype__


def cdr(store, msg: Any) -> bytes:
    """``msg`` serialized as CDR, little endian, with its 4-byte encapsulation header (what
    rmw implementations put on the wire and rosbag2 stores)."""
    return bytes(store.serialize_cdr(msg, type_name(msg), little_endian=True))


def decode(store, data: bytes | bytearray | memoryview, typename: str) -> Any:
    """The message of type ``typename`` in CDR ``data`` (raises on malformed data)."""
    return store.deserialize_cdr(bytes(data), typename)


def type_hash(store, typename: str) -> str:
    """REP-2016 type hash of ``typename``: ``RIHS01_<64 hex>`` (rosbags' own computation)."""
    return store.hash_rihs01(typename)


def msgdef(store, typename: str) -> str:
    """The ``.msg`` text of ``typename`` followed by each dependency (``====…`` + ``MSG: pkg/Type``
    separators): MCAP's ``ros2msg`` schema encoding, as rosbag2 writes it."""
    text, _md5 = store.generate_msgdef(typename, ros_version=2)
    return text


def dds_type_name(typename: str) -> str:
    """The DDS name of a ROS 2 type (rmw_zenoh's keys and tokens carry it):
    ``nav_msgs/msg/Odometry`` → ``nav_msgs::msg::dds_::Odometry_``."""
    pkg, kind, name = typename.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"

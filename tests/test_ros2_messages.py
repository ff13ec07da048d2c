"""swarmrt.ros2.messages: rosbags builds and serializes; pycdr2 (tests/ros2_idl.py) is the
independent referee — every message decodes to the values put in, bit for bit, and pycdr2's own
serialization of what it read is byte-identical to rosbags'."""

from __future__ import annotations

import math
import re
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmrt.ros2 import messages as m
from tests import ros2_idl

# ros2/rmw_zenoh docs/design.md, "Topic and Service name mapping to Zenoh key expressions":
# 0/chatter/std_msgs::msg::dds_::String_/RIHS01_df668c74…
DESIGN_DOC_STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"

TYPES = [m.ODOMETRY, m.TWIST_STAMPED, m.TWIST, m.POSE_STAMPED, m.TF_MESSAGE, m.CLOCK, m.STRING]


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


@pytest.mark.parametrize("distro", ["jazzy", "humble"])
def test_type_hashes_are_rosbags_rihs01(distro):
    store = m.typestore(distro)
    for t in TYPES:
        h = m.type_hash(store, t)
        assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", h), h
        assert h == store.hash_rihs01(t)
    assert len({m.type_hash(store, t) for t in TYPES}) == len(TYPES)


def test_string_hash_is_the_design_documents():
    assert m.type_hash(m.typestore("jazzy"), m.STRING) == DESIGN_DOC_STRING_HASH


def test_unknown_distro_is_one_line_error():
    with pytest.raises(ValueError, match=r"^ROS 2 distro 'iron': use jazzy or humble$"):
        m.typestore("iron")


def test_dds_type_name():
    assert m.dds_type_name(m.STRING) == "std_msgs::msg::dds_::String_"
    assert m.dds_type_name(m.ODOMETRY) == "nav_msgs::msg::dds_::Odometry_"


def test_msgdef_is_ros2msg_with_dependencies():
    text = m.msgdef(m.typestore(), m.TWIST_STAMPED)
    assert text.startswith("std_msgs/Header header\ngeometry_msgs/Twist twist\n")
    sep = "=" * 80 + "\nMSG: "
    deps = [block.split("\n", 1)[0] for block in text.split(sep)[1:]]
    assert deps == ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Twist",
                    "geometry_msgs/Vector3"]
    assert "float64 x\n" in text and "uint32 nanosec\n" in text
    assert m.msgdef(m.typestore(), m.STRING) == "string data\n"


def _check_time(t, stamp_ns):
    assert (t.sec, t.nanosec) == divmod(stamp_ns, 10**9)


def _check_pose(p, x, y, theta):
    assert bits(p.position.x) == bits(x) and bits(p.position.y) == bits(y)
    assert bits(p.position.z) == bits(0.0)
    q = p.orientation
    assert [bits(c) for c in (q.x, q.y, q.z, q.w)] == [
        bits(0.0), bits(0.0), bits(math.sin(theta / 2)), bits(math.cos(theta / 2))]


def _both(store, msg):
    """The CDR of ``msg``, pycdr2's reading of it, and pycdr2's re-serialization (must be equal)."""
    data = m.cdr(store, msg)
    assert data[:4] == b"\x00\x01\x00\x00"  # CDR, little endian
    theirs = ros2_idl.decode(m.type_name(msg), data)
    assert theirs.serialize() == data, m.type_name(msg)
    assert m.cdr(store, m.decode(store, data, m.type_name(msg))) == data
    return data, theirs


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
stamps = st.integers(min_value=0, max_value=2**31 * 10**9 - 1)
frames = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_/0123456789", min_size=0, max_size=20)


@settings(max_examples=60, deadline=None)
@given(stamps, frames, frames, finite, finite, finite, finite, finite)
def test_odometry_round_trip(stamp, frame, child, x, y, theta, v, omega):
    store = m.typestore()
    _, o = _both(store, m.odometry(store, stamp, frame, child, x, y, theta, v, omega))
    _check_time(o.header.stamp, stamp)
    assert (o.header.frame_id, o.child_frame_id) == (frame, child)
    _check_pose(o.pose.pose, x, y, theta)
    tw = o.twist.twist
    assert [bits(c) for c in (tw.linear.x, tw.linear.y, tw.linear.z)] == [bits(v), bits(0.0),
                                                                          bits(0.0)]
    assert [bits(c) for c in (tw.angular.x, tw.angular.y, tw.angular.z)] == [
        bits(0.0), bits(0.0), bits(omega)]
    assert list(o.pose.covariance) == [0.0] * 36 and list(o.twist.covariance) == [0.0] * 36


@settings(max_examples=40, deadline=None)
@given(stamps, frames, finite, finite)
def test_twist_round_trip(stamp, frame, v, omega):
    store = m.typestore()
    _, ts = _both(store, m.twist_stamped(store, stamp, frame, v, omega))
    _check_time(ts.header.stamp, stamp)
    assert ts.header.frame_id == frame
    assert bits(ts.twist.linear.x) == bits(v) and bits(ts.twist.angular.z) == bits(omega)
    _, t = _both(store, m.twist(store, v, omega))
    assert bits(t.linear.x) == bits(v) and bits(t.angular.z) == bits(omega)
    assert len(m.cdr(store, m.twist(store, v, omega))) == 4 + 48


@settings(max_examples=40, deadline=None)
@given(stamps, frames, finite, finite, finite)
def test_pose_stamped_round_trip(stamp, frame, x, y, theta):
    store = m.typestore()
    _, p = _both(store, m.pose_stamped(store, stamp, frame, x, y, theta))
    _check_time(p.header.stamp, stamp)
    _check_pose(p.pose, x, y, theta)


@settings(max_examples=30, deadline=None)
@given(stamps, st.dictionaries(st.text(alphabet="R0123456789/_abc", min_size=1, max_size=12),
                               st.tuples(finite, finite, finite), max_size=6))
def test_tf_round_trip(stamp, frames_):
    store = m.typestore()
    _, tf = _both(store, m.tf_message(store, stamp, "world", frames_))
    assert [t.child_frame_id for t in tf.transforms] == list(frames_)
    for t, (x, y, th) in zip(tf.transforms, frames_.values(), strict=True):
        _check_time(t.header.stamp, stamp)
        assert t.header.frame_id == "world"
        tr = t.transform
        assert bits(tr.translation.x) == bits(x) and bits(tr.translation.y) == bits(y)
        assert bits(tr.rotation.z) == bits(math.sin(th / 2))
        assert bits(tr.rotation.w) == bits(math.cos(th / 2))


@given(stamps, st.text(max_size=50))
def test_clock_and_string_round_trip(stamp, text):
    store = m.typestore("humble")
    _, c = _both(store, m.clock(store, stamp))
    _check_time(c.clock, stamp)
    _, s = _both(store, m.string(store, text))
    assert s.data == text


def test_jazzy_and_humble_serialize_alike():
    j, h = m.typestore("jazzy"), m.typestore("humble")
    for build in (lambda s: m.odometry(s, 10**9 + 5, "world", "R1/base_link", 1.5, -2.0, 3.0,
                                       0.5, -0.25),
                  lambda s: m.twist_stamped(s, 42, "R1/base_link", 1.0, 2.0),
                  lambda s: m.tf_message(s, 7, "world", {"R0": (1.0, 2.0, 0.3)})):
        assert m.cdr(j, build(j)) == m.cdr(h, build(h))


@given(st.floats(min_value=-3.14159, max_value=3.14159))
def test_yaw_quaternion_round_trip(theta):
    assert m.quaternion_yaw(*m.yaw_quaternion(theta)) == pytest.approx(theta, abs=1e-12)

"""ROS 2 over Zenoh, the mirror (issue 21): keys, tokens and attachments as rmw_zenoh's
docs/design.md states them, and `swarmrt up --ros2 mirror` seen by a plain zenoh-python
subscriber, decoded by rosbags and, independently, by pycdr2."""

from __future__ import annotations

import csv
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import pytest

from swarmrt.ros2 import messages as m
from swarmrt.ros2 import wire
from swarmrt.ros2.mirror import MirrorOptions, all_topics, base_frame
from swarmrt.runtime.zconfig import ZenohOptions, open_session
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests import ros2_idl
from tests.proctools import descendants, kill_all, run_processes, wait_gone
from tests.test_hostile import router  # noqa: F401  (the fixture: a router of the test's own)
from tests.test_secure import certs, sim_csv  # noqa: F401  (fixtures: the run's CA, sim record)

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
# ros2/rmw_zenoh docs/design.md (the examples of demo_nodes_cpp)
DESIGN_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
DESIGN_CHATTER = f"0/chatter/std_msgs::msg::dds_::String_/{DESIGN_HASH}"
DESIGN_ROBOT1 = f"0/robot1/chatter/std_msgs::msg::dds_::String_/{DESIGN_HASH}"
DESIGN_LISTENER = "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
DESIGN_TALKER_PUB = ("@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
                     f"std_msgs::msg::dds_::String_/{DESIGN_HASH}/::,7:,:,:,,")
DESIGN_LISTENER_SUB = ("@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
                       f"std_msgs::msg::dds_::String_/{DESIGN_HASH}/::,10:,:,:,,")


def bits(x: float) -> bytes:
    return struct.pack("<d", x)


# -- keys, tokens, attachments (no processes) ------------------------------------------------------


def test_design_document_examples():
    store = m.typestore("jazzy")
    assert wire.topic_key(store, "chatter", m.STRING) == DESIGN_CHATTER
    assert wire.topic_key(store, "/robot1/chatter", m.STRING) == DESIGN_ROBOT1
    assert wire.node_token(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener") == DESIGN_LISTENER
    assert wire.entity_token("MP", 2, "8b20917502ee955ac4476e0266340d5c", 0, 10, "talker",
                             "/chatter", m.dds_type_name(m.STRING),
                             m.type_hash(store, m.STRING), "::,7:,:,:,,") == DESIGN_TALKER_PUB
    assert wire.entity_token("MS", 2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, 10, "listener",
                             "chatter", m.dds_type_name(m.STRING),
                             m.type_hash(store, m.STRING)) == DESIGN_LISTENER_SUB


@pytest.mark.parametrize("typename", [m.ODOMETRY, m.TWIST_STAMPED, m.TWIST, m.TF_MESSAGE,
                                      m.CLOCK])
def test_keys_jazzy_humble_ros2dds(typename):
    jazzy, humble = m.typestore("jazzy"), m.typestore("humble")
    dds = m.dds_type_name(typename)
    rihs = jazzy.hash_rihs01(typename)  # rosbags' own RIHS01 function
    assert wire.topic_key(jazzy, "/R1/x", typename) == f"0/R1/x/{dds}/{rihs}"
    assert wire.topic_key(jazzy, "/R1/x", typename, domain=42) == f"42/R1/x/{dds}/{rihs}"
    assert (wire.topic_key(humble, "/R1/x", typename, distro="humble")
            == f"0/R1/x/{dds}/TypeHashNotSupported")
    assert wire.topic_key(jazzy, "/R1/x", typename, style="ros2dds") == "R1/x"
    assert (wire.topic_key(humble, "/R1/x", typename, distro="humble", domain=3, style="ros2dds")
            == "R1/x")


def test_cmd_vel_key_names_its_type():
    store = m.typestore()
    assert wire.topic_key(store, "/R1/cmd_vel", m.TWIST_STAMPED) == (
        "0/R1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/"
        + store.hash_rihs01("geometry_msgs/msg/TwistStamped"))


def test_bad_names_and_options_are_one_line_errors():
    store = m.typestore()
    with pytest.raises(ValueError, match="not a valid ROS 2 name token"):
        wire.topic_key(store, "/R-1/odom", m.ODOMETRY)
    with pytest.raises(ValueError, match="key style 'dds'"):
        wire.topic_key(store, "/R1/odom", m.ODOMETRY, style="dds")  # type: ignore[arg-type]
    for bad, msg in ((MirrorOptions(cmd_type="Pose"), "--cmd-type 'Pose'"),
                     (MirrorOptions(domain=300), "--domain 300"),
                     (MirrorOptions(key_style="x"), "--key-style 'x'"),
                     (MirrorOptions(distro="rolling"), "distro 'rolling'")):
        with pytest.raises(ValueError, match=msg):
            bad.check()


def test_attachment_layout():
    gid = bytes(range(16))
    att = wire.attachment(7, 1_700_000_000_123_456_789, gid)
    assert len(att) == wire.ATTACHMENT_LEN == 33
    assert att[:8] == (7).to_bytes(8, "little")
    assert att[8:16] == (1_700_000_000_123_456_789).to_bytes(8, "little")
    assert att[16] == 16 and att[17:] == gid
    assert wire.parse_attachment(att) == (7, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError):
        wire.parse_attachment(att[:-1])
    assert len(wire.gid_of(DESIGN_TALKER_PUB)) == 16
    assert wire.gid_of(DESIGN_TALKER_PUB) != wire.gid_of(DESIGN_LISTENER_SUB)


def test_mirror_topics():
    topo = load_topology(TRIANGLE)
    full = [t for t, _ in all_topics(topo, MirrorOptions())]
    assert full == ["/R0/odom", "/R0/cmd_vel", *(f"/R{i}/{leaf}" for i in (1, 2, 3)
                    for leaf in ("odom", "cmd_vel", "leader_estimate")), "/tf", "/clock"]
    types = dict(all_topics(topo, MirrorOptions(cmd_type="Twist")))
    assert types["/R1/cmd_vel"] == m.TWIST and types["/R1/odom"] == m.ODOMETRY
    # beside a ROS 2 plant, odom and cmd_vel belong to the robots and the plant
    assert [t for t, _ in all_topics(topo, MirrorOptions(robot_topics=False))] == [
        "/R1/leader_estimate", "/R2/leader_estimate", "/R3/leader_estimate", "/tf", "/clock"]


class _Rec:
    def __init__(self) -> None:
        self.msgs: list = []
        self.seq = 0

    def publish(self, msg) -> None:
        self.msgs.append(msg)

    def undeclare(self) -> None:
        pass


def _sample(key: str, data: bytes):
    return SimpleNamespace(key_expr=key, payload=SimpleNamespace(to_bytes=lambda: data))


def test_mirror_rules_without_a_bus():
    """What the mirror makes of each message: /tf once every pose of a tick is in, odometry
    joined with the command of its tick (inferred when it never comes), duplicates and forgeries
    dropped, leader_estimate from the est_* diagnostics."""
    from swarmrt import keys, messages
    from swarmrt.ros2.mirror import Mirror

    topo = load_topology(TRIANGLE, ["sim.duration=0.05"])
    session = open_session(ZenohOptions(mode="peer"))  # nothing else on it: no traffic
    try:
        mirror = Mirror(session, "u", topo, MirrorOptions())
        rec = {t: _Rec() for t in mirror.pubs}
        mirror.pubs = rec  # type: ignore[assignment]
        ids = topo.robot_ids

        def clock(k, live):
            mirror._on_clock(_sample(keys.clock("u"), messages.encode(
                {"v": 1, "kind": "clock", "k": k, "t": k * 0.01, "live": live})))

        def pose(rid, k, p, key_rid=None):
            mirror._on_pose(_sample(keys.pose("u", key_rid or rid), messages.pose(rid, k, 0.0, p)))

        def cmd(rid, k, u, diag=None):
            mirror._on_cmd(_sample(keys.cmd("u", rid), messages.cmd(rid, k, u, diag or {})))

        clock(0, ids)
        for i, rid in enumerate(ids[:3]):
            pose(rid, 0, (float(i), 0.0, 0.0))
        assert rec["/tf"].msgs == []  # R3's pose of tick 0 is not in yet
        pose("R3", 0, (3.0, 0.0, 0.0))
        pose("R3", 0, (9.0, 9.0, 9.0))  # a repeat of tick 0: mirrored once
        pose("R2", 1, (9.0, 9.0, 9.0), key_rid="R1")  # R2's pose on R1's key
        mirror._on_cmd(_sample(keys.cmd("u", "R1"), b"\xc1garbage"))
        assert mirror.counters["dropped_bad"] == 2
        (tf,) = rec["/tf"].msgs
        assert [t.transform.translation.x for t in tf.transforms] == [0.0, 1.0, 2.0, 3.0]
        est = {"est_x": 1.0, "est_y": 2.0, "est_theta": 0.5, "est_v": 3.0, "est_omega": -1.0}
        assert rec["/R1/odom"].msgs == []  # waits for R1's command of tick 0
        cmd("R1", 0, (0.5, 0.25), est)
        cmd("R1", 0, (9.0, 9.0), est)  # a second command of tick 0: the first one counts
        (odom,) = rec["/R1/odom"].msgs
        assert (odom.pose.pose.position.x, odom.twist.twist.linear.x,
                odom.twist.twist.angular.z) == (1.0, 0.5, 0.25)
        assert [c.twist.linear.x for c in rec["/R1/cmd_vel"].msgs] == [0.5]
        (le,) = rec["/R1/leader_estimate"].msgs
        assert (le.pose.pose.position.y, le.twist.twist.linear.x) == (2.0, 3.0)
        cmd("R0", 0, (1.0, 0.0), {"S": 0.1})  # the leader: no estimate of itself
        assert "/R0/leader_estimate" not in rec
        # R3 answers tick 0, is live at 1 without answering, is gone from tick 2
        cmd("R3", 0, (1.0, 0.5))
        clock(1, ids)
        clock(2, ids[:3])
        for k in (1, 2, 3, 4):
            pose("R3", k, (3.0 + k, 0.0, 0.0))
        twists = [(o.twist.twist.linear.x, o.twist.twist.angular.z)
                  for o in rec["/R3/odom"].msgs]
        assert twists == [(1.0, 0.5), (1.0, 0.5), (0.0, 0.0)]  # ticks 0, 1 (held), 2 (gone)
        assert mirror.counters["odom_twist_inferred"] == 2
        mirror.close()  # the rest goes out at the end: R3's ticks 3 and 4, R2's tick 0
        assert len(rec["/R3/odom"].msgs) == 5 and len(rec["/R2/odom"].msgs) == 1
        assert mirror.counters["odom_twist_inferred"] == 5
    finally:
        session.close()


def test_access_control_gives_the_mirror_its_ros_keys_only():
    from swarmrt.runtime.acl import run_access_control

    acl = run_access_control(load_topology(TRIANGLE), "demo")
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))  # Zenoh refuses an ACL with a repeated rule id
    (policy,) = [p for p in acl["policies"] if p["subjects"] == ["s-ros2"]]
    rules = {r["id"]: r for r in acl["rules"] if r["id"] in policy["rules"]}
    puts = {k for r in rules.values() if "put" in r["messages"] and r["flows"] == ["ingress"]
            for k in r["key_exprs"]}
    assert "*/R1/odom/*/*" in puts and "R1/odom" in puts and "*/tf/*/*" in puts
    assert "@ros2_lv/**" in puts
    assert not any(k.startswith("swarmrt/") for k in puts)  # never a swarmrt key


@pytest.mark.parametrize("distro,style", [("jazzy", "rmw_zenoh"), ("humble", "rmw_zenoh"),
                                          ("jazzy", "ros2dds")])
def test_node_puts_as_its_style_says(distro, style):
    """On one session (Zenoh delivers locally): rmw_zenoh style — the topic's key, 33-byte
    attachments numbered 1, 2, …, a node token and a publisher token, gone when the node closes;
    ros2dds — the bare topic, no attachment, no token."""
    store = m.typestore(distro)
    session = open_session(ZenohOptions(mode="peer"))
    got: list = []
    try:
        node = wire.Node(session, "probe", store, distro=distro, style=style)  # type: ignore[arg-type]
        key = wire.topic_key(store, "/R1/odom", m.ODOMETRY, distro=distro, style=style)  # type: ignore[arg-type]
        sub = session.declare_subscriber(key, lambda s: got.append(
            (s.payload.to_bytes(), None if s.attachment is None else s.attachment.to_bytes())))
        pub = node.publisher("/R1/odom", m.ODOMETRY)
        msg = m.odometry(store, 5, "world", "R1/base_link", 1.0, 2.0, 3.0, 4.0, 5.0)
        pub.publish(msg)
        pub.publish(msg)
        time.sleep(0.3)

        def graph():
            return sorted(str(r.ok.key_expr) for r in
                          session.liveliness().get("@ros2_lv/**", timeout=1.0) if r.ok)

        tokens = graph()
        sub.undeclare()
        pub.undeclare()
        node.close()
        time.sleep(0.2)
        assert graph() == []
    finally:
        session.close()
    assert [data for data, _ in got] == [m.cdr(store, msg)] * 2
    if style == "ros2dds":
        assert key == "R1/odom" and [a for _, a in got] == [None, None] and tokens == []
        return
    assert [wire.parse_attachment(a)[0] for _, a in got] == [1, 2]
    zid = str(session.info.zid())
    hash_ = "TypeHashNotSupported" if distro == "humble" else m.type_hash(store, m.ODOMETRY)
    assert key.endswith("/" + hash_)
    assert tokens == [wire.node_token(0, zid, 0, "probe"),
                      wire.entity_token("MP", 0, zid, 0, 1, "probe", "/R1/odom",
                                        "nav_msgs::msg::dds_::Odometry_", hash_)]


# -- swarmrt up --ros2 mirror ----------------------------------------------------------------------


class Tap:
    """A plain zenoh-python subscriber on every key of domain 0 and every graph token."""

    def __init__(self, session):
        self.lock = threading.Lock()
        self.samples: dict[str, list[tuple[bytes, bytes | None]]] = defaultdict(list)
        self.tokens: dict[str, list[str]] = defaultdict(list)  # key → ["PUT", "DELETE", …]
        self.subs = [session.declare_subscriber("0/**", self._on_sample),
                     session.liveliness().declare_subscriber("@ros2_lv/0/**", self._on_token,
                                                             history=True)]

    def _on_sample(self, sample) -> None:
        att = sample.attachment
        with self.lock:
            self.samples[str(sample.key_expr)].append(
                (sample.payload.to_bytes(), None if att is None else att.to_bytes()))

    def _on_token(self, sample) -> None:
        with self.lock:
            self.tokens[str(sample.key_expr)].append(str(sample.kind).rsplit(".", 1)[-1])

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()


def _rows(path: Path) -> list[dict[str, float]]:
    with path.open() as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _check_time(stamp, ns: int) -> None:
    assert (stamp.sec, stamp.nanosec) == divmod(ns, 10**9)


def _check_pose(position, orientation, x: float, y: float, th: float) -> None:
    assert [bits(position.x), bits(position.y)] == [bits(x), bits(y)]
    assert [bits(orientation.z), bits(orientation.w)] == [bits(math.sin(th / 2)),
                                                          bits(math.cos(th / 2))]


@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_up_ros2_mirror_lockstep(tmp_path, router):  # noqa: F811
    duration = 2.0
    topo = load_topology(TRIANGLE, [f"sim.duration={duration}"])
    run_id = f"t-ros2-{os.getpid()}"
    run_dir = tmp_path / "up"
    store = m.typestore("jazzy")
    opts = MirrorOptions()
    session = open_session(ZenohOptions(connect=(router,)))
    tap = Tap(session)
    time.sleep(0.5)  # the tap's subscriptions reach the router before the run starts
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(run_dir),
         "--run-id", run_id, "--duration", str(duration), "--connect", router, "--no-progress",
         "--ros2", "mirror"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    children: list[int] = []
    during: set[str] = set()
    try:
        deadline = time.monotonic() + 300
        while up.poll() is None and time.monotonic() < deadline:
            children = sorted({*children, *(p.pid for p in descendants(up.pid))})
            with tap.lock:
                if tap.samples:  # the run is under way: the graph as a late joiner sees it
                    break
            time.sleep(0.05)
        during = {str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**",
                                                                        timeout=5.0) if r.ok}
        out, err = up.communicate(timeout=300)
        time.sleep(1.5)  # token deletions travel
        after = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**",
                                                                       timeout=2.0) if r.ok]
        tap.close()
    finally:
        session.close()
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait(timeout=10)
        kill_all([p.pid for p in run_processes(run_id)])
    assert up.returncode == 0, (out, err)
    assert wait_gone(children, 5.0) == []
    assert not run_processes(run_id)

    # the graph: one node and one publisher token per topic, present during the run, gone after
    topics = all_topics(topo, opts)
    node_tokens = [t for t in tap.tokens if "/NN/" in t]
    assert len(node_tokens) == 1, node_tokens
    zid = node_tokens[0].split("/")[2]
    assert node_tokens[0] == wire.node_token(0, zid, 0, "swarmrt_mirror")
    expected_tokens = {node_tokens[0]} | {
        wire.entity_token("MP", 0, zid, 0, i, "swarmrt_mirror", topic, m.dds_type_name(tn),
                          m.type_hash(store, tn))
        for i, (topic, tn) in enumerate(topics, start=1)}
    assert set(tap.tokens) == expected_tokens
    assert during == expected_tokens
    assert after == []
    assert all(ev == ["PUT", "DELETE"] for ev in tap.tokens.values()), dict(tap.tokens)

    # the samples: exactly ticks + 1 per topic, on the topic's key
    n = topo.ticks + 1
    keyed = {wire.topic_key(store, topic, tn): (topic, tn) for topic, tn in topics}
    assert set(tap.samples) == set(keyed)
    gids = set()
    for key, got in tap.samples.items():
        assert len(got) == n, (key, len(got))
        atts = [wire.parse_attachment(a) for _, a in got]  # every one 33 bytes
        assert [s for s, _, _ in atts] == list(range(1, n + 1)), key
        assert len({g for _, _, g in atts}) == 1, key
        gids.add(atts[0][2])
    assert len(gids) == len(keyed)  # one GID per publisher

    # each sample decodes (rosbags and pycdr2) to row k of timeseries.csv, bit for bit
    rows = _rows(run_dir / "timeseries.csv")
    assert len(rows) == n
    dt_ns = round(topo.sim.dt * 1e9)
    for key, got in tap.samples.items():
        topic, tn = keyed[key]
        for k, (data, _) in enumerate(got):
            ours, theirs = m.decode(store, data, tn), ros2_idl.decode(tn, data)
            assert theirs.serialize() == data
            row = rows[k]
            for msg in (ours, theirs):
                if topic == "/clock":
                    _check_time(msg.clock, k * dt_ns)
                    continue
                if topic == "/tf":
                    assert [t.child_frame_id for t in msg.transforms] == [
                        base_frame(r) for r in topo.robot_ids]
                    for rid, t in zip(topo.robot_ids, msg.transforms, strict=True):
                        _check_time(t.header.stamp, k * dt_ns)
                        assert t.header.frame_id == "world"
                        _check_pose(t.transform.translation, t.transform.rotation,
                                    row[f"{rid}.x"], row[f"{rid}.y"], row[f"{rid}.theta"])
                    continue
                rid, leaf = topic.strip("/").split("/")
                _check_time(msg.header.stamp, k * dt_ns)
                if leaf == "cmd_vel":
                    assert msg.header.frame_id == base_frame(rid)
                    assert bits(msg.twist.linear.x) == bits(row[f"{rid}.v"])
                    assert bits(msg.twist.angular.z) == bits(row[f"{rid}.omega"])
                    continue
                prefix = f"{rid}." if leaf == "odom" else f"{rid}.est_"
                names = ("x", "y", "theta", "v", "omega")
                x, y, th, v, w = (row[prefix + f] for f in names)
                assert msg.header.frame_id == "world"
                assert msg.child_frame_id == (base_frame(rid) if leaf == "odom"
                                              else f"{rid}/leader_estimate")
                _check_pose(msg.pose.pose.position, msg.pose.pose.orientation, x, y, th)
                assert bits(msg.twist.twist.linear.x) == bits(v)
                assert bits(msg.twist.twist.angular.z) == bits(w)
    print(f"\nros2 mirror: {len(keyed)} topics × {n} samples, {len(expected_tokens)} tokens")

    # the run is the simulator's, byte for byte: the mirror fed nothing back
    run_sim(topo, tmp_path / "sim")
    assert (run_dir / "timeseries.csv").read_bytes() == (
        tmp_path / "sim" / "timeseries.csv").read_bytes()


# -- a closed swarm (--secure): the mirror's identity `ros2` writes only its ROS keys -------------


@pytest.mark.processes
@pytest.mark.slow
@pytest.mark.timeout(600)
def test_closed_swarm_confines_the_mirror(tmp_path, certs, sim_csv):  # noqa: F811
    from dataclasses import replace

    from swarmrt import keys
    from swarmrt.runtime.zconfig import TlsFiles
    from tests.test_secure import Rogue, Run, _client

    run = Run(tmp_path, secure=certs)
    run.opts = replace(run.opts, ros2="mirror")
    with run:
        ep = run.endpoint
        ros_a = Rogue(_client(ep, TlsFiles.from_dir(certs, "ros2")))
        ros_b = Rogue(_client(ep, TlsFiles.from_dir(certs, "ros2")))  # a ROS 2 tool's session
        mon = Rogue(_client(ep, TlsFiles.from_dir(certs, "monitor")))
        try:
            assert ros_a.session and ros_b.session and mon.session, (ros_a.error, mon.error)
            store = m.typestore()
            mirrored_keys = [wire.topic_key(store, "/R1/odom", m.ODOMETRY),
                             wire.topic_key(store, "/tf", m.TF_MESSAGE)]
            for key in [*mirrored_keys, "0/R1/odom/x/y", "0/R1/secret/x/y"]:
                ros_b.listen(key)  # exact keys, as a ROS 2 subscription declares them
                mon.listen(key)
            deadline = time.monotonic() + 30  # the subscription reaches the mirror: samples
            while (not any(ros_b.heard_on(k) for k in mirrored_keys) and run.thread.is_alive()
                   and time.monotonic() < deadline):
                time.sleep(0.05)
            assert run.thread.is_alive(), "the run ended before the ROS side heard anything"
            graph = [str(r.ok.key_expr) for r in
                     ros_b.session.liveliness().get("@ros2_lv/0/**", timeout=3.0) if r.ok]
            ros_a.inject(keys.estimate(run.run_id, "R0"), "R0")  # a swarmrt key: denied
            for leaf, n in (("odom", 3), ("secret", 5)):  # its own ROS key, and another one
                for _ in range(n):
                    ros_a.session.put(f"0/R1/{leaf}/x/y", b"\x00\x01\x00\x00")
            time.sleep(0.5)
        finally:
            for s in (ros_a, ros_b, mon):
                s.close()
    mirrored = sum(ros_b.heard_on(k) for k in mirrored_keys)
    print(f"\nclosed swarm: the ROS side heard {mirrored} mirrored samples, {len(graph)} tokens")
    assert mirrored > 0  # the mirror publishes its topics in the closed swarm …
    assert any("/NN/%/%/swarmrt_mirror" in t for t in graph)  # … and its graph tokens
    assert ros_b.heard_on("0/R1/odom/x/y") == 3  # the ros2 identity may put on its ROS keys
    assert ros_b.heard_on("0/R1/secret/x/y") == 0  # … and on nothing else
    assert mon.heard == {}  # other identities get no ROS keys
    assert run.arrivals("R1") - run.arrivals("R2") == 0  # its swarmrt puts reached nobody
    assert run.result is not None and run.result.summary["complete"] is True
    assert run.same_as_sim(sim_csv)

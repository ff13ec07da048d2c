"""``swarmrt ros2-mirror``: a running swarm as ROS 2 topics, read-only.

A separate process with one Zenoh session. It subscribes to the run's swarmrt keys (poses,
commands, clock, events — :mod:`swarmrt.keys`) and publishes, as ROS 2 node ``/swarmrt_mirror``
with rmw_zenoh's conventions (:mod:`swarmrt.ros2.wire`):

==========================  ==================================  =================================
topic                       type                                content (tick k, stamp k·dt)
==========================  ==================================  =================================
``/<id>/odom``              nav_msgs/Odometry                   true pose of tick k (frame
                                                                ``world``, child
                                                                ``<id>/base_link``);
                                                                twist: the robot's command of
                                                                tick k (v, ω)
``/<id>/cmd_vel``           geometry_msgs/TwistStamped          the robot's command of tick k
                            (``--cmd-type Twist``: Twist)       (frame ``<id>/base_link``)
``/<id>/leader_estimate``   nav_msgs/Odometry                   a follower's estimate of the
                                                                leader at k (its ``est_*``
                                                                diagnostics): pose and (v, ω)
``/tf``                     tf2_msgs/TFMessage                  ``world`` → ``<id>/base_link``
                                                                for every robot, once all poses
                                                                of tick k are in
``/clock``                  rosgraph_msgs/Clock                 sim time k·dt
==========================  ==================================  =================================

Every value comes from one message of the run, unchanged: the same floats as ``timeseries.csv``
row k. The mirror never publishes on a swarmrt key, so the run is the same with it or without
it (lockstep: byte-identical ``timeseries.csv``). It stops after the run's ``run_end`` event,
once the messages still on their way have been mirrored (no message for ``DRAIN_S``).

Odometry of tick k waits for the robot's command of tick k (its twist). When that command
never comes (a robot lost, or a real-time deadline miss), odometry k goes out once the pose of
tick k+2 has arrived, with the command the plant applied as far as the mirror can tell —
(0, 0) for a robot not live at k, else the robot's latest earlier command — and is counted in
``odom_twist_inferred``.
"""

from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from swarmrt import keys, messages
from swarmrt.messages import BadMessage
from swarmrt.ros2 import GLOBAL_TOPICS, ROBOT_TOPICS
from swarmrt.ros2 import messages as rmsg
from swarmrt.ros2.wire import KEY_STYLES, Node, check_name
from swarmrt.runtime.zconfig import direct
from swarmrt.topology import Topology

CMD_TYPES = {"TwistStamped": rmsg.TWIST_STAMPED, "Twist": rmsg.TWIST}
EST_KEYS = ("est_x", "est_y", "est_theta", "est_v", "est_omega")
READY_LINE = "ros2-mirror ready"
DRAIN_S = 0.3  # after run_end: stop once no message came for this long …
DRAIN_MAX_S = 10.0  # … or after this long (a mirror that lags behind a busy machine catches up)


@dataclass(frozen=True)
class MirrorOptions:
    domain: int = 0
    distro: str = "jazzy"
    key_style: str = "rmw_zenoh"
    cmd_type: str = "TwistStamped"
    world_frame: str = "world"
    node: str = "swarmrt_mirror"
    # /<id>/odom and /<id>/cmd_vel; off when a ROS 2 plant (real robots) owns those topics
    robot_topics: bool = True

    def check(self) -> None:
        """One-line ValueError for a bad option."""
        rmsg.typestore(self.distro)
        if self.key_style not in KEY_STYLES:
            raise ValueError(f"--key-style {self.key_style!r}: use {' or '.join(KEY_STYLES)}")
        if self.cmd_type not in CMD_TYPES:
            raise ValueError(f"--cmd-type {self.cmd_type!r}: use {' or '.join(CMD_TYPES)}")
        if not 0 <= self.domain <= 232:
            raise ValueError(f"--domain {self.domain}: a ROS 2 domain id is 0–232")
        check_name(self.world_frame, "--world-frame")


def base_frame(rid: str) -> str:
    return f"{rid}/base_link"


def robot_topics(topology: Topology, opts: MirrorOptions) -> dict[str, list[tuple[str, str]]]:
    """Robot id → [(topic, type)] the mirror publishes for it."""
    out: dict[str, list[tuple[str, str]]] = {}
    for r in topology.robots:
        check_name(r.id, "robot id")
        types = {"odom": rmsg.ODOMETRY, "cmd_vel": CMD_TYPES[opts.cmd_type],
                 "leader_estimate": rmsg.ODOMETRY}
        leaves = [leaf for leaf in ROBOT_TOPICS
                  if (opts.robot_topics or leaf == "leader_estimate")
                  and (r.role != "leader" or leaf != "leader_estimate")]
        out[r.id] = [(f"/{r.id}/{leaf}", types[leaf]) for leaf in leaves]
    return out


def all_topics(topology: Topology, opts: MirrorOptions) -> list[tuple[str, str]]:
    """Every (topic, type) the mirror publishes."""
    per = robot_topics(topology, opts)
    types = {"tf": rmsg.TF_MESSAGE, "clock": rmsg.CLOCK}
    return ([t for rid in topology.robot_ids for t in per[rid]]
            + [(f"/{leaf}", types[leaf]) for leaf in GLOBAL_TOPICS])


@dataclass
class _RobotState:
    poses: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    cmds: dict[int, tuple[float, float]] = field(default_factory=dict)
    last_cmd: tuple[int, tuple[float, float]] | None = None
    last_pose_k: int = -1


class Mirror:
    def __init__(self, session, run_id: str, topology: Topology, opts: MirrorOptions):
        opts.check()
        self.run_id = keys.check_run_id(run_id)
        self.topology = topology
        self.opts = opts
        self.store = rmsg.typestore(opts.distro)
        self.dt_ns = round(topology.sim.dt * 1e9)
        self.ids = topology.robot_ids
        self.session = session
        self.done = threading.Event()
        self._lock = threading.Lock()
        self._robots = {rid: _RobotState() for rid in self.ids}
        self._tf: dict[int, dict[str, tuple[float, float, float]]] = {}
        self._live: dict[int, set[str]] = {}
        self.counters: dict[str, Any] = {"published": 0, "dropped_bad": 0, "tf_incomplete": 0,
                                         "odom_twist_inferred": 0}
        self.failures: list[BaseException] = []
        self.last_sample_at = time.monotonic()  # of the newest swarmrt message handled
        self._subs: list = []
        self.node = Node(session, opts.node, self.store, domain=opts.domain, distro=opts.distro,
                         style=opts.key_style)  # type: ignore[arg-type]
        self.pubs: dict[str, Any] = {topic: self.node.publisher(topic, typename)
                                     for topic, typename in all_topics(topology, opts)}

    # -- lifecycle -----------------------------------------------------------------------------

    def start(self) -> None:
        run = self.run_id

        def on_error(exc: BaseException) -> None:
            self.failures.append(exc)
            self.done.set()

        for key, cb in ((keys.all_poses(run), self._on_pose), (keys.all_cmds(run), self._on_cmd),
                        (keys.clock(run), self._on_clock), (keys.event(run), self._on_event)):
            self._subs.append(self.session.declare_subscriber(key, direct(cb, on_error)))

    def close(self) -> None:
        with self._lock:
            for rid in self.ids:
                self._flush_odom(rid, final=True)
        for sub in self._subs:
            sub.undeclare()
        self._subs.clear()
        for pub in self.pubs.values():
            pub.undeclare()
        self.node.close()

    # -- callbacks (Zenoh threads) -------------------------------------------------------------

    def _decode(self, sample, kind: str) -> dict | None:
        """The message, or None (counted) when invalid, of another robot than its key names,
        or of a tick outside the run."""
        try:
            m = messages.decode(sample.payload.to_bytes(), kind)
        except BadMessage:
            self.counters["dropped_bad"] += 1
            return None
        self.last_sample_at = time.monotonic()
        key = str(sample.key_expr)
        key_id = {"pose": keys.last_chunk, "cmd": keys.robot_of}.get(kind)
        if ((key_id is not None and (m["id"] != key_id(key) or m["id"] not in self._robots))
                or not 0 <= m["k"] <= self.topology.ticks):
            self.counters["dropped_bad"] += 1
            return None
        return m

    def _put(self, topic: str, msg) -> None:
        pub = self.pubs.get(topic)
        if pub is not None:
            pub.publish(msg)
            self.counters["published"] += 1

    def _on_pose(self, sample) -> None:
        with self._lock:
            m = self._decode(sample, "pose")
            if m is None:
                return
            rid, k, pose = m["id"], m["k"], m["pose"]
            st = self._robots[rid]
            if k <= st.last_pose_k:  # a repeated pose (real time repeats tick 0): mirrored once
                return
            st.last_pose_k = k
            if self.opts.robot_topics:  # odometry: the pose joined with the command of tick k
                st.poses[k] = pose
                self._flush_odom(rid)
            frames = self._tf.setdefault(k, {})
            frames[rid] = pose
            if len(frames) == len(self.ids):
                del self._tf[k]
                ordered = {base_frame(r): frames[r] for r in self.ids}
                self._put("/tf", rmsg.tf_message(self.store, k * self.dt_ns,
                                                 self.opts.world_frame, ordered))
                for old in [j for j in self._tf if j < k]:
                    del self._tf[old]
                    self.counters["tf_incomplete"] += 1

    def _on_cmd(self, sample) -> None:
        with self._lock:
            m = self._decode(sample, "cmd")
            if m is None:
                return
            rid, k, (v, w), diag = m["id"], m["k"], m["u"], m["diag"]
            st = self._robots[rid]
            if st.last_cmd is not None and k <= st.last_cmd[0]:
                return  # the plant keeps a robot's first command of a tick; so does the mirror
            st.last_cmd = (k, (v, w))
            stamp = k * self.dt_ns
            if self.opts.robot_topics:
                st.cmds[k] = (v, w)
                self._put(f"/{rid}/cmd_vel", rmsg.twist(self.store, v, w)
                          if self.opts.cmd_type == "Twist" else
                          rmsg.twist_stamped(self.store, stamp, base_frame(rid), v, w))
            if all(key in diag for key in EST_KEYS):
                ex, ey, eth, ev, ew = (diag[key] for key in EST_KEYS)
                self._put(f"/{rid}/leader_estimate",
                          rmsg.odometry(self.store, stamp, self.opts.world_frame,
                                        f"{rid}/leader_estimate", ex, ey, eth, ev, ew))
            if self.opts.robot_topics:
                self._flush_odom(rid)

    def _flush_odom(self, rid: str, final: bool = False) -> None:
        """Publish every odometry of ``rid`` whose twist is known (see the module docstring)."""
        st = self._robots[rid]
        newest_pose = max(st.poses, default=-1)
        for k in sorted(st.poses):
            if k in st.cmds:
                twist = st.cmds[k]
            elif final or newest_pose >= k + 2:
                earlier = [j for j in st.cmds if j < k]
                live = self._live.get(k)
                if (live is not None and rid not in live) or not earlier:
                    twist = (0.0, 0.0)
                else:
                    twist = st.cmds[max(earlier)]
                self.counters["odom_twist_inferred"] += 1
            else:
                break
            x, y, th = st.poses.pop(k)
            self._put(f"/{rid}/odom", rmsg.odometry(self.store, k * self.dt_ns,
                                                    self.opts.world_frame, base_frame(rid), x, y,
                                                    th, *twist))
            for j in sorted(j for j in st.cmds if j < k)[:-1]:  # the newest earlier one stays
                del st.cmds[j]

    def _on_clock(self, sample) -> None:
        with self._lock:
            m = self._decode(sample, "clock")
            if m is None:
                return
            if m["k"] in self._live:  # real time repeats nothing on the clock; lockstep neither
                return
            self._live[m["k"]] = set(m["live"])
            for j in [j for j in self._live if j < m["k"] - 8]:  # odometry looks ≤ 2 ticks back
                del self._live[j]
            self._put("/clock", rmsg.clock(self.store, m["k"] * self.dt_ns))

    def _on_event(self, sample) -> None:
        try:
            m = messages.decode(sample.payload.to_bytes(), "event")
        except BadMessage:
            return
        if m["what"] == "run_end":
            self.done.set()


def run_mirror(session, run_id: str, topology: Topology, opts: MirrorOptions,
               stop: threading.Event, report=print) -> dict[str, Any]:
    """Mirror until the run ends (or ``stop``); returns the counters."""
    mirror = Mirror(session, run_id, topology, opts)
    try:
        mirror.start()
        report(f"{READY_LINE}: run {run_id}, {len(mirror.pubs)} topics, domain {opts.domain}, "
               f"{opts.distro}, {opts.key_style} keys")
        sys.stdout.flush()
        while not stop.is_set() and not mirror.done.wait(0.1):
            pass
        until = time.monotonic() + DRAIN_MAX_S
        while (mirror.done.is_set() and not stop.is_set() and time.monotonic() < until
               and time.monotonic() - mirror.last_sample_at < DRAIN_S):
            time.sleep(0.05)
    finally:
        mirror.close()
    if mirror.failures:
        raise mirror.failures[0]
    return dict(mirror.counters, seq={t: p.seq for t, p in mirror.pubs.items()})


def stamp_of(k: int, dt: float) -> int:
    """The stamp (ns of sim time) the mirror gives tick k."""
    return k * round(dt * 1e9)


"""Standard recordings of a run: Parquet, MCAP and rosbag2 (``swarmrt export``, ``--record``).

``timeseries.csv`` stays the crash-safe live record (:mod:`swarmrt.recorder`); everything here is
made from it afterwards, so a killed run (after ``swarmrt summarize``) exports every complete row
it recorded, and a finished one exactly what its CSV holds.

**Parquet** (:func:`write_parquet`): one table, the CSV's columns in the CSV's order, each
float64 — the columns and dtypes of :func:`swarmrt.metrics.load_timeseries` (``k`` included, as
there); key-value metadata ``swarmrt.version``, ``swarmrt.name``.

**MCAP** (:func:`write_mcap`, one ``.mcap`` file: Foxglove) and **rosbag2**
(:func:`write_rosbag2`, a folder with ``metadata.yaml`` and an MCAP file: ``ros2 bag info``,
``ros2 bag play``): ROS 2 messages of standard types, CDR-serialized by rosbags through
:mod:`swarmrt.ros2.messages` (the message layer shared with the ROS 2 bridge), log time =
publish time = header stamp = the row's simulation time t = k·dt in integer nanoseconds. One
message per recorded row on every topic but ``/events``:

* ``/clock`` rosgraph_msgs/Clock: t;
* ``/tf`` tf2_msgs/TFMessage: ``world`` → ``reference`` and → ``<id>/base_link`` (every robot);
* ``/reference/odom`` nav_msgs/Odometry: ref.x, ref.y, ref.theta; twist ref.v, ref.omega;
* ``/<id>/odom`` nav_msgs/Odometry: the true pose <id>.x, .y, .theta; twist = the command
  <id>.v, .omega (what the plant applies);
* ``/<id>/cmd_vel`` geometry_msgs/TwistStamped: <id>.v, <id>.omega;
* ``/<id>/leader_estimate`` nav_msgs/Odometry: a follower's estimate of the leader, pose
  <id>.est_x, .est_y, .est_theta and twist <id>.est_v, .est_omega (child frame
  ``<id>/leader_estimate``) — the topic and type of the live ROS 2 mirror
  (:mod:`swarmrt.ros2.mirror`), so one Foxglove layout shows both;
* ``/<id>/diag/<key>`` std_msgs/Float64: every other diagnostic column (``S``, ``guard``, a custom
  agent's keys);
* ``/events`` std_msgs/String, JSON: each scheduled fault at its first instant, and the run's
  events from ``summary.json`` (process up/lost, link events, topology switches, disturbances,
  crashes, restarts) at their times.

Poses are in frame ``world``; twists in the robot's body frame (``<id>/base_link``); θ is the
quaternion (0, 0, sin θ/2, cos θ/2), so a pose carries θ modulo 2π (the CSV and Parquet keep the
unwrapped θ). ``nan`` (a robot process that was down) is written as it is. The MCAP file also
holds a metadata record ``swarmrt`` (version, scenario name, dt, the run's ``topology.toml``).

Why these libraries: rosbags ships every ROS 2 distribution's message definitions, serializes
CDR and writes rosbag2 folders whose ``metadata.yaml`` ``ros2 bag`` reads (type names, counts,
REP-2016 type hashes); ``mcap`` (Foxglove's reference writer) writes the single file with chunk
indexes and statistics, so Foxglove seeks in it without a scan. The tests read both back with
readers that share no code with the writers (``mcap`` + ``mcap-ros2-support``'s decoder).
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmrt import __version__
from swarmrt.metrics import load_timeseries
from swarmrt.recorder import POSE_FIELDS, TIMESERIES
from swarmrt.run import SUMMARY, TOPOLOGY_COPY
from swarmrt.topology import Topology, TopologyError, load_topology

if TYPE_CHECKING:
    import pandas as pd

FORMATS = ("mcap", "rosbag2", "parquet")
#: file (or folder) name of each format inside the run folder
DEFAULT_NAMES = {"mcap": "recording.mcap", "rosbag2": "rosbag2", "parquet": "timeseries.parquet"}
WORLD = "world"
FLOAT64 = "std_msgs/msg/Float64"
#: diagnostic keys of a follower's estimate of the leader, as /<id>/leader_estimate
ESTIMATE = ("est_x", "est_y", "est_theta", "est_v", "est_omega")


class ExportError(ValueError):
    """A run that cannot be exported; ``str`` is one line: where, what, and the fix."""


@dataclass(frozen=True)
class RunRecord:
    """What the exporters read: the record's columns, the topology as run, its summary."""

    ts: dict[str, np.ndarray]
    topology: Topology
    summary: Mapping[str, Any] = field(default_factory=dict)
    topology_text: str = ""

    @property
    def rows(self) -> int:
        return len(self.ts["t"])

    def diag_keys(self, rid: str) -> list[str]:
        """The robot's diagnostic columns, in the CSV's order (those after its pose fields)."""
        own = {f"{rid}.{f}" for f in POSE_FIELDS}
        prefix = f"{rid}."
        return [c[len(prefix):] for c in self.ts if c.startswith(prefix) and c not in own]


def read_record(run_dir: str | Path) -> dict[str, np.ndarray]:
    """The run's ``timeseries.csv`` as columns (every complete row; a partial last line is
    dropped), or an :class:`ExportError` naming what is missing."""
    run_dir = Path(run_dir)
    path = run_dir / TIMESERIES
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir}: no such run folder — fix: give a folder written by "
                          "swarmrt sim/up")
    if not path.is_file():
        raise ExportError(f"{path}: not found — fix: give a folder written by swarmrt sim/up")
    with path.open(encoding="utf-8") as fh:
        if fh.read(2) != "k,":
            raise ExportError(f"{path}: no header row (the run stopped before its first tick, "
                              "or not a swarmrt record)")
    return load_timeseries(path)


def read_run(run_dir: str | Path) -> RunRecord:
    """:class:`RunRecord` of a run folder: ``timeseries.csv``, ``topology.toml`` (written when
    the run started) and ``summary.json`` when there is one."""
    run_dir = Path(run_dir)
    ts = read_record(run_dir)
    topo_path = run_dir / TOPOLOGY_COPY
    if not topo_path.is_file():
        raise ExportError(f"{topo_path} is missing (a run of an older swarmrt, or not a run "
                          "folder): nothing says which robots were run")
    try:
        topology = load_topology(topo_path)
    except TopologyError as exc:
        raise ExportError(str(exc)) from None
    summary: dict[str, Any] = {}
    if (run_dir / SUMMARY).is_file():
        try:
            summary = json.loads((run_dir / SUMMARY).read_text(encoding="utf-8"))
        except ValueError as exc:
            raise ExportError(f"{run_dir / SUMMARY}: cannot read it ({exc}) — fix: "
                              "swarmrt summarize RUN_DIR --force") from None
    return RunRecord(ts, topology, summary, topo_path.read_text(encoding="utf-8"))


def frame(ts: Mapping[str, np.ndarray]) -> pd.DataFrame:
    """Columns of :func:`~swarmrt.metrics.load_timeseries` as a DataFrame (same names, order and
    float64 dtype)."""
    import pandas as pd

    return pd.DataFrame({name: np.asarray(col, dtype=np.float64) for name, col in ts.items()})


# ----------------------------------------------------------------------------------------------
# Parquet


def write_parquet(record: RunRecord, out: str | Path) -> Path:
    """One Parquet table at ``out``: the record's columns, float64; returns ``out``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({h: pa.array(np.asarray(c, dtype=np.float64), type=pa.float64())
                      for h, c in record.ts.items()})
    table = table.replace_schema_metadata({"swarmrt.version": __version__,
                                           "swarmrt.name": record.topology.name})
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(out)
    return out


def read_parquet(path: str | Path) -> pd.DataFrame:
    """A table written by :func:`write_parquet`, as a DataFrame (the columns of :func:`frame`)."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pandas()


# ----------------------------------------------------------------------------------------------
# ROS 2 messages: MCAP and rosbag2


def stamp_ns(t: float) -> int:
    """Simulation time [s] as integer nanoseconds (the log time of every message)."""
    return round(t * 1e9)


def float64(store: Any, value: float) -> Any:
    """``std_msgs/msg/Float64`` (not among :mod:`swarmrt.ros2.messages`' builders)."""
    return store.types[FLOAT64](data=float(value))


def channels(record: RunRecord) -> list[tuple[str, str]]:
    """(topic, ROS 2 type) of every channel, in the order the messages of a tick are written."""
    from swarmrt.ros2 import messages as m

    out = [("/clock", m.CLOCK), ("/tf", m.TF_MESSAGE), ("/reference/odom", m.ODOMETRY)]
    for rid in record.topology.robot_ids:
        out += [(f"/{rid}/odom", m.ODOMETRY), (f"/{rid}/cmd_vel", m.TWIST_STAMPED)]
        diag = record.diag_keys(rid)
        if _has_estimate(diag):
            out.append((f"/{rid}/leader_estimate", m.ODOMETRY))
        out += [(f"/{rid}/diag/{k}", FLOAT64) for k in _plain_diag(diag)]
    out.append(("/events", m.STRING))
    return out


def _has_estimate(diag: list[str]) -> bool:
    return all(k in diag for k in ESTIMATE)


def _plain_diag(diag: list[str]) -> list[str]:
    """The diagnostic keys written as ``/<id>/diag/<key>`` (all but a whole estimate's)."""
    return [k for k in diag if not (_has_estimate(diag) and k in ESTIMATE)]


def events(record: RunRecord) -> list[tuple[float, dict[str, Any]]]:
    """(t [s], JSON object) of ``/events``, in time order, up to the last recorded row: each
    scheduled fault at its first instant, then what ``summary.json`` reports happened."""
    out: list[tuple[float, dict[str, Any]]] = []
    for f in record.topology.faults:
        spec = f.model_dump(mode="json")
        at = spec.get("at")
        first = at[0] if isinstance(at, list) and at else at
        t0 = first if first is not None else (spec.get("start") or 0.0)
        out.append((float(t0), {"what": "fault", "spec": spec}))
    s = record.summary
    for ev in s.get("events") or []:
        if isinstance(ev, Mapping) and isinstance(ev.get("t"), int | float):
            out.append((float(ev["t"]), dict(ev)))
    faults = s.get("faults") or {}
    for key in ("link_events", "topology_switches", "disturbances", "crashes", "restarts"):
        for ev in faults.get(key) or []:
            if isinstance(ev, Mapping) and isinstance(ev.get("t"), int | float):
                out.append((float(ev["t"]), {"what": key, **ev}))
    last = float(record.ts["t"][-1]) if record.rows else -math.inf
    return sorted(((t, e) for t, e in out if t <= last), key=lambda te: te[0])


def ros_messages(record: RunRecord, distro: str = "jazzy"
                 ) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time [ns], CDR bytes) of every message, in log-time order."""
    from swarmrt.ros2 import messages as m

    store = m.typestore(distro)
    ts = record.ts
    ids = record.topology.robot_ids
    diag = {rid: record.diag_keys(rid) for rid in ids}
    estimate = {rid: _has_estimate(diag[rid]) for rid in ids}
    plain = {rid: _plain_diag(diag[rid]) for rid in ids}
    col = {name: values.tolist() for name, values in ts.items()}  # Python floats, same bits
    pending = events(record)
    ev_i = 0
    for n, t in enumerate(col["t"]):
        ns = stamp_ns(t)
        while ev_i < len(pending) and pending[ev_i][0] <= t:
            te, ev = pending[ev_i]
            yield "/events", stamp_ns(te), m.cdr(store, m.string(store, json.dumps(ev)))
            ev_i += 1
        yield "/clock", ns, m.cdr(store, m.clock(store, ns))

        def pose(p: str, n: int = n) -> tuple[float, float, float]:
            return col[f"{p}.x"][n], col[f"{p}.y"][n], col[f"{p}.theta"][n]

        frames = {"reference": pose("ref")}
        frames.update({f"{rid}/base_link": pose(rid) for rid in ids})
        yield "/tf", ns, m.cdr(store, m.tf_message(store, ns, WORLD, frames))
        yield "/reference/odom", ns, m.cdr(store, m.odometry(
            store, ns, WORLD, "reference", *pose("ref"), col["ref.v"][n], col["ref.omega"][n]))
        for rid in ids:
            body = f"{rid}/base_link"
            v, w = col[f"{rid}.v"][n], col[f"{rid}.omega"][n]
            yield f"/{rid}/odom", ns, m.cdr(store, m.odometry(store, ns, WORLD, body,
                                                                *pose(rid), v, w))
            yield f"/{rid}/cmd_vel", ns, m.cdr(store, m.twist_stamped(store, ns, body, v, w))
            if estimate[rid]:
                est = (col[f"{rid}.{k}"][n] for k in ESTIMATE)
                yield f"/{rid}/leader_estimate", ns, m.cdr(store, m.odometry(
                    store, ns, WORLD, f"{rid}/leader_estimate", *est))
            for k in plain[rid]:
                yield f"/{rid}/diag/{k}", ns, m.cdr(store, float64(store, col[f"{rid}.{k}"][n]))


def _metadata(record: RunRecord) -> dict[str, str]:
    return {"swarmrt_version": __version__, "name": record.topology.name,
            "dt": repr(record.topology.sim.dt), "topology.toml": record.topology_text}


def write_mcap(record: RunRecord, out: str | Path, distro: str = "jazzy") -> Path:
    """One MCAP file (profile ``ros2``, schemas ``ros2msg``, messages ``cdr``) at ``out``."""
    from mcap.writer import Writer

    from swarmrt.ros2 import messages as m

    store = m.typestore(distro)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library=f"swarmrt {__version__} (mcap, rosbags)")
        schemas: dict[str, int] = {}
        ids: dict[str, int] = {}
        for topic, typename in channels(record):
            if typename not in schemas:
                schemas[typename] = w.register_schema(
                    typename, "ros2msg", m.msgdef(store, typename).encode("utf-8"))
            ids[topic] = w.register_channel(topic, "cdr", schemas[typename])
        seq: dict[str, int] = dict.fromkeys(ids, 0)
        for topic, ns, data in ros_messages(record, distro):
            w.add_message(ids[topic], log_time=ns, data=data, publish_time=ns,
                          sequence=seq[topic])
            seq[topic] += 1
        w.add_metadata("swarmrt", _metadata(record))
        w.finish()
    tmp.replace(out)
    return out


def write_rosbag2(record: RunRecord, out: str | Path, distro: str = "jazzy") -> Path:
    """A rosbag2 folder (``metadata.yaml`` + one MCAP file, format version 9) at ``out``; an
    existing folder of that name is replaced."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from swarmrt.ros2 import messages as m

    store = m.typestore(distro)
    out = Path(out)
    if out.exists():  # rosbags writes only into a new folder: replace an earlier export only
        if not (out / "metadata.yaml").is_file():
            raise ExportError(f"{out}: exists and is not a rosbag2 folder — fix: give a new "
                              "folder with --out")
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {topic: w.add_connection(topic, typename, typestore=store)
                 for topic, typename in channels(record)}
        for topic, ns, data in ros_messages(record, distro):
            w.write(conns[topic], ns, data)
    meta = out / "metadata.yaml"  # rosbags writes its own name where ros2 bag puts the distro's
    meta.write_text(meta.read_text(encoding="utf-8").replace(
        "ros_distro: rosbags", f"ros_distro: {distro}", 1), encoding="utf-8")
    return out


# ----------------------------------------------------------------------------------------------
# the command


def export_record(record: RunRecord, fmt: str, out: str | Path, distro: str = "jazzy") -> Path:
    """Write ``record`` as ``fmt`` (one of :data:`FORMATS`) to ``out``."""
    out = Path(out)
    if fmt != "rosbag2" and out.is_dir():
        raise ExportError(f"{out}: is a folder — fix: give a file name with --out, e.g. "
                          f"{out / DEFAULT_NAMES[fmt]}")
    if fmt == "parquet":
        return write_parquet(record, out)
    if fmt == "mcap":
        return write_mcap(record, out, distro)
    if fmt == "rosbag2":
        return write_rosbag2(record, out, distro)
    raise ExportError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")


def export_run(run_dir: str | Path, fmt: str, out: str | Path | None = None,
               distro: str = "jazzy") -> Path:
    """Export the run folder ``run_dir`` as ``fmt`` to ``out`` (default: inside the run folder,
    :data:`DEFAULT_NAMES`); returns what was written."""
    from swarmrt.ros2.messages import DISTROS

    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: use one of {', '.join(FORMATS)}")
    if distro not in DISTROS:
        raise ExportError(f"--distro {distro!r}: use one of {', '.join(DISTROS)}")
    run_dir = Path(run_dir)
    record = read_run(run_dir)
    if record.rows == 0:
        raise ExportError(f"{run_dir / TIMESERIES}: no complete row — nothing to export")
    return export_record(record, fmt, Path(out) if out is not None
                         else run_dir / DEFAULT_NAMES[fmt], distro)

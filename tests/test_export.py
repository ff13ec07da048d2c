"""``swarmrt export``: MCAP, rosbag2 and Parquet read back by independent readers (issue 20).

The MCAP file is read with ``mcap`` (summary: channels, schemas, message counts) and every
message decoded with ``mcap-ros2-support`` (which shares no code with rosbags, the serializer);
each value is compared with the token of ``timeseries.csv`` it came from, parsed here with
``float()``, bit for bit (quaternions: with (0, 0, sin θ/2, cos θ/2) of the CSV's θ).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import struct
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml

from swarmrt.metrics import load_timeseries
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import descendants, kill_all, run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
FAULTS = ["loss links=* rate=0.3", "impulse robot=R0 at=0.5 dx=1"]

ODOM, TWIST = "nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped"
# the triangle's channels, written out (not derived from the exporter's code)
TRIANGLE_TOPICS = {
    "/clock": "rosgraph_msgs/msg/Clock", "/tf": "tf2_msgs/msg/TFMessage", "/reference/odom": ODOM,
    "/R0/odom": ODOM, "/R0/cmd_vel": TWIST, "/R0/diag/S": "std_msgs/msg/Float64",
    **{k: v for r in ("R1", "R2", "R3") for k, v in {
        f"/{r}/odom": ODOM, f"/{r}/cmd_vel": TWIST, f"/{r}/leader_estimate": ODOM,
        f"/{r}/diag/guard": "std_msgs/msg/Float64",
        f"/{r}/diag/sat": "std_msgs/msg/Float64"}.items()},
    "/events": "std_msgs/msg/String",
}


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "swarmrt.cli", *args], capture_output=True,
                          text=True, timeout=240)


def _csv_rows(path: Path) -> list[dict[str, float]]:
    """Every complete row of the CSV, each token read with float() (a partial last line, or a
    line with a missing field, is not a row)."""
    text = path.read_text()
    lines = text.split("\n")
    header = lines[0].split(",")
    body = lines[1:-1]  # the last element is "" or a partial line
    return [dict(zip(header, map(float, ln.split(",")), strict=True)) for ln in body
            if ln.count(",") == len(header) - 1]


def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return struct.pack("<d", a) == struct.pack("<d", b)


def _check_pose(p, x: float, y: float, th: float, where: str) -> None:
    assert _same(p.position.x, x) and _same(p.position.y, y) and p.position.z == 0.0, where
    o = p.orientation
    assert o.x == 0.0 and o.y == 0.0, where
    assert _same(o.z, math.sin(th / 2.0)) and _same(o.w, math.cos(th / 2.0)), where


def _check_twist(tw, v: float, w: float, where: str) -> None:
    assert _same(tw.linear.x, v) and _same(tw.angular.z, w), where
    assert (tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y) == (0.0,) * 4, where


def _check_stamp(header, ns: int, frame: str, where: str) -> None:
    assert (header.stamp.sec, header.stamp.nanosec) == divmod(ns, 10**9), where
    assert header.frame_id == frame, where


def check_mcap(mcap_path: Path, csv_path: Path, topics: dict[str, str],
               n_events: int) -> tuple[int, list[tuple[int, dict]]]:
    """Summary counts and every decoded value of ``mcap_path`` against ``csv_path``; returns
    the number of rows and the decoded ``/events``."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    rows = _csv_rows(csv_path)
    ns_of = [round(r["t"] * 1e9) for r in rows]
    index = {ns: n for n, ns in enumerate(ns_of)}
    with mcap_path.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        chans = {c.topic: c for c in summary.channels.values()}
        assert {t: summary.schemas[c.schema_id].name for t, c in chans.items()} == topics
        assert all(summary.schemas[c.schema_id].encoding == "ros2msg" for c in chans.values())
        counts = {c.topic: summary.statistics.channel_message_counts.get(cid, 0)
                  for cid, c in summary.channels.items()}
        want = {t: (n_events if t == "/events" else len(rows)) for t in topics}
        assert counts == want
        seen = dict.fromkeys(topics, 0)
        events = []
        for _schema, channel, message, m in reader.iter_decoded_messages():
            topic, ns = channel.topic, message.log_time
            assert message.publish_time == ns
            seen[topic] += 1
            if topic == "/events":
                events.append((ns, json.loads(m.data)))
                continue
            r = rows[index[ns]]  # a log time that is no row's t raises here
            where = f"{topic} at t = {r['t']!r}"
            if topic == "/clock":
                assert (m.clock.sec, m.clock.nanosec) == divmod(ns, 10**9), where
            elif topic == "/tf":
                frames = {tr.child_frame_id: tr for tr in m.transforms}
                assert list(frames) == ["reference", "R0/base_link", "R1/base_link",
                                        "R2/base_link", "R3/base_link"][: len(frames)], where
                for child, tr in frames.items():
                    p = "ref" if child == "reference" else child.split("/")[0]
                    _check_stamp(tr.header, ns, "world", where)
                    tl, rot = tr.transform.translation, tr.transform.rotation
                    assert _same(tl.x, r[f"{p}.x"]) and _same(tl.y, r[f"{p}.y"]), where
                    assert _same(rot.z, math.sin(r[f"{p}.theta"] / 2.0)), where
                    assert _same(rot.w, math.cos(r[f"{p}.theta"] / 2.0)), where
            else:
                rid, _, kind = topic[1:].partition("/")
                p = "ref" if rid == "reference" else rid
                if kind == "odom":
                    _check_stamp(m.header, ns, "world", where)
                    assert m.child_frame_id == ("reference" if p == "ref"
                                                else f"{rid}/base_link"), where
                    _check_pose(m.pose.pose, r[f"{p}.x"], r[f"{p}.y"], r[f"{p}.theta"], where)
                    _check_twist(m.twist.twist, r[f"{p}.v"], r[f"{p}.omega"], where)
                elif kind == "cmd_vel":
                    _check_stamp(m.header, ns, f"{rid}/base_link", where)
                    _check_twist(m.twist, r[f"{rid}.v"], r[f"{rid}.omega"], where)
                elif kind == "leader_estimate":
                    _check_stamp(m.header, ns, "world", where)
                    assert m.child_frame_id == f"{rid}/leader_estimate", where
                    _check_pose(m.pose.pose, r[f"{rid}.est_x"], r[f"{rid}.est_y"],
                                r[f"{rid}.est_theta"], where)
                    _check_twist(m.twist.twist, r[f"{rid}.est_v"], r[f"{rid}.est_omega"], where)
                elif kind.startswith("diag/"):
                    assert _same(m.data, r[f"{rid}.{kind[5:]}"]), where
                else:
                    pytest.fail(f"unexpected topic {topic}")
        assert seen == want
    return len(rows), events


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run")
    run_sim(load_topology(TRIANGLE, ["sim.duration=2"], FAULTS), out, topology_path=TRIANGLE)
    return out


def test_mcap_holds_every_row_bit_for_bit(run_dir, tmp_path):
    r = _cli("export", str(run_dir), "--format", "mcap", "--out", str(tmp_path / "a.mcap"))
    assert r.returncode == 0, r.stderr
    summary = json.loads((run_dir / "summary.json").read_text())
    n_dist = len(summary["faults"]["disturbances"])
    assert n_dist == 1
    rows, events = check_mcap(tmp_path / "a.mcap", run_dir / "timeseries.csv",
                              TRIANGLE_TOPICS, len(FAULTS) + n_dist)
    assert rows == 201  # ticks + 1
    kinds = [(e.get("what"), e.get("spec", {}).get("kind")) for _ns, e in events]
    assert kinds == [("fault", "loss"), ("fault", "impulse"), ("disturbances", None)]
    assert [ns for ns, _ in events] == [0, 500_000_000, 500_000_000]


def test_rosbag2_metadata_and_storage(run_dir, tmp_path):
    from mcap.reader import make_reader

    bag = tmp_path / "bag"
    r = _cli("export", str(run_dir), "--format", "rosbag2", "--out", str(bag))
    assert r.returncode == 0, r.stderr
    r = _cli("export", str(run_dir), "--format", "mcap", "--out", str(tmp_path / "a.mcap"))
    assert r.returncode == 0, r.stderr
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: (t["topic_metadata"]["type"], t["message_count"])
              for t in info["topics_with_message_count"]}
    n_events = len(FAULTS) + 1
    assert topics == {t: (ty, n_events if t == "/events" else 201)
                      for t, ty in TRIANGLE_TOPICS.items()}
    assert info["message_count"] == 201 * (len(TRIANGLE_TOPICS) - 1) + n_events
    assert all(t["topic_metadata"]["type_description_hash"].startswith("RIHS01_")
               for t in info["topics_with_message_count"])
    assert info["duration"]["nanoseconds"] == 2 * 10**9
    [storage] = info["relative_file_paths"]

    def raw(path: Path) -> list[tuple[str, int, bytes]]:
        with path.open("rb") as fh:
            return [(c.topic, m.log_time, m.data)
                    for _s, c, m in make_reader(fh).iter_messages(log_time_order=True)]

    # the bag's storage file holds the very messages of the checked .mcap file
    assert raw(bag / storage) == raw(tmp_path / "a.mcap")
    # and rosbags' own reader (a ROS 2 tool's view: AnyReader) opens the folder
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == {
            t: c for t, (_ty, c) in topics.items()}
        con = next(c for c in reader.connections if c.topic == "/R2/odom")
        first = next(reader.messages(connections=[con]))
        msg = reader.deserialize(first[2], con.msgtype)
        ts = load_timeseries(run_dir / "timeseries.csv")
        assert msg.pose.pose.position.x == ts["R2.x"][0]


def test_parquet_has_the_columns_and_dtypes_of_load_timeseries(run_dir, tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from swarmrt.export import read_parquet

    r = _cli("export", str(run_dir), "--format", "parquet")
    assert r.returncode == 0, r.stderr
    path = run_dir / "timeseries.parquet"
    ts = load_timeseries(run_dir / "timeseries.csv")
    table = pq.read_table(path)
    assert table.schema.names == list(ts)
    assert set(table.schema.types) == {pa.float64()}
    df = read_parquet(path)
    assert list(df.columns) == list(ts)
    assert {str(c): df[c].dtype for c in df.columns} == {h: v.dtype for h, v in ts.items()}
    for h, values in ts.items():  # bit for bit
        assert np.array_equal(df[h].to_numpy().view(np.int64), values.view(np.int64)), h
    assert table.schema.metadata[b"swarmrt.name"] == b"triangle"


def test_bad_input_is_one_line(run_dir, tmp_path):
    cases = [
        (["export", str(tmp_path / "none")], "no such run folder"),
        (["export", str(run_dir), "--format", "bag"], "--format 'bag': use one of"),
        (["export", str(run_dir), "--distro", "rolling"], "--distro 'rolling'"),
        (["export", str(run_dir), "--format", "rosbag2", "--out", str(tmp_path)],
         "is not a rosbag2 folder"),
        (["export", str(run_dir), "--out", str(tmp_path)], "is a folder"),
        (["sim", str(TRIANGLE), "--record", "bag", "--out", str(tmp_path / "r")],
         "--record 'bag': use one of mcap, rosbag2, parquet"),
    ]
    for args, text in cases:
        r = _cli(*args)
        assert r.returncode == 2, (args, r.stdout, r.stderr)
        assert r.stderr.startswith("error: ") and text in r.stderr, (args, r.stderr)
        assert r.stderr.count("\n") == 1, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_record_mcap_on_sim(tmp_path):
    out = tmp_path / "run"
    r = _cli("sim", str(TRIANGLE), "--duration", "1", "--out", str(out), "--no-progress",
             "--record", "mcap", "--record", "parquet")
    assert r.returncode == 0, r.stderr
    assert f"mcap: {out / 'recording.mcap'}" in r.stdout
    rows, _ = check_mcap(out / "recording.mcap", out / "timeseries.csv", TRIANGLE_TOPICS, 0)
    assert rows == 101
    assert (out / "timeseries.parquet").is_file()


@pytest.mark.processes
@pytest.mark.slow
def test_a_killed_up_run_exports_every_complete_row(tmp_path):
    """SIGKILL ``swarmrt up`` mid-run, ``swarmrt summarize``, then export: every complete CSV
    row is in the MCAP, bit for bit; no process of the run survives."""
    run_dir = tmp_path / "run"
    run_id = f"export-{uuid.uuid4().hex[:8]}"
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--duration", "600",
         "--run-id", run_id, "--out", str(run_dir), "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 180
        csv = run_dir / "timeseries.csv"
        while time.monotonic() < deadline:
            if csv.is_file() and csv.read_text().count("\n") > 150:
                break
            assert up.poll() is None, "swarmrt up ended by itself"
            time.sleep(0.1)
        else:
            pytest.fail("the run did not record 150 rows in 180 s")
        pids = [p.pid for p in descendants(up.pid)] + [p.pid for p in run_processes(run_id)]
        assert len(set(pids)) >= 6  # router, supervisor, plant, 4 robots (some may be one)
        up.send_signal(signal.SIGKILL)
        up.wait(10)
        left = wait_gone(sorted(set(pids)), 15)
        assert left == [], f"processes of the killed run survived: {left}"
        assert run_processes(run_id) == []
    finally:
        kill_all(sorted(set(pids)))
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(up.pid, signal.SIGKILL)
        if up.poll() is None:
            up.kill()
            up.wait(10)
    # the supervisor may have written an incomplete summary on its parent's death: the record's
    # own is rebuilt either way
    r = _cli("summarize", str(run_dir), "--force")
    assert r.returncode == 0 and "complete: false" in r.stdout, r.stderr
    for fmt in ("mcap", "rosbag2", "parquet"):
        r = _cli("export", str(run_dir), "--format", fmt)
        assert r.returncode == 0, (fmt, r.stderr)
    complete = len(_csv_rows(run_dir / "timeseries.csv"))
    assert complete > 150
    # the rebuilt summary keeps the run's own events (summarize --force): up to the last row
    last_t = _csv_rows(run_dir / "timeseries.csv")[-1]["t"]
    kept = json.loads((run_dir / "summary.json").read_text()).get("events") or []
    n_events = sum(1 for e in kept if e["t"] <= last_t)
    rows, _ = check_mcap(run_dir / "recording.mcap", run_dir / "timeseries.csv",
                         TRIANGLE_TOPICS, n_events)
    assert rows == complete
    info = yaml.safe_load((run_dir / "rosbag2" / "metadata.yaml").read_text())
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]}
    assert counts == {t: (n_events if t == "/events" else complete) for t in TRIANGLE_TOPICS}
    import pyarrow.parquet as pq

    assert pq.read_table(run_dir / "timeseries.parquet").num_rows == complete


def test_the_read_benchmark_runs():
    """benchmarks/parquet_read.py (the README's figure) still runs: a smoke test, no timing."""
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "parquet_read.py"),
                        "--duration", "1", "--runs", "1"], capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stderr
    assert "101 rows × 49 columns" in r.stdout  # k, t, 5 of the reference, 4 robots × (5 + diag)
    assert "| Parquet, read_parquet (pyarrow) |" in r.stdout

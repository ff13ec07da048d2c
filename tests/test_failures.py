"""Issue 14, "nothing hangs and nothing lies": every way a run can fail ends it with a clear
message, an honest summary and no process left. Each test is a row of the issue's table.

Assertions are exit codes, one-line messages, ``summary.json`` fields and the OS process table;
the only time bounds are the ones the issue fixes (10 s to end a run whose router died, 10 s
for a full disk), measured from the fault, not from the start of the run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarmrt.runtime.zconfig import free_port
from tests.proctools import descendants, kill_all, run_processes, wait_gone
from tests.test_stalls import _end, _find, _start_up, _wait_rows

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
END_WITHIN_S = 10.0

pytestmark = [pytest.mark.processes, pytest.mark.slow]


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_the_router_killed_mid_run_ends_the_run_naming_it(tmp_path, clock):
    """Before: the plant ran out the ticks with no robots, then `up` hung ≥ 60 s, supervisor and
    robots alive. Now: non-zero within 10 s naming the router, nothing left, complete false."""
    out = tmp_path / "up"
    up = _start_up(out, f"t-routerkill-{clock}-{os.getpid()}",
                   ["--duration", "600", "--clock", clock])
    pids: list[int] = []
    try:
        router = _find(up, "router")
        _wait_rows(out / "timeseries.csv", 200, up)
        pids = [p.pid for p in descendants(up.pid)]
        router.send_signal(signal.SIGKILL)
        t0 = time.monotonic()
        _, err = up.communicate(timeout=60)
        took = time.monotonic() - t0
        print(f"router SIGKILL ({clock}): up exit {up.returncode} {took:.1f} s later: "
              f"{err.strip().splitlines()[-1]}")
        assert up.returncode not in (0, None), err
        assert took < END_WITHIN_S, f"ended {took:.1f} s after the router died"
        assert "router" in err and "SIGKILL" in err, err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is False and "router" in summary["error"]
        assert not list(out.glob("*.tmp"))
    finally:
        _end(up, pids)
    assert wait_gone(pids, 5.0) == []


@pytest.fixture
def router():
    """A Zenoh router of this test's own on a free loopback port; its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "swarmrt.runtime.router", "--listen", endpoint],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert "router ready" in line, line
        yield endpoint
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


def _sim_csv(out: Path, duration: str) -> bytes:
    subprocess.run([sys.executable, "-m", "swarmrt.cli", "sim", str(TRIANGLE), "--out", str(out),
                    "--duration", duration], check=True, capture_output=True, timeout=120)
    return (out / "timeseries.csv").read_bytes()


@pytest.mark.parametrize("apart_s", [0.0, 4.0])
def test_a_run_id_live_on_the_router_is_refused(tmp_path, router, apart_s):
    """Before: two `up --connect EP --run-id same` drove each other's robots, both exit 0. Now
    the second (or, started together, the younger claim) exits 2 with one line, before any
    process starts; the other run is byte-identical to sim."""
    run_id = f"t-lease-{os.getpid()}-{int(apart_s)}"
    duration = "60" if apart_s else "5"  # apart: the first still runs when the second starts
    args = ["--connect", router, "--duration", duration]
    first = _start_up(tmp_path / "a", run_id, args)
    if apart_s:
        _wait_rows(tmp_path / "a" / "timeseries.csv", 1, first)
        time.sleep(apart_s)
        assert first.poll() is None, "the first run ended before the second started"
    t0 = time.monotonic()
    second = _start_up(tmp_path / "b", run_id, args)
    try:
        results = {}
        for name, p in (("b", second), ("a", first)):
            out, err = p.communicate(timeout=180)
            results[name] = (p.returncode, out, err, time.monotonic() - t0)
        codes = sorted(r[0] for r in results.values())
        assert codes == [0, 2], {n: (r[0], r[2]) for n, r in results.items()}
        refused = next(n for n, r in results.items() if r[0] == 2)
        ran = "a" if refused == "b" else "b"
        if apart_s:
            assert refused == "b"
        err = results[refused][2]
        print(f"run id twice ({apart_s:g} s apart): exit 2 after {results[refused][3]:.1f} s: "
              f"{err.strip()}")
        lines = err.strip().splitlines()
        assert len(lines) == 1 and f"--run-id {run_id}: a run with this id is live" in lines[0]
        assert "Traceback" not in err
        assert not (tmp_path / refused / "timeseries.csv").exists()
        assert not (tmp_path / refused / "summary.json").exists()
        if apart_s:  # refused while the first still runs
            assert results["b"][3] < results["a"][3]
        assert (tmp_path / ran / "timeseries.csv").read_bytes() == _sim_csv(tmp_path / "sim",
                                                                            duration)
    finally:
        _end(first, [])
        _end(second, [])
    left = run_processes(run_id)
    kill_all([p.pid for p in left])
    assert left == []


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_forged_stop_ends_the_run_loudly(tmp_path, router, clock):
    """Before: one forged `stop` on swarmrt/<run>/control: every robot exited, the plant ran on
    alone, exit 0, complete true. Now: exit non-zero, the message names the order, its tick and
    the Zenoh session that sent it."""
    from swarmrt import keys, messages
    from swarmrt.runtime.zconfig import ZenohOptions, open_session

    run_id = f"t-forgedstop-{clock}-{os.getpid()}"
    out = tmp_path / "up"
    up = _start_up(out, run_id, ["--connect", router, "--duration", "60", "--clock", clock])
    session = open_session(ZenohOptions(connect=(router,)))
    try:
        _wait_rows(out / "timeseries.csv", 300, up)
        assert up.poll() is None
        session.put(keys.control(run_id), messages.encode(
            {"v": messages.SCHEMA_VERSION, "kind": "event", "t": 0.0, "what": "stop",
             "robot": None, "detail": {}}))
        _, err = up.communicate(timeout=120)
        print(f"forged stop ({clock}): exit {up.returncode}: {err.strip().splitlines()[-1]}")
        assert up.returncode not in (0, None, 3), err
        assert "obeyed a stop order at tick" in err and "not from the supervisor" in err, err
        # the sender named as Zenoh carries it: this session's id, in the sample's timestamp
        assert f"from Zenoh session {session.zid()}" in err, err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is False and "stop order" in summary["error"]
    finally:
        session.close()
        _end(up, [])
    left = run_processes(run_id)
    kill_all([p.pid for p in left])
    assert left == []


@pytest.fixture
def small_disk(tmp_path):
    """A 200 kB tmpfs of this test's own (root only), unmounted at the end."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=200k", "tmpfs", str(mnt)],
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {res.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_a_full_disk_ends_the_run_naming_the_path(tmp_path, small_disk):
    """Before: a hang at 243 rows, every process asleep, logs empty, a 0-byte summary.json.tmp
    left. Now: non-zero within 10 s of the disk filling, one line naming the folder, no .tmp."""
    out = small_disk / "run"
    up = _start_up(out, f"t-diskfull-{os.getpid()}", ["--duration", "60"])
    pids: list[int] = []
    try:
        _wait_rows(out / "timeseries.csv", 1, up)
        pids = [p.pid for p in descendants(up.pid)]
        while os.statvfs(small_disk).f_bavail > 0 and up.poll() is None:
            time.sleep(0.02)
        full_at = time.monotonic()
        _, err = up.communicate(timeout=120)
        took = time.monotonic() - full_at
        print(f"full disk: up exit {up.returncode} {took:.1f} s after it filled: "
              f"{err.strip().splitlines()[-1]}")
        assert up.returncode not in (0, None), err
        assert took < END_WITHIN_S, f"ended {took:.1f} s after the disk filled"
        errors = [ln for ln in err.splitlines() if ln.startswith("error:")]
        assert errors == [f"error: no space left on the device of {out}: the record stops at "
                          f"tick {errors[0].split('tick ')[1].split(' ')[0]} — fix: free space, "
                          "or --out on another disk"], err
        assert "Traceback" not in err
        assert not list(out.rglob("*.tmp"))
    finally:
        _end(up, pids)
    assert wait_gone(pids, 5.0) == []


def test_a_forged_next_tick_pose_flood_never_hangs_the_run(tmp_path, router):
    """Before: one forged pose for R2 carrying tick k+1 at each clock k ≥ 300 deadlocked the
    lockstep swarm (the forgery replaced the pending pose k; the record stopped at ~300 and `up`
    hung). Now the run ends at once with an error naming R2, the tick and the forgery."""
    from swarmrt import keys, messages
    from swarmrt.runtime.zconfig import ZenohOptions, open_session

    run_id = f"t-forgedpose-{os.getpid()}"
    out = tmp_path / "up"
    up = _start_up(out, run_id, ["--connect", router, "--duration", "60"])
    session = open_session(ZenohOptions(connect=(router,)))
    pose_key = keys.pose(run_id, "R2")

    def forge(sample) -> None:
        try:
            k = messages.decode(sample.payload.to_bytes(), "clock")["k"]
        except messages.BadMessage:
            return
        if k >= 300:
            session.put(pose_key, messages.pose("R2", k + 1, (k + 1) * 0.01, (1.0, 2.0, 3.0)))

    sub = session.declare_subscriber(keys.clock(run_id), forge)
    try:
        _, err = up.communicate(timeout=180)
        print(f"forged pose flood: exit {up.returncode}: {err.strip().splitlines()[-1]}")
        assert up.returncode not in (0, None, 3), err
        assert "robot R2" in err and "two different messages for the pose of tick" in err, err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is False and "R2" in summary["error"]
        rows = summary["recorded_ticks"]
        assert 300 <= rows < 6001, rows
    finally:
        sub.undeclare()
        session.close()
        _end(up, [])
    left = run_processes(run_id)
    kill_all([p.pid for p in left])
    assert left == []


def test_a_full_disk_under_sim_is_one_line(small_disk):
    """`swarmrt sim` on the same full disk: before, a 10-line OSError traceback."""
    out = small_disk / "run"
    res = subprocess.run([sys.executable, "-m", "swarmrt.cli", "sim", str(TRIANGLE), "--out",
                          str(out), "--duration", "20"], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [
        f"error: cannot write the run folder {out} (No space left on device) — fix: free "
        "space, or --out on another disk"], res.stderr
    assert not list(out.rglob("*.tmp"))

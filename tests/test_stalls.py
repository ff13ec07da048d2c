"""Lockstep integrity under stalls: a process that is slow or frozen is waited for, and the run
stays byte-identical to ``swarmrt sim``; a stall longer than ``--stall-timeout`` ends the run
loudly; a robot that dies without a planned restart makes the run *degraded* (exit code 3).

Stalls are made the way a loaded machine or a debugger makes them: SIGSTOP, a pause, SIGCONT.
Every assertion is byte equality, an exit code or a counter — nothing depends on how busy the
host is.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import psutil
import pytest

from tests.proctools import descendants, kill_all, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
ROLES = ["R0", "R1", "R2", "R3", "plant", "router", "supervisor"]
STALLS_S = (0.5, 1.5, 3.0, 10.0)
DURATION = 10.0  # 1,001 ticks: the four stalls fall at seeded ticks among them
PARALLEL = len(ROLES)  # frozen runs at a time: all of them

pytestmark = [pytest.mark.processes, pytest.mark.slow]


def _sim(tmp: Path, args: list[str]) -> Path:
    out = tmp / "sim"
    subprocess.run([sys.executable, "-m", "swarmrt.cli", "sim", str(TRIANGLE), "--out", str(out),
                    *args], check=True, capture_output=True, timeout=120)
    return out / "timeseries.csv"


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory) -> bytes:
    return _sim(tmp_path_factory.mktemp("stall-sim"), ["--duration", str(DURATION)]).read_bytes()


def _start_up(out: Path, run_id: str, args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(out),
         "--run-id", run_id, "--no-progress", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )


def _role_of(p: psutil.Process) -> str:
    try:
        cmd = p.cmdline()
    except psutil.Error:
        return ""
    if "--robot" in cmd:
        return cmd[cmd.index("--robot") + 1] if "--standby" not in cmd else ""
    mod = cmd[cmd.index("-m") + 1] if "-m" in cmd else ""
    return mod.rsplit(".", 1)[-1]


def _find(up: subprocess.Popen, role: str, timeout: float = 60.0) -> psutil.Process:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for p in descendants(up.pid):
            if _role_of(p) == role:
                return p
        if up.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"no {role} process under swarmrt up (exit {up.poll()})")


def _rows(csv: Path) -> int:
    try:
        with csv.open("rb") as fh:
            return max(0, sum(1 for _ in fh) - 1)
    except FileNotFoundError:
        return 0


def _wait_rows(csv: Path, n: int, up: subprocess.Popen, timeout: float = 120.0,
               poll: float = 0.01) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = _rows(csv)
        if got >= n or up.poll() is not None:
            return got
        time.sleep(poll)
    raise AssertionError(f"the run did not reach tick {n} in {timeout:g} s")


def _freeze(p: psutil.Process, seconds: float) -> None:
    p.send_signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)
    finally:
        with contextlib.suppress(psutil.Error):
            p.send_signal(signal.SIGCONT)


def _end(up: subprocess.Popen, pids: list[int]) -> None:
    for pid in pids:  # a test that failed half-way may leave a process stopped
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.kill(pid, signal.SIGCONT)
    if up.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(up.pid, signal.SIGKILL)
        up.wait(timeout=10)
    kill_all(pids)


def _frozen_run(tmp: Path, role: str) -> dict:
    """One lockstep run of the triangle whose ``role`` is SIGSTOPped four times (0.5 / 1.5 / 3 /
    10 s) at seeded random ticks; what the test checks, with every process of it ended."""
    rng = random.Random(f"stall-{role}")
    ticks = sorted(rng.sample(range(50, int(DURATION * 100) - 100), len(STALLS_S)))
    out = tmp / "up"
    up = _start_up(out, f"t-stall-{role}-{os.getpid()}", ["--duration", str(DURATION)])
    pids: list[int] = []
    try:
        victim = _find(up, role)
        _wait_rows(out / "timeseries.csv", 1, up, poll=0.05)
        pids = [p.pid for p in descendants(up.pid)]
        for k, seconds in zip(ticks, STALLS_S, strict=True):
            if _wait_rows(out / "timeseries.csv", k, up, poll=0.05) < k:
                break  # the run ended early: the assertions say how
            _freeze(victim, seconds)
        _, err = up.communicate(timeout=180)
    finally:
        _end(up, pids)
    summary = out / "summary.json"
    return {"ticks": ticks, "code": up.returncode, "err": err,
            "csv": (out / "timeseries.csv").read_bytes(),
            "summary": json.loads(summary.read_text()) if summary.exists() else None,
            "left": wait_gone(pids, 5.0)}


@pytest.fixture(scope="module")
def frozen_runs(tmp_path_factory) -> dict[str, Future]:
    """The runs of every role, PARALLEL at a time: a freeze keeps a run idle for 15 s in all,
    and lockstep's byte equality does not depend on how busy the host is — so they share it."""
    tmp = tmp_path_factory.mktemp("stalls")
    with ThreadPoolExecutor(max_workers=PARALLEL) as pool:
        return {role: pool.submit(_frozen_run, tmp / role, role) for role in ROLES}


@pytest.mark.parametrize("role", ROLES)
def test_a_frozen_process_is_waited_for(sim_csv, frozen_runs, role):
    """SIGSTOP, 0.5 / 1.5 / 3 / 10 s, SIGCONT — four times in one lockstep run, at seeded random
    ticks: the record is byte-identical to sim's and the run exits 0."""
    run = frozen_runs[role].result()
    assert run["code"] == 0, run["err"]
    assert run["csv"] == sim_csv, (
        f"{role} frozen at ticks {run['ticks']}: the record differs from sim's")
    assert run["summary"]["complete"] is True and not run["summary"].get("degraded")
    assert run["left"] == []


@contextlib.contextmanager
def _running(tmp: Path, name: str, args: list[str], victim: str, rows: int):
    """``swarmrt up`` with ``args``, once it has recorded ``rows`` rows: (up, the victim's
    process, the run folder); every process ended and checked gone afterwards."""
    out = tmp / "up"
    up = _start_up(out, f"t-{name}-{os.getpid()}", args)
    pids: list[int] = []
    try:
        proc = _find(up, victim)
        _wait_rows(out / "timeseries.csv", rows, up)
        pids = [p.pid for p in descendants(up.pid)]
        yield up, proc, out
    finally:
        _end(up, pids)
    assert wait_gone(pids, 5.0) == []


def test_a_stall_beyond_the_stall_timeout_ends_the_run_loudly(tmp_path):
    args = ["--duration", "600", "--stall-timeout", "5"]
    with _running(tmp_path, "stalltimeout", args, "R2", 200) as (up, victim, out):
        victim.send_signal(signal.SIGSTOP)
        t0 = time.monotonic()
        try:
            _, err = up.communicate(timeout=30)
        finally:
            with contextlib.suppress(psutil.Error):
                victim.send_signal(signal.SIGCONT)
        took = time.monotonic() - t0
        assert up.returncode not in (0, None)
        assert took < 6.0, f"ended {took:.1f} s after the stall began"
        assert "R2" in err and "stall" in err.lower(), err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is False
        assert "R2" in summary.get("error", ""), summary.get("error")


def test_an_unplanned_death_is_degraded(tmp_path):
    with _running(tmp_path, "degraded", ["--duration", "8"], "R2", 300) as (up, victim, out):
        victim.send_signal(signal.SIGKILL)
        stdout, err = up.communicate(timeout=120)
        assert up.returncode == 3, err  # EXIT_DEGRADED
        summary = json.loads((out / "summary.json").read_text())
        assert summary["degraded"] is True
        (lost,) = summary["lost"]
        assert lost["robot"] == "R2" and "SIGKILL" in lost["how"]
        assert 300 <= lost["tick"] <= 800 and lost["missed_ticks"] == 801 - lost["tick"]
        assert "degraded" in stdout and "R2" in stdout
        assert "robot R2" in err and "SIGKILL" in err  # said when it happens, too


def test_a_planned_crash_with_restart_is_not_degraded(tmp_path):
    out = tmp_path / "up"
    up = _start_up(out, f"t-planned-{os.getpid()}",
                   ["--duration", "8", "--fault", "crash robot=R2 at=3 restart=true"])
    try:
        _, err = up.communicate(timeout=120)
        assert up.returncode == 0, err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is True and summary["degraded"] is False
        assert [c["robot"] for c in summary["faults"]["crashes"]] == ["R2"]
    finally:
        _end(up, [])


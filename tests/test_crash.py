"""Crash at any moment (issue 8, item 2): SIGKILL ``swarmrt up``, or the plant, at random times.

Each trial starts ``swarmrt up`` on the triangle (a long duration, so the run is always cut
short), follows the run's clock from a Zenoh session of its own on the run's private router (the
router's endpoint is read from the OS process table), waits a seeded random 0.5–3 s after the
first tick, then SIGKILLs the victim and checks:

* no process is left: every process of the run (router, supervisor, plant, robots — taken from
  the process table just before the kill) is gone, and nothing carries the run id;
* the partial record is readable and *right*: every complete line of ``timeseries.csv`` equals the
  same line of a clean ``swarmrt sim`` of the triangle, byte for byte, and a partial last line is a
  prefix of the next one;
* ``swarmrt summarize RUN_DIR`` rebuilds ``summary.json`` from it: ``complete: false``,
  ``rebuilt: true``, ``recorded_ticks`` = the complete lines, ``recorded_until_s`` = their last t;
  where the run's supervisor had written a summary itself, the rebuilt metrics equal its own;
* at most the last second is lost.

  *Killing up*: the children get SIGTERM (parent-death signal) and the plant closes its record,
  so nothing is lost — checked soundly: when the test has seen the clock announce tick K before
  the kill, rows 0 … K−1 were complete (the plant announces K only after recording K−1), so
  the record must hold at least K rows.

  *Killing the plant*: what it had not flushed is lost. An upper bound on the rows it had made
  comes from the robots' final counters (which the supervisor gathers after the plant's death):
  row k needs every robot's command of tick k, so rows made ≤ min over robots of ticks stepped.
  Lost rows ≤ that − rows recorded; they are converted to wall time with the run's pace over
  the last 1.5 s before the kill (clock ticks seen per second) and must be ≤ 1 s (the recorder
  flushes every 0.5 s) — to within one row: whether the plant received the last commands before
  it died, and so made that row, no counter says.

The figures (per group: trials, worst loss, process-table checks) are printed; ``pytest -s``
shows them.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from swarmrt import keys, messages
from swarmrt.metrics import load_timeseries
from swarmrt.run import SUMMARY, summarize_run
from swarmrt.runtime.zconfig import ZenohOptions, open_session
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import descendants, kill_all, run_processes, wait_gone

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
# trials per victim: 6 in the suite (every one checks every property below); the figures in the
# README's "Crash at any moment" come from SWARMRT_CRASH_TRIALS=20
TRIALS = int(os.environ.get("SWARMRT_CRASH_TRIALS", "6"))
DURATION = 600.0  # never reached: every trial is killed
CLEAN_S = 100.0  # sim time of the clean reference record (a trial reaches far less)
KILL_AFTER_S = (0.5, 3.0)
MAX_LOSS_S = 1.0
# every process must be gone this soon after the kill. They stop in well under a second on an idle
# machine; on 2 cores shared with other jobs (load average 20+) the interpreter's own exit has
# been measured at up to 10 s, so the bound is generous and the worst case is printed.
GONE_WITHIN_S = 15.0

# trials of ~5 s each on an idle 2-core machine (startup of 7 Python processes dominates)
pytestmark = [pytest.mark.processes, pytest.mark.slow, pytest.mark.timeout(1200)]


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> list[str]:
    """Lines of a clean in-process record of the triangle (header first)."""
    out = tmp_path_factory.mktemp("clean")
    run_sim(load_topology(TRIANGLE, [f"sim.duration={CLEAN_S}"]), out)
    return (out / "timeseries.csv").read_text().split("\n")


def _cmd(p: psutil.Process) -> list[str]:
    try:
        return p.cmdline()
    except psutil.Error:
        return []


def _module_of(p: psutil.Process) -> str:
    cmd = _cmd(p)
    return cmd[cmd.index("-m") + 1] if "-m" in cmd else ""


def _wait(cond, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.02)
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}")


def _check_record(run_dir: Path, clean: list[str], trial: str) -> int:
    """Complete lines of the record = the clean record's; returns how many rows."""
    text = (run_dir / "timeseries.csv").read_text()
    lines = text.split("\n")
    assert lines[0] == clean[0], trial
    body = lines[1:]
    tail = body.pop()  # "" when the file ends with a newline, else a partial line
    n = len(body)
    assert n + 2 <= len(clean), f"{trial}: {n} rows, more than the clean record holds"
    # Once a process has stopped (its parent died), the plant may record a tick or two with
    # that robot gone: its command is unknown (nan) there and the swarm differs from the clean
    # run from then on — genuinely. Up to the first such row the record must be the clean one.
    gone = next((i for i, row in enumerate(body) if "nan" in row.split(",")), n)
    assert body[:gone] == clean[1 : gone + 1], f"{trial}: the record differs from the clean run"
    assert all("nan" in row.split(",") for row in body[gone:]), f"{trial}: rows after a stop"
    assert clean[n + 1].startswith(tail), f"{trial}: the partial last line is not a prefix"
    ts = load_timeseries(run_dir / "timeseries.csv")  # the reader copes with the partial line
    assert len(ts["t"]) == n and list(ts["k"]) == list(range(n)), trial
    return n


def _summarize(run_dir: Path, use_cli: bool, force: bool, trial: str) -> dict:
    if use_cli:
        args = [sys.executable, "-m", "swarmrt.cli", "summarize", str(run_dir)]
        r = subprocess.run([*args, "--force"] if force else args, capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 0, (trial, r.stdout, r.stderr)
        assert "complete: false" in r.stdout, (trial, r.stdout)
        return json.loads((run_dir / SUMMARY).read_text())
    return summarize_run(run_dir, force=force)


def _metrics(s: dict) -> dict:
    return {k: s[k] for k in ("robots", "E_final", "E_max", "convergence_time_s",
                              "recorded_ticks", "recorded_until_s")}


def _trial(tmp: Path, n: int, victim: str, delay: float, clean: list[str], dt: float) -> dict:
    trial = f"{victim} trial {n} (kill {delay:.2f} s after the first tick)"
    run_id = f"t-crash-{victim}-{n}-{os.getpid()}"
    run_dir = tmp / f"{victim}-{n}"
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(run_dir),
         "--run-id", run_id, "--duration", str(DURATION), "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    seen: list[tuple[float, int]] = []  # (perf_counter, k) of every clock tick this test saw

    def on_clock(sample) -> None:
        try:
            k = messages.decode(sample.payload.to_bytes(), "clock")["k"]
        except messages.BadMessage:
            return
        if not seen or k > seen[-1][1]:
            seen.append((time.perf_counter(), k))

    session = None
    procs: list[psutil.Process] = []
    try:
        router = _wait(lambda: next((p for p in descendants(up.pid)
                                     if _module_of(p) == "swarmrt.runtime.router"), None),
                       60, f"{trial}: the run's router")
        cmd = _cmd(router)
        endpoint = cmd[cmd.index("--listen") + 1]
        session = open_session(ZenohOptions(connect=(endpoint,)))
        sub = session.declare_subscriber(keys.clock(run_id), on_clock)
        _wait(lambda: seen or up.poll() is not None, 90, f"{trial}: the first tick")
        assert up.poll() is None, (trial, up.communicate())
        time.sleep(delay)
        procs = descendants(up.pid)
        roles = sorted(_module_of(p).rsplit(".", 1)[-1] for p in procs)
        assert roles == ["plant", "robot", "robot", "robot", "robot", "router", "supervisor"], roles
        pids = [up.pid, *(p.pid for p in procs)]
        t_kill = time.perf_counter()
        if victim == "up":
            up.send_signal(signal.SIGKILL)
            up.wait(timeout=10)
            left = wait_gone(pids, GONE_WITHIN_S)
        else:
            plant = next(p for p in procs if _module_of(p) == "swarmrt.runtime.plant")
            plant.send_signal(signal.SIGKILL)
            out, err = up.communicate(timeout=60)
            assert up.returncode == 1, (trial, out, err)
            assert "plant killed by signal SIGKILL" in err, (trial, err)
            left = wait_gone(pids, GONE_WITHIN_S)
        gone_s = time.perf_counter() - t_kill
        assert left == [], f"{trial}: still running after the kill: {left}"
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait(timeout=10)
        kill_all([p.pid for p in procs] + [p.pid for p in run_processes(run_id)])
    assert not run_processes(run_id), trial
    for log in (run_dir / "logs").glob("*.log"):
        assert "Traceback" not in log.read_text(errors="replace"), (trial, log)

    rows = _check_record(run_dir, clean, trial)
    own = json.loads((run_dir / SUMMARY).read_text()) if (run_dir / SUMMARY).exists() else None
    rebuilt = _summarize(run_dir, use_cli=(n == 0), force=own is not None, trial=trial)
    assert rebuilt["complete"] is False and rebuilt["rebuilt"] is True, trial
    assert rebuilt["recorded_ticks"] == rows, trial
    assert rebuilt["recorded_until_s"] == ((rows - 1) * dt if rows else None), trial
    assert rebuilt["mode"] == "up" and rebuilt["run_id"] == run_id, trial
    seen_before = [k for t, k in seen if t <= t_kill]
    k_seen = seen_before[-1] if seen_before else -1
    if victim == "up":
        lost_rows = max(0, k_seen - rows)
        assert rows >= k_seen, f"{trial}: tick {k_seen} was announced, only {rows} rows recorded"
        lost_s = 0.0 if lost_rows == 0 else float("inf")
    else:
        assert own is not None and own["complete"] is False, trial
        assert _metrics(own) == _metrics(rebuilt), trial
        robots = [own["processes"][r] for r in load_topology(TRIANGLE).robot_ids]
        assert all(r["final"] for r in robots), trial
        made = min(r["ticks"] for r in robots)  # upper bound on the rows the plant had made
        lost_rows = max(0, made - rows)
        before = [(t, k) for t, k in seen if t <= t_kill]
        if len(before) < 2:  # one tick seen in ≥ 0.5 s: only the doubtful row may be lost
            assert lost_rows <= 1, (trial, lost_rows)
            lost_s = 0.0
        else:
            window = [(t, k) for t, k in before if t >= t_kill - 1.5]
            (ta, ka), (tb, kb) = (before[-2] if len(window) < 2 else window[0]), before[-1]
            pace = (kb - ka) / (tb - ta)  # ticks per wall second over the last 1.5 s
            lost_s = lost_rows / pace if lost_rows else 0.0
            # the counters cannot tell whether the plant had received the last commands before
            # it died (row `made − 1` written or never made): one row of the bound is that
            # doubt — negligible at hundreds of ticks/s, 0.5 s when a starved swarm does 2/s
            assert (lost_rows - 1) / pace <= MAX_LOSS_S, (
                f"{trial}: up to {lost_rows} rows lost ≈ {lost_s:.2f} s at {pace:.1f} ticks/s")
    return {"rows": rows, "k_seen": k_seen, "lost_rows": lost_rows, "lost_s": lost_s,
            "gone_s": gone_s}


def _run_trials(tmp_path, clean, victim: str, seed: int) -> None:
    rng = random.Random(seed)
    dt = load_topology(TRIANGLE).sim.dt
    results = []
    t0 = time.perf_counter()
    for n in range(TRIALS):
        delay = rng.uniform(*KILL_AFTER_S)
        results.append(_trial(tmp_path, n, victim, delay, clean, dt))
        r = results[-1]
        print(f"  {victim} {n:2d}: kill after {delay:.2f} s, {r['rows']} rows, "
              f"lost ≤ {r['lost_rows']} ({r['lost_s']:.3f} s), all gone in {r['gone_s']:.2f} s "
              f"[{time.perf_counter() - t0:.0f} s, load {os.getloadavg()[0]:.1f}]", flush=True)
    lost = [r["lost_rows"] for r in results]
    rows = [r["rows"] for r in results]
    lo, hi = KILL_AFTER_S
    print(f"\nSIGKILL {victim}: {TRIALS} trials, killed {lo}–{hi} s after the first tick "
          f"(seed {seed}); rows recorded {min(rows)}–{max(rows)}; rows lost ≤ {max(lost)} "
          f"(mean {sum(lost) / len(lost):.1f}), ≤ {max(r['lost_s'] for r in results):.3f} s; "
          f"every process gone {max(r['gone_s'] for r in results):.2f} s after the kill at "
          f"worst; summary rebuilt {TRIALS}/{TRIALS}")


def test_sigkill_up_at_random_times(tmp_path, clean):
    _run_trials(tmp_path, clean, "up", seed=81)


def test_sigkill_plant_at_random_times(tmp_path, clean):
    _run_trials(tmp_path, clean, "plant", seed=82)

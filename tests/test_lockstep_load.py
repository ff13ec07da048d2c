"""Lockstep on a loaded machine: busy loops on both cores, a lossy scenario, ten runs in a row —
every record byte-identical to ``swarmrt sim``'s.

Under load a process can be starved for seconds (start-up imports, the GIL held by another
thread while Zenoh's receiving thread waits for it). With the old 1 s lease that was taken for a
death: robots were declared lost at t = 0, came back out of step, and a run ended with
E_final = 2511 while reporting success. Nothing here depends on how fast the host is: the
assertion is byte equality (or a loud failure).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from tests.proctools import run_processes

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"
ARGS = ["--duration", "10", "--set", "sim.seed=7", "--fault", "loss links=* rate=0.3"]
RUNS = 10

pytestmark = [pytest.mark.processes, pytest.mark.slow]


def _busy_loops(n: int, seconds: int) -> list[subprocess.Popen]:
    """``n`` CPU burners, each ended by ``timeout`` even if this test dies."""
    return [subprocess.Popen(["timeout", str(seconds), sys.executable, "-c", "while True: pass"],
                             start_new_session=True) for _ in range(n)]


def test_lossy_lockstep_runs_on_busy_cores_equal_sim(tmp_path):
    sim = tmp_path / "sim"
    subprocess.run([sys.executable, "-m", "swarmrt.cli", "sim", str(TRIANGLE), "--out", str(sim),
                    *ARGS], check=True, capture_output=True, timeout=120)
    expected = (sim / "timeseries.csv").read_bytes()
    burners = _busy_loops(os.cpu_count() or 2, 900)
    run_ids = []
    try:
        for i in range(RUNS):
            out, run_id = tmp_path / f"up{i}", f"t-load-{os.getpid()}-{i}"
            run_ids.append(run_id)
            res = subprocess.run(
                [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(out),
                 "--run-id", run_id, "--no-progress", *ARGS],
                capture_output=True, text=True, timeout=300)
            assert res.returncode == 0, f"run {i}: {res.stderr}"
            assert (out / "timeseries.csv").read_bytes() == expected, f"run {i} differs from sim"
    finally:
        for b in burners:
            if b.poll() is None:
                os.killpg(b.pid, signal.SIGKILL)
            b.wait(timeout=10)
    assert not [p for r in run_ids for p in run_processes(r)]

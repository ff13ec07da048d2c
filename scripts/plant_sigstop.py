"""Stop the plant of a real-time run with SIGSTOP for a while, then SIGCONT.

    python scripts/plant_sigstop.py OUT [--at 20] [--stop 3] [--duration 60] [-- UP_ARGS…]

Starts ``swarmrt up topologies/triangle.toml --clock realtime`` into OUT, waits until the record
reaches simulation time ``--at``, stops the plant process for ``--stop`` s, resumes it, waits for
the run's end, then prints ``scripts/rtcheck.py OUT --mark AT``. Every process it started is
ended (its process group) before it returns.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]


def _rows(csv: Path) -> int:
    try:
        with csv.open("rb") as fh:
            return max(0, sum(1 for _ in fh) - 1)
    except FileNotFoundError:
        return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("out", type=Path)
    p.add_argument("--at", type=float, default=20.0)
    p.add_argument("--stop", type=float, default=3.0)
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("up_args", nargs="*")
    ns = p.parse_args(argv)
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(ROOT / "topologies" / "triangle.toml"),
         "--clock", "realtime", "--duration", str(ns.duration), "--out", str(ns.out), "--force",
         "--no-progress", *ns.up_args], start_new_session=True)
    try:
        csv = ns.out / "timeseries.csv"
        while _rows(csv) < round(ns.at / 0.01) and up.poll() is None:
            time.sleep(0.01)
        plant = next(c for c in psutil.Process(up.pid).children(recursive=True)
                     if "swarmrt.runtime.plant" in " ".join(c.cmdline()))
        plant.send_signal(signal.SIGSTOP)
        t0 = time.monotonic()
        time.sleep(ns.stop)
        plant.send_signal(signal.SIGCONT)
        print(f"plant {plant.pid} stopped for {time.monotonic() - t0:.2f} s at t = {ns.at:g} s",
              flush=True)
        up.wait(timeout=ns.duration * 3 + 60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(up.pid, signal.SIGCONT)
            os.killpg(up.pid, signal.SIGKILL)
        up.wait()
    return subprocess.call([sys.executable, str(ROOT / "scripts" / "rtcheck.py"), str(ns.out),
                            "--mark", str(ns.at)])


if __name__ == "__main__":
    sys.exit(main())

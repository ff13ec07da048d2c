"""CPU cost of one zenoh-python ``put`` when paced (one message per wake-up) vs in a burst.

Run by hand: ``python benchmarks/zenoh_wakeup_cost.py``. Starts a ``swarmrt router`` on a free
loopback port and a subscriber process (so that puts are really sent), then measures this
process's CPU time (all threads: ``resource.getrusage``) per ``put`` of a 77-byte payload:

* in a burst (zenoh's tx runtime stays awake),
* paced at 1 kHz (each put wakes the tx runtime: a ``write`` on its waker, a thread wake-up),
* paced at 1 kHz, two puts back to back (what a robot does per tick: estimate + command).

The pacing loop's own CPU is measured separately (the same loop without puts) and subtracted.
Figures are for docs/benchmarks.md ("the cost is per message wake-up, not per byte").
"""

from __future__ import annotations

import resource
import subprocess
import sys
import time

from swarmrt.runtime.zconfig import ZenohOptions, free_port, open_session

PAYLOAD = bytes(77)
SUBSCRIBER = """
import sys, time
from swarmrt.runtime.zconfig import ZenohOptions, open_session
s = open_session(ZenohOptions(connect=(sys.argv[1],)))
sub = s.declare_subscriber("bench/**", lambda sample: None)
print("ready", flush=True)
sys.stdin.readline()
sub.undeclare()
s.close()
"""


def cpu_s() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def paced(n: int, gap_s: float, action) -> float:
    """CPU seconds of ``n`` iterations at one per ``gap_s`` (0: as fast as possible)."""
    c0, due = cpu_s(), time.perf_counter()
    for _ in range(n):
        if gap_s:
            due += gap_s
            while (left := due - time.perf_counter()) > 0:
                time.sleep(left * 0.8 if left > 2e-4 else 0)
        action()
    return cpu_s() - c0


def main() -> int:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs = []
    try:
        router = subprocess.Popen([sys.executable, "-m", "swarmrt.runtime.router", "--listen",
                                   endpoint], stdout=subprocess.PIPE, text=True)
        procs.append(router)
        router.stdout.readline()
        sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, endpoint], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
        procs.append(sub)
        sub.stdout.readline()
        session = open_session(ZenohOptions(connect=(endpoint,)))
        try:
            pub = session.declare_publisher("bench/a")
            time.sleep(0.5)

            def one() -> None:
                pub.put(PAYLOAD)

            def two() -> None:
                pub.put(PAYLOAD)
                pub.put(PAYLOAD)

            for _ in range(2):
                for name, n, gap, action in (("burst", 20000, 0.0, one),
                                             ("paced 1 kHz", 2000, 1e-3, one),
                                             ("paced 1 kHz, two back to back", 2000, 1e-3, two)):
                    idle = paced(n, gap, lambda: None)
                    used = paced(n, gap, action) - idle
                    print(f"{name:32s} {used / n * 1e6:7.1f} µs CPU per iteration "
                          "(this process, all threads)")
            pub.undeclare()
        finally:
            session.close()
        sub.stdin.write("\n")
        sub.stdin.flush()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())

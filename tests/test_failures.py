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
import time
from pathlib import Path

import pytest

from tests.proctools import descendants, wait_gone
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
        assert up.returncode not in (0, None), err
        assert took < END_WITHIN_S, f"ended {took:.1f} s after the router died"
        assert "router" in err and "SIGKILL" in err, err
        summary = json.loads((out / "summary.json").read_text())
        assert summary["complete"] is False and "router" in summary["error"]
        assert not list(out.glob("*.tmp"))
    finally:
        _end(up, pids)
    assert wait_gone(pids, 5.0) == []

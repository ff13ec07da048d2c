"""Progress over a count of jobs (sweeps, experiments): done/total, elapsed, remaining."""

from __future__ import annotations

import io
import re

from rich.console import Console

from swarmrt import console as C


def test_eta_is_the_mean_time_per_job_times_the_jobs_left():
    assert C.eta_s(0, 10, 5.0) is None
    assert C.eta_s(4, 10, 8.0) == 12.0
    assert C.eta_s(10, 10, 8.0) == 0.0
    assert C.clock_text(None) == "-:--:--"
    assert C.clock_text(3725.4) == "1:02:05"


def test_lines_when_not_a_terminal(monkeypatch):
    clock = iter([100.0, 104.0, 108.0, 110.0, 111.0])  # start, then one reading per update
    monkeypatch.setattr(C.time, "perf_counter", lambda: next(clock))
    buf = io.StringIO()
    with C.count_progress(Console(file=buf, width=200), "sweep", enabled=False) as update:
        update(1, 4, "run 0 ok")
        update(2, 4, "run 1 ok")
        update(1, 2, "second batch: run 0 ok")  # a new batch starts where the last one ended
        update(2, 2, "second batch: run 1 ok")
    lines = buf.getvalue().splitlines()
    assert lines == [
        "[1/4] run 0 ok (0:00:04 elapsed, 0:00:12 left)",
        "[2/4] run 1 ok (0:00:08 elapsed, 0:00:08 left)",
        "[1/2] second batch: run 0 ok (0:00:10 elapsed, 0:00:02 left)",
        "[2/2] second batch: run 1 ok (0:00:11 elapsed, 0:00:00 left)",
    ]
    assert all(re.match(r"\[\d+/\d+\] ", ln) for ln in lines)

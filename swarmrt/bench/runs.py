"""Timed runs for the benchmark: ``swarmrt up`` (lockstep and real time) and the in-process
simulator on the same scenario file, plus peak memory of every child process.

Real-time factor (RTF) = simulated seconds / wall seconds of the tick loop: for ``swarmrt up`` the
supervisor's ``wall_time_s`` (first clock message → ``run_end``), for the simulator its own
``wall_time_s`` (the tick loop, recorder included, metrics excluded). Start-up (process spawn,
imports, Zenoh sessions, liveliness) and shutdown are measured apart: they do not scale with the
duration and would hide the per-tick cost in short runs.

Peak RSS: a sampler thread reads ``VmHWM`` (the kernel's high-water mark of resident memory) from
``/proc/<pid>/status`` of every descendant process every ``RSS_EVERY_S`` seconds; the last sample
before a process exits is its peak up to ≤ ``RSS_EVERY_S`` before the end.

CPU per tick: the same thread reads each process's user + system CPU time; the figure is the CPU
used between the first tick (a snapshot taken then) and the last sample, divided by the ticks, per
role (robot: summed over every robot process). Against the wall time per tick it says whether a run
is CPU-bound (CPU per tick ≈ cores × wall per tick) or waits on messages.
"""

from __future__ import annotations

import statistics
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import psutil

from swarmrt.runtime.up import UpOptions, run_up
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

RSS_EVERY_S = 0.25
WATCH_EVERY_S = 0.02


def read_vm_hwm_mb(pid: int) -> float | None:
    """Peak resident set size of ``pid`` [MB = 2^20 bytes], or None when it is gone."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        return None
    return None


def _role(cmdline: list[str]) -> str | None:
    for part in cmdline:
        if part.startswith("swarmrt.runtime."):
            role = part.rsplit(".", 1)[1]
            if role == "host":  # K robots in one process: counted as robot processes
                return "robot"
            return role if role in ("robot", "plant", "supervisor", "router") else None
    return None


class PeakMemory:
    """Samples peak RSS and CPU time of this process's descendants by role in a thread."""

    def __init__(self, every_s: float = RSS_EVERY_S, watch: Path | None = None,
                 last_tick: int | None = None):
        self.every_s = every_s
        self.watch = watch  # when this file appears, mark() (the plant's time series: tick 0)
        # when its row of tick ``last_tick`` is written, mark_end() (before shutdown's CPU)
        self.last_tick = last_tick
        self.cpu_end: dict[int, float] | None = None
        self.started_at: float | None = None
        self.peaks: dict[int, tuple[str, float]] = {}
        self.uss_mb: dict[int, tuple[str, float]] = {}
        self.cpu_last: dict[int, float] = {}
        self.cpu_mark: dict[int, float] | None = None
        self.ctx_last: dict[int, tuple[int, int]] = {}
        self.ctx_mark: dict[int, tuple[int, int]] = {}
        self.ctx_end: dict[int, tuple[int, int]] | None = None
        self._procs: dict[int, tuple[psutil.Process, str | None]] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-rss", daemon=True)

    def __enter__(self) -> PeakMemory:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _sample(self) -> dict[int, float]:
        """Sample every descendant once; return its CPU seconds so far by pid."""
        cpu: dict[int, float] = {}
        try:
            children = psutil.Process().children(recursive=True)
        except psutil.Error:
            return cpu
        for child in children:
            pid = child.pid
            if pid not in self._procs:
                try:
                    role = _role(child.cmdline())
                except psutil.Error:
                    continue
                if role is None:
                    # not (yet) a role: a child sampled between fork and exec still shows this
                    # process's command line; cached as None it was left out of every figure
                    # (the plant's CPU missing from a run at load 20–48). Asked again next time.
                    continue
                self._procs[pid] = (child, role)
            proc, role = self._procs[pid]
            mb = read_vm_hwm_mb(pid)
            if mb is not None and mb > self.peaks.get(pid, (role, 0.0))[1]:
                self.peaks[pid] = (role, mb)
            try:
                t = proc.cpu_times()
                cpu[pid] = t.user + t.system
                c = proc.num_ctx_switches()
                self.ctx_last[pid] = (c.voluntary, c.involuntary)
            except psutil.Error:
                continue
        self.cpu_last.update(cpu)
        return cpu

    def _run(self) -> None:
        next_sample = 0.0
        while not self._stop.is_set():
            if self.watch is not None and self.cpu_mark is None and self.watch.exists():
                self.started_at = time.perf_counter()
                self.mark()
            elif self.cpu_mark is not None and self.cpu_end is None and self._last_row_written():
                with self._lock:
                    self.cpu_end = self._sample()
                    self.ctx_end = dict(self.ctx_last)
            now = time.monotonic()
            if now >= next_sample:
                with self._lock:
                    self._sample()
                next_sample = now + self.every_s
            self._stop.wait(WATCH_EVERY_S)

    def _last_row_written(self) -> bool:
        """Whether the time series ends with the complete row of tick ``last_tick``."""
        if self.watch is None or self.last_tick is None:
            return False
        try:
            with self.watch.open("rb") as fh:
                fh.seek(0, 2)
                size = fh.tell()
                fh.seek(max(0, size - 65536))
                tail = fh.read()
        except OSError:
            return False
        if not tail.endswith(b"\n"):
            return False
        last = tail.rstrip(b"\n").rsplit(b"\n", 1)[-1]
        return last.startswith(f"{self.last_tick},".encode())

    def mark(self) -> None:
        """Snapshot CPU times now (at the first tick): :meth:`cpu_s` counts from here. Also
        reads every process's USS (memory private to it: what one more robot costs)."""
        with self._lock:
            self.cpu_mark = self._sample()
            self.ctx_mark = dict(self.ctx_last)
            for pid, (proc, role) in self._procs.items():
                if role is None:
                    continue
                try:
                    self.uss_mb[pid] = (role, proc.memory_full_info().uss / 2**20)
                except (psutil.Error, AttributeError):
                    continue

    def ctx_switches(self) -> dict[str, tuple[int, int]]:
        """Context switches (voluntary, involuntary) of each process's *main thread* (what
        /proc/PID/status counts) per role, from :meth:`mark` to the last sample: a robot's main
        thread sleeps once per message it waits for; involuntary = preempted because the cores
        were busy. Zenoh's own threads are not counted."""
        out: dict[str, tuple[int, int]] = {}
        end = self.ctx_end if self.ctx_end is not None else self.ctx_last
        for pid, (v0, i0) in self.ctx_mark.items():
            role = self._procs[pid][1]
            if role is None or pid not in end:
                continue
            v1, i1 = end[pid]
            v, i = out.get(role, (0, 0))
            out[role] = (v + v1 - v0, i + i1 - i0)
        return out

    def uss_by_role(self, role: str) -> list[float]:
        return sorted(mb for r, mb in self.uss_mb.values() if r == role)

    def by_role(self, role: str) -> list[float]:
        return sorted(mb for r, mb in self.peaks.values() if r == role)

    def cpu_s(self) -> dict[str, float]:
        """CPU seconds per role from :meth:`mark` to the last tick's row (or, if that was
        missed, the last sample, which then includes some shutdown); processes seen at mark."""
        out: dict[str, float] = {}
        if self.cpu_mark is None:
            return out
        # a process that had already exited when the end was sampled (the plant ends right after
        # its last row; under heavy load the watcher sees that row late) counts with its last
        # sample (≤ RSS_EVERY_S old) instead of not at all: 64 robots at load 60 lost the plant
        # and most robots from the figure
        end = dict(self.cpu_last)
        if self.cpu_end is not None:
            end.update(self.cpu_end)
        for pid, t0 in self.cpu_mark.items():
            role = self._procs[pid][1]
            if role is not None and pid in end:
                out[role] = out.get(role, 0.0) + end[pid] - t0
        return out


@dataclass
class UpRun:
    """One ``swarmrt up`` run: its summary and what the harness measured around it."""

    summary: dict[str, Any]
    startup_s: float | None
    total_s: float
    rss_mb: dict[str, list[float]] = field(default_factory=dict)
    cpu_s: dict[str, float] = field(default_factory=dict)
    ctx: dict[str, tuple[int, int]] = field(default_factory=dict)
    cpu_window_ok: bool = False  # the CPU window ended at the last tick's row (not later)

    @property
    def rtf(self) -> float:
        return float(self.summary["real_time_factor"])


def run_up_timed(path: Path, run_dir: Path, clock: str = "lockstep", peers: bool = False,
                 overrides: tuple[str, ...] = ()) -> UpRun:
    """``swarmrt up`` of the scenario file ``path`` (its own duration), with peak RSS sampled.

    No progress subscriber is opened (it would receive every clock message and load the machine):
    the start of the tick loop is taken as the moment the plant creates ``timeseries.csv`` (after
    every robot is up, right before tick 0), polled every ``WATCH_EVERY_S`` seconds.
    """
    from swarmrt.recorder import TIMESERIES

    topo = load_topology(path, list(overrides))
    watch = Path(run_dir) / TIMESERIES
    if watch.exists():  # a previous run in the same folder: tick 0 must be this run's
        watch.unlink()
    t0 = time.perf_counter()
    with PeakMemory(watch=watch, last_tick=topo.ticks) as mem:
        result = run_up(topo, path, run_dir, UpOptions(clock=clock, peers=peers,
                                                       overrides=overrides))
    total = time.perf_counter() - t0
    if result.error == "interrupted":  # run_up took the Ctrl-C / SIGTERM: stop the whole bench
        raise KeyboardInterrupt
    if result.error is not None or result.summary is None:
        raise RuntimeError(f"swarmrt up {path.name} ({clock}) failed: {result.error}")
    if not result.summary.get("real_time_factor"):
        raise RuntimeError(f"swarmrt up {path.name} ({clock}): summary has no real_time_factor")
    rss = {role: mem.by_role(role) for role in ("robot", "plant", "supervisor", "router")}
    rss["robot_uss"] = mem.uss_by_role("robot")
    startup = None if mem.started_at is None else mem.started_at - t0
    run = UpRun(result.summary, startup, total, rss, mem.cpu_s(), mem.ctx_switches())
    run.cpu_window_ok = mem.cpu_end is not None
    return run


def run_sim_timed(path: Path, run_dir: Path) -> dict[str, Any]:
    """The in-process simulator on the scenario file ``path``; returns its summary, with
    ``bench_cpu_s``: this process's CPU time over the tick loop (from tick 0 to the last tick,
    taken in the ``on_tick`` hook) — what the loop would take with a core to itself."""
    topo = load_topology(path)
    cpu: dict[str, float] = {}

    def on_tick(k: int, t: float, poses, outputs) -> None:
        if k == 0:
            cpu["first"] = time.process_time()
        cpu["last"] = time.process_time()

    summary = run_sim(topo, run_dir, topology_path=path, on_tick=on_tick).summary
    summary["bench_cpu_s"] = cpu["last"] - cpu["first"] if cpu else None
    return summary


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def lockstep_entry(runs: list[UpRun]) -> dict[str, Any]:
    """JSON entry of the lockstep runs of one N (medians over repeats)."""
    s = runs[0].summary
    ticks = int(s["ticks"])
    rtfs = [r.rtf for r in runs]
    walls = [float(r.summary["wall_time_s"]) for r in runs]
    robots = [mb for r in runs for mb in r.rss_mb.get("robot", [])]
    plant = [mb for r in runs for mb in r.rss_mb.get("plant", [])]
    uss = [mb for r in runs for mb in r.rss_mb.get("robot_uss", [])]
    startups = [r.startup_s for r in runs if r.startup_s is not None]
    return {
        "rtf": median(rtfs),
        "rtf_runs": rtfs,
        "duration_s": float(s["duration_s"]),
        "ticks": ticks,
        "tick_ms": 1e3 * median(walls) / max(1, ticks),
        "startup_s": median(startups) if startups else None,
        "total_s": median([r.total_s for r in runs]),
        "rss_mb_max": max(robots) if robots else None,
        "rss_mb_median": median(robots) if robots else None,
        "plant_rss_mb": max(plant) if plant else None,
        "robot_uss_mb_median": median(uss) if uss else None,
        "cpu_ms_per_tick": cpu_per_tick(runs[-1]),
        "rtf_cpu_bound": cpu_bound_rtf(cpu_per_tick(runs[-1]), float(s["dt"]), _cores()),
        "ctx_switches_per_tick": ctx_per_tick(runs[-1]),
        "cpu_window_ends_at_last_tick": runs[-1].cpu_window_ok,
        "repeats": len(runs),
    }


def _cores() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def cpu_per_tick(run: UpRun) -> dict[str, float]:
    """CPU milliseconds per tick by role (robot: all robots together) and in total."""
    ticks = max(1, int(run.summary["ticks"]))
    out = {role: 1e3 * s / ticks for role, s in sorted(run.cpu_s.items())}
    if out:
        out["total"] = sum(out.values())
    return out


def ctx_per_tick(run: UpRun) -> dict[str, dict[str, float]]:
    """Main-thread context switches per tick by role: voluntary (waits) and involuntary."""
    ticks = max(1, int(run.summary["ticks"]))
    return {role: {"voluntary": v / ticks, "involuntary": i / ticks}
            for role, (v, i) in sorted(run.ctx.items())}


def cpu_bound_rtf(cpu_ms_per_tick: dict[str, float], dt: float, cores: int) -> float | None:
    """The RTF the run could reach if it had ``cores`` idle cores and no latency:
    dt / (total CPU per tick / cores). An upper bound that ignores waiting on messages."""
    total = cpu_ms_per_tick.get("total")
    if not total:
        return None
    return dt / (total / 1e3 / cores)


def inprocess_entry(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    s = summaries[0]
    ticks = int(s["ticks"])
    rtfs = [float(x["real_time_factor"]) for x in summaries]
    walls = [float(x["wall_time_s"]) for x in summaries]
    cpus = [float(x["bench_cpu_s"]) for x in summaries if x.get("bench_cpu_s")]
    return {
        "rtf": median(rtfs),
        "rtf_runs": rtfs,
        "duration_s": float(s["duration_s"]),
        "ticks": ticks,
        "tick_ms": 1e3 * median(walls) / max(1, ticks),
        # the same loop timed in CPU seconds: what an idle core would give (noise-robust)
        "cpu_tick_ms": 1e3 * median(cpus) / max(1, ticks) if cpus else None,
        "rtf_cpu": float(s["duration_s"]) / median(cpus) if cpus else None,
        "repeats": len(summaries),
    }


def realtime_entry(run: UpRun) -> dict[str, Any]:
    """JSON entry of a real-time run, from summary.json's ``realtime`` block."""
    rt = run.summary.get("realtime") or {}
    jitter = rt.get("tick_jitter_ms") or {}
    lat = rt.get("cmd_latency_ms") or {}
    robots = run.rss_mb.get("robot", [])
    return {
        "deadline_miss_rate": rt.get("deadline_miss_rate"),
        "deadline_misses": rt.get("deadline_misses"),
        "jitter_p50_ms": jitter.get("p50"),
        "jitter_p99_ms": jitter.get("p99"),
        "jitter_max_ms": jitter.get("max"),
        "cmd_latency_p50_ms": lat.get("p50"),
        "cmd_latency_p99_ms": lat.get("p99"),
        "duration_s": float(run.summary["duration_s"]),
        "ticks": int(run.summary["ticks"]),
        "rss_mb_max": max(robots) if robots else None,
        "cpu_ms_per_tick": cpu_per_tick(run),
    }


def same_as_sim(path: Path, up_dir: Path, sim_dir: Path) -> bool:
    """Whether the in-process simulator's ``timeseries.csv`` of scenario ``path`` is the one
    of the ``swarmrt up`` run in ``up_dir``, byte for byte."""
    from swarmrt.recorder import TIMESERIES

    run_sim(load_topology(path), sim_dir, topology_path=path)
    return (Path(up_dir) / TIMESERIES).read_bytes() == (Path(sim_dir) / TIMESERIES).read_bytes()

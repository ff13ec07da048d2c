"""What ``swarmrt bench`` runs, in one invocation, so that every figure is comparable (ratios).

1. In-process simulator and ``swarmrt up --clock lockstep`` on generated N-robot scenarios
   (:mod:`swarmrt.bench.scenarios`): real-time factor, per-tick wall time, start-up, peak RSS of
   every robot process; ratio runtime / in-process.
2. ``swarmrt up --clock realtime`` at Ts = 0.01 s: deadline-miss rate and tick jitter (the
   plant's figures in summary.json's ``realtime`` block).
3. Estimate latency and throughput (:mod:`swarmrt.bench.transport`): swarmrt's receive path vs bare
   zenoh-python in the same run, and ZeroMQ / Cyclone DDS when installed (``.[bench]``).
4. Optionally (``--sim-targets``) the in-process targets: 100 robots × 60 s, and a 100-run sweep
   of the triangle on a pool of 2 worker processes.

Per-tick time vs N is fitted as ``tick_ms ≈ c · N^b`` (least squares in log–log) and ``b``
reported as the growth exponent.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from swarmrt.bench import runs, scenarios, skeleton, transport
from swarmrt.bench.report import machine_info

Log = Callable[[str], None]

DEFAULT_ROBOTS = (4, 16, 64, 128)
QUICK_ROBOTS = (4,)  # --quick without --robots: one small swarm (each count costs 3 `up` runs)
REALTIME_MAX_ROBOTS = 64
DT = 0.01
PARTS = frozenset({"inprocess", "lockstep", "peers", "realtime", "latency", "skeleton", "hosts"})
HOSTS_REALTIME_RUNS = 3  # real time with hosts: back to back, each reported
PEER_MAX_N = 16  # lockstep is also run with --zmode peer up to this many robots


@dataclass
class BenchConfig:
    """What to run. Durations are simulated seconds; ``quick`` shrinks everything (smoke test)."""

    robots: list[int] = field(default_factory=lambda: list(DEFAULT_ROBOTS))  # see for_cli
    realtime_robots: list[int] | None = None  # default: the robot counts ≤ 64
    quick: bool = False
    alternatives: bool = True
    sim_targets: bool = False
    triangle: Path | None = None  # the sweep's scenario; default topologies/triangle.toml if found
    workdir: Path | None = None  # keep run folders here (default: a temporary folder, removed)
    parts: frozenset[str] = PARTS  # which parts to run (all by default)
    # hosts part: robots per process (0: half the swarm, rounded up — two host processes)
    robots_per_process: int = 0

    def hosts_k(self, n: int) -> int:
        return self.robots_per_process or -(-n // 2)

    def lockstep_duration(self, n: int) -> float:
        if self.quick:
            return 0.5
        return 10.0 if n <= 4 else 5.0 if n <= 16 else 3.0 if n <= 64 else 2.0

    def inprocess_duration(self, n: int) -> float:
        return self.lockstep_duration(n) if self.quick else max(self.lockstep_duration(n), 5.0)

    def lockstep_repeats(self, n: int) -> int:
        return 1 if self.quick else 3 if n <= 4 else 2 if n <= 16 else 1

    def inprocess_repeats(self, n: int) -> int:
        return 1 if self.quick else 3

    def realtime_duration(self, n: int) -> float:
        if self.quick:
            return 0.5
        return 10.0 if n <= 16 else 5.0

    def realtimes(self) -> list[int]:
        if self.realtime_robots is not None:
            return list(self.realtime_robots)
        return [n for n in self.robots if n <= REALTIME_MAX_ROBOTS]

    def transport_config(self) -> transport.TransportConfig:
        if self.quick:
            return transport.TransportConfig(count=100, gap_us=1000, burst=500,
                                             alternatives=self.alternatives)
        return transport.TransportConfig(count=2000, gap_us=1000, burst=20000,
                                         alternatives=self.alternatives)


def fit_exponent(points: dict[int, float]) -> float | None:
    """``b`` of ``y ≈ c·N^b`` by least squares on (log N, log y); None with < 2 points."""
    pts = [(math.log(n), math.log(y)) for n, y in points.items() if y and y > 0]
    if len(pts) < 2:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    if sxx == 0:
        return None
    return sum((x - mx) * (y - my) for x, y in pts) / sxx


def _sweep_one(path: str, run_dir: str, duration: float, seed: int) -> tuple[float, float]:
    """One sweep run in a pool worker: run_sim on ``path`` for ``duration`` s with ``sim.seed``;
    returns (wall s, CPU s) of the whole run (loading, ticks, metrics, summary)."""
    from swarmrt.sim import run_sim
    from swarmrt.topology import load_topology

    t0, c0 = time.perf_counter(), time.process_time()
    topo = load_topology(path, [f"sim.duration={duration!r}", f"sim.seed={seed}"])
    run_sim(topo, Path(run_dir), topology_path=path)
    return time.perf_counter() - t0, time.process_time() - c0


def sim_targets(work: Path, triangle: Path | None, log: Log, quick: bool) -> dict[str, Any]:
    """In-process targets: 100 robots × 60 s (one run); 100 triangle runs × 60 s on 2 workers."""
    n, duration = (100, 60.0) if not quick else (16, 1.0)
    path = scenarios.write_swarm(work / "targets", n, duration, DT)
    log(f"in-process: {n} robots × {duration:g} s")
    t0, c0 = time.perf_counter(), time.process_time()
    summary = runs.run_sim_timed(path, work / "targets" / f"sim-{n}")
    big = {"robots": n, "duration_s": duration, "wall_s": time.perf_counter() - t0,
           "cpu_s": time.process_time() - c0, "tick_loop_s": float(summary["wall_time_s"]),
           "tick_loop_cpu_s": summary.get("bench_cpu_s"), "target_s": 30.0}
    count, workers = (100, 2) if not quick else (4, 2)
    sweep_duration = 60.0 if not quick else 1.0
    if triangle is not None and triangle.exists():
        tri, tri_name = triangle, str(triangle)
    else:
        tri = scenarios.write_swarm(work / "targets", 4, sweep_duration, DT)
        tri_name = f"{tri.name} (no triangle.toml given or found)"
    sweep_dir = work / "targets" / "sweep"
    log(f"in-process sweep: {count} runs of {tri_name} × {sweep_duration:g} s on {workers} workers")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futs = [pool.submit(_sweep_one, str(tri), str(sweep_dir / f"run-{i:03d}"),
                            sweep_duration, i) for i in range(count)]
        done = [f.result() for f in futs]
    wall = time.perf_counter() - t0
    cpus = [c for _, c in done]
    sweep = {"runs": count, "workers": workers, "scenario": tri_name, "duration_s": sweep_duration,
             "wall_s": wall, "run_wall_s_median": runs.median([w for w, _ in done]),
             "run_cpu_s_median": runs.median(cpus), "cpu_s_total": sum(cpus),
             # the runs' CPU spread over the workers: the wall an otherwise idle machine would give
             "idle_estimate_s": sum(cpus) / workers, "target_s": 120.0}
    return {"big": big, "sweep": sweep}


def _transports(cfg: BenchConfig, work: Path, log: Log) -> dict[str, Any]:
    """The ``latency`` and ``transports`` parts of the results."""
    res: dict[str, Any] = {}
    tcfg = cfg.transport_config()
    run_id = f"bench-{uuid.uuid4().hex[:8]}"
    log(f"latency: {tcfg.count} estimates, swarmrt vs bare zenoh; "
        f"throughput: bursts of {tcfg.burst}")
    four = scenarios.write_swarm(work / "transport", 4, 1.0, DT)
    z = transport.measure_zenoh(tcfg, four, run_id)
    lat = z["latency"]
    res["latency"] = {
        "payload_bytes": z["payload_bytes"],
        "messages": lat["swarmrt"]["messages"],
        "swarmrt_p50_us": lat["swarmrt"]["p50_us"],
        "swarmrt_p99_us": lat["swarmrt"]["p99_us"],
        "swarmrt_callback_p50_us": lat.get("swarmrt_callback", {}).get("p50_us"),
        "swarmrt_callback_p99_us": lat.get("swarmrt_callback", {}).get("p99_us"),
        "zenoh_p50_us": lat["bare"]["p50_us"],
        "zenoh_p99_us": lat["bare"]["p99_us"],
        "lost": {"swarmrt": lat["swarmrt"]["lost"], "zenoh": lat["bare"]["lost"]},
    }
    if res["latency"]["zenoh_p50_us"]:
        res["latency"]["overhead_ratio_p50"] = (res["latency"]["swarmrt_p50_us"]
                                                / res["latency"]["zenoh_p50_us"])
        res["latency"]["overhead_ratio_p99"] = (res["latency"]["swarmrt_p99_us"]
                                                / res["latency"]["zenoh_p99_us"])
    alts: dict[str, Any] = {
        "zenoh": {"latency": lat["bare"], "throughput": z["throughput"]["bare"]},
        "swarmrt": {"latency": lat["swarmrt"], "throughput": z["throughput"]["swarmrt"]},
    }
    if tcfg.alternatives:
        for name, fn in (("zmq", lambda: transport.measure_zmq(tcfg, z["payload_bytes"])),
                         ("cyclonedds", lambda: transport.measure_cyclonedds(
                             tcfg, z["payload_bytes"], run_id))):
            log(f"alternative transport: {name}")
            try:
                alts[name] = fn()
            except transport.TransportError as exc:
                alts[name] = {"skipped": str(exc)}
    res["transports"] = alts
    return res


def _repeat(run: Callable[[int], Any], reps: int, log: Log, errors: list[str]) -> list[Any]:
    """``run(i)`` for i < reps; a run that raises is logged and recorded in ``errors``, and the
    others still count (a benchmark on a loaded machine must not lose every figure to one)."""
    done = []
    for i in range(reps):
        try:
            done.append(run(i))
        except Exception as exc:
            errors.append(f"{type(exc).__name__}: {exc}")
            log(f"FAILED: {errors[-1]}")
    return done


def _failed(errors: list[str]) -> dict[str, Any]:
    return {"error": errors[-1] if errors else "failed"}


def run_bench(cfg: BenchConfig, log: Log = lambda s: None) -> dict[str, Any]:
    """Run every part of the benchmark and return the results (see :mod:`swarmrt.bench.report`)."""
    own = cfg.workdir is None
    work = Path(tempfile.mkdtemp(prefix="swarmrt-bench-")) if own else Path(cfg.workdir)  # type: ignore[arg-type]
    work.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    out: dict[str, Any] = {"machine": machine_info(), "config": {
        "robots": cfg.robots, "realtime_robots": cfg.realtimes(), "quick": cfg.quick, "dt": DT,
        "parts": sorted(cfg.parts)}}
    errors: list[str] = []
    try:
        parts = cfg.parts
        out["inprocess"], out["lockstep"], out["realtime"] = {}, {}, {}
        out["skeleton"], out["skeleton_same_runtime"] = {}, {}
        for n in cfg.robots if "inprocess" in parts else []:
            path = scenarios.write_swarm(work / "inprocess", n, cfg.inprocess_duration(n), DT)
            reps = cfg.inprocess_repeats(n)
            log(f"in-process: {n} robots, {cfg.inprocess_duration(n):g} s × {reps}")
            sums = _repeat(lambda i, p=path, n=n: runs.run_sim_timed(
                p, work / "inprocess" / f"{n}-{i}"), reps, log, errors)
            out["inprocess"][str(n)] = runs.inprocess_entry(sums) if sums else _failed(errors)
        for n in cfg.robots if parts & {"lockstep", "skeleton"} else []:
            path = scenarios.write_swarm(work / "lockstep", n, cfg.lockstep_duration(n), DT)
            reps = cfg.lockstep_repeats(n)
            log(f"lockstep: {n} robots, {cfg.lockstep_duration(n):g} s × {reps}"
                + (", interleaved with the skeleton's runs" if "skeleton" in parts else ""))
            ups, skels, skels_rt = [], [], []
            ticks = round(cfg.lockstep_duration(n) / DT)
            for i in range(reps):  # interleaved with the skeleton's runs: the same load for both
                if "lockstep" in parts:
                    ups += _repeat(lambda _, p=path, n=n, i=i: runs.run_up_timed(
                        p, work / "lockstep" / f"{n}-{i}"), 1, log, errors)
                if "skeleton" in parts:
                    skels += _repeat(lambda _, n=n, t=ticks: skeleton.run_skeleton(n, t), 1,
                                     log, errors)
                    skels_rt += _repeat(lambda _, n=n, t=ticks: skeleton.run_skeleton(
                        n, t, same_runtime=True), 1, log, errors)
            if "lockstep" in parts:
                out["lockstep"][str(n)] = runs.lockstep_entry(ups) if ups else _failed(errors)
            if "skeleton" in parts:
                out["skeleton"][str(n)] = (skeleton_entry(skels, ups) if skels
                                           else _failed(errors))
                out["skeleton_same_runtime"][str(n)] = (skeleton_entry(skels_rt, ups)
                                                        if skels_rt else _failed(errors))
        # the same runs with --zmode peer (one hop, no router), for the small swarms it suits
        out["lockstep_peer"] = {}
        for n in [n for n in cfg.robots if n <= PEER_MAX_N] if "peers" in parts else []:
            path = scenarios.write_swarm(work / "lockstep", n, cfg.lockstep_duration(n), DT)
            reps = cfg.lockstep_repeats(n)
            log(f"lockstep, peers: {n} robots, {cfg.lockstep_duration(n):g} s × {reps}")
            ups = _repeat(lambda i, p=path, n=n: runs.run_up_timed(
                p, work / "lockstep-peer" / f"{n}-{i}", peers=True), reps, log, errors)
            out["lockstep_peer"][str(n)] = runs.lockstep_entry(ups) if ups else _failed(errors)
        out["hosts"], out["realtime_hosts"] = {}, {}
        for n in cfg.robots if "hosts" in parts else []:
            kk = cfg.hosts_k(n)
            ov = (f"runtime.robots_per_process={kk}",)
            path = scenarios.write_swarm(work / "hosts", n, cfg.lockstep_duration(n), DT)
            log(f"lockstep with hosts: {n} robots, {kk} per process, "
                f"{cfg.lockstep_duration(n):g} s, and the in-process simulator to compare")
            ups = _repeat(lambda _, p=path, n=n, ov=ov: runs.run_up_timed(
                p, work / "hosts" / f"{n}", overrides=ov), 1, log, errors)
            if not ups:
                out["hosts"][str(n)] = _failed(errors)
                continue
            entry = runs.lockstep_entry(ups)
            entry["robots_per_process"] = kk
            entry["processes"] = -(-n // kk)
            entry["identical_to_sim"] = runs.same_as_sim(path, work / "hosts" / f"{n}",
                                                         work / "hosts" / f"{n}-sim")
            entry["rss_mb_per_robot"] = (entry["rss_mb_max"] / kk if entry.get("rss_mb_max")
                                         else None)
            entry["load_avg_1min"] = os.getloadavg()[0]
            out["hosts"][str(n)] = entry
        for n in cfg.realtimes() if "hosts" in parts and "realtime" in parts else []:
            kk = cfg.hosts_k(n)
            ov = (f"runtime.robots_per_process={kk}",)
            path = scenarios.write_swarm(work / "realtime-hosts", n, cfg.realtime_duration(n), DT)
            reps = 1 if cfg.quick else HOSTS_REALTIME_RUNS
            log(f"real time with hosts: {n} robots, {kk} per process, "
                f"{cfg.realtime_duration(n):g} s at Ts = {DT:g} s × {reps}, back to back")
            rts = _repeat(lambda i, p=path, n=n, ov=ov: runs.run_up_timed(
                p, work / "realtime-hosts" / f"{n}-{i}", clock="realtime", overrides=ov),
                reps, log, errors)
            if rts:
                es = [runs.realtime_entry(r) for r in rts]
                out["realtime_hosts"][str(n)] = {
                    "robots_per_process": kk, "runs": es,
                    "deadline_miss_rate_max": max(e["deadline_miss_rate"] or 0.0 for e in es),
                    "jitter_p99_ms_max": max(e["jitter_p99_ms"] or 0.0 for e in es),
                    "load_avg_1min": os.getloadavg()[0]}
            else:
                out["realtime_hosts"][str(n)] = _failed(errors)
        out["ratio"] = {k: out["lockstep"][k]["rtf"] / out["inprocess"][k]["rtf"]
                        for k in out["lockstep"]
                        if out["lockstep"][k].get("rtf") and out["inprocess"].get(k, {}).get("rtf")}
        for n in cfg.realtimes() if "realtime" in parts else []:
            path = scenarios.write_swarm(work / "realtime", n, cfg.realtime_duration(n), DT)
            log(f"real time: {n} robots, {cfg.realtime_duration(n):g} s at Ts = {DT:g} s")
            rt = _repeat(lambda i, p=path, n=n: runs.run_up_timed(
                p, work / "realtime" / f"{n}", clock="realtime"), 1, log, errors)
            out["realtime"][str(n)] = runs.realtime_entry(rt[0]) if rt else _failed(errors)
        if "latency" in parts:
            try:
                out.update(_transports(cfg, work, log))
            except Exception as exc:  # a failed part is reported, the others still count
                errors.append(f"latency: {type(exc).__name__}: {exc}")
                log(f"FAILED: {errors[-1]}")
        out["errors"] = errors
        robots_rss = [e["rss_mb_max"] for e in out["lockstep"].values() if e.get("rss_mb_max")]
        robots_rss += [e["rss_mb_max"] for e in out["realtime"].values() if e.get("rss_mb_max")]
        out["rss_mb_max"] = max(robots_rss) if robots_rss else None
        out["scaling"] = {
            "hosts_cpu_exponent": fit_exponent(
                {int(k): (v.get("cpu_ms_per_tick") or {}).get("total") or 0.0
                 for k, v in out["hosts"].items()}),
            "skeleton_cpu_exponent": fit_exponent(
                {int(k): (v.get("cpu_ms_per_tick") or {}).get("total") or 0.0
                 for k, v in out["skeleton"].items()}),
            "lockstep_exponent": fit_exponent(
                {int(k): v.get("tick_ms") or 0.0 for k, v in out["lockstep"].items()}),
            "inprocess_exponent": fit_exponent(
                {int(k): v.get("tick_ms") or 0.0 for k, v in out["inprocess"].items()}),
            # the same fits on CPU time per tick (robust to other load on the machine)
            "lockstep_cpu_exponent": fit_exponent(
                {int(k): (v.get("cpu_ms_per_tick") or {}).get("total") or 0.0
                 for k, v in out["lockstep"].items()}),
            "inprocess_cpu_exponent": fit_exponent(
                {int(k): v.get("cpu_tick_ms") or 0.0 for k, v in out["inprocess"].items()}),
        }
        if cfg.sim_targets:
            try:
                out["sim_targets"] = sim_targets(work, cfg.triangle, log, cfg.quick)
            except Exception as exc:
                errors.append(f"sim targets: {type(exc).__name__}: {exc}")
                log(f"FAILED: {errors[-1]}")
        out["targets"] = evaluate_targets(out)
    finally:
        if own:
            shutil.rmtree(work, ignore_errors=True)
    out["machine"]["load_avg_end"] = list(os.getloadavg())
    out["bench_wall_s"] = time.perf_counter() - started
    return out


def skeleton_entry(skels: list[skeleton.SkeletonRun], ups: list[runs.UpRun]) -> dict[str, Any]:
    """JSON entry of the skeleton's runs of one N (medians), and swarmrt's CPU per tick over the
    skeleton's (``ratio``: the median of swarmrt's runs' totals over the median of the
    skeleton's, the runs of both interleaved)."""
    totals = [s.cpu_ms_per_tick().get("total") or 0.0 for s in skels]
    roles = {role for s in skels for role in s.cpu_s}
    cpu = {role: runs.median([s.cpu_ms_per_tick().get(role, 0.0) for s in skels])
           for role in sorted(roles)}
    cpu["total"] = runs.median(totals)
    up_totals = [t for u in ups if (t := runs.cpu_per_tick(u).get("total"))]
    rss = [mb for s in skels for mb in s.rss_mb]
    tps = runs.median([s.ticks_per_s for s in skels])
    return {
        "cpu_ms_per_tick": cpu,
        "cpu_total_runs": totals,
        "swarmrt_cpu_total_runs": up_totals,
        "ratio": runs.median(up_totals) / cpu["total"] if up_totals and cpu["total"] else None,
        "ticks_per_s": tps,
        "rtf": tps * DT,
        "ticks": skels[0].ticks,
        "rss_mb_max": max(rss) if rss else None,
        "repeats": len(skels),
        "load_avg_1min": os.getloadavg()[0],
    }


def default_robots(quick: bool) -> list[int]:
    """The robot counts when none are given: a full run's, or ``--quick``'s single small swarm."""
    return list(QUICK_ROBOTS if quick else DEFAULT_ROBOTS)


def evaluate_targets(r: dict[str, Any]) -> list[dict[str, Any]]:
    """The benchmark's targets (docs/benchmarks.md) against this run's figures (only those this
    run measured)."""
    t: list[dict[str, Any]] = []

    def add(name: str, measured: float | None, limit: float, higher_is_better: bool) -> None:
        if measured is None:
            return
        ok = measured >= limit if higher_is_better else measured <= limit
        t.append({"target": name, "measured": measured, "limit": limit, "ok": ok})

    lock, rt, lat = r.get("lockstep", {}), r.get("realtime", {}), r.get("latency", {})
    if "4" in lock:
        add("lockstep RTF, 4 robots (triangle size) ≥ 20", lock["4"].get("rtf"), 20.0, True)
    if "64" in lock:
        add("lockstep RTF, 64 robots ≥ 1", lock["64"].get("rtf"), 1.0, True)
    hosts, rth = r.get("hosts", {}), r.get("realtime_hosts", {})
    if "64" in hosts:
        h = hosts["64"]
        add(f"lockstep RTF, 64 robots in hosts of {h.get('robots_per_process')} ≥ 1",
            h.get("rtf"), 1.0, True)
        if h.get("identical_to_sim") is not None:
            add("  same run byte-identical to swarmrt sim (1 = yes)",
                float(h["identical_to_sim"]), 1.0, True)
    if "16" in rth and rth["16"].get("runs"):
        e = rth["16"]
        add(f"real time 16 robots in hosts of {e['robots_per_process']}: worst deadline-miss "
            f"rate of {len(e['runs'])} runs < 0.1 %", e["deadline_miss_rate_max"], 0.001, False)
        add(f"real time 16 robots in hosts: worst jitter p99 of {len(e['runs'])} runs < 2 ms",
            e["jitter_p99_ms_max"], 2.0, False)
    for n, e in sorted(r.get("skeleton", {}).items(), key=lambda kv: int(kv[0])):
        if n in ("4", "16"):
            add(f"lockstep CPU/tick ÷ skeleton's, {n} robots ≤ 1.25", e.get("ratio"), 1.25, False)
            same = r.get("skeleton_same_runtime", {}).get(n, {})
            add(f"  same, skeleton on swarmrt's Zenoh runtime threads, {n} robots ≤ 1.25",
                same.get("ratio"), 1.25, False)
    if "16" in rt:
        add("real time 16 robots: deadline-miss rate < 0.1 %", rt["16"].get("deadline_miss_rate"),
            0.001, False)
        add("real time 16 robots: tick jitter p99 < 2 ms", rt["16"].get("jitter_p99_ms"), 2.0,
            False)
    if lat.get("overhead_ratio_p50") is not None:
        add("estimate latency p50 ≤ 1.5 × bare zenoh", lat["overhead_ratio_p50"], 1.5, False)
    if r.get("rss_mb_max") is not None:
        add("robot process peak RSS ≤ 60 MB", r["rss_mb_max"], 60.0, False)
    st = r.get("sim_targets")
    if st:
        add(f"in-process {st['big']['robots']} robots × {st['big']['duration_s']:g} s ≤ 30 s [s]",
            st["big"]["wall_s"], 30.0, False)
        add(f"in-process sweep {st['sweep']['runs']} × {st['sweep']['duration_s']:g} s on "
            f"{st['sweep']['workers']} workers ≤ 120 s [s]", st["sweep"]["wall_s"], 120.0, False)
        add("  same, CPU-time estimate for an idle machine [s]", st["sweep"]["idle_estimate_s"],
            120.0, False)
        add(f"  {st['big']['robots']} robots, tick loop in CPU seconds [s]",
            st["big"]["tick_loop_cpu_s"], 30.0, False)
    return t

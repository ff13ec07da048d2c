"""Soak run: a real-time swarm for 30 minutes with a robot crash every minute.

The exact command (≈ 31 min of wall time; run it by hand, on a machine as quiet as you have)::

    /work/venv/bin/python scripts/soak.py

which runs, in a subprocess::

    swarmrt up topologies/triangle.toml --clock realtime --set sim.duration=1800 \\
        --fault 'chaos every=60 mode=periodic jitter=10 restart=true' --out RUN --no-progress

(``--duration S`` and ``--fault '…'`` change the run, ``--out DIR`` the run folder, default
``runs/soak-<timestamp>``; ``--nice N`` runs the swarm under ``nice -n N`` (root may give it a
higher priority than the rest of a busy machine, e.g. ``--nice -10``; the report says so);
``--doc PATH`` where the report goes, default ``docs/reliability-soak.md``; ``--no-doc`` writes
only ``RUN/soak.json``; ``--label TEXT`` names the code that ran (e.g. a commit) in the report;
``--analyse RUN`` redoes the analysis and the report of a finished run from its files;
``--control RUN`` adds a crash-free real-time run — made by ``soak.py --fault '' --no-doc`` —
to the comparison of the formation error over the whole run).

While the run goes, every ``--sample-every`` s (default 60) of simulation time — and once
shortly after the first tick ("start") and once just before the last ("end") — it samples
every process of the run (the ``swarmrt up`` launcher and all its descendants) with psutil:
resident memory (RSS) and open file descriptors (``num_fds``), plus the machine's load average.
A process's role is read from its command line (router, supervisor, plant, robot ID, spare
ID; a spare that has taken over says so in its log and counts as the robot).

After the run it reads ``summary.json`` and ``timeseries.csv``, runs the same scenario without
faults in the in-process simulator (the crash-free reference), and reports, for every crash:
when it was ordered, how long the robot was down (wall time), the formation error E(t) (§4.4)
just before, its peak after, E at restart + 10 s beside the crash-free run's E at that time,
and when E came back below its pre-crash level; E over the whole run (median, p99, max,
excursions above 1 and how many of them began within 10 s after a crash) beside crash-free
runs, to tell what the crashes did from what real time on the machine did; then RSS and fds per
role at start and end (growth flagged above 10 %), the deadline-miss rate and tick jitter from
the summary, and the load average observed. The samples are appended to
``RUN/soak-samples.jsonl`` as they are taken; the figures are written to ``RUN/soak.json`` and
the Markdown report; text after the line ``<!-- notes -->`` in an existing report is kept
(hand-written notes).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from swarmrt.metrics import load_timeseries, total_error
from swarmrt.sim import run_sim
from swarmrt.topology import Topology, load_topology

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FAULT = "chaos every=60 mode=periodic jitter=10 restart=true"
NOTES_MARK = "<!-- notes -->"
SAMPLES = "soak-samples.jsonl"
RECOVERY_S = 10.0  # E is compared at restart + this many seconds
GROWTH_LIMIT = 0.10
EXCURSION = 1.0  # E above this after t = 60 s is an excursion (the crash-free E stays ≈ 0.1)
SETTLE_S = 60.0  # statistics of E start here (the initial transient is over by ~20 s)


@dataclass
class Sample:
    """One process at one moment."""

    wall: float  # s since the launch
    t_sim: float | None  # the run's simulation time (tail of timeseries.csv)
    pid: int
    role: str  # up | router | supervisor | plant | robot | spare | other
    name: str  # "up", "plant", "R1", "R1 (spare)", …
    rss_mb: float
    fds: int
    load1: float


def _role(proc: psutil.Process) -> tuple[str, str]:
    cmd = proc.cmdline()
    if "-m" in cmd:
        module = cmd[cmd.index("-m") + 1]
    else:
        module = "up" if any(c.endswith("swarmrt") for c in cmd[:2]) and "up" in cmd else ""
    if module.startswith("swarmrt.runtime."):
        role = module.rsplit(".", 1)[1]
        if role == "robot":
            rid = cmd[cmd.index("--robot") + 1]
            if "--standby" in cmd and not _took_over(proc):
                return "spare", f"{rid} (spare)"
            return "robot", rid
        return role, role
    if module == "up":
        return "up", "up"
    return "other", " ".join(cmd[:4])


def _took_over(proc: psutil.Process) -> bool:
    """A spare whose log says ``taking over`` (robot.py prints it when it takes over)."""
    try:
        logs = [f.path for f in proc.open_files() if f.path.endswith(".log")]
    except (psutil.AccessDenied, psutil.NoSuchProcess):
        return False
    for path in logs:
        try:
            if "taking over" in Path(path).read_text(errors="replace"):
                return True
        except OSError:
            continue
    return False


def sample_tree(root: psutil.Process, wall: float, t_sim: float | None) -> list[Sample]:
    """RSS and open fds of ``root`` and every descendant still running."""
    load1 = os.getloadavg()[0]
    out: list[Sample] = []
    try:
        procs = [root, *root.children(recursive=True)]
    except psutil.NoSuchProcess:
        return out
    for p in procs:
        try:
            if p.status() == psutil.STATUS_ZOMBIE:
                continue
            role, name = _role(p)
            out.append(Sample(wall, t_sim, p.pid, role, name, p.memory_info().rss / 1e6,
                              p.num_fds(), load1))
        except (psutil.NoSuchProcess, psutil.AccessDenied, ValueError, IndexError):
            continue
    return out


def sim_time(run_dir: Path) -> float | None:
    """The simulation time of the last complete row of ``timeseries.csv`` (None before one)."""
    path = run_dir / "timeseries.csv"
    try:
        with path.open("rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 8192))
            lines = fh.read().split(b"\n")
    except OSError:
        return None
    rows = [ln for ln in lines[:-1] if ln and not ln.startswith((b"k,", b"#"))]
    if not rows:
        return None
    try:
        return float(rows[-1].split(b",")[1])
    except (IndexError, ValueError):
        return None


def run_soak(topology: Path, duration: float, fault: str, run_dir: Path,
             sample_every: float, nice: int = 0) -> tuple[int, list[Sample], float]:
    """Run ``swarmrt up`` in real time, sampling its processes; returns (exit code, samples,
    wall time)."""
    argv = ["nice", "-n", str(nice)] if nice else []
    argv += [str(Path(sys.executable).with_name("swarmrt")), "up", str(topology),
            "--clock", "realtime", "--set", f"sim.duration={duration:g}",
            *(["--fault", fault] if fault else []), "--out", str(run_dir), "--no-progress"]
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "soak-command.txt").write_text(" ".join(argv) + "\n")
    launched = time.monotonic()
    samples: list[Sample] = []
    with (run_dir / "up-output.txt").open("wb") as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
        root = psutil.Process(proc.pid)
        try:
            started = ended = False
            next_t = sample_every
            while proc.poll() is None:
                time.sleep(1.0)
                t = sim_time(run_dir)
                take = False
                if t is not None and not started and t >= 10.0:
                    started = take = True  # "start": running, before the first crash
                elif t is not None and started and not ended and t >= duration - 5.0:
                    ended = take = True
                elif t is not None and not ended and t >= next_t:
                    take = True
                if t is not None:
                    while next_t <= t:
                        next_t += sample_every
                if take:
                    s = sample_tree(root, time.monotonic() - launched, t)
                    samples += s
                    with (run_dir / SAMPLES).open("a") as fh:
                        fh.writelines(json.dumps(x.__dict__) + "\n" for x in s)
                    print(f"[soak] t = {t:7.1f} s  processes {len(s)}  RSS "
                          f"{sum(x.rss_mb for x in s):7.1f} MB  fds {sum(x.fds for x in s)}  "
                          f"load {s[0].load1 if s else float('nan'):.1f}", flush=True)
        except KeyboardInterrupt:
            proc.terminate()
        code = proc.wait()
    wall = time.monotonic() - launched
    (run_dir / "soak-run.json").write_text(json.dumps({"exit_code": code, "wall_s": wall,
                                                        "nice": nice}))
    return code, samples, wall


# ----------------------------------------------------------------------------------------------
# analysis


def recoveries(ts: dict[str, np.ndarray], e: np.ndarray, e_ref: np.ndarray,
               summary: dict[str, Any]) -> list[dict[str, Any]]:
    """One record per crash: t, robot, down_wall_s, E before/peak/at restart+10 s, reference."""
    t = ts["t"]
    f = summary["faults"]
    crashes, restarts = f["crashes"], list(f["restarts"])
    out = []
    for i, c in enumerate(crashes):
        tc = c["t"]
        r = next((r for r in restarts if r["robot"] == c["robot"] and r["t"] >= tc), None)
        if r is not None:
            restarts.remove(r)
        t_next = crashes[i + 1]["t"] if i + 1 < len(crashes) else t[-1]
        before = (t >= tc - 10.0) & (t < tc)
        after = (t >= tc) & (t < t_next)
        pre = float(np.nanmax(e[before])) if before.any() else float("nan")
        tr = r["t"] if r else tc
        settled = (t >= tr + RECOVERY_S) & (t < t_next)
        at = int(np.searchsorted(t, tr + RECOVERY_S))
        rec: dict[str, Any] = {
            "t": tc, "robot": c["robot"],
            "restart_t": r["t"] if r else None,
            "down_wall_s": r["down_wall_s"] if r else None,
            "E_before": pre,
            "E_peak_after": float(np.nanmax(e[after])) if after.any() else None,
            # settled: from restart + 10 s to the next crash, this run and the crash-free one
            "E_max_settled": float(np.nanmax(e[settled])) if settled.any() else None,
            "E_ref_max_settled": float(np.nanmax(e_ref[settled])) if settled.any() else None,
            "E_restart_plus_10s": float(e[at]) if at < len(t) else None,
            "E_ref_restart_plus_10s": float(e_ref[at]) if at < len(e_ref) else None,
        }
        # back below the pre-crash level (and staying there until the next crash)
        idx = np.nonzero(after)[0]
        above = idx[~(e[idx] <= pre)]
        back = None
        if len(idx) and (len(above) == 0 or above[-1] + 1 <= idx[-1]):
            back = float(t[above[-1] + 1] - tc) if len(above) else 0.0
        rec["recovered_after_s"] = back
        out.append(rec)
    return out


def error_stats(t: np.ndarray, e: np.ndarray, crash_times: list[float]) -> dict[str, Any]:
    """E from t = SETTLE_S on: median, p99, max, share of time above EXCURSION, and the
    excursions (E rising above EXCURSION; rises less than 1 s apart are one) — how many begin
    within RECOVERY_S after a crash, beside the share of the time those windows cover (if the
    crashes had nothing to do with them, the two shares would be about equal)."""
    m = t >= SETTLE_S
    tt, ee = t[m], e[m]
    if len(tt) < 2:
        return {}
    above = ~(ee <= EXCURSION)  # nan counts as above
    starts: list[float] = []
    for i in np.nonzero(above[1:] & ~above[:-1])[0] + 1:
        if not starts or tt[i] - starts[-1] > 1.0:
            starts.append(float(tt[i]))
    near_t = np.zeros(len(tt), dtype=bool)
    for c in crash_times:
        near_t |= (tt >= c) & (tt < c + RECOVERY_S)
    near = sum(1 for x in starts if any(0.0 <= x - c < RECOVERY_S for c in crash_times))
    span = float(tt[-1] - tt[0])
    return {
        "from_t": SETTLE_S, "to_t": float(tt[-1]),
        "median": float(np.nanmedian(ee)), "p99": float(np.nanpercentile(ee, 99)),
        "max": float(np.nanmax(ee)), "time_above": float(above.mean()),
        "excursions": len(starts), "excursions_per_10min": len(starts) / (span / 600.0),
        "excursions_after_crash": near,
        "share_after_crash": near / len(starts) if starts else None,
        "time_share_after_crash": float(near_t.mean()),
    }


def control_stats(control: Path) -> dict[str, Any]:
    """The same figures for a crash-free real-time run (``--fault ''``) in ``control``."""
    topo = load_topology(control / "topology.toml")
    ts = load_timeseries(control / "timeseries.csv")
    summary = json.loads((control / "summary.json").read_text())
    out = error_stats(ts["t"], total_error(ts, topo), [])
    meta = control / "soak-run.json"
    load = None
    if (control / SAMPLES).exists():
        loads = [json.loads(ln)["load1"] for ln in (control / SAMPLES).read_text().splitlines()
                 if ln.strip()]
        load = sum(loads) / len(loads) if loads else None
    out.update(duration_s=topo.sim.duration, realtime=summary.get("realtime"),
               load1_mean=load, complete=summary.get("complete"),
               nice=json.loads(meta.read_text()).get("nice") if meta.exists() else None)
    return out


def per_role(samples: list[Sample], duration: float) -> list[dict[str, Any]]:
    """RSS and fds at the first sample ("start") and the first at t ≥ duration − 5 s ("end"; a
    later one may catch the shutdown), per process name."""
    if not samples:
        return []
    walls = sorted({s.wall for s in samples})
    late = sorted({s.wall for s in samples if s.t_sim is not None and s.t_sim >= duration - 5.0})
    first, last = walls[0], (late[0] if late else walls[-1])
    rows = []
    names = sorted({s.name for s in samples if s.wall in (first, last)},
                   key=lambda n: ({"up": 0, "router": 1, "supervisor": 2, "plant": 3}.get(n, 4), n))
    for name in names:
        a = [s for s in samples if s.wall == first and s.name == name]
        b = [s for s in samples if s.wall == last and s.name == name]
        row: dict[str, Any] = {"name": name, "role": (a or b)[0].role}
        for tag, group in (("start", a), ("end", b)):
            row[f"{tag}_pids"] = [s.pid for s in group]
            row[f"{tag}_rss_mb"] = sum(s.rss_mb for s in group) if group else None
            row[f"{tag}_fds"] = sum(s.fds for s in group) if group else None
        row["same_process"] = bool(a and b and row["start_pids"] == row["end_pids"])
        if a and b:
            row["rss_growth"] = row["end_rss_mb"] / row["start_rss_mb"] - 1.0
            row["fds_growth"] = row["end_fds"] / row["start_fds"] - 1.0
        rows.append(row)
    return rows


def analyse(topology: Topology, run_dir: Path, samples: list[Sample], wall: float,
            code: int, command: str) -> dict[str, Any]:
    summary = json.loads((run_dir / "summary.json").read_text())
    ts = load_timeseries(run_dir / "timeseries.csv")
    e = total_error(ts, topology)
    ref_topo = topology.model_copy(update={"faults": []})
    ref_dir = run_dir / "reference"
    run_sim(ref_topo, ref_dir)
    ts_ref = load_timeseries(ref_dir / "timeseries.csv")
    e_ref = total_error(ts_ref, ref_topo)
    n = min(len(e), len(e_ref))
    f = summary["faults"]
    loads = [s.load1 for s in samples]
    # E after the formation first converged, crash-free: the level a recovery returns to
    t = ts["t"][:n]
    tail = t >= 60.0
    result = {
        "command": command,
        "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "exit_code": code,
        "wall_s": wall,
        "cpus": os.cpu_count(),
        "complete": summary.get("complete"),
        "duration_s": topology.sim.duration,
        "ticks_recorded": len(ts["t"]),
        "crashes": len(f["crashes"]),
        "restarts": len(f["restarts"]),
        "down_wall_s_max": max((r["down_wall_s"] for r in f["restarts"]), default=None),
        "recoveries": recoveries({"t": t}, e[:n], e_ref[:n], summary),
        "E_ref_after_60s": {"median": float(np.median(e_ref[:n][tail])),
                            "max": float(np.max(e_ref[:n][tail]))} if tail.any() else None,
        "E_final": float(e[-1]), "E_ref_final": float(e_ref[-1]),
        "E_stats": error_stats(t, e[:n], [c["t"] for c in f["crashes"]]),
        "E_ref_stats": error_stats(t, e_ref[:n], [c["t"] for c in f["crashes"]]),
        "realtime": summary.get("realtime"),
        "processes": per_role(samples, topology.sim.duration),
        "samples": [s.__dict__ for s in samples],
        "load1": {"min": min(loads), "mean": sum(loads) / len(loads), "max": max(loads)}
        if loads else None,
    }
    return result


# ----------------------------------------------------------------------------------------------
# report


def _f(x: float | None, fmt: str = ".3f") -> str:
    return "—" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


def _e(x: float | None) -> str:
    """A formation error: 3 decimals, or 3 significant digits when it is large."""
    return _f(x, ".3g" if x is not None and abs(x) >= 1000 else ".3f")


def report(r: dict[str, Any]) -> str:
    rt = r["realtime"] or {}
    miss = rt.get("deadline_miss_rate")
    jit, lat = rt.get("tick_jitter_ms") or {}, rt.get("cmd_latency_ms") or {}
    recs = r["recoveries"]
    survived = sum(1 for x in recs if x["restart_t"] is not None)
    lines = [
        f"# Soak run: real time, {r['duration_s'] / 60:g} minutes, chaos",
        "",
        "Generated by `scripts/soak.py` (its docstring has the details); regenerate with",
        "",
        "```",
        "/work/venv/bin/python scripts/soak.py"
        + (f" --nice {r['nice']}" if r.get("nice") else ""),
        "```",
        "",
        "which ran",
        "",
        "```",
        r["command"],
        "```",
        "",
        f"on {r['date']}" + (f" ({r['label']})" if r.get("label") else "")
        + f", {r['cpus']} CPUs shared with other work: load average (1 min) "
        f"{_f(r['load1']['min'], '.1f')} min, {_f(r['load1']['mean'], '.1f')} mean, "
        f"{_f(r['load1']['max'], '.1f')} max over the samples."
        + (f" The swarm ran under `nice -n {r['nice']}`." if r.get("nice") else "")
        if r["load1"] else "",
        "",
        "## Restarts survived",
        "",
        f"- {r['crashes']} crashes ordered, {r['restarts']} restarts; {survived} of "
        f"{len(recs)} crashes followed by a restart of the same robot; longest time down "
        f"{_f(r['down_wall_s_max'])} s of wall time (crash seen → the new process's token).",
        f"- The run {'completed' if r['complete'] else 'did NOT complete'}: "
        f"{r['ticks_recorded']} ticks recorded for {r['duration_s']:g} s, exit code "
        f"{r['exit_code']}, {r['wall_s']:.0f} s of wall time.",
        f"- E at the end: {_e(r['E_final'])} (crash-free run: {_f(r['E_ref_final'])})."
        + (f" Crash-free E after t = 60 s: median {_f(r['E_ref_after_60s']['median'])}, "
           f"max {_f(r['E_ref_after_60s']['max'])}." if r["E_ref_after_60s"] else ""),
        "",
        "## Formation error after each recovery",
        "",
        "E(t) = the formation error of §4.4 (over the followers). *before*: max E in the 10 s "
        "before the crash; *peak*: max E from the crash to the next one; *+10 s*: E at restart "
        "+ 10 s, beside the crash-free run (in-process simulator, same seed, no faults) at the "
        "same time; *settled*: max E from restart + 10 s to the next crash, this run and the "
        "crash-free one; *back after*: seconds from the crash until E is below its *before* "
        "level for good (until the next crash; — = it was not).",
        "",
        "| # | t crash [s] | robot | down [ms wall] | E before | E peak | E +10 s | "
        "crash-free E +10 s | E settled | crash-free settled | back after [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, x in enumerate(recs, 1):
        down = None if x["down_wall_s"] is None else 1e3 * x["down_wall_s"]
        lines.append(
            f"| {i} | {x['t']:.2f} | {x['robot']} | {_f(down, '.1f')} | {_e(x['E_before'])} | "
            f"{_e(x['E_peak_after'])} | {_e(x['E_restart_plus_10s'])} | "
            f"{_f(x['E_ref_restart_plus_10s'])} | {_e(x['E_max_settled'])} | "
            f"{_f(x['E_ref_max_settled'])} | {_f(x['recovered_after_s'], '.2f')} |")
    lines += _stats_section(r)
    lines += [
        "",
        "## Memory and open file descriptors, start and end",
        "",
        "Sampled with psutil (RSS; `num_fds`) when the run had reached t = 10 s (*start*) and "
        "t = duration − 5 s (*end*). A robot that was restarted is a different process at the "
        "end (a warm spare that took over); *same process* says which rows compare one process "
        "with itself. Spares: every idle warm spare, summed. Growth above "
        f"{100 * GROWTH_LIMIT:.0f} % is marked **bold**.",
        "",
        "| process | same process | RSS start [MB] | RSS end [MB] | growth | fds start | "
        "fds end | growth |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for p in r["processes"]:
        g = p.get("rss_growth")
        gf = p.get("fds_growth")

        def pct(v: float | None) -> str:
            if v is None:
                return "—"
            s = f"{100 * v:+.1f} %"
            return f"**{s}**" if v > GROWTH_LIMIT else s

        lines.append(
            f"| {p['name']} | {'yes' if p['same_process'] else 'no'} | "
            f"{_f(p['start_rss_mb'], '.1f')} | {_f(p['end_rss_mb'], '.1f')} | {pct(g)} | "
            f"{_f(p['start_fds'], 'd')} | {_f(p['end_fds'], 'd')} | {pct(gf)} |")
    lines += [
        "",
        "## Real-time figures (from summary.json)",
        "",
        f"- deadline misses: {rt.get('deadline_misses')} "
        f"({_f(None if miss is None else 100 * miss, '.2f')} % of robot-ticks)",
        f"- tick jitter [ms]: p50 {_f(jit.get('p50'))}, p99 {_f(jit.get('p99'))}, "
        f"max {_f(jit.get('max'))}",
        f"- command latency [ms] (pose out → command in): p50 {_f(lat.get('p50'))}, "
        f"p99 {_f(lat.get('p99'))}, max {_f(lat.get('max'))}",
        "",
    ]
    return "\n".join(lines)


def _stats_section(r: dict[str, Any]) -> list[str]:
    """Is it the crashes? E over the whole run beside crash-free runs."""
    rows = [("this run (real time, chaos)", r.get("E_stats") or {}, r["realtime"] or {},
             r.get("load1", {}).get("mean") if r.get("load1") else None)]
    c = r.get("control")
    if c:
        rows.append((f"control: real time, no faults, {c['duration_s']:g} s"
                     + (f", nice {c['nice']}" if c.get("nice") else ""), c, c.get("realtime") or {},
                     c.get("load1_mean")))
    rows.append(("in-process simulator, no faults", r.get("E_ref_stats") or {}, {}, None))
    out = [
        "",
        "## Is it the crashes? The formation error over the whole run",
        "",
        f"E from t = {SETTLE_S:g} s to the end. An *excursion* is E rising above "
        f"{EXCURSION:g} (rises less than 1 s apart count once); *after a crash*: excursions that "
        f"begin within {RECOVERY_S:g} s after a crash, beside the share of the run's time those "
        "windows cover — were the crashes the cause, the first share would be far above the "
        "second.",
        "",
        "| run | E median | E p99 | E max | time E > 1 | excursions / 10 min | after a crash "
        "(share of time) | deadline misses | load (1 min, mean) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, st, rt, load in rows:
        if not st:
            continue
        share = st.get("share_after_crash")
        after = (f"{st['excursions_after_crash']} of {st['excursions']}"
                 + (f" = {100 * share:.0f} % ({100 * st['time_share_after_crash']:.0f} %)"
                    if share is not None and st.get("time_share_after_crash") else ""))
        miss = rt.get("deadline_miss_rate")
        out.append(
            f"| {name} | {_e(st['median'])} | {_e(st['p99'])} | {_e(st['max'])} | "
            f"{100 * st['time_above']:.2f} % | {st['excursions_per_10min']:.1f} | {after} | "
            f"{_f(None if miss is None else 100 * miss, '.2f')} % | {_f(load, '.1f')} |")
    return out


def write_doc(path: Path, text: str) -> None:
    notes = ""
    if path.exists():
        old = path.read_text()
        if NOTES_MARK in old:
            notes = old[old.index(NOTES_MARK):]
    path.write_text(text + ("\n" + notes if notes else f"\n{NOTES_MARK}\n"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--topology", type=Path, default=ROOT / "topologies" / "triangle.toml")
    p.add_argument("--duration", type=float, default=1800.0)
    p.add_argument("--fault", default=DEFAULT_FAULT)
    p.add_argument("--sample-every", type=float, default=60.0)
    p.add_argument("--nice", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--doc", type=Path, default=ROOT / "docs" / "reliability-soak.md")
    p.add_argument("--no-doc", action="store_true")
    p.add_argument("--label", default="", help="which code ran (e.g. a commit), for the report")
    p.add_argument("--control", type=Path, default=None, metavar="RUN",
                   help="a crash-free real-time run (soak.py --fault '') to compare E with")
    p.add_argument("--analyse", type=Path, default=None, metavar="RUN",
                   help="analyse a finished soak run folder again (no new run)")
    ns = p.parse_args(argv)
    if ns.analyse is not None:
        run_dir = ns.analyse
        topo = load_topology(run_dir / "topology.toml")
        samples = [Sample(**json.loads(ln)) for ln in (run_dir / SAMPLES).read_text().splitlines()
                   if ln.strip()]
        meta = json.loads((run_dir / "soak-run.json").read_text())
        code, wall, nice = meta["exit_code"], meta["wall_s"], meta.get("nice", 0)
    else:
        run_dir = ns.out or ROOT / "runs" / f"soak-{datetime.now().strftime('%Y%m%d-%H%M%S')}"
        topo = load_topology(ns.topology, [f"sim.duration={ns.duration:g}"],
                             [ns.fault] if ns.fault else [])
        nice = ns.nice
        code, samples, wall = run_soak(ns.topology, ns.duration, ns.fault, run_dir,
                                       ns.sample_every, nice)
    command = (run_dir / "soak-command.txt").read_text().strip()
    command = command.replace(str(Path(sys.executable).with_name("swarmrt")), "swarmrt")
    command = command.replace(str(run_dir.resolve()), "RUN").replace(str(run_dir), "RUN")
    command = re.sub(r"\S*/(topologies/)", r"\1", command)  # the scenario, relative to the repo
    if not (run_dir / "summary.json").exists():
        print(f"[soak] no summary.json (exit code {code}); see {run_dir}", file=sys.stderr)
        return 1
    result = analyse(topo, run_dir, samples, wall, code, command)
    result["nice"] = nice
    result["label"] = ns.label
    if ns.control is not None:
        result["control"] = control_stats(ns.control)
    (run_dir / "soak.json").write_text(json.dumps(result, indent=1))
    text = report(result)
    if not ns.no_doc:
        ns.doc.parent.mkdir(parents=True, exist_ok=True)
        write_doc(ns.doc, text)
        print(f"[soak] report: {ns.doc}")
    print(text)
    print(f"[soak] run folder: {run_dir}")
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())

"""What the terminal shows: units and user text survive Rich (no markup on our text), and an
interrupted run reports the length it recorded and its true real-time factor."""

from __future__ import annotations

import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rich.console import Console
from typer.testing import CliRunner

from swarmrt.bench.report import machine_info, print_report
from swarmrt.cli import app
from swarmrt.console import metrics_table
from swarmrt.run import build_summary
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology
from tests.proctools import kill_all, run_processes

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"


def _render(renderable) -> str:
    out = io.StringIO()
    Console(file=out, width=200, color_system=None).print(renderable)  # markup on: the default
    return out.getvalue()


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 2 s run of the triangle (its record and summary)."""
    topo = load_topology(TRIANGLE, ["sim.duration=2"])
    run = tmp_path_factory.mktemp("short")
    return topo, run_sim(topo, run, topology_path=TRIANGLE)


def test_metrics_table_shows_its_units(short_run):
    topo, res = short_run
    text = _render(metrics_table(res.summary, topo))
    for header in ("RMSE pos [m]", "final err [m]", "RMSE θ [rad]", "est. err |x,y| [m]",
                   "paper RMSE [m]"):
        assert header in text, text


def test_a_run_folder_with_brackets_prints_as_given(tmp_path):
    out = tmp_path / "run[m]"
    res = CliRunner().invoke(app, ["sim", str(TRIANGLE), "--duration", "0.5", "--out", str(out),
                                   "--no-progress"])
    assert res.exit_code == 0, res.output
    assert f"run folder: {out}" in res.output
    assert "RMSE pos [m]" in res.output


def test_bench_tables_keep_brackets():
    r = {"machine": {**machine_info(), "load_avg_end": [0.0, 0.0, 0.0]},
         "transports": {"zmq": {"skipped": "pyzmq is not installed; pip install 'swarmrt[bench]'"}},
         "targets": [{"target": "in-process sweep ≤ 120 s [s]", "measured": 1.0, "limit": 120.0,
                      "ok": True}]}
    out = io.StringIO()
    print_report(r, Console(file=out, width=300, color_system=None))
    assert "pip install 'swarmrt[bench]'" in out.getvalue()
    assert "≤ 120 s [s]" in out.getvalue()


def test_an_interrupted_summary_has_the_recorded_length_and_speed(short_run, tmp_path):
    """2 s recorded of a 6 s run, in 0.5 s of wall time: 4× real time, not 12×."""
    _, res = short_run
    six = load_topology(TRIANGLE, ["sim.duration=6"])
    s = build_summary(res.run_dir, six, TRIANGLE, mode="up", clock="lockstep", wall_time_s=0.5,
                      complete=False)
    assert s["recorded_until_s"] == pytest.approx(2.0)
    assert s["real_time_factor"] == pytest.approx(4.0)
    text = _render(metrics_table(s, six))
    assert "2 of 6 s (incomplete)" in text
    assert "RMSE over t = 0…2 s" in text and "4.0× real time" in text, text


@pytest.mark.processes
def test_ctrl_c_during_up_reports_what_ran(tmp_path):
    run_id = f"t-console-int-{os.getpid()}"
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE), "--out", str(tmp_path),
         "--run-id", run_id, "--duration", "600", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        env={**os.environ, "COLUMNS": "200"})
    try:
        deadline = time.monotonic() + 90
        ts = tmp_path / "timeseries.csv"
        while time.monotonic() < deadline and not (ts.exists() and ts.stat().st_size > 200_000):
            time.sleep(0.2)
        assert ts.exists(), "no tick recorded in 90 s"
        up.send_signal(signal.SIGINT)
        out, _err = up.communicate(timeout=30)
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
        kill_all([p.pid for p in run_processes(run_id)])
    assert not run_processes(run_id)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and 0 < s["recorded_until_s"] < 600
    assert s["real_time_factor"] == pytest.approx(s["recorded_until_s"] / s["wall_time_s"])
    until = f"{s['recorded_until_s']:g}"
    assert f"{until} of 600 s (incomplete)" in out, out
    assert f"RMSE over t = 0…{until} s" in out, out
    m = re.search(r"([0-9.]+)× real time", out)
    assert m and float(m.group(1)) == pytest.approx(s["real_time_factor"], abs=0.051), out


def test_an_agent_that_raises_in_sim_is_named(tmp_path):
    (tmp_path / "broken.py").write_text(
        "from swarmrt.agents.follower import FollowerAgent\n\n\n"
        "class Broken(FollowerAgent):\n"
        "    def step(self, obs):\n"
        "        if obs.k == 50:\n"
        "            raise RuntimeError('broken agent at tick 50')\n"
        "        return super().step(obs)\n")
    text = TRIANGLE.read_text().replace('id = "R2"', 'id = "R2"\nagent = "broken.py:Broken"', 1)
    (tmp_path / "t.toml").write_text(text)
    res = CliRunner().invoke(app, ["sim", str(tmp_path / "t.toml"), "--duration", "2", "--out",
                                   str(tmp_path / "run"), "--no-progress"])
    assert res.exit_code == 1
    assert ("robot R2's agent raised at tick 50: RuntimeError: broken agent at tick 50"
            in res.output), res.output
    assert "Traceback" not in res.output
    log = (tmp_path / "run" / "logs" / "R2.log").read_text()
    assert "Traceback" in log and "broken agent at tick 50" in log


@pytest.mark.parametrize("what", ["file", "unwritable", "holds a run"])
def test_a_bad_out_folder_is_one_line(tmp_path, what):
    out = {"file": tmp_path / "f.txt", "unwritable": Path("/proc/swarmrt-x"),
           "holds a run": tmp_path / "old"}[what]
    if what == "file":
        out.write_text("x")
    if what == "holds a run":
        out.mkdir()
        (out / "summary.json").write_text("{}")
        (out / "figures").mkdir()
        (out / "figures" / "stale.png").write_bytes(b"")
    res = CliRunner().invoke(app, ["sim", str(TRIANGLE), "--duration", "0.2", "--out", str(out),
                                   "--no-progress"])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert res.output.startswith(f"error: --out {out}: ")
    if what == "holds a run":
        assert "--force" in res.output
        res = CliRunner().invoke(app, ["sim", str(TRIANGLE), "--duration", "0.2", "--out",
                                       str(out), "--no-progress", "--force"])
        assert res.exit_code == 0, res.output
        assert not (out / "figures").exists()  # no stale figure of the run replaced
        assert json.loads((out / "summary.json").read_text())["complete"] is True


def test_ctrl_c_during_sim_writes_the_summary_of_what_ran(tmp_path):
    sim = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "sim", str(TRIANGLE), "--out", str(tmp_path),
         "--duration", "3000", "--no-progress"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        ts = tmp_path / "timeseries.csv"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (ts.exists() and ts.stat().st_size > 200_000):
            time.sleep(0.1)
        sim.send_signal(signal.SIGINT)
        out, err = sim.communicate(timeout=60)
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
            sim.wait()
    assert sim.returncode == 130, err
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["complete"] is False and 0 < s["recorded_until_s"] < 3000
    assert f"{s['recorded_until_s']:g} of 3000 s (incomplete)" in out, out
    assert "interrupted at t = " in err and "Traceback" not in err, err


def test_up_refuses_a_listen_it_cannot_honour(tmp_path):
    """`up --listen` is honoured on up's own router (tests/test_monitor.py attaches through it);
    with --connect there is no router of up's to listen, and a closed swarm listens on TLS only."""
    res = CliRunner().invoke(app, ["up", str(TRIANGLE), "--listen", "tcp/127.0.0.1:7447",
                                   "--connect", "tcp/127.0.0.1:7448", "--out", str(tmp_path)])
    assert res.exit_code == 2 and "--listen is for the run's own router" in res.output
    assert not list(tmp_path.iterdir())  # refused before anything ran
    certs = tmp_path / "certs"
    made = CliRunner().invoke(app, ["certs", str(certs), "--topology", str(TRIANGLE)])
    assert made.exit_code == 0, made.output
    res = CliRunner().invoke(app, ["up", str(TRIANGLE), "--secure", str(certs), "--listen",
                                   "tcp/127.0.0.1:7447", "--out", str(tmp_path / "run")])
    assert res.exit_code == 2 and "tls/ endpoints only" in res.output

"""``swarmrt report`` / :func:`swarmrt.report.run_report`: figures, the Markdown page, errors.

One short triangle run (5 s, in-process) is shared by the module; each test reads it.
"""

from __future__ import annotations

import json
import re
import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmrt import metrics as M
from swarmrt.cli import app
from swarmrt.report import (
    FIGURES,
    REPORT,
    ReportError,
    chatters,
    continuous_angle,
    fault_events,
    fig_guard,
    fig_velocities,
    load_run,
    run_report,
)
from swarmrt.run import SUMMARY
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

TOPOLOGIES = Path(__file__).resolve().parent.parent / "topologies"
TRIANGLE = TOPOLOGIES / "triangle.toml"
EXPECTED = [name for name, _, _ in FIGURES]  # the triangle has every kind of figure
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _sim(topology_path: Path, run_dir: Path, overrides: list[str]) -> Path:
    topo = load_topology(topology_path, overrides)
    run_sim(topo, run_dir, topology_path=topology_path, base_dir=topology_path.parent)
    return run_dir


@pytest.fixture(scope="module")
def tri_run(tmp_path_factory) -> tuple[Path, Path]:
    """(run folder, report.md) of a 5 s triangle run, reported from summary.json alone."""
    run_dir = _sim(TRIANGLE, tmp_path_factory.mktemp("tri") / "run", ["sim.duration=5"])
    return run_dir, run_report(run_dir)


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_every_figure_is_a_valid_nontrivial_png(tri_run):
    run_dir, _ = tri_run
    from matplotlib.image import imread

    for name in EXPECTED:
        path = run_dir / "figures" / f"{name}.png"
        assert path.is_file(), f"missing figure {name}"
        assert path.stat().st_size > 20_000, f"{name}: only {path.stat().st_size} bytes"
        w, h = _png_size(path)
        assert w >= 800 and h >= 400, (name, w, h)
        img = imread(path)  # decodes the whole image: a truncated file fails here
        assert img.shape[:2] == (h, w)
        # not a blank canvas: a plot has many distinct colours
        assert len(np.unique(img.reshape(-1, img.shape[-1])[::97], axis=0)) > 20, name


def test_page_links_every_figure_and_has_the_metrics_table(tri_run):
    run_dir, page = tri_run
    assert page == run_dir / REPORT
    text = page.read_text(encoding="utf-8")
    assert text.startswith("# swarmrt report: triangle")
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert sorted(links) == sorted(f"figures/{n}.png" for n in EXPECTED)
    for link in links:
        assert not Path(link).is_absolute()
        assert (run_dir / link).is_file(), link
    # run facts
    for fact in ("**mode**: sim", "**clock**: lockstep", "**duration**: 5 s", "**dt**: 0.01 s",
                 "**wall time**:"):
        assert fact in text, fact
    # the metrics table: header with the paper's RMSE, one row per robot with our numbers
    summary = json.loads((run_dir / SUMMARY).read_text())
    header = next(ln for ln in text.splitlines() if ln.startswith("| robot |"))
    assert "paper RMSE [m]" in header and "RMSE pos [m]" in header
    for rid in ("R0", "R1", "R2", "R3"):
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| {rid} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert float(cells[2]) == pytest.approx(summary["robots"][rid]["rmse_position"], abs=6e-5)
        paper = load_topology(TRIANGLE).paper.rmse[rid]
        assert float(cells[3]) == pytest.approx(paper, abs=6e-5)


def test_recorded_overrides_are_used_and_named(tri_run):
    """The run used --set sim.duration=5; the file says 60 s: the page says which it used."""
    run_dir, page = tri_run
    text = page.read_text(encoding="utf-8")
    assert "differs from the file" in text and "topology.toml in the run folder" in text
    run = load_run(run_dir)
    assert run.topology.sim.duration == 5.0
    assert "0–5 s" in run.label


def test_moved_topology_file_fails_with_one_line(tmp_path):
    moved = tmp_path / "tri.toml"
    shutil.copy(TRIANGLE, moved)
    run_dir = _sim(moved, tmp_path / "run", ["sim.duration=0.5"])
    moved.unlink()
    # the run folder holds the topology as run: the report needs no other file
    assert load_run(run_dir).topology.sim.duration == 0.5
    (run_dir / "topology.toml").unlink()  # a folder of an older swarmrt: the file it names
    with pytest.raises(ReportError) as err:
        run_report(run_dir)
    msg = str(err.value)
    assert "\n" not in msg and "tri.toml not found" in msg and "--topology" in msg
    res = CliRunner().invoke(app, ["report", str(run_dir)])
    assert res.exit_code == 2, (res.stdout, res.stderr)
    assert len(res.stderr.strip().splitlines()) == 1 and "not found" in res.stderr
    assert "Traceback" not in res.stderr
    # the way out the message names: pass the scenario (the recorded overrides are noted)
    run = load_run(run_dir, load_topology(TRIANGLE))
    assert run.topology.name == "triangle" and len(run.t) == 51
    res = CliRunner().invoke(app, ["report", str(run_dir), "--set", "sim.dt=0.02"])
    assert res.exit_code == 2 and "--set needs --topology" in res.stderr


def test_cli_report_on_a_missing_folder_exits_2_with_one_line(tmp_path):
    res = CliRunner().invoke(app, ["report", str(tmp_path / "no-such-run")])
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "no-such-run" in lines[0] and "no such run folder" in lines[0]


def test_cli_report_on_a_folder_that_is_not_a_run(tmp_path):
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "summary.json" in res.stderr


def test_sim_report_flag_writes_the_page(tmp_path):
    out = tmp_path / "run"
    res = CliRunner().invoke(app, ["sim", str(TRIANGLE), "--duration", "1", "--out", str(out),
                                   "--no-progress", "--report"])
    assert res.exit_code == 0, (res.stdout, res.stderr, res.exception)
    assert (out / REPORT).is_file() and (out / "figures" / "total_error.png").is_file()
    assert str(out / REPORT) in res.stdout
    # the topology sim passes in is the one it ran: no "differs" note
    assert "differs" not in (out / REPORT).read_text(encoding="utf-8")


def test_leader_body_frame_errors_reproduce_the_recorded_sliding_variable(tri_run):
    """S = x_e0 − k0 y_e0 sgn(ω_r) (eq. 33) from the figure's errors equals the leader's own S."""
    run_dir, _ = tri_run
    run = load_run(run_dir)
    e = M.leader_tracking_errors(run.ts, run.topology)
    s = e["x_e0"] - run.topology.leader.k0 * e["y_e0"] * np.sign(run.ts["ref.omega"])
    np.testing.assert_allclose(s, run.ts["R0.S"], atol=1e-9)


def test_continuous_angle_has_no_branch_cut_jumps_and_ends_wrapped():
    t = np.linspace(0.0, 1.0, 1001)
    d = M.wrap(np.array(3.0 + 6.0 * t))  # turns through +π twice
    c = continuous_angle(d)
    assert np.max(np.abs(np.diff(c))) < 0.1
    assert -np.pi < c[-1] <= np.pi and c[-1] == pytest.approx(d[-1])
    c[:10] = np.nan
    assert np.isnan(continuous_angle(c)[:10]).all() and np.isfinite(continuous_angle(c)[10:]).all()


def test_chatter_detection():
    k = np.arange(2000)
    smooth = 3.0 - 0.25 * np.cos(0.0024 * k)
    assert not chatters(smooth)
    assert chatters(smooth + 5.0 * (-1.0) ** k)  # the sgn(S) chattering of v0 with α = 5
    assert not chatters(smooth + 1e-6 * (-1.0) ** k)  # invisible at the signal's scale


def test_many_followers_share_one_legend_entry(tmp_path):
    run_dir = _sim(TOPOLOGIES / "large.toml", tmp_path / "run", ["sim.duration=1"])
    run = load_run(run_dir)
    assert len(run.topology.follower_ids) == 12
    fig = fig_velocities(run)
    for ax in fig.axes:
        leg = ax.get_legend()
        if leg is not None:
            assert len(leg.get_texts()) <= 6, [t.get_text() for t in leg.get_texts()]


def test_fault_instants_are_listed_for_the_figures():
    topo = load_topology(TRIANGLE, faults=["impulse at=15 robot=R0 dx=2",
                                           "delay ms=50 start=5 end=10"])
    assert fault_events(topo) == [(5.0, "delay starts"), (10.0, "delay ends"), (15.0, "impulse")]


def test_no_guard_figure_for_a_law_without_the_division(tri_run):
    run_dir, _ = tri_run
    kan = load_topology(TRIANGLE, ["sim.duration=5", "follower.controller=kanayama"])
    run = load_run(run_dir, kan)
    assert fig_guard(run) is None
    assert any("differs from the topology recorded" in n for n in run.notes)
    assert fig_guard(load_run(run_dir)) is not None


def test_chaos_crashes_are_marked_in_the_figures():
    from swarmrt.chaos import crash_schedule
    from swarmrt.report import fault_events

    topo = load_topology(TRIANGLE, ["sim.duration=34"],
                         ["chaos every=4 mode=periodic jitter=1 end=26"])
    crashes = crash_schedule(topo)
    assert crashes
    marks = fault_events(topo)
    assert [(c.at, f"crash {c.robot}") for c in crashes] == [m for m in marks
                                                             if m[1].startswith("crash ")]
    assert (26.0, "chaos ends") in marks

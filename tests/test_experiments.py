"""``swarmrt experiments``: the paper's experiments as files, a verdict for every claim.

The quick mode runs the whole pipeline (plan every case, run in the process pool, analyse each
run, draw every figure, write the page) on 6 s runs; the full definitions are only planned
(every run of every case validated), which is what would fail first if a file were wrong.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmrt import metrics as M
from swarmrt.cli import app
from swarmrt.experiments import (
    CaseResults,
    RunResult,
    case_definition,
    load_experiments,
    merge_params,
)
from swarmrt.paperclaims import CLAIMS, boundary
from swarmrt.recorder import TIMESERIES
from swarmrt.sweep import plan_sweep
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
VERDICT = r"\*\*(reproduced|not reproduced|not testable)\*\*"


def test_quick_report_has_a_verdict_for_every_claim_and_its_figures(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    out, runs = tmp_path / "docs", tmp_path / "runs"
    res = CliRunner().invoke(app, ["experiments", "--quick", "--out", str(out), "--runs",
                                   str(runs), "--no-progress"])
    assert res.exit_code == 0, res.output
    page = (out / "README.md").read_text(encoding="utf-8")
    assert "QUICK MODE" in page
    paper_claims = [c for c in CLAIMS if c.source == "paper"]
    for claim in CLAIMS:
        counted = VERDICT if claim.source == "paper" else (
            r"(reproduced|not reproduced|not testable) \(not counted\)")
        # columns: claim, §, quote, verdict, with Kanayama, with lookahead
        row = re.search(rf"^\| {claim.id} \| [^|]+ \| .+ \| {counted} \| [^|]+ \| [^|]+ \|$",
                        page, re.M)
        assert row, f"no verdict row for {claim.id}"
        assert re.search(rf"^\*\*{claim.id} — (REPRODUCED|NOT REPRODUCED|NOT TESTABLE)\.\*\*",
                         page, re.M), f"no verdict paragraph for {claim.id}"
    n = re.search(r"(\d+) claims of the paper: \*\*(\d+) reproduced, (\d+) not reproduced, "
                  r"(\d+) not testable", page)
    assert n and int(n.group(1)) == len(paper_claims) == sum(int(n.group(i)) for i in (2, 3, 4))
    assert len(paper_claims) == 25 and [c.id for c in CLAIMS if c.source != "paper"] == ["D5"]
    # claims that need controllers we do not have are never marked reproduced
    for cid in ("E1", "E2"):
        assert re.search(rf"^\| {cid} \| .* \| \*\*not testable\*\* \|", page, re.M)
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", page)
    assert len(figures) >= 8
    for name in figures:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    # issue 4: the 30 % loss check reports the measured drop fraction
    check = re.search(r"loss 30 % on every link:\*\* \d+ runs .*drop fraction (0\.\d+)–(0\.\d+)",
                      page)
    assert check and 0.2 < float(check.group(1)) <= float(check.group(2)) < 0.4
    # written outside docs/experiments, its links still reach experiments/; no tracker words
    for link in re.findall(r"\]\(([^)]*experiments/[^)]*)\)", page):
        assert (out / link).resolve().exists(), link
    assert not re.search(r"\bissue\b", page, re.I) and "≈ 0 min" not in page
    # every case prints the sweep that re-runs it
    assert page.count("swarmrt sweep topologies/triangle.toml") >= 8
    # run folders keep their summary, not the 5 MB record
    summaries = list(runs.rglob("summary.json"))
    assert summaries and not list(runs.rglob(TIMESERIES))
    assert (runs / "experiments.json").is_file()


def test_every_case_of_every_file_plans_in_full_mode(tmp_path):
    exps = load_experiments(ROOT / "experiments")
    assert {e.id for e in exps} >= {c.experiment for c in CLAIMS}
    total = 0
    for exp in exps:
        for case in exp.spec.case:
            d = case_definition(exp, case, quick=False, runtime="sim")
            _, runs = plan_sweep(d.topology, d.params, faults=d.faults, sets=d.sets,
                                 repeat=d.repeat, runtime=d.runtime,
                                 out=tmp_path / exp.id / case.name)
            assert runs, (exp.id, case.name)
            total += len(runs)
    assert total > 150


def test_merge_params_replaces_by_key():
    assert merge_params(["a=1,2", "b=3"], ["b=4", "c=5"]) == ["a=1,2", "b=4", "c=5"]
    assert merge_params(["a=1,2"], ["c=5"], add=False) == ["a=1,2"]


def test_shape_error_and_margin_of_the_triangle():
    topo = load_topology(ROOT / "topologies" / "triangle.toml")
    assert M.shape_margin(topo) == pytest.approx(0.75)  # R2–R3 slots are 1.5 m apart
    t = np.arange(5) * 0.01
    ts = {"t": t}
    for r in topo.robots:  # the pattern intact, shifted by (7, −3): no shape error …
        ts[f"{r.id}.x"] = np.full(5, r.offset[0] + 7.0)
        ts[f"{r.id}.y"] = np.full(5, r.offset[1] - 3.0)
    assert np.allclose(M.shape_error(ts, topo), 0.0)
    ts["R3.y"] = ts["R3.y"] + 0.5  # … R3 moved by 0.5 m: the largest pair error is 0.5
    assert np.allclose(M.shape_error(ts, topo), 0.5)


def test_recovery_of_a_step():
    t = np.arange(0, 10, 0.01)
    y = np.where(t < 4.0, 0.1, np.where(t < 6.0, 1.0, 0.1))
    r = M.recovery(t, y, 4.0, 10.0)
    assert r["pre"] == pytest.approx(0.1) and r["peak"] == pytest.approx(1.0)
    assert r["recovery_s"] == pytest.approx(2.0, abs=0.011)
    never = M.recovery(t, np.where(t < 4.0, 0.1, 1.0), 4.0, 10.0)
    assert never["recovery_s"] is None


def _run(ms: float, held: bool) -> RunResult:
    r = RunResult("delay", "chain", {"ms": ms}, 0, 1, "sim", [], [], "", ok=True)
    r.metrics = {"held": held}
    return r


def test_boundary_of_a_criterion():
    pairs = [(d, _run(d, d < 130)) for d in (0.0, 100.0, 120.0, 140.0, 400.0)]
    lost = lambda r: not r.m("held")  # noqa: E731
    assert boundary(pairs, lost) == (120.0, 140.0, True)
    assert boundary(pairs[:3], lost) == (120.0, None, True)
    bumpy = [*pairs[:3], (140.0, _run(140.0, False)), (200.0, _run(200.0, True))]
    assert boundary(bumpy, lost) == (120.0, 140.0, False)
    cr = CaseResults("chain", "", None, [r for _, r in pairs])  # type: ignore[arg-type]
    assert [r.p("ms") for r in cr.find(ms=140)] == [140.0]

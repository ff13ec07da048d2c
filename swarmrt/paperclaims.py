"""The claims of the paper's Section 4.2–4.6 (DIGEST §7), each judged on our runs.

:data:`CLAIMS` holds every claim with the paper's words (quoted from the text) and the experiment
that tests it. :func:`build` turns :class:`swarmrt.experiments.Results` into one report section
per experiment (tables, PNG figures), a :class:`Verdict` per claim and the project's own checks
(the project's own checks). :func:`refinements` asks for the runs that bisect the delay at which
the formation is lost.

How a verdict is decided (the same words as on the page, :func:`definitions_lines`):

* A claim is judged for the paper's method as we implement it: the distributed estimator (43)
  with the PD law (61 + 69) and our 1/Ω floor guard (``follower.controller = "pd"``). The same
  criterion is also applied to the non-singular Kanayama law on the same estimate
  (``"kanayama"``), shown in its own column; it never changes the verdict.
* ``reproduced``: our numbers meet the criterion written beside the claim; ``not reproduced``:
  they do not (the numbers are given); ``not testable``: we cannot run what the claim is about
  (controllers of refs. [13] and [18]) or a run it needs failed.
* Vague words get one fixed meaning each: "comparable", "slight", "marginal" = within REL
  (25 %) of the reference value; "significantly" = better by at least REL; "increased",
  "slower", "faster" = a relative change of more than CHANGE (5 %); "within a few seconds",
  "promptly" = within FEW_S (5 s).
* Where the paper says "error" or "accuracy" without more, the settled-window position RMSE is
  used (the start-up transient of the PD law dominates the full-run RMSE); the full-run RMSE
  (the paper's metric, t = 0 included) is always printed beside it.
"""

from __future__ import annotations

import io
import math
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from matplotlib.figure import Figure

if TYPE_CHECKING:
    from swarmrt.experiments import CaseResults, ExperimentResults, Results, RunResult

VerdictWord = Literal["reproduced", "not reproduced", "not testable"]
REL = 0.25
CHANGE = 0.05
FEW_S = 5.0
PAPER_TOL = 0.25
DPI = 80
LAW = "follower.controller"
KIND = "estimator.kind"
LAWS = ("pd", "kanayama", "lookahead")
LAW_NAME = {"pd": "PD (eq. 69, our 1/Ω guard)", "p": "P only (K2 = 0)",
            "kanayama": "Kanayama (comparison)",
            "lookahead": "lookahead (ours, speed ≤ 10 m/s, turn rate ≤ 10 rad/s)"}
LAW_SHORT = {"pd": "PD", "p": "P only", "kanayama": "Kanayama", "lookahead": "Lookahead"}
KIND_NAME = {"distributed": "proposed (estimator 43)", "centralized": "centralized",
             "consensus": "consensus, no estimator"}
COLORS = {"pd": "#1f77b4", "kanayama": "#d62728", "p": "#9467bd", "lookahead": "#8c564b",
          "distributed": "#1f77b4", "centralized": "#2ca02c", "consensus": "#ff7f0e"}


# ----------------------------------------------------------------------------------------------
# claims


@dataclass(frozen=True)
class Claim:
    id: str
    section: str
    quote: str
    experiment: str
    criterion: str
    source: str = "paper"


CLAIMS: tuple[Claim, ...] = (
    Claim("T1", "4.2.1", "The follower robots consistently maintained formation and demonstrated "
          "low RMSE values across all scenarios.", "trajectories",
          "on the line, the circle and the sinusoid: formation held (shape error < margin over "
          "the late window) and settled RMSE of every robot < the shape margin"),
    Claim("T2", "4.2.1", "minor increases in tracking error were observed for the sinusoidal "
          "path due to sharp directional changes", "trajectories",
          "settled RMSE (followers' mean) on the sinusoid above the circle's by > CHANGE, and "
          "still below the shape margin"),
    Claim("T3", "4.2.1", "the system preserved stability and global asymptotic convergence",
          "trajectories", "on every shape: E(t) settles below the convergence threshold and "
          "stays there"),
    Claim("D1", "4.2.2", "The control system remained stable under delays up to 100 ms",
          "delay", "no divergence at 0, 50 and 100 ms"),
    Claim("D2", "4.2.2", "with only slight degradation in tracking accuracy and increased "
          "response time.", "delay",
          "full-run RMSE (followers' mean, the paper's metric) at 50 and 100 ms within REL of "
          "the 0 ms value (the settled RMSE is printed beside it)"),
    Claim("D3", "4.2.2", "For a 200 ms delay, transient tracking errors increased marginally",
          "delay", "max E(t) over the transient (t < T/3) at 200 ms within ±REL of 0 ms "
          "(two-sided: a decrease beyond REL fails too)"),
    Claim("D4", "4.2.2", "but the follower robots continued to converge to the desired "
          "trajectory without violating formation constraints.", "delay",
          "at 200 ms: E(t) converges (below the threshold to the end) and the formation is "
          "held"),
    Claim("D5", "4.2.2", "consensus with pinning gain γ and delay τ is known to lose stability "
          "near γτ ≈ π/2 — with γ = 10 that is ~157 ms", "delay",
          "the runs diverge at a delay between 100 and 200 ms (first diverging delay)",
          source="DIGEST §7 (a note, not the paper)"),
    Claim("G1", "4.2.3", "The system showed graceful degradation in tracking performance [...] "
          "as gains deviated from their tuned values.", "gains",
          "over K1 × K2 ∈ {−40, −20, 0, +20, +40 %}²: no point's settled RMSE more than REL "
          "above the nominal point's"),
    Claim("G2", "4.2.3", "Lower gains resulted in slower response and increased steady-state "
          "error", "gains", "K1 and K2 both −20 % and −40 %: slower response = full-run RMSE (the "
          "quantity of the paper's Figure 20; it integrates the start-up transient) above "
          "nominal by > CHANGE, and settled RMSE (steady state) above nominal by > CHANGE"),
    Claim("G3", "4.2.3", "while higher gains introduced mild overshoot but improved "
          "responsiveness.", "gains", "K1 and K2 both +20 % and +40 %: full-run RMSE below "
          "nominal by > CHANGE (overshoot is not judged)"),
    Claim("G4", "4.2.3", "In all cases, the formation remained intact, and the system avoided "
          "instability or oscillations", "gains",
          "every point of the grid: formation held and no divergence"),
    Claim("A1", "4.3", "Proposed Method (Estimator + PD): Lowest and fastest-converging error.",
          "ablation", "in the ideal and the degraded network: the full method has the lowest "
          "settled RMSE and converges no later than every ablated variant"),
    Claim("A2", "4.3", "Without Estimator: Higher error, slower convergence.", "ablation",
          "consensus (ideal, degraded) and centralized with the degraded network (\"delayed or "
          "partial leader information\"): settled RMSE above the full method's by > CHANGE, "
          "and convergence later (or never, where the full method converges)"),
    Claim("A3", "4.3", "Without D-Term: Moderate performance with slower error decay than the "
          "full method.", "ablation",
          "P only (K2 = 0): converges, later than the full method, with a settled RMSE between "
          "the full method's and the no-estimator (consensus) one's"),
    Claim("E1", "4.4", "the bioinspired control model successfully mitigates the velocity "
          "discontinuities typically observed in backstepping-based controllers", "baseline",
          "needs the backstepping controller of ref. [13], which we do not implement"),
    Claim("E2", "4.4", "the controller from [18] experiences considerably higher errors during "
          "the initial phase of operation.", "baseline",
          "needs the distributed-observer controller of ref. [18], which we do not implement"),
    Claim("S1", "4.5", "The controller successfully compensated for the disturbance within a "
          "few seconds, realigning the leader to its intended path.", "disturbances",
          "after the leader impulse: the leader's tracking error back to its pre-impulse level "
          "within FEW_S"),
    Claim("S2", "4.5", "The follower robots, relying on the distributed estimator, adapted to "
          "the leader’s corrective motion without compromising the triangular formation.",
          "disturbances", "after the leader impulse: the followers' shape error stays below "
          "the shape margin"),
    Claim("S3", "4.5", "These perturbations disrupted the formation briefly. However, the "
          "PD-based control law, supported by the estimator, promptly corrected the deviations, "
          "and the swarm regained the desired formation with minimal tracking error growth.",
          "disturbances", "after each lateral push: E(t) back to its pre-push level within "
          "FEW_S, and its peak at most REL above its value right after the push"),
    Claim("M0", "abstract", "The leader robot achieved a low RMSE of 1.6572", "baseline",
          "our leader's full-run RMSE (60 s) within PAPER_TOL of 1.6572"),
    Claim("M1", "4.6", "the proposed method achieved a formation tracking RMSE of 2.6425, "
          "3.0132, and 4.2132 for followers R1, R2, and R3, respectively.", "baseline",
          "each follower's full-run RMSE (60 s, t = 0 included) within PAPER_TOL of the paper's"),
    Claim("M2", "4.6", "These values are comparable to or better than those observed with "
          "centralized control under ideal conditions", "strategies",
          "ideal network: followers' mean full-run RMSE of the proposed method at most REL above "
          "the centralized one's"),
    Claim("M3", "4.6", "but show significantly more resilience when subject to packet loss or "
          "network delays.", "strategies",
          "under loss 30 %, delay 100 ms, delay 200 ms and delay 100 ms + loss 30 % on every "
          "link: settled RMSE of the proposed method at least REL below the centralized one's"),
    Claim("M4", "4.6", "When benchmarked against a basic distributed consensus-based controller "
          "without estimation, the proposed method demonstrated faster convergence and smaller "
          "steady-state errors, especially when the leader executed dynamic trajectories.",
          "strategies", "Section 4 scenario, ideal network: the followers' convergence (their "
          "error to the leader's actual pose plus offset stays below the threshold) earlier by "
          "> CHANGE and settled RMSE smaller by > CHANGE than consensus (the trajectory shapes "
          "are shown)"),
    Claim("M5", "4.6", "the proposed method maintained formation integrity even under sudden "
          "disturbances and topology changes, scenarios where the performance of centralized "
          "and conventional distributed methods degraded considerably.", "strategies",
          "leader impulse + lateral pushes, a 5 s link outage, a topology switch: the proposed "
          "method holds the formation in each, and centralized and consensus each have a "
          "settled RMSE above the proposed one's by ≥ REL (or lose the formation)"),
)
CLAIM = {c.id: c for c in CLAIMS}

#: criteria changed in this revision, and why (the page's closing note cites them)
CRITERION_CHANGES = {
    "D2": "criterion changed: judged on the full-run RMSE (the paper's metric), no longer on the "
          "settled RMSE, whose 0 ms baseline (≈ 4 cm) is mostly the one-tick lag of our timing "
          "rule, so ±25 % of it flipped on noise",
    "D3": "criterion changed: two-sided (it passed on a decrease before)",
    "D5": "no longer counted: a note of the DIGEST, not a claim of the paper",
    "M4": "criterion changed: the followers' convergence (error to the leader's actual pose), not "
          "E(t)'s, which is the leader's own (12.87 s in every run)",
}


@dataclass
class Verdict:
    claim: Claim
    verdict: VerdictWord
    ours: str
    reason: str
    kanayama: str = "n/a"
    lookahead: str = "n/a"

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self.claim), "verdict": self.verdict, "ours": self.ours,
                "reason": self.reason, "kanayama": self.kanayama, "lookahead": self.lookahead}


@dataclass
class Check:
    """A check of this project (the project's own), not a claim of the paper."""

    name: str
    ok: bool | None
    detail: str

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class Section:
    title: str
    lines: list[str] = field(default_factory=list)


def _word(ok: bool | None) -> VerdictWord:
    return "not testable" if ok is None else ("reproduced" if ok else "not reproduced")


def _ka_word(ok: bool | None) -> str:
    return "n/a" if ok is None else ("holds" if ok else "does not hold")


def verdict(cid: str, ok: bool | None, ours: str, reason: str, ka: bool | None = None,
            ka_text: str | None = None, la: bool | None = None,
            la_text: str | None = None) -> Verdict:
    return Verdict(CLAIM[cid], _word(ok), ours, reason,
                   ka_text if ka_text is not None else _ka_word(ka),
                   la_text if la_text is not None else _ka_word(la))


def judged(cid: str, fn: Callable[[str], tuple[bool | None, str]], reason: str,
           prefix: str = "") -> Verdict:
    """The verdict of claim ``cid`` from ``fn(law) -> (ok, text)`` for every law of LAWS: the PD
    law decides, the others get their own column."""
    res = {law: fn(law) for law in LAWS}
    ours = prefix + ". ".join(f"{LAW_SHORT[law]}: {txt}" for law, (_, txt) in res.items())
    return verdict(cid, res["pd"][0], ours, reason, res["kanayama"][0],
                   la=res["lookahead"][0])


# ----------------------------------------------------------------------------------------------
# small helpers


def fmt(x: Any, spec: str = ".3g", unit: str = "") -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float) and not math.isfinite(x):
        return "—"
    return format(x, spec) + unit


def table(head: Sequence[str], rows: Iterable[Sequence[Any]], align: str | None = None
          ) -> list[str]:
    rows = [[str(c) for c in r] for r in rows]
    al = align or ("l" + "r" * (len(head) - 1))
    sep = ["---:" if a == "r" else "---" for a in al]
    return ["| " + " | ".join(head) + " |", "|" + "|".join(sep) + "|",
            *["| " + " | ".join(r) + " |" for r in rows]]


def _all(xs: Iterable[bool | None]) -> bool | None:
    xs = list(xs)
    if any(x is None for x in xs):
        return None
    return all(xs)


def _lt(a: float | None, b: float | None, factor: float = 1.0) -> bool | None:
    """a < factor·b (None when either is missing)."""
    if a is None or b is None:
        return None
    return a < factor * b


def _conv(r: RunResult | None) -> float:
    """Convergence time, inf when E never settles (for comparisons)."""
    if r is None or not r.ok:
        return math.nan
    c = r.m("convergence_time_s")
    return math.inf if c is None else float(c)


def _arr(xs: Sequence[Any] | None) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in (xs or [])], dtype=float)


def _save(fig: Figure, out: Path, name: str) -> str:
    """Write ``fig`` as a 64-colour palette PNG (line plots lose nothing visible; ~¼ the size)."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, dpi=DPI, format="png", pil_kwargs={"compress_level": 1})
    buf.seek(0)
    with Image.open(buf) as im:
        im.convert("RGB").quantize(colors=64, method=Image.Quantize.MEDIANCUT).save(
            out / name, optimize=True)
    return name


def _fit_y(ax: Any, runs: Iterable[RunResult | None], key: str, t0: float, t1: float,
           log: bool = True) -> None:
    """y-limits that hold every curve ``key`` of ``runs`` over t0 ≤ t ≤ t1 (the shown part)."""
    vals = []
    for r in runs:
        if r is None or not r.ok or not r.curves:
            continue
        t = _arr(r.curves["t"])
        y = _arr(r.curves[key]) if key in ("E", "shape", "speed") else _arr(
            r.curves["track"][key])
        y = y[(t >= t0) & (t <= t1) & np.isfinite(y) & ((y > 0) if log else True)]
        vals += [float(y.min()), float(y.max())] if len(y) else []
    if vals:
        lo, hi = min(vals), max(vals)
        ax.set_ylim(lo / 1.5, hi * 1.5) if log else ax.set_ylim(0.0, hi * 1.1)


def _img(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


def _fig(nrows: int, ncols: int, w: float, h: float, bottom_in: float = 0.5,
         top_in: float = 0.35) -> tuple[Figure, np.ndarray]:
    """A grid of axes with a fixed layout (matplotlib's tight layout costs seconds per figure)."""
    fig = Figure(figsize=(w, h))
    axes = fig.subplots(nrows, ncols, squeeze=False)
    fig.subplots_adjust(left=0.6 / w, right=1.0 - 0.15 / w, bottom=bottom_in / h,
                        top=1.0 - top_in / h, wspace=0.75 * ncols / w, hspace=0.9 * nrows / h)
    return fig, axes


def _events_axes(ax: Any, run: RunResult | None) -> None:
    for ev in (run.events if run is not None else []):
        ax.axvline(ev["t"], color="0.5", ls=":", lw=1.0)


def _curve(ax: Any, run: RunResult | None, key: str = "E", log: bool = True, **kw: Any) -> None:
    if run is None or not run.ok or not run.curves:
        return
    t = _arr(run.curves["t"])
    y = _arr(run.curves[key]) if key in ("E", "shape", "speed") else _arr(
        run.curves["track"][key])
    if log:
        y = np.where(y > 0, y, np.nan)
    ax.plot(t, y, **kw)
    if log:
        ax.set_yscale("log")


def _cmd(cr: CaseResults, results: Results) -> str:
    return f"`{cr.definition.command(results.root)}`"


def experiments_link(results: Results, name: str = "") -> str:
    """A link from the report's folder to ``experiments/NAME`` (the page may be written anywhere
    with ``--out``)."""
    rel = os.path.relpath(results.root / "experiments", results.out.resolve())
    return Path(rel, name).as_posix() + ("" if name else "/")


def _commands(er: ExperimentResults, results: Results) -> list[str]:
    out = [f"Experiment file [`experiments/{er.experiment.id}.toml`]"
           f"({experiments_link(results, er.experiment.id + '.toml')}); each case is one sweep:",
           ""]
    for cr in er.cases.values():
        out.append(f"- `{cr.name}`{' — ' + cr.label if cr.label else ''}: {_cmd(cr, results)}")
    return [*out, ""]


def criterion_text(c: Claim) -> str:
    """The claim's criterion with the named tolerances spelled out."""
    text = c.criterion
    for name, value in (("PAPER_TOL", f"{PAPER_TOL:.0%}"), ("REL", f"{REL:.0%}"),
                        ("CHANGE", f"{CHANGE:.0%}"), ("FEW_S", f"{FEW_S:g} s")):
        text = re.sub(rf"\b{name}\b", value, text)
    return text


def _legend(ax: Any, **kw: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(**kw)


def _verdict_lines(vs: Sequence[Verdict]) -> list[str]:
    out: list[str] = []
    for v in vs:
        out += [f"**{v.claim.id} — {v.verdict.upper()}.** *“{v.claim.quote}”* "
                f"({v.claim.source}, §{v.claim.section}). Criterion: {criterion_text(v.claim)}. "
                f"Ours: {v.ours}. {v.reason}"
                + ("" if v.kanayama == "n/a" else f" With the Kanayama law: {v.kanayama}.")
                + ("" if v.lookahead == "n/a" else f" With the lookahead law: {v.lookahead}."),
                ""]
    return out


def _rmse_row(r: RunResult | None, ids: Sequence[str]) -> list[str]:
    return [fmt(r.m(f"rmse_position.{i}") if r else None) for i in ids]


def _follower_ids(r: RunResult | None) -> list[str]:
    if r is None:
        return []
    return sorted(k.split(".", 1)[1] for k in r.metrics
                  if k.startswith("rmse_settled.") and not k.endswith(".R0"))


# ----------------------------------------------------------------------------------------------
# baseline: the Section 4 scenario, headline RMSE, 4.4 (not testable) with a stand-in


def section_baseline(er: ExperimentResults, results: Results, out: Path
                     ) -> tuple[Section, list[Verdict]]:
    from swarmrt.metrics import speed_bound_rmse
    from swarmrt.topology import load_topology

    sec = Section("Abstract, §4.4, §4.6 — the Section 4 scenario (headline RMSE, E(t))")
    cr = er.case("main")
    runs = {law: cr.one({LAW: law}) if cr else None for law in LAWS}
    pd = runs["pd"]
    paper = {"R0": 1.6572, "R1": 2.6425, "R2": 3.0132, "R3": 4.2132}
    dur = fmt(pd.m("duration_s") if pd else None, ".0f")
    sec.lines += _commands(er, results)
    bound: dict[str, float | None] = {}
    if cr is not None and pd is not None:
        topo = load_topology(cr.definition.topology, list(pd.overrides))
        bound = speed_bound_rmse(topo, 10.0, pd.m("duration_s"))
    sec.lines += [f"Full-run position RMSE over 0–{dur} s, t = 0 included (the paper's metric; "
                  "the paper does not print its duration), beside the settled one. *Bound at "
                  "10 m/s*: the smallest RMSE any robot whose speed never exceeds 10 m/s can "
                  "have, even knowing its slot exactly (`swarmrt.metrics.speed_bound_rmse`: "
                  "|p − p*| ≥ |p*(t) − p(0)| − 10 t):", ""]
    rows = []
    for rid, pv in paper.items():
        rows.append([rid, fmt(pv, ".4f"), fmt(bound.get(rid), ".3f"),
                     *[fmt(r.m(f"rmse_position.{rid}") if r else None) for r in runs.values()],
                     *[fmt(r.m(f"rmse_settled.{rid}") if r else None) for r in runs.values()],
                     *[fmt(r.m(f"final_position_error.{rid}") if r else None)
                       for r in runs.values()]])
    sec.lines += table(["robot", "paper RMSE [m]", "bound at 10 m/s",
                        *[f"ours {LAW_SHORT[law]}" for law in LAWS],
                        *[f"settled {LAW_SHORT[law]}" for law in LAWS],
                        *[f"final err {LAW_SHORT[law]}" for law in LAWS]], rows)
    peaks = {law: (r.m("v_peak_early") if r else None) for law, r in runs.items()}
    trans = {law: (r.m("E_transient_max") if r else None) for law, r in runs.items()}
    thr = pd.m("convergence_threshold") if pd else None
    sec.lines += ["", "Largest follower speed in the first 5 s: "
                  + ", ".join(f"{LAW_SHORT[k]} {fmt(v, '.4g')} m/s" for k, v in peaks.items())
                  + "; largest E(t) before T/3: "
                  + ", ".join(f"{LAW_SHORT[k]} {fmt(v)}" for k, v in trans.items())
                  + f"; E converges (< {fmt(thr)}) at "
                  + ", ".join(f"{LAW_SHORT[k]} "
                              f"{fmt(r.m('convergence_time_s') if r else None, '.2f', ' s')}"
                              for k, r in runs.items()) + ".", ""]
    lim = er.case("limits")
    if lim is not None and lim.runs:
        lrows = []
        for r in sorted(lim.runs, key=lambda r: (LAWS.index(r.p(LAW)) if r.p(LAW) in LAWS
                                                 else 9, r.p("follower.v_max") or 0)):
            lrows.append([LAW_SHORT.get(r.p(LAW), r.p(LAW)), fmt(r.p("follower.v_max"), "g"),
                          fmt(r.p("follower.omega_max"), "g"), fmt(r.m("rmse_followers_mean")),
                          fmt(r.m("final_position_error_max")), fmt(r.m("converged")),
                          fmt(r.m("held")), fmt(r.m("v_peak"), ".3g")])
        sec.lines += ["Actuator limits (beyond the paper): every law with its commands "
                      "clipped at speed ≤ v_max, turn rate ≤ ω_max (the lookahead law's own "
                      "default is 10 m/s, 10 rad/s). Does the paper's law converge at all with a "
                      "limit of "
                      "20 m/s or less?", ""]
        sec.lines += table(["law", "v_max [m/s]", "ω_max [rad/s]", "RMSE followers (full)",
                            "largest final err [m]", "E converged", "held", "peak speed"], lrows,
                           "lrrrrllr")
        pd_lim = [r for r in lim.runs if r.p(LAW) == "pd" and r.ok]
        if pd_lim:
            conv = [r for r in pd_lim if r.m("converged") and r.m("held")]
            sec.lines += ["", "**Finding:** with its commands limited to "
                          + " and ".join(f"{r.p('follower.v_max'):g} m/s" for r in pd_lim)
                          + ", the PD law (69) " + (
                              "converges in none of these runs." if not conv else
                              "converges at " + ", ".join(f"{r.p('follower.v_max'):g} m/s"
                                                          for r in conv) + " only.")]
        sec.lines += [""]
    fig, ax = _fig(1, 2, 10, 3.2)
    for law, r in runs.items():
        _curve(ax[0, 0], r, "E", color=COLORS[law], lw=1.2, label=LAW_NAME[law])
        _curve(ax[0, 1], r, "speed", color=COLORS[law], lw=1.0, label=LAW_NAME[law])
    ax[0, 0].set_title("E(t), §4.4 (log)", fontsize=10)
    ax[0, 1].set_title("largest follower |v| per 0.1 s [m/s] (log)", fontsize=10)
    for a in ax[0]:
        a.set_xlabel("t [s]")
        a.grid(True, alpha=0.3)
        _legend(a, fontsize=8)
    sec.lines += [_img(_save(fig, out, "baseline.png"), "E(t) and follower speed per law"),
                  "", "Paper figures 22–24 (E(t) of refs. [13], [18] and the proposed method) "
                  "are not in the text we have; only their captions and the claims quoted below.",
                  ""]
    vs: list[Verdict] = []
    lead = pd.m("rmse_position.R0") if pd else None
    ok0 = None if lead is None else abs(lead - paper["R0"]) <= PAPER_TOL * paper["R0"]
    vs.append(verdict("M0", ok0, f"leader RMSE {fmt(lead, '.4f')} m (paper 1.6572; "
                      f"{fmt(None if lead is None else 100 * (lead / paper['R0'] - 1), '+.0f')} %)",
                      "The leader law does not depend on the follower law; the leader starts "
                      "5.8 m from the reference and the RMSE counts that approach.",
                      ka_text="same leader", la_text="same leader"))

    def m1(law: str) -> tuple[bool | None, str]:
        r = runs[law]
        if r is None or not r.ok:
            return None, "run failed"
        vals = {f: r.m(f"rmse_position.{f}") for f in ("R1", "R2", "R3")}
        ok = all(abs(v - paper[f]) <= PAPER_TOL * paper[f] for f, v in vals.items())
        mean = sum(vals.values()) / 3
        return ok, (", ".join(f"{f} {v:.3g} ({100 * (v / paper[f] - 1):+.0f} %)"
                              for f, v in vals.items())
                    + f", mean {mean:.3g} (paper {sum(paper[f] for f in vals) / 3:.3g})")

    btxt = ", ".join(f"{f} {fmt(bound.get(f), '.3g')}" for f in ("R1", "R2", "R3"))
    vs.append(judged("M1", m1,
                     "The PD law's full-run RMSE is dominated by its start-up transient (the 1/Ω "
                     "guard acts while Ω crosses zero; follower speeds reach "
                     f"{fmt(peaks['pd'], '.3g')} m/s); after it the error is centimetres "
                     "(settled column). The duration of the paper's runs is not printed. Speed "
                     f"bound: a robot never faster than 10 m/s cannot go below {btxt} m over "
                     f"these {dur} s even knowing its slot exactly, so the paper's R1 = 2.6425 "
                     "implies speeds above 10 m/s or a longer run (README, the 70 s table)."))
    vs.append(verdict("E1", None, "stand-in only: largest follower speed in the first 5 s, "
                      + ", ".join(f"{LAW_SHORT[k]} {fmt(v, '.3g')} m/s" for k, v in peaks.items()),
                      "Ref. [13]'s backstepping controller is not implemented. Kanayama (1990) is "
                      "a Lyapunov-based kinematic tracking law of the same family, used here as "
                      "a non-singular stand-in, not as ref. [13]: against it our PD law has the "
                      "larger velocity peaks, not the smaller.", ka_text="n/a"))
    vs.append(verdict("E2", None, "stand-in only: largest E before T/3, "
                      + ", ".join(f"{LAW_SHORT[k]} {fmt(v)}" for k, v in trans.items())
                      + " (all on the distributed estimator)",
                      "Ref. [18]'s distributed-observer controller is not implemented; our "
                      "centralized and consensus baselines (§4.6 below) are not it either.",
                      ka_text="n/a"))
    sec.lines += _verdict_lines(vs)
    return sec, vs


# ----------------------------------------------------------------------------------------------
# 4.2.1 trajectories


SHAPES = ("line", "circle", "sinusoid")


def section_trajectories(er: ExperimentResults, results: Results, out: Path
                         ) -> tuple[Section, list[Verdict]]:
    sec = Section("§4.2.1 — leader trajectories: line, circle, sinusoid")
    sec.lines += _commands(er, results)
    rows = []
    for shape in SHAPES:
        cr = er.case(shape)
        for law in LAWS:
            for kind in ("distributed", "consensus"):
                r = cr.one({LAW: law, KIND: kind}) if cr else None
                if r is None:
                    continue
                rows.append([shape, LAW_NAME[law], KIND_NAME[kind],
                             fmt(r.m("rmse_followers_mean")),
                             fmt(r.m("rmse_settled_followers_mean")),
                             fmt(r.m("leader_late_max")), fmt(r.m("E_late_max")),
                             fmt(r.m("shape_late_max")),
                             fmt(r.m("convergence_time_s"), ".2f"), fmt(r.m("held"))])
    sec.lines += table(["shape", "law", "estimate", "RMSE followers (full)", "settled",
                        "leader err late max", "E late max", "shape err late max",
                        "E converged at [s]", "held"], rows, "lllrrrrrrl")
    fig, ax = _fig(2, 3, 12, 6.4)
    for n, shape in enumerate(SHAPES):
        cr = er.case(shape)
        if cr is None:
            continue
        r = cr.one({LAW: "pd", KIND: "distributed"})
        a = ax[0, n]
        if r is not None and r.ok and r.curves:
            rx, ry = (_arr(v) for v in r.curves["ref"])
            a.plot(rx, ry, "k--", lw=1.0, label="reference")
            for rid, (x, y) in r.curves["xy"].items():
                a.plot(_arr(x), _arr(y), lw=0.9, label=rid)
            pad = 12.0  # the PD start-up excursions reach far beyond: clip to the path
            a.set_xlim(np.nanmin(rx) - pad, np.nanmax(rx) + pad)
            a.set_ylim(np.nanmin(ry) - pad, np.nanmax(ry) + pad)
            _legend(a, fontsize=6)
        a.set_title(f"{shape}: paths (PD, proposed; reference ± 12 m)", fontsize=10)
        b = ax[1, n]
        for law in LAWS:
            for kind, ls in (("distributed", "-"), ("consensus", ":")):
                rr = cr.one({LAW: law, KIND: kind})
                _curve(b, rr, "E", color=COLORS[law], ls=ls, lw=1.1,
                       label=f"{law}, {kind}")
        b.set_title(f"{shape}: E(t) (log)", fontsize=10)
        b.set_xlabel("t [s]")
        _legend(b, fontsize=7)
        for a2 in (a, b):
            a2.grid(True, alpha=0.3)
    sec.lines += ["", _img(_save(fig, out, "trajectories.png"), "paths and E(t) per shape"),
                  "", "Paper Figure 18 (leader and follower trajectories) is not in our text. "
                  "Our reading of the three shapes: the line and the circle (radius 10 m) at "
                  "3 m/s; the \"aggressive sinusoid with varying frequency\" is ω_r = "
                  "cos(0.5 t + 0.02 t²) at 3 m/s (turn-rate amplitude 1 rad/s, frequency rising "
                  "from 0.5 to 2.9 rad/s over 60 s).", ""]

    def run(shape: str, law: str, kind: str = "distributed") -> RunResult | None:
        cr = er.case(shape)
        return cr.one({LAW: law, KIND: kind}) if cr else None

    def t1(law: str) -> tuple[bool | None, str]:
        parts, oks = [], []
        for shape in SHAPES:
            r = run(shape, law)
            if r is None or not r.ok:
                oks.append(None)
                continue
            margin = r.m("shape_margin")
            worst = max(r.m(f"rmse_settled.{rid}") or math.inf
                        for rid in ("R0", *_follower_ids(r)))
            ok = bool(r.m("held")) and worst < margin
            oks.append(ok)
            parts.append(f"{shape}: shape err {fmt(r.m('shape_late_max'))} m, worst settled "
                         f"RMSE {fmt(worst)} m ({'ok' if ok else 'fails'})")
        return _all(oks), "; ".join(parts) or "no runs"

    def t2(law: str) -> tuple[bool | None, str]:
        s, c = run("sinusoid", law), run("circle", law)
        a = s.m("rmse_settled_followers_mean") if s else None
        b = c.m("rmse_settled_followers_mean") if c else None
        if a is None or b is None:
            return None, "run failed"
        ok = a > (1 + CHANGE) * b and a < (s.m("shape_margin") or math.inf)
        return ok, f"settled RMSE sinusoid {a:.3g} m vs circle {b:.3g} m"

    def t3(law: str) -> tuple[bool | None, str]:
        rs = [run(s, law) for s in SHAPES]
        if any(r is None or not r.ok for r in rs):
            return None, "run failed"
        parts = []
        for shape, r in zip(SHAPES, rs, strict=True):
            if r.m("converged"):
                parts.append(f"{shape}: E converged at {r.m('convergence_time_s'):.1f} s")
            else:
                parts.append(f"{shape}: never (E late max {fmt(r.m('E_late_max'))})")
        return all(r.m("converged") and not r.m("diverged") for r in rs), ", ".join(parts)

    vs = []
    line_pd, line_ka = run("line", "pd"), run("line", "kanayama")
    line_note = ("On the line ω_r = 0, so sgn(ω_r) = 0 in the sliding surface (33): the leader's "
                 "lateral error is not driven to zero (DIGEST §3, the known weak case) and the "
                 f"leader stays {fmt(line_pd.m('leader_late_max') if line_pd else None)} m off "
                 "its reference; with Ω ≈ 0 the PD law runs on its guard all the time"
                 + (f" (Kanayama shape error {fmt(line_ka.m('shape_late_max'))} m: the followers "
                    "keep the pattern around the offset leader)." if line_ka else "."))
    for cid, fn, reason in (("T1", t1, line_note), ("T2", t2, "The circle is the smooth "
                            "reference shape of comparison (the line fails for the reason of T1)."),
                            ("T3", t3, line_note)):
        vs.append(judged(cid, fn, reason))
    sec.lines += _verdict_lines(vs)
    return sec, vs


# ----------------------------------------------------------------------------------------------
# 4.2.2 delay, and the delay at which the formation is lost


PAPER_DELAYS = (0, 50, 100, 200)


def _delay_runs(cr: CaseResults | None, law: str) -> list[tuple[float, RunResult]]:
    if cr is None:
        return []
    out = [(float(r.p("ms")), r) for r in cr.find({LAW: law}) if r.p("ms") is not None]
    return sorted(out, key=lambda x: x[0])


def _criteria() -> dict[str, tuple[str, Callable[[RunResult], bool | None]]]:
    return {
        "converged": ("E(t) no longer settles below the convergence threshold",
                      lambda r: None if not r.ok else not r.m("converged")),
        "held": ("formation lost: shape error over the late window ≥ the shape margin",
                 lambda r: None if not r.ok else not r.m("held")),
        "diverged": ("divergence: non-finite, or a robot > 10 m off over the late window and "
                     "still growing", lambda r: None if not r.ok else bool(r.m("diverged"))),
    }


def boundary(pairs: Sequence[tuple[float, RunResult]], failing: Callable[[RunResult], bool | None]
             ) -> tuple[float | None, float | None, bool]:
    """(last delay before the first failing one, first failing delay, monotone: every larger
    delay fails too). (largest, None, True) when none fails."""
    prev = None
    for n, (d, r) in enumerate(pairs):
        f = failing(r)
        if f:
            mono = all(failing(rr) for _, rr in pairs[n:])
            return prev, d, mono
        prev = d
    return prev, None, True


def refine_delay(results: Results) -> list[tuple[str, str, dict[str, Any]]]:
    er = results.get("delay")
    cr = er.case("chain") if er else None
    if cr is None:
        return []
    from swarmrt.topology import load_topology

    tick_ms = 1000.0 * load_topology(cr.definition.topology, list(cr.definition.sets)).sim.dt
    asks: list[tuple[str, str, dict[str, Any]]] = []
    for law in LAWS:
        pairs = _delay_runs(cr, law)
        if not pairs:
            continue
        have = {d for d, _ in pairs}
        for _, fn in _criteria().values():
            lo, hi, _ = boundary(pairs, fn)
            if lo is None or hi is None or hi - lo <= tick_ms + 1e-9:
                continue
            mid = tick_ms * round((lo + hi) / 2.0 / tick_ms)
            if mid in have or mid <= lo or mid >= hi:
                continue
            have.add(mid)
            asks.append(("delay", "chain", {"ms": int(mid), LAW: law}))
    return asks


def section_delay(er: ExperimentResults, results: Results, out: Path
                  ) -> tuple[Section, list[Verdict], list[str]]:
    from swarmrt.topology import load_topology

    sec = Section("§4.2.2 — communication delay, and the delay at which the formation is lost")
    sec.lines += _commands(er, results)
    chain = er.case("chain")
    cyc = er.case("cyclic")
    rows = []
    for law in LAWS:
        for d, r in _delay_runs(chain, law):
            if d not in PAPER_DELAYS and d != 150:
                continue
            rows.append([f"{d:g}", LAW_NAME[law], fmt(r.m("faults.latency_mean_s"), ".3f"),
                         fmt(r.m("rmse_followers_mean")),
                         fmt(r.m("rmse_settled_followers_mean")), fmt(r.m("E_transient_max")),
                         fmt(r.m("E_late_max")), fmt(r.m("shape_late_max")),
                         fmt(r.m("convergence_time_s"), ".2f"), fmt(r.m("held")),
                         fmt(r.m("diverged"))])
    sec.lines += ["The delay is on every estimate link (the leader's included), in simulation "
                  "time; a message published at tick k is usable at k + 1 + ceil(delay/dt), so "
                  "the measured mean latency is the delay + one tick.", ""]
    sec.lines += table(["delay [ms]", "law", "latency [s]", "RMSE followers (full)", "settled",
                        "E max t<T/3", "E late max", "shape err late max", "E converged at",
                        "held", "diverged"], rows, "llrrrrrrrll")

    def at(law: str, d: float) -> RunResult | None:
        return next((r for dd, r in _delay_runs(chain, law) if abs(dd - d) < 1e-9), None)

    vs: list[Verdict] = []

    def d1(law: str) -> tuple[bool | None, str]:
        rs = [at(law, d) for d in (0, 50, 100)]
        if any(r is None or not r.ok for r in rs):
            return None, "run missing"
        return (not any(r.m("diverged") for r in rs),
                "no divergence at 0/50/100 ms" if not any(r.m("diverged") for r in rs)
                else "diverges")

    def d2(law: str) -> tuple[bool | None, str]:
        r0, r50, r100 = at(law, 0), at(law, 50), at(law, 100)
        full = [r.m("rmse_followers_mean") if r else None for r in (r0, r50, r100)]
        if any(v is None for v in full):
            return None, "run missing"
        ok = all(v <= (1 + REL) * full[0] for v in full[1:])
        conv = [fmt(r.m("follower_convergence_s"), ".1f", " s")
                if r.m("follower_convergence_s") is not None else "never"
                for r in (r0, r50, r100)]
        settled = [r.m("rmse_settled_followers_mean") for r in (r0, r50, r100)]
        return ok, (f"full-run RMSE {full[0]:.3g} / {full[1]:.3g} / {full[2]:.3g} m at 0/50/100 "
                    f"ms ({100 * (full[2] / full[0] - 1):+.0f} % at 100 ms); settled "
                    f"{fmt(settled[0])} / {fmt(settled[1])} / {fmt(settled[2])} m; followers "
                    f"converge at {' / '.join(conv)}")

    def d3(law: str) -> tuple[bool | None, str]:
        r0, r200 = at(law, 0), at(law, 200)
        a = r0.m("E_transient_max") if r0 else None
        b = r200.m("E_transient_max") if r200 else None
        if a is None or b is None:
            return None, "run missing"
        return abs(b - a) <= REL * a, (f"transient max E {a:.3g} (0 ms) vs {b:.3g} (200 ms), "
                                       f"{100 * (b / a - 1):+.0f} %")

    def d4(law: str) -> tuple[bool | None, str]:
        r = at(law, 200)
        if r is None or not r.ok:
            return None, "run missing"
        return bool(r.m("converged") and r.m("held")), (
            f"at 200 ms E late max {fmt(r.m('E_late_max'))}, shape err {fmt(r.m('shape_late_max'))}"
            f" m (margin {fmt(r.m('shape_margin'))} m), converged {fmt(r.m('converged'))}")

    lag_note = ("Why: each follower's estimate lags what it hears by the link delay, and what "
                "it hears is its neighbour's (already lagging) estimate, so the follower h hops "
                "from the leader trails its slot by about h·v·τ along the path (v ≈ 3 m/s); the "
                "estimator has no prediction for the delay.")
    for cid, fn, reason in (("D1", d1, "Bounded at every delay we ran (see the search below)."),
                            ("D2", d2, lag_note), ("D3", d3, "The transient is the start-up "
                             "(robots start 10–40 m from their slots); a delay changes it "
                             "little."), ("D4", d4, lag_note)):
        vs.append(judged(cid, fn, reason))

    # --- the search ------------------------------------------------------------------------------
    ext: list[str] = []
    crit = _criteria()
    brow = []
    first_div: dict[str, float | None] = {}
    for law in LAWS:
        pairs = _delay_runs(chain, law)
        if not pairs:
            continue
        for name, (label, fn) in crit.items():
            lo, hi, mono = boundary(pairs, fn)
            if name == "diverged":
                first_div[law] = hi
            brow.append([LAW_NAME[law], label,
                         "not reached" if hi is None else f"{fmt(lo, 'g')} → {fmt(hi, 'g')} ms",
                         "yes" if mono else "no (a larger delay passes again)"])
    grid = sorted({d for law in LAWS for d, _ in _delay_runs(chain, law)})
    ext += [f"Searched on every link at {', '.join(f'{d:g}' for d in grid)} ms (a grid, then "
            "bisection to one tick, 10 ms, where a criterion changes between two grid points). "
            "Boundaries (last delay that passes → first that fails):", ""]
    ext += table(["law", "criterion", "boundary", "monotone"], brow, "llll")
    # the lag model and γτ = π/2
    pd0 = at("pd", 0)
    pred = ""
    if pd0 is not None and chain is not None:
        topo = load_topology(chain.definition.topology, list(pd0.overrides))
        v_mean = _mean_reference_speed(topo)
        hops = _hops(topo)
        dh = max(hops.values()) - min(hops.values())
        margin = pd0.m("shape_margin") or math.nan
        tau_lost = margin / (dh * v_mean) if dh else math.inf
        gamma = topo.estimator.gamma
        pred = (f"Lag model: the followers are {', '.join(f'{k} {v}' for k, v in hops.items())} "
                f"hops from the leader, so the pattern stretches by ≈ {dh}·v·τ (v = mean reference "
                f"speed {v_mean:.2f} m/s); it reaches the shape margin {margin:.3g} m at "
                f"τ ≈ {1000 * tau_lost:.0f} ms. The consensus estimate γτ = π/2 gives "
                f"{1000 * math.pi / 2 / gamma:.0f} ms for γ = {gamma:g}.")
    ext += ["", pred, ""]
    if cyc is not None and cyc.runs:
        crow = [[fmt(r.p("ms"), "g"), fmt(r.m("E_late_max")), fmt(r.m("shape_late_max")),
                 fmt(r.m("diverged"))] for r in sorted(cyc.runs, key=lambda r: r.p("ms"))]
        ext += ["A graph with cycles (followers also listen back: "
                f"`{_graph_of(cyc)}`, Kanayama), same delays:", ""]
        ext += table(["delay [ms]", "E late max", "shape err late max", "diverged"], crow)
        ext += [""]
    fig, ax = _fig(1, len(LAWS) + 1, 18, 3.6)
    for n, law in enumerate(LAWS):
        for d, shade in zip(PAPER_DELAYS, ("#08306b", "#2171b5", "#6baed6", "#c6dbef"),
                            strict=True):
            _curve(ax[0, n], at(law, d), "E", color=shade, lw=1.1, label=f"{d} ms")
        ax[0, n].set_title(f"E(t), {LAW_NAME[law]} (log)", fontsize=10)
        ax[0, n].set_xlabel("t [s]")
        ax[0, n].set_ylabel("E(t) [m, rad mixed]")
        if not ax[0, n].get_lines():  # say why a panel is empty rather than leave it blank
            ax[0, n].text(0.5, 0.5, f"no {LAW_NAME[law]} run at "
                          f"{', '.join(map(str, PAPER_DELAYS))} ms\nin this report",
                          transform=ax[0, n].transAxes, ha="center", va="center", fontsize=9,
                          color="0.4")
        _legend(ax[0, n], fontsize=8)
    c = ax[0, len(LAWS)]
    for law in LAWS:
        pairs = [(d, r) for d, r in _delay_runs(chain, law) if r.ok and d <= 400]
        c.plot([d for d, _ in pairs], [r.m("shape_late_max") for _, r in pairs], "o-", ms=3,
               color=COLORS[law], label=f"shape err, {law}")
        c.plot([d for d, _ in pairs], [r.m("E_late_max") for _, r in pairs], "s--", ms=3,
               color=COLORS[law], alpha=0.6, label=f"E late max, {law}")
    if cyc is not None:
        pairs = sorted(((float(r.p("ms")), r) for r in cyc.runs if r.ok and r.p("ms") <= 400),
                       key=lambda x: x[0])
        c.plot([d for d, _ in pairs], [r.m("shape_late_max") for _, r in pairs], "^:",
               color="0.3", label="shape err, cyclic graph")
    if pd0 is not None:
        c.axhline(pd0.m("shape_margin"), color="k", lw=0.8, ls="-.", label="shape margin")
        c.axhline(pd0.m("convergence_threshold"), color="0.5", lw=0.8, ls="-.",
                  label="E threshold")
        c.axvline(1000 * math.pi / 2 / 10.0, color="#7f0000", lw=0.8, ls=":", label="γτ = π/2")
    c.set_xlabel("delay [ms]")
    c.set_ylabel("max over the late window [m]")
    c.set_title("late window (t ≥ 2T/3) vs delay", fontsize=10)
    _legend(c, fontsize=7)
    for a in ax[0]:
        a.grid(True, alpha=0.3)
    sec.lines += ["", _img(_save(fig, out, "delay.png"), "E(t) under delay, and the search"), "",
                  "Paper Figure 19 (tracking error vs. time for communication delays) is not in "
                  "our text.", ""]
    d5_ok = {law: (None if law not in first_div else
                   (first_div[law] is not None and 100 < first_div[law] <= 200)) for law in LAWS}
    top = fmt(grid[-1] if grid else None, "g")
    div_txt = ", ".join(f"{law}: none up to {top} ms" if first_div.get(law) is None
                        else f"{law}: {first_div[law]:g} ms" for law in LAWS)
    vs.append(verdict("D5", d5_ok["pd"], "first diverging delay — " + div_txt,
                      "Our estimator uses its own state undelayed and only its neighbours' "
                      "messages late (ξ_i = ẑ_i(t) − ẑ_j(t − τ)); consensus with delays on the "
                      "neighbours' messages only, and each robot's own weight at least the sum "
                      "of its neighbours' (the pinned Laplacian H is diagonally dominant), is "
                      "known to stay stable for any constant delay — the γτ < π/2 bound is for "
                      "a robot's own state delayed too. Our runs agree: bounded up to 1 s, in "
                      "the chain and with cycles (the error is large but no longer grows). What "
                      "delay costs here is accuracy. " + pred, d5_ok["kanayama"],
                      la=d5_ok["lookahead"]))
    sec.lines += _verdict_lines(vs[:4])
    return sec, vs, ext + _verdict_lines(vs[4:])


def _mean_reference_speed(topo: Any) -> float:
    from swarmrt.reference import rates_from_spec

    rates = rates_from_spec(topo.reference.model_dump())
    ts = np.arange(0.0, topo.sim.duration, 0.1)
    return float(np.mean([abs(rates.v(t)) for t in ts]))


def _hops(topo: Any) -> dict[str, int]:
    edges = topo.effective_edges()
    dist = {topo.leader_id: 0}
    frontier = [topo.leader_id]
    while frontier:
        nxt = []
        for u in frontier:
            for a, b in edges:
                if a == u and b not in dist:
                    dist[b] = dist[u] + 1
                    nxt.append(b)
        frontier = nxt
    return {f: dist.get(f, -1) for f in topo.follower_ids}


def _graph_of(cr: CaseResults) -> str:
    for s in cr.definition.sets:
        if s.startswith("graph.edges="):
            return s.partition("=")[2]
    return "as the file"


# ----------------------------------------------------------------------------------------------
# 4.2.3 gains


def section_gains(er: ExperimentResults, results: Results, out: Path
                  ) -> tuple[Section, list[Verdict]]:
    sec = Section("§4.2.3 — gain perturbations K1 (K_p), K2 (K_d) ±20 %, ±40 %")
    sec.lines += _commands(er, results)
    cr = er.case("pd")
    runs = cr.runs if cr else []
    k1s = sorted({r.p("follower.k1") for r in runs})
    k2s = sorted({r.p("follower.k2") for r in runs})
    grid = {(r.p("follower.k1"), r.p("follower.k2")): r for r in runs}
    nominal = grid.get((5.0, 2.0)) or grid.get((5, 2))
    for key, title, spec in (("rmse_settled_followers_mean", "settled RMSE, followers' mean [m]",
                              ".3g"),
                             ("rmse_followers_mean", "full-run RMSE, followers' mean [m]", ".3g"),
                             ("convergence_time_s", "E converged at [s]", ".2f")):
        sec.lines += [f"PD law, {title} (rows K1, columns K2; nominal K1 = 5, K2 = 2):", ""]
        sec.lines += table(["K1 \\ K2", *[f"{k:g}" for k in k2s]],
                           [[f"{a:g}", *[fmt(grid[(a, b)].m(key), spec) if (a, b) in grid else "—"
                                         for b in k2s]] for a in k1s])
        sec.lines += [""]
    scaled: dict[str, list[tuple[float, RunResult | None]]] = {}
    for c in er.cases.values():  # kanayama-60 … lookahead-140: that law's gains × 0.6 … 1.4
        law, _, pct = c.name.rpartition("-")
        if law in ("kanayama", "lookahead") and pct.isdigit():
            scaled.setdefault(law, []).append((int(pct) / 100.0, c.runs[0] if c.runs else None))
    for law, what in (("kanayama", "its gains Kx, Ky, Kθ scaled together"),
                      ("lookahead", "its gain kp scaled (d = 0.5 m, limits 10 m/s, 10 rad/s)")):
        pts = sorted(scaled.get(law, []), key=lambda x: x[0])
        scaled[law] = pts
        rows_l = [[f"×{f:g}", fmt(r.m("rmse_settled_followers_mean") if r else None),
                   fmt(r.m("rmse_followers_mean") if r else None),
                   fmt(r.m("convergence_time_s") if r else None, ".2f"),
                   fmt(r.m("held") if r else None)] for f, r in pts]
        if rows_l:
            sec.lines += [f"{LAW_SHORT[law]} law (has no K1, K2): {what}:", ""]
            sec.lines += table(["gains", "settled RMSE", "full-run RMSE", "E converged at",
                                "held"], rows_l, "lrrrl")
            sec.lines += [""]

    fig, ax = _fig(1, 3, 13, 3.6)
    for n, (key, title) in enumerate((("rmse_settled_followers_mean", "settled RMSE [m]"),
                                      ("convergence_time_s", "E converged at [s]"))):
        a = ax[0, n]
        z = np.array([[grid[(k1, k2)].m(key) if (k1, k2) in grid and grid[(k1, k2)].m(key)
                       is not None else np.nan for k2 in k2s] for k1 in k1s], dtype=float)
        if z.size:
            im = a.imshow(z, origin="lower", cmap="viridis", aspect="auto")
            a.set_xticks(range(len(k2s)), [f"{k:g}" for k in k2s])
            a.set_yticks(range(len(k1s)), [f"{k:g}" for k in k1s])
            for i in range(len(k1s)):
                for j in range(len(k2s)):
                    if np.isfinite(z[i, j]):
                        a.text(j, i, f"{z[i, j]:.3g}", ha="center", va="center", fontsize=7,
                               color="w")
            fig.colorbar(im, ax=a)
        a.set_xlabel("K2 (K_d)")
        a.set_ylabel("K1 (K_p)")
        a.set_title(f"PD: {title}", fontsize=10)
    b = ax[0, 2]
    diag = [(k1 / 5.0, grid.get((k1, round(k1 * 0.4, 6)))) for k1 in k1s]
    diag = [(f, r) for f, r in diag if r is not None and r.ok]
    b.plot([f for f, _ in diag], [r.m("rmse_settled_followers_mean") for _, r in diag], "o-",
           color=COLORS["pd"], label="PD, K1 and K2 × f")
    for law, lab in (("kanayama", "Kanayama, all gains × f"), ("lookahead", "lookahead, kp × f")):
        pts = scaled[law]
        b.plot([f for f, r in pts if r and r.ok], [r.m("rmse_settled_followers_mean")
                                                   for f, r in pts if r and r.ok], "s-",
               color=COLORS[law], label=lab)
    b.set_xlabel("gain factor f")
    b.set_title("settled RMSE vs factor [m]", fontsize=10)
    b.grid(True, alpha=0.3)
    _legend(b, fontsize=8)
    sec.lines += ["", _img(_save(fig, out, "gains.png"), "gain grid"), "",
                  "Paper Figure 20 (RMSE vs. control gain variations) is not in our text.", ""]

    def g1(rs: Mapping[Any, RunResult], nom: RunResult | None) -> tuple[bool | None, str]:
        base = nom.m("rmse_settled_followers_mean") if nom else None
        vals = [r.m("rmse_settled_followers_mean") for r in rs.values()]
        if base is None or any(v is None for v in vals) or not vals:
            return None, "run missing"
        worst = max(vals)
        return worst <= (1 + REL) * base, (f"settled RMSE nominal {base:.3g} m, worst "
                                           f"{worst:.3g} m (×{worst / base:.2f}), best "
                                           f"{min(vals):.3g} m")

    def diag_runs(lower: bool) -> list[RunResult | None]:
        fs = (0.6, 0.8) if lower else (1.2, 1.4)
        return [grid.get((round(5.0 * f, 6), round(2.0 * f, 6))) for f in fs]

    def g2(rs: list[RunResult | None], nom: RunResult | None) -> tuple[bool | None, str]:
        if nom is None or any(r is None or not r.ok for r in rs):
            return None, "run missing"
        f0, e0 = nom.m("rmse_followers_mean"), nom.m("rmse_settled_followers_mean")
        slower = all(r.m("rmse_followers_mean") > (1 + CHANGE) * f0 for r in rs)
        higher = all(r.m("rmse_settled_followers_mean") > (1 + CHANGE) * e0 for r in rs)
        return slower and higher, (
            f"full-run / settled RMSE / E converged at: nominal {f0:.3g} / {e0:.3g} m / "
            f"{_conv(nom):.2f} s; ×0.6, ×0.8: " + ", ".join(
                f"{r.m('rmse_followers_mean'):.3g} / {r.m('rmse_settled_followers_mean'):.3g} m"
                f" / {_conv(r):.2f} s" for r in rs)
            + f" (slower response {'yes' if slower else 'no'}, higher steady-state error "
            f"{'yes' if higher else 'no'})")

    def g3(rs: list[RunResult | None], nom: RunResult | None) -> tuple[bool | None, str]:
        if nom is None or any(r is None or not r.ok for r in rs):
            return None, "run missing"
        f0 = nom.m("rmse_followers_mean")
        ok = all(r.m("rmse_followers_mean") < (1 - CHANGE) * f0 for r in rs)
        return ok, (f"full-run RMSE / E converged at: nominal {f0:.3g} m / {_conv(nom):.2f} s; "
                    "×1.2, ×1.4: " + ", ".join(f"{r.m('rmse_followers_mean'):.3g} m / "
                                               f"{_conv(r):.2f} s" for r in rs))

    def g4(rs: Iterable[RunResult | None]) -> tuple[bool | None, str]:
        rs = list(rs)
        if not rs or any(r is None or not r.ok for r in rs):
            return None, "run missing"
        bad = [r for r in rs if not r.m("held") or r.m("diverged")]
        worst = max(r.m("shape_late_max") for r in rs)
        return not bad, f"{len(rs) - len(bad)}/{len(rs)} held, worst late shape error {worst:.3g} m"

    def per_law(law: str, part: str) -> tuple[bool | None, str]:
        if law == "pd":
            g, nom = grid, nominal
            lo, hi = diag_runs(True), diag_runs(False)
        else:
            g = {f: r for f, r in scaled[law] if r is not None}
            nom = g.get(1.0)
            lo, hi = [g.get(0.6), g.get(0.8)], [g.get(1.2), g.get(1.4)]
        if part == "G1":
            return g1(g, nom)
        if part == "G2":
            return g2(lo, nom)
        if part == "G3":
            return g3(hi, nom)
        return g4(g.values())

    vs = []
    for cid, reason in (
        ("G1", "The settled error is set by the estimator and the leader, not by K1, K2; the "
         "full-run RMSE (start-up transient) does depend on them, see the second grid."),
        ("G2", "Both parts must hold. E's convergence time is printed but is not the response "
         "measure: it is set by the leader and the estimator."),
        ("G3", "The PD law's start-up transient (guard spikes) shrinks as K1, K2 grow."),
        ("G4", ""),
    ):
        vs.append(judged(cid, lambda law, cid=cid: per_law(law, cid), reason))
    sec.lines += _verdict_lines(vs)
    return sec, vs


# ----------------------------------------------------------------------------------------------
# 4.3 ablation


VARIANTS = (("full", "distributed", None), ("no estimator: consensus", "consensus", None),
            ("no estimator: leader read directly", "centralized", None),
            ("no D term (P only)", "distributed", "p"))


def section_ablation(er: ExperimentResults, results: Results, out: Path
                     ) -> tuple[Section, list[Verdict]]:
    sec = Section("§4.3 — ablation: full method, without the estimator, without the D term")
    sec.lines += _commands(er, results)
    sec.lines += [
        "Our reading of \"removal of the distributed estimator, where followers rely only on "
        "delayed or partial leader information\": (a) consensus — a follower builds its goal "
        "from its neighbours' actual poses, so R2 and R3 see the leader only through the robots "
        "ahead of them; (b) centralized — every follower reads the leader's state directly, "
        "which in the degraded network (delay 100 ms and 30 % loss on every link) is delayed "
        "and partial. Without the D term: K2 = 0 (`follower.controller = \"p\"`), which "
        "applies to the PD law only.", ""]
    rows = []

    def get(cond: str, kind: str, law: str) -> RunResult | None:
        c = er.case(cond)
        return c.one({KIND: kind, LAW: law}) if c else None

    for cond in ("ideal", "degraded"):
        for law in LAWS:
            for name, kind, override in VARIANTS:
                lw = override or law
                if override and law != "pd":
                    continue
                r = get(cond, kind, lw)
                if r is None:
                    continue
                rows.append([cond, LAW_NAME[lw], name, fmt(r.m("rmse_followers_mean")),
                             fmt(r.m("rmse_settled_followers_mean")),
                             fmt(r.m("convergence_time_s"), ".2f"), fmt(r.m("E_late_max")),
                             fmt(r.m("held"))])
    sec.lines += table(["network", "law", "variant", "RMSE followers (full)", "settled",
                        "E converged at", "E late max", "held"], rows, "lllrrrrl")
    fig, ax = _fig(len(LAWS), 2, 11, 3.0 * len(LAWS))
    for i, law in enumerate(LAWS):
        for j, cond in enumerate(("ideal", "degraded")):
            a = ax[i, j]
            for (name, kind, override), col in zip(VARIANTS, ("#1f77b4", "#ff7f0e", "#2ca02c",
                                                              "#9467bd"), strict=True):
                if override and law != "pd":
                    continue
                _curve(a, get(cond, kind, override or law), "E", color=col, lw=1.0, label=name)
            a.set_title(f"E(t), {LAW_NAME[law]}, {cond} network (log)", fontsize=9)
            a.grid(True, alpha=0.3)
            _legend(a, fontsize=7)
    for a in ax[-1]:
        a.set_xlabel("t [s]")
    sec.lines += ["", _img(_save(fig, out, "ablation.png"), "ablation E(t)"), "",
                  "Paper Figure 21 (ablation tracking error) is not in our text.", ""]

    def a1(law: str) -> tuple[bool | None, str]:
        parts, oks = [], []
        for cond in ("ideal", "degraded"):
            full = get(cond, "distributed", law)
            others = [get(cond, "consensus", law)]
            if cond == "degraded":
                others.append(get(cond, "centralized", law))
            if law == "pd":
                others.append(get(cond, "distributed", "p"))
            if full is None or any(o is None for o in others):
                oks.append(None)
                continue
            e = full.m("rmse_settled_followers_mean") or math.inf
            ok = all(e < (o.m("rmse_settled_followers_mean") or math.inf) and
                     (_conv(full) <= _conv(o)) for o in others)
            oks.append(ok)
            parts.append(f"{cond}: full {e:.3g} m / {_conv(full):.1f} s vs "
                         + ", ".join(f"{o.m('rmse_settled_followers_mean') or math.inf:.3g} m / "
                                     f"{_conv(o):.1f} s" for o in others))
        return _all(oks), "; ".join(parts) or "no runs"

    def a2(law: str) -> tuple[bool | None, str]:
        pairs = [("ideal", "consensus"), ("degraded", "consensus"), ("degraded", "centralized")]
        parts, oks = [], []
        for cond, kind in pairs:
            full, o = get(cond, "distributed", law), get(cond, kind, law)
            if full is None or o is None or not full.ok or not o.ok:
                oks.append(None)
                continue
            ef = full.m("rmse_settled_followers_mean")
            eo = o.m("rmse_settled_followers_mean")
            higher = eo > (1 + CHANGE) * ef
            cf, co = _conv(full), _conv(o)
            slower = co > (1 + CHANGE) * cf if math.isfinite(cf) else None
            ok = higher and (slower if slower is not None else True)
            oks.append(ok)
            parts.append(f"{cond} {kind}: {eo:.3g} vs {ef:.3g} m, converged "
                         f"{co:.1f} vs {cf:.1f} s")
        return _all(oks), "; ".join(parts) or "no runs"

    def a3() -> tuple[bool | None, str]:
        parts, oks = [], []
        for cond in ("ideal", "degraded"):
            full, p, cons = (get(cond, "distributed", "pd"), get(cond, "distributed", "p"),
                             get(cond, "consensus", "pd"))
            if None in (full, p, cons) or not (full.ok and p.ok and cons.ok):
                oks.append(None)
                continue
            ef, ep, ec = (x.m("rmse_settled_followers_mean") for x in (full, p, cons))
            ok = bool(p.m("converged")) and ef < ep < ec and _conv(p) > _conv(full)
            oks.append(ok)
            parts.append(f"{cond}: P only settled {ep:.3g} m (full {ef:.3g}, consensus "
                         f"{ec:.3g}), E late max {fmt(p.m('E_late_max'))}, converged "
                         f"{fmt(p.m('converged'))}")
        return _all(oks), "; ".join(parts) or "no runs"

    vs = [judged("A1", a1, "inf s = E never settles below the threshold.",
                 prefix="settled RMSE / convergence, "),
          judged("A2", a2, "Where neither converges, only the error is compared.")]
    okp, tp = a3()
    vs.append(verdict("A3", okp, tp, "With K2 = 0 the imposed dynamics ÿ_e = −K1 y_e have no "
                      "damping: the lateral error oscillates instead of decaying (the "
                      "characteristic s² + K1 = 0 of eq. 69 has roots on the imaginary axis), "
                      "so \"P only\" cannot be \"moderate\" in this law.", ka_text="n/a",
                      la_text="n/a"))
    sec.lines += _verdict_lines(vs)
    return sec, vs


# ----------------------------------------------------------------------------------------------
# 4.5 disturbances


def section_disturbances(er: ExperimentResults, results: Results, out: Path
                         ) -> tuple[Section, list[Verdict]]:
    sec = Section("§4.5 — sudden disturbances: leader impulse, lateral pushes on followers")
    sec.lines += _commands(er, results)
    sec.lines += ["Magnitudes the paper does not print, our choice: the impulse moves the leader "
                  "by (1, 1) m and turns it by 0.3 rad; each lateral push moves every follower "
                  "sideways (normal to its heading) by a seeded random 0.5–1.0 m to a seeded "
                  "random side. Recovery = time until the error stays within its pre-event "
                  "level + max(50 %, 0.05) (pre-event level: its max over the 2 s before).", ""]
    rows = []

    def get(case: str, law: str, kind: str = "distributed") -> RunResult | None:
        c = er.case(case)
        return c.one({LAW: law, KIND: kind}) if c else None

    for case in ("impulse", "lateral", "both"):
        for law in LAWS:
            for kind in ("distributed", "centralized", "consensus"):
                r = get(case, law, kind)
                if r is None or not r.ok:
                    continue
                for ev in r.events:
                    rows.append([case, LAW_NAME[law], KIND_NAME[kind], f"{ev['kind']} "
                                 f"{ev['t']:g} s", fmt(ev["E"]["pre"]), fmt(ev["E"]["at"]),
                                 fmt(ev["E"]["peak"]), fmt(ev["E"]["recovery_s"], ".2f"),
                                 fmt(ev["leader"]["recovery_s"], ".2f"),
                                 fmt(ev["shape"]["peak"]), fmt(r.m("held"))])
    sec.lines += table(["case", "law", "estimate", "event", "E before", "E at", "E peak",
                        "E recovery [s]", "leader recovery [s]", "shape err peak",
                        "held (late)"], rows, "llllrrrrrrl")
    fig, ax = _fig(1, 3, 14, 3.6)
    for law in LAWS:
        r = get("both", law)
        _curve(ax[0, 0], r, "R0", color=COLORS[law], lw=1.0, label=law)
        _curve(ax[0, 1], r, "E", color=COLORS[law], lw=1.1, label=f"{law}, proposed")
        _curve(ax[0, 2], r, "shape", log=False, color=COLORS[law], lw=1.0, label=law)
    for kind in ("centralized", "consensus"):
        _curve(ax[0, 1], get("both", "pd", kind), "E", color=COLORS[kind], lw=0.8,
               alpha=0.8, label=f"pd, {kind}")
    r0 = get("both", "pd")
    for a, title in zip(ax[0], ("leader tracking error [m] (log)", "E(t) (log)",
                                "followers' shape error [m]"), strict=True):
        _events_axes(a, r0)
        a.set_title(title, fontsize=10)
        a.set_xlabel("t [s]")
        a.grid(True, alpha=0.3)
        _legend(a, fontsize=7)
    if r0 is not None and r0.ok:
        ax[0, 2].axhline(r0.m("shape_margin"), color="k", ls="-.", lw=0.8)
        t_ev = [e["t"] for e in r0.events]
        if t_ev:
            t0, t1 = max(0.0, min(t_ev) - 5.0), min(r0.m("duration_s"), max(t_ev) + 15.0)
            for a in ax[0]:
                a.set_xlim(t0, t1)
            shown = [get("both", law) for law in LAWS] + [get("both", "pd", k)
                                                         for k in ("centralized", "consensus")]
            _fit_y(ax[0, 0], shown, "R0", t0, t1)
            _fit_y(ax[0, 1], shown, "E", t0, t1)
        ax[0, 2].set_ylim(0, 2.0)
    sec.lines += ["", _img(_save(fig, out, "disturbances.png"), "disturbances"), "",
                  "Paper Figure 25 (responses to sudden disturbances) is not in our text.", ""]

    def s1(law: str) -> tuple[bool | None, str]:
        r = get("impulse", law)
        if r is None or not r.ok:
            return None, "run missing"
        ev = next((e for e in r.events if e["kind"] == "impulse"), None)
        if ev is None:
            return None, "no impulse"
        rec = ev["leader"]["recovery_s"]
        return (rec is not None and rec <= FEW_S), (
            f"leader error {fmt(ev['leader']['pre'])} → {fmt(ev['leader']['peak'])} m, back in "
            f"{fmt(rec, '.2f', ' s')}")

    def s2(law: str) -> tuple[bool | None, str]:
        r = get("impulse", law)
        if r is None or not r.ok:
            return None, "run missing"
        ev = next((e for e in r.events if e["kind"] == "impulse"), None)
        if ev is None:
            return None, "no impulse"
        pk = ev["shape"]["peak"]
        return (pk is not None and pk < r.m("shape_margin")), (
            f"shape error peak {fmt(pk)} m after the impulse (margin {fmt(r.m('shape_margin'))} m)")

    def s3(law: str) -> tuple[bool | None, str]:
        r = get("lateral", law)
        if r is None or not r.ok:
            return None, "run missing"
        evs = [e for e in r.events if e["kind"] == "lateral"]
        if not evs:
            return None, "no push"
        oks, parts = [], []
        for e in evs:
            rec, at, pk = e["E"]["recovery_s"], e["E"]["at"], e["E"]["peak"]
            ok = rec is not None and rec <= FEW_S and pk <= (1 + REL) * at
            oks.append(ok)
            parts.append(f"push at {e['t']:g} s: E {fmt(e['E']['pre'])} → {fmt(at)} (peak "
                         f"{fmt(pk)}), back in {fmt(rec, '.2f', ' s')}")
        return all(oks), "; ".join(parts)

    vs = []
    for cid, fn, reason in (("S1", s1, "The leader law is the same under both follower laws."),
                            ("S2", s2, "Shape error = the followers' pattern distortion, "
                             "wherever the pattern is."), ("S3", s3, "")):
        vs.append(judged(cid, fn, reason))
    sec.lines += _verdict_lines(vs)
    return sec, vs


# ----------------------------------------------------------------------------------------------
# 4.6 strategies


CONDITIONS = (("ideal", "ideal"), ("loss30", "loss 30 %"), ("delay100", "delay 100 ms"),
              ("delay200", "delay 200 ms"), ("delay100-loss30", "delay 100 ms + loss 30 %"))
KINDS = ("distributed", "centralized", "consensus")


def section_strategies(er: ExperimentResults, results: Results, out: Path,
                       traj: ExperimentResults | None, dist: ExperimentResults | None
                       ) -> tuple[Section, list[Verdict]]:
    sec = Section("§4.6 — centralized vs consensus vs proposed, under loss, delay, outages")
    sec.lines += _commands(er, results)
    sec.lines += ["Centralized: every follower reads the leader's state directly (the leader's "
                  "state as last received, no estimator); consensus: no estimator, goals from "
                  "the neighbours' actual poses; proposed: the distributed estimator (43). "
                  "Faults on every link of the strategy's own graph. Outage: the link into R2 "
                  "(R1→R2 in the chain, R0→R2 for centralized) is down for 5 s; switch: at the "
                  "same time the graph becomes R0→R2, R2→R1, R2→R3 (no such switch exists for "
                  "centralized).", ""]

    def get(case: str, kind: str, law: str) -> RunResult | None:
        c = er.case(case)
        return c.one({KIND: kind, LAW: law}) if c else None

    def get_any(case: str, kind: str, law: str) -> RunResult | None:
        if case == "outage":
            return get("outage-star" if kind == "centralized" else "outage-chain", kind, law)
        if case == "disturbances":
            c = dist.case("both") if dist else None
            return c.one({KIND: kind, LAW: law}) if c else None
        return get(case, kind, law)

    conds = [*CONDITIONS, ("outage", "link outage 5 s"), ("switch", "topology switch"),
             ("disturbances", "impulse + lateral pushes")]
    for law in LAWS:
        rows = []
        for case, label in conds:
            cells = []
            for kind in KINDS:
                r = get_any(case, kind, law)
                cells.append("—" if r is None else
                             f"{fmt(r.m('rmse_settled_followers_mean'))}"
                             f"{'' if r.m('held') else ' (lost)'}")
            rows.append([label, *cells])
        sec.lines += [f"Settled RMSE, followers' mean [m], {LAW_NAME[law]} (\"lost\": shape error "
                      "over the late window ≥ the shape margin):", ""]
        sec.lines += table(["condition", *[KIND_NAME[k] for k in KINDS]], rows)
        sec.lines += [""]
    fig, ax = _fig(1, len(LAWS), 19, 4.4, bottom_in=1.3)
    for n, law in enumerate(LAWS):
        a = ax[0, n]
        width = 0.27
        for j, kind in enumerate(KINDS):
            ys = []
            for case, _ in conds:
                r = get_any(case, kind, law)
                ys.append(r.m("rmse_settled_followers_mean") if r is not None and r.ok and
                          r.m("rmse_settled_followers_mean") is not None else np.nan)
            a.bar(np.arange(len(conds)) + (j - 1) * width, ys, width, color=COLORS[kind],
                  label=KIND_NAME[kind])
        a.set_yscale("log")
        a.set_xticks(range(len(conds)), [lab for _, lab in conds], rotation=30, ha="right",
                     fontsize=8)
        a.set_title(f"settled RMSE [m], {LAW_NAME[law]} (log)", fontsize=10)
        a.grid(True, axis="y", alpha=0.3)
        _legend(a, fontsize=7)
    sec.lines += [_img(_save(fig, out, "strategies.png"), "strategies"), "",
                  "Paper Figure 26 (tracking RMSE across control strategies) is not in our "
                  "text.", ""]

    vs = []

    def m2(law: str) -> tuple[bool | None, str]:
        p, c = get("ideal", "distributed", law), get("ideal", "centralized", law)
        a = p.m("rmse_followers_mean") if p else None
        b = c.m("rmse_followers_mean") if c else None
        if a is None or b is None:
            return None, "run missing"
        return a <= (1 + REL) * b, (f"full-run {a:.3g} vs centralized {b:.3g} m; settled "
                                    f"{fmt(p.m('rmse_settled_followers_mean'))} vs "
                                    f"{fmt(c.m('rmse_settled_followers_mean'))} m")

    def m3(law: str) -> tuple[bool | None, str]:
        oks, parts = [], []
        for case, label in CONDITIONS[1:]:
            p, c = get(case, "distributed", law), get(case, "centralized", law)
            a = p.m("rmse_settled_followers_mean") if p else None
            b = c.m("rmse_settled_followers_mean") if c else None
            if a is None or b is None:
                oks.append(None)
                continue
            oks.append(a <= (1 - REL) * b)
            parts.append(f"{label}: {a:.3g} vs {b:.3g} m")
        return _all(oks), "; ".join(parts) or "no runs"

    def fconv(r: RunResult) -> float:
        c = r.m("follower_convergence_s")
        return math.inf if c is None else float(c)

    def m4(law: str) -> tuple[bool | None, str]:
        p, c = get("ideal", "distributed", law), get("ideal", "consensus", law)
        if p is None or c is None or not p.ok or not c.ok:
            return None, "run missing"
        a, b = p.m("rmse_settled_followers_mean"), c.m("rmse_settled_followers_mean")
        ok = fconv(p) < (1 - CHANGE) * fconv(c) and a < (1 - CHANGE) * b
        extra = []
        for shape in SHAPES:
            cr = traj.case(shape) if traj else None
            if cr is None:
                continue
            rp, rc = cr.one({LAW: law, KIND: "distributed"}), cr.one({LAW: law, KIND: "consensus"})
            if rp and rc and rp.ok and rc.ok:
                extra.append(f"{shape} {fmt(rc.m('rmse_settled_followers_mean'))} vs "
                             f"{fmt(rp.m('rmse_settled_followers_mean'))} m")
        return ok, (f"followers converged at {fconv(p):.2f} vs consensus {fconv(c):.2f} s "
                    f"(E(t): {_conv(p):.2f} vs {_conv(c):.2f} s), settled "
                    f"{a:.3g} vs {b:.3g} m" + (f"; by shape (consensus vs proposed): "
                                               f"{', '.join(extra)}" if extra else ""))

    def m5(law: str) -> tuple[bool | None, str]:
        oks, parts = [], []
        for case, label in (("disturbances", "impulse + pushes"), ("outage", "outage"),
                            ("switch", "switch")):
            p = get_any(case, "distributed", law)
            if p is None or not p.ok:
                oks.append(None)
                continue
            a = p.m("rmse_settled_followers_mean")
            ok = bool(p.m("held"))
            txt = [f"proposed {a:.3g} m{'' if p.m('held') else ' (lost)'}"]
            for kind in ("centralized", "consensus"):
                o = get_any(case, kind, law)
                if o is None or not o.ok:
                    continue
                b = o.m("rmse_settled_followers_mean")
                ok = ok and (not o.m("held") or b >= (1 + REL) * a)
                txt.append(f"{kind} {b:.3g} m{'' if o.m('held') else ' (lost)'}")
            oks.append(ok)
            parts.append(f"{label}: " + ", ".join(txt))
        return _all(oks), "; ".join(parts) or "no runs"

    for cid, fn, reason in (
        ("M2", m2, "The centralized baseline's PD start-up transient is larger (its goal jumps "
         "with the leader's chattering state)."),
        ("M3", m3, "Under delay the centralized follower is one hop from the leader and the "
         "proposed R3 three: the lag adds up along the chain (see §4.2.2); under loss the "
         "estimator's own prediction between messages helps."),
        ("M4", m4, "Settled RMSE by trajectory shape shows where the estimator helps most."),
        ("M5", m5, "Settled window starts at T/3, before every event here."),
    ):
        vs.append(judged(cid, fn, reason))
    sec.lines += _verdict_lines(vs)
    return sec, vs


# ----------------------------------------------------------------------------------------------
# extension: RMSE against loss rate; the acceptance check at 30 %


def section_loss(er: ExperimentResults, results: Results, out: Path
                 ) -> tuple[Section, list[Check]]:
    sec = Section("Beyond the paper — RMSE against packet loss 0–50 % (and our 30 % check)")
    sec.lines += _commands(er, results)
    main, strat = er.case("main"), er.case("strategies")
    rates = sorted({r.p("rate") for r in (main.runs if main else [])})
    rows = []
    series: dict[str, list[tuple[float, list[RunResult]]]] = {}
    for law in LAWS:
        for rate in rates:
            rs = [r for r in main.find({LAW: law, "rate": rate}) if r.ok]
            series.setdefault(law, []).append((rate, rs))
            if not rs:
                continue
            rows.append([f"{rate:g}", LAW_NAME[law], f"{len(rs)}", _span(rs, "faults.drop_fraction",
                                                                         ".3f"),
                         _span(rs, "rmse_followers_mean"), _span(rs, "rmse_settled_followers_mean"),
                         _span(rs, "E_late_max"),
                         f"{sum(bool(r.m('converged')) for r in rs)}/{len(rs)}",
                         f"{sum(bool(r.m('held')) for r in rs)}/{len(rs)}"])
    sec.lines += ["Bernoulli loss on every link; each point is run with several seeds (the "
                  "columns give mean [min–max]).", ""]
    sec.lines += table(["loss rate", "law", "seeds", "measured drop fraction",
                        "RMSE followers (full)", "settled", "E late max", "converged", "held"],
                       rows, "llrrrrrll")
    if strat is not None:
        srows = []
        for kind in ("centralized", "consensus"):
            for rate in sorted({r.p("rate") for r in strat.runs}):
                rs = [r for r in strat.find({KIND: kind, "rate": rate}) if r.ok]
                series.setdefault(kind, []).append((rate, rs))
                if rs:
                    srows.append([f"{rate:g}", KIND_NAME[kind], f"{len(rs)}",
                                  _span(rs, "rmse_settled_followers_mean"),
                                  f"{sum(bool(r.m('held')) for r in rs)}/{len(rs)}"])
        sec.lines += ["", "The baselines under the same loss (Kanayama law):", ""]
        sec.lines += table(["loss rate", "strategy", "seeds", "settled RMSE", "held"], srows,
                           "llrrl")
    fig, ax = _fig(1, 2, 12, 3.6)
    for name, pts in series.items():
        pts = [(x, rs) for x, rs in pts if rs]
        if not pts:
            continue
        col = COLORS.get(name, "0.3")
        lab = LAW_NAME.get(name, KIND_NAME.get(name, name)) + (
            "" if name in LAWS else " (Kanayama)")
        for a, key in ((ax[0, 0], "rmse_settled_followers_mean"), (ax[0, 1],
                                                                     "rmse_followers_mean")):
            ys = [[r.m(key) for r in rs if r.m(key) is not None] for _, rs in pts]
            xs = [x for x, _ in pts]
            mean = [np.mean(y) if y else np.nan for y in ys]
            lo = [m - min(y) if y else 0 for m, y in zip(mean, ys, strict=True)]
            hi = [max(y) - m if y else 0 for m, y in zip(mean, ys, strict=True)]
            a.errorbar(xs, mean, yerr=[lo, hi], marker="o", ms=3, capsize=3, color=col,
                       label=lab, ls="-" if name in LAWS else "--")
    ax[0, 0].set_title("settled RMSE, followers' mean [m] (log)", fontsize=10)
    ax[0, 1].set_title("full-run RMSE, followers' mean [m] (log)", fontsize=10)
    for a in ax[0]:
        a.set_yscale("log")
        a.set_xlabel("loss rate")
        a.grid(True, alpha=0.3)
        _legend(a, fontsize=7)
    sec.lines += ["", _img(_save(fig, out, "loss.png"), "RMSE vs loss rate"), ""]
    # the acceptance check
    checks = []
    rs = [r for r in (main.find({"rate": 0.3}) if main else []) if r.ok]
    if rs:
        fr = [r.m("faults.drop_fraction") for r in rs]
        ok_frac = all(f is not None and abs(f - 0.3) <= 0.03 for f in fr)
        conv = [r for r in rs if r.m("converged")]
        detail = (f"{len(rs)} runs (laws × seeds): drop fraction {min(fr):.4f}–{max(fr):.4f}; "
                  f"E converges (< {fmt(rs[0].m('convergence_threshold'))}) in {len(conv)} of "
                  f"{len(rs)}: " + "; ".join(
                      f"{r.p(LAW)} seed {r.seed}: "
                      + (f"converges at {r.m('convergence_time_s'):.1f} s" if r.m("converged")
                         else f"does not converge (E late max {fmt(r.m('E_late_max'))}, "
                         f"formation {'held' if r.m('held') else 'lost'})") for r in rs))
        checks.append(Check("loss rate 0.3 on all links: drop fraction 0.3 ± 0.03; converges "
                            "or the report says it does not", ok_frac, detail))
        sec.lines += [f"**Our check — loss 30 % on every link:** {detail}. Drop fraction "
                      f"within 0.3 ± 0.03: {'yes' if ok_frac else 'NO'}.", ""]
    else:
        checks.append(Check("loss rate 0.3 on all links: drop fraction 0.3 ± 0.03; converges "
                            "or the report says it does not", None, "no run at rate 0.3"))
    return sec, checks


def _span(rs: Sequence[RunResult], key: str, spec: str = ".3g") -> str:
    v = [r.m(key) for r in rs if r.m(key) is not None]
    if not v:
        return "—"
    if len(v) == 1:
        return format(v[0], spec)
    return f"{format(float(np.mean(v)), spec)} [{format(min(v), spec)}–{format(max(v), spec)}]"


# ----------------------------------------------------------------------------------------------
# the process runtime against the simulator


def section_runtime(er: ExperimentResults, results: Results, out: Path
                    ) -> tuple[Section, list[Check]]:
    sec = Section("The process runtime (`swarmrt up`) against the simulator")
    sec.lines += _commands(er, results)
    sec.lines += ["In lockstep every robot, the plant and the supervisor are separate OS "
                  "processes over Zenoh, and the record must be the simulator's bit for bit "
                  "(same seed → same faults). Compared: SHA-256 of `timeseries.csv`, every "
                  "metric, the fault counters.", ""]
    checks: list[Check] = []
    rows = []
    for cond in ("delay", "loss"):
        u, s = er.case(f"{cond}-up"), er.case(f"{cond}-sim")
        ru = u.runs[0] if u and u.runs else None
        rs = s.runs[0] if s and s.runs else None
        if ru is None or rs is None:
            continue
        same_bytes = ru.ok and rs.ok and ru.sha256 == rs.sha256
        keys = [k for k in rs.metrics if k in ru.metrics]
        same_m = ru.ok and rs.ok and all(_eq(ru.metrics[k], rs.metrics[k]) for k in keys)
        same_f = ru.ok and rs.ok and ru.fault_summary.get("total") == rs.fault_summary.get("total")
        rows.append([cond, fmt(ru.ok), (ru.sha256 or "—")[:12], (rs.sha256 or "—")[:12],
                     fmt(same_bytes), fmt(same_m), fmt(same_f), fmt(ru.wall_s, ".0f"),
                     fmt(rs.wall_s, ".1f")])
        faults = " ".join(ru.faults)
        checks.append(Check(f"`up` = `sim` in lockstep with `{faults}`",
                            None if not (ru.ok and rs.ok) else bool(same_bytes and same_m
                                                                    and same_f),
                            f"timeseries identical {fmt(same_bytes)}, metrics identical "
                            f"{fmt(same_m)}, fault counters identical {fmt(same_f)} "
                            f"({ru.fault_summary.get('total')})"
                            + ("" if ru.ok else f"; up failed: {ru.error}")))
    if rows:
        sec.lines += table(["faults", "up ok", "sha256 up", "sha256 sim", "bytes identical",
                            "metrics identical", "fault counters identical", "up wall [s]",
                            "sim wall [s]"], rows, "llllllllr")
    c, n = er.case("crash-up"), er.case("nocrash-sim")
    rc = c.runs[0] if c and c.runs else None
    rn = n.runs[0] if n and n.runs else None
    if rc is not None:
        if not rc.ok:
            checks.append(Check("crash of a follower with restart = true", False,
                                f"the run failed: {rc.error}"))
        else:
            fs = rc.fault_summary
            crashes, restarts = fs.get("crashes") or [], fs.get("restarts") or []
            ev = next((e for e in rc.events if e["kind"] == "crash"), None)
            t_c = crashes[0]["t"] if crashes else None
            down = restarts[0].get("down_wall_s") if restarts else None
            pre = post = None
            identical_before = None
            if ev is not None:
                t = _arr(rc.curves["t"])
                e = _arr(rc.curves["E"])
                pre = float(np.nanmax(e[(t >= ev["t"] - 5.0) & (t < ev["t"])]))
                post = float(np.nanmax(e[t >= t[-1] - 5.0]))
                if rn is not None and rn.ok:
                    en = _arr(rn.curves["E"])
                    before = t < ev["t"] - CURVE_EPS
                    identical_before = bool(np.array_equal(e[before], en[before]))
            ok = (len(restarts) == 1 and down is not None and down < 1.0 and pre is not None
                  and post is not None and post < pre)
            detail = (f"crash at t = {fmt(t_c, '.2f')} s, {len(restarts)} restart(s), robot "
                      f"down {fmt(down, '.3f')} s of wall time; E max over the 5 s before the "
                      f"crash {fmt(pre)}, over the last 5 s {fmt(post)}"
                      + (f"; E(t) before the crash identical to the crash-free `sim` run: "
                         f"{fmt(identical_before)}" if identical_before is not None else ""))
            checks.append(Check("crash of follower R2 at t = 20 s with restart = true: restarted "
                                "within 1 s, one restart, formation error back below its "
                                "pre-crash level", ok, detail))
            sec.lines += ["", f"**Crash of R2 at t = 20 s, restart = true:** {detail}.", ""]
            fig, ax = _fig(1, 1, 8, 3.0)
            _curve(ax[0, 0], rc, "E", color="#d62728", lw=1.0, label="up, crash + restart")
            _curve(ax[0, 0], rn, "E", color="0.3", lw=0.8, ls="--", label="sim, no crash")
            _events_axes(ax[0, 0], rc)
            ax[0, 0].set_title("E(t) (log) with a follower crash", fontsize=10)
            ax[0, 0].set_xlabel("t [s]")
            ax[0, 0].grid(True, alpha=0.3)
            _legend(ax[0, 0], fontsize=8)
            sec.lines += [_img(_save(fig, out, "crash.png"), "crash"), ""]
    for ch in checks:
        sec.lines += [f"- {'PASS' if ch.ok else ('FAIL' if ch.ok is False else 'NOT RUN')}: "
                      f"{ch.name} — {ch.detail}"]
    return sec, checks


CURVE_EPS = 0.05


def _eq(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


# ----------------------------------------------------------------------------------------------
# any other experiment file


def section_generic(er: ExperimentResults, results: Results, out: Path) -> Section:
    sec = Section(f"{er.experiment.spec.title} (experiments/{er.experiment.id}.toml)")
    if er.experiment.spec.about:
        sec.lines += [er.experiment.spec.about, ""]
    sec.lines += _commands(er, results)
    for cr in er.cases.values():
        keys = list(dict.fromkeys(k for r in cr.runs for k in r.params))
        rows = [[cr.name, *[str(r.params.get(k)) for k in keys], str(r.seed),
                 fmt(r.m("rmse_followers_mean")), fmt(r.m("rmse_settled_followers_mean")),
                 fmt(r.m("E_late_max")), fmt(r.m("convergence_time_s"), ".2f"),
                 fmt(r.m("held"))] for r in cr.runs]
        sec.lines += table(["case", *keys, "seed", "RMSE followers (full)", "settled",
                            "E late max", "E converged at", "held"], rows)
        sec.lines += [""]
    return sec


# ----------------------------------------------------------------------------------------------
# the whole report


def refinements(results: Results) -> list[tuple[str, str, dict[str, Any]]]:
    """Further runs the analyses need once the first ones are in (the delay bisection)."""
    return refine_delay(results)


def build(results: Results) -> tuple[list[Section], list[Verdict], list[Check]]:
    """Every section, every claim's verdict (claims of experiments not run: not testable), and
    the project checks. Figures are written into ``results.out``."""
    out = results.out
    sections: list[Section] = []
    verdicts: dict[str, Verdict] = {}
    checks: list[Check] = []
    extra: list[str] = []
    known = {"baseline", "trajectories", "delay", "gains", "ablation", "disturbances",
             "strategies", "loss", "runtime-up"}

    def add(vs: Iterable[Verdict]) -> None:
        for v in vs:
            verdicts[v.claim.id] = v

    get = results.get
    for exp_id, fn in (("baseline", section_baseline), ("trajectories", section_trajectories)):
        er = get(exp_id)
        if er is not None:
            sec, vs = fn(er, results, out)
            sections.append(sec)
            add(vs)
    if (er := get("delay")) is not None:
        sec, vs, extra = section_delay(er, results, out)
        sections.append(sec)
        add(vs)
    for exp_id, fn in (("gains", section_gains), ("ablation", section_ablation),
                       ("disturbances", section_disturbances)):
        er = get(exp_id)
        if er is not None:
            sec, vs = fn(er, results, out)
            sections.append(sec)
            add(vs)
    if (er := get("strategies")) is not None:
        sec, vs = section_strategies(er, results, out, get("trajectories"), get("disturbances"))
        sections.append(sec)
        add(vs)
    if extra:
        sections.append(Section("Beyond the paper — the delay at which the formation is lost",
                                extra))
    if (er := get("loss")) is not None:
        sec, ch = section_loss(er, results, out)
        sections.append(sec)
        checks += ch
    if (er := get("runtime-up")) is not None:
        sec, ch = section_runtime(er, results, out)
        sections.append(sec)
        checks += ch
    for exp_id, er in results.experiments.items():
        if exp_id not in known:
            sections.append(section_generic(er, results, out))
    ordered = []
    for c in CLAIMS:
        if c.id in verdicts:
            ordered.append(verdicts[c.id])
        else:
            ordered.append(Verdict(c, "not testable", "—", f"experiments/{c.experiment}.toml was "
                                   "not run (--only, or the file is missing)"))
    return sections, ordered, checks


def summary_lines(verdicts: Sequence[Verdict], checks: Sequence[Check]) -> list[str]:
    """The verdict table. Only the paper's claims are tallied; notes of ours (D5) are listed
    after them, with their verdict, outside the count."""
    claims = [v for v in verdicts if v.claim.source == "paper"]
    notes = [v for v in verdicts if v.claim.source != "paper"]
    counts = {w: sum(v.verdict == w for v in claims)
              for w in ("reproduced", "not reproduced", "not testable")}
    lines = ["## Verdicts", "",
             f"{len(claims)} claims of the paper: **{counts['reproduced']} reproduced, "
             f"{counts['not reproduced']} not reproduced, {counts['not testable']} not "
             "testable**" + (f" (and {len(notes)} note(s) of ours, not counted: "
                             + ", ".join(v.claim.id for v in notes) + ")" if notes else "")
             + ". Each is judged for the paper's method as we implement it (estimator "
             "(43) as printed + PD law (69) with our 1/Ω floor guard); the last two columns "
             "apply the same criterion to the Kanayama law and to our lookahead law on the same "
             "estimate. Numbers and reasons: in the sections below.", ""]
    rows = [[v.claim.id, v.claim.section, f"“{_short(v.claim.quote, 110)}”"
             + ("" if v.claim.source == "paper" else f" ({v.claim.source})"),
             f"**{v.verdict}**" if v.claim.source == "paper" else f"{v.verdict} (not counted)",
             v.kanayama, v.lookahead] for v in [*claims, *notes]]
    lines += table(["claim", "§", "the paper says", "verdict", "with Kanayama",
                    "with lookahead"], rows, "llllll")
    if checks:
        lines += ["", "Checks of this project (not claims of the paper):", ""]
        lines += table(["check", "result"], [[c.name, "pass" if c.ok else (
            "FAIL" if c.ok is False else "not run")] for c in checks], "ll")
    return [*lines, ""]


_OLD_VERDICT = re.compile(r"^\*\*([A-Z]\d+) — (REPRODUCED|NOT REPRODUCED|NOT TESTABLE)\.\*\*")
_OLD_LAW = re.compile(r"\| ([A-Z]\d+) \| [^|]* \| .*? \| [^|]* \| (holds|does not hold|n/a|"
                      r"same leader) \|")


def changes_lines(previous: str | None, verdicts: Sequence[Verdict]) -> list[str]:
    """The closing note: every verdict that differs from the ``previous`` page's (its text), and
    why — a criterion changed (:data:`CRITERION_CHANGES`) or, with the same criterion, the runs
    changed (the default reading of (43), the Ω of (69))."""
    if not previous:
        return []
    old: dict[str, str] = {}
    old_ka: dict[str, str] = {}
    for line in previous.splitlines():
        m = _OLD_VERDICT.match(line)
        if m:
            old[m.group(1)] = m.group(2).lower()
        m = _OLD_LAW.match(line)
        if m:
            old_ka[m.group(1)] = m.group(2)
    rows = []
    for v in verdicts:
        why = CRITERION_CHANGES.get(v.claim.id)
        was, ka_was = old.get(v.claim.id), old_ka.get(v.claim.id)
        if was == v.verdict and ka_was in (None, v.kanayama) and not why:
            continue
        if why is None:
            why = ("same criterion; the runs changed: the scenario now reads (43) as printed "
                   "(γ on the leader terms only) and divides (69) by the estimate's heading rate")
        rows.append([v.claim.id, was or "—", v.verdict, ka_was or "—", v.kanayama, why])
    lines = ["## What changed since the previous page", ""]
    if not rows:
        return [*lines, "No verdict changed.", ""]
    lines += ["Every claim whose verdict (or the Kanayama column) differs from the page this one "
              "replaced, or whose criterion changed in this revision. The lookahead column is "
              "new.", ""]
    lines += table(["claim", "verdict before", "now", "Kanayama before", "now", "why"], rows,
                   "llllll")
    return [*lines, ""]


def _short(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1].rstrip() + "…"


def definitions_lines(results: Results) -> list[str]:
    from swarmrt.experiments import DIVERGED_M, GROWTH

    return [
        "## How the numbers and verdicts are made", "",
        "- Scenario: the paper's Section 4 (`topologies/triangle.toml`: reference, gains, start "
        "poses, offsets as printed; our reading of the lost signs; the graph of Figure 4, not in "
        "the text, read as the chain R0 → R1 → R2 → R3), 60 s at dt = 0.01 s, in-process "
        "lockstep simulator unless a table says `up`.",
        "- Estimator: eq. (43) as printed (`estimator.reading = \"paper\"`: γ on the leader "
        "term of every line, 43a–e); the follower hears the leader's state of the previous tick "
        "(our hosts' timing rule).",
        "- Follower laws: **PD** = eqs. (61) + (69), the paper's law, dividing by the estimate's "
        "heading rate Ω = ω̂ − Hθ̃ as (65)–(69) print it (`follower.omega = \"estimate\"`), with "
        "our guard of its 1/Ω singularity (|Ω| floored at 0.2 rad/s; the paper is silent, the "
        "unguarded law diverges); **Kanayama** = the non-singular Kanayama (1990) law tracking "
        "the same estimated goal, our comparison law, not the paper's; **lookahead** = ours: "
        "a point 0.5 m ahead of the robot tracks the goal (shifted 0.5 m along the estimated "
        "heading) with feed-forward plus kp = 4 1/s, commands clipped at 10 m/s and 10 rad/s.",
        "- RMSE (full) = sqrt(mean_t |p_i − p_i*|²) over the whole run, t = 0 included (the "
        "paper's metric, DIGEST §8). **Settled** RMSE: the same over t ≥ T/3 (20–60 s), after "
        "the start-up transient. E(t) = §4.4's total formation error; *converged* = E(t) stays "
        "below the topology's threshold (0.5) from some time to the end; the *followers' "
        "convergence* (M4, D2) is the same test on E(t) with the leader's actual pose in place of "
        "the reference (E(t) itself also holds the leader's tracking error, so it cannot "
        "converge before the leader does).",
        "- **Shape error** = max over follower pairs |(p_i − p_j) − (Δ_i − Δ_j)|, the distortion "
        "of the followers' triangle wherever it is; **shape margin** = half the smallest "
        "distance between two followers' slots (0.75 m for the triangle: beyond it two followers "
        "can be nearer each other's slot than their own). **Formation held** = shape error over "
        "the late window (last third, 40–60 s) below the margin; **lost** otherwise. "
        f"**Diverged** = non-finite values, or a robot more than {DIVERGED_M:g} m from its slot "
        f"over the late window *and* still growing (more than {GROWTH:g} × its maximum over the "
        "middle third): a large but constant lag is not a divergence.",
        f"- Fixed meanings: \"comparable\", \"slight\", \"marginal\" = within {REL:.0%} of the "
        f"reference value; \"significantly\" = better by at least {REL:.0%}; \"increased\", "
        f"\"slower\", \"faster\" = a relative change of more than {CHANGE:.0%}; \"within a few "
        f"seconds\", \"promptly\" = within {FEW_S:g} s; the paper's printed RMSEs are matched "
        f"within {PAPER_TOL:.0%}.",
        "- The paper's Figures 18–26 are not in the text we have (only captions): where it gives "
        "a number we print it beside ours, elsewhere its words are quoted.",
        "",
    ]

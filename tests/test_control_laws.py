"""Each control law checked against the property its equation defines (DIGEST §1–§5), numerically.

Every test measures a number (a decay rate, a deviation from a closed form, an error after T
seconds) and compares it with the value the equation predicts, within a stated tolerance. Where a
law is known *not* to do something (chattering of sgn(S), the straight-line weak case of the
leader, Lemma 4 with a chattering leader, the 1/Ω singularity, heading consensus on cycles), the
test measures that too and states the numbers it saw; those tests document properties, they do
not hide them.

The pure laws are driven by small loops written here (plain floats, the same tick order as the
simulator: at tick k a follower sees the leader's state of tick k−1 and its neighbours' estimates
published at k−1). Tests that need the agents run :func:`swarmrt.sim.run_sim` on
``topologies/triangle.toml`` with ``--set``-style overrides.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmrt.agent import Observation, make_agent
from swarmrt.control import graph as graphs
from swarmrt.control.estimator import (
    EstimatorGains,
    State5,
    distributed_derivative,
    euler_update,
)
from swarmrt.control.follower import formation_error, kanayama_law
from swarmrt.control.kinematics import (
    Integrator,
    Pose,
    body_frame_error,
    step,
    step_arc,
    step_euler,
    wrap_angle,
)
from swarmrt.control.leader import LeaderGains, leader_control, tracking_error
from swarmrt.metrics import load_timeseries
from swarmrt.reference import ReferenceRates, ReferenceRobot
from swarmrt.sim import run_sim
from swarmrt.topology import Topology, TopologyError, load_topology, validate_raw

TRIANGLE = Path(__file__).resolve().parents[1] / "topologies" / "triangle.toml"

Rate = Callable[[float], float]


def fit_rate(t: np.ndarray, y: np.ndarray) -> float:
    """Least-squares exponential decay rate λ of y ≈ c e^{−λ t} (fit of log|y| against t)."""
    return float(-np.polyfit(t, np.log(np.abs(y)), 1)[0])


def const(c: float) -> Rate:
    return lambda t: c


# ------------------------------------------------------------------------------------------------
# kinematics (DIGEST §1)


def circle_pose(pose: Pose, v: float, w: float, t: float) -> Pose:
    """Closed-form unicycle pose after t seconds of constant (v, ω ≠ 0): a circle of radius v/ω."""
    x, y, th = pose
    r = v / w
    return (
        x + r * (math.sin(th + w * t) - math.sin(th)),
        y - r * (math.cos(th + w * t) - math.cos(th)),
        th + w * t,
    )


@pytest.mark.parametrize(("v", "w", "dt"), [(3.0, 0.5, 0.01), (-1.2, 2.0, 0.05), (0.7, -0.3, 0.2)])
def test_arc_integration_is_exact_for_constant_inputs(v: float, w: float, dt: float) -> None:
    """step_arc n times lands on the closed-form circle (to rounding, ~1e-12 m after 1000 steps)."""
    p0: Pose = (1.0, -2.0, 0.4)
    p = p0
    n = 1000
    for _ in range(n):
        p = step_arc(p, v, w, dt)
    exact = circle_pose(p0, v, w, n * dt)
    assert math.hypot(p[0] - exact[0], p[1] - exact[1]) < 1e-9
    assert abs(p[2] - exact[2]) < 1e-9


def test_arc_integration_straight_line_limit() -> None:
    """ω = 0 (and |ω dt| < 1e-9) gives the straight line exactly."""
    p = step_arc((0.0, 0.0, 0.3), 2.0, 0.0, 0.5)
    assert p == pytest.approx((math.cos(0.3), math.sin(0.3), 0.3), abs=1e-15)
    q = step_arc((0.0, 0.0, 0.3), 2.0, 1e-12, 0.5)
    assert math.hypot(q[0] - p[0], q[1] - p[1]) < 1e-12


def test_euler_converges_to_the_circle_with_order_one() -> None:
    """Global error of forward Euler at T = 2 s halves when dt halves: fitted order 1 ± 0.1."""
    p0: Pose = (0.0, 0.0, 0.2)
    v, w, T = 3.0, 0.8, 2.0
    exact = circle_pose(p0, v, w, T)
    dts = [0.02, 0.01, 0.005, 0.0025, 0.00125]
    errs = []
    for dt in dts:
        p = p0
        for _ in range(round(T / dt)):
            p = step_euler(p, v, w, dt)
        errs.append(math.hypot(p[0] - exact[0], p[1] - exact[1]))
    order = float(np.polyfit(np.log(dts), np.log(errs), 1)[0])
    assert order == pytest.approx(1.0, abs=0.1)
    assert errs[-1] < errs[0] / 10.0


def test_wrap_angle_edge_cases() -> None:
    """(−π, π]: −π maps to π, π stays π, odd multiples of π map to π, 0 stays 0."""
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3.0 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-3.0 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(2.0 * math.pi) == pytest.approx(0.0, abs=1e-15)
    assert wrap_angle(math.nextafter(-math.pi, 0.0)) == math.nextafter(-math.pi, 0.0)
    # just above π: −π + ε is the answer; π (≡ −π, ε away on the circle) is the same to rounding
    just_above = wrap_angle(math.nextafter(math.pi, 4.0))
    assert -math.pi < just_above <= math.pi
    assert circular_distance(just_above, -math.pi) < 1e-15
    assert wrap_angle(17.0) == pytest.approx(17.0 - 6.0 * math.pi)


def circular_distance(a: float, b: float) -> float:
    """Distance between two angles on the circle [rad], computed without wrap_angle."""
    d = math.remainder(a - b, 2.0 * math.pi)
    return abs(d)


@given(st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False))
def test_wrap_angle_range_and_congruence(a: float) -> None:
    """wrap(a) ∈ (−π, π] and wrap(a) ≡ a (mod 2π), to rounding of a + π."""
    w = wrap_angle(a)
    assert -math.pi < w <= math.pi
    turns = (a - w) / (2.0 * math.pi)
    assert abs(turns - round(turns)) < 1e-9 * max(1.0, abs(a))


# ------------------------------------------------------------------------------------------------
# leader (DIGEST §3)


def simulate_leader(
    gains: LeaderGains,
    v_r: Rate,
    w_r: Rate,
    pose: Pose,
    *,
    ref_start: Pose = (0.0, 0.0, 0.0),
    dt: float = 0.01,
    T: float = 10.0,
    integrator: Integrator = "euler",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closed loop reference + leader law + unicycle.

    Returns t, S, v0 and the errors (x_e0, y_e0, θ_e0) at every tick.
    """
    ref = ReferenceRobot(ref_start, ReferenceRates(v=v_r, omega=w_r), dt, integrator)
    s_hist, v_hist, e_hist = [], [], []
    for k in range(round(T / dt) + 1):
        ref_pose, vr, wr = ref.state(k)
        v0, w0, s = leader_control(ref_pose, vr, wr, pose, gains)
        s_hist.append(s)
        v_hist.append(v0)
        e_hist.append(tracking_error(ref_pose, pose))
        pose = step(pose, v0, w0, dt, integrator)
    t = np.arange(len(s_hist)) * dt
    return t, np.array(s_hist), np.array(v_hist), np.array(e_hist)


@pytest.mark.parametrize("k3", [0.0, 2.0, 5.0])
@pytest.mark.parametrize("form", ["paper", "exact"])
def test_leader_heading_error_decays_at_one_plus_k3(k3: float, form: str) -> None:
    """Eq. (25)–(26): θ̇_e0 = −(1 + k3) θ_e0, for any ω_r(t) (here 0.5 cos t, the triangle's).

    Discrete form: θ_e0(k+1) = (1 − dt (1 + k3)) θ_e0(k) exactly (both integrators advance the
    heading by ω dt); with dt = 1 ms the fitted continuous rate is (1 + k3) within 1 %.
    """
    dt = 0.001
    gains = LeaderGains(k3=k3, phi=0.5, form=form)  # type: ignore[arg-type]
    t, _, _, e = simulate_leader(
        gains, const(3.0), lambda t: 0.5 * math.cos(t), (-1.0, 2.0, 1.2), dt=dt, T=3.0 / (1.0 + k3)
    )
    th = e[:, 2]
    assert th[0] == pytest.approx(-1.2)
    ratio = th[1:] / th[:-1]
    assert np.allclose(ratio, 1.0 - dt * (1.0 + k3), rtol=0, atol=1e-9)
    assert fit_rate(t, th) == pytest.approx(1.0 + k3, rel=0.01)


def test_sliding_variable_follows_the_reaching_law_exact_form() -> None:
    """Eq. (35) with the *exact* velocity law and a boundary layer φ = 0.5 (α = 5, θ_e0(0) = −0.6).

    Prediction: outside the layer Ṡ = −S − α, i.e. S(t) = (S0 + α) e^{−t} − α until S = φ at
    t_hit = ln((S0 + α)/(φ + α)); inside, Ṡ = −(1 + α/φ) S. The measured S deviates from this
    closed form by O(dt): < 0.03 at dt = 10 ms and < 0.003 at 1 ms (seen: 0.021 and 0.0021).
    After reaching the layer, S stays in it.
    The paper's printed form (37) assumes θ_e0 = 0; with θ_e0(0) = −0.6 it misses the reaching
    law by > 0.3 (seen: 0.74) — documented, not a defect of the test.
    """
    alpha, phi = 5.0, 0.5
    devs = {}
    for form, dt in (("exact", 0.01), ("exact", 0.001), ("paper", 0.001)):
        gains = LeaderGains(alpha=alpha, phi=phi, form=form)  # type: ignore[arg-type]
        t, s, _, e = simulate_leader(gains, const(3.0), const(0.5), (-2.0, 1.0, 0.6), dt=dt, T=2.0)
        assert e[0, 2] == pytest.approx(-0.6)
        s0 = s[0]
        t_hit = math.log((s0 + alpha) / (phi + alpha))
        pred = np.where(
            t < t_hit,
            (s0 + alpha) * np.exp(-t) - alpha,
            phi * np.exp(-(1.0 + alpha / phi) * (t - t_hit)),
        )
        devs[(form, dt)] = float(np.max(np.abs(s - pred)))
        if form == "exact":
            inside = np.abs(s) <= phi
            first = int(np.argmax(inside))
            assert inside[first:].all()
            assert t[first] == pytest.approx(t_hit, abs=2 * dt)
    assert devs[("exact", 0.01)] < 0.03
    assert devs[("exact", 0.001)] < 0.003
    assert devs[("paper", 0.001)] > 0.3


@pytest.mark.parametrize("form", ["paper", "exact"])
def test_sliding_boundary_layer_reaches_and_stays_and_sgn_chatters(form: str) -> None:
    """φ > 0: S reaches |S| ≤ φ and stays, v0 smooth. φ = 0 (the paper's sgn(S)): v0 chatters.

    Measured over the last 5 s of a 10 s run (α = 5, dt = 10 ms, circle reference): with φ = 0
    sgn(S) flips every tick, so v0 alternates v̄ ± α and the mean |Δv0| per tick is 2α (seen:
    10.08); with φ = 0.1 it is < 0.01 (seen: 4e-4). S itself stays within ≈ α·dt of 0 with φ = 0.
    """
    alpha, dt = 5.0, 0.01
    per_tick = {}
    for phi in (0.0, 0.1, 0.5):
        gains = LeaderGains(alpha=alpha, phi=phi, form=form)  # type: ignore[arg-type]
        _, s, v0, _ = simulate_leader(
            gains, const(3.0), const(0.5), (-2.0, 1.0, 0.6), dt=dt, T=10.0
        )
        layer = phi if phi > 0 else 1.1 * alpha * dt
        inside = np.abs(s) <= layer
        first = int(np.argmax(inside))
        assert inside.any() and inside[first:].all(), (
            f"phi={phi}: S left the layer after reaching it"
        )
        assert first * dt < 1.0
        per_tick[phi] = float(np.mean(np.abs(np.diff(v0[-500:]))))
    assert per_tick[0.0] == pytest.approx(2.0 * alpha, rel=0.05)
    assert per_tick[0.1] < 0.01
    assert per_tick[0.5] < 0.01


@pytest.mark.parametrize(("k0", "w_r"), [(1.0, 0.5), (2.0, -0.8), (0.5, 1.0)])
@pytest.mark.parametrize("form", ["paper", "exact"])
@pytest.mark.parametrize(("phi", "dt", "tol"), [(0.5, 0.01, 0.03), (0.0, 0.001, 0.05)])
def test_lateral_error_decays_on_the_sliding_surface(
    k0: float, w_r: float, form: str, phi: float, dt: float, tol: float
) -> None:
    """Theorem 2: on S = 0 with θ_e0 = 0, ẏ_e0 = −k0 |ω_r| y_e0.

    Start exactly on S = 0 (x_e0 = k0 y_e0 sgn ω_r, y_e0 = 2 m, θ_e0 = 0), constant ω_r, and fit
    the decay of y_e0 over four time constants. Tolerance 3 % with a boundary layer (seen ≤ 1.4 %);
    with the paper's sgn(S) (φ = 0) S chatters in ±α dt, so dt = 1 ms and 5 % (seen ≤ 2.8 %).
    """
    ye0 = 2.0
    xe0 = k0 * ye0 * math.copysign(1.0, w_r)
    gains = LeaderGains(k0=k0, phi=phi, form=form)  # type: ignore[arg-type]
    rate = k0 * abs(w_r)
    t, s, _, e = simulate_leader(
        gains, const(3.0), const(w_r), (-xe0, -ye0, 0.0), dt=dt, T=4.0 / rate
    )
    assert s[0] == pytest.approx(0.0, abs=1e-12)
    assert np.max(np.abs(e[:, 2])) < 1e-12  # θ_e0 stays 0: ω0 = ω_r
    assert fit_rate(t, e[:, 1]) == pytest.approx(rate, rel=tol)


@pytest.mark.parametrize("form", ["paper", "exact"])
@pytest.mark.parametrize("phi", [0.0, 0.5])
def test_straight_line_reference_does_not_drive_lateral_error(form: str, phi: float) -> None:
    """ω_r = 0: sgn(ω_r) = 0, so S = x_e0 and nothing acts on y_e0 (DIGEST §3, the weak case).

    Leader starts 2 m beside the line, parallel (θ_e0 = 0): after 30 s y_e0 is still 2 m
    (to 1e-9) while x_e0 has gone to 0. With a heading error at start (θ_e0 = 0.3) y_e0 settles at
    a non-zero value and stays there (|y_e0| > 0.5 m at 30 s, and constant over the last 10 s).
    """
    gains = LeaderGains(phi=phi, form=form)  # type: ignore[arg-type]
    _, _, _, e = simulate_leader(gains, const(3.0), const(0.0), (-1.0, -2.0, 0.0), T=30.0)
    assert e[0, 1] == pytest.approx(2.0)
    assert np.max(np.abs(e[:, 1] - 2.0)) < 1e-9
    assert abs(e[-1, 0]) < 0.06  # x_e0 → 0 (within the α·dt chatter band when φ = 0)
    _, _, _, e = simulate_leader(gains, const(3.0), const(0.0), (-1.0, -2.0, -0.3), T=30.0)
    assert abs(e[-1, 1]) > 0.5
    assert np.ptp(e[-1000:, 1]) < 1e-6


# ------------------------------------------------------------------------------------------------
# distributed estimator (DIGEST §4, eq. 43)

LEADER_ID = "L"


def follower_id(i: int) -> str:
    return f"F{i}"


@st.composite
def spanning_graphs(draw: st.DrawFn, acyclic: bool) -> tuple[int, list[tuple[int, int]]]:
    """A random directed graph over leader 0 and followers 1..n with a spanning tree rooted at 0.

    A random tree (each follower, in a random order, hangs from the leader or from an earlier
    follower) plus random extra edges. ``acyclic``: extra edges only go forward in that order.
    """
    n = draw(st.integers(1, 8))
    order = draw(st.permutations(list(range(1, n + 1))))
    pos = {f: k for k, f in enumerate(order)}
    edges = set()
    for k, f in enumerate(order):
        parent = draw(st.sampled_from([0, *order[:k]]))
        edges.add((parent, f))
    extra = draw(st.lists(st.tuples(st.integers(0, n), st.integers(1, n)), max_size=2 * n))
    for a, b in extra:
        if a != b and (not acyclic or a == 0 or pos[a] < pos[b]):
            edges.add((a, b))
    return n, sorted(edges)


LEADER_START: Pose = (0.0, 0.0, 0.3)


def leader_states(
    v: Rate, w: Rate, dt: float, ticks: int, start: Pose = LEADER_START
) -> list[State5]:
    """The leader's true state (x0, y0, θ0, v0, ω0) at ticks 0..ticks, integrated with Euler."""
    out: list[State5] = []
    p = start
    for k in range(ticks + 1):
        vk, wk = v(k * dt), w(k * dt)
        out.append((p[0], p[1], p[2], vk, wk))
        p = step(p, vk, wk, dt, "euler")
    return out


def leader_state_before_start(v: Rate, w: Rate, dt: float) -> State5:
    """z0 at tick −1: the state one Euler step before ``leader_states``' start (tick 0)."""
    x, y, th = LEADER_START
    v1, w1 = v(-dt), w(-dt)
    th1 = th - dt * w1
    return (x - dt * v1 * math.cos(th1), y - dt * v1 * math.sin(th1), th1, v1, w1)


def simulate_estimators(
    n: int,
    edges: Sequence[tuple[int, int]],
    init: Sequence[State5],
    v: Rate,
    w: Rate,
    *,
    dt: float = 0.01,
    T: float = 15.0,
    gains: EstimatorGains | None = None,
    at_rest_first: bool = True,
) -> np.ndarray:
    """Eq. (43) on a graph, with the simulator's timing rule. Returns errors[k, i, c].

    At tick k follower i holds ẑ_i(k); it sees the leader's state of tick k−1 (the leader's
    initial message, at rest, for k = 0 — or its true state of tick −1 if ``at_rest_first`` is
    False, which makes the information age exactly one tick from the start) when a_i0 = 1, and
    its neighbours' ẑ_j(k) (published at the end of tick k−1). errors[k, i] = ẑ_i(k) − z0(k−1)
    (θ wrapped): the estimate against the newest leader state it could know, i.e. with the
    one-tick information age removed.
    """
    g = gains or EstimatorGains()
    ticks = round(T / dt)
    lead = leader_states(v, w, dt, ticks)
    nbrs = {i: sorted({a for a, b in edges if b == i and a != 0}) for i in range(1, n + 1)}
    pinned = {i: (0, i) in set(edges) for i in range(1, n + 1)}
    z = {i: tuple(map(float, init[i - 1])) for i in range(1, n + 1)}
    if at_rest_first:
        heard: State5 = (lead[0][0], lead[0][1], lead[0][2], 0.0, 0.0)
    else:
        heard = leader_state_before_start(v, w, dt)
    errs = np.zeros((ticks + 1, n, 5))
    for k in range(ticks + 1):
        for i in range(1, n + 1):
            zi = z[i]
            errs[k, i - 1] = (
                zi[0] - heard[0],
                zi[1] - heard[1],
                wrap_angle(zi[2] - heard[2]),
                zi[3] - heard[3],
                zi[4] - heard[4],
            )
        new = {}
        for i in range(1, n + 1):
            rate = distributed_derivative(
                z[i], heard if pinned[i] else None, [z[j] for j in nbrs[i]], g
            )
            new[i] = euler_update(z[i], rate.dz, dt)
        z = new  # type: ignore[assignment]
        heard = lead[k]
    return errs


@pytest.mark.parametrize("gamma", [5.0, 10.0, 20.0])
def test_estimator_consensus_terms_decay_at_gamma(gamma: float) -> None:
    """(43a–c) for one pinned follower: with the other components exact, a heading error decays
    as e(k+1) = (1 − γ dt) e(k) and a position error likewise (to 1e-9, both x and y), i.e. the
    continuous rate γ. Errors are against the leader one tick earlier (what the follower saw)."""
    dt = 0.01
    g = EstimatorGains(gamma=gamma)
    lead = leader_state_before_start(*CONST_LEADER, dt)
    for comp, delta in ((2, 0.4), (0, 1.5), (1, -0.7)):
        z0 = [*lead[:3], 1.5, 0.4]
        z0[comp] += delta
        errs = simulate_estimators(
            1, [(0, 1)], [tuple(z0)], *CONST_LEADER, dt=dt, T=1.0, gains=g, at_rest_first=False
        )
        e = errs[:, 0, comp]
        keep = np.abs(e) > 1e-6
        ratio = (e[1:] / e[:-1])[keep[1:]]
        assert len(ratio) > 10
        assert np.allclose(ratio, 1.0 - gamma * dt, rtol=0.0, atol=1e-6)
        # the other position/heading components stay exact (< 1e-9) when only x or y is off
        if comp != 2:
            assert np.max(np.abs(errs[:, 0, [c for c in (0, 1, 2) if c != comp]])) < 1e-9


@pytest.mark.parametrize(("reading", "rate"), [("uniform", 10.0), ("paper", 1.0),
                                               ("leader-pose", 1.0)])
def test_estimator_reading_gamma_on_the_neighbour_term(reading: str, rate: float) -> None:
    """Where γ sits in (43a–c): follower 2 of the chain L→F1→F2 hears only F1. With the reading
    "uniform" (γ on the whole disagreement) its heading disagreement decays at γ = 10 per second;
    with "paper" and "leader-pose" the neighbour term carries no γ and it decays at 1 (fits
    within 2 %, dt = 1 ms, F1 exact)."""
    dt = 0.001
    g = EstimatorGains(reading=reading)  # type: ignore[arg-type]
    lead = leader_state_before_start(*CONST_LEADER, dt)
    init = [(*lead[:3], 1.5, 0.4), (lead[0], lead[1], lead[2] + 0.5, 1.5, 0.4)]
    errs = simulate_estimators(
        2, [(0, 1), (1, 2)], init, *CONST_LEADER, dt=dt, T=0.3, gains=g, at_rest_first=False
    )
    e = errs[:, 1, 2]
    assert fit_rate(np.arange(len(e)) * dt, e) == pytest.approx(rate, rel=0.02)


# one follower, pinned, with two neighbours: every term of (43) is non-zero
HAND_Z = (2.0, -1.0, 0.5, 1.2, 0.3)
HAND_LEADER = (1.0, 0.5, 0.2, 2.0, -0.1)
HAND_NBRS = [(3.0, -2.0, 0.9, 1.0, 0.5), (1.5, 0.5, 0.3, 1.6, 0.2)]


def hand_step(reading: str, dt: float = 0.01) -> tuple[float, ...]:
    """One Euler step of (43a–e), every term written out by hand (γ = 10, μ = 5, 2, 2, 2).

    Leader terms (ẑ − z0): x 1.0, y −1.5, θ 0.3, v −0.8, ω 0.4. Neighbour sums Σ(ẑ − ẑ_j):
    x (2−3) + (2−1.5) = −0.5, y (−1+2) + (−1−0.5) = −0.5, θ (0.5−0.9) + (0.5−0.3) = −0.2,
    v (1.2−1.0) + (1.2−1.6) = −0.2, ω (0.3−0.5) + (0.3−0.2) = −0.1.
    """
    c, s = math.cos(0.5), math.sin(0.5)
    if reading == "paper":  # γ on the leader term of every line, as printed
        cx, cy, cth = 10 * 1.0 - 0.5, 10 * -1.5 - 0.5, 10 * 0.3 - 0.2
        sv, sw = 10 * -0.8 - 0.2, 10 * 0.4 - 0.1
    else:  # "uniform": γ on the whole disagreement of (43a–c), none in (43d, e)
        cx, cy, cth = 10 * (1.0 - 0.5), 10 * (-1.5 - 0.5), 10 * (0.3 - 0.2)
        sv, sw = -0.8 - 0.2, 0.4 - 0.1
    rate = (
        1.2 * c - cx,                                   # (43a)
        1.2 * s - cy,                                   # (43b)
        0.3 - cth,                                      # (43c)
        -5.0 * sv - 2.0 * (1.0 if sv > 0 else -1.0),    # (43d)
        -2.0 * sw - 2.0 * (1.0 if sw > 0 else -1.0),    # (43e)
    )
    return tuple(z + dt * r for z, r in zip(HAND_Z, rate, strict=True))


@pytest.mark.parametrize("reading", ["paper", "uniform"])
def test_estimator_step_equals_the_hand_computed_equations(reading: str) -> None:
    """Each of (43a–e), one step, against the equations written out by hand (:func:`hand_step`);
    the two readings give different values in every line here, so a γ in the wrong place of any
    line fails the comparison (to 1e-12)."""
    rate = distributed_derivative(HAND_Z, HAND_LEADER, HAND_NBRS,
                                  EstimatorGains(reading=reading))  # type: ignore[arg-type]
    got = euler_update(HAND_Z, rate.dz, 0.01)
    want = hand_step(reading)
    for n, name in enumerate("abcde"):
        assert got[n] == pytest.approx(want[n], abs=1e-12), f"(43{name}), reading {reading}"
    other = hand_step("uniform" if reading == "paper" else "paper")
    assert all(abs(got[n] - other[n]) > 1e-3 for n in range(5))


@pytest.mark.parametrize(("reading", "dt"), [("uniform", 0.01), ("paper", 0.001)])
def test_estimator_speed_channel_reaches_in_finite_time(reading: str, dt: float) -> None:
    """(43d) v̂̇ = −μ1 s − μ2 sgn(s) for one pinned follower, constant v0, with s = ξ ("uniform")
    or s = γ ξ (the printed "paper" reading: γ on the leader term inside μ1[·] and sgn[·]). So
    ξ̇ = −λ ξ − μ2 sgn ξ with λ = μ1 (uniform) or μ1 γ (paper): from ξ(0) = 2 the error follows
    (ξ0 + μ2/λ) e^{−λ t} − μ2/λ and reaches 0 at t* = ln(1 + λ ξ0/μ2)/λ (uniform: 0.358 s; paper,
    λ = 50: 0.079 s), then chatters within μ2·dt. Same for (43e) with μ3, μ4 (uniform t* =
    0.549 s). The paper reading runs at dt = 1 ms, where λ dt = 0.05 keeps Euler near the closed
    form. Measured deviation < 0.05 before t*, |ξ| ≤ μ·dt + 1e-9 after t* + 2 dt."""
    g = EstimatorGains(reading=reading)  # type: ignore[arg-type]
    lead = leader_state_before_start(*CONST_LEADER, dt)
    for comp, mu_lin, mu_sw in ((3, g.mu1, g.mu2), (4, g.mu3, g.mu4)):
        lam = mu_lin * (g.gamma if reading == "paper" else 1.0)
        z0 = [*lead[:3], 1.5, 0.4]
        z0[comp] += 2.0
        errs = simulate_estimators(
            1, [(0, 1)], [tuple(z0)], *CONST_LEADER, dt=dt, T=2.0, gains=g, at_rest_first=False
        )
        e = errs[:, 0, comp]
        t = np.arange(len(e)) * dt
        t_star = math.log(1.0 + lam * 2.0 / mu_sw) / lam
        before = t < t_star - 2 * dt
        assert before.sum() > 10
        pred = (2.0 + mu_sw / lam) * np.exp(-lam * t) - mu_sw / lam
        assert np.max(np.abs(e[before] - pred[before])) < 0.05
        assert np.max(np.abs(e[t > t_star + 2 * dt])) <= mu_sw * dt + 1e-9


def state5(heading: st.SearchStrategy[float], omega: st.SearchStrategy[float]) -> st.SearchStrategy:
    pos = st.floats(-20.0, 20.0)
    return st.tuples(pos, pos, heading, st.floats(-3.0, 3.0), omega)


CONST_LEADER = (const(1.5), const(0.4))
SLOW_LEADER = (lambda t: 2.0 + 0.5 * math.sin(0.5 * t), lambda t: 0.3 * math.cos(0.4 * t))

# measured worst case over 40 random graphs each (see the docstrings); tolerances have margin
CONST_TOL = np.array([0.005, 0.005, 0.005, 0.03, 0.03])
SLOW_TOL = np.array([0.15, 0.15, 0.15, 0.25, 0.25])
ESTIMATOR_SETTINGS = settings(
    max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)


def leaders_and_tolerances() -> st.SearchStrategy:
    return st.sampled_from([(CONST_LEADER, CONST_TOL), (SLOW_LEADER, SLOW_TOL)])


@ESTIMATOR_SETTINGS
@given(data=st.data(), graph=spanning_graphs(acyclic=True), case=leaders_and_tolerances())
def test_estimator_converges_on_acyclic_graphs_from_any_start(data, graph, case) -> None:
    """Eq. (43) on random DAGs with a spanning tree (1–8 followers), any initial estimate.

    Initial estimates: positions ±20 m, headings anywhere in (−π, π), v̂ ±3 m/s, ω̂ ±1 rad/s.
    Leader: constant v0 = 1.5, ω0 = 0.4, or slowly varying v0 = 2 + 0.5 sin 0.5t (|v̇0| ≤ 0.25 <
    μ2 = 2), ω0 = 0.3 cos 0.4t (|ω̇0| ≤ 0.12 < μ4 = 2). After 15 s every error of the last 2 s,
    against the leader's state one tick earlier (the information age), is below
    constant: (5 mm, 5 mm, 5 mrad, 0.03, 0.03) — seen (1e-4, 1e-4, 1e-4, 0.011, 0.011); the v/ω
    floor is the μ2·dt = 0.02 chatter of sgn(ξ);
    slowly varying: (0.15 m, 0.15 m, 0.15 rad, 0.25, 0.25) — seen (0.003, 0.001, 0.002, 0.031,
    0.025).
    """
    n, edges = graph
    (v, w), tol = case
    init = data.draw(
        st.lists(state5(st.floats(-3.1, 3.1), st.floats(-1.0, 1.0)), min_size=n, max_size=n)
    )
    errs = simulate_estimators(n, edges, init, v, w)
    worst = np.max(np.abs(errs[-200:]), axis=(0, 1))
    assert np.all(worst < tol), f"worst error {worst} ≥ tolerance {tol} on edges {edges}"


@ESTIMATOR_SETTINGS
@given(data=st.data(), graph=spanning_graphs(acyclic=False), case=leaders_and_tolerances())
def test_estimator_converges_on_graphs_with_cycles_near_the_leader_heading(
    data, graph, case
) -> None:
    """Eq. (43) on random digraphs with a spanning tree and cycles among followers.

    Same leaders and tolerances as the acyclic test, but the initial heading estimates are within
    ±0.7 rad of the leader's and ω̂ within ±0.3 rad/s: on cycles the wrapped heading consensus has
    other stable equilibria (see test_heading_consensus_has_twisted_equilibria_on_cycles), so
    convergence from *any* heading is not a property of (43c). Seen over 40 graphs: constant
    (4e-4, 2e-4, 5e-4, 0.012, 0.011), slowly varying (0.075, 0.054, 0.066, 0.156, 0.148) — on
    cycles the sgn(ξ) chatter of v̂, ω̂ grows with the graph.
    """
    n, edges = graph
    (v, w), tol = case
    init = data.draw(
        st.lists(
            state5(st.floats(0.3 - 0.7, 0.3 + 0.7), st.floats(-0.3, 0.3)), min_size=n, max_size=n
        )
    )
    errs = simulate_estimators(n, edges, init, v, w)
    worst = np.max(np.abs(errs[-200:]), axis=(0, 1))
    assert np.all(worst < tol), f"worst error {worst} ≥ tolerance {tol} on edges {edges}"


def test_heading_consensus_has_twisted_equilibria_on_cycles() -> None:
    """Documents a property of (43c) with wrapped differences: it does not converge globally.

    Graph L→F1, L→F3, F2→F1, F1→F2, F3→F2 (a spanning tree plus the cycle F1⇄F2; found by the
    random-graph search). With heading errors e1 = 2π/3, e2 = −2π/3, e3 = 0, every disagreement
    vanishes: F1: wrap(e1) + wrap(e1 − e2) = 2π/3 − 2π/3; F2: wrap(e2 − e1) + wrap(e2 − e3) =
    2π/3 − 2π/3. The linearisation there is the (stable) H of a spanning-tree graph, and every
    wrapped difference is π/3 away from the ±π cut, so the point attracts. Starting there (even
    with the leader's initial message at rest jolting v̂, ω̂), after 30 s F1 and F2 are still
    ≈ 2π/3 off the leader's heading (seen: 2.094, −2.094). The same start on the acyclic graph
    L→F1, L→F3, F1→F2, F3→F2 converges (< 5 mm, 5 mrad).

    Shown for the reading "uniform" (γ on both terms, so the leader and neighbour terms balance
    as written above); with the printed reading the leader term weighs γ = 10 times more and this
    point is not an equilibrium.
    """
    g = EstimatorGains(reading="uniform")
    third = 2.0 * math.pi / 3.0
    th0 = 0.3  # the leader's heading at t = 0 (leader_states' start)
    init = [
        (0.0, 0.0, th0 + third, 1.5, 0.4),
        (0.0, 0.0, th0 - third, 1.5, 0.4),
        (0.0, 0.0, th0, 1.5, 0.4),
    ]
    errs = simulate_estimators(
        3, [(0, 1), (0, 3), (2, 1), (1, 2), (3, 2)], init, *CONST_LEADER, T=30.0, gains=g
    )
    assert abs(errs[-1, 0, 2] - third) < 0.02
    assert abs(errs[-1, 1, 2] + third) < 0.02
    assert abs(errs[-1, 2, 2]) < 0.005
    assert np.max(np.abs(errs[-1, :2, :2])) > 0.1
    errs = simulate_estimators(3, [(0, 1), (0, 3), (1, 2), (3, 2)], init, *CONST_LEADER, T=30.0,
                               gains=g)
    assert np.max(np.abs(errs[-1, :, :3])) < 0.005


def raw_topology(n: int, edges: Sequence[tuple[int, int]]) -> dict:
    """A minimal topology table (circle reference) for leader L and followers F1..Fn."""
    name = {0: LEADER_ID} | {i: follower_id(i) for i in range(1, n + 1)}
    robots = [{"id": LEADER_ID, "role": "leader", "pose": [0.0, 0.0, 0.0]}]
    robots += [
        {
            "id": follower_id(i),
            "role": "follower",
            "pose": [float(i), -2.0, 0.0],
            "offset": [float(i), 0.0],
        }
        for i in range(1, n + 1)
    ]
    return {
        "name": "random-graph",
        "reference": {"shape": "circle", "speed": 1.0, "radius": 5.0},
        "robots": robots,
        "graph": {"edges": [f"{name[a]}->{name[b]}" for a, b in edges]},
    }


@st.composite
def graphs_without_spanning_tree(draw: st.DrawFn) -> tuple[int, list[tuple[int, int]], list[int]]:
    """Followers split in a reached set R (a tree from the leader) and a non-empty set U that
    nothing in {leader} ∪ R points into; edges inside U and from U into R are random."""
    n = draw(st.integers(1, 8))
    labels = draw(st.permutations(list(range(1, n + 1))))
    n_unreached = draw(st.integers(1, n))
    unreached = sorted(labels[:n_unreached])
    reached = list(labels[n_unreached:])
    edges = set()
    for k, f in enumerate(reached):
        edges.add((draw(st.sampled_from([0, *reached[:k]])), f))
    extra = draw(st.lists(st.tuples(st.sampled_from(unreached), st.integers(1, n)), max_size=2 * n))
    edges |= {(a, b) for a, b in extra if a != b}
    return n, sorted(edges), unreached


@settings(max_examples=25, deadline=None, derandomize=True)
@given(data=st.data(), case=graphs_without_spanning_tree())
def test_graph_without_spanning_tree_is_rejected_and_does_not_converge(data, case) -> None:
    """No spanning tree: validate_raw refuses the topology, naming every unreachable follower, and
    (43) run anyway leaves the unreachable followers' v̂ at their own initial consensus (|v̂| ≤ 0.5,
    started in ±0.5) while the leader drives at v0 = 1.5: the v-error stays > 0.9 m/s after 15 s.
    """
    n, edges, unreached = case
    with pytest.raises(TopologyError) as exc:
        validate_raw(raw_topology(n, edges))
    msg = str(exc.value)
    assert "spanning tree" in msg
    for u in unreached:
        assert follower_id(u) in msg
    init = data.draw(
        st.lists(state5(st.floats(-3.1, 3.1), st.floats(-1.0, 1.0)), min_size=n, max_size=n)
    )
    init = [(z[0], z[1], z[2], z[3] / 6.0, z[4]) for z in init]  # v̂(0) ∈ ±0.5
    errs = simulate_estimators(n, edges, init, *CONST_LEADER)
    for u in unreached:
        assert np.min(np.abs(errs[-200:, u - 1, 3])) > 0.9


@settings(max_examples=25, deadline=None, derandomize=True)
@given(graph=spanning_graphs(acyclic=False))
def test_graphs_with_spanning_tree_validate(graph) -> None:
    """Every random graph with a spanning tree rooted at the leader passes validation."""
    n, edges = graph
    topo = validate_raw(raw_topology(n, edges))
    assert len(topo.follower_ids) == n


@given(n=st.integers(1, 9), data=st.data())
def test_h_matrix_m_matrix_test_agrees_with_reachability(n: int, data) -> None:
    """Assumption 2 (all eigenvalues of H = L + diag(a_i0) in the open right half plane) holds
    exactly when every follower is reachable from the leader, on arbitrary random digraphs
    (edges into the leader and self-loops included: both are ignored by both checks)."""
    robots = [LEADER_ID] + [follower_id(i) for i in range(1, n + 1)]
    edges = data.draw(
        st.lists(
            st.tuples(st.sampled_from(robots), st.sampled_from(robots)), max_size=3 * n, unique=True
        )
    )
    h = graphs.h_matrix(LEADER_ID, robots[1:], edges)
    assert graphs.h_is_nonsingular_m_matrix(h) == (
        graphs.unreachable_from(LEADER_ID, edges, robots) == []
    )


# ------------------------------------------------------------------------------------------------
# agents on the triangle scenario: Lemma 4 and the 1/Ω guard


def run_triangle(tmp_path: Path, name: str, overrides: Sequence[str]) -> tuple[Topology, dict]:
    topo = load_topology(TRIANGLE, overrides=list(overrides))
    res = run_sim(topo, tmp_path / name)
    return topo, load_timeseries(res.run_dir / "timeseries.csv")


def test_lemma4_chattering_leader_spoils_the_v_estimate(tmp_path: Path) -> None:
    """Lemma 4 needs μ2 > sup|v̇0|. The paper's leader (φ = 0) chatters v0 by ±α every tick.

    Triangle scenario, 30 s, distributed estimator, median over t ≥ 10 s of |v̂_3 − v0| for the
    last follower of the chain (R3):
    * φ = 0:   ≈ α = 5 (seen 5.02): v̂ sits at the mean of v0, which alternates v̄ ± α;
    * φ = 0.5: < 0.05 (seen 0.015, p90 0.038).
    With φ = 0.5 the RMS is still ≈ 0.4 (seen 0.41): v0 jumps each time ω_r = 0.5 cos t changes
    sign, because S = x_e0 − k0 y_e0 sgn(ω_r) jumps — also a violation of |v̇0| < μ2, brief ones.
    """
    medians = {}
    for phi in (0.0, 0.5):
        _, ts = run_triangle(tmp_path, f"phi{phi}", [f"leader.phi={phi}", "sim.duration=30"])
        m = ts["t"] >= 10.0
        medians[phi] = float(np.median(np.abs(ts["R3.est_v"][m] - ts["R0.v"][m])))
    assert medians[0.0] > 4.0
    assert medians[0.5] < 0.05
    assert medians[0.0] > 50 * medians[0.5]


def test_pd_guard_bounds_speeds_and_no_guard_does_not(tmp_path: Path) -> None:
    """Eq. (69) divides by Ω (default: the estimate's heading rate θ̂̇, as (65)–(69) print it); on
    the triangle (ω_r = 0.5 cos t) Ω crosses zero.

    20 s runs of the default scenario (reading "paper"), max follower |v| over t ≥ 5 s (after the
    start-up transient): guard = "none": > 1000 m/s (seen 7.4e4 m/s, R2); guard = "floor"
    (|Ω| ≥ 0.2): < 500 m/s (seen 266 m/s, R3; 14–16 m/s for R1, R2), with the floor active on
    > 10 % of ticks (seen 24–28 %). Over the whole run, including t < 5 s, the floor still
    reaches 1.2e3 m/s (R1): the estimates start at the robots (init = "self") and γ = 10 drags
    them ~20 m in a fraction of a second — the desired point itself moves at hundreds of m/s.
    The literal law reaches 5.5e5 m/s over the whole run, > 100 × the floor's (seen ≈ 470 ×).
    """
    vmax, vmax_all, active = {}, {}, {}
    for guard in ("none", "floor"):
        topo, ts = run_triangle(tmp_path, guard, [f"follower.guard={guard}", "sim.duration=20"])
        late = ts["t"] >= 5.0
        vmax[guard] = max(float(np.max(np.abs(ts[f"{f}.v"][late]))) for f in topo.follower_ids)
        vmax_all[guard] = max(float(np.max(np.abs(ts[f"{f}.v"]))) for f in topo.follower_ids)
        active[guard] = min(float(np.mean(ts[f"{f}.guard"] > 0.5)) for f in topo.follower_ids)
    assert vmax["none"] > 1000.0
    assert vmax["floor"] < 500.0
    assert vmax_all["none"] > 100.0 * vmax_all["floor"]
    assert active["none"] == 0.0
    assert active["floor"] > 0.10


# ------------------------------------------------------------------------------------------------
# follower laws (DIGEST §5), driven through the follower agent with scripted observations


def follower_loop(
    overrides: Sequence[str],
    *,
    e0: tuple[float, float, float],
    v0: float = 2.0,
    w0: float = 0.5,
    dt: float = 0.001,
    T: float = 4.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Follower R1 of the triangle, alone, behind a leader on a circle (constant v0, ω0).

    The agent's observation holds the leader's exact state of tick k−1 (as the simulator would
    deliver it). The follower starts with body-frame error e0 = (x_e, y_e, e_θ) to its desired
    point. Returns t, x_e, y_e, e_θ measured against the leader's true state + offset.
    """
    topo = load_topology(TRIANGLE, overrides=[f"sim.dt={dt}", *overrides])
    robot = topo.robot("R1")
    agent = make_agent(robot, topo)
    dx, dy = robot.offset
    lead = (0.0, 0.0, 0.3)
    xe, ye, eth = e0
    th = lead[2] - eth
    c, s = math.cos(th), math.sin(th)
    pose: Pose = (lead[0] + dx - (c * xe - s * ye), lead[1] + dy - (s * xe + c * ye), th)
    agent.initial_message(pose)
    out_xe, out_ye, out_eth = [], [], []
    for k in range(round(T / dt) + 1):
        out = agent.step(Observation(k=k, t=k * dt, pose=pose, inputs={"R0": (*lead, v0, w0)}))
        bx, by = body_frame_error(lead[0] + dx, lead[1] + dy, *pose)
        out_xe.append(bx)
        out_ye.append(by)
        out_eth.append(wrap_angle(lead[2] - pose[2]))
        pose = step(pose, *out.cmd, dt, "euler")
        lead = step(lead, v0, w0, dt, "euler")
    return np.arange(len(out_xe)) * dt, np.array(out_xe), np.array(out_ye), np.array(out_eth)


@pytest.mark.parametrize("k3", [5.0, 20.0])
@pytest.mark.parametrize("controller", ["pd", "p"])
def test_follower_heading_error_decays_at_k3(k3: float, controller: str) -> None:
    """Eq. (61)–(62): with θ̂̇ known exactly, ė_θ = −K3 e_θ. Centralized estimate (exact up to the
    one-tick age), e_θ(0) = 0.8 rad, dt = 1 ms: fitted rate K3 within 2 % over 3/K3 seconds."""
    t, _, _, eth = follower_loop(
        [f"follower.controller={controller}", f"follower.k3={k3}", "estimator.kind=centralized"],
        e0=(0.3, 0.2, 0.8),
        T=3.0 / k3,
    )
    assert eth[0] == pytest.approx(0.8)
    assert fit_rate(t, eth) == pytest.approx(k3, rel=0.02)


@pytest.mark.parametrize("controller", ["pd", "kanayama"])
def test_follower_heading_law_with_distributed_estimator(controller: str) -> None:
    """Eq. (61) uses θ̂̇ from (43), which the follower integrates itself, so e_θ = θ̂ − θ obeys
    e_θ(k+1) = (1 − K3 dt) e_θ(k) *whatever the estimate's own error* (here the estimate starts at
    zero, init = "zero", and is being dragged towards the leader at γ = 10).

    Checked through the agent (its est_theta diagnostic): the identity to 1e-9 for the PD law
    (the Kanayama law has its own ω and must *not* satisfy it), fitted rate K3 = 20 within 2 %.
    """
    dt = 0.001
    topo = load_topology(
        TRIANGLE,
        overrides=[
            f"sim.dt={dt}",
            "follower.k3=20",
            "estimator.init=zero",
            f"follower.controller={controller}",
        ],
    )
    agent = make_agent(topo.robot("R1"), topo)
    pose: Pose = (5.0, 6.0, 1.0)
    agent.initial_message(pose)
    lead: State5 = (0.0, 0.0, 0.3, 2.0, 0.5)
    eth = []
    for k in range(150):
        out = agent.step(Observation(k=k, t=k * dt, pose=pose, inputs={"R0": lead}))
        eth.append(wrap_angle(out.diag["est_theta"] - pose[2]))
        pose = step(pose, *out.cmd, dt, "euler")
        lead = (*step(lead[:3], 2.0, 0.5, dt, "euler"), 2.0, 0.5)
    e = np.array(eth)
    assert e[0] == pytest.approx(-1.0)
    identity = np.allclose(e[1:], (1.0 - 20.0 * dt) * e[:-1], rtol=0.0, atol=1e-9)
    if controller == "pd":
        assert identity
        assert fit_rate(np.arange(len(e)) * dt, e) == pytest.approx(20.0, rel=0.02)
    else:
        assert not identity


@pytest.mark.parametrize(("x_e", "y_e"), [(0.5, 1.0), (-1.0, 0.5), (0.0, -2.0)])
@pytest.mark.parametrize("e_theta", [0.0, 0.5])
def test_pd_law_imposes_the_second_order_lateral_dynamics(
    x_e: float, y_e: float, e_theta: float
) -> None:
    """Eq. (69): with Ω = ω_i away from 0, y_e obeys ÿ_e = −K1 y_e − K2 ẏ_e (K1 = 5, K2 = 2).

    Run with ``follower.omega = "own"`` (Ω = ω_i, for which the law is derived exactly); the
    paper's Ω = θ̂̇ equals ω_i only once e_θ = 0 (see the next test).

    Leader on a circle (v0 = 2, ω0 = 0.5), centralized (exact) estimate, dt = 1 ms, 4 s. The
    measured y_e is compared with the analytic solution of the ODE from y(0) = y_e(0),
    ẏ(0) = −Ω(0) x_e(0) + u_y(0) (Ω(0) = ω0 + K3 e_θ(0), u_y(0) = v0 sin e_θ(0)); roots
    −1 ± 2i. e_θ(0) = 0.5 makes Ω(t) = 0.5 + 10 e^{−20t} vary, so the Ω̇ and u̇_y terms (one-step
    differences in the agent) are exercised. Deviation < 1 % of max |y| (seen ≤ 0.3 % at 1 ms,
    0.8–2.6 % at 10 ms: the differences are first order in dt). With e_θ(0) = −1, Ω crosses zero,
    the guard acts and the ODE is not followed — covered by the guard test.
    """
    k1, k2, k3, v0, w0 = 5.0, 2.0, 20.0, 2.0, 0.5
    t, xs, ys, _ = follower_loop(
        ["estimator.kind=centralized", "follower.controller=pd", "follower.omega=own"],
        e0=(x_e, y_e, e_theta),
        v0=v0,
        w0=w0,
    )
    omega0 = w0 + k3 * e_theta
    yd0 = -omega0 * xs[0] + v0 * math.sin(e_theta)
    root = np.roots([1.0, k2, k1])[0]
    a, b = root.real, abs(root.imag)
    pred = np.exp(a * t) * (ys[0] * np.cos(b * t) + (yd0 - a * ys[0]) / b * np.sin(b * t))
    scale = max(float(np.max(np.abs(pred))), 0.1)
    assert np.max(np.abs(ys - pred)) < 0.01 * scale
    # and the loop really closed: y_e has decayed with the envelope e^{−t}
    assert abs(ys[-1]) < 0.05 * scale


def test_pd_law_omega_readings_coincide_only_without_heading_error() -> None:
    """(65)–(69) are (60) reduced with e_θ = 0, where ω_i = θ̂̇_i: the Ω of the paper (the
    estimate's heading rate, ``follower.omega = "estimate"``) and the follower's own ω_i
    (``"own"``) then give the same law. From e_θ(0) = 0 (centralized estimate, leader on a circle)
    e_θ stays 0 and the two y_e histories agree to 1e-9; from e_θ(0) = 0.5 they differ (seen
    by > 0.1 m)."""
    ys = {}
    for e_theta in (0.0, 0.5):
        for omega in ("estimate", "own"):
            _, _, y, _ = follower_loop(
                ["estimator.kind=centralized", "follower.controller=pd", f"follower.omega={omega}"],
                e0=(0.5, 1.0, e_theta),
                T=2.0,
            )
            ys[(e_theta, omega)] = y
    assert np.max(np.abs(ys[(0.0, "estimate")] - ys[(0.0, "own")])) < 1e-9
    assert np.max(np.abs(ys[(0.5, "estimate")] - ys[(0.5, "own")])) > 0.1


def test_pd_law_p_only_ablation_does_not_damp() -> None:
    """K2 = 0 ("p"): ÿ_e = −K1 y_e, an undamped oscillation at √K1 rad/s; the amplitude of y_e over
    the last second of 8 s stays > 80 % of y_e(0) (the PD law brings it below 1 %)."""
    amp = {}
    for controller in ("p", "pd"):
        _, _, ys, _ = follower_loop(
            ["estimator.kind=centralized", f"follower.controller={controller}"],
            e0=(0.0, 1.0, 0.0),
            T=8.0,
        )
        amp[controller] = float(np.max(np.abs(ys[-1000:])))
    assert amp["p"] > 0.8
    assert amp["pd"] < 0.01


def kanayama_closed_loop(
    e0: tuple[float, float, float],
    v_d: float,
    w_d: float,
    *,
    dt: float = 0.01,
    T: float = 20.0,
    kx: float = 3.0,
    ky: float = 1.0,
    ktheta: float = 3.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Kanayama's law tracking a point on a circle (v_d, ω_d); returns |(x_e, y_e)| and |e_θ|."""
    d: Pose = (0.0, 0.0, 0.0)
    xe, ye, eth = e0
    th = d[2] - eth
    c, s = math.cos(th), math.sin(th)
    pose: Pose = (d[0] - (c * xe - s * ye), d[1] - (s * xe + c * ye), th)
    pos, head = [], []
    for _ in range(round(T / dt) + 1):
        err = formation_error(
            d[0], d[1], d[2], v_d * math.cos(d[2]), v_d * math.sin(d[2]), (0.0, 0.0), pose
        )
        pos.append(math.hypot(err.x_e, err.y_e))
        head.append(abs(err.e_theta))
        v, w = kanayama_law(v_d, w_d, err, kx, ky, ktheta)
        pose = step_arc(pose, v, w, dt)
        d = step_arc(d, v_d, w_d, dt)
    return np.array(pos), np.array(head)


KANAYAMA_GRID = [
    (x, y, th)
    for x in (-3.0, 0.0, 3.0)
    for y in (-3.0, 0.0, 3.0)
    for th in np.linspace(-math.pi, math.pi, 9)[1:]
]


@pytest.mark.parametrize(
    ("v_d", "w_d", "t_settle", "t_end"), [(2.0, 0.5, 12.0, 20.0), (1.0, -0.4, 25.0, 40.0)]
)
def test_kanayama_converges_from_a_grid_of_initial_errors(
    v_d: float, w_d: float, t_settle: float, t_end: float
) -> None:
    """Kanayama (1990), Kx = 3, Ky = 1, Kθ = 3, circle reference, 72 initial errors
    (x_e, y_e ∈ {−3, 0, 3} m, e_θ ∈ 8 headings over (−π, π], π included). Every one ends within
    1e-4 m / 1e-4 rad at t_end and stays within 0.05 after t_settle. The y and θ terms scale with
    v_d, so the slower reference converges more slowly. Seen: v_d = 2 → ≤ 1.6e-6 at 20 s, settled
    by 8.6 s; v_d = 1 → ≤ 3.1e-6 at 40 s, settled by 18.8 s."""
    n_settle = round(t_settle / 0.01)
    for e0 in KANAYAMA_GRID:
        pos, head = kanayama_closed_loop(e0, v_d, w_d, T=t_end)
        assert pos[-1] < 1e-4 and head[-1] < 1e-4, f"no convergence from {e0}"
        assert np.max(pos[n_settle:]) < 0.05 and np.max(head[n_settle:]) < 0.05, f"slow from {e0}"


# ------------------------------------------------------------------------------------------------
# the lookahead law (ours) and the command limits

LOOKAHEAD_SHAPES = {
    "paper": [],  # the Section 4 reference: v_r = 3 − 0.25 cos 0.24t, ω_r = 0.5 cos t
    "line": ["reference.shape=line", "reference.speed=3.0"],
    "circle": ["reference.shape=circle", "reference.speed=3.0", "reference.radius=10.0"],
    "sinusoid": ["reference.shape=sinusoid", "reference.speed=3.0", "reference.amplitude=1.0",
                 "reference.frequency=0.5"],
    "figure-eight": ["reference.shape=figure-eight", "reference.size=10.0",
                     "reference.period=60.0"],
}


@pytest.mark.parametrize("shape", list(LOOKAHEAD_SHAPES))
def test_lookahead_law_respects_its_limits_and_reaches_the_formation(
    tmp_path: Path, shape: str
) -> None:
    """``controller = "lookahead"`` on the triangle (estimator as shipped), 5 reference shapes ×
    8 initial follower headings (0, π/4, …, 7π/4; start positions as shipped, 20–40 m from
    their slots): every follower command |v| ≤ 10 m/s and |ω| ≤ 10 rad/s (the default limits)
    on every tick, the limits do act (a follower is clipped on some tick of every run), every
    follower ends within 0.05 m of its estimated goal (what the law steers to; seen ≤ 0.013 m)
    and within 0.15 m of the leader's actual position plus its offset (seen, worst of the 8:
    paper 0.103 m (R3), line 0.005, circle 0.058, sinusoid 0.068, figure-eight 0.054; on the line
    the leader itself keeps a lateral offset from its reference, hence not the reference).
    20 s runs: by then the final errors no longer depend on the start heading (at 12 s the
    sinusoid's R3 is still at 0.147 m, its estimate converging). The last 0.15 m
    is the estimate's error, not the law's: on a faster figure-eight (size 20 m, period 40 s) R3
    ends 0.31 m from the leader's slot and 0.013 m from its goal (the printed reading of (43)
    couples the neighbours without γ; with "uniform" 0.083 m)."""
    worst = goal_worst = 0.0
    for h in range(8):
        th = h * math.pi / 4.0
        poses = [f"robots.{r}.pose=[{x},{y},{th}]"
                 for r, x, y in (("R1", 20.0, 50.0), ("R2", 10.0, 30.0), ("R3", 10.0, 10.0))]
        topo, ts = run_triangle(tmp_path, f"{shape}-{h}", [
            *LOOKAHEAD_SHAPES[shape], *poses, "follower.controller=lookahead", "sim.duration=20"])
        assert topo.follower.limits() == (10.0, 10.0)
        lead = topo.leader_id
        for r in topo.robots:
            if r.role != "follower":
                continue
            assert np.max(np.abs(ts[f"{r.id}.v"])) <= 10.0
            assert np.max(np.abs(ts[f"{r.id}.omega"])) <= 10.0
            x, y = ts[f"{r.id}.x"][-1] - r.offset[0], ts[f"{r.id}.y"][-1] - r.offset[1]
            worst = max(worst, math.hypot(x - ts[f"{lead}.x"][-1], y - ts[f"{lead}.y"][-1]))
            goal_worst = max(goal_worst, math.hypot(x - ts[f"{r.id}.est_x"][-1],
                                                    y - ts[f"{r.id}.est_y"][-1]))
        assert max(np.sum(ts[f"{f}.sat"] > 0.5) for f in topo.follower_ids) > 0
    assert goal_worst < 0.05, f"{shape}: a follower ends {goal_worst:.3f} m from its goal"
    assert worst < 0.15, f"{shape}: a follower ends {worst:.3f} m from its slot"

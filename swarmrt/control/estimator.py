"""Estimates of the leader state z0 = (x0, y0, θ0, v0, ω0) held by each follower.

Three kinds, one signature, so the same follower agent can run any of them:

* :func:`distributed_derivative` — the paper's distributed estimator (eq. 43, Section 3.2);
* :func:`centralized_estimate`   — baseline: the follower reads the leader's state directly;
* :func:`consensus_estimate`     — baseline: formation consensus without an estimator, i.e. the
  desired point is built from the neighbours' *actual* poses (each minus its own offset).

State vectors are 5-tuples of floats: (x [m], y [m], θ [rad, unwrapped], v [m/s], ω [rad/s]).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

from swarmrt.control.kinematics import wrap_angle
from swarmrt.control.leader import sgn

State5 = tuple[float, float, float, float, float]


#: Where the consensus gain γ of eq. (43) sits (DIGEST §4; the extracted text lost the brackets):
#:
#: * ``"paper"`` — as printed: in every line of (43) γ multiplies the *leader* term only,
#:   ``γ a_i0 (z0 − ẑ_i) + Σ_j a_ij (ẑ_j − ẑ_i)``, in (43a–c) and inside μ1[·] + μ2 sgn[·] of
#:   (43d) and μ3[·] + μ4 sgn[·] of (43e) alike. The printed text reads, e.g.,
#:   "x̂̇_i = v̂_i cos θ̂_i + γ_i (x0 − x̂_i) + Σ_{j∈N_i} (x̂_j − x̂_i)" and
#:   "v̂̇_i = μ1 γ_i (v0 − v̂_i) + Σ (v̂_j − v̂_i) + μ2 γ_i (v0 − v̂_i) + Σ (v̂_j − v̂_i)".
#: * ``"uniform"`` — γ multiplies the whole disagreement ξ_i (leader and neighbour terms) of
#:   (43a–c); (43d,e) carry no γ. The project's former default.
#: * ``"leader-pose"`` — γ on the leader term of (43a–c) only; (43d,e) carry no γ.
EstimatorReading = Literal["paper", "uniform", "leader-pose"]
READINGS: tuple[str, ...] = ("paper", "uniform", "leader-pose")


@dataclass(frozen=True, slots=True)
class EstimatorGains:
    """Gains of eq. (43) and where γ sits (:data:`EstimatorReading`).

    gamma: consensus gain.  mu1, mu2: linear and switching gains on v; mu3, mu4: the same on ω
    (Lemma 4: converges when mu2 > sup|v̇0| and mu4 > sup|ω̇0|).
    """

    gamma: float = 10.0
    mu1: float = 5.0
    mu2: float = 2.0
    mu3: float = 2.0
    mu4: float = 2.0
    reading: EstimatorReading = "paper"


@dataclass(slots=True)  # not frozen: a frozen __init__ sets each field through object.__setattr__
class EstimatorRate:
    """Time derivative of an estimate, and the consensus corrections that went into it.

    ``dz`` = (x̂̇, ŷ̇, θ̂̇, v̂̇, ω̂̇). The follower controller uses x̂̇, ŷ̇ (motion of the desired point)
    and θ̂̇ (eq. 61), which it knows exactly because it integrates them itself.
    """

    dz: State5
    xi: State5


def disagreement(
    z: State5, leader: State5 | None, neighbours: Sequence[State5]
) -> tuple[State5, State5]:
    """ξ_i split in its leader part and its neighbour part, per component; θ differences wrapped.

    ξ_i(c) = a_i0 (ẑ_i − z0) + Σ_j a_ij (ẑ_i − ẑ_j)   (DIGEST §4). ``leader`` is None when a_i0 = 0.
    """
    lx = ly = lth = lv = lw = 0.0
    if leader is not None:
        lx = z[0] - leader[0]
        ly = z[1] - leader[1]
        lth = wrap_angle(z[2] - leader[2])
        lv = z[3] - leader[3]
        lw = z[4] - leader[4]
    nx = ny = nth = nv = nw = 0.0
    for zj in neighbours:
        nx += z[0] - zj[0]
        ny += z[1] - zj[1]
        nth += wrap_angle(z[2] - zj[2])
        nv += z[3] - zj[3]
        nw += z[4] - zj[4]
    return (lx, ly, lth, lv, lw), (nx, ny, nth, nv, nw)


def distributed_derivative(
    z: State5, leader: State5 | None, neighbours: Sequence[State5], g: EstimatorGains
) -> EstimatorRate:
    """Eq. (43), reconstructed (DIGEST §4), with γ where ``g.reading`` puts it:

        x̂̇ = v̂ cos θ̂ − c(x)             (43a)
        ŷ̇ = v̂ sin θ̂ − c(y)             (43b)
        θ̂̇ = ω̂ − c(θ)                   (43c; the printed ω0 there is a typo for θ0: (59c)
                                          prints the same term as γ_i (θ0 − θ̂_i) + Σ (θ̂_j − θ̂_i))
        v̂̇ = −μ1 s(v) − μ2 sgn(s(v))     (43d)
        ω̂̇ = −μ3 s(ω) − μ4 sgn(s(ω))     (43e)

    with ξ_L = a_i0 (ẑ_i − z0) (the leader term, zero when not pinned) and ξ_N = Σ_j (ẑ_i − ẑ_j):
    ``"paper"``: c = γ ξ_L + ξ_N and s = γ ξ_L + ξ_N; ``"uniform"``: c = γ (ξ_L + ξ_N) and
    s = ξ_L + ξ_N; ``"leader-pose"``: c = γ ξ_L + ξ_N and s = ξ_L + ξ_N. The returned ``xi`` is
    (c(x), c(y), c(θ), s(v), s(ω)). The rate is integrated by the caller over its own interval
    (:func:`euler_update`).
    """
    (lx, ly, lth, lv, lw), (nx, ny, nth, nv, nw) = disagreement(z, leader, neighbours)
    gam = g.gamma
    if g.reading == "uniform":
        cx, cy, cth = gam * (lx + nx), gam * (ly + ny), gam * (lth + nth)
    else:
        cx, cy, cth = gam * lx + nx, gam * ly + ny, gam * lth + nth
    if g.reading == "paper":
        xv, xw = gam * lv + nv, gam * lw + nw
    else:
        xv, xw = lv + nv, lw + nw
    dz = (
        z[3] * math.cos(z[2]) - cx,
        z[3] * math.sin(z[2]) - cy,
        z[4] - cth,
        -g.mu1 * xv - g.mu2 * sgn(xv),
        -g.mu3 * xw - g.mu4 * sgn(xw),
    )
    return EstimatorRate(dz, (cx, cy, cth, xv, xw))  # positional: every follower, every tick


def euler_update(z: State5, dz: State5, dt: float) -> State5:
    """ẑ(k+1) = ẑ(k) + dt ẑ̇(k) (θ̂ kept unwrapped)."""
    return (
        z[0] + dt * dz[0],
        z[1] + dt * dz[1],
        z[2] + dt * dz[2],
        z[3] + dt * dz[3],
        z[4] + dt * dz[4],
    )


def unicycle_rate(z: State5) -> State5:
    """Rate of a state that moves as a unicycle with its own (v, ω): (v cos θ, v sin θ, ω, 0, 0)."""
    return (z[3] * math.cos(z[2]), z[3] * math.sin(z[2]), z[4], 0.0, 0.0)


def centralized_estimate(leader: State5) -> EstimatorRate:
    """Baseline *centralized*: the estimate is the leader's (last received) state itself."""
    return EstimatorRate(dz=unicycle_rate(leader), xi=(0.0, 0.0, 0.0, 0.0, 0.0))


def consensus_estimate(references: Sequence[State5]) -> tuple[State5, EstimatorRate]:
    """Baseline *consensus without estimator*: average of the neighbours' offset-free poses.

    Each element of ``references`` is a neighbour's actual state with its own formation offset
    removed, (x_j − Δx_j, y_j − Δy_j, θ_j, v_j, ω_j); the leader's enters with Δ = 0. Headings are
    averaged as wrapped differences around the first one. Returns the estimate and its rate.
    """
    n = len(references)
    if n == 0:
        raise ValueError("consensus needs at least one neighbour")
    th_ref = references[0][2]
    sx = sy = sth = sv = sw = 0.0
    rx = ry = rth = 0.0
    for r in references:
        sx += r[0]
        sy += r[1]
        sth += wrap_angle(r[2] - th_ref)
        sv += r[3]
        sw += r[4]
        d = unicycle_rate(r)
        rx += d[0]
        ry += d[1]
        rth += d[2]
    z = (sx / n, sy / n, th_ref + sth / n, sv / n, sw / n)
    return z, EstimatorRate(dz=(rx / n, ry / n, rth / n, 0.0, 0.0), xi=(0.0,) * 5)

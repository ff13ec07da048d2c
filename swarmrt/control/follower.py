"""Follower controllers: drive follower i to its desired point (paper Section 3.2.1–3.2.2).

Desired point: (x̂_i + Δx_i, ŷ_i + Δy_i), desired heading θ̂_i, with Δ a fixed world-frame offset.
Errors (eq. 57/58): e = desired − actual, rotated into the follower's body frame: (x_e, y_e, e_θ).
Units: m, rad, m/s, rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from swarmrt.control.kinematics import Pose, body_frame_error, wrap_angle

GuardKind = Literal["floor", "none"]


@dataclass(slots=True)  # not frozen: a frozen __init__ sets each field through object.__setattr__
class FormationError:
    """Body-frame formation error of one follower and the body-frame motion of its target.

    x_e, y_e [m], e_theta [rad, wrapped]; u_x, u_y [m/s]: the desired point's velocity
    (x̂̇, ŷ̇) seen in the follower's body frame.
    """

    x_e: float
    y_e: float
    e_theta: float
    u_x: float
    u_y: float


def formation_error(
    est_x: float,
    est_y: float,
    est_theta: float,
    est_xdot: float,
    est_ydot: float,
    offset: tuple[float, float],
    pose: Pose,
) -> FormationError:
    """Eqs. (57)–(58), plus the desired point's body-frame velocity (u_x, u_y) (DIGEST §5)."""
    x, y, th = pose
    x_e, y_e = body_frame_error(est_x + offset[0], est_y + offset[1], x, y, th)
    c = math.cos(th)
    s = math.sin(th)
    # positional (x_e, y_e, e_theta, u_x, u_y): every follower builds one per tick
    return FormationError(
        x_e,
        y_e,
        wrap_angle(est_theta - th),
        c * est_xdot + s * est_ydot,
        -s * est_xdot + c * est_ydot,
    )


def angular_law(est_theta_dot: float, e_theta: float, k3: float) -> float:
    """Eq. (61): ω_i = θ̂̇_i + K3 e_θi, so that ė_θi = −K3 e_θi (eq. 62)."""
    return est_theta_dot + k3 * e_theta


@dataclass(frozen=True, slots=True)
class OmegaGuard:
    """Named guard of the 1/Ω singularity of the PD velocity law (eq. 69).

    kind = ``"floor"``: |Ω| used in the division is floored at ``omega_min`` (rad/s), its sign kept
    (sign of 0 taken as +). kind = ``"none"``: the literal law; it divides by Ω as printed and
    produces unbounded speeds when Ω crosses zero (kept to show why the guard exists).
    """

    kind: GuardKind = "floor"
    omega_min: float = 0.2

    def apply(self, omega: float) -> tuple[float, bool]:
        """Return (Ω to divide by, whether the guard changed it)."""
        if self.kind == "none" or abs(omega) >= self.omega_min:
            return omega, False
        return (self.omega_min if omega >= 0.0 else -self.omega_min), True


def pd_velocity_law(
    omega: float,
    omega_dot: float,
    err: FormationError,
    u_y_dot: float,
    k1: float,
    k2: float,
    guard: OmegaGuard,
) -> tuple[float, bool]:
    """Eq. (69), the "PD" velocity law, reconstructed (DIGEST §5).

    With ẏ_e = −Ω x_e + u_y, imposing ÿ_e = −K1 y_e − K2 ẏ_e gives
        v_i = Ω y_e + u_x − (K1 y_e + K2 ẏ_e − Ω̇ x_e + u̇_y) / Ω.
    Which rate Ω is, is the caller's choice (``[follower] omega``): the paper's (65)–(69) write
    diag(ω̂ − H θ̃), the *estimate's* heading rate θ̂̇_i (equal to ω_i only once e_θ = 0, which
    is how (65) was reduced from (60) with (61)); the alternative is the follower's own ω_i.
    Ω̇ and u̇_y are supplied by the caller (the follower agent takes one-step backward
    differences). ``k2 = 0`` is the P-only ablation. Returns (v_i, guard_active).
    """
    y_e_dot = -omega * err.x_e + err.u_y
    den, active = guard.apply(omega)
    num = k1 * err.y_e + k2 * y_e_dot - omega_dot * err.x_e + u_y_dot
    return omega * err.y_e + err.u_x - num / den, active


def kanayama_law(
    v_d: float, omega_d: float, err: FormationError, kx: float, ky: float, ktheta: float
) -> tuple[float, float]:
    """Kanayama et al. (1990) tracking law for the same desired point; non-singular.

        v = v_d cos e_θ + Kx x_e
        ω = ω_d + v_d (Ky y_e + Kθ sin e_θ)

    v_d [m/s] and ω_d [rad/s] are the desired point's forward speed and turn rate. Not in the
    paper: offered as the well-known comparison law (DIGEST §5c).
    """
    v = v_d * math.cos(err.e_theta) + kx * err.x_e
    w = omega_d + v_d * (ky * err.y_e + ktheta * math.sin(err.e_theta))
    return v, w


def lookahead_law(
    est_theta: float,
    est_xdot: float,
    est_ydot: float,
    est_theta_dot: float,
    err: FormationError,
    pose: Pose,
    d: float,
    kp: float,
) -> tuple[float, float]:
    """Look-ahead point law (ours, not the paper's): non-singular, for the same estimated goal.

    The point L = p_i + d (cos θ_i, sin θ_i) a distance d ahead of the robot moves as
    L̇ = R(θ_i) (v, d ω) — invertible for every heading when d > 0, so there is no singularity.
    Its target is the goal shifted forward by d along the goal's heading,
    L* = (x̂_i + Δx_i, ŷ_i + Δy_i) + d (cos θ̂_i, sin θ̂_i), moving with
    L̇* = (x̂̇_i, ŷ̇_i) + d θ̂̇_i (−sin θ̂_i, cos θ̂_i). Imposing L̇ = L̇* + kp (L* − L):

        (v, d ω) = R(θ_i)ᵀ (L̇* + kp (L* − L))

    so L − L* decays at kp (until a command limit binds) and, once the robot heads along θ̂_i,
    the robot itself sits on the goal. Clip the result with :func:`clip_command`.
    """
    th = pose[2]
    c, s = math.cos(th), math.sin(th)
    ce, se = math.cos(est_theta), math.sin(est_theta)
    # L* − L in the body frame: the goal error (x_e, y_e) plus d·(heading of θ̂ minus heading of θ)
    ex = err.x_e + d * (c * ce + s * se - 1.0)
    ey = err.y_e + d * (-s * ce + c * se)
    # L̇* in the body frame
    fx = est_xdot - d * est_theta_dot * se
    fy = est_ydot + d * est_theta_dot * ce
    ux = c * fx + s * fy + kp * ex
    uy = -s * fx + c * fy + kp * ey
    return ux, uy / d


def clip_command(v: float, w: float, v_max: float, omega_max: float) -> tuple[float, float, bool]:
    """Actuator limits: |v| ≤ v_max, |ω| ≤ omega_max (each clipped on its own; inf = no limit).

    Returns (v, ω, whether a limit acted)."""
    vc = v_max if v > v_max else (-v_max if v < -v_max else v)
    wc = omega_max if w > omega_max else (-omega_max if w < -omega_max else w)
    return vc, wc, (vc != v or wc != w)

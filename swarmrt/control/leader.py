"""Leader controller: sliding-mode tracking of the virtual reference robot (paper Section 3.1).

Frames and units: poses are world-frame (m, m, rad); errors are in the leader's body frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from swarmrt.control.kinematics import Pose, body_frame_error, wrap_angle

LeaderForm = Literal["paper", "exact"]


@dataclass(frozen=True, slots=True)
class LeaderGains:
    """Gains of the leader law.

    k0: sliding-surface slope (> 0), eq. (33).  k3: extra heading gain (≥ 0), eq. (25).
    alpha: switching gain of the reaching law (≥ 0), eq. (35).
    phi: boundary-layer width (≥ 0). ``phi = 0`` is the paper's law with ``sgn(S)``;
    ``phi > 0`` replaces it by ``sat(S/phi)`` and removes the chattering.
    form: ``"paper"`` for eq. (37) as printed, ``"exact"`` for the law that gives
    ``Ṡ = −S − α sgn(S)`` for any heading error.
    """

    k0: float = 1.0
    k3: float = 5.0
    alpha: float = 5.0
    phi: float = 0.0
    form: LeaderForm = "exact"


def sgn(a: float) -> float:
    """Sign function with ``sgn(0) = 0``."""
    return (a > 0.0) - (a < 0.0)


def switch(s: float, phi: float) -> float:
    """``sgn(s)`` when ``phi == 0``, else the saturation ``sat(s/phi)`` (boundary layer)."""
    if phi <= 0.0:
        return sgn(s)
    r = s / phi
    return 1.0 if r > 1.0 else (-1.0 if r < -1.0 else r)


def tracking_error(ref: Pose, pose: Pose) -> tuple[float, float, float]:
    """Eq. (23): reference-minus-leader error in the leader's body frame, θ_e0 wrapped."""
    x_e, y_e = body_frame_error(ref[0], ref[1], pose[0], pose[1], pose[2])
    return (x_e, y_e, wrap_angle(ref[2] - pose[2]))


def angular_law(omega_r: float, theta_e: float, k3: float) -> float:
    """Eq. (25): ω0 = ω_r + θ_e0 + k3 θ_e0, so that θ̇_e0 = −(1 + k3) θ_e0 (eq. 26)."""
    return omega_r + (1.0 + k3) * theta_e


def sliding_surface(x_e: float, y_e: float, omega_r: float, k0: float) -> float:
    """Eq. (33): S = x_e0 − k0 y_e0 sgn(ω_r). On S = 0, ẏ_e0 = −k0 |ω_r| y_e0 (Theorem 2)."""
    return x_e - k0 * y_e * sgn(omega_r)


def velocity_law_paper(
    v_r: float, omega_r: float, x_e: float, y_e: float, s: float, gains: LeaderGains
) -> float:
    """Eq. (37) as printed: v0 = v_r + ω_r y_e0 + k0 ω_r x_e0 sgn(ω_r) + S + α sgn(S).

    Derived under θ_e0 = 0 and ω0 = ω_r; away from that it does not give the reaching law exactly.
    """
    return (
        v_r
        + omega_r * y_e
        + gains.k0 * omega_r * x_e * sgn(omega_r)
        + s
        + gains.alpha * switch(s, gains.phi)
    )


def velocity_law_exact(
    v_r: float,
    omega_r: float,
    omega0: float,
    x_e: float,
    y_e: float,
    theta_e: float,
    s: float,
    gains: LeaderGains,
) -> float:
    """Velocity law that enforces Ṡ = −S − α sgn(S) (eq. 35) for any θ_e0.

    From the error dynamics (24): ẋ_e0 = ω0 y_e0 − v0 + v_r cos θ_e0 and
    ẏ_e0 = −ω0 x_e0 + v_r sin θ_e0, Ṡ = ẋ_e0 − k0 sgn(ω_r) ẏ_e0 solved for v0:
    v0 = ω0 y_e0 + v_r cos θ_e0 + k0 sgn(ω_r)(ω0 x_e0 − v_r sin θ_e0) + S + α sgn(S).
    (sgn(ω_r) is treated as piecewise constant.)
    """
    return (
        omega0 * y_e
        + v_r * math.cos(theta_e)
        + gains.k0 * sgn(omega_r) * (omega0 * x_e - v_r * math.sin(theta_e))
        + s
        + gains.alpha * switch(s, gains.phi)
    )


def leader_control(
    ref: Pose, v_r: float, omega_r: float, pose: Pose, gains: LeaderGains
) -> tuple[float, float, float]:
    """The full leader law: returns (v0, ω0, S) for the current reference and leader pose."""
    x_e, y_e, th_e = tracking_error(ref, pose)
    omega0 = angular_law(omega_r, th_e, gains.k3)
    s = sliding_surface(x_e, y_e, omega_r, gains.k0)
    if gains.form == "paper":
        v0 = velocity_law_paper(v_r, omega_r, x_e, y_e, s, gains)
    else:
        v0 = velocity_law_exact(v_r, omega_r, omega0, x_e, y_e, th_e, s, gains)
    return (v0, omega0, s)

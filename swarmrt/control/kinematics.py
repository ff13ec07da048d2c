"""Unicycle kinematics (paper eq. 16/20): ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω.

State (x, y, θ): position in m (world frame), heading in rad, kept *unwrapped*.
Input (v, ω): forward speed in m/s, yaw rate in rad/s.
"""

from __future__ import annotations

import math
from typing import Literal

Pose = tuple[float, float, float]
Integrator = Literal["euler", "arc"]

_TWO_PI = 2.0 * math.pi


def wrap_angle(a: float) -> float:
    """Wrap an angle difference to (−π, π]."""
    w = math.fmod(a + math.pi, _TWO_PI)
    if w <= 0.0:
        w += _TWO_PI
    return w - math.pi


def step_euler(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """One forward-Euler step of the unicycle over ``dt`` seconds."""
    x, y, th = pose
    return (x + dt * v * math.cos(th), y + dt * v * math.sin(th), th + dt * omega)


def step_arc(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """Exact integration of the unicycle over ``dt`` with (v, ω) held constant (a circular arc).

    Falls back to the straight-line limit when |ω dt| < 1e-9.
    """
    x, y, th = pose
    dth = omega * dt
    th1 = th + dth
    if abs(dth) < 1e-9:
        # second-order expansion of the arc around ω = 0
        mid = th + 0.5 * dth
        return (x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), th1)
    r = v / omega
    return (x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), th1)


def step(pose: Pose, v: float, omega: float, dt: float, integrator: Integrator) -> Pose:
    """Advance a unicycle one step with the named integrator (``"euler"`` or ``"arc"``)."""
    if integrator == "arc":
        return step_arc(pose, v, omega, dt)
    return step_euler(pose, v, omega, dt)


def body_frame_error(
    x_d: float, y_d: float, x: float, y: float, theta: float
) -> tuple[float, float]:
    """World-frame position error (x_d − x, y_d − y) rotated into the body frame of heading θ.

    Implements the rotation of eqs. (23) and (58): returns (x_e, y_e).
    """
    ex = x_d - x
    ey = y_d - y
    c = math.cos(theta)
    s = math.sin(theta)
    return (c * ex + s * ey, -s * ex + c * ey)

"""The virtual reference robot R_r (eq. 21): a unicycle driven by v_r(t), ω_r(t).

Its pose is integrated from its start pose with the same integrator as the plant, one tick at a
time, so that every process that needs the reference (the leader agent, the recorder, the
metrics) computes the very same floats.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from swarmrt.control.kinematics import Integrator, Pose, step
from swarmrt.expr import compile_expr

RateFn = Callable[[float], float]


@dataclass(frozen=True)
class ReferenceRates:
    """v_r(t) [m/s] and ω_r(t) [rad/s] as functions of simulation time t [s]."""

    v: RateFn
    omega: RateFn


def figure_eight_rates(size: float, period: float) -> ReferenceRates:
    """Speed and turn rate of the lemniscate of Gerono x = a sin Ωt, y = a sin Ωt cos Ωt."""
    om = 2.0 * math.pi / period

    def v(t: float) -> float:
        return size * om * math.hypot(math.cos(om * t), math.cos(2.0 * om * t))

    def w(t: float) -> float:
        dx = size * om * math.cos(om * t)
        dy = size * om * math.cos(2.0 * om * t)
        ddx = -size * om * om * math.sin(om * t)
        ddy = -2.0 * size * om * om * math.sin(2.0 * om * t)
        return (dx * ddy - dy * ddx) / (dx * dx + dy * dy)

    return ReferenceRates(v=v, omega=w)


def rates_from_spec(spec: dict) -> ReferenceRates:
    """Build the rates from a validated ``[reference]`` table (see :mod:`swarmrt.topology`)."""
    shape = spec["shape"]
    if shape == "expr":
        return ReferenceRates(v=compile_expr(str(spec["v"])),
                              omega=compile_expr(str(spec["omega"])))
    if shape == "figure-eight":
        return figure_eight_rates(float(spec["size"]), float(spec["period"]))
    speed = float(spec["speed"])  # every remaining shape needs a speed (figure-eight has none)
    if shape == "line":
        return ReferenceRates(v=lambda t: speed, omega=lambda t: 0.0)
    if shape == "circle":
        w = speed / float(spec["radius"])
        return ReferenceRates(v=lambda t: speed, omega=lambda t: w)
    if shape == "sinusoid":
        amp, freq = float(spec["amplitude"]), float(spec["frequency"])
        return ReferenceRates(v=lambda t: speed, omega=lambda t: amp * math.cos(freq * t))
    raise ValueError(f"unknown reference shape {shape!r}")


class ReferenceRobot:
    """Reference pose at tick k, integrated incrementally (ticks must be asked in order)."""

    def __init__(self, start: Pose, rates: ReferenceRates, dt: float, integrator: Integrator):
        self._rates = rates
        self._dt = dt
        self._integrator = integrator
        self._k = 0
        self._pose: Pose = (float(start[0]), float(start[1]), float(start[2]))
        self._rates_k: int | None = None  # the tick of _rates_kv
        self._rates_kv = (0.0, 0.0)

    def _rates_at(self, k: int) -> tuple[float, float]:
        # the rates of tick k are returned by state(k) and then integrated by state(k + 1):
        # evaluated once (they are pure functions of t)
        if k != self._rates_k:
            t = k * self._dt
            self._rates_kv = (self._rates.v(t), self._rates.omega(t))
            self._rates_k = k
        return self._rates_kv

    def state(self, k: int) -> tuple[Pose, float, float]:
        """(pose, v_r, ω_r) at tick k; advances from the last tick asked."""
        if k < self._k:
            raise ValueError(f"reference asked for tick {k} after tick {self._k}")
        while self._k < k:
            v, w = self._rates_at(self._k)
            self._pose = step(self._pose, v, w, self._dt, self._integrator)
            self._k += 1
        v, w = self._rates_at(k)
        return self._pose, v, w

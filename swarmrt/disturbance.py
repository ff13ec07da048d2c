"""Pose disturbances applied by the plant: ``impulse`` and ``lateral`` faults (DIGEST §7, 4.5).

The plant applies every disturbance of tick k to the true poses *before* anyone sees the poses
of tick k (the record's row k and the agents' step k already show the displaced pose). Time t
maps to tick ``ceil(t / dt)`` (:func:`swarmrt.faults.tick_of`).

* ``impulse``: (dx, dy) [m, world frame] and dθ [rad] added to the robot's pose.
* ``lateral``: a displacement of magnitude m ∈ [lo, hi] along ±(−sin θ, cos θ), the normal to the
  robot's heading θ *at that tick*. m (uniform) and the side (a fair coin) are drawn from
  :func:`swarmrt.faults.rng_for` keyed by (seed, "lateral", fault index, robot, occurrence), so
  every process computes the same push.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from swarmrt.faults import ImpulseFault, LateralFault, rng_for, tick_of

if TYPE_CHECKING:
    from swarmrt.control.kinematics import Pose
    from swarmrt.topology import Topology


@dataclass(frozen=True, slots=True)
class Disturbance:
    """One scheduled push. ``lateral`` > 0 pushes to the robot's left, < 0 to its right [m]."""

    tick: int
    robot: str
    kind: str
    dx: float = 0.0
    dy: float = 0.0
    dtheta: float = 0.0
    lateral: float = 0.0

    def displacement(self, pose: Pose) -> tuple[float, float, float]:
        """(dx, dy, dθ) to add to ``pose`` (world frame)."""
        if self.kind == "lateral":
            th = pose[2]
            return (-math.sin(th) * self.lateral, math.cos(th) * self.lateral, 0.0)
        return (self.dx, self.dy, self.dtheta)


def disturbance_schedule(topology: Topology) -> dict[int, list[Disturbance]]:
    """Every impulse/lateral push of the run, by tick (in fault order within a tick)."""
    dt, seed = topology.sim.dt, topology.sim.seed
    out: dict[int, list[Disturbance]] = {}
    for n, f in enumerate(topology.faults):
        if isinstance(f, ImpulseFault):
            for at in f.at:
                k = tick_of(at, dt)
                out.setdefault(k, []).append(
                    Disturbance(k, f.robot, "impulse", f.dx, f.dy, f.dtheta))
        elif isinstance(f, LateralFault):
            robots = topology.follower_ids if f.robots == "*" else list(f.robots)
            lo, hi = f.magnitude
            for j, at in enumerate(f.at):
                k = tick_of(at, dt)
                for rid in robots:
                    rng = rng_for(seed, "lateral", n, rid, j)
                    mag, side = rng.uniform(lo, hi), (1.0 if rng.random() < 0.5 else -1.0)
                    out.setdefault(k, []).append(
                        Disturbance(k, rid, "lateral", lateral=float(side * mag)))
    return out


def apply_disturbances(
    schedule: dict[int, list[Disturbance]],
    k: int,
    poses: dict[str, Pose],
    displace: Callable[[str, float, float, float], None],
    dt: float,
) -> list[dict[str, Any]]:
    """Apply the pushes of tick k through ``displace(rid, dx, dy, dθ)``; returns their records."""
    done = []
    for d in schedule.get(k, ()):
        dx, dy, dth = d.displacement(poses[d.robot])
        displace(d.robot, dx, dy, dth)
        done.append({"t": k * dt, "robot": d.robot, "kind": d.kind, "dx": dx, "dy": dy,
                     "dtheta": dth})
    return done

"""The simulated plant: owns every robot's true pose and integrates the unicycles.

Used unchanged by the in-process simulator and by the plant process. A robot's command is held
until a new one arrives (real-time mode) and is zero before the first one.
"""

from __future__ import annotations

from swarmrt.control.kinematics import Pose, step
from swarmrt.topology import Topology


class Plant:
    def __init__(self, topology: Topology):
        self.dt = topology.sim.dt
        self.integrator = topology.sim.integrator
        self.ids = topology.robot_ids
        self.poses: dict[str, Pose] = {r.id: tuple(map(float, r.pose)) for r in topology.robots}  # type: ignore[misc]
        self.cmds: dict[str, tuple[float, float]] = dict.fromkeys(self.ids, (0.0, 0.0))

    def set_command(self, rid: str, v: float, omega: float) -> None:
        self.cmds[rid] = (v, omega)

    def advance(self) -> None:
        """Integrate every robot one tick with its current command."""
        dt, integ = self.dt, self.integrator
        for rid, (v, w) in self.cmds.items():
            self.poses[rid] = step(self.poses[rid], v, w, dt, integ)

    def displace(self, rid: str, dx: float = 0.0, dy: float = 0.0, dtheta: float = 0.0) -> None:
        """Move a robot instantly (a disturbance applied by the plant)."""
        x, y, th = self.poses[rid]
        self.poses[rid] = (x + dx, y + dy, th + dtheta)

"""The simulated plant: owns every robot's true pose and integrates the unicycles.

Used unchanged by the in-process simulator and by the plant process. A robot's command is held
until a new one arrives (real-time mode) and is zero before the first one.

Disturbances (``impulse`` / ``lateral`` faults, :mod:`swarmrt.disturbance`): the host calls
:meth:`Plant.disturb` with tick k before it publishes or records the poses of tick k.
"""

from __future__ import annotations

from swarmrt.control.kinematics import Pose, step
from swarmrt.disturbance import apply_disturbances, disturbance_schedule
from swarmrt.topology import Topology


class Plant:
    def __init__(self, topology: Topology):
        self.dt = topology.sim.dt
        self.integrator = topology.sim.integrator
        self.ids = topology.robot_ids
        self.poses: dict[str, Pose] = {r.id: tuple(map(float, r.pose)) for r in topology.robots}  # type: ignore[misc]
        self.cmds: dict[str, tuple[float, float]] = dict.fromkeys(self.ids, (0.0, 0.0))
        self._disturbances = disturbance_schedule(topology)
        #: every disturbance applied so far: {t, robot, kind, dx, dy, dtheta}
        self.applied: list[dict] = []

    def set_command(self, rid: str, v: float, omega: float) -> None:
        self.cmds[rid] = (v, omega)

    def advance(self) -> None:
        """Integrate every robot one tick with its current command."""
        dt, integ = self.dt, self.integrator
        for rid, (v, w) in self.cmds.items():
            self.poses[rid] = step(self.poses[rid], v, w, dt, integ)

    def disturb(self, k: int) -> None:
        """Apply the disturbances scheduled for tick k (call once per tick, before using poses)."""
        if self._disturbances:
            self.applied += apply_disturbances(self._disturbances, k, self.poses, self.displace,
                                               self.dt)

    def displace(self, rid: str, dx: float = 0.0, dy: float = 0.0, dtheta: float = 0.0) -> None:
        """Move a robot instantly (a disturbance applied by the plant)."""
        x, y, th = self.poses[rid]
        self.poses[rid] = (x + dx, y + dy, th + dtheta)

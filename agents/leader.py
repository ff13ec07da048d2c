"""The leader: sliding-mode tracking of the reference (paper Section 3.1, eqs. 23–37).

It is the only agent that reads the reference. It publishes its own true state
(x0, y0, θ0, v0, ω0) at tick k — position and heading measured at k, the commands it chose at k —
which is what pinned followers (a_i0 = 1) receive at k+1.
"""

from __future__ import annotations

from swarmrt.agent import Agent, Observation, Output, register_agent
from swarmrt.control.estimator import State5
from swarmrt.control.kinematics import Pose
from swarmrt.control.leader import leader_control
from swarmrt.reference import ReferenceRobot, rates_from_spec


@register_agent("leader")
class LeaderAgent(Agent):
    """Eqs. (25) + (33) + (37): ω0 from the heading error, v0 from the sliding surface S."""

    diag_keys = ("S",)

    def __init__(self, robot, topology):
        super().__init__(robot, topology)
        self._gains = topology.leader.gains()
        ref = topology.reference
        self._ref = ReferenceRobot(
            ref.start, rates_from_spec(ref.model_dump()), topology.sim.dt, topology.sim.integrator
        )

    def initial_message(self, pose: Pose) -> State5:
        """Before tick 0 the leader is at rest at its initial pose."""
        return (pose[0], pose[1], pose[2], 0.0, 0.0)

    def step(self, obs: Observation) -> Output:
        ref_pose, v_r, w_r = self._ref.state(obs.k)
        v0, w0, s = leader_control(ref_pose, v_r, w_r, obs.pose, self._gains)
        x, y, th = obs.pose
        return Output((v0, w0), (x, y, th, v0, w0), {"S": s})  # (cmd, publish, diag), positional

"""The follower: an estimate of the leader's state plus a tracking law to its formation point.

Estimate (``[estimator] kind``): ``distributed`` — eq. (43) from the neighbours' estimates (and the
leader's state if pinned); ``centralized`` — the leader's state read directly (baseline);
``consensus`` — the mean of the neighbours' actual offset-free poses (baseline, no estimator).

Tracking law (``[follower] controller``): ``pd`` — eqs. (61) + (69) with the named 1/Ω guard;
``p`` — the same with K2 = 0 (ablation); ``kanayama`` — the non-singular Kanayama law;
``lookahead`` — a look-ahead point tracking the goal (ours, non-singular).
The Ω of (69) is ``[follower] omega``: ``estimate`` (the paper's ω̂ − Hθ̃, i.e. θ̂̇_i) or ``own``
(the follower's ω_i from (61)). Ω̇ and u̇_y of eq. (69) are backward differences over the time
since the previous step (zero on the first tick).

Elapsed time (``Observation.steps``, n ticks of Ts since the previous step): the distributed
estimate is first carried over the n − 1 ticks it missed — Euler steps of Ts (at most
:data:`MAX_SUBSTEPS`, longer ones beyond that) with the inputs held as they are now (zero-order
hold) — then stepped once more as on any tick; the backward differences divide by n·Ts. With
n = 1 (lockstep, every tick) this is exactly the one-step law.

Every law's command is clipped at ``[follower] v_max, omega_max``
(:meth:`swarmrt.topology.FollowerSection.limits`); the ``sat`` diagnostic is 1 on a tick where a
limit acted.

Neighbours: the follower uses whatever its host delivers in ``obs.inputs`` — a_i0 = 1 (pinned)
iff the leader's id is in the inputs, a_ij = 1 for every other id there, taken in the topology's
robot order. The host hands it only links that exist and are up (topology switches and link
faults change them during a run, see :mod:`swarmrt.node`); without faults that is exactly its
in-neighbours in ``[graph] edges``.
"""

from __future__ import annotations

from math import cos, sin

from swarmrt.agent import Agent, Observation, Output, register_agent
from swarmrt.control.estimator import (
    EstimatorRate,
    State5,
    centralized_estimate,
    consensus_estimate,
    distributed_derivative,
    euler_update,
    unicycle_rate,
)
from swarmrt.control.follower import (
    angular_law,
    clip_command,
    formation_error,
    kanayama_law,
    lookahead_law,
    pd_velocity_law,
)
from swarmrt.control.kinematics import Pose

_ZERO5: State5 = (0.0, 0.0, 0.0, 0.0, 0.0)
#: the most Euler sub-steps that carry the estimate over a gap (3 s at Ts = 0.01 s): each is
#: Ts long up to there, so the estimator stays stable; a longer gap takes longer steps
MAX_SUBSTEPS = 300


@register_agent("follower")
class FollowerAgent(Agent):
    diag_keys = ("est_x", "est_y", "est_theta", "est_v", "est_omega", "guard", "sat")

    def __init__(self, robot, topology):
        super().__init__(robot, topology)
        self._dt = topology.sim.dt
        self._leader = topology.leader_id
        est = topology.estimator
        self._kind = est.kind
        self._egains = est.gains()
        self._init = est.init
        # every robot that could be a peer, by its rank in robot order (the sum in ξ_i runs in
        # this fixed order); a step sorts only the peers it holds: O(degree), not O(N)
        self._peer_rank = {j: r for r, j in enumerate(topology.robot_ids)
                           if j not in (self._leader, robot.id)}
        fol = topology.follower
        self._controller = fol.controller
        self._k1, self._k2, self._k3 = fol.k1, (0.0 if fol.controller == "p" else fol.k2), fol.k3
        self._kx, self._ky, self._kth = fol.kx, fol.ky, fol.ktheta
        self._guard = fol.omega_guard()
        self._own_omega = fol.omega == "own"
        self._d, self._kp = fol.lookahead, fol.kp
        self._v_max, self._w_max = fol.limits()
        self._offset = robot.offset
        self._z: State5 = _ZERO5
        self._rate = EstimatorRate(dz=_ZERO5, xi=_ZERO5)
        self._prev_omega: float | None = None
        self._prev_uy = 0.0

    # -- estimate -----------------------------------------------------------------------------

    def initial_message(self, pose: Pose) -> State5:
        dx, dy = self._offset
        if self._kind == "consensus":
            return (pose[0] - dx, pose[1] - dy, pose[2], 0.0, 0.0)
        if self._init == "zero":
            self._z = _ZERO5
        else:  # "self": the desired point starts where the robot is
            self._z = (pose[0] - dx, pose[1] - dy, pose[2], 0.0, 0.0)
        return self._z

    def rejoin(self, pose: Pose, heard) -> State5:
        """After a restart the estimate starts from what the neighbours say: the leader's state
        when heard directly, else the mean of the neighbours' estimates (their consensus)."""
        msg = self.initial_message(pose)
        self._prev_omega = None
        if self._kind != "distributed" or not heard:
            return msg
        if self._leader in heard:
            self._z = tuple(heard[self._leader])  # type: ignore[assignment]
        else:
            self._z, _ = consensus_estimate([tuple(z) for z in heard.values()])
        return self._z

    def _estimate(self, obs: Observation) -> tuple[State5, EstimatorRate]:
        inputs = obs.inputs
        rank = self._peer_rank
        held = [j for j in inputs if j in rank]
        if len(held) > 1:
            held.sort(key=rank.__getitem__)
        peers = [inputs[j] for j in held]
        if self._kind == "distributed":
            leader = inputs.get(self._leader)
            gap = obs.steps - 1
            if gap > 0:  # carry the estimate over the ticks this robot missed (module docstring)
                n = min(gap, MAX_SUBSTEPS)
                h = gap * self._dt / n
                z = self._z
                for _ in range(n):
                    z = euler_update(z, distributed_derivative(z, leader, peers,
                                                               self._egains).dz, h)
                self._z = z
            return self._z, distributed_derivative(self._z, leader, peers, self._egains)
        if self._kind == "centralized":
            if self._leader in inputs:
                z = inputs[self._leader]
                return z, centralized_estimate(z)
            return self._z, EstimatorRate(dz=unicycle_rate(self._z), xi=_ZERO5)
        refs = peers + ([inputs[self._leader]] if self._leader in inputs else [])
        if refs:
            return consensus_estimate(refs)
        return self._z, EstimatorRate(dz=unicycle_rate(self._z), xi=_ZERO5)

    # -- step ---------------------------------------------------------------------------------

    def step(self, obs: Observation) -> Output:
        z, rate = self._estimate(obs)
        dz = rate.dz
        err = formation_error(z[0], z[1], z[2], dz[0], dz[1], self._offset, obs.pose)
        guard = 0.0
        if self._controller == "kanayama":
            v_d = dz[0] * cos(z[2]) + dz[1] * sin(z[2])
            v, w = kanayama_law(v_d, dz[2], err, self._kx, self._ky, self._kth)
        elif self._controller == "lookahead":
            v, w = lookahead_law(z[2], dz[0], dz[1], dz[2], err, obs.pose, self._d, self._kp)
        else:
            w = angular_law(dz[2], err.e_theta, self._k3)
            omega = w if self._own_omega else dz[2]  # the Ω of (65)–(69)
            if self._prev_omega is None:
                w_dot = uy_dot = 0.0
            else:
                h = obs.steps * self._dt  # the time since the previous step (n·Ts)
                w_dot = (omega - self._prev_omega) / h
                uy_dot = (err.u_y - self._prev_uy) / h
            v, active = pd_velocity_law(omega, w_dot, err, uy_dot, self._k1, self._k2,
                                        self._guard)
            guard = 1.0 if active else 0.0
            self._prev_omega = omega
            self._prev_uy = err.u_y
        v, w, limited = clip_command(v, w, self._v_max, self._w_max)
        if self._kind == "distributed":
            self._z = euler_update(z, dz, self._dt)
            publish = self._z
        elif self._kind == "consensus":
            self._z = z
            x, y, th = obs.pose
            publish = (x - self._offset[0], y - self._offset[1], th, v, w)
        else:
            self._z = z
            publish = z
        diag = {
            "est_x": z[0],
            "est_y": z[1],
            "est_theta": z[2],
            "est_v": z[3],
            "est_omega": z[4],
            "guard": guard,
            "sat": 1.0 if limited else 0.0,
        }
        return Output((v, w), publish, diag)  # (cmd, publish, diag): a keyword call costs more

"""The host-independent part of a robot: message arrival, delivery and the agent's tick.

Both hosts — the in-process simulator (:mod:`swarmrt.sim`) and a robot process on Zenoh
(:mod:`swarmrt.runtime.robot`) — feed a :class:`RobotNode` the same way:

* :meth:`RobotNode.receive` when an in-neighbour's message (published at tick ``k_msg``) arrives;
* :meth:`RobotNode.step` at tick k, once :meth:`RobotNode.missing` says nothing is outstanding.

Arrival and delivery are separate. In lockstep a node waits until every live in-neighbour's
message of tick k−1 has *arrived* (that makes runs deterministic); a :class:`LinkFilter` then
decides when an arrived message is *delivered* (usable): by default at k_msg + 1, later under a
delay fault, never under loss. The agent sees, per neighbour, the latest delivered message.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

from swarmrt.agent import Agent, Observation, Output
from swarmrt.control.estimator import State5
from swarmrt.control.kinematics import Pose


class LinkFilter(Protocol):
    """Decides the fate of a message on the link ``src -> dst`` (the fault injector's seam)."""

    def admit(self, src: str, dst: str, k_msg: int) -> int | None:
        """Tick from which the message published at ``k_msg`` is usable at ``dst``; None drops it."""
        ...


class PassThrough:
    """No faults: a message published at tick k is used at tick k+1."""

    def admit(self, src: str, dst: str, k_msg: int) -> int | None:
        return k_msg + 1


@dataclass(slots=True)
class LinkCounters:
    """Per incoming link: estimate messages that arrived, were delivered, dropped, delayed."""

    arrived: int = 0
    delivered: int = 0
    dropped: int = 0
    delayed: int = 0


class RobotNode:
    """One agent plus its inbox. Pure bookkeeping: no clocks, no transport."""

    def __init__(
        self,
        agent: Agent,
        robot_id: str,
        in_neighbours: Iterable[str],
        link_filter: LinkFilter | None = None,
    ):
        self.agent = agent
        self.id = robot_id
        self.in_neighbours = list(in_neighbours)
        self.filter = link_filter or PassThrough()
        self.inputs: dict[str, State5] = {}
        self._pending: dict[str, deque[tuple[int, int, State5]]] = {
            j: deque() for j in self.in_neighbours
        }
        self._arrived: dict[str, int] = dict.fromkeys(self.in_neighbours, -2)
        self.links: dict[str, LinkCounters] = {j: LinkCounters() for j in self.in_neighbours}

    def receive(self, src: str, k_msg: int, z: State5) -> bool:
        """A message from ``src`` published at ``k_msg`` arrived. False if ``src`` is no neighbour."""
        pend = self._pending.get(src)
        if pend is None:
            return False
        if k_msg > self._arrived[src]:
            self._arrived[src] = k_msg
        c = self.links[src]
        c.arrived += 1
        tick = self.filter.admit(src, self.id, k_msg)
        if tick is None:
            c.dropped += 1
            return True
        if tick > k_msg + 1:
            c.delayed += 1
        pend.append((tick, k_msg, z))
        return True

    def missing(self, k: int, live: Iterable[str] | None = None) -> list[str]:
        """Live in-neighbours whose message of tick k−1 has not arrived yet."""
        need = k - 1
        arrived = self._arrived
        if live is None:
            return [j for j in self.in_neighbours if arrived[j] < need]
        live_set = set(live)
        return [j for j in self.in_neighbours if j in live_set and arrived[j] < need]

    def forget(self, src: str) -> None:
        """Drop everything held from ``src`` (it crashed); it is re-learnt when it speaks again."""
        if src in self._pending:
            self._pending[src].clear()
            self.inputs.pop(src, None)

    def _deliver(self, k: int) -> None:
        inputs = self.inputs
        for src, pend in self._pending.items():
            best: tuple[int, State5] | None = None
            while pend and pend[0][0] <= k:
                _, k_msg, z = pend.popleft()
                self.links[src].delivered += 1
                if best is None or k_msg >= best[0]:
                    best = (k_msg, z)
            if best is not None:
                inputs[src] = best[1]

    def step(self, k: int, t: float, pose: Pose) -> Output:
        """Deliver what is due at tick k and run the agent once."""
        self._deliver(k)
        return self.agent.step(Observation(k=k, t=t, pose=pose, inputs=self.inputs))

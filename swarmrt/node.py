"""The host-independent part of a robot: message arrival, delivery and the agent's tick.

Both hosts — the in-process simulator (:mod:`swarmrt.sim`) and a robot process on Zenoh
(:mod:`swarmrt.runtime.robot`) — feed a :class:`RobotNode` the same way:

* :meth:`RobotNode.receive` when an in-neighbour's message (published at tick ``k_msg``) arrives;
* :meth:`RobotNode.step` at tick k, once :meth:`RobotNode.missing` says nothing is outstanding.

Arrival and delivery are separate. In lockstep a node waits until every live in-neighbour's
message of tick k−1 has *arrived* (that makes runs deterministic); a :class:`LinkFilter` then
decides when an arrived message is *delivered* (usable): by default at k_msg + 1, later under a
delay fault, never under loss. The agent sees, per neighbour, the latest delivered message.

A filter that also implements :class:`LinkSchedule` (the fault injector,
:class:`swarmrt.linkfault.FaultyLinks`) says which links exist at each tick: messages on a link
absent from the current edge set are counted ``absent`` (not sent), and at tick k the node
forgets everything held from a link that is not up at k, so the agent's ``inputs`` hold only
links that are up (a stale estimate is never used after its link went away).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Protocol

from swarmrt.agent import Agent, Observation, Output
from swarmrt.control.estimator import State5
from swarmrt.control.kinematics import Pose


class LinkFilter(Protocol):
    """Decides the fate of a message on the link ``src -> dst`` (the fault injector's seam)."""

    def admit(self, src: str, dst: str, k_msg: int) -> int | None:
        """Tick from which the message published at ``k_msg`` is usable at ``dst``;
        None drops it."""
        ...


#: link states returned by :meth:`LinkSchedule.link_state`
LINK_UP, LINK_DOWN, LINK_ABSENT = 0, 1, 2


class LinkSchedule(Protocol):
    """Optional extension of a :class:`LinkFilter`: which links exist and carry messages."""

    def link_state(self, src: str, dst: str, k: int) -> int:
        """LINK_UP, LINK_DOWN (exists, drops everything) or LINK_ABSENT (not in the edge set)."""
        ...

    def epoch(self, k: int) -> int:
        """Index of the edge set in force at tick k (0 until the first topology switch)."""
        ...


class PassThrough:
    """No faults: a message published at tick k is used at tick k+1."""

    def admit(self, src: str, dst: str, k_msg: int) -> int | None:
        return k_msg + 1


@dataclass(slots=True)
class LinkCounters:
    """Per incoming link: estimate messages that arrived, were delivered, dropped, delayed.

    absent: arrived on a link absent from the current edge set (not counted as sent);
    dropped also counts messages discarded in flight when their link went down or away;
    latency: histogram, deliver tick − publish tick → messages; epochs: edge-set epoch of the
    deliver tick → messages delivered (which links carried messages before/after a switch).
    """

    arrived: int = 0
    delivered: int = 0
    dropped: int = 0
    delayed: int = 0
    absent: int = 0
    latency: dict[int, int] = field(default_factory=dict)
    epochs: dict[int, int] = field(default_factory=dict)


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
        self.stamps: dict[str, int] = {}  # src → publish tick of the message in ``inputs``
        self._last_k: int | None = None  # the tick of the previous step
        self._pending: dict[str, deque[tuple[int, int, State5]]] = {
            j: deque() for j in self.in_neighbours
        }
        self._arrived: dict[str, int] = dict.fromkeys(self.in_neighbours, -2)
        self.links: dict[str, LinkCounters] = {j: LinkCounters() for j in self.in_neighbours}
        self._state = getattr(self.filter, "link_state", None)
        self._epoch = getattr(self.filter, "epoch", None)

    def receive(self, src: str, k_msg: int, z: State5) -> bool:
        """A message from ``src`` published at ``k_msg`` arrived.
        False if ``src`` is no neighbour."""
        pend = self._pending.get(src)
        if pend is None:
            return False
        if k_msg > self._arrived[src]:
            self._arrived[src] = k_msg
        c = self.links[src]
        c.arrived += 1
        if self._state is not None and self._state(src, self.id, k_msg) == LINK_ABSENT:
            c.absent += 1
            return True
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

    def complete(self, k: int, live: Iterable[str]) -> bool:
        """Has the message of tick k−1 arrived from every in-neighbour of ``live``? (The
        question :meth:`missing` answers, without building the list: the simulator asks it for
        every robot at every tick.)"""
        need = k - 1
        arrived = self._arrived
        for j in live:  # noqa: SIM110 -- a plain loop: no generator frame on the hot path
            if arrived[j] < need:
                return False
        return True

    def forget(self, src: str) -> None:
        """Drop everything held from ``src`` (it crashed, or its link went down or away); it is
        re-learnt when it speaks again. Messages still in flight count as dropped."""
        if src in self._pending:
            self.links[src].dropped += len(self._pending[src])
            self._pending[src].clear()
            self.inputs.pop(src, None)
            self.stamps.pop(src, None)

    def _deliver(self, k: int) -> None:
        inputs = self.inputs
        epoch = self._epoch(k) if self._epoch is not None else 0
        for src, pend in self._pending.items():
            best: tuple[int, State5] | None = None
            due: list[tuple[int, int, State5]] = []
            while pend and pend[0][0] <= k:
                due.append(pend.popleft())
            if len(pend) > 1 and any(m[0] <= k for m in pend):  # only when a fault reorders
                due += [m for m in pend if m[0] <= k]
                kept = [m for m in pend if m[0] > k]
                pend.clear()
                pend.extend(kept)
            if not due:
                continue
            c = self.links[src]
            for _, k_msg, z in due:
                c.delivered += 1
                c.latency[k - k_msg] = c.latency.get(k - k_msg, 0) + 1
                if best is None or k_msg >= best[0]:
                    best = (k_msg, z)
            c.epochs[epoch] = c.epochs.get(epoch, 0) + len(due)
            if best is not None:
                inputs[src] = best[1]
                self.stamps[src] = best[0]

    def step(self, k: int, t: float, pose: Pose) -> Output:
        """Deliver what is due at tick k and run the agent once, telling it how many ticks of
        plant time passed since its previous step (``Observation.steps``: 1 on the first)."""
        state = self._state
        if state is not None:
            for src in self.in_neighbours:
                if state(src, self.id, k) != LINK_UP and (
                    src in self.inputs or self._pending[src]
                ):
                    self.forget(src)
        self._deliver(k)
        last, self._last_k = self._last_k, k
        steps = 1 if last is None or k <= last else k - last
        # positional: a keyword call costs as much again as the construction (every robot, tick)
        return self.agent.step(Observation(k, t, pose, self.inputs, steps, self.stamps))

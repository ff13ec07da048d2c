"""The seam between the tick protocol and its transport.

The plant's and the robots' tick logic (:mod:`swarmrt.tick`) publish and receive *messages* —
the dicts of :mod:`swarmrt.messages`, already checked — on *topics*, and never see a transport.
Two buses carry them:

* :class:`MemoryBus` (this module): in one process, first in first out, no copies, no encoding.
  ``swarmrt sim`` runs the plant and every robot on it; protocol tests script it.
* :class:`swarmrt.runtime.zbus.ZenohBus`: one process's view of a Zenoh session. It encodes at
  the edge, decodes and checks what arrives (a payload that is not a valid message of the
  topic's kind, or whose ``id`` is not the one its key names, is counted ``dropped_bad`` and
  never reaches the protocol), and maps topics to the key expressions of :mod:`swarmrt.keys`.

Topics are tuples: ``("pose", rid)``, ``("estimate", rid)``, ``("cmd", rid)``, ``("clock",)``,
``("event",)``, ``("control",)``. A handler gets the message and the topic it came on.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

Topic = tuple[str, ...]
Message = dict[str, Any]
Handler = Callable[[Topic, Message], None]


def pose_topic(rid: str) -> Topic:
    return ("pose", rid)


def estimate_topic(rid: str) -> Topic:
    return ("estimate", rid)


def cmd_topic(rid: str) -> Topic:
    return ("cmd", rid)


CLOCK: Topic = ("clock",)
EVENT: Topic = ("event",)
CONTROL: Topic = ("control",)


class Bus(Protocol):
    """What the tick protocol needs of a transport."""

    def publish(self, topic: Topic, msg: Message) -> None:
        """Send ``msg`` to every subscriber of ``topic`` (not necessarily before returning)."""
        ...

    def subscribe(self, topic: Topic, handler: Handler) -> None:
        """Call ``handler(topic, msg)`` for every message published on ``topic``."""
        ...


class MemoryBus:
    """An in-process bus: messages are queued in publication order and handed out by
    :meth:`run`, one at a time, each to its subscribers in subscription order. Deterministic:
    the same publications give the same deliveries. A handler may publish (the message joins
    the end of the queue: no recursion however long the run).

    ``tap(topic, msg)``, if set, sees every message as it is published (tests, monitors);
    ``queue`` holds what is published and not yet delivered: (topic, message, handlers)."""

    def __init__(self) -> None:
        self._subs: dict[Topic, list[Handler]] = {}
        self.queue: deque[tuple[Topic, Message, list[Handler]]] = deque()
        self.tap: Handler | None = None

    def subscribe(self, topic: Topic, handler: Handler) -> None:
        self._subs.setdefault(topic, []).append(handler)

    def publish(self, topic: Topic, msg: Message) -> None:
        if self.tap is not None:
            self.tap(topic, msg)
        subs = self._subs.get(topic)
        if subs:
            self.queue.append((topic, msg, subs))

    def run(self, until: Callable[[], bool] | None = None) -> int:
        """Deliver queued messages until none is left (or ``until()`` is true); return how many
        were delivered."""
        q = self.queue
        popleft = q.popleft
        n = 0
        if until is None:  # the simulator's loop: every message of the run goes through here
            while q:
                topic, msg, subs = popleft()
                for h in subs:
                    h(topic, msg)
                n += 1
            return n
        while q:
            topic, msg, subs = popleft()
            for h in subs:
                h(topic, msg)
            n += 1
            if until():
                break
        return n

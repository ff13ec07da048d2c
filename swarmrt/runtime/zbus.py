"""The tick protocol's :class:`~swarmrt.bus.Bus` on a Zenoh session: one process's view.

Topics map to the run's key expressions (:mod:`swarmrt.keys`); messages are encoded at the edge
(msgpack, :mod:`swarmrt.messages`) and what arrives is decoded and checked *before* the protocol
sees it (:func:`check`): a payload that is not a valid message of the topic's kind, or whose
``id`` is not the robot its key names, is counted ``dropped_bad`` and dropped — the protocol
(:mod:`swarmrt.tick`) only ever handles well-formed messages.

Handlers run to completion on the Zenoh thread that received the sample (``direct``), under the
host's lock, so the protocol code is the same single-threaded code that runs in ``swarmrt sim``.
A subscription to ``("cmd", "*")`` (the plant) is one wildcard subscriber; the handler gets the
concrete topic ``("cmd", rid)`` of each sample.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

from swarmrt import keys, messages
from swarmrt.bus import Handler, Message, Topic
from swarmrt.messages import BadMessage
from swarmrt.runtime.zconfig import ZenohOptions, declare_publisher, direct

#: the message kind each topic carries
KIND = {"pose": "pose", "estimate": "estimate", "cmd": "cmd", "clock": "clock",
        "event": "event", "control": "event"}
_WITH_ID = ("pose", "estimate", "cmd")


def key_of(run: str, topic: Topic) -> str:
    """The key expression of ``topic`` in run ``run`` (``*`` as the robot: every robot)."""
    family = topic[0]
    if family == "pose":
        return keys.pose(run, topic[1])
    if family == "estimate":
        return keys.estimate(run, topic[1])
    if family == "cmd":
        return keys.all_cmds(run) if topic[1] == "*" else keys.cmd(run, topic[1])
    if family == "clock":
        return keys.clock(run)
    if family == "event":
        return keys.event(run)
    if family == "control":
        return keys.control(run)
    raise ValueError(f"no key for topic {topic!r}")


def check(topic: Topic, payload: bytes) -> Message:
    """Decode ``payload`` received on ``topic``; raise :class:`BadMessage` unless it is a valid
    message of the topic's kind and, for a robot's topic, of the robot the key names."""
    m = messages.decode(payload, KIND[topic[0]])
    if topic[0] in _WITH_ID and m["id"] != topic[1]:
        raise BadMessage(f"{m['id']}'s message on {topic[1]}'s key")
    return m


def encode(msg: Message) -> bytes:
    return messages.encode({"v": messages.SCHEMA_VERSION, **msg})


class ZenohBus:
    """A :class:`~swarmrt.bus.Bus` over ``session`` for run ``run``.

    lock: held while a handler runs (the host's lock, shared with its main thread);
    counters: ``dropped_bad`` is counted there; ``closing()``: handlers are skipped once true;
    on_error: the host's report of an exception in a handler (see zconfig.direct);
    on_sample(topic, sample): called for each valid sample before its handler (measurements)."""

    def __init__(self, session, run: str, zopts: ZenohOptions, lock: threading.RLock,
                 counters: dict[str, Any], closing: Callable[[], bool],
                 on_error: Callable[[BaseException], None] | None = None,
                 on_sample: Callable[[Topic, Any], None] | None = None):
        self.session = session
        self.run = run
        self.zopts = zopts
        self.lock = lock
        self.counters = counters
        counters.setdefault("dropped_bad", 0)
        self.closing = closing
        self.on_error = on_error
        self.on_sample = on_sample
        self._pubs: dict[Topic, Any] = {}
        self.subscribers: list[Any] = []

    def publisher(self, topic: Topic) -> None:
        """Declare ``topic``'s publisher now (before any subscriber can make a handler publish)."""
        if topic not in self._pubs:
            self._pubs[topic] = declare_publisher(self.session, key_of(self.run, topic),
                                                  self.zopts)

    def publish(self, topic: Topic, msg: Message) -> None:
        pub = self._pubs.get(topic)
        if pub is None:
            self.publisher(topic)
            pub = self._pubs[topic]
        pub.put(encode(msg))

    def subscribe(self, topic: Topic, handler: Handler) -> None:
        wildcard = topic[1:] == ("*",)
        family = topic[0]
        lock, counters, closing, on_sample = self.lock, self.counters, self.closing, self.on_sample

        def on(sample) -> None:
            t = (family, keys.robot_of(str(sample.key_expr))) if wildcard else topic
            with lock:
                if closing():
                    return
                try:
                    m = check(t, sample.payload.to_bytes())
                except BadMessage:
                    counters["dropped_bad"] += 1
                    return
                if on_sample is not None:
                    on_sample(t, sample)
                handler(t, m)

        self.subscribers.append(self.session.declare_subscriber(
            key_of(self.run, topic), direct(on, self.on_error)))

    def undeclare(self) -> None:
        for s in self.subscribers:
            s.undeclare()
        self.subscribers.clear()

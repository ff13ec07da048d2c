"""A robot's side of the tick protocol, on any :class:`~swarmrt.bus.Bus`.

The same code runs in a robot process (on :class:`~swarmrt.runtime.zbus.ZenohBus`) and in the
in-process simulator (on :class:`~swarmrt.bus.MemoryBus`); only the bus differs. It owns a
:class:`~swarmrt.node.RobotNode` (the agent and its inbox) and decides *when* the agent steps:

* **Lockstep**: on ``pose(k)`` the robot waits until every expected in-neighbour's message of
  tick k−1 has arrived, then steps, however long that takes. A neighbour the host declares gone
  (:meth:`RobotTicker.neighbour_gone`: its process exited) is no longer expected, and what it
  said is forgotten, until it speaks again. A restarted robot (``rejoin``) expects only the
  neighbours it has heard since it joined, and a late joiner does not wait for messages of k−1
  (they were sent before it subscribed).
* **Real time**: the robot steps as soon as ``pose(k)`` arrives, with the latest messages
  delivered; a repeated pose of tick 0 (the plant asks again when the answer did not come) is
  answered with the same command, without a second step.

Before its first step a robot publishes its initial message as tick k−1 (tick −1 at the start).

Stalls (``stall`` faults, :func:`swarmrt.faults.stall_windows`): in lockstep, a robot whose
tick falls in a stall does not step its agent: it repeats its last estimate (as the message of
this tick, so that its neighbours need not wait for ever) and its last command, marked
:data:`~swarmrt.tick.plant.HELD` with its age in ticks, so that the plant's ``cmd_vel``
watchdog stops it as a real base would; its next step is told the ticks that passed
(``Observation.steps``). The same in ``sim`` and in ``up --clock lockstep``: the records are
byte-identical. In real time the robot really sleeps for the stall's length (it holds its lock:
nothing is handled meanwhile), then steps on the pose it was handed.

Pose watchdog (real time, :meth:`RobotTicker.pose_watchdog`): a robot that has heard no pose for
``[sim] pose_timeout_ticks`` ticks of wall time commands (0, 0) — a command of its last tick
marked :data:`POSE_TIMEOUT` — and steps again when poses return (``pose_resyncs``), over the
ticks that passed.

Stale input (counted ``dropped_stale``, never fatal): at most one message per (source, tick) is
accepted, the first, so a duplicate or an older tick is dropped; so is an estimate more than one
tick ahead of the newest pose this robot has seen (a neighbour can be at most one tick ahead:
the plant does not publish pose k+1 before this robot's command of k) and, in lockstep, a pose
other than the next tick. In lockstep a pose of tick k+1 that arrives while pose k is pending
(only a forger sends it) never replaces pose k: it is held and answered after k. A second
message of a tick that differs from the first is counted per source (``conflicts``) and, in
lockstep, ends the robot with a :class:`ForgeryError` naming the tick and the source. What
these rules cannot catch is a forger that sends the right id and the right tick before the
genuine sender and nothing else: only authenticated sessions (TLS, access control) can.
Malformed messages never get here: the bus drops them (``dropped_bad``). In lockstep, ticks
missing from a neighbour's sequence (a later tick arrived first: the earlier one was lost in
transit) are counted ``gaps``: such a run is not the simulator's, and the summary says so.
"""

from __future__ import annotations

import time
from typing import Any

from swarmrt.agent import AgentError
from swarmrt.bus import Bus, Message, Topic, cmd_topic, estimate_topic, pose_topic
from swarmrt.node import RobotNode

REJOIN_WAIT_S = 1.0
#: ``diag`` key of the (0, 0) command a robot sends when it hears no pose (pose watchdog)
POSE_TIMEOUT = "pose_timeout"
#: the latest pose-watchdog delays kept in the counters (``pose_timeout_after_ms``)
KEEP_TIMEOUTS = 32


class ForgeryError(RuntimeError):
    """Lockstep: a second, different message for a tick (see :meth:`RobotTicker.conflict`)."""


class RobotTicker:
    """The tick logic of robot ``node.id``. Not thread-safe: the host serialises the calls."""

    def __init__(self, node: RobotNode, bus: Bus, clock: str = "lockstep", rejoin: bool = False,
                 stalls: list[tuple[int, int, float]] | None = None):
        self.node = node
        self.id = node.id
        self.bus = bus
        self.clock = clock
        self.lockstep = clock == "lockstep"
        self.rejoin = rejoin  # restarted mid-run: initialise from what the neighbours say
        # a restarted robot waits only for in-neighbours it has heard since it joined: one that
        # died before it subscribed (no word of its exit will come) would block it for good
        self.expected: dict[str, bool] = dict.fromkeys(node.in_neighbours, not rejoin)
        self._live: list[str] | None = None  # the expected in-neighbours (None: to be listed)
        self.counters: dict[str, Any] = {
            "sent": 0, "received": 0, "dropped_stale": 0, "ticks": 0, "answered_again": 0,
            "gaps": 0, "conflicts": {}, "stalls": 0, "stalled_ticks": 0, "pose_timeouts": 0,
            "pose_resyncs": 0, "pose_timeout_after_ms": [],
        }
        # stall faults: (first tick, ticks, seconds), in order; the index of the next one
        self.stalls = list(stalls or [])
        self._stall_i = 0
        self._last_out: tuple[tuple[float, ...], Message] | None = None  # (estimate, cmd) sent
        self._pose_wall: float | None = None  # monotonic time of the newest pose accepted
        self._zeroed = False  # the pose watchdog commanded (0, 0); cleared by the next pose
        self._pose_topic = pose_topic(self.id)
        self._est_topic = estimate_topic(self.id)
        self._cmd_topic = cmd_topic(self.id)
        self._first_cmd: Message | None = None  # the answer to tick 0 (real time may ask again)
        self._pending: tuple[int, float, tuple[float, float, float]] | None = None
        # lockstep: the pose of the next tick when it arrives while a pose is pending (only a
        # forger can send it: the plant publishes pose k+1 after this robot's command of k);
        # it waits its turn and never replaces the pose the robot answers
        self._held: tuple[int, float, tuple[float, float, float]] | None = None
        self._pose_seen: tuple[float, tuple[float, float, float]] | None = None  # newest (t, pose)
        self._last_k = -1
        self._pose_k: int | None = None  # newest pose tick accepted
        self._est_k: dict[str, int] = {}  # per in-neighbour: newest estimate tick accepted
        self._started = False
        self._heard: dict[str, tuple[float, ...]] = {}
        self.born = time.monotonic()

    def subscribe(self) -> None:
        """Subscribe to exactly what this robot may hear: its own pose and its (potential)
        in-neighbours' estimates."""
        self.bus.subscribe(self._pose_topic, self.on_pose)
        for j in self.node.in_neighbours:
            self.bus.subscribe(estimate_topic(j), self.on_estimate)

    # -- input -----------------------------------------------------------------------------------

    def on_pose(self, topic: Topic, m: Message) -> None:
        self.pose(m)
        while self.try_step() and self._pending is not None:  # a held pose may be complete
            pass

    def on_estimate(self, topic: Topic, m: Message) -> None:
        self.estimate(topic[1], m)
        # only a pending pose can be completed by an estimate (in lockstep most estimates
        # arrive after their reader has stepped: nothing to try)
        while self._pending is not None and self.try_step():
            pass

    def pose(self, m: Message) -> None:
        k, newest = m["k"], self._pose_k
        if k == 0 == self._last_k and not self.lockstep:  # _first_cmd is set
            # the real-time plant repeats tick 0 until it has this robot's answer: the answer
            # was lost, send it again (the same command: the agent does not step twice)
            self.bus.publish(self._cmd_topic, self._first_cmd)  # type: ignore[arg-type]
            self.counters["answered_again"] += 1
            return
        if newest is not None and (k <= newest or (self.lockstep and k != newest + 1)):
            if k == newest and self._pose_seen != (m["t"], m["pose"]):
                self.conflict("plant", k)  # a second, different pose of the tick: the first stays
            self.counters["dropped_stale"] += 1
            return
        hold = (self.lockstep and self._pending is not None and self._started
                and not self.rejoin)
        if hold and self._held is not None:
            self.counters["dropped_stale"] += 1  # already one pose held: k ≠ newest + 1 anyway
            return
        self.counters["received"] += 1
        self._pose_k = k
        self._pose_seen = (m["t"], m["pose"])
        if not self.lockstep:  # the pose watchdog's, a real-time rule
            self._pose_wall = time.monotonic()
        if self._zeroed:
            self._zeroed = False
            self.counters["pose_resyncs"] += 1
        if hold:
            self._held = (k, m["t"], m["pose"])
        else:
            # before the first step (and for a restarted robot catching up with the plant,
            # which does not wait for it) the newest pose is the one to answer
            self._pending = (k, m["t"], m["pose"])

    def conflict(self, src: str, k: int) -> None:
        """A second message of tick ``k`` from ``src`` that differs from the first (kept): a
        forgery or a faulty sender; counted per source (``conflicts``), reported in the summary.
        In lockstep it ends the robot (:class:`ForgeryError`): the run is no longer the
        simulator's, and a robot that answered a forged pose ahead of the plant would leave its
        neighbours waiting for ever (its estimates too early to be accepted)."""
        c = self.counters["conflicts"]
        c[src] = c.get(src, 0) + 1
        if self.lockstep:
            what = "pose" if src == "plant" else f"estimate of {src}"
            raise ForgeryError(f"robot {self.id}: two different messages for the {what} of tick "
                               f"{k}: a forgery on the run's keys (the first was kept; "
                               "--secure admits only the run's processes)")

    def estimate(self, src: str, m: Message) -> None:
        k, last = m["k"], self._est_k.get(src)
        if (last is not None and k <= last) or (self._pose_k is not None and k > self._pose_k + 1):
            if k == last and self._heard.get(src) != tuple(m["z"]):
                self.conflict(src, k)
            self.counters["dropped_stale"] += 1  # a duplicate, an old tick or one from the future
            return
        self.counters["received"] += 1
        if self.lockstep and last is not None and k > last + 1:
            # ticks last+1 … k−1 of this neighbour never came: lost in transit (one publisher's
            # messages arrive in order on a reliable link). The step does not wait for ever for
            # them, but the run is no longer the simulator's, and says so (summary: gaps)
            self.counters["gaps"] += k - last - 1
        self._heard[src] = tuple(m["z"])
        if self.node.receive(src, k, m["z"]):
            self._est_k[src] = k
            if not self.expected[src]:
                self.expected[src] = True
                self._live = None

    @property
    def newest_pose(self) -> int | None:
        """The newest pose tick accepted (None: no pose yet)."""
        return self._pose_k

    def neighbour_gone(self, src: str) -> None:
        """The host's word that ``src``'s process is gone: stop waiting for it, forget it."""
        if src not in self.expected:
            return
        self.expected[src] = False
        self._live = None
        self.node.forget(src)
        self._est_k.pop(src, None)  # a restarted process may repeat the ticks it joins at

    # -- the step --------------------------------------------------------------------------------

    def waiting_for(self) -> list[str]:
        """Expected in-neighbours whose message of the pending tick's k−1 has not arrived."""
        if self._pending is None:
            return []
        return self.node.missing(self._pending[0], [j for j, e in self.expected.items() if e])

    def try_step(self) -> bool:
        """Step the agent if the pending tick is complete; publish its estimate and command."""
        pend = self._pending
        if pend is None:
            return False
        k, t, pose = pend
        first = not self._started
        if first:
            if self.rejoin and not self._heard and time.monotonic() - self.born < REJOIN_WAIT_S:
                return False  # a restarted robot listens (up to REJOIN_WAIT_S) before it speaks
            try:
                # tick −1: every robot publishes its initial message when the run starts (a
                # robot that joins late publishes it as tick k−1 of the first tick it sees)
                z0 = (self.node.agent.rejoin(pose, self._heard) if self.rejoin
                      else self.node.agent.initial_message(pose))
            except Exception as exc:  # the agent's own code: name the robot (and the tick)
                raise AgentError(self.id, -1, exc) from exc
            self._started = True
            self.bus.publish(self._est_topic, {"kind": "estimate", "id": self.id, "k": k - 1,
                                               "z": tuple(z0)})
            self.counters["sent"] += 1
        # a late joiner cannot wait for messages of k−1: they were sent before it subscribed
        if self.lockstep and not (first and k > 0):
            live = self._live
            if live is None:
                live = self._live = [j for j, e in self.expected.items() if e]
            if not self.node.complete(k, live):
                return False
        stall = self._stall(k) if self.stalls else None
        if stall is not None and self._last_out is not None:
            if self.lockstep:
                self._hold(k)
                return True
            time.sleep(stall[2])  # real time: the process really sleeps
        try:
            out = self.node.step(k, t, pose)
        except Exception as exc:
            raise AgentError(self.id, k, exc) from exc
        self._pending, self._held = self._held, None
        self._last_k = k
        rid, publish = self.id, self.bus.publish
        publish(self._est_topic, {"kind": "estimate", "id": rid, "k": k, "z": out.publish})
        cmd = {"kind": "cmd", "id": rid, "k": k, "u": out.cmd, "diag": out.diag}
        self._last_out = (out.publish, cmd)
        if k == 0:
            self._first_cmd = cmd
        publish(self._cmd_topic, cmd)
        c = self.counters
        c["sent"] += 2
        c["ticks"] += 1
        return True

    # -- stalls and the pose watchdog ------------------------------------------------------------

    def _stall(self, k: int) -> tuple[int, int, float] | None:
        """The stall tick k falls in (None: none). In real time each stall is slept once."""
        stalls, i = self.stalls, self._stall_i
        while i < len(stalls) and k >= stalls[i][0] + stalls[i][1]:
            i += 1  # over (real time may have skipped it)
        self._stall_i = i
        if i == len(stalls) or k < stalls[i][0]:
            return None
        w = stalls[i]
        if not self.lockstep:
            self._stall_i = i + 1
            self.counters["stalls"] += 1
        elif k == w[0]:
            self.counters["stalls"] += 1
        return w

    def _hold(self, k: int) -> None:
        """Lockstep, tick k stalled: the last estimate and command again, the command marked
        held with its age (ticks since it was computed), the agent not stepped."""
        from swarmrt.tick.plant import HELD

        assert self._last_out is not None
        z, cmd = self._last_out
        age = k - cmd["k"]
        self._pending, self._held = self._held, None
        self._last_k = k
        self.bus.publish(self._est_topic, {"kind": "estimate", "id": self.id, "k": k, "z": z})
        self.bus.publish(self._cmd_topic, {"kind": "cmd", "id": self.id, "k": k, "u": cmd["u"],
                                           "diag": {**cmd["diag"], HELD: float(age)}})
        c = self.counters
        c["sent"] += 2
        c["stalled_ticks"] += 1

    def pose_watchdog(self, timeout_s: float, last_tick: int, now: float | None = None) -> bool:
        """Real time: no pose for ``timeout_s`` (and the run not at its end, ``last_tick``):
        command (0, 0) once, until poses return. True when it did."""
        if (self.lockstep or self._zeroed or self._pose_wall is None or self._last_out is None
                or (self._pose_k is not None and self._pose_k >= last_tick)):
            return False
        now = time.monotonic() if now is None else now
        if now - self._pose_wall <= timeout_s:
            return False
        self._zeroed = True
        self.bus.publish(self._cmd_topic, {"kind": "cmd", "id": self.id, "k": self._last_k,
                                           "u": (0.0, 0.0), "diag": {POSE_TIMEOUT: 1.0}})
        c = self.counters
        c["sent"] += 1
        c["pose_timeouts"] += 1
        c["pose_timeout_after_ms"] = [*c["pose_timeout_after_ms"],
                                      round((now - self._pose_wall) * 1e3, 2)][-KEEP_TIMEOUTS:]
        return True

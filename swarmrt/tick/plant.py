"""The plant's side of the tick protocol, on any :class:`~swarmrt.bus.Bus`.

The same code runs in the plant process (on :class:`~swarmrt.runtime.zbus.ZenohBus`) and in the
in-process simulator (on :class:`~swarmrt.bus.MemoryBus`). Lockstep, one tick k:

1. :meth:`PlantTicker.begin` applies the pose disturbances due at k and publishes the clock and
   every robot's pose of tick k;
2. every expected robot answers with its command of tick k (:meth:`PlantTicker.on_cmd`); a
   command of another tick, or a second one for this tick, is counted ``dropped_stale`` (and,
   when it differs from the first, which is kept, ``conflicts`` per robot);
3. once every expected robot has answered, row k is recorded, the commands are applied
   (:func:`apply_commands`) and the plant integrates; then tick k+1 begins.

A robot is waited for however long it takes, unless the host says its process is gone
(:meth:`PlantTicker.robot_gone`): it is then no longer expected, driven with (0, 0) and its rows
are recorded without a command, until it answers again. :meth:`PlantTicker.stalled` tells the
host when a tick has waited longer than its stall timeout.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from swarmrt.agent import Output
from swarmrt.bus import CLOCK, Bus, Message, Topic, cmd_topic
from swarmrt.plant import Plant
from swarmrt.recorder import Recorder

NO_ESTIMATE = (0.0,) * 5  # the plant never sees estimates: an Output's publish is unused here


def publish_tick(bus: Bus, k: int, t: float, poses: Mapping[str, tuple[float, float, float]],
                 live: Iterable[str] | None, only: Iterable[str] | None = None) -> None:
    """Announce tick k: the clock (with the robots waited for, ``live``; None: no clock) and
    the pose of every robot (of ``only``, when given)."""
    publish = bus.publish
    if live is not None:
        publish(CLOCK, {"kind": "clock", "k": k, "t": t, "live": sorted(live)})
    for rid in poses if only is None else only:
        publish(("pose", rid), {"kind": "pose", "id": rid, "k": k, "t": t, "pose": poses[rid]})


#: ``diag`` key of a command that was not computed for the tick it answers: the robot was
#: stalled and repeats its last command (lockstep, ``stall`` faults); the value is its age in
#: ticks. Not an agent's diagnostic: the record has no column for it.
HELD = "held"


def command_age(out: Output) -> int:
    """Ticks since the command ``out`` was computed, as its sender says (0: for this tick)."""
    age = out.diag.get(HELD)
    return 0 if age is None else int(age)


def apply_commands(plant: Plant, fresh: Mapping[str, Output | None], expected: set[str],
                   stopped: Iterable[str] = ()) -> None:
    """The commands the plant integrates over the next tick, the one rule of both clocks: a
    robot's command of this tick is applied; with none, a robot whose process is gone drives
    with (0, 0) (a motor watchdog) and one that is still expected keeps its last command
    (zero-order hold). A robot in ``stopped`` (its command is older than the ``cmd_vel``
    watchdog allows, ``[sim] cmd_timeout_ticks``) drives with (0, 0)."""
    for rid, out in fresh.items():
        if out is not None:
            plant.set_command(rid, *out.cmd)
        elif rid not in expected:
            plant.set_command(rid, 0.0, 0.0)
    for rid in stopped:
        plant.set_command(rid, 0.0, 0.0)


def watchdog(outs: Mapping[str, Output | None], timeout: int,
             counters: dict[str, Any]) -> tuple[Mapping[str, Output | None], list[str]]:
    """Lockstep's ``cmd_vel`` watchdog: a command held for ``timeout`` ticks or more (a stalled
    robot's, :data:`HELD`) stops its robot. Returns the outputs as applied (and recorded:
    v = ω = 0 for a stopped robot) and the stopped robots; counts ``watchdog_stops`` per robot."""
    stopped = [rid for rid, o in outs.items()  # (command_age inline: every robot, every tick)
               if o is not None and HELD in o.diag and int(o.diag[HELD]) >= timeout]
    if not stopped:
        return outs, stopped
    by = counters["watchdog_stops_by_robot"]
    applied = dict(outs)
    for rid in stopped:
        o = outs[rid]
        assert o is not None
        applied[rid] = Output(cmd=(0.0, 0.0), publish=o.publish, diag=o.diag)
        by[rid] = by.get(rid, 0) + 1
    counters["watchdog_stops"] += len(stopped)
    return applied, stopped


class PlantTicker:
    """Lockstep ticks of ``plant``, recorded by ``recorder``. Not thread-safe: the host
    serialises the calls (the plant process holds a lock, the simulator has one thread)."""

    def __init__(self, plant: Plant, recorder: Recorder, bus: Bus, ids: Iterable[str],
                 dt: float, ticks: int,
                 on_row: Callable[[int, Mapping[str, Output | None]], None] | None = None,
                 counters: dict[str, Any] | None = None, cmd_timeout: int = 5,
                 sleeps: Mapping[int, float] | None = None):
        self.plant = plant
        self.recorder = recorder
        self.bus = bus
        self.ids = list(ids)
        self.dt = dt
        self.ticks = ticks
        self.cmd_timeout = cmd_timeout  # ticks ([sim] cmd_timeout_ticks): see watchdog()
        # tick → seconds the host sleeps before it begins that tick (``stall plant`` faults, in
        # the plant process; the simulator passes none: a lockstep record does not change)
        self.sleeps = dict(sleeps or {})
        self.on_row = on_row  # after row k is recorded (progress, monitors)
        self.expected: set[str] = set(self.ids)
        self.finished = False  # the last tick is recorded
        self.halted = False  # the host stopped the run: nothing more is recorded
        self.k = 0
        self.began_at = time.monotonic()
        self.got: set[str] = set()
        self.outs: dict[str, Output | None] = dict.fromkeys(self.ids)
        self._prev_outs: dict[str, Output | None] = {}  # tick k−1's
        self._early: dict[str, Message] = {}  # robot → its first command of tick k+1
        # the host's counters when given (the plant process publishes them), with these keys
        self.counters: dict[str, Any] = counters if counters is not None else {}
        for key, value in (("ticks", 0), ("received", 0), ("dropped_stale", 0),
                           # robot → ticks recorded without its command (its process gone), and
                           # the first such tick of its latest loss
                           ("absent_ticks_by_robot", dict.fromkeys(self.ids, 0)),
                           ("lost_at_tick", {}),
                           # robot → second commands of a tick that differ from the first (kept)
                           ("conflicts", {}),
                           # ticks a robot was stopped by the cmd_vel watchdog (held commands)
                           ("watchdog_stops", 0), ("watchdog_stops_by_robot", {})):
            self.counters.setdefault(key, value)

    def subscribe(self) -> None:
        for rid in self.ids:
            self.bus.subscribe(cmd_topic(rid), self.on_cmd)

    # -- ticks -----------------------------------------------------------------------------------

    def begin(self, k: int) -> None:
        """Start tick k: disturbances, then the clock and every pose of tick k."""
        if k in self.sleeps:
            time.sleep(self.sleeps[k])
        self.began_at = time.monotonic()
        self.k = k
        self.got = set()
        self._prev_outs, self.outs = self.outs, dict.fromkeys(self.ids)
        self.plant.disturb(k)
        publish_tick(self.bus, k, k * self.dt, self.plant.poses, self.expected, self.ids)
        if self._early:  # answers that came ahead of this tick (see on_cmd)
            early, self._early = self._early, {}
            for rid, m in early.items():
                if m["k"] == k:
                    self.expected.add(rid)
                    self.got.add(rid)
                    self.outs[rid] = Output(m["u"], NO_ESTIMATE, m["diag"])

    def on_cmd(self, topic: Topic, m: Message) -> None:
        """A robot's command (the bus has checked it is a valid cmd of the robot it names)."""
        rid, k = m["id"], m["k"]
        self.counters["received"] += 1
        if k == self.k and rid not in self.got and not (self.halted or self.finished):
            self.expected.add(rid)  # the awaited answer (the other cases follow)
            self.got.add(rid)
            self.outs[rid] = Output(m["u"], NO_ESTIMATE, m["diag"])
            self.finish()
            return
        if k == self.k + 1 and not (self.halted or self.finished):
            # a command of the next tick: only a robot answering a forged pose sends it (the
            # genuine pose k+1 is published after every command of k). Kept, the first, for
            # tick k+1 — dropping it would leave the plant waiting at k+1 for an answer the
            # robot has already given (a deadlock); the forgery is counted by the robot
            first = self._early.get(rid)
            if first is None:
                self._early[rid] = m
            else:
                if (tuple(first["u"]), first["diag"]) != (tuple(m["u"]), m["diag"]):
                    c = self.counters["conflicts"]
                    c[rid] = c.get(rid, 0) + 1
                self.counters["dropped_stale"] += 1
            return
        # late, a duplicate, or after the end. The first command of this tick or of the one
        # before (a forgery may come late):
        first = (self.outs if k == self.k else
                 self._prev_outs if k == self.k - 1 else {}).get(rid)
        if first is not None and (tuple(first.cmd), first.diag) != (tuple(m["u"]), m["diag"]):
            c = self.counters["conflicts"]  # a different second command: a forgery
            c[rid] = c.get(rid, 0) + 1
        self.counters["dropped_stale"] += 1

    def robot_gone(self, rid: str) -> None:
        """``rid``'s process is gone: no longer waited for, driven with (0, 0)."""
        if rid in self.expected:
            self.expected.discard(rid)
            # the first tick recorded without it
            self.counters["lost_at_tick"][rid] = self.k + 1 if rid in self.got else self.k
        self.plant.set_command(rid, 0.0, 0.0)
        self.finish()

    def waiting_for(self) -> list[str]:
        return sorted(self.expected - self.got)

    def stalled(self, timeout: float, now: float | None = None) -> bool:
        """Has the tick in progress waited longer than ``timeout`` s (0: never)?"""
        if not timeout or self.finished:
            return False
        return (time.monotonic() if now is None else now) - self.began_at > timeout

    def finish(self) -> None:
        """Record and integrate every tick whose expected commands are all in; begin the next."""
        while not (self.finished or self.halted) and self.expected <= self.got:
            k = self.k
            outs, stopped = watchdog(self.outs, self.cmd_timeout, self.counters)
            self.recorder.write(k, self.plant.poses, outs)
            self.counters["ticks"] = k + 1
            absent = self.counters["absent_ticks_by_robot"]
            for rid, out in outs.items():
                if out is None:
                    absent[rid] += 1
            if self.on_row is not None:
                self.on_row(k, outs)
            if k == self.ticks:
                self.finished = True
                return
            apply_commands(self.plant, outs, self.expected, stopped)
            self.plant.advance()
            self.begin(k + 1)

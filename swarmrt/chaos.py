"""The seeded schedule of ``chaos`` faults: random crashes (and restarts) of robot processes.

A ``chaos`` fault (:class:`swarmrt.faults.ChaosFault`) is expanded, before the run, into plain
``crash`` faults (:class:`swarmrt.faults.CrashFault`) — a fixed list of (time, victim) pairs.
The expansion is a pure function of the topology: the same seed gives the same crash times and
the same victims in every process and every run (the supervisor orders them, ``swarmrt up``
counts the warm spares it needs from them).

Times (simulation seconds, in [start, end); ``end`` omitted = the run's duration), with
``T`` = the mean interval (``every``, or 60 / ``rate``):

- ``mode = "poisson"``: a Poisson process — intervals are exponential with mean T, drawn from
  the stream ``rng_for(seed, "chaos", n, "times")``;
- ``mode = "periodic"``: crash i (i = 1, 2, …) at start + i·T + U(−jitter, +jitter), for every
  i with start + i·T < end (kept only if the jittered time is also in [start, end)).

Victims: drawn uniformly, one per crash, from the pool — ``robots = "*"`` is every follower in
file order (plus the leader when ``leader = true``), or the listed robots — from the separate
stream ``rng_for(seed, "chaos", n, "victims")``, so that changing the pool does not move the
times. With ``restart = false`` a victim leaves the pool (a robot dies once); the schedule ends
when the pool is empty. ``n`` is the position of the fault among the topology's chaos faults.

What is deterministic is the schedule, not the tick at which a crash lands: the supervisor
orders a crash when it sees the plant's clock pass ``at`` (in lockstep the first clock tick at or
after ``at`` that reaches it, and the kill then takes a few ms of wall time during which the
lockstep swarm may advance a few ticks), so the exact tick varies from run to run. A crash
that falls due while its victim is still down (killed, not yet restarted) waits until the
victim is back.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from swarmrt.faults import ChaosFault, CrashFault, rng_for

if TYPE_CHECKING:
    from swarmrt.topology import Topology


def chaos_pool(f: ChaosFault, topology: Topology) -> list[str]:
    """The robots ``f`` may crash, in file order."""
    if f.robots == "*":
        return [r for r in topology.robot_ids if f.leader or r != topology.leader_id]
    return [r for r in topology.robot_ids if r in f.robots]


def chaos_times(f: ChaosFault, seed: int, n: int, duration: float) -> list[float]:
    """The crash times of the n-th chaos fault [s of simulation time], ascending."""
    start = f.start
    end = duration if f.end is None else min(f.end, duration)
    rng = rng_for(seed, "chaos", n, "times")
    interval = f.interval
    out: list[float] = []
    if f.mode == "poisson":
        t = start
        while True:
            t += float(rng.exponential(interval))
            if t >= end:
                return out
            out.append(t)
    i = 1
    while start + i * interval < end:
        t = start + i * interval + (float(rng.uniform(-f.jitter, f.jitter)) if f.jitter else 0.0)
        if start <= t < end:
            out.append(t)
        i += 1
    return out


def expand_chaos(f: ChaosFault, topology: Topology, n: int) -> list[CrashFault]:
    """The n-th chaos fault of ``topology`` as crash faults (time order)."""
    pool = chaos_pool(f, topology)
    rng = rng_for(topology.sim.seed, "chaos", n, "victims")
    out: list[CrashFault] = []
    for t in chaos_times(f, topology.sim.seed, n, topology.sim.duration):
        if not pool:
            break
        victim = pool[int(rng.integers(len(pool)))]
        if not f.restart:
            pool.remove(victim)
        out.append(CrashFault(kind="crash", robot=victim, at=t, restart=f.restart,
                              restart_after=f.restart_after))
    return out


def crash_schedule(topology: Topology) -> list[CrashFault]:
    """Every crash of the run: the ``crash`` faults and the expanded ``chaos`` faults, in time
    order (ties: file order, crash faults before chaos)."""
    crashes = [f for f in topology.faults if isinstance(f, CrashFault)]
    chaos = [f for f in topology.faults if isinstance(f, ChaosFault)]
    for n, f in enumerate(chaos):
        crashes += expand_chaos(f, topology, n)
    return sorted(crashes, key=lambda c: c.at)

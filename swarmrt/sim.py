"""The in-process simulator: the lockstep tick protocol of ``swarmrt up``, on an in-memory bus.

The plant is :class:`~swarmrt.tick.plant.PlantTicker` and every robot a
:class:`~swarmrt.tick.robot.RobotTicker` around its :class:`~swarmrt.node.RobotNode` — the very
code of the plant and robot processes; only the bus differs (:class:`~swarmrt.bus.MemoryBus`
here, Zenoh there), so both give the same record byte for byte. One tick k:

1. the plant publishes every pose of tick k (after the disturbances due at k);
2. each robot steps once every in-neighbour's message of tick k−1 has arrived, and publishes its
   estimate (for its out-neighbours at k+1) and its command;
3. once every command is in, the plant records row k, integrates, and begins tick k+1.

Faults: network faults go through :class:`~swarmrt.linkfault.FaultyLinks` (the nodes' link filter,
built from ``topology.faults`` unless a ``link_filter`` is passed), pose disturbances through
:meth:`~swarmrt.plant.Plant.disturb` at the start of each tick; ``crash`` faults need processes
(``swarmrt up``) and are refused here; ``stall`` faults of a robot are the tick protocol's
(:mod:`swarmrt.tick.robot`: the same as in ``up --clock lockstep``), a stall of the plant
changes nothing in a lockstep record. ``summary.json["faults"]`` has the counters.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmrt.agent import Output, make_agent
from swarmrt.bus import MemoryBus
from swarmrt.control.kinematics import Pose
from swarmrt.faults import PROCESS_KINDS, stall_windows
from swarmrt.linkfault import FaultyLinks, fault_summary, link_counters
from swarmrt.node import LinkFilter, RobotNode
from swarmrt.plant import Plant
from swarmrt.recorder import Recorder, diag_keys_by_robot
from swarmrt.run import SUMMARY, build_summary, write_json_atomic, write_run_start
from swarmrt.tick.plant import PlantTicker
from swarmrt.tick.robot import RobotTicker
from swarmrt.topology import Topology

Progress = Callable[[int, int], None]
#: ``on_tick(k, t, poses, outputs)`` after row k is recorded (the monitor's hook); the mappings
#: are only valid during the call, and the callback must not change them
OnTick = Callable[[int, float, Mapping[str, Pose], Mapping[str, Output]], None]


@dataclass
class SimResult:
    run_dir: Path
    summary: dict[str, Any]


def run_sim(
    topology: Topology,
    run_dir: Path,
    *,
    topology_path: str | Path | None = None,
    link_filter: LinkFilter | None = None,
    progress: Progress | None = None,
    base_dir: Path | None = None,
    on_tick: OnTick | None = None,
) -> SimResult:
    """Simulate ``topology`` in this process and write ``timeseries.csv`` + ``summary.json``."""
    crash = [f for f in topology.faults if f.kind in PROCESS_KINDS]
    if crash:
        raise ValueError(f"{crash[0].kind} faults stop and start robot processes: run them with "
                         "`swarmrt up` (the in-process simulator has no processes)")
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_run_start(run_dir, topology, topology_path, mode="sim", clock="lockstep")
    ids = topology.robot_ids
    links: FaultyLinks | None = None
    if link_filter is None:
        links = FaultyLinks(topology)
        link_filter = links
        nbrs = links.in_neighbours()
    else:
        nbrs = topology.in_neighbours()
    bus = MemoryBus()
    nodes = {
        r.id: RobotNode(make_agent(r, topology, base_dir), r.id, nbrs[r.id], link_filter)
        for r in topology.robots
    }
    plant = Plant(topology)
    recorder = Recorder(run_dir, topology, diag_keys_by_robot(topology, base_dir))
    dt, ticks = topology.sim.dt, topology.ticks
    on_row = _row_hook(bus, plant, dt, ticks, progress, on_tick)
    ticker = PlantTicker(plant, recorder, bus, ids, dt, ticks, on_row=on_row,
                         cmd_timeout=topology.sim.cmd_timeout_ticks)
    robots = [RobotTicker(nodes[rid], bus, "lockstep", stalls=stall_windows(topology, rid))
              for rid in ids]
    ticker.subscribe()
    for r in robots:
        r.subscribe()
    t0 = time.perf_counter()
    try:
        ticker.begin(0)
        bus.run()
    finally:
        recorder.close()
    wall = time.perf_counter() - t0
    if not ticker.finished:  # the protocol itself is broken: never a silent short record
        raise RuntimeError(f"sim: the run stopped at tick {ticker.k}, waiting for "
                           f"{', '.join(ticker.waiting_for())}")
    faults = fault_summary(topology, link_counters(nodes.values()), links,
                           disturbances=plant.applied)
    summary = build_summary(
        run_dir, topology, topology_path, mode="sim", clock="lockstep", wall_time_s=wall,
        extra={"faults": faults},
    )
    write_json_atomic(run_dir / SUMMARY, summary)
    return SimResult(run_dir=run_dir, summary=summary)


def _row_hook(bus: MemoryBus, plant: Plant, dt: float, ticks: int, progress: Progress | None,
              on_tick: OnTick | None):
    """The plant's ``on_row`` for progress and the monitor (None when neither is asked for).
    The monitor also sees each robot's published estimate, taken from the bus as it goes by."""
    if progress is None and on_tick is None:
        return None
    every = max(1, ticks // 200)
    estimates: dict[str, Any] = {}
    if on_tick is not None:
        def tap(topic, msg) -> None:
            if topic[0] == "estimate":
                estimates[msg["id"]] = msg["z"]
        bus.tap = tap

    def on_row(k: int, outs: Mapping[str, Output | None]) -> None:
        if on_tick is not None:
            full = {rid: Output(cmd=o.cmd, publish=estimates.get(rid, o.publish), diag=o.diag)
                    for rid, o in outs.items() if o is not None}
            on_tick(k, k * dt, plant.poses, full)
        if progress is not None and (k % every == 0 or k == ticks):
            progress(k, ticks)

    return on_row

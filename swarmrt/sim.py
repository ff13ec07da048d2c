"""The in-process simulator: the lockstep protocol of ``swarmrt up`` executed with direct calls.

Every robot's agent runs inside a :class:`~swarmrt.node.RobotNode`, exactly as in a robot
process; the plant is :class:`~swarmrt.plant.Plant`, exactly as in the plant process; only the
bus differs (here, a loop hands each published message to the nodes that subscribe to it).
One tick k:

1. every node steps on its pose at k and the messages delivered to it (published at k−1);
2. the recorder writes row k;
3. every published message goes to the publisher's out-neighbours (arrival for tick k+1);
4. the plant integrates the commands of tick k (not after the last tick).

Faults: network faults go through :class:`~swarmrt.linkfault.FaultyLinks` (the nodes' link filter,
built from ``topology.faults`` unless a ``link_filter`` is passed), pose disturbances through
:meth:`~swarmrt.plant.Plant.disturb` at the start of each tick; ``crash`` faults need processes
(``swarmrt up``) and are refused here. ``summary.json["faults"]`` has the counters.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from swarmrt.agent import AgentError, Output, make_agent
from swarmrt.control.graph import out_neighbours
from swarmrt.control.kinematics import Pose
from swarmrt.faults import PROCESS_KINDS
from swarmrt.linkfault import FaultyLinks, fault_summary, link_counters
from swarmrt.node import LinkFilter, RobotNode
from swarmrt.plant import Plant
from swarmrt.recorder import Recorder, diag_keys_by_robot
from swarmrt.run import SUMMARY, build_summary, write_json_atomic, write_run_start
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
        nbrs, outs = links.in_neighbours(), links.out_neighbours()
    else:
        nbrs = topology.in_neighbours()
        outs = out_neighbours(topology.effective_edges(), ids)
    nodes = {
        r.id: RobotNode(make_agent(r, topology, base_dir), r.id, nbrs[r.id], link_filter)
        for r in topology.robots
    }
    plant = Plant(topology)
    recorder = Recorder(run_dir, topology, diag_keys_by_robot(topology, base_dir))
    dt = topology.sim.dt
    ticks = topology.ticks
    t0 = time.perf_counter()
    try:
        for rid in ids:
            try:
                msg = nodes[rid].agent.initial_message(plant.poses[rid])
            except Exception as exc:  # the user's agent: name it (up names it too)
                raise AgentError(rid, -1, exc) from exc
            for dst in outs[rid]:
                nodes[dst].receive(rid, -1, msg)
        every = max(1, ticks // 200)
        for k in range(ticks + 1):
            t = k * dt
            plant.disturb(k)
            step_out: dict[str, Output] = {}
            for rid in ids:
                try:
                    step_out[rid] = nodes[rid].step(k, t, plant.poses[rid])
                except Exception as exc:
                    raise AgentError(rid, k, exc) from exc
            recorder.write(k, plant.poses, step_out)
            if on_tick is not None:
                on_tick(k, t, plant.poses, step_out)
            for rid in ids:
                pub = step_out[rid].publish
                for dst in outs[rid]:
                    nodes[dst].receive(rid, k, pub)
            if k < ticks:
                for rid in ids:
                    v, w = step_out[rid].cmd
                    plant.set_command(rid, v, w)
                plant.advance()
            if progress is not None and (k % every == 0 or k == ticks):
                progress(k, ticks)
    finally:
        recorder.close()
    wall = time.perf_counter() - t0
    faults = fault_summary(topology, link_counters(nodes.values()), links,
                           disturbances=plant.applied)
    summary = build_summary(
        run_dir, topology, topology_path, mode="sim", clock="lockstep", wall_time_s=wall,
        extra={"faults": faults},
    )
    write_json_atomic(run_dir / SUMMARY, summary)
    return SimResult(run_dir=run_dir, summary=summary)

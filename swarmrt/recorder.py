"""The run's time series: one CSV row per tick, appended as the run goes.

File ``timeseries.csv`` (UTF-8, comma-separated, header row, floats in shortest round-trip form so
that a value read back is bit-identical to the one written; ``nan`` where a value is unknown,
e.g. while a robot process is down). Columns:

* ``k`` tick, ``t`` simulation time [s];
* ``ref.x, ref.y, ref.theta, ref.v, ref.omega`` — the reference robot R_r at tick k;
* per robot ``<id>.x, <id>.y, <id>.theta`` — true pose at k [m, m, rad unwrapped];
  ``<id>.v, <id>.omega`` — the command it chose at k [m/s, rad/s];
  then its agent's diagnostics, ``<id>.<key>`` for each of the agent's ``diag_keys``
  (followers: ``est_x … est_omega`` = its estimate of the leader at k, ``guard`` = 1 when the
  1/Ω guard acted, ``sat`` = 1 when a command limit (``follower.v_max, omega_max``) acted; the
  leader: ``S``, its sliding variable).

The file is flushed at least once a second, so a run killed at any moment leaves a readable
prefix (the last line may be partial; :func:`swarmrt.metrics.load_timeseries` drops it).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

from swarmrt.agent import Output, agent_diag_keys
from swarmrt.control.kinematics import Pose
from swarmrt.reference import ReferenceRobot, rates_from_spec
from swarmrt.topology import Topology

TIMESERIES = "timeseries.csv"
POSE_FIELDS = ("x", "y", "theta", "v", "omega")


def diag_keys_by_robot(topology: Topology,
                       base_dir: Path | None = None) -> dict[str, tuple[str, ...]]:
    return {r.id: agent_diag_keys(r, topology, base_dir) for r in topology.robots}


def columns(topology: Topology, diag_keys: Mapping[str, Sequence[str]]) -> list[str]:
    cols = ["k", "t", "ref.x", "ref.y", "ref.theta", "ref.v", "ref.omega"]
    for rid in topology.robot_ids:
        cols += [f"{rid}.{f}" for f in POSE_FIELDS]
        cols += [f"{rid}.{d}" for d in diag_keys[rid]]
    return cols


def _fmt(x: float) -> str:
    # repr of a float is its shortest round-trip form, and "nan", "inf", "-inf" as they are
    return repr(x) if type(x) is float else repr(float(x))


class Recorder:
    """Append rows to ``<run_dir>/timeseries.csv``; flushes at least every ``flush_s`` seconds."""

    def __init__(
        self,
        run_dir: Path,
        topology: Topology,
        diag_keys: Mapping[str, Sequence[str]],
        flush_s: float = 0.5,
    ):
        self.path = Path(run_dir) / TIMESERIES
        self._ids = topology.robot_ids
        self._diag = {rid: tuple(diag_keys[rid]) for rid in self._ids}
        # per robot: its id, its diag keys, a nan per key (the default of a key the agent did
        # not report) and the nan tail of a row without its command (v, ω and every key)
        self._robots = [(rid, keys, (math.nan,) * len(keys), (math.nan,) * (2 + len(keys)))
                        for rid, keys in self._diag.items()]
        ref = topology.reference
        self._ref = ReferenceRobot(
            ref.start, rates_from_spec(ref.model_dump()), topology.sim.dt, topology.sim.integrator
        )
        self._dt = topology.sim.dt
        self._fh = self.path.open("w", encoding="utf-8", newline="\n")
        self._fh.write(",".join(columns(topology, self._diag)) + "\n")
        self._fh.flush()
        self._flush_s = flush_s
        self._last_flush = time.monotonic()
        self.rows = 0

    def write(self, k: int, poses: Mapping[str, Pose],
              outputs: Mapping[str, Output | None]) -> None:
        """Row of tick k. ``outputs[id]`` None (or absent) = that robot did not answer at k."""
        (rx, ry, rth), v_r, w_r = self._ref.state(k)
        vals = [k * self._dt, rx, ry, rth, v_r, w_r]
        for rid, keys, nans, nan_tail in self._robots:
            x, y, th = poses[rid]
            vals += (x, y, th)
            out = outputs.get(rid)
            if out is None:
                vals += nan_tail
                continue
            cmd = out.cmd
            vals += (cmd[0], cmd[1])
            vals += map(out.diag.get, keys, nans)
        try:
            # every value a float (or a subclass, e.g. numpy's float64): formatted in C, one
            # call per row instead of one Python call per value (the row is ~50 values)
            text = ",".join(map(float.__repr__, vals))
        except TypeError:  # an int, a bool, a numpy float32 … among them
            text = ",".join(map(_fmt, vals))
        self._fh.write(f"{k},{text}\n")
        self.rows += 1
        now = time.monotonic()
        if now - self._last_flush >= self._flush_s:
            self._fh.flush()
            self._last_flush = now

    def flush(self) -> None:
        self._fh.flush()

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            self._fh.close()

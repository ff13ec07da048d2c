"""Every Zenoh key expression swarmrt uses, in one place. All are namespaced by run id.

=====================================  =========================================================
``swarmrt/<run>/robot/<id>/estimate``  robot ``id``'s published 5-vector (estimate message)
``swarmrt/<run>/robot/<id>/cmd``       robot ``id``'s (v, ω) command for the plant (cmd message)
``swarmrt/<run>/plant/pose/<id>``      the plant's true pose of robot ``id`` (pose message)
``swarmrt/<run>/clock``                the plant's tick announcements (clock message)
``swarmrt/<run>/event``                supervisor and fault events (event message)
``swarmrt/<run>/stats/<proc>``         per-process counters (stats message)
``swarmrt/<run>/alive/<proc>``         liveliness token of every process (robot ids, ``plant``…)
``swarmrt/<run>/control``              supervisor → all: start/stop orders
``swarmrt/<run>/topology``             queryable: the topology as run (JSON of ``model_dump``)
``swarmrt/<run>/host/<h>/out``         hosts (K > 1 robots per process): host ``h``'s estimates
                                       and commands, one batch message per flush
``swarmrt/<run>/plant/poses/<h>``      hosts: the true poses of host ``h``'s robots (one batch)
=====================================  =========================================================

A robot subscribes to its own pose and to the estimates of its in-neighbours only: a follower
that is not pinned to the leader never subscribes to the leader's keys.
"""

from __future__ import annotations

import re

PREFIX = "swarmrt"
RUN_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


def check_run_id(run_id: str) -> str:
    if not RUN_ID.match(run_id):
        raise ValueError(f"run id {run_id!r}: use 1–64 letters, digits, '_' or '-'")
    return run_id


def root(run: str) -> str:
    return f"{PREFIX}/{run}"


def estimate(run: str, rid: str) -> str:
    return f"{PREFIX}/{run}/robot/{rid}/estimate"


def cmd(run: str, rid: str) -> str:
    return f"{PREFIX}/{run}/robot/{rid}/cmd"


def all_cmds(run: str) -> str:
    return f"{PREFIX}/{run}/robot/*/cmd"


def all_estimates(run: str) -> str:
    return f"{PREFIX}/{run}/robot/*/estimate"


def pose(run: str, rid: str) -> str:
    return f"{PREFIX}/{run}/plant/pose/{rid}"


def all_poses(run: str) -> str:
    return f"{PREFIX}/{run}/plant/pose/*"


def clock(run: str) -> str:
    return f"{PREFIX}/{run}/clock"


def event(run: str) -> str:
    return f"{PREFIX}/{run}/event"


def stats(run: str, proc: str) -> str:
    return f"{PREFIX}/{run}/stats/{proc}"


def all_stats(run: str) -> str:
    return f"{PREFIX}/{run}/stats/*"


def alive(run: str, proc: str) -> str:
    return f"{PREFIX}/{run}/alive/{proc}"


def all_alive(run: str) -> str:
    return f"{PREFIX}/{run}/alive/*"


def lease(run: str, stamp: str) -> str:
    """A launcher's claim on run id ``run`` (a liveliness token; ``swarmrt up``)."""
    return f"{PREFIX}/{run}/lease/{stamp}"


def all_tokens(run: str) -> str:
    """Every liveliness token of run ``run``: its processes' and its launcher's lease."""
    return f"{PREFIX}/{run}/**"


def control(run: str) -> str:
    return f"{PREFIX}/{run}/control"


def topology(run: str) -> str:
    return f"{PREFIX}/{run}/topology"


def host_out(run: str, host: str) -> str:
    return f"{PREFIX}/{run}/host/{host}/out"


def all_host_outs(run: str) -> str:
    return f"{PREFIX}/{run}/host/*/out"


def host_poses(run: str, host: str) -> str:
    return f"{PREFIX}/{run}/plant/poses/{host}"


def host_of(key: str) -> str:
    """The host name of ``…/host/<h>/out``."""
    return key.rsplit("/", 2)[-2]


def last_chunk(key: str) -> str:
    """The id at the end of a key, e.g. ``R2`` of ``…/plant/pose/R2``."""
    return key.rsplit("/", 1)[-1]


def robot_of(key: str) -> str:
    """The robot id of ``…/robot/<id>/<leaf>``."""
    return key.rsplit("/", 2)[-2]

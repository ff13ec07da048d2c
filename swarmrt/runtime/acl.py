"""Zenoh access control for a run: only the run's robots publish on their own keys.

The router enforces it (every message of a client passes the router), ``default_permission =
"deny"``. Subjects are matched by certificate common name (mutual TLS, :mod:`swarmrt.certs`) or by
username (``transport/auth/usrpwd``); zenoh 1.10 also accepts ``interfaces``, ``link_protocols``
and ``zids`` as subject properties, which swarmrt does not use.

What each subject may do (``R`` a robot, ``J`` each in-neighbour of ``R``, keys of
:mod:`swarmrt.keys` under ``swarmrt/<run>/``; ``<run>`` is ``*`` when no run id is given):

=============  ============================================================================
robot ``R``    put ``robot/R/estimate``, ``robot/R/cmd``, ``stats/R``; liveliness token
               ``alive/R``; subscribe to (and be sent) ``plant/pose/R``, ``robot/J/estimate``,
               ``control``; liveliness of ``alive/J``; be told of subscriptions in the run
               (a client publishes only when it knows of a subscriber). Nothing else:
               not another robot's keys, not a non-neighbour's estimate.
plant          put ``plant/**``, ``clock``, ``event``, ``stats/plant``; read the whole run
supervisor     put ``control``, ``event``, ``stats/supervisor``; serve ``topology``; read the run
monitor        read the whole run (subscribe, query ``topology``), publish nothing
ros2           read the whole run, as monitor; put, declare tokens and subscribe only on its
               ROS keys (:func:`swarmrt.ros2.acl_key_exprs`: ``*/<id>/odom/*/*``, …,
               ``*/tf/*/*``, ``*/clock/*/*`` and their ros2dds forms) and ``@ros2_lv/**``,
               and hear others there: the ROS 2 mirror (``swarmrt ros2-mirror``) and ROS 2
               tools given its certificate. Never a put on a swarmrt key.
=============  ============================================================================

A process without a certificate from the run's CA does not get a link at all (TLS); one with a
certificate of another role gets only that role's rights.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal

from swarmrt import keys
from swarmrt.topology import Topology

SubjectKind = Literal["cert_common_names", "usernames"]
BOTH = ["ingress", "egress"]
# message kinds of zenoh 1.10's access control
PUT = "put"
SUB = "declare_subscriber"
TOKEN = "liveliness_token"
LSUB = "declare_liveliness_subscriber"
LQUERY = "liveliness_query"
QUERY = "query"
QUERYABLE = "declare_queryable"
REPLY = "reply"


def _rule(rid: str, messages: Sequence[str], key_exprs: Sequence[str],
          flows: Sequence[str] = ("ingress",)) -> dict[str, Any]:
    return {"id": rid, "messages": list(messages), "flows": list(flows),
            "permission": "allow", "key_exprs": list(dict.fromkeys(key_exprs))}


def access_control(
    robots: Sequence[str],
    in_neighbours: Mapping[str, Sequence[str]] | None = None,
    run_id: str | None = None,
    subject: SubjectKind = "cert_common_names",
) -> dict[str, Any]:
    """The ``access_control`` section for a run of ``robots``.

    in_neighbours: robot → the robots it receives from (default: every other robot).
    run_id: the run the rules are for (None: any run, ``swarmrt/*/…``).
    subject: match processes by certificate common name or by username.
    """
    run = keys.check_run_id(run_id) if run_id is not None else "*"
    nbrs = in_neighbours or {r: [j for j in robots if j != r] for r in robots}
    everything = f"{keys.root(run)}/**"
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def add(name: str, own: list[dict[str, Any]]) -> None:
        rules.extend(own)
        subjects.append({"id": f"s-{name}", subject: [name]})
        policies.append({"id": f"p-{name}", "rules": [r["id"] for r in own],
                         "subjects": [f"s-{name}"]})

    for r in robots:
        hears = [keys.pose(run, r), keys.control(run),
                 *(keys.estimate(run, j) for j in nbrs.get(r, ()))]
        lively = [keys.alive(run, j) for j in nbrs.get(r, ())]
        says = [keys.estimate(run, r), keys.cmd(run, r), keys.stats(run, r)]
        add(r, [
            _rule(f"{r}-put", [PUT], says),
            # a client publishes only once told that someone subscribes (write-side
            # filtering); subscriptions are declared with wildcards (robot/*/cmd, stats/*, **)
            # and a rule must include the declared key expression: being told is harmless
            _rule(f"{r}-told", [SUB, LSUB], [everything], ["egress"]),
            _rule(f"{r}-token", [TOKEN], [keys.alive(run, r)]),
            _rule(f"{r}-sub", [SUB], hears),
            _rule(f"{r}-hear", [PUT], hears, ["egress"]),
            _rule(f"{r}-lsub", [LSUB, LQUERY], lively or [keys.alive(run, r)]),
            _rule(f"{r}-lhear", [TOKEN, REPLY], lively or [keys.alive(run, r)], ["egress"]),
        ])
    read_all = [
        ("sub", [SUB, LSUB, LQUERY, QUERY], ["ingress"]),
        ("hear", [PUT, TOKEN, REPLY, SUB, LSUB, QUERYABLE, QUERY], ["egress"]),
    ]
    services = {
        "plant": [f"{keys.root(run)}/plant/**", keys.clock(run), keys.event(run),
                  keys.stats(run, "plant")],
        "supervisor": [keys.control(run), keys.event(run), keys.stats(run, "supervisor")],
        "monitor": [],
    }
    for name, puts in services.items():
        own = [_rule(f"{name}-{tag}", msgs, [everything], flows) for tag, msgs, flows in read_all]
        if puts:
            own.append(_rule(f"{name}-put", [PUT], puts))
            own.append(_rule(f"{name}-token", [TOKEN], [keys.alive(run, name)]))
        if name == "supervisor":
            own.append(_rule(f"{name}-serve", [QUERYABLE, REPLY], [keys.topology(run)], BOTH))
        add(name, own)
    from swarmrt.ros2 import GRAPH_KEYS, acl_key_exprs

    ros = [*acl_key_exprs(robots), GRAPH_KEYS]
    add("ros2", [
        *(_rule(f"ros2-{tag}", msgs, [everything], flows) for tag, msgs, flows in read_all),
        _rule("ros2-ros-put", [PUT, TOKEN, SUB, LSUB, LQUERY], ros),
        _rule("ros2-ros-hear", [PUT, TOKEN, SUB, LSUB, REPLY], ros, ["egress"]),
    ])
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def run_access_control(
    topology: Topology, run_id: str | None = None, subject: SubjectKind = "cert_common_names"
) -> dict[str, Any]:
    """:func:`access_control` for ``topology``: each robot hears its potential in-neighbours
    (every link of ``[graph] edges``, of ``[graph.sets]`` and of topology switches)."""
    from swarmrt.control import graph as graphs
    from swarmrt.faults import potential_edges

    nbrs = graphs.in_neighbours(potential_edges(topology), topology.robot_ids)
    return access_control(topology.robot_ids, nbrs, run_id, subject)


def write_access_control(path: Path, section: Mapping[str, Any]) -> Path:
    """Write ``section`` as a JSON5 file (plain JSON is JSON5) for ``--access-control``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(section, indent=1) + "\n")
    return path

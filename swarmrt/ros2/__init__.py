"""ROS 2 over Zenoh: the swarm's messages as ROS 2 types (:mod:`swarmrt.ros2.messages`), the
rmw_zenoh wire conventions (:mod:`swarmrt.ros2.wire`), a read-only mirror of a running swarm
(:mod:`swarmrt.ros2.mirror`) and a plant that drives robots through ``cmd_vel`` / ``odom``
(:mod:`swarmrt.ros2.plant`). See README section "ROS 2".

This module stays light (no rosbags import): the access control (:mod:`swarmrt.runtime.acl`)
takes the mirror's key expressions from here."""

from __future__ import annotations

from collections.abc import Sequence

ROBOT_TOPICS = ("odom", "cmd_vel", "leader_estimate")  # /<id>/<leaf>
GLOBAL_TOPICS = ("tf", "clock")  # /<leaf>
GRAPH_KEYS = "@ros2_lv/**"  # rmw_zenoh's liveliness tokens (swarmrt.ros2.wire.ADMIN_SPACE)


def acl_key_exprs(robots: Sequence[str]) -> list[str]:
    """Every key the mirror may put on, in both key styles and for any domain, type and hash:
    ``*/<id>/<leaf>/*/*`` (rmw_zenoh: domain/topic/type/hash) and ``<id>/<leaf>`` (ros2dds)."""
    topics = [f"{r}/{leaf}" for r in robots for leaf in ROBOT_TOPICS] + list(GLOBAL_TOPICS)
    return [f"*/{t}/*/*" for t in topics] + topics

"""ROS 2 over Zenoh: the swarm's messages as ROS 2 types (:mod:`swarmrt.ros2.messages`), the
rmw_zenoh wire conventions (:mod:`swarmrt.ros2.wire`), a read-only mirror of a running swarm
(:mod:`swarmrt.ros2.mirror`) and a plant that drives robots through ``cmd_vel`` / ``odom``
(:mod:`swarmrt.ros2.plant`). See README section "ROS 2"."""

# An override of compose.yaml: R3 alone on the network `lossy`, a Zenoh client of the router's
# UDP endpoint — so that loss made inside R3's network namespace (nftables, as
# tests/test_docker.py does: `numgen random mod 100 < 30 drop` on its eth0 input) is loss of
# messages, not latency (Zenoh does not retransmit on UDP). Run it in real time (lockstep waits
# for every message and would stall at the first lost one):
#   SWARMRT_CLOCK=realtime docker compose -f docker/compose.yaml -f docker/compose.lossy.yaml up
# The router's 10 s lease keeps R3's session through lost keep-alives. R3 may miss the stop order
# (30 % of its input is lost): `docker compose … stop robot-r3` then ends it, and its final
# counters still leave (only its input is impaired); the router waits for it (--until-run-end).
services:
  router:
    networks: [default, lossy]
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--listen", "udp/0.0.0.0:7447",
              "--lease-ms", "10000", "--until-run-end", "${SWARMRT_RUN_ID:-triangle}"]

  robot-r3:
    networks: [lossy]
    command: ["agent", "topologies/triangle.toml", "--robot", "R3",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "udp/router:7447"]

networks:
  lossy:
    internal: true

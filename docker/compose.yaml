# The triangle scenario (topologies/triangle.toml) as one container per role on a compose network:
#   docker/build.sh                                       # or: docker compose -f … build
#   docker compose -f docker/compose.yaml up              # (Debian 12: docker-compose -f …)
#   docker compose -f docker/compose.yaml run --rm --no-deps --entrypoint cat plant /runs/triangle/summary.json
#   docker compose -f docker/compose.yaml down -v
# The run ends by itself and every container with it: robots on the supervisor's stop order,
# plant and supervisor when the run is over and the summary is written, and the router
# (--until-run-end) once no process of the run is left — so `up` returns with no abort flag.
# The run folder (timeseries.csv, summary.json) is the volume `runs`, shared by plant and supervisor.
#
# Environment: SWARMRT_RUN_ID (default "triangle") namespaces every key and names the run
# folder; SWARMRT_DURATION (default 60, the scenario's own) and SWARMRT_CLOCK (lockstep or
# realtime) go to every role alike.
#
# The router listens on tcp/0.0.0.0:7447: inside its container that is the container's own
# interface on the project's network `default` (the one place in swarmrt where a non-loopback bind is
# right: the other containers must reach it). No port is published on the host (`ports:` absent).
# Every other service is a Zenoh client of tcp/router:7447 and listens on nothing.
# compose.two-hosts.yaml: the same swarm as two "hosts", a router each; compose.lossy.yaml (an
# override of this file): R3 on a network of its own, over UDP, for loss injected in its namespace.

x-swarmrt: &swarmrt
  image: swarmrt:0.1.0
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: "no"
  environment:
    RUST_LOG: error

services:
  router:
    <<: *swarmrt
    command: ["router", "--listen", "tcp/0.0.0.0:7447",
              "--until-run-end", "${SWARMRT_RUN_ID:-triangle}"]

  supervisor:
    <<: *swarmrt
    depends_on: [router]
    volumes: ["runs:/runs"]
    command: ["supervisor", "topologies/triangle.toml", "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router:7447", "--run-dir", "/runs/${SWARMRT_RUN_ID:-triangle}"]

  plant:
    <<: *swarmrt
    depends_on: [router, supervisor]
    volumes: ["runs:/runs"]
    command: ["plant", "topologies/triangle.toml", "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router:7447", "--run-dir", "/runs/${SWARMRT_RUN_ID:-triangle}",
              "--start-timeout", "120"]

  robot-r0:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R0",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router:7447"]

  robot-r1:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R1",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router:7447"]

  robot-r2:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R2",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router:7447"]

  robot-r3:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R3",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router:7447"]

# internal: the swarm needs nothing beyond its own containers (no route out of the network)
networks:
  default:
    internal: true

volumes:
  runs: {}

# The triangle scenario (topologies/triangle.toml) as one container per role on a compose network:
#   docker compose -f docker/compose.yaml up --build --abort-on-container-failure
# The run folder (timeseries.csv, summary.json) is the volume `runs`, shared by plant and supervisor:
#   docker compose -f docker/compose.yaml run --rm --entrypoint ls plant /runs/triangle
# SWARMRT_RUN_ID (default "triangle") namespaces every key and names the run folder.
#
# The router listens on tcp/0.0.0.0:7447: inside its container that is the container's own
# interface on the compose network `swarm` (the one place in swarmrt where a non-loopback bind is
# right: the other containers must reach it). No port is published on the host (`ports:` absent).
# Every other service is a Zenoh client of tcp/router:7447 and listens on nothing.

x-swarmrt: &swarmrt
  image: swarmrt:0.1.0
  build:
    context: ..
    dockerfile: docker/Dockerfile
  networks: [swarm]
  restart: "no"
  environment:
    RUST_LOG: error

services:
  router:
    <<: *swarmrt
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]

  supervisor:
    <<: *swarmrt
    depends_on: [router]
    volumes: ["runs:/runs"]
    command: ["supervisor", "topologies/triangle.toml", "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--connect", "tcp/router:7447", "--run-dir", "/runs/${SWARMRT_RUN_ID:-triangle}"]

  plant:
    <<: *swarmrt
    depends_on: [router, supervisor]
    volumes: ["runs:/runs"]
    command: ["plant", "topologies/triangle.toml", "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--connect", "tcp/router:7447", "--run-dir", "/runs/${SWARMRT_RUN_ID:-triangle}",
              "--start-timeout", "120"]

  robot-r0:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R0",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}", "--connect", "tcp/router:7447"]

  robot-r1:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R1",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}", "--connect", "tcp/router:7447"]

  robot-r2:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R2",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}", "--connect", "tcp/router:7447"]

  robot-r3:
    <<: *swarmrt
    depends_on: [router]
    command: ["agent", "topologies/triangle.toml", "--robot", "R3",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}", "--connect", "tcp/router:7447"]

networks:
  swarm: {}

volumes:
  runs: {}

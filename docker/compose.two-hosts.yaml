# The triangle as a deployment across two machines would run it: a Zenoh router per "host",
# the two routers linked, every robot in a container of its own.
#   host-a: router-a, supervisor, plant, robot-r0, robot-r1   (network host-a)
#   host-b: router-b, robot-r2, robot-r3                      (network host-b)
#   wan:    router-a and router-b only; router-b connects to router-a
# Each client reaches only its own host's router; whatever crosses between the hosts goes
# router-b <-> router-a (R1's estimate to R2, R2's and R3's poses and commands, the clock…).
#   docker compose -f docker/compose.two-hosts.yaml up
#   docker compose -f docker/compose.two-hosts.yaml down -v
# Same environment as compose.yaml (SWARMRT_RUN_ID, SWARMRT_DURATION, SWARMRT_CLOCK). In
# lockstep the record is the in-process simulator's, byte for byte (tests/test_docker.py).
# Both routers end with the run (--until-run-end); no port is published on the host.

x-swarmrt: &swarmrt
  image: swarmrt:0.1.0
  build:
    context: ..
    dockerfile: docker/Dockerfile
  restart: "no"
  environment:
    RUST_LOG: error

services:
  router-a:
    <<: *swarmrt
    networks: [host-a, wan]
    command: ["router", "--listen", "tcp/0.0.0.0:7447",
              "--until-run-end", "${SWARMRT_RUN_ID:-triangle}"]

  router-b:
    <<: *swarmrt
    networks: [host-b, wan]
    command: ["router", "--listen", "tcp/0.0.0.0:7447", "--connect", "tcp/router-a:7447",
              "--until-run-end", "${SWARMRT_RUN_ID:-triangle}"]

  supervisor:
    <<: *swarmrt
    networks: [host-a]
    depends_on: [router-a]
    volumes: ["runs:/runs"]
    command: ["supervisor", "topologies/triangle.toml", "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router-a:7447", "--run-dir", "/runs/${SWARMRT_RUN_ID:-triangle}"]

  plant:
    <<: *swarmrt
    networks: [host-a]
    depends_on: [router-a, supervisor]
    volumes: ["runs:/runs"]
    command: ["plant", "topologies/triangle.toml", "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router-a:7447", "--run-dir", "/runs/${SWARMRT_RUN_ID:-triangle}",
              "--start-timeout", "120"]

  robot-r0:
    <<: *swarmrt
    networks: [host-a]
    depends_on: [router-a]
    command: ["agent", "topologies/triangle.toml", "--robot", "R0",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router-a:7447"]

  robot-r1:
    <<: *swarmrt
    networks: [host-a]
    depends_on: [router-a]
    command: ["agent", "topologies/triangle.toml", "--robot", "R1",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router-a:7447"]

  robot-r2:
    <<: *swarmrt
    networks: [host-b]
    depends_on: [router-b]
    command: ["agent", "topologies/triangle.toml", "--robot", "R2",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router-b:7447"]

  robot-r3:
    <<: *swarmrt
    networks: [host-b]
    depends_on: [router-b]
    command: ["agent", "topologies/triangle.toml", "--robot", "R3",
              "--run-id", "${SWARMRT_RUN_ID:-triangle}",
              "--set", "sim.duration=${SWARMRT_DURATION:-60}", "--clock", "${SWARMRT_CLOCK:-lockstep}",
              "--connect", "tcp/router-b:7447"]

# internal: nothing needs a route beyond these containers
networks:
  host-a: {internal: true}
  host-b: {internal: true}
  wan: {internal: true}

volumes:
  runs: {}

# The swarmrt image: every role (router, plant, supervisor, agent, up, sim, certs) is `swarmrt …`.
#   docker build -f docker/Dockerfile -t swarmrt:0.1.0 .        (from the repository root)
FROM python:3.11-slim

ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1 PYTHONUNBUFFERED=1 RUST_LOG=error
WORKDIR /opt/swarmrt
COPY pyproject.toml README.md ./
COPY swarmrt ./swarmrt
COPY agents ./agents
COPY topologies ./topologies
RUN pip install . && swarmrt validate topologies/triangle.toml

ENTRYPOINT ["swarmrt"]
CMD ["--help"]

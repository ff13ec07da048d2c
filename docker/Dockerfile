# The swarmrt image: every role (router, plant, supervisor, agent, up, sim, certs) is `swarmrt …`.
#
#   docker build -f docker/Dockerfile -t swarmrt:0.1.0 .          (from the repository root)
#
# That is all a machine that reaches Docker Hub and PyPI needs. docker/build.sh builds the same
# file where neither is reachable: BASE = a Debian image made with debootstrap from Debian's
# own packages, and docker/wheelhouse/ = wheels built on the host (pip then needs no network).
#
# Slim: the runtime dependencies are docker/requirements.txt — swarmrt's own less matplotlib
# (figures: `swarmrt report`) and rerun-sdk (the monitor), which no container of a swarm needs.
# Run those on your workstation, from the run folder the `runs` volume holds.
ARG BASE=python:3.11-slim

FROM ${BASE} AS build
LABEL org.swarmrt.stage=build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY swarmrt ./swarmrt
COPY agents ./agents
# requirements.txt, and wheelhouse/ when docker/build.sh made one
COPY docker ./docker
RUN python3 -m venv /opt/venv \
 && if [ -d docker/wheelhouse ]; then set -- --no-index --find-links docker/wheelhouse; \
      pkg=swarmrt; else set -- ; pkg=.; fi \
 && /opt/venv/bin/pip install "$@" -r docker/requirements.txt \
 && /opt/venv/bin/pip install "$@" --no-deps "$pkg" \
 && /opt/venv/bin/pip uninstall -y -q pip setuptools

FROM ${BASE}
ENV PATH=/opt/venv/bin:$PATH PYTHONUNBUFFERED=1 RUST_LOG=error
COPY --from=build /opt/venv /opt/venv
WORKDIR /opt/swarmrt
COPY topologies ./topologies
RUN swarmrt validate topologies/triangle.toml

ENTRYPOINT ["swarmrt"]
CMD ["--help"]

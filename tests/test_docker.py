"""docker/: the swarmrt image and the triangle as a compose project.

The Docker engine is not available on this machine, so nothing is built or run here. What is
tested:

* `docker compose -f docker/compose.yaml config` (or Debian's `docker-compose … config`, which
  needs no engine either) accepts the file — skipped, with the reason, when neither is installed;
* always: the compose file's structure — a router, a plant, a supervisor and one service per
  robot of topologies/triangle.toml; every command parses with swarmrt's own command line (the
  argparse parser of each role, reached through the typer app); all clients connect to the
  router's endpoint; plant and supervisor share the run folder on a volume; nothing is published
  on the host;
* always: the Dockerfile's base image, that every path it copies exists and that the
  build-context ignore file keeps them.
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from swarmrt.cli import app
from swarmrt.keys import check_run_id
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
TRIANGLE = ROOT / "topologies" / "triangle.toml"
ROUTER_LISTEN = "tcp/0.0.0.0:7447"  # inside the compose network only; see docker/compose.yaml
ROUTER_CONNECT = "tcp/router:7447"


def _compose_command() -> tuple[list[str] | None, str]:
    """The compose client to use and, when there is none, why."""
    reasons = []
    if shutil.which("docker"):
        r = subprocess.run(["docker", "compose", "version"], capture_output=True, text=True)
        if r.returncode == 0:
            return ["docker", "compose"], ""
        first = (r.stderr or r.stdout).strip().splitlines()[0]
        reasons.append(f"`docker compose version`: {first}")
    else:
        reasons.append("no docker client")
    if shutil.which("docker-compose"):
        return ["docker-compose"], ""
    reasons.append("no docker-compose (Debian: apt-get install docker-compose)")
    return None, "; ".join(reasons)


def _substitute(text: str) -> str:
    """Compose's ${VAR:-default} with every variable unset (what `config` does here)."""
    return re.sub(r"\$\{[A-Za-z_][A-Za-z0-9_]*:-([^}]*)\}", r"\1", text)


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load(_substitute(COMPOSE.read_text()))


class _Parsed(Exception):
    def __init__(self, prog: str, ns: argparse.Namespace):
        self.prog, self.ns = prog, ns


def _parse_cli(argv: list[str], monkeypatch) -> tuple[str, argparse.Namespace]:
    """Run `swarmrt ARGV` up to its argument parsing (nothing starts) and return what it parsed."""
    original = argparse.ArgumentParser.parse_args

    def capture(self, args=None, namespace=None):
        ns = original(self, args, namespace)
        raise _Parsed(self.prog, ns)

    with monkeypatch.context() as m:
        m.setattr(argparse.ArgumentParser, "parse_args", capture)
        result = CliRunner().invoke(app, argv)
    exc = result.exception
    assert isinstance(exc, _Parsed), f"`swarmrt {' '.join(argv)}` did not parse: {result.output}"
    return exc.prog, exc.ns


def test_compose_config_accepts_the_file():
    cmd, why = _compose_command()
    if cmd is None:
        pytest.skip(f"no compose client to run `config` with: {why}")
    r = subprocess.run([*cmd, "-f", str(COMPOSE), "config"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    resolved = yaml.safe_load(r.stdout)
    robots = {f"robot-{i.lower()}" for i in load_topology(TRIANGLE).robot_ids}
    assert set(resolved["services"]) == {"router", "plant", "supervisor", *robots}
    assert resolved["services"]["plant"]["command"][3] == "triangle"  # ${SWARMRT_RUN_ID:-triangle}


def test_compose_services_match_the_topology_and_the_cli(compose, monkeypatch):
    topo = load_topology(TRIANGLE)
    services = compose["services"]
    robots = {f"robot-{rid.lower()}": rid for rid in topo.robot_ids}
    assert set(services) == {"router", "plant", "supervisor", *robots}
    run_dirs = {}
    for name, svc in services.items():
        assert "ports" not in svc, f"{name} publishes a port on the host"
        assert svc["image"] == "swarmrt:0.1.0" and svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert svc["networks"] == ["swarm"]
        prog, ns = _parse_cli(svc["command"], monkeypatch)
        role = name if name in ("router", "plant", "supervisor") else "agent"
        assert prog == f"swarmrt {role}", (name, prog)
        if role == "router":
            assert ns.listen == [ROUTER_LISTEN] and ns.zmode == "router"
            continue
        assert ns.connect == [ROUTER_CONNECT] and ns.zmode == "client", name
        assert (ROOT / ns.topology).resolve() == TRIANGLE  # WORKDIR /opt/swarmrt holds topologies/
        check_run_id(ns.run_id)
        assert ns.run_id == "triangle"
        if role == "agent":
            assert ns.robot == robots[name]
        else:
            run_dirs[name] = ns.run_dir
            volume = next(v for v in svc["volumes"] if v.split(":")[1] == "/runs")
            assert volume.split(":")[0] in compose["volumes"]
            assert str(ns.run_dir).startswith("/runs/")
        assert "router" in svc["depends_on"]
    assert run_dirs["plant"] == run_dirs["supervisor"]  # one run folder, on the shared volume


def test_dockerfile_copies_what_exists():
    text = DOCKERFILE.read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines[0] == "FROM python:3.11-slim"
    copies = [ln.split()[1:-1] for ln in lines if ln.startswith("COPY ")]
    sources = [s for group in copies for s in group]
    assert {"pyproject.toml", "swarmrt", "agents", "topologies"} <= set(sources)
    for s in sources:
        assert (ROOT / s).exists(), f"COPY {s}: not in the repository"
    assert any(ln.startswith("RUN pip install .") for ln in lines)
    assert 'ENTRYPOINT ["swarmrt"]' in lines
    ignore = (ROOT / "docker" / "Dockerfile.dockerignore").read_text().splitlines()
    kept = {ln[1:].rstrip("/") for ln in ignore if ln.startswith("!")}
    assert set(sources) <= kept, f"the ignore file drops {set(sources) - kept}"

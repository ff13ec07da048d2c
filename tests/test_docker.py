"""docker/: the swarmrt image, built here, and the triangle as compose projects, run here.

Without an engine (checked always):

* `docker compose config` (or Debian's `docker-compose … config`, which needs no engine) accepts
  docker/compose.yaml, docker/compose.two-hosts.yaml and compose.yaml + compose.lossy.yaml —
  skipped, with the reason, when neither client is installed;
* the compose files' structure: a router (two in two-hosts), a plant, a supervisor and one service
  per robot of topologies/triangle.toml; every command parses with swarmrt's own command line;
  every client connects to a router on a network it shares with it; the routers end with the run
  (--until-run-end); one run folder on a volume; nothing published on the host, every network
  internal (no route out of it); the default duration is the scenario's;
* the Dockerfile (its base, what it copies) and docker/requirements.txt (pyproject.toml's
  dependencies less matplotlib and rerun-sdk, same specifiers).

With an engine (`docker info` answers; skipped with its error otherwise) — docker/build.sh
builds the image (`--if-stale`: nothing to do when the image holds these sources), then each
test runs a compose project of its own (a unique project name), ends it with `down -v`, and
checks that `docker ps -a`, `docker network ls` and `docker volume ls` show nothing of it:

* compose.yaml, lockstep: `up` returns by itself (no abort flag) once every container has ended
  with exit code 0, and the run folder on the volume holds a complete summary and a
  timeseries.csv byte-identical to the in-process simulator's (`swarmrt sim`) for the same
  duration;
* compose.two-hosts.yaml (two routers linked, a robot per container): the same bytes;
* compose.yaml + compose.lossy.yaml, real time (12 s): R3 alone on its network over UDP, 30 % of its
  input dropped by nftables inside its container's network namespace (`nsenter` from the host,
  the rule of tests/netlab.py): the drop fraction of link R2->R3 — 1 − estimates that reached
  R3 / estimates R2 published, from the final counters — is 0.30 ± 0.05, as in
  tests/test_netns.py. The final counters are read from the run's summary when R3 heard the stop
  order (its final counters are in it), else from a stats tap on the host (tests/zenohtap.py,
  connected to the router's address on the project's network) after R3 is stopped.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import secrets
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from swarmrt.cli import app
from swarmrt.keys import check_run_id
from swarmrt.sim import run_sim
from swarmrt.topology import load_topology

ROOT = Path(__file__).resolve().parents[1]
DOCKER = ROOT / "docker"
COMPOSE = DOCKER / "compose.yaml"
TWO_HOSTS = DOCKER / "compose.two-hosts.yaml"
LOSSY = DOCKER / "compose.lossy.yaml"
DOCKERFILE = DOCKER / "Dockerfile"
BUILD = DOCKER / "build.sh"
TRIANGLE = ROOT / "topologies" / "triangle.toml"
IMAGE = "swarmrt:0.1.0"
ROUTER_LISTEN = "tcp/0.0.0.0:7447"  # inside the project's networks only; see docker/compose.yaml
LOCKSTEP_S = 10.0  # simulated seconds of the lockstep runs (both sides alike)
LOSSY_S = 12.0  # real-time seconds of the lossy run (more messages: a steadier fraction)
LOSS_PERCENT = 30
LOSS_TOL = 0.05
BUILD_TIMEOUT_S = 1200  # a cold build: debootstrap (2–5 min here), wheels, docker build
RUN_TIMEOUT_S = 300
# docker/requirements.txt: no container of a swarm needs them — figures and the monitor, the
# Python API's DataFrames, the recordings and ROS 2 messages (the compose runs prove it)
LEFT_OUT = {"matplotlib", "rerun-sdk", "pandas", "pyarrow", "rosbags", "mcap"}

pytestmark = [pytest.mark.slow]


# -- clients, engine ------------------------------------------------------------------------------


def _compose_command() -> tuple[list[str] | None, str]:
    """The compose client to use and, when there is none, why."""
    reasons = []
    if shutil.which("docker"):
        r = subprocess.run(["docker", "compose", "version"], capture_output=True, text=True)
        if r.returncode == 0:
            return ["docker", "compose"], ""
        first = ((r.stderr or r.stdout).strip().splitlines() or ["failed"])[0]
        reasons.append(f"`docker compose version`: {first}")
    else:
        reasons.append("no docker client")
    if shutil.which("docker-compose"):
        return ["docker-compose"], ""
    reasons.append("no docker-compose (Debian: apt-get install docker-compose)")
    return None, "; ".join(reasons)


def _engine_missing() -> str | None:
    """Why no Docker engine can be used here, or None."""
    if shutil.which("docker") is None:
        return "no docker client (Debian: apt-get install docker.io)"
    r = subprocess.run(["docker", "info", "--format", "{{.ServerVersion}}"], capture_output=True,
                       text=True, timeout=60)
    if r.returncode != 0 or not r.stdout.strip():
        lines = (r.stderr or r.stdout).strip().splitlines() or ["no answer"]
        return f"no Docker engine answers `docker info`: {lines[-1]} (start dockerd)"
    return None


def _docker(*args: str, timeout: float = 120, check: bool = True,
            stdin: str | None = None) -> subprocess.CompletedProcess:
    r = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout,
                       input=stdin)
    if check and r.returncode != 0:
        raise AssertionError(f"docker {' '.join(args)}: {r.stderr.strip() or r.stdout.strip()}")
    return r


# -- the files, without an engine -----------------------------------------------------------------


def _substitute(text: str) -> str:
    """Compose's ${VAR:-default} with every variable unset (what `config` does here)."""
    return re.sub(r"\$\{[A-Za-z_][A-Za-z0-9_]*:-([^}]*)\}", r"\1", text)


def _load(path: Path) -> dict:
    return yaml.safe_load(_substitute(path.read_text()))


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


@pytest.mark.parametrize("files", [[COMPOSE], [TWO_HOSTS], [COMPOSE, LOSSY]],
                         ids=["compose", "two-hosts", "compose+lossy"])
def test_compose_config_accepts_the_files(files):
    cmd, why = _compose_command()
    if cmd is None:
        pytest.skip(f"no compose client to run `config` with: {why}")
    args = [a for f in files for a in ("-f", str(f))]
    r = subprocess.run([*cmd, *args, "config"], capture_output=True, text=True, timeout=60,
                       env=dict(os.environ, SWARMRT_RUN_ID="cfg-check"))
    assert r.returncode == 0, r.stderr
    resolved = yaml.safe_load(r.stdout)
    robots = {f"robot-{i.lower()}" for i in load_topology(TRIANGLE).robot_ids}
    routers = {"router-a", "router-b"} if TWO_HOSTS in files else {"router"}
    assert set(resolved["services"]) == {*routers, "plant", "supervisor", *robots}
    plant = resolved["services"]["plant"]["command"]
    assert plant[plant.index("--run-id") + 1] == "cfg-check"  # ${SWARMRT_RUN_ID:-triangle}
    if LOSSY in files:  # R3 on its own network only, the router on both
        assert list(resolved["services"]["robot-r3"]["networks"]) == ["lossy"]
        assert set(resolved["services"]["router"]["networks"]) == {"default", "lossy"}


def _networks(svc: dict) -> set[str]:
    return set(svc.get("networks") or ["default"])


@pytest.mark.parametrize("path", [COMPOSE, TWO_HOSTS], ids=["compose", "two-hosts"])
def test_compose_services_match_the_topology_and_the_cli(path, monkeypatch):
    compose = _load(path)
    topo = load_topology(TRIANGLE)
    services = compose["services"]
    robots = {f"robot-{rid.lower()}": rid for rid in topo.robot_ids}
    routers = {n: s for n, s in services.items() if n.startswith("router")}
    assert set(services) == {*routers, "plant", "supervisor", *robots}
    listen: dict[str, set[str]] = {}  # router endpoint → the networks it is reached on
    for name, svc in routers.items():
        assert "ports" not in svc, f"{name} publishes a port on the host"
        prog, ns = _parse_cli(svc["command"], monkeypatch)
        assert prog == "swarmrt router" and ns.zmode == "router"
        assert ns.listen == [ROUTER_LISTEN]
        assert ns.until_run_end == "triangle", f"{name} would outlive the run"
        listen[f"tcp/{name}:7447"] = _networks(svc)
        for ep in ns.connect:  # a router linked to another one: they share a network
            assert _networks(svc) & listen.get(ep, set()), (name, ep)
    run_dirs = {}
    for name, svc in services.items():
        assert "ports" not in svc, f"{name} publishes a port on the host"
        assert svc["image"] == IMAGE and svc["build"]["dockerfile"] == "docker/Dockerfile"
        assert svc["restart"] == "no"  # a run that ended stays ended
        if name in routers:
            continue
        prog, ns = _parse_cli(svc["command"], monkeypatch)
        role = name if name in ("plant", "supervisor") else "agent"
        assert prog == f"swarmrt {role}", (name, prog)
        assert ns.zmode == "client" and len(ns.connect) == 1, name
        ep = ns.connect[0]
        assert ep in listen and _networks(svc) & listen[ep], f"{name} cannot reach {ep}"
        assert ep.split("/")[1].split(":")[0] in svc["depends_on"]
        assert (ROOT / ns.topology).resolve() == TRIANGLE  # WORKDIR /opt/swarmrt holds topologies/
        check_run_id(ns.run_id)
        assert ns.run_id == "triangle" and ns.clock == "lockstep"
        # the default duration is the scenario's own: the compose run is the README's run
        assert ns.overrides == [f"sim.duration={topo.sim.duration:g}"]
        if role == "agent":
            assert ns.robot == robots[name]
        else:
            run_dirs[name] = ns.run_dir
            volume = next(v for v in svc["volumes"] if v.split(":")[1] == "/runs")
            assert volume.split(":")[0] in compose["volumes"]
            assert str(ns.run_dir).startswith("/runs/")
    assert run_dirs["plant"] == run_dirs["supervisor"]  # one run folder, on the shared volume
    # every network the services use is the project's own and internal (no route out of it)
    used = {n for svc in services.values() for n in _networks(svc)}
    assert used == set(compose["networks"])
    assert all(net.get("internal") is True for net in compose["networks"].values())
    if path == TWO_HOSTS:  # two hosts: clients of each router, a network each, routers linked
        hosts = {n: _networks(s) for n, s in services.items() if n not in routers}
        assert {h for nets in hosts.values() for h in nets} == {"host-a", "host-b"}
        assert all(len(nets) == 1 for nets in hosts.values())
        assert _networks(routers["router-a"]) & _networks(routers["router-b"]) == {"wan"}


def test_lossy_override_puts_r3_alone_on_udp(monkeypatch):
    lossy = _load(LOSSY)["services"]
    assert set(lossy) == {"router", "robot-r3"}
    _, router = _parse_cli(lossy["router"]["command"], monkeypatch)
    assert "udp/0.0.0.0:7447" in router.listen and router.until_run_end == "triangle"
    assert router.lease_ms >= 10000  # lost keep-alives must not close R3's session
    _, r3 = _parse_cli(lossy["robot-r3"]["command"], monkeypatch)
    assert r3.robot == "R3" and r3.connect == ["udp/router:7447"]
    assert lossy["robot-r3"]["networks"] == ["lossy"]
    assert _load(LOSSY)["networks"]["lossy"]["internal"] is True
    base = _load(COMPOSE)["services"]["robot-r3"]["command"]
    assert lossy["robot-r3"]["command"] == [a.replace("tcp/", "udp/") for a in base]


def _requirement_name(req: str) -> str:
    return re.split(r"[<>=!~ ;\[]", req, maxsplit=1)[0].strip().lower()


def test_image_requirements_are_pyprojects_less_the_viewers():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    lines = (DOCKER / "requirements.txt").read_text().splitlines()
    reqs = [ln.split("#")[0].strip() for ln in lines if ln.split("#")[0].strip()]
    assert {_requirement_name(d) for d in deps} - {_requirement_name(r) for r in reqs} == LEFT_OUT
    expected = [d.replace(" ", "") for d in deps if _requirement_name(d) not in LEFT_OUT]
    assert [r.replace(" ", "") for r in reqs] == expected  # same specifiers, same order


def test_dockerfile_copies_what_exists():
    text = DOCKERFILE.read_text()
    lines = [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines[0] == "ARG BASE=python:3.11-slim"  # a plain `docker build` pulls the public base
    assert [ln for ln in lines if ln.startswith("FROM ")] == ["FROM ${BASE} AS build",
                                                             "FROM ${BASE}"]
    copies = [ln.split()[1:-1] for ln in lines if ln.startswith("COPY ") and "--from" not in ln]
    sources = [s for group in copies for s in group]
    assert {"pyproject.toml", "swarmrt", "agents", "topologies", "docker"} <= set(sources)
    for s in sources:
        assert (ROOT / s).exists(), f"COPY {s}: not in the repository"
    assert "docker/requirements.txt" in text and 'ENTRYPOINT ["swarmrt"]' in lines
    ignore = (DOCKER / "Dockerfile.dockerignore").read_text().splitlines()
    kept = {ln[1:].rstrip("/") for ln in ignore if ln.startswith("!")}
    assert (set(sources) - {"docker"}) <= kept, f"the ignore file drops {set(sources) - kept}"
    assert {"docker/requirements.txt", "docker/wheelhouse"} <= kept


@pytest.mark.processes
def test_router_until_run_end_ends_with_the_run(tmp_path):
    """What makes a compose run end: the router serves until its run is over, then exits 0."""
    from swarmrt.runtime.zconfig import free_port
    from tests.proctools import wait_gone

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run_id = f"until-{os.getpid()}"
    env = dict(os.environ, RUST_LOG="error")
    env.pop("SWARMRT_PARENT_PID", None)
    log = tmp_path / "router.log"
    with log.open("wb") as fh:
        router = subprocess.Popen([sys.executable, "-m", "swarmrt.cli", "router", "--listen",
                                   endpoint, "--until-run-end", run_id], stdout=fh,
                                  stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                  start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while "router ready" not in log.read_text():
            assert router.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        time.sleep(1.0)
        assert router.poll() is None, "the router ended before its run began"
        up = subprocess.run([sys.executable, "-m", "swarmrt.cli", "up", str(TRIANGLE),
                             "--connect", endpoint, "--run-id", run_id, "--set",
                             "sim.duration=1", "--out", str(tmp_path / "run")],
                            capture_output=True, text=True, env=env, timeout=120,
                            stdin=subprocess.DEVNULL)
        assert up.returncode == 0, up.stdout + up.stderr
        assert router.wait(timeout=10) == 0, log.read_text()
        assert f"router: run {run_id} is over" in log.read_text()
    finally:
        if router.poll() is None:
            os.killpg(router.pid, signal.SIGKILL)
            router.wait(timeout=5)
    assert wait_gone([router.pid], 3.0) == []


def test_router_until_run_end_refuses_a_bad_run_id():
    r = subprocess.run([sys.executable, "-m", "swarmrt.cli", "router", "--until-run-end",
                        "no/such id"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "--until-run-end: run id 'no/such id'" in r.stderr.strip().splitlines()[-1]


# -- with an engine -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def image() -> str:
    why = _engine_missing()
    if why is not None:
        pytest.skip(why)
    cmd, why = _compose_command()
    if cmd is None:
        pytest.skip(f"no compose client: {why}")
    t0 = time.monotonic()
    r = subprocess.run(["bash", str(BUILD), "--if-stale", "--python", sys.executable,
                        "--tag", IMAGE], capture_output=True, text=True, timeout=BUILD_TIMEOUT_S,
                       cwd=ROOT)
    print(f"\n{r.stderr.strip()}\n(docker/build.sh --if-stale: {time.monotonic() - t0:.0f} s)")
    assert r.returncode == 0, f"docker/build.sh failed:\n{r.stdout}\n{r.stderr}"
    size = int(_docker("image", "inspect", "-f", "{{.Size}}", IMAGE).stdout)
    print(f"{IMAGE}: {size / 1e6:.0f} MB")
    # what the image leaves out (a robot needs neither) and what it must hold
    r = _docker("run", "--rm", "--network", "none", "--entrypoint", "python", IMAGE, "-c",
                "import importlib.util as u; print([m for m in ('matplotlib', 'rerun', 'zenoh',"
                " 'numpy', 'swarmrt.agents') if u.find_spec(m)])")
    assert r.stdout.strip() == "['zenoh', 'numpy', 'swarmrt.agents']", r.stdout
    return IMAGE


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory) -> bytes:
    out = tmp_path_factory.mktemp("sim")
    run_sim(load_topology(TRIANGLE, [f"sim.duration={LOCKSTEP_S:g}"]), out)
    return (out / "timeseries.csv").read_bytes()


class Project:
    """One compose project, named uniquely; :meth:`down` removes all of it."""

    def __init__(self, files: list[Path], tmp: Path, **env: str):
        self.cmd, _ = _compose_command()
        self.name = f"swarmrt-test-{os.getpid()}-{secrets.token_hex(3)}"
        self.run_id = f"docker-{secrets.token_hex(4)}"
        self.files = files
        self.env = dict(os.environ, SWARMRT_RUN_ID=self.run_id, **env)
        self.log = tmp / "compose.log"

    def compose(self, *args: str, timeout: float = 120, check: bool = True,
                log: bool = False) -> subprocess.CompletedProcess:
        argv = [*self.cmd, "-p", self.name, *[a for f in self.files for a in ("-f", str(f))],
                *args]
        if log:  # a run's output, for the failure message
            with self.log.open("ab") as fh:
                r = subprocess.run(argv, stdout=fh, stderr=subprocess.STDOUT, env=self.env,
                                   timeout=timeout, stdin=subprocess.DEVNULL)
        else:
            r = subprocess.run(argv, capture_output=True, text=True, env=self.env,
                               timeout=timeout, stdin=subprocess.DEVNULL)
        if check and r.returncode != 0:
            raise AssertionError(f"{' '.join(argv)} → {r.returncode}\n{self.output()}")
        return r

    def output(self) -> str:
        return self.log.read_text(errors="replace")[-6000:] if self.log.exists() else ""

    def _label(self) -> str:
        return f"label=com.docker.compose.project={self.name}"

    def containers(self) -> dict[str, dict]:
        """service → `docker inspect` of its container (every state)."""
        ids = _docker("ps", "-aq", "--filter", self._label()).stdout.split()
        if not ids:
            return {}
        info = json.loads(_docker("inspect", *ids).stdout)
        return {c["Config"]["Labels"]["com.docker.compose.service"]: c for c in info}

    def container(self, service: str) -> dict:
        return self.containers()[service]

    def wait_exit(self, service: str, timeout: float) -> int:
        cid = self.container(service)["Id"]
        r = _docker("wait", cid, timeout=timeout)
        return int(r.stdout.strip())

    def read(self, path: str) -> bytes:
        """A file of the `runs` volume, read by a throw-away container of the image."""
        vols = _docker("volume", "ls", "-q", "--filter", self._label()).stdout.split()
        assert len(vols) == 1, vols
        r = subprocess.run(["docker", "run", "--rm", "--network", "none", "-v", f"{vols[0]}:/runs",
                            "--entrypoint", "cat", IMAGE, path], capture_output=True, timeout=120)
        assert r.returncode == 0, r.stderr.decode(errors="replace")
        return r.stdout

    def leftovers(self) -> list[str]:
        found = []
        for what in ("ps -a", "network ls", "volume ls"):
            out = _docker(*what.split(), "-q", "--filter", self._label()).stdout.split()
            found += [f"{what}: {x}" for x in out]
        return found

    def down(self) -> list[str]:
        self.compose("down", "-v", "--remove-orphans", "-t", "5", timeout=180, check=False,
                     log=True)
        return self.leftovers()


@pytest.fixture
def project(image, tmp_path):
    made: list[Project] = []

    def make(files: list[Path], **env: str) -> Project:
        p = Project(files, tmp_path, **env)
        made.append(p)
        return p

    yield make
    for p in made:
        left = p.down()
        assert left == [], f"{p.name} left behind: {left}"


def _run_to_completion(p: Project) -> tuple[bytes, dict]:
    """`up` in the foreground, no abort flag: it must return by itself, every container ended."""
    t0 = time.monotonic()
    p.compose("up", "--no-build", timeout=RUN_TIMEOUT_S, log=True)
    wall = time.monotonic() - t0
    states = {s: (c["State"]["Status"], c["State"]["ExitCode"]) for s, c in p.containers().items()}
    assert states and all(v == ("exited", 0) for v in states.values()), \
        f"{states}\n{p.output()}"
    summary = json.loads(p.read(f"/runs/{p.run_id}/summary.json"))
    csv = p.read(f"/runs/{p.run_id}/timeseries.csv")
    print(f"{p.name}: {len(states)} containers, all exited 0; `up` returned after {wall:.1f} s; "
          f"E_final {summary['E_final']:.4f}, R3 RMSE "
          f"{summary['robots']['R3']['rmse_position']:.4f}")
    return csv, summary


# the first test to use `image` may build it from nothing (debootstrap included)
ENGINE_TEST_TIMEOUT = pytest.mark.timeout(BUILD_TIMEOUT_S + 2 * RUN_TIMEOUT_S)


@ENGINE_TEST_TIMEOUT
def test_compose_triangle_equals_sim(project, sim_csv):
    p = project([COMPOSE], SWARMRT_DURATION=f"{LOCKSTEP_S:g}")
    csv, summary = _run_to_completion(p)
    assert summary["complete"] is True and summary["mode"] == "up"
    assert summary["recorded_ticks"] == round(LOCKSTEP_S / 0.01) + 1
    assert csv == sim_csv, "the compose run's timeseries.csv differs from `swarmrt sim`'s"


@ENGINE_TEST_TIMEOUT
def test_two_hosts_two_routers_equal_sim(project, sim_csv):
    p = project([TWO_HOSTS], SWARMRT_DURATION=f"{LOCKSTEP_S:g}")
    csv, summary = _run_to_completion(p)
    assert summary["complete"] is True
    # R2 and R3 are clients of router-b: their messages crossed the link between the routers
    assert set(p.containers()) >= {"router-a", "router-b"}
    assert csv == sim_csv, "the two-router run's timeseries.csv differs from `swarmrt sim`'s"


def _nft_drop_input(pid: int, percent: int) -> None:
    rules = f"""table inet swarmrt_loss {{
  chain input {{
    type filter hook input priority 0; policy accept;
    iifname "eth0" numgen random mod 100 < {int(percent)} counter drop
  }}
}}
"""
    r = subprocess.run(["nsenter", "-t", str(pid), "-n", "nft", "-f", "-"], input=rules,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, f"nft in the container's namespace: {r.stderr}"


def _nft_dropped(pid: int) -> int:
    r = subprocess.run(["nsenter", "-t", str(pid), "-n", "nft", "list", "table", "inet",
                        "swarmrt_loss"], capture_output=True, text=True, timeout=30)
    m = re.search(r"counter packets (\d+)", r.stdout)
    return int(m.group(1)) if m else -1


def _drop_fraction(final: dict[str, dict], src: str = "R2", dst: str = "R3") -> float:
    """1 − estimates of ``src`` that reached ``dst``'s process / estimates ``src`` published
    (tick −1, the initial message, and one per step), from final counters (tests/test_netns.py)."""
    published = final[src]["ticks"] + 1
    arrived = final[dst]["links"][f"{src}->{dst}"]["wall_latency_ms"]["n"]
    return 1.0 - arrived / published


@ENGINE_TEST_TIMEOUT
def test_lossy_container_drop_fraction(project, tmp_path):
    for tool in ("nsenter", "nft"):
        if shutil.which(tool) is None:
            pytest.skip(f"needs `{tool}` on the host (apt-get install "
                        f"{'util-linux' if tool == 'nsenter' else 'nftables'})")
    p = project([COMPOSE, LOSSY], SWARMRT_CLOCK="realtime", SWARMRT_DURATION=f"{LOSSY_S:g}")
    p.compose("up", "-d", "--no-build", "router", "supervisor", "robot-r0", "robot-r1",
              "robot-r2", "robot-r3", log=True)
    nets = p.container("router")["NetworkSettings"]["Networks"]
    router_ip = next(v["IPAddress"] for k, v in nets.items() if not k.endswith("_lossy"))
    tap_file = tmp_path / "tap.jsonl"
    tap = subprocess.Popen([sys.executable, "-m", "tests.zenohtap", "--run-id", p.run_id,
                            "--connect", f"tcp/{router_ip}:7447", "--out", str(tap_file)],
                           cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=(tmp_path / "tap.log").open("wb"), start_new_session=True,
                           env=dict(os.environ, RUST_LOG="error"))
    try:
        def tap_lines() -> list[dict]:
            text = tap_file.read_text() if tap_file.exists() else ""
            return [json.loads(ln) for ln in text.splitlines() if ln.strip()]

        deadline = time.monotonic() + 90
        want = {"supervisor", "R0", "R1", "R2", "R3"}
        while not want <= {r["id"] for r in tap_lines() if r["kind"] == "alive"}:
            assert time.monotonic() < deadline, f"not all up on the bus\n{p.output()}"
            assert tap.poll() is None, (tmp_path / "tap.log").read_text()
            time.sleep(0.2)
        r3_pid = p.container("robot-r3")["State"]["Pid"]
        _nft_drop_input(r3_pid, LOSS_PERCENT)  # after R3's session is up, before the first tick
        p.compose("up", "-d", "--no-build", "--no-deps", "plant", log=True)
        # the rule's counter, read while R3's namespace exists (R3 may end at the stop order)
        nft_dropped, deadline = 0, time.monotonic() + RUN_TIMEOUT_S
        while p.container("plant")["State"]["Status"] != "exited":
            assert time.monotonic() < deadline, f"the plant did not end\n{p.output()}"
            nft_dropped = max(nft_dropped, _nft_dropped(r3_pid))
            time.sleep(0.5)
        assert p.wait_exit("plant", timeout=30) == 0, p.output()
        r3 = p.container("robot-r3")
        r3_was_running = r3["State"]["Status"] == "running"
        if r3_was_running:
            # the run is over; R3 may have lost the stop order: SIGTERM now, while the
            # supervisor still waits for final counters (1.5 s) — its final counters still leave
            # (only its input is impaired)
            _docker("kill", "--signal", "TERM", r3["Id"], check=False)
        assert p.wait_exit("robot-r3", timeout=30) == 0, p.output()
        assert p.wait_exit("supervisor", timeout=30) == 0, p.output()
        # the router ends by itself once no process of the run is left (--until-run-end)
        assert p.wait_exit("router", timeout=30) == 0, p.output()
        states = {s: (c["State"]["Status"], c["State"]["ExitCode"])
                  for s, c in p.containers().items()}
        assert all(v == ("exited", 0) for v in states.values()), states
        summary = json.loads(p.read(f"/runs/{p.run_id}/summary.json"))
    finally:
        os.killpg(tap.pid, signal.SIGTERM)
        tap.wait(timeout=10)
    tapped: dict[str, dict] = {}
    for rec in tap_lines():
        if rec["kind"] == "stats":
            tapped[rec["id"]] = rec["counters"]
    procs = summary["processes"]
    in_summary = all(procs.get(r, {}).get("final") for r in ("R2", "R3"))
    final = procs if in_summary else tapped
    assert final["R2"]["final"] and final["R3"]["final"], "the final counters of R2/R3 never came"
    drop = _drop_fraction(final)
    plant = procs["plant"]
    misses = {r: plant["deadline_misses_by_robot"][r] / plant["ticks"] for r in ("R0", "R3")}
    print(f"lossy container (UDP, {LOSS_PERCENT} % of R3's input dropped in its namespace, "
          f"{nft_dropped}+ packets): drop fraction R2->R3 = {drop:.3f} (final counters from the "
          f"{'summary' if in_summary else 'tap'}; R3 still running at the plant's end: "
          f"{r3_was_running}); deadline misses "
          f"R3 {misses['R3']:.3f}, R0 {misses['R0']:.3f}; wall {summary['wall_time_s']:.1f} s")
    assert summary["recorded_ticks"] == round(LOSSY_S / 0.01) + 1
    assert nft_dropped > 0
    assert abs(drop - LOSS_PERCENT / 100) <= LOSS_TOL, drop

"""Agents of the user's own, as the README describes them: a plain class (no base class) named by
``file.py:Class``, and a registry name (``@register_agent``) from a module the topology lists in
``[agents] modules`` or the command line gives by ``--import`` — in ``sim`` and in ``up``."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from swarmrt.agent import PlainAgent, make_agent
from swarmrt.cli import app
from swarmrt.topology import TopologyError, load_topology
from tests.proctools import kill_all, run_processes

ROOT = Path(__file__).resolve().parents[1]
TRIANGLE = ROOT / "topologies" / "triangle.toml"

PLAIN = '''
from swarmrt.agent import Output


class Still:
    """No base class, no constructor arguments: stays where it is, says where it is."""

    def initial_message(self, pose):
        return (pose[0], pose[1], pose[2], 0.0, 0.0)

    def step(self, obs):
        x, y, th = obs.pose
        return Output(cmd=(0.0, 0.0), publish=(x, y, th, 0.0, 0.0))
'''

WANDERER = '''
from swarmrt.agent import Output, register_agent


@register_agent("wanderer")
class Wanderer:
    """Registered by name; constructed as cls(robot, topology); one diag column."""

    diag_keys = ("turn",)

    def __init__(self, robot, topology):
        self.turn = 0.1 * (1 + topology.robot_ids.index(robot.id))

    def initial_message(self, pose):
        return (pose[0], pose[1], pose[2], 1.0, self.turn)

    def step(self, obs):
        x, y, th = obs.pose
        return Output(cmd=(1.0, self.turn), publish=(x, y, th, 1.0, self.turn),
                      diag={"turn": self.turn})
'''


def _wanderer(name: str) -> str:
    """The module registering ``name`` (the registry is per process: one name per test)."""
    return WANDERER.replace('"wanderer"', repr(name))


def _scenario(folder: Path, *, modules: str | None, name: str = "wanderer") -> Path:
    """The triangle with R2 a registry agent (``name``) and R3 the plain class."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "plain.py").write_text(PLAIN)
    text = TRIANGLE.read_text()
    text = text.replace('id = "R2"', f'id = "R2"\nagent = "{name}"', 1)
    text = text.replace('id = "R3"', 'id = "R3"\nagent = "plain.py:Still"', 1)
    if modules is not None:
        text += f"\n[agents]\nmodules = {modules}\n"
    path = folder / "t.toml"
    path.write_text(text)
    return path


def test_a_plain_class_is_an_agent(tmp_path):
    path = _scenario(tmp_path, modules=None)
    text = path.read_text().replace('agent = "wanderer"\n', "")
    path.write_text(text)
    topo = load_topology(path, agents=True)
    agent = make_agent(topo.robot("R3"), topo, tmp_path)
    assert isinstance(agent, PlainAgent) and agent.diag_keys == ()
    assert agent.initial_message((1.0, 2.0, 0.5)) == (1.0, 2.0, 0.5, 0.0, 0.0)
    assert agent.rejoin((1.0, 2.0, 0.5), {}) == (1.0, 2.0, 0.5, 0.0, 0.0)  # Agent's default


def test_what_an_agent_class_needs_is_said_plainly(tmp_path):
    (tmp_path / "bad.py").write_text("class NoStep:\n    def initial_message(self, pose):\n"
                                     "        return (0.0,) * 5\n")
    text = TRIANGLE.read_text().replace('id = "R3"', 'id = "R3"\nagent = "bad.py:NoStep"', 1)
    (tmp_path / "t.toml").write_text(text)
    with pytest.raises(TopologyError) as err:
        load_topology(tmp_path / "t.toml", agents=True)
    msg = str(err.value)
    assert "class NoStep has no step() method" in msg
    assert "initial_message(pose) and step(observation)" in msg and "file path" not in msg
    text = text.replace("bad.py:NoStep", "bad.py:Nostep")
    (tmp_path / "t.toml").write_text(text)
    with pytest.raises(TopologyError, match=r"defines no 'Nostep'.*defines NoStep"):
        load_topology(tmp_path / "t.toml", agents=True)


def test_an_unknown_registry_name_points_to_agents_modules(tmp_path):
    path = _scenario(tmp_path, modules=None)
    with pytest.raises(TopologyError, match=r"unknown agent 'wanderer'.*\[agents\] modules"):
        load_topology(path, agents=True)


def test_agents_modules_missing_module_is_one_line(tmp_path):
    path = _scenario(tmp_path, modules='["no_such_module_17"]')
    with pytest.raises(TopologyError) as err:
        load_topology(path, agents=True)
    assert "agents.modules" in str(err.value) and "PYTHONPATH" in str(err.value)
    assert "\n" not in str(err.value)


def test_sim_with_import_runs_a_registry_agent_and_a_plain_class(tmp_path, monkeypatch):
    pkg = tmp_path / "lib"
    pkg.mkdir()
    (pkg / "wanderer17.py").write_text(_wanderer("wanderer-sim"))
    monkeypatch.syspath_prepend(str(pkg))  # as PYTHONPATH would
    path = _scenario(tmp_path / "scn", modules=None, name="wanderer-sim")
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["sim", str(path), "--duration", "1", "--out", str(run),
                                   "--no-progress", "--import", "wanderer17"])
    assert res.exit_code == 0, res.output
    head = (run / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "R2.turn" in head and not any(c.startswith("R3.est") for c in head)
    # the run folder's topology says what was imported: `summarize` and `up` children see it
    assert "wanderer17" in (run / "topology.toml").read_text()


@pytest.mark.processes
def test_up_runs_a_registry_agent_and_a_plain_class_as_sim_does(tmp_path):
    path = _scenario(tmp_path / "scn", modules='["wanderer.py"]', name="wanderer-up")
    (tmp_path / "scn" / "wanderer.py").write_text(_wanderer("wanderer-up"))
    sim_run, up_run = tmp_path / "sim", tmp_path / "up"
    res = CliRunner().invoke(app, ["sim", str(path), "--duration", "2", "--out", str(sim_run),
                                   "--no-progress"])
    assert res.exit_code == 0, res.output
    run_id = f"t-useragents-{os.getpid()}"
    up = subprocess.Popen(
        [sys.executable, "-m", "swarmrt.cli", "up", str(path), "--duration", "2", "--out",
         str(up_run), "--run-id", run_id, "--no-progress"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True)
    try:
        out, err = up.communicate(timeout=180)
        assert up.returncode == 0, out + err + "".join(
            p.read_text() for p in (up_run / "logs").glob("R*.log"))
    finally:
        if up.poll() is None:
            os.killpg(up.pid, signal.SIGKILL)
            up.wait()
        kill_all([p.pid for p in run_processes(run_id)])
    assert not run_processes(run_id)
    # lockstep: the processes ran the same agents as the simulator, to the bit
    assert (up_run / "timeseries.csv").read_text() == (sim_run / "timeseries.csv").read_text()


def test_plus_equals_override_appends(tmp_path):
    path = _scenario(tmp_path, modules='["a.b"]')
    topo = load_topology(path, ['agents.modules+="extra.py"'])
    assert topo.agents.modules == ["a.b", "extra.py"]
    with pytest.raises(TopologyError, match="not an array"):
        load_topology(path, ["sim.dt+=0.1"])

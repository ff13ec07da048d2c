"""The agent interface and the agent registry.

An agent is the control program of one robot. It is a plain object with no I/O: the host (the
in-process simulator, or a robot process on Zenoh) hands it an :class:`Observation` each tick and
gets back an :class:`Output`. The host, never the agent, decides what the robot may hear: the
``inputs`` of an observation hold only what the robot's in-neighbours published.

Timing rule (both hosts): at tick k an agent sees its own pose at k and, from every in-neighbour,
the message that neighbour published at tick k−1 (or the latest one delivered, when faults delay
or drop messages). Before tick 0 every agent publishes :meth:`Agent.initial_message` as tick −1.

Agents are found by name in a registry. Built-in agents live in the repository's ``agents/``
folder, installed as ``swarmrt.agents``. A user adds their own by

* ``agent = "path/to/my_agent.py:MyAgent"`` in a topology (loaded by path), or
* an entry point in the ``swarmrt.agents`` group of their own distribution, or
* decorating a class with :func:`register_agent` in a module they import.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from swarmrt.control.estimator import State5
from swarmrt.control.kinematics import Pose

if TYPE_CHECKING:
    from swarmrt.topology import RobotSpec, Topology


@dataclass(slots=True)
class Observation:
    """What a robot knows at tick k.

    k: tick; t: simulation time [s] = k·dt; pose: own (x, y, θ) from the plant;
    inputs: robot id → the 5-vector that in-neighbour published (its estimate of the leader,
    or the leader's own (x0, y0, θ0, v0, ω0)); ids absent from ``inputs`` were not heard.
    """

    k: int
    t: float
    pose: Pose
    inputs: Mapping[str, State5]


@dataclass(slots=True)
class Output:
    """What a robot emits at tick k.

    cmd: (v [m/s], ω [rad/s]) for the plant; publish: the 5-vector its out-neighbours use at k+1;
    diag: named floats for the record (e.g. ``guard`` = 1.0 when the 1/Ω guard acted).
    """

    cmd: tuple[float, float]
    publish: State5
    diag: dict[str, float] = field(default_factory=dict)


class Agent(ABC):
    """Base class of every agent. Subclasses are constructed as ``cls(robot, topology)``."""

    #: names of the ``diag`` entries this agent reports each tick (fixed columns of the record)
    diag_keys: tuple[str, ...] = ()

    def __init__(self, robot: RobotSpec, topology: Topology):
        self.robot = robot
        self.topology = topology

    @abstractmethod
    def initial_message(self, pose: Pose) -> State5:
        """The message published as tick −1, given the robot's initial pose."""

    @abstractmethod
    def step(self, obs: Observation) -> Output:
        """Advance one tick."""

    def rejoin(self, pose: Pose, heard: Mapping[str, State5]) -> State5:
        """Re-initialise after a restart, from the robot's pose and what its in-neighbours said
        (their latest messages, possibly empty); returns the message published as tick k−1.
        The default ignores ``heard`` and starts as at tick 0."""
        return self.initial_message(pose)


AgentFactory = Callable[["RobotSpec", "Topology"], Agent]
_REGISTRY: dict[str, type[Agent]] = {}
_BUILTINS_LOADED = False


class AgentLookupError(LookupError):
    """No agent of that name, or its file/class could not be loaded."""


def register_agent(name: str) -> Callable[[type[Agent]], type[Agent]]:
    """Class decorator: register an agent under ``name``. A duplicate name is refused."""

    def deco(cls: type[Agent]) -> type[Agent]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"agent name {name!r} is already registered by {_REGISTRY[name]!r}")
        _REGISTRY[name] = cls
        return cls

    return deco


def _load_builtins() -> None:
    global _BUILTINS_LOADED
    if _BUILTINS_LOADED:
        return
    _BUILTINS_LOADED = True
    importlib.import_module("swarmrt.agents.leader")
    importlib.import_module("swarmrt.agents.follower")
    for ep in importlib.metadata.entry_points(group="swarmrt.agents"):
        obj = ep.load()
        if isinstance(obj, type) and issubclass(obj, Agent) and ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = obj


def available_agents() -> list[str]:
    _load_builtins()
    return sorted(_REGISTRY)


def resolve_agent(name: str, base_dir: Path | None = None) -> type[Agent]:
    """Find an agent class by registry name or by ``path/to/file.py:ClassName``."""
    _load_builtins()
    if name in _REGISTRY:
        return _REGISTRY[name]
    if ":" in name:
        file, _, cls_name = name.rpartition(":")
        p = Path(file)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        if not p.is_file():
            raise AgentLookupError(f"agent file {str(p)!r} not found")
        mod_name = f"swarmrt_user_agent_{abs(hash(str(p.resolve())))}"
        mod = sys.modules.get(mod_name)
        if mod is None:
            spec = importlib.util.spec_from_file_location(mod_name, p)
            if spec is None or spec.loader is None:
                raise AgentLookupError(f"cannot load {str(p)!r}")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = mod
            spec.loader.exec_module(mod)
        cls = getattr(mod, cls_name, None)
        if not (isinstance(cls, type) and issubclass(cls, Agent)):
            raise AgentLookupError(f"{cls_name!r} in {str(p)!r} is not an Agent subclass")
        return cls
    raise AgentLookupError(f"unknown agent {name!r}; known: {', '.join(available_agents())}")


def agent_name_for(robot: RobotSpec, topology: Topology) -> str:
    """The agent a robot runs: its own ``agent`` key, else the role's default."""
    if robot.agent:
        return robot.agent
    return topology.leader.agent if robot.role == "leader" else topology.follower.agent


def make_agent(robot: RobotSpec, topology: Topology, base_dir: Path | None = None) -> Agent:
    return resolve_agent(agent_name_for(robot, topology), base_dir)(robot, topology)

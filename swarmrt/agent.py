"""The agent interface and the agent registry.

An agent is the control program of one robot. It is a plain object with no I/O: the host (the
in-process simulator, or a robot process on Zenoh) hands it an :class:`Observation` each tick and
gets back an :class:`Output`. The host, never the agent, decides what the robot may hear: the
``inputs`` of an observation hold only what the robot's in-neighbours published.

Timing rule (both hosts): at tick k an agent sees its own pose at k and, from every in-neighbour,
the message that neighbour published at tick k−1 (or the latest one delivered, when faults delay
or drop messages). Before tick 0 every agent publishes :meth:`Agent.initial_message` as tick −1.

An agent class is any class with ``initial_message(pose)`` and ``step(observation)`` (the
:class:`AgentLike` protocol); subclassing :class:`Agent` is optional (it gives ``rejoin`` and
``diag_keys`` defaults). It is constructed as ``cls(robot, topology)`` when its constructor
takes two arguments, else as ``cls()``.

Agents are found by name in a registry. Built-in agents live in the repository's ``agents/``
folder, installed as ``swarmrt.agents``. A user adds their own by

* ``agent = "path/to/my_agent.py:MyAgent"`` in a topology (loaded by path), or
* an entry point in the ``swarmrt.agents`` group of their own distribution, or
* decorating a class with :func:`register_agent` in a module listed in the topology's
  ``[agents] modules = ["pkg.mod", "my_agents/wanderer.py"]`` (or given by ``--import``), which
  every host — ``sim``, and each robot process of ``up`` — imports before looking agents up.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import inspect
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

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
    steps: ticks of plant time since this agent's previous step (≥ 1; the elapsed time is
    ``steps · Ts``). Always 1 in lockstep without stall faults; larger in real time when the
    robot missed poses (it was descheduled, stalled, or the plant's poses were lost), and after
    a ``stall`` fault. An agent integrates what it integrates over that interval.
    stamps: robot id → the tick at which the message in ``inputs`` was published (its age at
    tick k is ``k − stamps[id]`` ticks: 1 without faults).
    """

    k: int
    t: float
    pose: Pose
    inputs: Mapping[str, State5]
    steps: int = 1
    stamps: Mapping[str, int] = field(default_factory=dict)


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


@runtime_checkable
class AgentLike(Protocol):
    """What a host needs of an agent: any class with these two methods is one (no base class
    needed). Optional: ``rejoin(pose, heard)`` (default: ``initial_message(pose)``) and
    ``diag_keys`` (names of the ``diag`` floats, default none)."""

    def initial_message(self, pose: Pose) -> State5: ...

    def step(self, obs: Observation) -> Output: ...


#: what an agent class needs, in the user's words (error messages)
AGENT_NEEDS = ("a class with methods initial_message(pose) and step(observation) -> Output "
               "(see swarmrt/agent.py)")

AgentFactory = Callable[["RobotSpec", "Topology"], Agent]
_REGISTRY: dict[str, type] = {}
_BUILTINS_LOADED = False
_IMPORTED: set[str] = set()  # agent modules imported (by name or resolved path)


class AgentError(RuntimeError):
    """An agent raised while its host stepped it; names the robot and the tick (the original
    exception is ``__cause__``)."""

    def __init__(self, robot: str, k: int, exc: BaseException):
        self.robot, self.k = robot, k
        where = "in initial_message" if k < 0 else f"at tick {k}"
        super().__init__(f"robot {robot}'s agent raised {where}: {type(exc).__name__}: {exc}")


class AgentLookupError(LookupError):
    """No agent of that name, or its file/class could not be loaded. ``fix`` says what to do."""

    def __init__(self, message: str, fix: str = ""):
        super().__init__(message)
        self.fix = fix


def agent_class_problem(cls: Any) -> str | None:
    """Why ``cls`` cannot be an agent class, or None when it can."""
    if not isinstance(cls, type):
        return f"{cls!r} is not a class"
    missing = [m for m in ("initial_message", "step") if not callable(getattr(cls, m, None))]
    if missing:
        return f"class {cls.__name__} has no {' and no '.join(m + '()' for m in missing)} method"
    if _constructor_args(cls) is None:
        return (f"class {cls.__name__}'s constructor takes neither (robot, topology) nor no "
                "arguments")
    return None


def _constructor_args(cls: type) -> int | None:
    """2 (``cls(robot, topology)``), 0 (``cls()``) or None (neither binds)."""
    try:
        sig = inspect.signature(cls)
    except (TypeError, ValueError):  # a builtin or C class: try the documented form
        return 2
    for n in (2, 0):
        try:
            sig.bind(*([None] * n))
        except TypeError:
            continue
        return n
    return None


def register_agent(name: str) -> Callable[[type], type]:
    """Class decorator: register an agent class (any :class:`AgentLike`) under ``name``. A
    duplicate name, or a class without the two methods, is refused."""

    def deco(cls: type) -> type:
        problem = agent_class_problem(cls)
        if problem is not None:
            raise TypeError(f"register_agent({name!r}): {problem}; an agent is {AGENT_NEEDS}")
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
        if agent_class_problem(obj) is None and ep.name not in _REGISTRY:
            _REGISTRY[ep.name] = obj


def available_agents() -> list[str]:
    _load_builtins()
    return sorted(_REGISTRY)


def is_module_path(entry: str) -> bool:
    """An ``[agents] modules`` entry naming a file (``my_agents/wanderer.py``), not a module."""
    return entry.endswith(".py") or "/" in entry or "\\" in entry


def _load_file(p: Path) -> Any:
    """Import the Python file ``p`` once (a private module name per resolved path)."""
    mod_name = f"swarmrt_user_agent_{abs(hash(str(p.resolve())))}"
    mod = sys.modules.get(mod_name)
    if mod is None:
        spec = importlib.util.spec_from_file_location(mod_name, p)
        if spec is None or spec.loader is None:
            raise AgentLookupError(f"cannot load {str(p)!r}", "give a Python file (.py)")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[mod_name] = mod
        try:
            spec.loader.exec_module(mod)
        except BaseException:
            del sys.modules[mod_name]
            raise
    return mod


def import_agent_modules(modules: Iterable[str], base_dir: Path | None = None) -> None:
    """Import each entry of ``[agents] modules`` (so that its ``@register_agent`` classes are
    known): a dotted module name, imported as Python would (installed, or on ``PYTHONPATH``), or
    a ``.py`` file, relative to ``base_dir`` (the topology file's folder). Raises
    :class:`AgentLookupError` when one cannot be found; the module's own errors propagate."""
    _load_builtins()
    for entry in modules:
        if is_module_path(entry):
            p = Path(entry)
            if not p.is_absolute() and base_dir is not None:
                p = base_dir / p
            key = str(p.resolve())
            if key in _IMPORTED:
                continue
            if not p.is_file():
                raise AgentLookupError(f"agent module file {str(p)!r} not found",
                                       "give the path relative to the topology file's folder")
            _load_file(p)
        else:
            key = entry
            if key in _IMPORTED:
                continue
            try:
                importlib.import_module(entry)
            except ModuleNotFoundError as exc:
                if exc.name is None or not entry.startswith(exc.name):
                    raise  # the module was found; something it imports is missing
                raise AgentLookupError(
                    f"agent module {entry!r} not found (no module named {exc.name!r})",
                    "install it, add its folder to PYTHONPATH, or give its file: "
                    "'path/to/module.py' (relative to the topology file)") from None
        _IMPORTED.add(key)


def resolve_agent(name: str, base_dir: Path | None = None) -> type:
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
            raise AgentLookupError(f"agent file {str(p)!r} not found",
                                   "check the file path (relative to the topology file's folder)")
        mod = _load_file(p)
        cls = getattr(mod, cls_name, None)
        if cls is None:
            classes = sorted(k for k, v in vars(mod).items()
                             if isinstance(v, type) and v.__module__ == mod.__name__)
            raise AgentLookupError(
                f"{str(p)!r} defines no {cls_name!r}",
                f"check the class name after ':' ({str(p)!r} defines "
                f"{', '.join(classes) or 'no class'})")
        problem = agent_class_problem(cls)
        if problem is not None:
            raise AgentLookupError(f"{cls_name!r} in {str(p)!r}: {problem}",
                                   f"an agent is {AGENT_NEEDS}")
        return cls
    raise AgentLookupError(f"unknown agent {name!r}; known: {', '.join(available_agents())}")


def agent_name_for(robot: RobotSpec, topology: Topology) -> str:
    """The agent a robot runs: its own ``agent`` key, else the role's default."""
    if robot.agent:
        return robot.agent
    return topology.leader.agent if robot.role == "leader" else topology.follower.agent


class PlainAgent(Agent):
    """An :class:`AgentLike` object that does not subclass :class:`Agent`, seen by the hosts as
    one: ``step`` and ``initial_message`` are its own, ``rejoin`` and ``diag_keys`` its own when
    it has them, else :class:`Agent`'s defaults."""

    def __init__(self, inner: Any, robot: RobotSpec, topology: Topology):
        super().__init__(robot, topology)
        self.inner = inner
        self.diag_keys = tuple(getattr(inner, "diag_keys", ()))
        self.step = inner.step  # bound once: no extra call per tick
        self.initial_message = inner.initial_message
        if callable(getattr(inner, "rejoin", None)):
            self.rejoin = inner.rejoin

    def initial_message(self, pose: Pose) -> State5:  # replaced per instance in __init__
        return self.inner.initial_message(pose)

    def step(self, obs: Observation) -> Output:  # replaced per instance in __init__
        return self.inner.step(obs)


def agent_class_for(robot: RobotSpec, topology: Topology, base_dir: Path | None = None) -> type:
    """The class of ``robot``'s agent, the topology's ``[agents] modules`` imported first (every
    host that names agents — ``sim``, robot processes, the plant's recorder — goes through it)."""
    import_agent_modules(topology.agents.modules, base_dir)
    return resolve_agent(agent_name_for(robot, topology), base_dir)


def agent_diag_keys(robot: RobotSpec, topology: Topology,
                    base_dir: Path | None = None) -> tuple[str, ...]:
    """Names of the ``diag`` floats ``robot``'s agent reports (none unless its class says)."""
    return tuple(getattr(agent_class_for(robot, topology, base_dir), "diag_keys", ()))


def make_agent(robot: RobotSpec, topology: Topology, base_dir: Path | None = None) -> Agent:
    """The agent of ``robot``, constructed (wrapped in :class:`PlainAgent` when its class is not
    an :class:`Agent`)."""
    cls = agent_class_for(robot, topology, base_dir)
    obj = cls(robot, topology) if _constructor_args(cls) == 2 else cls()
    return obj if isinstance(obj, Agent) else PlainAgent(obj, robot, topology)

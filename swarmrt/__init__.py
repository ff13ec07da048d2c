"""swarmrt: distributed leader-follower formation control of unicycle robots.

The control scheme is that of Elayaperumal et al., "Cascade-Based Distributed Estimator Tracking
Control for Swarm of Multiple Nonholonomic Wheeled Mobile Robots via Leader-Follower Approach",
Robotics 2025, 14(7), 88. Equation numbers in docstrings refer to that paper.

The Python API (:mod:`swarmrt.api`): ``swarmrt.load``, ``swarmrt.simulate``, ``swarmrt.up``,
``Scenario``, ``Result``, ``SwarmrtError``. They are imported on first use, so that robot
processes, which import this package, do not pay for them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from swarmrt.api import Result, Scenario, SwarmrtError, load, simulate, up

__all__ = ["Result", "Scenario", "SwarmrtError", "__version__", "load", "simulate", "up"]

_API = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> Any:
    if name in _API:
        from swarmrt import api

        return getattr(api, name)
    raise AttributeError(f"module 'swarmrt' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})

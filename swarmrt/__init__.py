"""swarmrt: distributed leader-follower formation control of unicycle robots.

The control scheme is that of Elayaperumal et al., "Cascade-Based Distributed Estimator Tracking
Control for Swarm of Multiple Nonholonomic Wheeled Mobile Robots via Leader-Follower Approach",
Robotics 2025, 14(7), 88. Equation numbers in docstrings refer to that paper.
"""

from __future__ import annotations

__version__ = "0.1.0"

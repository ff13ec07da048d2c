"""Communication graph (paper Section 2.1.4).

An edge ``(j, i)`` means robot ``i`` receives from robot ``j`` (a_ij = 1). The leader is the root;
``a_i0 = 1`` when follower ``i`` receives from the leader ("pinned").

Assumption 1/2 of the paper: the graph has a directed spanning tree rooted at the leader. This is
checked by reachability; the equivalent algebraic statement — every eigenvalue of
``H = L + diag(a_10 … a_N0)`` has a positive real part — is offered as :func:`h_matrix` plus
:func:`h_is_nonsingular_m_matrix`. The paper's Lemma 2 ("H symmetric positive definite") holds
only for undirected graphs and is not what is checked.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

Edge = tuple[str, str]


def in_neighbours(edges: Iterable[Edge], robots: Sequence[str]) -> dict[str, list[str]]:
    """For every robot, the robots it receives from, in the order of ``robots``."""
    order = {r: n for n, r in enumerate(robots)}
    nbrs: dict[str, set[str]] = {r: set() for r in robots}
    for src, dst in edges:
        nbrs[dst].add(src)
    return {r: sorted(s, key=order.__getitem__) for r, s in nbrs.items()}


def out_neighbours(edges: Iterable[Edge], robots: Sequence[str]) -> dict[str, list[str]]:
    """For every robot, the robots that receive from it."""
    order = {r: n for n, r in enumerate(robots)}
    nbrs: dict[str, set[str]] = {r: set() for r in robots}
    for src, dst in edges:
        nbrs[src].add(dst)
    return {r: sorted(s, key=order.__getitem__) for r, s in nbrs.items()}


def unreachable_from(root: str, edges: Iterable[Edge], robots: Sequence[str]) -> list[str]:
    """Robots that no directed path from ``root`` reaches (empty list: a spanning tree exists)."""
    out = out_neighbours(edges, robots)
    seen = {root}
    queue = deque([root])
    while queue:
        n = queue.popleft()
        for m in out[n]:
            if m not in seen:
                seen.add(m)
                queue.append(m)
    return [r for r in robots if r not in seen]


def h_matrix(leader: str, followers: Sequence[str], edges: Iterable[Edge]) -> np.ndarray:
    """``H = L + diag(a)`` over the followers (eq. 15): L the in-degree Laplacian."""
    idx = {f: n for n, f in enumerate(followers)}
    n = len(followers)
    import numpy as np  # kept out of robot processes, which never need H

    adj = np.zeros((n, n))
    pin = np.zeros(n)
    for src, dst in edges:
        if dst not in idx:
            continue  # edges into the leader carry nothing the estimator uses
        if src == leader:
            pin[idx[dst]] = 1.0
        elif src in idx and src != dst:
            adj[idx[dst], idx[src]] = 1.0
    lap = np.diag(adj.sum(axis=1)) - adj
    return lap + np.diag(pin)


def h_is_nonsingular_m_matrix(h: np.ndarray, tol: float = 1e-9) -> bool:
    """True when every eigenvalue of ``H`` has a positive real part (Assumption 2)."""
    if h.size == 0:
        return True
    import numpy as np

    return bool(np.all(np.linalg.eigvals(h).real > tol))

"""Communication topology of a leader-follower formation.

Conventions follow Ren et al., Drones 2025, 9(7), 452, Section 2: followers 1..N
exchange positions over a weighted directed graph, a_ij > 0 iff follower i receives
from follower j; b_i > 0 iff follower i receives the leader. H = L + B.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


class TopologyError(ValueError):
    """The graph is malformed or has no directed spanning tree rooted at the leader."""


@dataclass(frozen=True, eq=False)
class Topology:
    """Weighted directed follower graph plus leader links.

    Parameters
    ----------
    adjacency : (N, N) array_like
        a_ij >= 0: weight with which follower i receives follower j; zero diagonal.
    leader_links : (N,) array_like
        b_i >= 0: weight with which follower i receives the leader.
    require_spanning_tree : bool
        Reject a graph in which some follower cannot be reached from the leader
        (Assumption 1). Only a fault study (a dropped link) turns this off; the
        Lemma 1 quantities are then undefined.

    Examples
    --------
    >>> topo = Topology.from_laplacian([[1, 0], [-1, 1]], [1, 0])
    >>> topo.H
    array([[ 2.,  0.],
           [-1.,  1.]])
    """

    adjacency: np.ndarray
    leader_links: np.ndarray
    require_spanning_tree: bool = True

    def __post_init__(self) -> None:
        a = np.array(self.adjacency, dtype=float)
        b = np.array(self.leader_links, dtype=float).reshape(-1)
        if a.ndim != 2 or a.shape[0] != a.shape[1]:
            raise TopologyError(f"adjacency must be a square (N, N) matrix, got shape {a.shape}")
        n = a.shape[0]
        if n == 0:
            raise TopologyError("adjacency must have at least one follower")
        if b.shape != (n,):
            raise TopologyError(
                f"leader_links has {b.size} entries; expected {n} (one per follower)"
            )
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise TopologyError("adjacency and leader_links must be finite")
        if np.any(a < 0) or np.any(b < 0):
            raise TopologyError("adjacency and leader_links weights must be >= 0")
        if np.any(np.diag(a) != 0):
            bad = [int(i) + 1 for i in np.flatnonzero(np.diag(a))]
            raise TopologyError(f"adjacency diagonal must be zero (self-loops at followers {bad})")
        unreachable = _unreachable_from_leader(a, b)
        object.__setattr__(self, "unreachable", unreachable)
        if unreachable and self.require_spanning_tree:
            raise TopologyError(
                "graph has no directed spanning tree rooted at the leader: "
                f"followers {unreachable} cannot be reached from the leader"
            )
        a.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "adjacency", a)
        object.__setattr__(self, "leader_links", b)

    @classmethod
    def from_laplacian(cls, laplacian, leader_links) -> "Topology":
        """Build from a follower Laplacian L (l_ii = sum_j a_ij, l_ij = -a_ij)."""
        lap = np.array(laplacian, dtype=float)
        if lap.ndim != 2 or lap.shape[0] != lap.shape[1]:
            raise TopologyError(f"laplacian must be a square (N, N) matrix, got shape {lap.shape}")
        adj = -lap.copy()
        np.fill_diagonal(adj, 0.0)
        if np.any(adj < 0):
            raise TopologyError("laplacian off-diagonal entries must be <= 0")
        if not np.allclose(np.diag(lap), adj.sum(axis=1)):
            raise TopologyError("laplacian rows must sum to zero (l_ii = sum_j a_ij)")
        return cls(adj, leader_links)

    def without_link(self, receiver: int, sender: int) -> "Topology":
        """The graph with one link removed (receiver, sender: vehicle indices, 0 = leader).

        The result need not have a spanning tree; see ``unreachable``.
        """
        a = self.adjacency.copy()
        b = self.leader_links.copy()
        if sender == 0:
            b[receiver - 1] = 0.0
        else:
            a[receiver - 1, sender - 1] = 0.0
        return Topology(a, b, require_spanning_tree=False)

    def bridged(self, links) -> "Topology":
        """The graph with each (receiver, sender) link rerouted through a stand-in follower.

        The k-th link gets follower N + k + 1 (1-based) of its own: the receiver hears the
        stand-in with the weight it gave the sender (a_ij, or b_i where the sender is the
        leader, 0), and no longer hears the sender. The stand-ins hear no one (their rows
        of L + B are zero), so a law that is zero at zero local error leaves them where
        they are put: a receiver that lost a link uses whatever state the stand-in holds
        (a prediction of the sender) in the sender's place.

        Parameters
        ----------
        links : sequence of (receiver, sender)
            Vehicle indices (0 = leader); each must be a link of this graph.

        Returns
        -------
        Topology
            N + K followers, without the spanning-tree requirement (the stand-ins are
            not reached from the leader).
        """
        links = [(int(i), int(j)) for i, j in links]
        n, k = self.n_followers, len(links)
        a = np.zeros((n + k, n + k))
        a[:n, :n] = self.adjacency
        b = np.concatenate([self.leader_links, np.zeros(k)])
        for s, (i, j) in enumerate(links):
            weight = self.leader_links[i - 1] if j == 0 else self.adjacency[i - 1, j - 1]
            if not (1 <= i <= n and 0 <= j <= n and weight > 0):
                raise TopologyError(f"({i}, {j}) is not a link of the graph (receiver, sender)")
            if j == 0:
                b[i - 1] = 0.0
            else:
                a[i - 1, j - 1] = 0.0
            a[i - 1, n + s] = weight
        return Topology(a, b, require_spanning_tree=False)

    @property
    def n_followers(self) -> int:
        return self.adjacency.shape[0]

    @cached_property
    def L(self) -> np.ndarray:
        """(N, N) follower Laplacian."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency

    @cached_property
    def B(self) -> np.ndarray:
        """(N, N) diagonal leader-link matrix."""
        return np.diag(self.leader_links)

    @cached_property
    def H(self) -> np.ndarray:
        """(N, N) H = L + B, a nonsingular M-matrix under the spanning-tree assumption."""
        return self.L + self.B

    @cached_property
    def slowest_mode(self) -> float:
        """The smallest real part of the eigenvalues of H [-] (> 0 with a spanning tree)."""
        return float(np.linalg.eigvals(self.H).real.min())

    @cached_property
    def zeta(self) -> np.ndarray:
        """(N,) Lemma 1 weights zeta = (H^T)^{-1} 1_N, all positive."""
        return np.linalg.solve(self.H.T, np.ones(self.n_followers))

    @property
    def zeta_max(self) -> float:
        return float(self.zeta.max())

    @cached_property
    def H_bar(self) -> np.ndarray:
        """(N, N) symmetric positive definite Z H + H^T Z with Z = diag(zeta)."""
        zh = self.zeta[:, None] * self.H
        return zh + zh.T

    @cached_property
    def lambda_min_H_bar(self) -> float:
        """Smallest eigenvalue of H_bar."""
        return float(np.linalg.eigvalsh(self.H_bar)[0])

    def edges(self) -> np.ndarray:
        """(E, 2) int array of directed links (receiver, sender) in vehicle indices.

        Vehicle index 0 is the leader, i >= 1 is follower i.
        """
        recv, send = np.nonzero(self.adjacency)
        follower_edges = np.stack([recv + 1, send + 1], axis=1)
        lead = np.flatnonzero(self.leader_links)
        leader_edges = np.stack([lead + 1, np.zeros_like(lead)], axis=1)
        return np.concatenate([leader_edges, follower_edges]).astype(int)


def _unreachable_from_leader(a: np.ndarray, b: np.ndarray) -> list[int]:
    """Followers (1-based) with no directed path from the leader."""
    n = a.shape[0]
    reached = b > 0
    frontier = reached.copy()
    while frontier.any():
        # follower i is reached if it receives (a_ij > 0) from a reached follower j
        new = (a[:, frontier] > 0).any(axis=1) & ~reached
        reached |= new
        frontier = new
    return [int(i) + 1 for i in range(n) if not reached[i]]

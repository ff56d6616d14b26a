"""The distributed prescribed-time formation (PTF) law, eq. 13 of Ren et al.,
Drones 2025, 9(7), 452, vectorised over followers and axes.

Each follower i uses only what the paper allows: the formation-corrected positions
p_bar_j = p_j - h_j of the followers it receives from, and the leader's position p_0
where b_i > 0. All laws here share one call signature::

    u = law(t, p_bar, p0)      # p_bar (N, n) [m], p0 (n,) [m] -> u (N, n) [m/s]
"""

from __future__ import annotations

import numpy as np

from .graph import Topology

SIGN_MODES = ("sgn", "tanh")


def local_error(topology: Topology, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
    """delta_i = sum_j a_ij (p_bar_i - p_bar_j) + b_i (p_bar_i - p_0).

    Parameters
    ----------
    p_bar : (N, n) ndarray
        Formation-corrected follower positions p_i - h_i [m].
    p0 : (n,) ndarray
        Leader position [m].

    Returns
    -------
    (N, n) ndarray
        Equals row i of (H (x) I_n) xi, since the rows of L sum to zero.
    """
    return topology.H @ p_bar - topology.leader_links[:, None] * p0


def sig(x: np.ndarray, a: float) -> np.ndarray:
    """sig(x)^a = |x|^a sgn(x), element-wise."""
    return np.abs(x) ** a * np.sign(x)


class PTFLaw:
    """u_i = -c sgn(delta_i) - c sig(delta_i)^alpha (eq. 13), per axis.

    Parameters
    ----------
    topology : Topology
    c : float
        Gain from Algorithm 1 [m/s].
    alpha : float
        Exponent > 1.
    sign : {"sgn", "tanh"}
        "sgn" is the law as published; "tanh" replaces sgn(delta) by
        tanh(delta / boundary_layer) (the paper's Remark 4) to reduce chattering.
    boundary_layer : float
        Width of the tanh boundary layer [m]; required for sign="tanh".
    """

    name = "ptf"

    def __init__(
        self,
        topology: Topology,
        *,
        c: float,
        alpha: float,
        sign: str = "sgn",
        boundary_layer: float | None = None,
    ):
        if not c > 0:
            raise ValueError(f"c = {c:g} must be > 0")
        if not alpha > 1:
            raise ValueError(f"alpha = {alpha:g} must be > 1")
        if sign not in SIGN_MODES:
            raise ValueError(f"sign = {sign!r} is not one of {SIGN_MODES}")
        if sign == "tanh" and not (boundary_layer is not None and boundary_layer > 0):
            raise ValueError("sign = 'tanh' needs boundary_layer > 0 [m]")
        self.topology = topology
        self.c = float(c)
        self.alpha = float(alpha)
        self.sign = sign
        self.boundary_layer = None if boundary_layer is None else float(boundary_layer)

    def switching(self, delta: np.ndarray) -> np.ndarray:
        """sgn(delta) or its tanh smoothing."""
        if self.sign == "sgn":
            return np.sign(delta)
        return np.tanh(delta / self.boundary_layer)

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        delta = local_error(self.topology, p_bar, p0)
        return -self.c * (self.switching(delta) + sig(delta, self.alpha))

    def slope(self, delta: np.ndarray) -> np.ndarray:
        """Upper bound on |d u_i / d delta_i| per entry [1/s]: c (1/phi + alpha |delta|^(alpha - 1)).

        Infinite for exact sgn, whose switching term has no bounded slope.
        """
        if self.sign == "sgn":
            return np.full_like(delta, np.inf)
        return self.c * (1.0 / self.boundary_layer + self.alpha * np.abs(delta) ** (self.alpha - 1.0))


def neighbour_velocity_feedforward(topology: Topology, v: np.ndarray, v0: np.ndarray) -> np.ndarray:
    """Weighted mean of the velocities follower i receives: (sum_j a_ij v_j + b_i v_0) / (sum_j a_ij + b_i).

    Not part of the paper's law, which uses positions only: a follower that also
    receives its neighbours' (and, where b_i > 0, the leader's) measured velocity can
    feed it forward, so the law only has to correct the formation error.

    Parameters
    ----------
    v : (N, n) ndarray
        Follower velocities [m/s].
    v0 : (n,) ndarray
        Leader velocity [m/s].

    Returns
    -------
    (N, n) ndarray
        Zero for a follower with no in-links.
    """
    a = topology.adjacency
    b = topology.leader_links
    deg = (a.sum(axis=1) + b)[:, None]
    total = a @ v + b[:, None] * v0
    # a follower that receives nobody (only after a link drop) gets no feed-forward
    return np.divide(total, deg, out=np.zeros_like(total), where=deg > 0)

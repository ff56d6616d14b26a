"""Reference laws the paper compares against (Ren et al., Drones 2025, Example 3),
plus plain linear consensus. Same call signature as :class:`controllers.ptf.PTFLaw`.
"""

from __future__ import annotations

import numpy as np

from .graph import Topology
from .ptf import local_error, sig


class FixedTimeLaw:
    """Fixed-time consensus law, the paper's eq. 33.

    u_i = a1 sig(e_i)^(1 - a/b) + b1 sig(e_i)^(1 + a/b) + g1 sgn(e_i), with
    e_i = sum_j a_ij (x_j - x_i) + b_i (x_0 - x_i) = -delta_i.
    """

    name = "fixed_time"

    def __init__(
        self, topology: Topology, *, a: float = 4.0, b: float = 9.0,
        a1: float = 1.5, b1: float = 9.0, g1: float = 8.0,
    ):
        if not (0 < a < b):
            raise ValueError(f"fixed-time exponents need 0 < a < b, got a = {a:g}, b = {b:g}")
        for name, v in (("a1", a1), ("b1", b1), ("g1", g1)):
            if not v >= 0:
                raise ValueError(f"{name} = {v:g} must be >= 0")
        self.topology = topology
        self.a, self.b, self.a1, self.b1, self.g1 = map(float, (a, b, a1, b1, g1))

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        e = -local_error(self.topology, p_bar, p0)
        r = self.a / self.b
        return self.a1 * sig(e, 1.0 - r) + self.b1 * sig(e, 1.0 + r) + self.g1 * np.sign(e)


class TVPrescribedLaw:
    """Time-varying-gain prescribed-time law, the paper's eq. 34.

    u_i = eta / (t_pre - t) * e_i for t < t_pre, u_i = 0 for t >= t_pre.

    The gain eta / (t_pre - t) is unbounded at t_pre. A sampled implementation must
    bound it: with ``dt`` given, the gain is capped at 1 / (dt max_i h_ii), the largest
    gain for which one forward-Euler step of the error dynamics is a non-expansion in
    the infinity norm (||I - k dt H||_inf <= 1 for an M-matrix H with k dt h_ii <= 1).
    """

    name = "tv_prescribed"

    def __init__(self, topology: Topology, *, eta: float = 8.0, t_pre: float, dt: float | None = None):
        if not eta > 0:
            raise ValueError(f"eta = {eta:g} must be > 0")
        if not t_pre > 0:
            raise ValueError(f"t_pre = {t_pre:g} s must be > 0")
        self.topology = topology
        self.eta = float(eta)
        self.t_pre = float(t_pre)
        self.gain_cap = np.inf if dt is None else 1.0 / (dt * float(np.diag(topology.H).max()))

    def gain(self, t: float) -> float:
        """Time-varying gain eta / (t_pre - t) [1/s], capped; 0 from t_pre on."""
        if t >= self.t_pre:
            return 0.0
        return min(self.eta / (self.t_pre - t), self.gain_cap)

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        k = self.gain(t)
        if k == 0.0:
            return np.zeros_like(p_bar)
        return -k * local_error(self.topology, p_bar, p0)


class LinearConsensusLaw:
    """u_i = -k delta_i: asymptotic (not finite-time) leader-following consensus."""

    name = "linear"

    def __init__(self, topology: Topology, *, k: float = 2.0):
        if not k > 0:
            raise ValueError(f"k = {k:g} [1/s] must be > 0")
        self.topology = topology
        self.k = float(k)

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        return -self.k * local_error(self.topology, p_bar, p0)

    def slope(self, delta: np.ndarray) -> np.ndarray:
        """|d u_i / d delta_i| per entry: k [1/s]."""
        return np.full_like(delta, self.k)

"""Reference laws the paper compares against (Ren et al., Drones 2025, Example 3),
plus plain linear consensus. Same call signature as :class:`ptf_controllers.ptf.PTFLaw`.

Every law here has ``slope(delta)``, an upper bound on |d u_i / d delta_i| [1/s] per
entry, which the reference realisation needs for its Euler substeps and the matched
gain design (:mod:`ptf_controllers.matched`) bounds by the inner loop's bandwidth.
"""

from __future__ import annotations

import numpy as np

from .graph import Topology
from .ptf import SIGN_MODES, local_error, sig


def sig_core(x: np.ndarray, a: float, layer: float) -> np.ndarray:
    """sig(x)^a with 0 < a < 1, made Lipschitz: x layer^(a - 1) for |x| < layer, sig(x)^a beyond.

    Continuous at |x| = layer; its slope is at most layer^(a - 1) everywhere (a a |x|^(a-1)
    <= layer^(a - 1) beyond the layer), where sig(x)^a itself has an infinite slope at 0.
    """
    return np.where(np.abs(x) < layer, x * layer ** (a - 1.0), sig(x, a))


class FixedTimeLaw:
    """Fixed-time consensus law, the paper's eq. 33.

    u_i = a1 sig(e_i)^(1 - a/b) + b1 sig(e_i)^(1 + a/b) + g1 sgn(e_i), with
    e_i = sum_j a_ij (x_j - x_i) + b_i (x_0 - x_i) = -delta_i.

    ``sign = "tanh"`` smooths the two terms with an unbounded slope at e = 0 over a
    layer of width ``boundary_layer`` [m]: sgn(e) becomes tanh(e / layer) (as Remark 4
    of the paper does for eq. 13) and sig(e)^(1 - a/b) its linear core
    (:func:`sig_core`). ``sign = "sgn"`` is the law as published.
    """

    name = "fixed_time"

    def __init__(
        self, topology: Topology, *, a: float = 4.0, b: float = 9.0,
        a1: float = 1.5, b1: float = 9.0, g1: float = 8.0,
        sign: str = "sgn", boundary_layer: float | None = None,
    ):
        if not (0 < a < b):
            raise ValueError(f"fixed-time exponents need 0 < a < b, got a = {a:g}, b = {b:g}")
        for name, v in (("a1", a1), ("b1", b1), ("g1", g1)):
            if not v >= 0:
                raise ValueError(f"{name} = {v:g} must be >= 0")
        if sign not in SIGN_MODES:
            raise ValueError(f"sign = {sign!r} is not one of {SIGN_MODES}")
        if sign == "tanh" and not (boundary_layer is not None and boundary_layer > 0):
            raise ValueError("sign = 'tanh' needs boundary_layer > 0 [m]")
        self.topology = topology
        self.a, self.b, self.a1, self.b1, self.g1 = map(float, (a, b, a1, b1, g1))
        self.sign = sign
        self.boundary_layer = None if sign == "sgn" else float(boundary_layer)

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        e = -local_error(self.topology, p_bar, p0)
        r = self.a / self.b
        if self.sign == "sgn":
            return self.a1 * sig(e, 1.0 - r) + self.b1 * sig(e, 1.0 + r) + self.g1 * np.sign(e)
        phi = self.boundary_layer
        return (self.a1 * sig_core(e, 1.0 - r, phi) + self.b1 * sig(e, 1.0 + r)
                + self.g1 * np.tanh(e / phi))

    def slope(self, delta: np.ndarray) -> np.ndarray:
        """Upper bound on |d u_i / d delta_i| per entry [1/s]; infinite for sgn.

        a1 layer^(-a/b) + b1 (1 + a/b) |delta|^(a/b) + g1 / layer (each term's own bound).
        """
        if self.sign == "sgn":
            return np.full_like(delta, np.inf)
        r, phi = self.a / self.b, self.boundary_layer
        return self.a1 * phi ** -r + self.b1 * (1.0 + r) * np.abs(delta) ** r + self.g1 / phi

    def slope_at_zero(self) -> float:
        """d u_i / d delta_i at delta = 0 [1/s] (the linearisation at consensus); inf for sgn."""
        if self.sign == "sgn":
            return np.inf
        r, phi = self.a / self.b, self.boundary_layer
        return self.a1 * phi ** -r + self.g1 / phi


class TVPrescribedLaw:
    """Time-varying-gain prescribed-time law, the paper's eq. 34.

    u_i = eta / (t_pre - t) * e_i for t < t_pre, u_i = 0 for t >= t_pre.

    The gain eta / (t_pre - t) is unbounded at t_pre. A sampled implementation must
    bound it: with ``dt`` given, the gain is capped at 1 / (dt max_i h_ii), the largest
    gain for which one forward-Euler step of the error dynamics is a non-expansion in
    the infinity norm (||I - k dt H||_inf <= 1 for an M-matrix H with k dt h_ii <= 1).
    ``gain_max`` [1/s] caps it further (a bound from the vehicle's bandwidth).
    """

    name = "tv_prescribed"

    def __init__(self, topology: Topology, *, eta: float = 8.0, t_pre: float, dt: float | None = None,
                 gain_max: float | None = None):
        if not eta > 0:
            raise ValueError(f"eta = {eta:g} must be > 0")
        if not t_pre > 0:
            raise ValueError(f"t_pre = {t_pre:g} s must be > 0")
        if gain_max is not None and not gain_max > 0:
            raise ValueError(f"gain_max = {gain_max:g} [1/s] must be > 0")
        self.topology = topology
        self.eta = float(eta)
        self.t_pre = float(t_pre)
        self.gain_cap = np.inf if dt is None else 1.0 / (dt * float(np.diag(topology.H).max()))
        if gain_max is not None:
            self.gain_cap = min(self.gain_cap, float(gain_max))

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

    def slope(self, delta: np.ndarray) -> np.ndarray:
        """|d u_i / d delta_i| bound per entry [1/s]: the gain cap (infinite without one)."""
        return np.full_like(delta, self.gain_cap)

    def slope_at_zero(self) -> float:
        """The largest gain the law reaches [1/s]: its cap (infinite without one)."""
        return float(self.gain_cap)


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

    def slope_at_zero(self) -> float:
        """d u_i / d delta_i at consensus [1/s]: k."""
        return self.k

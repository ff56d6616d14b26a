"""Bandwidth-matched gains: every law as fast as the vehicle's inner loop allows, and no faster.

A law flown directly as the velocity command closes an outer loop around the inner
velocity loop. Linearised, follower i's error moves as d delta / dt = -H S delta, with
S the diagonal of slopes d u_i / d delta_i; the outer loop's rate is at most
rho(H) max S, and it stays well inside the inner loop's bandwidth omega_v when

    rho(H) * slope <= omega_v / separation,

the same rule the direct PTF realisation applies to its tanh layer (``boundary_layer =
"auto"``). :func:`slope_budget` is that bound; :func:`matched_gains` gives each law
gains whose slope stays within it wherever the command is not saturated (where it
is, the command's slope is zero). Pure numpy/scipy: no simulator here.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.optimize import brentq

from .baselines import sig_core
from .graph import Topology


def spectral_radius(topology: Topology) -> float:
    """rho(H) = max |lambda(H)|, H = L + diag(b)."""
    return float(np.max(np.abs(np.linalg.eigvals(topology.H))))


def slope_budget(topology: Topology, *, inner_bandwidth: float, separation: float) -> float:
    """Largest law slope d u_i / d delta_i [1/s]: omega_v / (separation * rho(H))."""
    if not inner_bandwidth > 0 or not separation > 0:
        raise ValueError("inner_bandwidth [rad/s] and separation must be > 0")
    return float(inner_bandwidth / (separation * spectral_radius(topology)))


#: Errors [m] the slope is checked at: 0 and 4000 points from 1 um to 1 km.
_GRID = np.concatenate([[0.0], np.geomspace(1e-6, 1e3, 4000)])
_GRID.flags.writeable = False


def _grid_ok(shape, lam: float, layer: float, budget: float, speed_max: float) -> bool:
    """Whether the slope of lam * shape(., layer) stays <= budget wherever lam * u <= speed_max."""
    d = _GRID
    u, du = shape(d, layer)
    inside = lam * u <= speed_max
    inside[0] = True
    steepest = float((lam * du[inside]).max())
    out = np.flatnonzero(~inside)
    if out.size:  # the saturation edge itself, where a growing slope is largest
        j = out[0]
        edge = brentq(lambda x: lam * shape(np.array([x]), layer)[0][0] - speed_max, d[j - 1], d[j],
                      xtol=1e-15, rtol=1e-13)
        steepest = max(steepest, float(lam * shape(np.array([edge]), layer)[1][0]))
    return steepest <= budget * (1.0 + 1e-9)


def _bisect_largest(ok, lo: float, hi: float, *, log: bool) -> float:
    """The largest x in [lo, hi] with ok(x), for ok true at lo and monotone (true, then false)."""
    if ok(hi):
        return hi
    for _ in range(200):
        mid = np.sqrt(lo * hi) if log else 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        if hi - lo <= 1e-9 * hi:
            break
    return float(lo)


#: Share of the largest gain scale a law with a growing slope term is flown at: 0.9 costs
#: its finite-time terms 10 % of their gain and frees about 7 % of the budget at the
#: saturation edge (the edge slope scales as lam^(2/3) for eq. 13 with alpha = 1.5 and as
#: lam^(9/13) for eq. 33 with a/b = 4/9), which the layer needs to keep consensus stiff.
SCALE_SHARE = 0.9


def _scale_and_share(shape, layer_for, budget: float, speed_max: float) -> tuple[float, float, float]:
    """Gain scale lam, consensus share and layer of a law with a growing slope term.

    First lam_max, the largest scale whose growing term fits the budget up to saturation
    (with the steep-at-zero terms made negligible, share 1e-3); the law gets
    SCALE_SHARE lam_max, which leaves the rest of the budget near saturation to the
    terms steep at zero, and then the largest share of the budget at consensus for
    which the total slope still fits.
    """
    def fits(lam, share):
        return _grid_ok(shape, lam, layer_for(lam, share * budget), budget, speed_max)

    if not fits(1e-9, 1e-3):
        raise ValueError("no gain scale keeps the slope within the budget")
    lam = SCALE_SHARE * _bisect_largest(lambda x: fits(x, 1e-3), 1e-9, 1e3, log=True)
    share = _bisect_largest(lambda x: fits(lam, x), 1e-3, 1.0, log=False)
    return lam, share, layer_for(lam, share * budget)


def matched_gains(kind: str, params: dict, *, slope_max: float, speed_max: float) -> dict:
    """Gains for a law flown directly (see :func:`_matched_gains`); designed once per argument set."""
    return dict(_matched_cached(kind, tuple(sorted(params.items())), float(slope_max), float(speed_max)))


@lru_cache(maxsize=64)
def _matched_cached(kind: str, params: tuple, slope_max: float, speed_max: float) -> tuple:
    # the design bisects over a 4001-point grid (tens of ms); every flight and preview of
    # a controller asks for the same gains
    return tuple(_matched_gains(kind, dict(params), slope_max=slope_max, speed_max=speed_max).items())


def _matched_gains(kind: str, params: dict, *, slope_max: float, speed_max: float) -> dict:
    """Gains for a law flown directly: its slope within ``slope_max`` [1/s] below ``speed_max`` [m/s].

    - ``linear``: k = slope_max.
    - ``tv_prescribed``: eta and t_pre as given, the gain eta / (t_pre - t) capped at
      slope_max (``gain_max``).
    - ``fixed_time`` (eq. 33) and ``ptf`` (eq. 13): the exponents and the ratios of the
      gains kept, all gains scaled by one factor lambda, the discontinuous terms
      smoothed over a layer (tanh, and the linear core of sig^(1 - a/b)). Their slope
      grows with the error (sig^alpha, sig^(1 + a/b)): lambda is 0.9 of the largest for
      which that term's slope stays within slope_max up to where the command saturates
      (:data:`SCALE_SHARE`); the layer then gives consensus the largest share of
      slope_max for which the total slope is nowhere above slope_max (checked on a grid
      of errors from 1 um to 1 km and at the saturation edge). ``share`` is reported
      with the gains.

    Returns the law's keyword arguments, with ``share`` for fixed_time and ptf (pop it
    before building the law); ``{"c", "alpha", "boundary_layer", "share"}`` for ptf.
    """
    if not slope_max > 0 or not speed_max > 0:
        raise ValueError("slope_max [1/s] and speed_max [m/s] must be > 0")
    if kind == "linear":
        return {"k": float(slope_max)}
    if kind == "tv_prescribed":
        return {"eta": float(params["eta"]), "t_pre": float(params["t_pre"]), "gain_max": float(slope_max)}
    if kind == "ptf":
        alpha = float(params["alpha"])

        def shape(d, phi):
            return np.tanh(d / phi) + d ** alpha, _tanh_slope(d, phi) + alpha * d ** (alpha - 1.0)

        c, share, layer = _scale_and_share(shape, lambda lam, s0: lam / s0, slope_max, speed_max)
        return {"c": c, "alpha": alpha, "boundary_layer": float(layer), "share": share}
    if kind != "fixed_time":
        raise ValueError(f"no matched gains for kind {kind!r}")
    a, b = float(params["a"]), float(params["b"])
    a1, b1, g1 = float(params["a1"]), float(params["b1"]), float(params["g1"])
    r = a / b

    def shape(d, phi):
        dcore = np.where(d < phi, phi ** -r, (1.0 - r) * np.maximum(d, phi) ** -r)  # of sig_core
        u = a1 * sig_core(d, 1.0 - r, phi) + b1 * d ** (1.0 + r) + g1 * np.tanh(d / phi)
        du = a1 * dcore + b1 * (1.0 + r) * d ** r + g1 * _tanh_slope(d, phi)
        return u, du

    lam, share, layer = _scale_and_share(shape, lambda lam, s0: fixed_time_layer(lam * a1, lam * g1, r, s0),
                                         slope_max, speed_max)
    return {"a": a, "b": b, "a1": lam * a1, "b1": lam * b1, "g1": lam * g1, "sign": "tanh",
            "boundary_layer": float(layer), "share": share}


def _tanh_slope(d: np.ndarray, phi: float) -> np.ndarray:
    """d/dd tanh(d / phi) = 1 / (phi cosh(d / phi)^2), cosh's argument capped where it overflows."""
    return 1.0 / (phi * np.cosh(np.minimum(d / phi, 300.0)) ** 2)


def fixed_time_layer(a1: float, g1: float, r: float, slope0: float) -> float:
    """The tanh layer [m] for which the fixed-time law's slope at zero, a1 layer^(-r) + g1 / layer, is ``slope0``.

    The left side falls monotonically with the layer, so the root is unique; with
    a1 = g1 = 0 nothing needs smoothing and any layer serves (1 m is returned).
    """
    if a1 + g1 == 0:
        return 1.0

    def excess(phi: float) -> float:
        return a1 * phi ** -r + g1 / phi - slope0

    hi = 1.0
    while excess(hi) > 0:
        hi *= 2.0
    lo = hi / 2.0
    while excess(lo) <= 0:
        lo /= 2.0
    return float(brentq(excess, lo, hi, xtol=1e-14, rtol=1e-12)) * (1.0 + 1e-9)  # the safe side


def matched_at_zero(kind: str, params: dict, *, slope0: float) -> dict:
    """Gains whose linearisation at consensus has slope ``slope0`` [1/s], the rest as given.

    For laws on reference states (no vehicle in their loop): ``slope0`` is the PTF
    reference layer's c / layer, so every law leaves the same lag behind a moving leader
    near consensus. linear: k = slope0; tv_prescribed: gain capped at slope0;
    fixed_time: the published gains, the tanh layer from :func:`fixed_time_layer`.
    """
    if not slope0 > 0:
        raise ValueError("slope0 [1/s] must be > 0")
    if kind == "linear":
        return {"k": float(slope0)}
    if kind == "tv_prescribed":
        return {"eta": float(params["eta"]), "t_pre": float(params["t_pre"]), "gain_max": float(slope0)}
    if kind != "fixed_time":
        raise ValueError(f"no matched gains for kind {kind!r}")
    p = {k: float(params[k]) for k in ("a", "b", "a1", "b1", "g1")}
    return {**p, "sign": "tanh",
            "boundary_layer": fixed_time_layer(p["a1"], p["g1"], p["a"] / p["b"], slope0)}

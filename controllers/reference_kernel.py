"""Compiled (numba) twins of the reference layer of :mod:`ptf_controllers.reference`.

:func:`advance_law` is :meth:`ReferenceTracking.advance <ptf_controllers.reference.ReferenceTracking.advance>`
for every law it knows: the same substep rule and the same expressions as the numpy
code, with explicit loops over followers and axes, so that the many short substeps the
reference layer needs on a poorly connected graph cost one call per interval. A law is
named by an int code and a float64 vector of its constants, ``lp``, which
:func:`kernel_spec` produces from a law object:

==================  ==========================================  ==========================
code                law                                         ``lp``
==================  ==========================================  ==========================
LAW_PTF_TANH        :class:`~ptf_controllers.ptf.PTFLaw`,       (c, alpha, boundary_layer)
                    sign "tanh" (eq. 13, Remark 4)
LAW_FIXED_TIME      :class:`~ptf_controllers.baselines.         (a, b, a1, b1, g1,
                    FixedTimeLaw`, sign "tanh" (eq. 33)         boundary_layer)
LAW_TV_PRESCRIBED   :class:`~ptf_controllers.baselines.         (eta, t_pre, gain_cap)
                    TVPrescribedLaw` (eq. 34)
LAW_LINEAR          :class:`~ptf_controllers.baselines.         (k,)
                    LinearConsensusLaw`
==================  ==========================================  ==========================

Laws with exact sgn (no bounded slope) and user laws have no code: the numpy code runs
them. :func:`leader_estimate_into` is the leader's alpha-beta tracker
(:meth:`ReferenceTracking.leader_estimate`) on a small state vector, and
:func:`braking_gain_into` the tracking law, so that a whole law period can be compiled.

The numpy code is the reference; tests/test_reference.py compares the two. They differ
only in the last bits: numpy sums H @ r in BLAS (in its own order, with fused
multiply-adds) where the loops here sum left to right, and numpy's vectorised pow and
tanh may differ from the C library's by an ulp or two. Where numpy replaces pow by
an exact operation for a scalar exponent (0.5: sqrt, 2: a square, -1: a reciprocal),
:func:`_scalar_pow` does the same. Imported only where numba is available and the numpy
backend is not forced (``PTF_MUJOCO_NO_JIT``).
"""

from __future__ import annotations

import math

import numpy as np

from .jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402

from .baselines import FixedTimeLaw, LinearConsensusLaw, TVPrescribedLaw  # noqa: E402
from .ptf import PTFLaw  # noqa: E402

#: Law codes of :func:`advance_law` (``kind``); the layout of each ``lp`` is in the module docstring.
LAW_PTF_TANH = 0
LAW_FIXED_TIME = 1
LAW_TV_PRESCRIBED = 2
LAW_LINEAR = 3


def kernel_spec(law) -> tuple[int, np.ndarray] | None:
    """(kind, lp) of ``law`` for :func:`advance_law`, or None where it has no compiled twin.

    Only the exact classes are recognised (a subclass may change the law), and only with
    a bounded slope: PTFLaw and FixedTimeLaw with sign "tanh", TVPrescribedLaw,
    LinearConsensusLaw. Anything else (exact sgn, a user law) gives None.

    Parameters
    ----------
    law : object
        A formation law (``law(t, p_bar, p0)`` with ``slope(delta)``).

    Returns
    -------
    (int, (m,) float64 ndarray) or None
        The law code and its constants, in the layout of the module docstring.
    """
    cls = type(law)
    if cls is PTFLaw:
        if law.sign != "tanh":
            return None
        return LAW_PTF_TANH, np.array([law.c, law.alpha, law.boundary_layer], dtype=np.float64)
    if cls is FixedTimeLaw:
        if law.sign != "tanh":
            return None
        return LAW_FIXED_TIME, np.array([law.a, law.b, law.a1, law.b1, law.g1, law.boundary_layer],
                                        dtype=np.float64)
    if cls is TVPrescribedLaw:
        return LAW_TV_PRESCRIBED, np.array([law.eta, law.t_pre, law.gain_cap], dtype=np.float64)
    if cls is LinearConsensusLaw:
        return LAW_LINEAR, np.array([law.k], dtype=np.float64)
    return None


@njit(cache=True)
def _scalar_pow(x, y):  # pragma: no cover - compiled
    """x ** y as numpy computes ``array ** y`` for a float scalar y (exact forms for 0.5, 2, -1)."""
    if y == 0.5:
        return math.sqrt(x)
    if y == 2.0:
        return x * x
    if y == -1.0:
        return 1.0 / x
    return x ** y


@njit(cache=True)
def _sign(x):  # pragma: no cover - compiled
    """np.sign for a float: -1, 0 or 1."""
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@njit(cache=True)
def advance_law(kind, H, b, r, p0, t, lp, h_max, dt):  # pragma: no cover - compiled
    """Advance the references r over [t, t + dt] in place under law ``kind``, with p0 held.

    The substep rule of :meth:`ReferenceTracking.advance`: explicit Euler steps of
    h = min(dt - s, h_max, 1 / (max slope * max_i H_ii)), the slope bound evaluated at
    the step's start. The bounds of the PTF and fixed-time laws grow with |delta|, so
    their largest is evaluated once, at the largest |delta_ia|: numpy's maximum over
    all entries, up to the last ulp of pow.

    Parameters
    ----------
    kind : int
        LAW_PTF_TANH, LAW_FIXED_TIME, LAW_TV_PRESCRIBED or LAW_LINEAR.
    H : (N, N) float64 ndarray
        L + B of the graph in force over the interval.
    b : (N,) float64 ndarray
        Leader links b_i of that graph.
    r : (N, n) float64 ndarray
        Reference states [m]; overwritten with their values at t + dt.
    p0 : (n,) float64 ndarray
        Leader position, held over the interval [m].
    t : float
        Start of the interval [s] (the time-varying law's gain depends on it).
    lp : (m,) float64 ndarray
        The law's constants (:func:`kernel_spec`).
    h_max : float
        Longest substep [s].
    dt : float
        Length of the interval [s].

    Returns
    -------
    int
        The number of substeps taken.
    """
    n_f, n = r.shape
    dmax = 0.0
    for i in range(n_f):
        if H[i, i] > dmax:
            dmax = H[i, i]
    # each law's constants, computed from lp by the same operations as its numpy code
    c = e_pow = e_slope = inv_phi = phi = 0.0
    a1 = b1 = g1 = ratio = ex_core = ex_high = core_gain = slope_base = slope_high = slope_layer = 0.0
    eta = t_pre = cap = 0.0
    if kind == LAW_PTF_TANH:
        c, e_pow, phi = lp[0], lp[1], lp[2]
        e_slope = e_pow - 1.0
        inv_phi = 1.0 / phi
    elif kind == LAW_FIXED_TIME:
        ratio = lp[0] / lp[1]
        a1, b1, g1, phi = lp[2], lp[3], lp[4], lp[5]
        ex_core = 1.0 - ratio
        ex_high = 1.0 + ratio
        core_gain = phi ** (ex_core - 1.0)  # sig_core's slope inside the layer
        slope_base = a1 * phi ** -ratio
        slope_high = b1 * (1.0 + ratio)
        slope_layer = g1 / phi
    elif kind == LAW_TV_PRESCRIBED:
        eta, t_pre, cap = lp[0], lp[1], lp[2]
    elif kind == LAW_LINEAR:
        c = lp[0]
    else:
        raise ValueError("advance_law: unknown law code")
    delta = np.empty((n_f, n))
    s = 0.0
    count = 0
    while s < dt * (1.0 - 1e-12):
        d_top = 0.0  # max |delta_ia| (NaN if any is)
        for i in range(n_f):
            for a in range(n):
                acc = 0.0
                for j in range(n_f):
                    acc += H[i, j] * r[j, a]
                d = acc - b[i] * p0[a]
                delta[i, a] = d
                if abs(d) > d_top or d != d:
                    d_top = abs(d)
        # the law's largest slope bound; those of PTF and fixed-time grow with |delta|,
        # so it is the bound at the largest |delta_ia| (numpy takes the largest of all)
        if kind == LAW_TV_PRESCRIBED:
            steep = cap
        elif kind == LAW_LINEAR:
            steep = c
        elif kind == LAW_PTF_TANH:
            steep = c * (inv_phi + e_pow * _scalar_pow(d_top, e_slope))
        else:
            steep = slope_base + slope_high * _scalar_pow(d_top, ratio) + slope_layer
        steep *= dmax
        if steep == math.inf:
            raise ValueError("the law's slope bound is infinite: the reference layer needs a bounded slope")
        h = dt - s
        if h_max < h:
            h = h_max
        if steep > 0 and 1.0 / steep < h:
            h = 1.0 / steep
        # u = law(t + s, r, p0), then r + h u
        if kind == LAW_PTF_TANH:
            for i in range(n_f):
                for a in range(n):
                    d = delta[i, a]
                    u = -c * (math.tanh(d / phi) + _scalar_pow(abs(d), e_pow) * _sign(d))
                    r[i, a] += h * u
        elif kind == LAW_FIXED_TIME:
            for i in range(n_f):
                for a in range(n):
                    e = -delta[i, a]
                    ae = abs(e)
                    sg = _sign(e)
                    core = e * core_gain if ae < phi else _scalar_pow(ae, ex_core) * sg
                    u = a1 * core + b1 * (_scalar_pow(ae, ex_high) * sg) + g1 * math.tanh(e / phi)
                    r[i, a] += h * u
        else:
            if kind == LAW_LINEAR:
                k = c
            else:
                tt = t + s
                if tt >= t_pre:
                    k = 0.0
                else:
                    k = eta / (t_pre - tt)
                    if cap < k:
                        k = cap
            if k != 0.0:  # a zero gain commands nothing (numpy returns zeros)
                for i in range(n_f):
                    for a in range(n):
                        r[i, a] += h * (-k * delta[i, a])
        s += h
        count += 1
    return count


@njit(cache=True)
def advance_ptf_tanh(H, b, r, p0, c, alpha, phi, h_max, dt):  # pragma: no cover - compiled
    """:func:`advance_law` for the PTF law with tanh (gains c, alpha, layer phi); returns the substep count."""
    lp = np.empty(3)
    lp[0], lp[1], lp[2] = c, alpha, phi
    return advance_law(LAW_PTF_TANH, H, b, r, p0, 0.0, lp, h_max, dt)


@njit(cache=True)
def leader_estimate_into(state, p0, bandwidth, dt, out):  # pragma: no cover - compiled
    """One step of the leader's alpha-beta tracker (:meth:`ReferenceTracking.leader_estimate`).

    Parameters
    ----------
    state : (2 n + 1,) float64 ndarray
        The tracker: estimated position [m] in ``state[:n]``, velocity [m/s] in
        ``state[n:2n]``, and ``state[2n]`` nonzero once started; updated in place. All
        zeros is a tracker that starts at the next measurement.
    p0 : (n,) float64 ndarray
        Measured leader position [m].
    bandwidth : float
        omega_f [rad/s] (a tracker is set; without one the measurement is used as it is).
    dt : float
        Time since the last measurement [s].
    out : (n,) float64 ndarray
        Receives the estimated position [m].
    """
    n = p0.shape[0]
    if state[2 * n] == 0.0:  # the first measurement, at rest
        for a in range(n):
            state[a] = p0[a]
            state[n + a] = 0.0
            out[a] = p0[a]
        state[2 * n] = 1.0
        return
    wdt = bandwidth * dt
    gain_p = 2.0 * wdt
    gain_v = wdt * wdt / dt
    for a in range(n):
        predicted = state[a] + dt * state[n + a]
        residual = p0[a] - predicted
        state[a] = predicted + gain_p * residual
        state[n + a] = state[n + a] + gain_v * residual
        out[a] = state[a]


@njit(cache=True)
def braking_gain_into(e, k, a, out):  # pragma: no cover - compiled
    """:func:`ptf_controllers.reference.braking_gain` of e (N, n), written into out."""
    e_lin = a / (k * k)
    for i in range(e.shape[0]):
        s = 0.0
        for j in range(e.shape[1]):
            s += e[i, j] * e[i, j]
        norm = math.sqrt(s)
        if norm <= e_lin:
            scale = k
        else:
            scale = math.sqrt(2.0 * a * max(norm - 0.5 * e_lin, 0.0)) / norm
        for j in range(e.shape[1]):
            out[i, j] = e[i, j] * scale

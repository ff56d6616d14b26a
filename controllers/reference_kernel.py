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

Within a law period the substeps cost what tanh and pow cost (about three quarters of
the time on the hexagon graph): each law has its own substep loop, H @ r runs over the
nonzero entries of H only, and a saturated tanh is not called, all without changing a
bit of the result (tests/test_reference.py pins the loops to their earlier, plain form).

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


#: |x| from which the C library's tanh(x) is exactly +-1.0 in double precision. glibc's tanh
#: (the fdlibm code) returns +-(1 - tiny), which rounds to +-1.0, for every |x| >= 22 (its
#: high-word test 0x40360000 is 22.0 exactly); mathematically tanh(x) is within half an ulp
#: of 1 from x = 55 ln(2) / 2 = 19.06 on. tests/test_reference.py checks the compiled tanh
#: at and around this threshold double by double.
TANH_SATURATION = 22.0


@njit(cache=True)
def _row_lists(H, ptr, cols, vals):  # pragma: no cover - compiled
    """The entries of H that can change H @ r, row by row, in increasing column order.

    A zero H_ij times a finite r_ja is +-0.0, and adding +-0.0 to the running sum
    changes nothing: the sum starts at +0.0, x + y is -0.0 only where x and y both are
    (round to nearest), so the sum is never -0.0, and +0.0 + -0.0 = +0.0. Skipping those
    products gives the left-to-right sum bit for bit. Only a non-finite r_ja makes
    0 * r_ja count (NaN): a kept entry H_kj != 0 turns row k non-finite then, which the
    substep loops see in the maximum (and hand the interval to :func:`_full_rows_loop`),
    except where column j has no nonzero entry at all (nothing would show it): such a
    column is kept in every row. On a graph with every H_jj > 0 there is none.

    Parameters
    ----------
    H : (N, N) float64 ndarray
        L + B.
    ptr : (2 N + 1,) int64 ndarray
        Out: row i's entries are ``cols[ptr[i]:ptr[i + 1]]`` (the last N are scratch).
    cols : (N * N,) int64 ndarray
        Out: their column indices j.
    vals : (N * N,) float64 ndarray
        Out: their values H_ij.
    """
    n_f = H.shape[0]
    seen = ptr[n_f + 1:]
    for j in range(n_f):
        seen[j] = 0
    for i in range(n_f):
        for j in range(n_f):
            if H[i, j] != 0.0:
                seen[j] = 1
    k = 0
    for i in range(n_f):
        ptr[i] = k
        for j in range(n_f):
            if H[i, j] != 0.0 or seen[j] == 0:
                cols[k] = j
                vals[k] = H[i, j]
                k += 1
    ptr[n_f] = k


@njit(cache=True, inline="always")
def _local_error(ptr, cols, vals, bp, r, delta):  # pragma: no cover - compiled
    """delta = H @ r - b p0^T over :func:`_row_lists`'s entries, left to right over j; returns max |delta_ia|.

    Where every entry comes out finite, delta and the maximum are those of the full sums
    bit for bit (:func:`_row_lists`); a non-finite maximum (NaN where an entry is) tells
    the caller to sum the full rows instead (:func:`_full_rows_loop`). Inlined into the
    substep loops, which then call nothing but tanh and pow.

    Parameters
    ----------
    ptr, cols, vals : ndarray
        :func:`_row_lists` of H.
    bp : (N, n) float64 ndarray
        b_i p0_a.
    r : (N, n) float64 ndarray
        Reference states [m].
    delta : (N, n) float64 ndarray
        Out: the local errors [m].

    Returns
    -------
    float
        max_ia |delta_ia| [m] (NaN if any is).
    """
    n_f, n = r.shape
    d_top = 0.0
    if n == 3:  # the vehicles' case: the three axes' sums side by side
        for i in range(n_f):
            acc0 = acc1 = acc2 = 0.0
            for k in range(ptr[i], ptr[i + 1]):
                v = vals[k]
                j = cols[k]
                acc0 += v * r[j, 0]
                acc1 += v * r[j, 1]
                acc2 += v * r[j, 2]
            d0 = acc0 - bp[i, 0]
            d1 = acc1 - bp[i, 1]
            d2 = acc2 - bp[i, 2]
            delta[i, 0] = d0
            delta[i, 1] = d1
            delta[i, 2] = d2
            if abs(d0) > d_top or d0 != d0:
                d_top = abs(d0)
            if abs(d1) > d_top or d1 != d1:
                d_top = abs(d1)
            if abs(d2) > d_top or d2 != d2:
                d_top = abs(d2)
        return d_top
    for i in range(n_f):
        for a in range(n):
            acc = 0.0
            for k in range(ptr[i], ptr[i + 1]):
                acc += vals[k] * r[cols[k], a]
            d = acc - bp[i, a]
            delta[i, a] = d
            if abs(d) > d_top or d != d:
                d_top = abs(d)
    return d_top


@njit(cache=True, inline="always")
def _step_length(steep, s, h_max, dt):  # pragma: no cover - compiled
    """The substep from s [s]: min(dt - s, h_max, 1 / steep), steep the slope bound times max_i H_ii [1/s]."""
    if steep == math.inf:
        raise ValueError("the law's slope bound is infinite: the reference layer needs a bounded slope")
    h = dt - s
    if h_max < h:
        h = h_max
    if steep > 0 and 1.0 / steep < h:
        h = 1.0 / steep
    return h


@njit(cache=True)
def _tanh(x):  # pragma: no cover - compiled
    """math.tanh(x), its exact +-1.0 from |x| >= TANH_SATURATION on given without the call."""
    if x >= TANH_SATURATION:
        return 1.0
    if x <= -TANH_SATURATION:
        return -1.0
    return math.tanh(x)


# The substep loops of the four laws. Each returns (s, count, finished): the time reached,
# the substeps taken, and False where a non-finite local error stopped it before the
# substep at s (r is then as that substep found it, and _full_rows_loop goes on from there).
@njit(cache=True)
def _ptf_tanh_loop(ptr, cols, vals, bp, r, delta, lp, dmax, h_max, dt):  # pragma: no cover - compiled
    """The substeps of :func:`advance_law` for LAW_PTF_TANH."""
    n_f, n = r.shape
    c, e_pow, phi = lp[0], lp[1], lp[2]
    e_slope = e_pow - 1.0
    inv_phi = 1.0 / phi
    s = 0.0
    count = 0
    while s < dt * (1.0 - 1e-12):
        d_top = _local_error(ptr, cols, vals, bp, r, delta)
        if not d_top < math.inf:
            return s, count, False
        steep = c * (inv_phi + e_pow * _scalar_pow(d_top, e_slope))
        h = _step_length(steep * dmax, s, h_max, dt)
        # |d| <= d_top gives |d| / phi <= d_top / phi (division rounds monotonically):
        # below the threshold no entry's tanh saturates, and none is tested
        if d_top / phi >= TANH_SATURATION:
            for i in range(n_f):
                for a in range(n):
                    d = delta[i, a]
                    u = -c * (_tanh(d / phi) + _scalar_pow(abs(d), e_pow) * _sign(d))
                    r[i, a] += h * u
        else:
            for i in range(n_f):
                for a in range(n):
                    d = delta[i, a]
                    u = -c * (math.tanh(d / phi) + _scalar_pow(abs(d), e_pow) * _sign(d))
                    r[i, a] += h * u
        s += h
        count += 1
    return s, count, True


@njit(cache=True)
def _fixed_time_loop(ptr, cols, vals, bp, r, delta, lp, dmax, h_max, dt):  # pragma: no cover - compiled
    """The substeps of :func:`advance_law` for LAW_FIXED_TIME."""
    n_f, n = r.shape
    ratio = lp[0] / lp[1]
    a1, b1, g1, phi = lp[2], lp[3], lp[4], lp[5]
    ex_core = 1.0 - ratio
    ex_high = 1.0 + ratio
    core_gain = phi ** (ex_core - 1.0)  # sig_core's slope inside the layer
    slope_base = a1 * phi ** -ratio
    slope_high = b1 * (1.0 + ratio)
    slope_layer = g1 / phi
    s = 0.0
    count = 0
    while s < dt * (1.0 - 1e-12):
        d_top = _local_error(ptr, cols, vals, bp, r, delta)
        if not d_top < math.inf:
            return s, count, False
        steep = slope_base + slope_high * _scalar_pow(d_top, ratio) + slope_layer
        h = _step_length(steep * dmax, s, h_max, dt)
        saturating = d_top / phi >= TANH_SATURATION  # as in _ptf_tanh_loop, with |e| = |d|
        for i in range(n_f):
            for a in range(n):
                e = -delta[i, a]
                ae = abs(e)
                sg = _sign(e)
                core = e * core_gain if ae < phi else _scalar_pow(ae, ex_core) * sg
                th = _tanh(e / phi) if saturating else math.tanh(e / phi)
                u = a1 * core + b1 * (_scalar_pow(ae, ex_high) * sg) + g1 * th
                r[i, a] += h * u
        s += h
        count += 1
    return s, count, True


@njit(cache=True, inline="always")
def _linear_gain(kind, k_linear, eta, t_pre, cap, tt):  # pragma: no cover - compiled
    """The gain of LAW_LINEAR (``k_linear``) or of LAW_TV_PRESCRIBED at time ``tt``:
    eta / (t_pre - tt) capped at ``cap``, and 0 from t_pre on."""
    if kind == LAW_LINEAR:
        return k_linear
    if tt >= t_pre:
        return 0.0
    k = eta / (t_pre - tt)
    return cap if cap < k else k


@njit(cache=True)
def _linear_loop(ptr, cols, vals, bp, r, delta, kind, lp, t, dmax, h_max, dt):  # pragma: no cover - compiled
    """The substeps of :func:`advance_law` for LAW_LINEAR and LAW_TV_PRESCRIBED."""
    n_f, n = r.shape
    eta = t_pre = cap = 0.0
    if kind == LAW_LINEAR:
        steep = lp[0] * dmax
    else:
        eta, t_pre, cap = lp[0], lp[1], lp[2]
        steep = cap * dmax
    s = 0.0
    count = 0
    while s < dt * (1.0 - 1e-12):
        k = _linear_gain(kind, lp[0], eta, t_pre, cap, t + s)
        if k != 0.0:  # a zero gain commands nothing (numpy returns zeros), whatever delta is
            d_top = _local_error(ptr, cols, vals, bp, r, delta)
            if not d_top < math.inf:
                return s, count, False
            h = _step_length(steep, s, h_max, dt)  # a constant bound: delta does not enter
            for i in range(n_f):
                for a in range(n):
                    r[i, a] += h * (-k * delta[i, a])
        else:
            h = _step_length(steep, s, h_max, dt)
        s += h
        count += 1
    return s, count, True


@njit(cache=True)
def _full_rows_loop(kind, H, b, r, p0, t, lp, h_max, dt, s, count):  # pragma: no cover - compiled
    """The substeps of :func:`advance_law` from s on (``count`` taken), every H_ij summed.

    The loop of the four laws as it reads without the row lists: where a reference or
    p0 is not finite, 0 * r_ja is NaN and the full sums are what the substep rule means.
    Returns the substep count at dt.
    """
    n_f, n = r.shape
    dmax = 0.0
    for i in range(n_f):
        if H[i, i] > dmax:
            dmax = H[i, i]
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
        core_gain = phi ** (ex_core - 1.0)
        slope_base = a1 * phi ** -ratio
        slope_high = b1 * (1.0 + ratio)
        slope_layer = g1 / phi
    elif kind == LAW_TV_PRESCRIBED:
        eta, t_pre, cap = lp[0], lp[1], lp[2]
    else:
        c = lp[0]
    delta = np.empty((n_f, n))
    while s < dt * (1.0 - 1e-12):
        d_top = 0.0
        for i in range(n_f):
            for a in range(n):
                acc = 0.0
                for j in range(n_f):
                    acc += H[i, j] * r[j, a]
                d = acc - b[i] * p0[a]
                delta[i, a] = d
                if abs(d) > d_top or d != d:
                    d_top = abs(d)
        if kind == LAW_TV_PRESCRIBED:
            steep = cap
        elif kind == LAW_LINEAR:
            steep = c
        elif kind == LAW_PTF_TANH:
            steep = c * (inv_phi + e_pow * _scalar_pow(d_top, e_slope))
        else:
            steep = slope_base + slope_high * _scalar_pow(d_top, ratio) + slope_layer
        h = _step_length(steep * dmax, s, h_max, dt)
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
            k = _linear_gain(kind, c, eta, t_pre, cap, t + s)
            if k != 0.0:
                for i in range(n_f):
                    for a in range(n):
                        r[i, a] += h * (-k * delta[i, a])
        s += h
        count += 1
    return count


@njit(cache=True)
def advance_law(kind, H, b, r, p0, t, lp, h_max, dt):  # pragma: no cover - compiled
    """Advance the references r over [t, t + dt] in place under law ``kind``, with p0 held.

    The substep rule of :meth:`ReferenceTracking.advance`: explicit Euler steps of
    h = min(dt - s, h_max, 1 / (max slope * max_i H_ii)), the slope bound evaluated at
    the step's start. The bounds of the PTF and fixed-time laws grow with |delta|, so
    their largest is evaluated once, at the largest |delta_ia|: numpy's maximum over
    all entries, up to the last ulp of pow.

    Each substep sums H @ r left to right over j, over the nonzero entries of H only,
    which leaves every bit as the full sums give it (:func:`_row_lists`; where a value
    is not finite the full sums run, :func:`_full_rows_loop`); each law runs its own
    loop; where an entry's tanh saturates, its exact +-1.0 is taken without the call
    (:data:`TANH_SATURATION`).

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
    if kind != LAW_PTF_TANH and kind != LAW_FIXED_TIME and kind != LAW_TV_PRESCRIBED and kind != LAW_LINEAR:
        raise ValueError("advance_law: unknown law code")
    n_f, n = r.shape
    dmax = 0.0
    for i in range(n_f):
        if H[i, i] > dmax:
            dmax = H[i, i]
    ptr = np.empty(2 * n_f + 1, dtype=np.int64)
    cols = np.empty(n_f * n_f, dtype=np.int64)
    vals = np.empty(n_f * n_f)
    bp = np.empty((n_f, n))
    delta = np.empty((n_f, n))
    _row_lists(H, ptr, cols, vals)
    for i in range(n_f):
        for a in range(n):
            bp[i, a] = b[i] * p0[a]
    if kind == LAW_PTF_TANH:
        s, count, finished = _ptf_tanh_loop(ptr, cols, vals, bp, r, delta, lp, dmax, h_max, dt)
    elif kind == LAW_FIXED_TIME:
        s, count, finished = _fixed_time_loop(ptr, cols, vals, bp, r, delta, lp, dmax, h_max, dt)
    else:
        s, count, finished = _linear_loop(ptr, cols, vals, bp, r, delta, kind, lp, t, dmax, h_max, dt)
    if finished:
        return count
    return _full_rows_loop(kind, H, b, r, p0, t, lp, h_max, dt, s, count)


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

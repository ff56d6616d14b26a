"""Compiled (numba) twin of :meth:`ptf_controllers.reference.ReferenceTracking.advance` for
the PTF law with tanh smoothing.

The same substep rule and the same expressions as the numpy code, with explicit loops
over followers and axes, so that the many short substeps the reference layer needs on
a poorly connected graph cost one call per interval. The numpy code is the reference;
tests/test_reference.py compares the two. Imported only where numba is available and
the numpy backend is not forced (``PTF_MUJOCO_NO_JIT``).
"""

from __future__ import annotations

import math

import numpy as np

from .jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402


@njit(cache=True)
def advance_ptf_tanh(H, b, r, p0, c, alpha, phi, h_max, dt):  # pragma: no cover - compiled
    """Advance references r (N, n) in place over dt with p0 (n,) held; returns the substep count."""
    n_f, n = r.shape
    dmax = 0.0
    for i in range(n_f):
        if H[i, i] > dmax:
            dmax = H[i, i]
    delta = np.empty((n_f, n))
    power = np.empty((n_f, n))
    s = 0.0
    count = 0
    while s < dt * (1.0 - 1e-12):
        steep = 0.0
        for i in range(n_f):
            for a in range(n):
                acc = 0.0
                for j in range(n_f):
                    acc += H[i, j] * r[j, a]
                d = acc - b[i] * p0[a]
                delta[i, a] = d
                pw = abs(d) ** (alpha - 1.0)
                power[i, a] = pw * abs(d)
                sl = c * (1.0 / phi + alpha * pw)
                if sl > steep:
                    steep = sl
        steep *= dmax
        h = dt - s
        if h_max < h:
            h = h_max
        if steep > 0 and 1.0 / steep < h:
            h = 1.0 / steep
        for i in range(n_f):
            for a in range(n):
                d = delta[i, a]
                sg = 1.0 if d > 0 else (-1.0 if d < 0 else 0.0)
                r[i, a] += h * (-c * (math.tanh(d / phi) + power[i, a] * sg))
        s += h
        count += 1
    return count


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

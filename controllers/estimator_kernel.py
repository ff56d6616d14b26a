"""The per-link constant-velocity Kalman filter of :mod:`ptf_controllers.estimator`, compiled.

The same equations as :class:`~ptf_controllers.estimator.LinkKalman` (its module docstring
gives them and their source), one link and one sample at a time, in the same operations
and order, so that the state and covariance are the same bit for bit. The state of L
links is held in arrays the caller owns:

- ``x`` (L, 2, dim): [position, velocity] of each link at its stamp [m, m/s];
- ``c`` (L, 3): P00, P01, P11 of each link at its stamp [m^2, m^2/s, m^2/s^2];
- ``stamp`` (L,): the time of the newest fused sample [s].

Every link is taken as known (it has a prior: :meth:`LinkKalman.start`), as the
localisation's drift filters are from the start of a run.

numba and numpy only: no mujoco, rerun or ptf_mujoco.
"""

from __future__ import annotations

from .jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402


@njit(cache=True)
def kalman_start(x, c, stamp, t):  # pragma: no cover - compiled
    """Every link's prior at time t: at zero, exactly known (``LinkKalman.start`` with zero
    position and velocity and zero sigmas)."""
    for i in range(x.shape[0]):
        for a in range(x.shape[2]):
            x[i, 0, a] = 0.0
            x[i, 1, a] = 0.0
        c[i, 0] = 0.0
        c[i, 1] = 0.0
        c[i, 2] = 0.0
        stamp[i] = t


@njit(cache=True)
def kalman_fuse(x, c, stamp, i, t_m, z, q, r):  # pragma: no cover - compiled
    """Fuse sample ``z`` (dim,) taken at ``t_m`` [s] into link i; False (nothing done) where
    it is older than the link's newest fused sample (``LinkKalman.stale``).

    q: the acceleration density [m^2/s^3]; r: the sample's variance [m^2].
    """
    tau = t_m - stamp[i]
    if tau < 0.0:
        return False
    c0, c1, c2 = c[i, 0], c[i, 1], c[i, 2]
    # predict to the stamp (LinkKalman._fuse_distinct, term for term)
    p00 = c0 + tau * (2.0 * c1 + tau * c2) + q * (tau * tau * tau) / 3.0
    p01 = c1 + tau * c2 + 0.5 * q * tau * tau
    p11 = c2 + q * tau
    S = p00 + r
    ok = S > 0.0
    inv = 1.0 / S if ok else 0.0
    k1 = p01 * inv
    g0 = p00 * inv
    for a in range(x.shape[2]):
        pos = x[i, 0, a] + tau * x[i, 1, a]
        innovation = z[a] - pos
        if r == 0.0:  # exact samples: the position is the sample, to the bit
            x[i, 0, a] = z[a] if ok else pos
        else:
            x[i, 0, a] = pos + g0 * innovation
        x[i, 1, a] = x[i, 1, a] + k1 * innovation
    if r == 0.0:
        c[i, 0] = 0.0 if ok else p00
        c[i, 1] = 0.0 if ok else p01
    else:
        c[i, 0] = p00 * r * inv
        c[i, 1] = p01 * r * inv
    c[i, 2] = p11 - p01 * k1
    stamp[i] = t_m
    return True

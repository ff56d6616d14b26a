"""The rotor mixer: collective thrust and body torques to rotor thrusts, with saturation priority.

One source for the numpy code (:func:`mix`, and :func:`allocate` that the controller
calls every update); the compiled twin in :mod:`ptf_controllers.cascade_kernel` evaluates
the same expressions and is compared with it in tests/test_cascade_kernel.py.
"""

from __future__ import annotations

import numpy as np

from .params import VehicleParams

__all__ = ["mix", "allocate", "collective_range", "max_step"]


def max_step(base: np.ndarray, d: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Largest ``s`` in [0, 1] with ``lo <= base + s d <= hi`` on every rotor.

    Parameters
    ----------
    base : (M, 4) ndarray
        Rotor thrusts already committed, inside ``[lo, hi]`` [N].
    d : (M, 4) ndarray
        Rotor-thrust direction to add [N].
    lo, hi : float
        Rotor thrust limits [N].

    Returns
    -------
    (M,) ndarray
        Scale factor per vehicle [-].
    """
    room = np.where(d > 0.0, hi, lo) - base  # signed room towards the bound d points at
    lim = np.full(d.shape, np.inf)
    np.divide(room, d, out=lim, where=d != 0.0)
    return np.minimum(np.maximum(lim.min(axis=1), 0.0), 1.0)


def allocate(collective: np.ndarray, torque: np.ndarray, alloc_inv: np.ndarray, t_lo: float, t_hi: float,
             lo: float, hi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The mixer's priority scheme (see :func:`mix`) from its precomputed constants.

    Parameters
    ----------
    collective : (M,) ndarray
        Desired collective thrust [N].
    torque : (M, 3) ndarray
        Desired body torques [N m].
    alloc_inv : (4, 4) ndarray
        Inverse of the allocation matrix; columns c_T, c_x, c_y, c_z.
    t_lo, t_hi : float
        Range of the collective that four rotors give at zero torque [N].
    lo, hi : float
        Rotor thrust limits [N].

    Returns
    -------
    thrust : (M, 4) ndarray
        Rotor thrusts [N].
    collective_clipped, rp_scaled, yaw_scaled : (M,) ndarray of bool
        Which priority level was limited.
    """
    coll = np.minimum(np.maximum(collective, t_lo), t_hi)
    base = coll[:, None] * alloc_inv[:, 0]
    d_rp = torque[:, 0:1] * alloc_inv[:, 1] + torque[:, 1:2] * alloc_inv[:, 2]
    s_rp = max_step(base, d_rp, lo, hi)
    base = base + s_rp[:, None] * d_rp
    d_y = torque[:, 2:3] * alloc_inv[:, 3]
    s_y = max_step(base, d_y, lo, hi)
    thrust = np.minimum(np.maximum(base + s_y[:, None] * d_y, lo), hi)
    return thrust, coll != collective, s_rp < 1.0, s_y < 1.0


def collective_range(alloc_inv: np.ndarray, lo: float, hi: float) -> tuple[float, float]:
    """[N] range of the collective T for which T c_T stays within the rotor limits."""
    c_t = alloc_inv[:, 0]
    return float(np.max(lo / c_t)), float(np.min(hi / c_t))


def mix(
    wrench: np.ndarray,
    params: VehicleParams,
    *,
    alloc_inv: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Rotor thrusts for desired collective thrust and body torques, with priorities.

    Scheme, per vehicle (``A`` the allocation matrix, ``c_T, c_x, c_y, c_z`` the columns
    of ``A^-1``, ``[lo, hi]`` the rotor range):

    1. the collective ``T`` is clipped to the range four rotors can give at zero torque,
       ``T c_T`` inside ``[lo, hi]``; it is never reduced further;
    2. roll/pitch: ``f1 = T c_T + s_rp (tau_x c_x + tau_y c_y)`` with the largest
       ``s_rp`` in [0, 1] that keeps every rotor in range (both torques scaled by the
       same factor, so the torque *direction* is kept);
    3. yaw gets what is left: ``f = f1 + s_y tau_z c_z``, largest ``s_y`` in [0, 1].

    So yaw authority is dropped first (down to zero), then roll/pitch are scaled down,
    and the collective is kept exactly whenever it is feasible at all. Unsaturated
    (``s_rp = s_y = 1``, ``T`` in range) this is exactly ``A^-1 [T, tau]``.

    Parameters
    ----------
    wrench : (M, 4) ndarray
        Desired ``[T, tau_x, tau_y, tau_z]``, collective [N] and body torques [N m].
    params : VehicleParams
        Rotor geometry and limits.
    alloc_inv : (4, 4) ndarray, optional
        Precomputed ``inv(params.allocation_matrix())``.

    Returns
    -------
    thrust : (M, 4) ndarray
        Rotor thrusts in ``[thrust_min, thrust_max]`` [N].
    limited : (M,) ndarray of bool
        True where the collective was clipped or any torque was scaled down.
    """
    inv = np.linalg.inv(params.allocation_matrix()) if alloc_inv is None else alloc_inv
    if np.any(inv[:, 0] <= 0):
        raise ValueError("every rotor must contribute positively to collective thrust")
    w = np.asarray(wrench, dtype=float)
    lo, hi = float(params.thrust_min), float(params.thrust_max)
    t_lo, t_hi = collective_range(inv, lo, hi)
    thrust, c_clip, rp, yaw = allocate(w[:, 0], w[:, 1:], inv, t_lo, t_hi, lo, hi)
    return thrust, c_clip | rp | yaw

"""Quaternion to rotation matrix and the vee map of the attitude loop (numpy, plain)."""

from __future__ import annotations

import numpy as np

__all__ = ["cross", "quat_to_rotmat", "vee_skew"]


def quat_to_rotmat(quat: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions.

    Parameters
    ----------
    quat : (M, 4) ndarray
        Quaternions ``w, x, y, z``, body to world; any non-zero norm (normalised
        here).

    Returns
    -------
    (M, 3, 3) ndarray
        ``R`` with ``v_world = R @ v_body``; column k is body axis k in world axes.
    """
    q = np.asarray(quat, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1.0 - 2.0 * (y * y + z * z)
    r[:, 0, 1] = 2.0 * (x * y - w * z)
    r[:, 0, 2] = 2.0 * (x * z + w * y)
    r[:, 1, 0] = 2.0 * (x * y + w * z)
    r[:, 1, 1] = 1.0 - 2.0 * (x * x + z * z)
    r[:, 1, 2] = 2.0 * (y * z - w * x)
    r[:, 2, 0] = 2.0 * (x * z - w * y)
    r[:, 2, 1] = 2.0 * (y * z + w * x)
    r[:, 2, 2] = 1.0 - 2.0 * (x * x + y * y)
    return r


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (M, 3) arrays (``np.cross`` is slower on a few rows)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0), axis=1)


def vee_skew(e: np.ndarray) -> np.ndarray:
    """(M, 3) ``vee(E - E^T) / 2`` of (M, 3, 3) matrices ``E``: the attitude error of ``R_d^T R``."""
    return 0.5 * np.stack(
        (e[:, 2, 1] - e[:, 1, 2], e[:, 0, 2] - e[:, 2, 0], e[:, 1, 0] - e[:, 0, 1]), axis=1
    )

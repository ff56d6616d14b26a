"""Quaternion to rotation matrix and the small vector helpers of the attitude loop (numpy)."""

from __future__ import annotations

import numpy as np

__all__ = ["quat_to_rotmat"]


def _rotation_form() -> np.ndarray:
    """(16, 9) matrix ``C`` with ``R(q).ravel() = kron(q, q) @ C / |q|^2``.

    Every entry of a rotation matrix is a quadratic form in the quaternion, e.g.
    ``R00 = w^2 + x^2 - y^2 - z^2`` and ``R01 = 2 (x y - w z)``.
    """
    c = np.zeros((4, 4, 3, 3))
    w, x, y, z = range(4)

    def put(i: int, j: int, a: int, b: int, coeff: float) -> None:
        # symmetric split of the product q_a q_b over both orderings
        c[a, b, i, j] += 0.5 * coeff
        c[b, a, i, j] += 0.5 * coeff

    for i, (p, q, r) in enumerate(((x, y, z), (y, z, x), (z, x, y))):
        put(i, i, w, w, 1.0)
        put(i, i, p, p, 1.0)
        put(i, i, q, q, -1.0)
        put(i, i, r, r, -1.0)
    # off-diagonal terms: R_ij = 2 (q_i q_j -+ w q_k)
    for (i, j, k, sign) in ((0, 1, 2, -1.0), (1, 0, 2, 1.0), (0, 2, 1, 1.0),
                            (2, 0, 1, -1.0), (1, 2, 0, -1.0), (2, 1, 0, 1.0)):
        put(i, j, 1 + i, 1 + j, 2.0)
        put(i, j, w, 1 + k, 2.0 * sign)
    return c.reshape(16, 9)


_ROT_FORM = _rotation_form()
_ROT_FORM.flags.writeable = False
# Index permutations for a vectorised cross product a x b over rows of (M, 3) arrays.
_I1 = np.array([1, 2, 0])
_I2 = np.array([2, 0, 1])
# Flat (row-major 3x3) indices of the vee map's plus and minus terms.
_VEE_P = np.array([7, 2, 3])
_VEE_M = np.array([5, 6, 1])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of two (M, 3) arrays (cheaper than ``np.cross`` for small M)."""
    return a[:, _I1] * b[:, _I2] - a[:, _I2] * b[:, _I1]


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
    qq = (q[:, :, None] * q[:, None, :]).reshape(-1, 16)
    r = qq @ _ROT_FORM
    r /= qq[:, ::5].sum(axis=1)[:, None]  # |q|^2: the diagonal w w, x x, y y, z z
    return r.reshape(-1, 3, 3)

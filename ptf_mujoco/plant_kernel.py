"""Compiled (numba) plant work of the MuJoCo vehicles: drag and one inner step on MuJoCo's buffers.

The controller's maths lives in :mod:`ptf_controllers.cascade_kernel`; this module is
the plant's side of the compiled inner loop: it reads MuJoCo's ``qpos``/``qvel`` views,
runs the controller core on them, applies a rotor-loss fault, and writes ``ctrl`` and
``xfrc_applied`` (drag and the force disturbance). :class:`ptf_mujoco.mujoco_plant.MujocoPlant`
uses it with the compiled backend; its numpy path does the same with the controller's
numpy code (tests/test_cascade_kernel.py compares its drag with :class:`ptf_mujoco.aero.DragModel`).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# importing the controller kernel points numba's cache at the user folder (jit_cache),
# before the decorators below run
from ptf_controllers.cascade_kernel import P_KP_POS, control_core, rotation_into


@njit(cache=True)
def drag_forces(qpos, qvel, air, drag, xfrc):  # pragma: no cover - compiled
    """Aerodynamic drag on every body, written into ``xfrc`` (M, 3) [N, world frame].

    The same law and operations as ``ptf_mujoco.aero.DragModel.force`` with the body
    rotations given: ``v = R^T (v_air - v_body)``, ``f_b = v (k_lin + k_quad |v|)`` per
    body axis, ``f = R f_b``.

    Parameters
    ----------
    qpos, qvel : (M, 7), (M, 6) ndarray
        Free-joint rows (position, quaternion w x y z; world linear velocity, ...).
    air : (M, 3) ndarray
        Air velocity at each body [m/s, world frame] (zeros: still air).
    drag : (2, 3) ndarray
        Body-axis coefficients: row 0 linear [N/(m/s)], row 1 quadratic [N/(m/s)^2].
    xfrc : (M, 3) ndarray
        Out: the force rows.
    """
    m = qpos.shape[0]
    wk = np.empty(31)
    r = wk[0:9].reshape((3, 3))
    qq = wk[9:25].reshape((4, 4))
    v = wk[25:28]
    fb = wk[28:31]
    for i in range(m):
        rotation_into(qpos, i, qq, r)
        w0 = air[i, 0] - qvel[i, 0]
        w1 = air[i, 1] - qvel[i, 1]
        w2 = air[i, 2] - qvel[i, 2]
        for c in range(3):
            v[c] = w0 * r[0, c] + w1 * r[1, c] + w2 * r[2, c]
        speed = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        for c in range(3):
            fb[c] = v[c] * (drag[0, c] + drag[1, c] * speed)
        for a in range(3):
            xfrc[i, a] = r[a, 0] * fb[0] + r[a, 1] * fb[1] + r[a, 2] * fb[2]


@njit(cache=True)
def plant_inner_step(par, kv, qpos, qvel, cmdff, ref, k, flags, dt, integ, pref, rotor_est,
                     thrust, status, out, sat_count, ctrl, loss, t, xfrc,
                     force, air, drag):  # pragma: no cover - compiled
    """One inner-loop step of a swarm whose state and controls are MuJoCo buffer views.

    Forms the leader's (row 0) position-mode command ``kp (p_ref - p) + v_ref`` with
    acceleration feed-forward ``a_ref``, runs the law in velocity mode with acceleration
    feed-forward for all rows, applies a partial rotor loss, writes the controls and the
    applied forces: every body's drag (:func:`drag_forces`) plus, when ``force`` has
    rows, the followers' force disturbance.

    Parameters
    ----------
    par, kv, flags, dt, integ, pref, thrust, status, out
        As :func:`cascade_step`; ``flags`` must include ``F_ACC_FF``.
    qpos, qvel : (M, 7), (M, 6) ndarray
        Free-joint rows of MuJoCo's ``qpos`` and ``qvel``.
    cmdff : (2, M, 3) ndarray
        Velocity commands and acceleration feed-forward; row 0 of each is written here.
    ref : (3, K, 3) ndarray
        The leader's tabulated position, velocity and acceleration.
    k : int
        Row of ``ref`` (and ``force``) of this step.
    rotor_est : (M, 4) ndarray
        Rotor-thrust estimate, read and updated in place (with ``F_LAG``).
    sat_count : (M,) ndarray
        Incremented where the update was saturated.
    ctrl : (M, 4) ndarray
        MuJoCo's control rows, written.
    loss : (4,) ndarray
        Rotor loss ``start, row, rotor column, factor``; ``start = inf`` for none.
    t : float
        Time of this step [s] (the loss acts from ``start`` on).
    xfrc : (M, 3) ndarray
        Force rows of ``xfrc_applied``, written.
    force : (K', 3) ndarray
        Tabulated force disturbance of the followers (K' = 0: none).
    air, drag : (M, 3), (2, 3) ndarray
        Air velocity at each body and drag coefficients, as :func:`drag_forces`.
    """
    m = qpos.shape[0]
    cmd = cmdff[0]
    aff = cmdff[1]
    for a in range(3):
        c = ref[0, k, a] - qpos[0, a]
        c *= par[P_KP_POS + a]
        c += ref[1, k, a]
        cmd[0, a] = c
        aff[0, a] = ref[2, k, a]
    control_core(par, kv, qpos, qvel, cmd, aff, aff, rotor_est, flags, dt, integ, pref, rotor_est,
          thrust, status, out)
    if t >= loss[0]:
        row = int(loss[1])
        col = int(loss[2])
        thrust[row, col] *= loss[3]
    for i in range(m):
        for a in range(4):
            ctrl[i, a] = thrust[i, a]
        if status[3, i]:
            sat_count[i] += 1.0
    drag_forces(qpos, qvel, air, drag, xfrc)
    if force.shape[0] > 0:
        for i in range(1, m):
            for a in range(3):
                xfrc[i, a] += force[k, a]

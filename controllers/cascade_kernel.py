"""Compiled (numba) kernel of :meth:`ptf_controllers.cascade.CascadeController.step`.

The numpy code of :class:`~ptf_controllers.cascade.CascadeController` is the reference;
this module evaluates the same law with explicit loops over the vehicles, compiled by
numba, so that one control update costs one call instead of about a hundred numpy
calls. The numpy code is written plainly and this one for speed (unrolled products,
the rotation matrix from quadratic forms over |q|^2, the heading's zeros dropped), so
the floating-point operations differ; the two agree to about 1e-14 on one update
(tests/test_cascade_kernel.py holds them to 1e-12) and every limit flag agrees.

The module imports numba at import time; :mod:`ptf_controllers.cascade` imports it only
when a controller is constructed with the compiled backend (so a command-line tool
that never builds a controller never pays numba's import or compile time). Compiled
code is cached on disk (``cache=True``, in the user cache folder of :mod:`.jit_cache`):
the first process compiles (seconds), later ones load it.

Layout of the constant vector ``par`` (float64), see :func:`pack_params`: scalars at
the ``P_*`` offsets below, per-axis gains as runs of 3 and mixer columns as runs of 4.
"""

from __future__ import annotations

import numpy as np

from .jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402

__all__ = [
    "pack_params",
    "cascade_step",
    "control_core",
    "rotation_into",
    "F_POSITION",
    "F_VEL_REF",
    "F_ACC_FF",
    "F_HEADING_ZERO",
    "F_LAG",
]

# --- flags of one update -----------------------------------------------------------
#: Position mode (``pos_ref`` given) instead of velocity mode.
F_POSITION = 1
#: A velocity feed-forward of position mode is given.
F_VEL_REF = 2
#: An acceleration feed-forward is given.
F_ACC_FF = 4
#: The default heading at yaw 0 (the cross product with (1, 0, 0) in closed form).
F_HEADING_ZERO = 8
#: Rotor-lag compensation on.
F_LAG = 16

# --- offsets in the constant vector ---------------------------------------------------
P_SMAX = 0
P_VSMAX = 1
P_MASS = 2
P_MG = 3
P_FZ_LO = 4
P_FZ_HI = 5
P_TAN_TILT = 6
P_BRAKE_GAIN = 7
P_T_LO = 8
P_T_HI = 9
P_F_LO = 10
P_F_HI = 11
P_MOTOR_ALPHA = 12
P_KP_VEL = 16
P_KI_VEL = 19
P_KP_ATT = 22
P_KD_ATT = 25
P_KA_ATT = 28
P_INERTIA = 31
P_KP_POS = 34
P_PREFILTER_ALPHA = 37
P_Z_LO = 40
P_Z_HI = 43
P_MIX_CT = 46
P_MIX_CX = 50
P_MIX_CY = 54
P_MIX_CZ = 58
P_ALLOC_ROT = 62  # rows 1..3 of the allocation matrix, row-major (3, 4)
N_PARAMS = 74


def pack_params(
    *,
    speed_max: float,
    vspeed_max: float,
    mass: float,
    mg: float,
    fz_lo: float,
    fz_hi: float,
    tan_tilt: float,
    brake_gain: float,
    t_lo: float,
    t_hi: float,
    f_lo: float,
    f_hi: float,
    kp_vel: np.ndarray,
    ki_vel: np.ndarray,
    kp_att: np.ndarray,
    kd_att: np.ndarray,
    ka_att: np.ndarray,
    inertia: np.ndarray,
    kp_pos: np.ndarray,
    z_lo: np.ndarray,
    z_hi: np.ndarray,
    alloc_inv: np.ndarray,
    alloc: np.ndarray,
) -> np.ndarray:
    """Constant vector ``par`` of the kernels.

    Parameters
    ----------
    speed_max, vspeed_max : float
        Horizontal and vertical speed limits [m/s].
    mass, mg : float
        Mass [kg] and weight [N].
    fz_lo, fz_hi : float
        Bounds of the vertical thrust [N].
    tan_tilt : float
        Tangent of the tilt limit [-].
    brake_gain : float
        Gain of the large-error attitude shaping [sqrt(rad)].
    t_lo, t_hi : float
        Collective range at zero torque [N].
    f_lo, f_hi : float
        Rotor thrust limits [N].
    kp_vel, ki_vel, kp_att, kd_att, ka_att, inertia, kp_pos, z_lo, z_hi : (3,) ndarray
        Gains, inertia and integrator bounds, per axis.
    alloc_inv : (4, 4) ndarray
        Inverse allocation matrix (its columns are the mixer directions).
    alloc : (4, 4) ndarray
        Allocation matrix (rows 1..3 give the rotor torques).

    Returns
    -------
    (N_PARAMS,) ndarray
        The vector; the dt-dependent entries (prefilter and motor coefficients) are
        zero until :func:`set_dt_coefficients` fills them.
    """
    par = np.zeros(N_PARAMS)
    for off, val in ((P_SMAX, speed_max), (P_VSMAX, vspeed_max), (P_MASS, mass), (P_MG, mg),
                     (P_FZ_LO, fz_lo), (P_FZ_HI, fz_hi), (P_TAN_TILT, tan_tilt),
                     (P_BRAKE_GAIN, brake_gain), (P_T_LO, t_lo), (P_T_HI, t_hi),
                     (P_F_LO, f_lo), (P_F_HI, f_hi)):
        par[off] = float(val)
    for off, vec in ((P_KP_VEL, kp_vel), (P_KI_VEL, ki_vel), (P_KP_ATT, kp_att),
                     (P_KD_ATT, kd_att), (P_KA_ATT, ka_att), (P_INERTIA, inertia),
                     (P_KP_POS, kp_pos), (P_Z_LO, z_lo), (P_Z_HI, z_hi)):
        par[off:off + 3] = np.asarray(vec, dtype=float)
    inv = np.asarray(alloc_inv, dtype=float)
    for off, col in ((P_MIX_CT, 0), (P_MIX_CX, 1), (P_MIX_CY, 2), (P_MIX_CZ, 3)):
        par[off:off + 4] = inv[:, col]
    par[P_ALLOC_ROT:P_ALLOC_ROT + 12] = np.asarray(alloc, dtype=float)[1:4].ravel()
    return par


def set_dt_coefficients(par: np.ndarray, prefilter_alpha: np.ndarray, motor_alpha: float) -> None:
    """Store the discrete prefilter (3,) and motor-lag coefficients of one period in ``par``."""
    par[P_PREFILTER_ALPHA:P_PREFILTER_ALPHA + 3] = prefilter_alpha
    par[P_MOTOR_ALPHA] = motor_alpha


@njit(cache=True, inline="always")
def _fmin(a: float, b: float) -> float:
    """``np.minimum`` of two floats (NaN propagates)."""
    if a != a or a < b:
        return a
    return b


@njit(cache=True, inline="always")
def _fmax(a: float, b: float) -> float:
    """``np.maximum`` of two floats (NaN propagates)."""
    if a != a or a > b:
        return a
    return b


@njit(cache=True, inline="always")
def rotation_into(qpos, i, qq, r):  # pragma: no cover - compiled
    """R(q) of row ``i`` of ``qpos`` into ``r`` (3, 3), using the scratch ``qq`` (4, 4).

    Every entry is a quadratic form in q (``R00 = w^2 + x^2 - y^2 - z^2``,
    ``R01 = 2 (x y - w z)``, ...), divided by |q|^2 (any non-zero norm).
    """
    for a in range(4):
        for c in range(4):
            qq[a, c] = qpos[i, 3 + a] * qpos[i, 3 + c]
    n2 = qq[0, 0] + qq[1, 1] + qq[2, 2] + qq[3, 3]
    r[0, 0] = (qq[0, 0] + qq[1, 1] - qq[2, 2] - qq[3, 3]) / n2
    r[1, 1] = (qq[0, 0] - qq[1, 1] + qq[2, 2] - qq[3, 3]) / n2
    r[2, 2] = (qq[0, 0] - qq[1, 1] - qq[2, 2] + qq[3, 3]) / n2
    r[0, 1] = (-qq[0, 3] + qq[1, 2] + qq[2, 1] - qq[3, 0]) / n2
    r[1, 0] = (qq[0, 3] + qq[1, 2] + qq[2, 1] + qq[3, 0]) / n2
    r[0, 2] = (qq[0, 2] + qq[1, 3] + qq[2, 0] + qq[3, 1]) / n2
    r[2, 0] = (-qq[0, 2] + qq[1, 3] - qq[2, 0] + qq[3, 1]) / n2
    r[1, 2] = (-qq[0, 1] - qq[1, 0] + qq[2, 3] + qq[3, 2]) / n2
    r[2, 1] = (qq[0, 1] + qq[1, 0] + qq[2, 3] + qq[3, 2]) / n2


@njit(cache=True)
def control_core(par, kv, qpos, qvel, cmd, vel_ref, acc_ff, est, flags, dt, integ, pref, rotor_est,
          thrust, status, out):  # pragma: no cover - compiled
    """The law for every vehicle, state in free-joint layout.

    ``qpos`` (M, 7) rows ``p, q``; ``qvel`` (M, 6) rows ``v, omega``; ``cmd`` the velocity
    command (velocity mode) or the position reference (position mode); the other
    arguments as :func:`cascade_step`.
    """
    m = qvel.shape[0]
    position = (flags & F_POSITION) != 0
    has_vref = (flags & F_VEL_REF) != 0
    has_ff = (flags & F_ACC_FF) != 0
    heading_zero = (flags & F_HEADING_ZERO) != 0
    lag = (flags & F_LAG) != 0
    smax = par[P_SMAX]
    vsmax = par[P_VSMAX]
    mass = par[P_MASS]
    mg = par[P_MG]
    fz_lo = par[P_FZ_LO]
    fz_hi = par[P_FZ_HI]
    tan_tilt = par[P_TAN_TILT]
    brake_gain = par[P_BRAKE_GAIN]
    t_lo = par[P_T_LO]
    t_hi = par[P_T_HI]
    lo = par[P_F_LO]
    hi = par[P_F_HI]
    motor_alpha = par[P_MOTOR_ALPHA]
    # scratch of one vehicle: one allocation, views into it
    wk = np.empty(73)
    err = wk[0:3]
    acc = wk[3:6]
    f = wk[6:9]
    zd = wk[9:12]
    yd = wk[12:15]
    xd = wk[15:18]
    er = wk[18:21]
    tq = wk[21:24]
    jo = wk[24:27]
    base = wk[27:31]
    d_rp = wk[31:35]
    d_y = wk[35:39]
    r = wk[39:48].reshape((3, 3))
    e = wk[48:57].reshape((3, 3))
    qq = wk[57:73].reshape((4, 4))
    for i in range(m):
        # --- command and speed limit ------------------------------------------------
        vc = out[i, 7:10]
        if position:
            for a in range(3):
                c = par[P_KP_POS + a] * (cmd[i, a] - qpos[i, a])
                if has_vref:
                    c += vel_ref[i, a]
                vc[a] = c
        else:
            for a in range(3):
                vc[a] = cmd[i, a]
        h = np.hypot(vc[0], vc[1])
        over_h = h > smax
        sc = smax / _fmax(h, smax)
        vc[0] *= sc
        vc[1] *= sc
        vz = vc[2]
        vzc = _fmin(_fmax(vz, -vsmax), vsmax)
        speed_limited = over_h or (vzc != vz)
        vc[2] = vzc

        # --- prefilter and velocity loop ----------------------------------------------
        for a in range(3):
            y = pref[i, a]
            y += par[P_PREFILTER_ALPHA + a] * (vc[a] - y)
            pref[i, a] = y
            err[a] = kv[0, i] * vc[a] + kv[1, i] * y - qvel[i, a]
            ac = par[P_KP_VEL + a] * err[a] + integ[i, a]
            if has_ff:
                ac += acc_ff[i, a]
            acc[a] = ac

        # --- thrust vector, vertical bound and tilt limit -------------------------------
        for a in range(3):
            f[a] = mass * acc[a]
        fz = f[2] + mg
        fz_lim = _fmin(_fmax(fz, fz_lo), fz_hi)
        vert_limited = fz_lim != fz
        f[2] = fz_lim
        fh = np.hypot(f[0], f[1])
        fh_max = fz_lim * tan_tilt
        tilt_hit = fh > fh_max
        sc = fh_max / _fmax(fh, fh_max)
        f[0] *= sc
        f[1] *= sc
        for a in range(3):
            out[i, a] = f[a]

        # --- desired attitude ---------------------------------------------------------
        nf = np.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
        for a in range(3):
            zd[a] = f[a] / nf
        if heading_zero:
            yd[0] = 0.0
            yd[1] = zd[2]
            yd[2] = -zd[1]
        else:
            # zd x heading, heading (c, s, 0): its permutations (s, 0, c) and (0, c, s)
            hc = kv[2, i]
            hs = kv[3, i]
            yd[0] = zd[1] * 0.0 - zd[2] * hs
            yd[1] = zd[2] * hc - zd[0] * 0.0
            yd[2] = zd[0] * hs - zd[1] * hc
        ny = np.sqrt(yd[0] * yd[0] + yd[1] * yd[1] + yd[2] * yd[2])
        for a in range(3):
            yd[a] /= ny
        xd[0] = yd[1] * zd[2] - yd[2] * zd[1]
        xd[1] = yd[2] * zd[0] - yd[0] * zd[2]
        xd[2] = yd[0] * zd[1] - yd[1] * zd[0]

        # --- attitude loop --------------------------------------------------------------
        rotation_into(qpos, i, qq, r)
        collective = f[0] * r[0, 2] + f[1] * r[1, 2] + f[2] * r[2, 2]
        for c in range(3):
            e[0, c] = xd[0] * r[0, c] + xd[1] * r[1, c] + xd[2] * r[2, c]
            e[1, c] = yd[0] * r[0, c] + yd[1] * r[1, c] + yd[2] * r[2, c]
            e[2, c] = zd[0] * r[0, c] + zd[1] * r[1, c] + zd[2] * r[2, c]
        er[0] = 0.5 * (e[2, 1] - e[1, 2])
        er[1] = 0.5 * (e[0, 2] - e[2, 0])
        er[2] = 0.5 * (e[1, 0] - e[0, 1])
        e_tilt = np.sqrt(er[0] ** 2 + er[1] ** 2)
        shape = _fmin(1.0, brake_gain / np.sqrt(_fmax(e_tilt, 1e-12)))
        for a in range(3):
            p = par[P_KP_ATT + a] * er[a]
            if a < 2:
                p *= shape
            jo[a] = par[P_INERTIA + a] * qvel[i, 3 + a]
            tq[a] = -p - par[P_KD_ATT + a] * qvel[i, 3 + a]
        o0 = qvel[i, 3]
        o1 = qvel[i, 4]
        o2 = qvel[i, 5]
        tq[0] += o1 * jo[2] - o2 * jo[1]
        tq[1] += o2 * jo[0] - o0 * jo[2]
        tq[2] += o0 * jo[1] - o1 * jo[0]
        if lag:
            for a in range(3):
                o = P_ALLOC_ROT + 4 * a
                s = est[i, 0] * par[o] + est[i, 1] * par[o + 1] + est[i, 2] * par[o + 2] \
                    + est[i, 3] * par[o + 3]
                tq[a] -= par[P_KA_ATT + a] * s
        out[i, 3] = collective
        for a in range(3):
            out[i, 4 + a] = tq[a]

        # --- mixer ----------------------------------------------------------------------
        coll = _fmin(_fmax(collective, t_lo), t_hi)
        lim_rp = np.inf
        for k in range(4):
            base[k] = coll * par[P_MIX_CT + k]
            d_rp[k] = tq[0] * par[P_MIX_CX + k] + tq[1] * par[P_MIX_CY + k]
            d_y[k] = tq[2] * par[P_MIX_CZ + k]
            dk = d_rp[k]
            if dk != 0.0:
                bound = hi if dk > 0.0 else lo
                q = (bound - base[k]) / dk
                lim_rp = _fmin(lim_rp, q)
        s_rp = _fmin(_fmax(lim_rp, 0.0), 1.0)
        lim_y = np.inf
        for k in range(4):
            base[k] = base[k] + s_rp * d_rp[k]
            dk = d_y[k]
            if dk != 0.0:
                bound = hi if dk > 0.0 else lo
                q = (bound - base[k]) / dk
                lim_y = _fmin(lim_y, q)
        s_y = _fmin(_fmax(lim_y, 0.0), 1.0)
        for k in range(4):
            t = _fmin(_fmax(base[k] + s_y * d_y[k], lo), hi)
            thrust[i, k] = t
            # --- rotor-lag estimate (state at the next update) ---------------------------
            if lag:
                ek = est[i, k]
                rotor_est[i, k] = ek + motor_alpha * (t - ek)
        c_clip = coll != collective
        rp_scaled = s_rp < 1.0
        mix_limited = c_clip or rp_scaled or (s_y < 1.0)

        # --- anti-windup: conditional integration --------------------------------------
        for a in range(3):
            limited = (tilt_hit or rp_scaled) if a < 2 else (vert_limited or c_clip)
            frz = limited and (err[a] * acc[a] > 0.0)
            z = integ[i, a] + (0.0 if frz else par[P_KI_VEL + a] * err[a] * dt)
            integ[i, a] = _fmin(_fmax(z, par[P_Z_LO + a]), par[P_Z_HI + a])

        tilt_limited = tilt_hit or vert_limited
        status[0, i] = speed_limited
        status[1, i] = tilt_limited
        status[2, i] = mix_limited
        status[3, i] = speed_limited or tilt_limited or mix_limited


@njit(cache=True)
def cascade_step(par, kv, pos, vel, quat, omega, cmd, vel_ref, acc_ff, est, flags, dt, integ,
                 pref, rotor_est, thrust, status, out):  # pragma: no cover - compiled
    """One update of the cascaded inner loop for ``M`` vehicles, in place.

    Parameters
    ----------
    par : (N_PARAMS,) ndarray
        Constants, see :func:`pack_params`.
    kv : (4, M) ndarray
        Per vehicle: setpoint weight ``b``, ``1 - b``, and ``cos``, ``sin`` of the
        heading reference (unused with ``F_HEADING_ZERO``).
    pos, vel, quat, omega : (M, 3), (M, 3), (M, 4), (M, 3) ndarray
        State, as :meth:`CascadeController.step` takes it (``pos`` read in position
        mode only).
    cmd : (M, 3) ndarray
        Velocity command (velocity mode) or position reference (position mode).
    vel_ref, acc_ff : (M, 3) ndarray
        Velocity feed-forward of position mode and acceleration feed-forward (read when
        the flags say so; any (M, 3) array otherwise).
    est : (M, 4) ndarray
        Rotor thrusts the lag compensation uses (measured or the estimate) [N].
    flags : int
        Or of the ``F_*`` flags.
    dt : float
        Integration step [s].
    integ, pref : (M, 3) ndarray
        Integrator and prefilter state, updated in place.
    rotor_est : (M, 4) ndarray
        Out: rotor-thrust estimate at the next update (written with ``F_LAG`` only; may
        be ``est`` itself).
    thrust : (M, 4) ndarray
        Out: rotor thrust commands [N].
    status : (4, M) ndarray of bool
        Out: speed limited, tilt limited, thrust limited, any of the three.
    out : (M, 10) ndarray
        Out: thrust vector after the limits [N], collective [N], body torques [N m],
        velocity command after the speed limit [m/s].
    """
    m = vel.shape[0]
    qpos = np.empty((m, 7))
    qvel = np.empty((m, 6))
    position = (flags & F_POSITION) != 0
    for i in range(m):
        for a in range(3):
            qpos[i, a] = pos[i, a] if position else 0.0
            qvel[i, a] = vel[i, a]
            qvel[i, 3 + a] = omega[i, a]
        for a in range(4):
            qpos[i, 3 + a] = quat[i, a]
    control_core(par, kv, qpos, qvel, cmd, vel_ref, acc_ff, est, flags, dt, integ, pref, rotor_est,
          thrust, status, out)

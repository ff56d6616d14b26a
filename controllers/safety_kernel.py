"""Compiled (numba) twin of :meth:`ptf_controllers.safety.SafetyFilter.__call__`.

The numpy code of :class:`~ptf_controllers.safety.SafetyFilter`, with DAQP solving its
QPs, is the reference; this module evaluates the same filter with explicit loops over
followers and vehicles, so that one law period costs one call instead of tens of numpy
calls and one DAQP call per QP. It follows the reference step by step (docs/safety.md):

1. the pass-through test: h_ij, the row margins r_ij^T W (v_i - v0) + (c_j / 2) h_ij
   and the speed test with the same 1e-12 of slack; a vehicle beyond the sensing range
   is dropped as soon as its distance is known;
2. for each follower that fails it (the todo set): its barrier rows with unit normals,
   the right-hand deadlock bias, the speed polygon turned to the biased nominal, and
   the QP min ||v - v_nom||^2 over those rows;
3. the vertical escape of a trapped follower (two more QPs) and the softened fallback
   QP of an infeasible one.

The QPs have the identity Hessian, so each is the Euclidean projection of a point onto
a polytope of a few rows; :func:`project` solves it exactly (to rounding) with the dual
active-set method of Goldfarb and Idnani specialised to H = I. The fallback,
min ||v - v_nom||^2 + rho t^2 s.t. a^T v - t <= b, becomes a projection in R^4 with
u = sqrt(rho) t. The minimiser of a projection is unique, so the commands agree with
DAQP's to its tolerance (tests/test_safety_kernel.py). The set-up uses the reference's
formulas and constants (:meth:`SafetyFilter.kernel_config`), so h and the row margins
agree to rounding (numpy may sum the three products of a dot product in another order),
and a pass-through decision could differ only for a margin within rounding of zero.

Entry point (callable from other compiled code)::

    passed = safety_filter_into(p, v_nom, v0, cfg, out, h, modified, deadlock, counts)

with ``cfg`` from :meth:`SafetyFilter.kernel_config` (layout
:data:`ptf_controllers.safety.KERNEL_CONFIG`). The module imports numba at import time;
:mod:`ptf_controllers.safety` imports it only when a filter is built with the compiled
backend. Compiled code is cached on disk (``cache=True``, in the user cache folder of
:mod:`.jit_cache`).
"""

from __future__ import annotations

import math

import numpy as np

from .jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402

from .safety import KERNEL_CONFIG as _FIELDS  # noqa: E402

__all__ = ["safety_filter_into", "safety_filter_anchored_into", "project"]

# offsets in cfg (module constants, frozen into the compiled code)
_KAPPA = _FIELDS.index("kappa")
_WZ = _FIELDS.index("w_z")
_SCALED = _FIELDS.index("scaled")
_DIST2 = _FIELDS.index("distance2")
_RANGE2 = _FIELDS.index("range2")
_SPEED_XY = _FIELDS.index("speed_xy")
_SPEED_Z = _FIELDS.index("speed_z")
_VSPEED = _FIELDS.index("vspeed_max")
_SIDES = _FIELDS.index("sides")
_FACE_RHO = _FIELDS.index("face_rho")
_DL_COS = _FIELDS.index("deadlock_cos")
_DL_STALL = _FIELDS.index("deadlock_stall")
_DL_BIAS = _FIELDS.index("deadlock_bias")
_ESC_STALL2 = _FIELDS.index("escape_stall2")
_ESC_BIAS = _FIELDS.index("escape_bias")
_FB_SCALE = _FIELDS.index("fallback_scale")
_TOL = _FIELDS.index("tol")

#: A row whose part orthogonal to the active rows is below this fraction of its norm
#: (squared: an angle of 1e-12 rad) counts as linearly dependent on them.
_DEPENDENT = 1e-24
#: Steps of the active-set method before it gives up, which sends the follower to the
#: fallback as DAQP's iteration limit does in the reference (no QP of the 10,000 states
#: of tests/test_safety_kernel.py takes more than 10).
_MAX_STEPS = 500

# project and _factor are compiled for their one signature at import (explicit types:
# no specialisations on literal arguments, which would multiply the compile time).

#: Status of :func:`project`.
OPTIMAL = 1
INFEASIBLE = -1
STEP_LIMIT = -4


@njit("void(f8[:, ::1], i8[::1], i8, i8, f8[:, ::1])", cache=True)
def _factor(C, act, q, d, ws):  # pragma: no cover - compiled
    """Orthonormal basis of the active rows: C[act[:q], :d]^T = Q R (Gram-Schmidt, twice).

    Writes Q^T into ws[0:q] (orthonormal rows) and the upper-triangular q x q R into
    ws[4:4+q, 0:q].
    """
    for j in range(q):
        row = act[j]
        for k in range(d):
            ws[j, k] = C[row, k]
        for i in range(j):
            ws[4 + i, j] = 0.0
        for _ in range(2):  # re-orthogonalisation keeps Q orthonormal to rounding
            for i in range(j):
                s = 0.0
                for k in range(d):
                    s += ws[i, k] * ws[j, k]
                ws[4 + i, j] += s
                for k in range(d):
                    ws[j, k] -= s * ws[i, k]
        s = 0.0
        for k in range(d):
            s += ws[j, k] * ws[j, k]
        s = math.sqrt(s)
        ws[4 + j, j] = s
        for k in range(d):
            ws[j, k] /= s


@njit("UniTuple(i8, 2)(f8[::1], f8[:, ::1], f8[::1], i8, i8, i8, f8, f8[::1], f8[:, ::1], i8[::1])", cache=True)
def project(x0, C, b, m, d, nbar, tol, x, ws, act):  # pragma: no cover - compiled
    """Euclidean projection of x0 onto {x : C x <= b}: min ||x - x0||^2 (H = I).

    Dual active-set method (Goldfarb and Idnani, Math. Programming 27, 1983, 1-33) for
    H = I: start at the unconstrained minimiser x0, add the most violated row, step
    along its part orthogonal to the active rows while the active rows stay active, and
    drop an active row whose multiplier would turn negative. Each step raises the dual
    objective, so the method ends after finitely many steps, at the exact minimiser on
    its final active set; x is then recomputed from that set (a projection onto an
    affine set, to rounding).

    Parameters
    ----------
    x0 : (>= d,) ndarray
        Point to project (its first d entries).
    C : (M, 4) ndarray
        Row normals in columns 0..d-1 (any norm); rows 0..m-1 are used.
    b : (M,) ndarray
        Row bounds, C[k] x <= b[k].
    m, d : int
        Rows and variables (d <= 4).
    nbar : int
        Rows 0..nbar-1 are the ones counted in the return value (barrier rows).
    tol : float
        A row counts as violated when C[k] x - b[k] > tol (in the units of the rows).
    x : (>= d,) ndarray
        Written with the minimiser (its first d entries).
    ws : (11, 4) ndarray
        Scratch: Q^T (rows 0-3), R (rows 4-7), the step z (8), r (9), multipliers (10).
    act : (4,) int64 ndarray
        Scratch: the active rows.

    Returns
    -------
    status : int
        OPTIMAL, INFEASIBLE (no x satisfies the rows) or STEP_LIMIT.
    n_active : int
        Rows among 0..nbar-1 in the final active set (those with positive multipliers).
    """
    for k in range(d):
        x[k] = x0[k]
    q = 0
    steps = 0
    while True:
        p = -1
        worst = tol
        for k in range(m):
            s = -b[k]
            for c in range(d):
                s += C[k, c] * x[c]
            if s > worst:
                worst = s
                p = k
        if p < 0:
            break
        lam_p = 0.0
        while True:
            steps += 1
            if steps > _MAX_STEPS:
                return STEP_LIMIT, 0
            _factor(C, act, q, d, ws)
            # z = ws[8]: row p's part orthogonal to the active rows; r = ws[9] = R^-1 Q^T c_p,
            # so that C_A^T r is the part along them
            cc = 0.0
            for k in range(d):
                ws[8, k] = C[p, k]
                cc += C[p, k] * C[p, k]
            for _ in range(2):
                for i in range(q):
                    s = 0.0
                    for k in range(d):
                        s += ws[i, k] * ws[8, k]
                    for k in range(d):
                        ws[8, k] -= s * ws[i, k]
            zz = 0.0
            for k in range(d):
                zz += ws[8, k] * ws[8, k]
            for i in range(q - 1, -1, -1):
                s = 0.0
                for k in range(d):
                    s += ws[i, k] * C[p, k]
                for j in range(i + 1, q):
                    s -= ws[4 + i, j] * ws[9, j]
                ws[9, i] = s / ws[4 + i, i]
            viol = -b[p]
            for k in range(d):
                viol += C[p, k] * x[k]
            t2 = math.inf
            if q < d and zz > _DEPENDENT * cc:  # at most d independent rows
                t2 = (viol if viol > 0.0 else 0.0) / zz
            t1 = math.inf
            drop = -1
            for i in range(q):
                if ws[9, i] > 0.0:
                    ratio = ws[10, i] / ws[9, i]
                    if ratio < t1:
                        t1 = ratio
                        drop = i
            t = t1 if t1 < t2 else t2
            if t == math.inf:
                return INFEASIBLE, 0
            if t2 < math.inf:
                for k in range(d):
                    x[k] -= t * ws[8, k]
            for i in range(q):
                ws[10, i] -= t * ws[9, i]
            lam_p += t
            if t2 <= t1:  # full step: row p joins the active set
                act[q] = p
                ws[10, q] = lam_p
                q += 1
                break
            for i in range(drop, q - 1):  # partial step: the blocking row leaves
                act[i] = act[i + 1]
                ws[10, i] = ws[10, i + 1]
            q -= 1
    # x from the final active set: x = x0 - Q y with R^T y = C_A x0 - b_A
    _factor(C, act, q, d, ws)
    for i in range(q):
        s = -b[act[i]]
        for k in range(d):
            s += C[act[i], k] * x0[k]
        for j in range(i):
            s -= ws[4 + j, i] * ws[9, j]
        ws[9, i] = s / ws[4 + i, i]
    for k in range(d):
        s = x0[k]
        for i in range(q):
            s -= ws[i, k] * ws[9, i]
        x[k] = s
    n_active = 0
    for i in range(q):
        if act[i] < nbar:
            n_active += 1
    return OPTIMAL, n_active


@njit(cache=True)
def _pair_anchor(v0, anchor, i, j, out):  # pragma: no cover - compiled
    """The anchor of row (i, j): v0 for the leader (j = 0), else (a_i + a_j) / 2."""
    if j == 0:
        for k in range(3):
            out[k] = v0[k]
    else:
        for k in range(3):
            out[k] = 0.5 * (anchor[i, k] + anchor[j - 1, k])


@njit(cache=True)
def _margins(p, v_nom, v0, anchor, cfg, h, i):  # pragma: no cover - compiled
    """h[i] and the smallest row margin of follower i, as the reference computes them."""
    n1 = p.shape[0]
    kappa = cfg[_KAPPA]
    wz = cfg[_WZ]
    scaled = cfg[_SCALED] != 0.0
    dist2 = cfg[_DIST2]
    range2 = cfg[_RANGE2]
    anc = np.empty(3)
    qmin = math.inf
    for j in range(n1):
        if j == i + 1:
            h[i, j] = math.inf
            continue
        _pair_anchor(v0, anchor, i, j, anc)
        ux = v_nom[i, 0] - anc[0]
        uy = v_nom[i, 1] - anc[1]
        uz = v_nom[i, 2] - anc[2]
        rx = p[i + 1, 0] - p[j, 0]
        ry = p[i + 1, 1] - p[j, 1]
        rz = p[i + 1, 2] - p[j, 2]
        e2 = rx * rx + ry * ry + rz * rz
        if e2 > range2:  # beyond the sensing range: ignored
            h[i, j] = math.inf
            continue
        rwz = rz * wz if scaled else rz
        d2 = rx * rx + ry * ry + rz * rwz if scaled else e2
        hij = d2 - dist2
        h[i, j] = hij
        chalf = 0.5 * kappa if j == 0 else 0.5 * (0.5 * kappa)
        qij = rx * ux + ry * uy + rwz * uz + chalf * hij
        if qij < qmin:
            qmin = qij
    return qmin


@njit(cache=True)
def safety_filter_into(p, v_nom, v0, cfg, out, h, modified, deadlock, counts):  # pragma: no cover - compiled
    """:func:`safety_filter_anchored_into` with every anchor at the leader's velocity
    (the filter's default: every pair's halves taken relative to v0)."""
    anchor = np.empty((v_nom.shape[0], 3))
    for i in range(v_nom.shape[0]):
        for k in range(3):
            anchor[i, k] = v0[k]
    return safety_filter_anchored_into(p, v_nom, v0, anchor, cfg, out, h, modified, deadlock, counts)


@njit(cache=True)
def safety_filter_anchored_into(p, v_nom, v0, anchor, cfg, out, h, modified, deadlock,
                                counts):  # pragma: no cover - compiled
    """One call of the safety filter, written into the output arrays.

    Parameters
    ----------
    p : (N+1, 3) ndarray
        Positions [m], row 0 the leader.
    v_nom : (N, 3) ndarray
        Nominal commands [m/s].
    v0 : (3,) ndarray
        Leader's velocity [m/s].
    anchor : (N, 3) ndarray
        The followers' anchor velocities [m/s]: follower i's half of the pair (i, j) is
        taken relative to (a_i + a_j) / 2 (``SafetyFilter.__call__``'s ``anchor``).
    cfg : (K,) ndarray
        The filter's constants, :meth:`SafetyFilter.kernel_config`.
    out : (N, 3) ndarray
        Written with the filtered commands [m/s] (v_nom's rows where unchanged).
    h : (N, N+1) ndarray
        Written with h_ij [m^2], +inf on i's own column and beyond the sensing range.
    modified, deadlock : (N,) bool ndarray
        Written as SafetyReport.modified (went through a QP) and .deadlock (right-hand
        bias or vertical escape).
    counts : (3,) int64 ndarray
        Written with n_active, n_qp, n_infeasible (SafetyReport's counting rules).

    Returns
    -------
    bool
        True when every command passed through unchanged (no QP).
    """
    n = v_nom.shape[0]
    n1 = n + 1
    speed_xy = cfg[_SPEED_XY]
    speed_z = cfg[_SPEED_Z]
    n_todo = 0
    for i in range(n):
        qmin = _margins(p, v_nom, v0, anchor, cfg, h, i)
        vx, vy, vz = v_nom[i, 0], v_nom[i, 1], v_nom[i, 2]
        todo = qmin < 0.0 or vx * vx * speed_xy + vy * vy * speed_xy > 1.0 or vz * vz * speed_z > 1.0
        modified[i] = todo
        deadlock[i] = False
        n_todo += todo
        for k in range(3):
            out[i, k] = v_nom[i, k]
    counts[0] = 0
    counts[1] = 0
    counts[2] = 0
    if n_todo == 0:
        return True

    kappa = cfg[_KAPPA]
    wz = cfg[_WZ]
    scaled = cfg[_SCALED] != 0.0
    vspeed = cfg[_VSPEED]
    sides = int(cfg[_SIDES])
    half = sides // 2
    face_rho = cfg[_FACE_RHO]
    dl_cos = cfg[_DL_COS]
    dl_stall = cfg[_DL_STALL]
    dl_bias = cfg[_DL_BIAS]
    esc_stall2 = cfg[_ESC_STALL2]
    esc_bias = cfg[_ESC_BIAS]
    fb_scale = cfg[_FB_SCALE]
    tol = cfg[_TOL]
    # rows: barrier (at most N+1), |v_z| (2), polygon (sides), t >= 0 (fallback)
    mrows = n1 + 3 + sides
    mats = np.zeros((2, mrows, 4))
    C = mats[0]  # rows of the QP in R^3 (column 3 unused)
    C4 = mats[1]  # rows of the fallback in R^4
    rowvec = np.empty((5, mrows))
    b = rowvec[0]  # bounds of C
    b4 = rowvec[1]  # bounds of C4
    allow = rowvec[2]  # approach speed that a barrier row allows [m/s]
    qrow = rowvec[3]  # its margin at v_nom
    hrow = rowvec[4]  # its h
    pts = np.empty((5, 4))
    vn = pts[0]  # (biased) nominal command, and 0 for the fallback's slack
    x = pts[1]  # solution
    x2 = pts[2]  # an escape QP's solution
    best = pts[3]  # the better escape
    xe = pts[4]  # an escape QP's point to project
    ws = np.empty((11, 4))
    anc = np.empty((mrows, 3))  # the anchor of each barrier row
    act = np.empty(4, dtype=np.int64)
    n_active = 0
    n_qp = 0
    n_inf = 0
    for i in range(n):
        if not modified[i]:
            continue
        ux = v_nom[i, 0] - v0[0]
        uy = v_nom[i, 1] - v0[1]
        uz = v_nom[i, 2] - v0[2]
        # barrier rows a^T v <= allow + a^T v0 with a = -W r / ||W r||, the sensed ones
        nb = 0
        for j in range(n1):
            hij = h[i, j]
            if hij == math.inf:  # own column or beyond the sensing range: b = +inf
                continue
            rx = p[i + 1, 0] - p[j, 0]
            ry = p[i + 1, 1] - p[j, 1]
            rz = p[i + 1, 2] - p[j, 2]
            rwz = rz * wz if scaled else rz
            nrm = rx * rx + ry * ry + rwz * rwz
            if nrm == 0.0:  # coincident: no direction to enforce (b = +inf)
                continue
            inv = 0.5 / math.sqrt(nrm)
            f = -2.0 * inv
            C[nb, 0] = rx * f
            C[nb, 1] = ry * f
            C[nb, 2] = rwz * f
            c = kappa if j == 0 else 0.5 * kappa
            allow[nb] = c * hij * inv
            _pair_anchor(v0, anchor, i, j, anc[nb])
            qrow[nb] = rx * (v_nom[i, 0] - anc[nb, 0]) + ry * (v_nom[i, 1] - anc[nb, 1]) + rwz * (
                v_nom[i, 2] - anc[nb, 2]) + (0.5 * c) * hij
            hrow[nb] = hij
            nb += 1
        # right-hand rule: the head-on, stalled violated row of smallest h
        vn[0] = v_nom[i, 0]
        vn[1] = v_nom[i, 1]
        vn[2] = v_nom[i, 2]
        if dl_bias != 0.0:
            speed = math.sqrt(ux * ux + uy * uy + uz * uz)
            pick = -1
            hbest = math.inf
            for k in range(nb):
                approach = C[k, 0] * ux + C[k, 1] * uy + C[k, 2] * uz
                if (
                    qrow[k] < 0.0
                    and approach > 0.0
                    and approach >= dl_cos * speed
                    and allow[k] <= dl_stall * approach
                    and (pick < 0 or hrow[k] < hbest)
                ):
                    pick = k
                    hbest = hrow[k]
            if pick >= 0:
                ex, ey, ez = C[pick, 0], C[pick, 1], C[pick, 2]
                rgx, rgy, rgz = ey, -ex, 0.0  # a x z
                nr = math.hypot(ex, ey)
                if nr < 0.3:  # nearly vertical: a x x instead
                    rgx, rgy, rgz = 0.0, ez, -ey
                    nr = math.hypot(ez, ey)
                g = dl_bias / nr
                vn[0] += g * rgx
                vn[1] += g * rgy
                vn[2] += g * rgz
                deadlock[i] = True
        for k in range(nb):
            b[k] = allow[k] + (C[k, 0] * anc[k, 0] + C[k, 1] * anc[k, 1] + C[k, 2] * anc[k, 2])
        # |v_z| <= vspeed_max
        m = nb
        C[m, 0] = 0.0
        C[m, 1] = 0.0
        C[m, 2] = 1.0
        b[m] = vspeed
        C[m + 1, 0] = 0.0
        C[m + 1, 1] = 0.0
        C[m + 1, 2] = -1.0
        b[m + 1] = vspeed
        m += 2
        # speed polygon, a vertex along the (biased) nominal's horizontal direction
        base = math.atan2(vn[1], vn[0])
        for k in range(half):
            ang = (math.pi / sides + 2.0 * math.pi * k / sides) + base
            cs = math.cos(ang)
            sn = math.sin(ang)
            C[m, 0] = cs
            C[m, 1] = sn
            C[m, 2] = 0.0
            b[m] = face_rho
            C[m + 1, 0] = -cs
            C[m + 1, 1] = -sn
            C[m + 1, 2] = 0.0
            b[m + 1] = face_rho
            m += 2
        status, nact = project(vn, C, b, m, 3, nb, tol, x, ws, act)
        n_qp += 1
        if status != OPTIMAL:
            # softened rows a^T v - t <= b, t >= 0, weight rho on t^2: with u = sqrt(rho) t
            # a projection of (v_nom, 0) onto rows (a, -1 / sqrt(rho)) in R^4
            for k in range(m):
                for c in range(3):
                    C4[k, c] = C[k, c]
                C4[k, 3] = -fb_scale if k < nb else 0.0
                b4[k] = b[k]
            C4[m, 0] = 0.0
            C4[m, 1] = 0.0
            C4[m, 2] = 0.0
            C4[m, 3] = -1.0
            b4[m] = 0.0
            vn[3] = 0.0
            status, nact = project(vn, C4, b4, m + 1, 4, nb, tol, x, ws, act)
            n_qp += 1
            n_inf += 1
            if status != OPTIMAL:  # not reached: the softened QP is always feasible
                x[0] = 0.0
                x[1] = 0.0
                x[2] = 0.0
                nact = 0
        elif esc_bias > 0.0 and nact >= 2:
            # vertical escape from a trap: the QP on v0 +- (0, 0, escape_bias)
            wx = vn[0] - v0[0]
            wy = vn[1] - v0[1]
            wzz = vn[2] - v0[2]
            ww = wx * wx + wy * wy + wzz * wzz
            dx = x[0] - v0[0]
            dy = x[1] - v0[1]
            dz = x[2] - v0[2]
            dd = dx * dx + dy * dy + dz * dz
            if ww > 0.25 and dd < esc_stall2 * ww:
                n_qp += 2
                have = False
                bval = 0.0
                bact = 0
                for sgn in range(2):
                    xe[0] = v0[0]
                    xe[1] = v0[1]
                    xe[2] = v0[2] + (esc_bias if sgn == 0 else -esc_bias)
                    st2, na2 = project(xe, C, b, m, 3, nb, tol, x2, ws, act)
                    if st2 == OPTIMAL:
                        ex = x2[0] - v0[0]
                        ey = x2[1] - v0[1]
                        ez = x2[2] - v0[2]
                        val = ex * ex + ey * ey + ez * ez
                        if not have or val > bval * (1.0 + 1e-9):  # up wins ties
                            have = True
                            bval = val
                            bact = na2
                            best[0] = x2[0]
                            best[1] = x2[1]
                            best[2] = x2[2]
                if have and bval > dd:
                    x[0] = best[0]
                    x[1] = best[1]
                    x[2] = best[2]
                    nact = bact
                    deadlock[i] = True
        out[i, 0] = x[0]
        out[i, 1] = x[1]
        out[i, 2] = x[2]
        n_active += nact
    counts[0] = n_active
    counts[1] = n_qp
    counts[2] = n_inf
    return False

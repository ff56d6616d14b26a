"""The feasibility verdict's preview compiled (numba): both brackets in one pass, stopped once settled.

:func:`ptf_mujoco.flight.feasibility.predict_settling` is the reference: the realised law (the
same :class:`~ptf_mujoco.flight.realise.Flown` object that flies) on an envelope-limited model
of the vehicles, evaluated in numpy every law period over the whole horizon, once per
bracket (the nominal attitude lag and the slow one). :func:`preview_brackets` does the
same operations for a law flown on reference states (the two-layer realisation, any law
the compiled reference layer covers) with or without the collision-avoidance filter,
for all brackets at once, and stops when every bracket has been *quiet* for
``quiet_steps`` law periods in a row: formation error at most ``QUIET_FRACTION`` of the
settling tolerance, and the filter passing every command through unchanged. What the
preview would do after that is not flown. That is an engineering rule (see
:data:`QUIET_FRACTION` and :func:`quiet_window`), not a bound, and
tests/test_preview_kernel.py and benchmarks/bench_verdict.py check its answers against
the full-horizon numpy preview on random starts.

The operations are those of the numpy preview in the same order (the reference layer,
the tracking law, the filter, the speed clip, the velocity PI with its anti-windup, the
acceleration clip and the attitude lag), so the settling times agree to the law
period; what is not bit-for-bit equal is said in the tests. The rotor wash is the one
exception in the order itself: :func:`wake_accel_into` sums g times each share with
r^2 = dx^2 + dy^2, where the numpy preview takes ``DownwashModel.forces`` (a square root,
then its square, and the shares summed by einsum), so the wake terms agree to rounding
(a few 1e-15 m/s^2), not to the bit.
"""

from __future__ import annotations

import math

import numpy as np

from ptf_controllers.jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402

from ptf_controllers.command_kernel import reference_command_into  # noqa: E402

#: A period is quiet when max_i |xi_i| <= QUIET_FRACTION * settle_tol and the filter
#: passed every command through. A settled formation keeps a steady tracking error that
#: follows the leader's manoeuvres (about half of settle_tol on hexagon_case1, with the
#: leader at 2 m/s^2); the quarter of the tolerance left above the threshold is the margin
#: for the manoeuvres the quiet window has not seen. An engineering rule, not a bound:
#: tests/test_preview_kernel.py checks it against the full-horizon preview on random starts.
QUIET_FRACTION = 0.75


def quiet_window(track_gain: float, reference_rate: float) -> float:
    """How long [s] every bracket must stay quiet before the preview stops.

    Ten time constants of the slower of the two layers (the tracking law's slope k and
    the reference layer's rate at consensus), and at least 1 s: a transient of either
    layer has decayed to e^-10 of its size by then, so what is left is the steady
    response to the leader.

    Parameters
    ----------
    track_gain : float
        Slope k of the tracking law [1/s].
    reference_rate : float
        Slope of the reference layer at consensus times the smallest real part of the
        eigenvalues of H [1/s].
    """
    slow = min(track_gain, reference_rate)
    return max(1.0, 10.0 / slow) if slow > 0 else math.inf


@njit(cache=True)
def wake_accel_into(p, p0, dw, out):  # pragma: no cover - compiled
    """The downward acceleration [m/s^2] the others' wakes give each follower, into ``out`` (N,).

    ``p`` (N, 3) the followers' and ``p0`` (3,) the leader's positions [m]; ``dw`` as
    :func:`preview_brackets` has it. Every vehicle above hovers (thrust m g of like
    vehicles), so follower i takes g * sum_up (1 - exp(-R^2 / sigma^2)) exp(-r^2 / sigma^2)
    (:meth:`ptf_mujoco.vehicle.downwash.DownwashModel.forces` per unit mass).
    """
    spread, origin, span, g = dw[0], dw[1], dw[2], dw[3]
    span2 = span * span
    n = p.shape[0]
    for lo in range(n):
        share = 0.0
        for up in range(-1, n):
            q = p0 if up < 0 else p[up]
            dz = q[2] - p[lo, 2]
            if up == lo or not dz > 0.0:
                continue
            sg = spread * (dz + origin)
            s2 = sg * sg
            dx = q[0] - p[lo, 0]
            dy = q[1] - p[lo, 1]
            share += -math.expm1(-span2 / s2) * math.exp(-(dx * dx + dy * dy) / s2)
        out[lo] = g * share


@njit(cache=True)
def preview_brackets(kind, H, b, lp, h_max, track_gain, brake_accel, leader_bw, use_filter, cfg,
                     p_init, offsets, p0tab, v0tab, dt, speed_max, vspeed_max, accel_max, kp, ki, att,
                     substeps, tol, quiet_tol, quiet_steps, settle, dw):  # pragma: no cover - compiled
    """Settling time of every bracket of the preview, written into ``settle`` (B,) [s].

    Parameters
    ----------
    kind, lp : int, (L,) ndarray
        The law of the reference layer (``reference_kernel.kernel_spec``).
    H, b : (N, N), (N,) ndarray
        The graph's H = L + B and leader links.
    h_max, track_gain, brake_accel : float
        The reference layer's longest substep [s], the tracking slope [1/s] and the
        planned deceleration [m/s^2].
    leader_bw : float
        Bandwidth of the leader's alpha-beta tracker [rad/s]; <= 0 for none.
    use_filter : bool
        Whether the collision-avoidance filter (constants ``cfg``) acts on the command.
    p_init, offsets : (N, 3) ndarray
        Start positions and formation offsets [m].
    p0tab, v0tab : (K + 1, 3) ndarray
        The leader's planned position [m] and velocity [m/s] at the law's times k dt.
    dt : float
        The law's period [s].
    speed_max, vspeed_max, accel_max : float
        Horizontal and vertical speed limits [m/s], the acceleration limit [m/s^2].
    kp, ki : (3,) ndarray
        The velocity PI's gains [1/s], [1/s^2].
    att : (B,) ndarray
        Per bracket, the attitude lag's discrete factor 1 - exp(-omega h / lag_scale).
    substeps : int
        Envelope-model steps per law period.
    tol, quiet_tol : float
        Settling tolerance and the quiet threshold on max_i |xi_i| [m].
    quiet_steps : int
        Quiet law periods in a row, in every bracket, after which the preview stops.
    settle : (B,) ndarray
        Out: the first time after which max_i |xi_i| stays <= tol [s] (inf: never
        within the horizon).
    dw : (4,) ndarray
        The wake between the vehicles: ``DownwashModel.coefficients`` (spread, origin [m],
        span radius [m]) and g [m/s^2]; a span radius <= 0 for none. Each vehicle above
        another (the leader included) hovers (thrust m g), and the one below takes
        g times its share (:func:`wake_accel_into`), held over the law period.

    Returns
    -------
    int
        Law periods evaluated (K + 1 when the preview ran to the horizon).
    """
    n_b = att.shape[0]
    n_f = p_init.shape[0]
    n_steps = p0tab.shape[0] - 1
    h = dt / substeps
    r = np.empty((n_b, n_f, 3))
    p = np.empty((n_b, n_f, 3))
    v = np.zeros((n_b, n_f, 3))
    acc = np.zeros((n_b, n_f, 3))
    integ = np.zeros((n_b, n_f, 3))
    est = np.zeros((n_b, 7))  # leader tracker: position, velocity, started flag
    last_above = np.full(n_b, -1)
    quiet = np.zeros(n_b, dtype=np.int64)
    pb = np.empty((n_f, 3))
    u = np.empty((n_f, 3))
    wake = np.zeros(n_f)
    want = np.empty(3)
    err = np.empty(3)
    for j in range(n_b):
        for i in range(n_f):
            for a in range(3):
                p[j, i, a] = p_init[i, a]
                r[j, i, a] = p_init[i, a] - offsets[i, a]
    k = 0
    while k <= n_steps:
        all_quiet = True
        for j in range(n_b):
            sq = 0.0
            for i in range(n_f):
                s = 0.0
                for a in range(3):
                    pb[i, a] = p[j, i, a] - offsets[i, a]
                    x = pb[i, a] - p0tab[k, a]
                    s += x * x
                if s > sq:
                    sq = s
            e = math.sqrt(sq)
            if e > tol:
                last_above[j] = k
            if k == n_steps:
                continue
            # the realised command: reference layer plus tracking, then the filter
            passed, _ = reference_command_into(kind, H, b, lp, h_max, track_gain, brake_accel, leader_bw,
                                               est[j], r[j], pb, p0tab[k], v0tab[k], offsets, k * dt, dt,
                                               use_filter, cfg, u)
            if passed and e <= quiet_tol:
                quiet[j] += 1
            else:
                quiet[j] = 0
            if quiet[j] < quiet_steps:
                all_quiet = False
            # the envelope-limited vehicle
            for i in range(n_f):
                sh = math.hypot(u[i, 0], u[i, 1])
                f = speed_max / max(sh, speed_max)
                u[i, 0] *= f
                u[i, 1] *= f
                u[i, 2] = min(max(u[i, 2], -vspeed_max), vspeed_max)
            if dw[2] > 0.0:
                wake_accel_into(p[j], p0tab[k], dw, wake)
            for _ in range(substeps):
                for i in range(n_f):
                    for a in range(3):
                        err[a] = u[i, a] - v[j, i, a]
                        want[a] = kp[a] * err[a] + integ[j, i, a] + 0.0
                    ah = math.hypot(want[0], want[1])
                    hit = ah > accel_max
                    f = accel_max / max(ah, accel_max)
                    want[0] *= f
                    want[1] *= f
                    want[2] = min(max(want[2], -accel_max), accel_max)
                    for a in range(3):
                        freeze = hit and a < 2 and err[a] * want[a] > 0
                        integ[j, i, a] += 0.0 if freeze else ki[a] * err[a] * h
                        acc[j, i, a] += att[j] * (want[a] - acc[j, i, a])
                        v[j, i, a] += h * acc[j, i, a]
                        if a == 2:
                            v[j, i, a] -= h * wake[i]  # (after the lag's update, as the numpy preview)
                        p[j, i, a] += h * v[j, i, a]
        if k < n_steps and all_quiet:
            k += 1
            break
        k += 1
    for j in range(n_b):
        if last_above[j] < 0:
            settle[j] = 0.0
        elif last_above[j] + 1 <= n_steps:
            settle[j] = (last_above[j] + 1) * dt
        else:
            settle[j] = np.inf
    return k

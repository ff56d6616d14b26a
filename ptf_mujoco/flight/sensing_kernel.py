"""The :class:`~ptf_mujoco.flight.sensing.Localisation`, compiled: one law period per call.

:func:`localise_into` does what ``Localisation.__call__`` does for the law period k, in its
operations and order, so that the estimates are the same bit for bit
(tests/test_sensing_kernel.py). With ``imu_noise`` (inertial aiding, ``lints[MODE]`` =
:data:`AIDED`):

1. the track: the velocity increments since the last period (the true ones plus the
   accelerometer's noise, row k - 1 of the :class:`~ptf_mujoco.flight.sensing.ImuDraws`
   table), the dead-reckoned position by the trapezoid rule;
2. the channel: where the :func:`~ptf_mujoco.flight.sensing.fix_schedule` takes a fix at
   k, every vehicle's position plus its noise (the :class:`~ptf_mujoco.flight.sensing.FixDraws`
   table), kept where the table keeps it; the track at k stored;
3. every fix delivered by k, oldest first: its drift sample (the fix less the track at the
   fix's stamp) fused into the vehicle's filter at the stamp
   (:func:`ptf_controllers.estimator_kernel.kalman_fuse`);
4. the estimates of the present: the track plus each filter predicted to t = k dt.

Without it (``lints[MODE]`` = :data:`CONSTANT_VELOCITY`) there is no track: each vehicle's
filter is the constant-velocity model of its position itself (``Localisation`` with
:func:`~ptf_mujoco.flight.sensing.estimator_for`'s filter), started at the true position at
rest with the prior velocity variance held in ``c[:, 2]``, a fix fused as it was taken,
and the estimate of the present the filter predicted to t.

The random numbers are the tables the Python path draws (from the same streams, in the
same order), so both paths read the same numbers. :class:`CompiledLocalisation` holds the
state and is called as ``Localisation`` is (the run loop's periods that Python flies);
:func:`ptf_mujoco.flight.flight_kernel.fly_periods` calls :func:`localise_into` on the
same arrays for the periods it flies. A period already localised (``lints[0] == k``)
is not done twice: its estimates are kept in ``est``.

Covered: both filters, any rate, latency, noise and loss, a run of known length.
"""

from __future__ import annotations

import math

import numpy as np

from ptf_controllers.jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402

from ptf_controllers.estimator import acceleration_psd  # noqa: E402
from ptf_controllers.estimator_kernel import kalman_fuse, kalman_start  # noqa: E402

from .sensing import (  # noqa: E402
    FixDraws,
    ImuDraws,
    accel_envelope,
    fix_schedule,
    imu_psd,
    imu_rng,
    law_period,
    n_fixes,
    sensing_rng,
)

#: Entries of ``lints``: the period last localised (-1: none yet), fixes delivered so far,
#: samples delivered so far (kept links), stale samples dropped, the filter (:data:`AIDED`
#: or :data:`CONSTANT_VELOCITY`).
LAST, DELIVERED, SAMPLES, STALE, MODE = 0, 1, 2, 3, 4
#: ``lints[MODE]``: the drift filter of a dead-reckoned track (``imu_noise``), or the
#: constant-velocity filter of the fixes themselves (no accelerometer).
AIDED, CONSTANT_VELOCITY = 1, 0


@njit(cache=True)
def localise_into(k, dt, pos, vel, q, r, noisy, lossy, fix_noise, keep, dv_noise, fix_at, taken_at, due,
                  fix_z, track, dr, x, c, stamp, lints, est):  # pragma: no cover - compiled
    """The estimates of law period k into ``est`` (2, M, dim): positions [m], velocities [m/s].

    Parameters
    ----------
    k : int
        The law period; t = k dt [s].
    pos, vel : (M, dim) ndarray
        The vehicles' true positions [m] and velocities [m/s] at t, leader first.
    q, r : float
        The filter's process density [m^2/s^3] (the accelerometer's, or the acceleration
        envelope's) and a fix's variance [m^2].
    noisy, lossy : bool
        Whether the fixes have noise, losses.
    fix_noise, keep : (F, M, dim), (F, M) ndarray
        Each fix's noise [m] and kept links (the tables).
    dv_noise : (K, M, dim) ndarray
        Each period's velocity-increment noise [m/s] (row k - 1 for period k; not read
        without aiding).
    fix_at, due : (K,) int ndarray
        The fix taken at each period (-1: none) and the fixes delivered by its end.
    taken_at : (F,) int ndarray
        The period each fix is taken at.
    fix_z, track : (F, M, dim), (K, M, dim) ndarray
        The fixes as taken [m]; the track at each period [m] (written here; not read
        without aiding).
    dr : (3, M, dim) ndarray
        The track d, its velocity and the last true velocity [m, m/s, m/s] (not read
        without aiding).
    x, c, stamp
        The filters (``estimator_kernel``'s arrays); without aiding, ``c[:, 2]`` holds
        the prior's velocity variance [m^2/s^2] until the start.
    lints : (5,) int64 ndarray
        :data:`LAST`, :data:`DELIVERED`, :data:`SAMPLES`, :data:`STALE`, :data:`MODE`.
    """
    if lints[0] == k:
        return
    t = k * dt
    m, dim = pos.shape[0], pos.shape[1]
    aided = lints[4] == 1
    if not aided:
        if lints[0] < 0:  # the start: the true positions, at rest (LinkKalman.start)
            for i in range(m):
                for a in range(dim):
                    x[i, 0, a] = pos[i, a]
                    x[i, 1, a] = 0.0
                c[i, 0] = 0.0
                c[i, 1] = 0.0  # c[i, 2]: the prior's velocity variance, kept
                stamp[i] = t
    elif lints[0] < 0:  # the start: the track at the true state, the drift exactly zero
        for i in range(m):
            for a in range(dim):
                dr[0, i, a] = pos[i, a]
                dr[1, i, a] = vel[i, a]
                dr[2, i, a] = vel[i, a]
        kalman_start(x, c, stamp, t)
    else:
        h = 0.5 * dt
        for i in range(m):
            for a in range(dim):
                dv = vel[i, a] - dr[2, i, a] + dv_noise[k - 1, i, a]
                dr[2, i, a] = vel[i, a]
                vd = dr[1, i, a] + dv
                dr[0, i, a] = dr[0, i, a] + h * (dr[1, i, a] + vd)  # the trapezoid rule
                dr[1, i, a] = vd
    lints[0] = k
    f = fix_at[k]
    if f >= 0:
        for i in range(m):
            for a in range(dim):
                fix_z[f, i, a] = pos[i, a] + fix_noise[f, i, a] if noisy else pos[i, a]
    if aided:
        for i in range(m):
            for a in range(dim):
                track[k, i, a] = dr[0, i, a]
    z = np.empty(dim)
    for g in range(lints[1], due[k]):
        km = taken_at[g]
        t_m = km * dt
        for i in range(m):
            if lossy and not keep[g, i]:
                continue
            lints[2] += 1
            for a in range(dim):
                z[a] = fix_z[g, i, a] - track[km, i, a] if aided else fix_z[g, i, a]
            if not kalman_fuse(x, c, stamp, i, t_m, z, q, r):
                lints[3] += 1
    lints[1] = due[k]
    for i in range(m):
        tau = t - stamp[i]
        for a in range(dim):
            if aided:
                est[0, i, a] = dr[0, i, a] + (x[i, 0, a] + tau * x[i, 1, a])
                est[1, i, a] = dr[1, i, a] + x[i, 1, a]
            else:  # LinkKalman.predict: the fused position, moved on at the estimated velocity
                est[0, i, a] = x[i, 0, a] + tau * x[i, 1, a]
                est[1, i, a] = x[i, 1, a]


class CompiledLocalisation:
    """The state of :func:`localise_into` for one run of ``n_periods`` law periods, and a
    call that is ``Localisation``'s (for the periods Python flies).

    Parameters
    ----------
    scenario : Scenario
        A MuJoCo scenario with a sensor (:func:`compiled_localisation` checks), with or
        without ``imu_noise``.
    n_periods : int
        Law periods of the run, 0 .. n_periods - 1 (the run loop's n_steps + 1).
    """

    def __init__(self, scenario, n_periods: int):
        spec = scenario.sensing
        self.dt = dt = law_period(scenario)
        m, dim = scenario.n_followers + 1, scenario.dimension
        self.n_periods = int(n_periods)
        self.fix_at = np.full(self.n_periods, -1, dtype=np.int64)
        self.taken_at, self.due = fix_schedule(spec, dt, self.n_periods)
        self.fix_at[self.taken_at] = np.arange(len(self.taken_at))
        n_f = max(len(self.taken_at), 1)
        draws = FixDraws(spec, m, sensing_rng(scenario.seed), dim=dim, n_fixes=n_fixes(spec, dt, self.n_periods))
        self.fix_noise = np.ascontiguousarray(draws.noise[:n_f])
        self.keep = np.ascontiguousarray(draws.keep[:n_f])
        self.aided = spec.imu_noise is not None
        self.r = spec.position_noise ** 2
        self.c = np.zeros((m, 3))
        if self.aided:
            dv_sigma = math.sqrt(imu_psd(spec) * dt)
            imu = ImuDraws(dv_sigma, m, imu_rng(scenario.seed), dim=dim, n_rows=max(self.n_periods - 1, 1))
            self.dv_noise = np.ascontiguousarray(imu.dv[:max(self.n_periods - 1, 1)])
            self.q = imu_psd(spec)
            self.track = np.zeros((self.n_periods, m, dim))
        else:  # estimator_for's filter: no accelerometer, no track
            self.dv_noise = np.zeros((1, m, dim))
            self.q = acceleration_psd(accel_envelope(scenario), spec.sample_period(dt))
            self.c[:, 2] = scenario.mujoco.speed_max ** 2  # the prior's velocity variance
            self.track = np.zeros((1, m, dim))
        self.noisy, self.lossy = spec.position_noise > 0.0, spec.loss > 0.0
        self.fix_z = np.zeros((n_f, m, dim))
        self.dr = np.zeros((3, m, dim))
        self.x = np.zeros((m, 2, dim))
        self.stamp = np.zeros(m)
        self.lints = np.array([-1, 0, 0, 0, AIDED if self.aided else CONSTANT_VELOCITY], dtype=np.int64)
        self.est = np.zeros((2, m, dim))

    @property
    def samples(self) -> int:
        """Samples delivered so far (as ``Localisation.samples``)."""
        return int(self.lints[SAMPLES])

    def args(self) -> tuple:
        """The arguments of :func:`localise_into` after k, dt, pos and vel."""
        return (self.q, self.r, self.noisy, self.lossy, self.fix_noise, self.keep, self.dv_noise, self.fix_at,
                self.taken_at, self.due, self.fix_z, self.track, self.dr, self.x, self.c, self.stamp, self.lints,
                self.est)

    def __call__(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimated present positions [m] and velocities [m/s] (M, dim) at t = k dt."""
        k = int(round(t / self.dt))
        if not 0 <= k < self.n_periods:
            raise ValueError(f"law period {k} outside the run's 0..{self.n_periods - 1}")
        localise_into(k, self.dt, np.ascontiguousarray(positions, dtype=float),
                      np.ascontiguousarray(velocities, dtype=float), *self.args())
        return self.est[0].copy(), self.est[1].copy()


def no_localisation() -> tuple:
    """Arguments of :func:`localise_into` of the types :meth:`CompiledLocalisation.args`
    gives, for a run that senses ideally (not read: one compiled ``fly_periods`` for both)."""
    f3, i1 = np.zeros((1, 1, 3)), np.zeros(1, dtype=np.int64)
    return (0.0, 0.0, False, False, f3, np.ones((1, 1), dtype=bool), f3, i1, i1.copy(), i1.copy(), f3.copy(),
            f3.copy(), np.zeros((3, 1, 3)), np.zeros((1, 2, 3)), np.zeros((1, 3)), np.zeros(1),
            np.array([-1, 0, 0, 0, AIDED], dtype=np.int64), np.zeros((2, 1, 3)))


def compiled_localisation(scenario, n_periods: int) -> CompiledLocalisation | None:
    """The compiled localisation of a run, or None where there is none (ideal sensing:
    nothing to localise; a kinematic plant, which has no compiled periods)."""
    spec = scenario.sensing
    if spec.is_ideal(law_period(scenario)) or scenario.mujoco is None:
        return None
    return CompiledLocalisation(scenario, n_periods)

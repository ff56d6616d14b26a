"""Runs of law periods in one compiled call: the command, the plant's period and the samples.

The run loop (:func:`ptf_mujoco.flight.runner.run_controller`) does per law period: the law's
command from the measured state, a sample, the plant's period, its book-keeping. With
every part compiled, what is left between them is Python: the loop, the wrappers, the
sampling. :func:`fly_periods` does those same steps, for one period after another, in
one call, as long as nothing needs Python:

1. the command of the two-layer realisation (``command_kernel.reference_command_into``)
   from the plant's positions and velocities (p_bar = p - h, the leader's p0 and v0), or,
   under a ``[sensing]`` sensor, from their estimates
   (:func:`~ptf_mujoco.flight.sensing_kernel.localise_into`, the compiled twin of
   :class:`~ptf_mujoco.flight.sensing.Localisation`, on the state the run loop's own
   periods use too);
2. the sample of the period's start (time, leader and followers, the command, the
   attitudes and rotor thrusts) into the run's arrays;
3. the plant's period (``plant_kernel.plant_steps`` then ``plant_kernel.period_end``)
   and its counts, and the interval's entries (saturated, limited command) of the sample.

It stops, handing back to Python, before a period whose plant table ends within it, at a
command that is not finite (sampled, not flown), and after a period whose book-keeping
needs Python (pairs within the separation margin, where their exact hull distance is not
computed here; a contact between two vehicles' hulls, which the plant's steps look for
after every physics step, for the plant to report; a tripped envelope check). Python
then does what the run loop does there and calls again. The operations are the Python path's, in
its order, so the trajectories, samples and reports are the same bit for bit
(tests/test_flight_kernel.py); the command energy is summed afterwards from the samples,
by the run loop's own expression.
"""

from __future__ import annotations

import numpy as np

from ptf_controllers.jit_cache import configure as _configure_cache

_configure_cache()  # the on-disk cache goes to a user folder (jit_cache), before any @njit

from numba import njit  # noqa: E402

from ptf_controllers.command_kernel import reference_command_into  # noqa: E402
from ptf_mujoco.flight.sensing_kernel import localise_into, no_localisation  # noqa: E402
from ptf_mujoco.plant.plant_kernel import (  # noqa: E402
    PERIOD_BOUND,
    PERIOD_CLOSE,
    PERIOD_TRIP,
    exact_separation,
    period_end,
    plant_steps,
)

#: Why :func:`fly_periods` handed back: the run is done (its last sample taken).
DONE = 0
#: The plant's table ends within the next period: Python flies it, then calls again.
TABLE = 1
#: The command of the period is not finite: sampled, not flown.
NOT_FINITE = 2
#: A period was flown whose book-keeping needs Python (the bits of ``period_end`` in ``code``).
BOOK = 3
#: Bit of the period-end code handed back with :data:`BOOK`: a physics step of the period
#: had a contact between two vehicles' hulls (in ``hit``), for ``MujocoPlant._check_contacts``
#: to report (where set with ``exact``, the separation of that period is already booked).
PERIOD_CONTACT = 8


@njit(cache=True)
def fly_periods(kind, H, b, lp, h_max, track_gain, brake_accel, leader_bw, est, r, offsets, use_filter, cfg,
                par, kv, qpos, qvel, cmdff, ref, flags, inner_dt, integ, pref, rotor_est, thrust, status, out,
                rot, sat_count, ctrl, loss, xfrc, force, air, drag, mj, n_inner, n_physics, physics_dt, dw,
                pairs, rsum, gap, close, sep_out, warn, fatal, limits, act_force,
                exact, mj_exact, ncon, geom_start, geom_ab, contacts, geom_vehicle, hit,
                ints, floats, state, sat_steps,
                t_s, lead_s, lead_v, pos_s, vel_s, u_s, quat_s, thrust_s, sat_s, velcmd_s,
                sensed, loc):  # pragma: no cover
    """Law periods from ``ints[0]`` on, until one needs Python; returns (reason, period-end bits).

    Parameters
    ----------
    kind ... cfg
        The command, as ``reference_command_into`` takes it (``est`` and ``r`` updated).
    par ... drag, mj, n_physics
        The plant's period, as ``plant_steps`` takes it (buffers updated).
    n_inner : int
        Inner steps per law period.
    physics_dt : float
        Physics step [s].
    dw : (3,) or (0,) ndarray
        The downwash coefficients, as ``plant_steps`` takes them (with ``act_force``).
    pairs ... limits
        As ``period_end`` takes them.
    act_force : (M, 4) ndarray
        MuJoCo's ``actuator_force`` rows of the vehicles (the rotor thrusts applied).
    exact : bool
        Whether the exact distances of close pairs run here
        (:func:`~ptf_mujoco.plant.plant_kernel.exact_separation` with ``mj_exact``,
        ``geom_start`` and ``geom_ab``); otherwise a period with close pairs is handed
        back (:data:`BOOK`).
    ncon, contacts, geom_vehicle, hit
        The contact check after every physics step, as
        :func:`~ptf_mujoco.plant.plant_kernel.physics_steps` takes them (``ncon`` (1,)
        views MuJoCo's contact count); a period in which it recorded a hull contact in
        ``hit`` is handed back (:data:`BOOK` with :data:`PERIOD_CONTACT`).
    ints : (6,) int64 ndarray
        In and out: the period k, the sample j, the plan table's row of the next inner
        step, the physics steps taken, the last period n_steps, the inner steps left in the table.
    floats : (7,) ndarray
        In and out: the law period dt [s], the smallest separation bound [m], its pair,
        its time [s] (``MujocoPlant._sep_bound``), the smallest exact distance [m], its
        pair, its time [s] (``MujocoPlant._sep_exact``).
    state : (2, M, 3) ndarray
        In and out: the vehicles' positions and velocities at the period's start.
    sat_steps : (N,) ndarray
        The followers' saturated inner steps, added to.
    t_s ... velcmd_s
        The run's sample arrays (time, leader position and velocity, followers' positions,
        velocities and commands, attitudes, rotor thrusts, saturated, limited command).
    sensed : bool
        Whether the command sees the state through the sensor and its estimators:
        :func:`~ptf_mujoco.flight.sensing_kernel.localise_into` with ``loc`` (its
        arguments after k, dt, positions and velocities) before each period's command.
    """
    k, j, k_ref, k_physics, n_steps, room = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
    dt = floats[0]
    m = state.shape[1]
    n_f = m - 1
    pb = np.empty((n_f, 3))
    u = np.empty((n_f, 3))
    nxt = np.empty_like(state)
    (lq, lr, noisy, lossy, fix_noise, keep, dv_noise, fix_at, taken_at, due, fix_z, track, dr, lx, lc, lstamp,
     lints, lest) = loc
    reason = DONE
    code = 0
    while k <= n_steps:
        if k < n_steps and room < n_inner:
            reason = TABLE
            break
        t = k * dt
        if sensed:  # what the law sees: the sensor's fixes through the estimators
            localise_into(k, dt, state[0], state[1], lq, lr, noisy, lossy, fix_noise, keep, dv_noise, fix_at,
                          taken_at, due, fix_z, track, dr, lx, lc, lstamp, lints, lest)
            seen = lest
        else:
            seen = state
        for i in range(n_f):
            for a in range(3):
                pb[i, a] = seen[0, i + 1, a] - offsets[i, a]
        reference_command_into(kind, H, b, lp, h_max, track_gain, brake_accel, leader_bw, est, r, pb,
                               seen[0, 0], seen[1, 0], offsets, t, dt, use_filter, cfg, u)
        # the sample of the period's start
        t_s[j] = t
        for a in range(3):
            lead_s[j, a] = state[0, 0, a]
            lead_v[j, a] = state[1, 0, a]
        for i in range(n_f):
            for a in range(3):
                pos_s[j, i, a] = state[0, i + 1, a]
                vel_s[j, i, a] = state[1, i + 1, a]
                u_s[j, i, a] = u[i, a]
        for i in range(m):
            for a in range(4):
                quat_s[j, i, a] = qpos[i, 3 + a]
                thrust_s[j, i, a] = act_force[i, a]
        j += 1
        if k == n_steps:
            k += 1
            break
        finite = True
        for i in range(n_f):
            for a in range(3):
                if not np.isfinite(u[i, a]):
                    finite = False
        if not finite:
            reason = NOT_FINITE
            break
        # the plant's period (MujocoPlant._step_compiled / _step_period)
        for i in range(n_f):
            for a in range(3):
                cmdff[0, i + 1, a] = u[i, a]
                cmdff[1, i + 1, a] = 0.0
        for i in range(m):
            sat_count[i] = 0.0
        plant_steps(par, kv, qpos, qvel, cmdff, ref, k_ref, n_inner, flags, inner_dt, integ, pref, rotor_est,
                    thrust, status, out, rot, sat_count, ctrl, loss, xfrc, force, air, drag,
                    mj, n_physics, k_physics, physics_dt, dw, act_force, ncon, contacts, geom_vehicle, hit)
        k_ref += n_inner
        room -= n_inner
        k_physics += n_inner * n_physics
        code = period_end(qpos, qvel, nxt, pairs, rsum, gap, close, floats[1], sep_out, warn, fatal, limits)
        for s in range(2):
            for i in range(m):
                for a in range(3):
                    state[s, i, a] = nxt[s, i, a]
        # MujocoPlant._count_interval and the interval's entries of sample j - 1
        for i in range(n_f):
            sat_steps[i] += sat_count[i + 1]
            sat_s[j - 1, i] = sat_count[i + 1] > 0
            for a in range(3):
                velcmd_s[j - 1, i, a] = out[i + 1, 7 + a]
        if exact and not code & PERIOD_TRIP:
            # MujocoPlant.book in its order: exact distances, the bound, then contacts
            t_end = k_physics * physics_dt
            if code & PERIOD_CLOSE:
                exact_separation(mj_exact[0], mj_exact[1], mj_exact[2], mj_exact[3], close, int(sep_out[2]), gap,
                                 rsum, geom_start, geom_ab, t_end, floats[4:7])
            if code & PERIOD_BOUND:
                floats[1] = sep_out[0]
                floats[2] = sep_out[1]
                floats[3] = t_end
            code = 0
        elif code & PERIOD_BOUND and not code & (PERIOD_CLOSE | PERIOD_TRIP):
            floats[1] = sep_out[0]
            floats[2] = sep_out[1]
            floats[3] = k_physics * physics_dt
            code = 0
        if hit[0] >= 0:  # a hull contact in one of the period's physics steps
            code |= PERIOD_CONTACT
        k += 1
        if code & (PERIOD_CLOSE | PERIOD_TRIP | PERIOD_BOUND | PERIOD_CONTACT):
            reason = BOOK
            break
    ints[0], ints[1], ints[2], ints[3], ints[5] = k, j, k_ref, k_physics, room
    return reason, code


class Segments:
    """Binds :func:`fly_periods` to one run: the flown law, the plant and the run's sample arrays.

    Built by :func:`segments_for` where the run qualifies; :meth:`fly` runs periods until
    one needs Python and brings the plant's Python-side state up to date.
    """

    def __init__(self, flown, plant, n_steps: int, samples: dict, localisation=None):
        self.flown, self.plant, self.samples = flown, plant, samples
        #: The sensor and its estimators (:class:`~ptf_mujoco.flight.sensing_kernel.CompiledLocalisation`),
        #: None for ideal sensing; the run loop's own periods call it too.
        self.localisation = localisation
        self._loc = no_localisation() if localisation is None else localisation.args()
        self.n_steps = n_steps
        self.ints = np.zeros(6, dtype=np.int64)
        self.floats = np.zeros(7)
        self.state = np.empty((2, plant.index.n_vehicles, 3))

    def fly(self, k: int, j: int) -> tuple[int, int, int, int, int]:
        """Periods from k (sample j) on, after ``flown.reset``.

        Returns (reason, period-end bits, next k, next j, periods flown); the plant's
        Python-side state (time, counts, positions, separation bound) is brought up to
        date. With reason :data:`BOOK` the caller finishes the last period's book-keeping.
        """
        p, fl = self.plant, self.flown
        kind, lp, cfg = fl.kernel
        tr, topo = fl.tracker, fl.law.topology
        ks = p.ctrl.kernel_state(p.inner_dt)
        ints, floats, state = self.ints, self.floats, self.state
        k_ref, room, sep_bound, sep_exact = p.segment_start()
        physics0 = p.k_physics
        ints[:] = (k, j, k_ref, physics0, self.n_steps, room)
        floats[:] = (p.dt, *sep_bound, *sep_exact)
        state[0], state[1] = p.positions, p.velocities
        sat = p.sat_count_buffer()
        s = self.samples
        reason, code = fly_periods(
            kind, topo.H, topo.leader_links, lp, tr.h_max, tr.track_gain, tr.brake_accel, fl._leader_bw,
            fl._est, tr.r, fl._offsets_c, cfg is not None, fl._cfg, *p.segment_args(ks, sat),
            ints, floats, state, p.saturated_steps,
            s["t"], s["lead"], s["lead_v"], s["pos"], s["vel"], s["u"], s["quat"], s["rotor_thrust"],
            s["saturated"], s["vel_cmd"], self.localisation is not None, self._loc)
        flown = (int(ints[3]) - physics0) // (p.n_inner * p.n_physics)
        p.segment_done(ks, int(ints[2]), int(ints[3]), flown, state, floats, sat)
        return int(reason), int(code), int(ints[0]), int(ints[1]), flown


def segments_for(scenario, flown, plant, *, stride: int, leader_acc: bool, n_steps: int, samples):
    """A :class:`Segments` for this run, or None where its periods must go through Python.

    ``samples`` is called (once, where the run qualifies) for the run's sample arrays by name.

    The compiled segments cover a plant that has compiled law periods (the run loop
    asks ``plant.compiled_periods`` first: the MuJoCo plant) on its compiled law period
    (no wind), the compiled command of the two-layer realisation, no faults, no leader
    acceleration feed-forward, a sample every law period, and ideal sensing or any sensor
    (:mod:`ptf_mujoco.flight.sensing_kernel`: the inertially aided estimators, or the
    constant-velocity ones without ``imu_noise``).
    """
    if flown.kernel is None or leader_acc or stride != 1 or scenario.faults.any:
        return None
    localisation = None
    if not scenario.sensing.is_ideal(plant.dt):
        from .sensing import law_period
        from .sensing_kernel import compiled_localisation

        if law_period(scenario) != plant.dt:
            return None
        localisation = compiled_localisation(scenario, n_steps + 1)
        if localisation is None:  # a sensor the compiled localisation does not cover
            return None
    if plant.wind is not None or not getattr(plant, "fused_period", False) or plant.period_kernel() is None:
        return None
    m = plant.index.n_vehicles
    if not np.array_equal(plant.index.actuator_id.ravel(), np.arange(4 * m)):
        return None
    return Segments(flown, plant, n_steps, samples(), localisation)

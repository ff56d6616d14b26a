"""The quadrotor plant: models/quad_swarm.xml in MuJoCo, under the cascaded inner loop.

One call of :meth:`MujocoPlant.step` is one outer-loop (formation-law) interval. Within
it the inner loop runs every ``inner_dt`` and physics every ``dt``:

- followers: velocity mode, the formation law's output is the velocity command;
- leader: position mode on its reference p_0(t) with velocity and acceleration
  feed-forward (the leader knows its own plan; the followers do not);
- drag and the force disturbance: a force on every body (``xfrc_applied``), the drag
  from each body's velocity relative to the air (at rest when the scenario has no
  wind), plus the followers' force disturbance, evaluated at every inner-loop step and
  held over its physics substeps (at the default rates, 2 ms).

MuJoCo's contacts are looked at after every physics step, where it has any
(``ncon > 0``): the first contact between two vehicles' hulls is kept with the time of
its physics step. After every outer interval the plant checks the run
(:meth:`MujocoPlant._check`): such a contact ends it with
:class:`~ptf_mujoco.base.errors.CollisionError` (at that step's time); divergence, a
crash, a flip or a vehicle beyond the bound with
:class:`~ptf_mujoco.base.errors.SimulationError`. Contacts with the ground do not end
a run. The plant also tracks the smallest distance between two vehicles' collision
hulls (:meth:`MujocoPlant.separation_report`).

All N + 1 vehicles share one :class:`CascadeController` call per inner step: the
leader's position loop (``kp (p_0 - p) + v_0``) is evaluated here and handed over as
its velocity command, with its plan's acceleration as feed-forward and the design's
setpoint weight (the followers may fly b = 1, see :meth:`MujocoPlant.configure`).
The plan and the force disturbance are tabulated per block of inner steps, and state
and commands go through reshaped views of MuJoCo's buffers where the model's layout
allows (see :meth:`MujocoPlant._bind_views`).

With the compiled backend and no wind field, a whole outer interval is one compiled
call (:func:`ptf_mujoco.plant.plant_kernel.plant_period`): its inner steps with MuJoCo's C
``mj_step`` between them, each followed by the contact check, the state read-back, the
separation prefilter and a cheap test of the run's envelope; Python then does only what
that call flags (exact hull distances of close pairs, a hull contact to report, the
detailed checks that name a failure). See :meth:`MujocoPlant._step_period`.

The followers' law sees only measured positions (of graph neighbours and, where
b_i > 0, of the leader), as in the paper.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ptf_controllers.cascade import CascadeController, position_command, quat_to_rotmat
from ptf_mujoco.base.errors import CollisionError, SimulationError
from ptf_mujoco.scenario import Scenario
from ptf_mujoco.vehicle.aero import DragModel
from ptf_mujoco.vehicle.design_cache import inner_loop_design as cached_inner_loop_design
from ptf_mujoco.vehicle.downwash import DownwashModel
from ptf_mujoco.vehicle.model import VehicleHulls, load_swarm, rotor_disc_areas

from .dryden import DrydenTurbulence
from .wind import CompositeWind, ConstantWind, OneMinusCosineGust, SinusoidWind


def inner_loop_design(params, sample_time: float, options: dict | None = None):
    """Inner-loop gains for these vehicle parameters, designed once per vehicle.

    Kept in memory and in the user's cache folder (:mod:`ptf_mujoco.vehicle.design_cache`), so a
    fresh process reads the design back without importing python-control.
    """
    return cached_inner_loop_design(params, sample_time, options)


def build_wind(scenario: Scenario, n_vehicles: int):
    """The scenario's wind field (None when there is no wind: still air) and drag model.

    The drag model acts in either case; without wind the air is at rest.
    """
    w = scenario.mujoco.wind
    fields = []
    if np.any(w.mean != 0):
        fields.append(ConstantWind(w.mean))
    if w.sinusoid is not None:
        fields.append(SinusoidWind(w.sinusoid["amplitude"], w.sinusoid["omega"], w.sinusoid["phase"]))
    if w.dryden is not None and np.any(w.dryden["sigma"] > 0):
        sig, length = w.dryden["sigma"], w.dryden["length"]
        mean_dir = w.mean if np.linalg.norm(w.mean[:2]) > 1e-9 else np.array([1.0, 0.0, 0.0])
        fields.append(DrydenTurbulence(
            sigma_u=sig[0], sigma_v=sig[1], sigma_w=sig[2], L_u=length[0], L_v=length[1], L_w=length[2],
            airspeed=w.dryden["airspeed"], dt=scenario.mujoco.inner_dt, seed=scenario.seed,
            direction=mean_dir, n_points=n_vehicles,
        ))
    if w.gust is not None:
        fields.append(OneMinusCosineGust(w.gust["start"], w.gust["duration"], w.gust["amplitude"]))
    kw = {}
    if w.drag_linear is not None:
        kw["linear"] = w.drag_linear
    if w.drag_quadratic is not None:
        kw["quadratic"] = w.drag_quadratic
    drag = DragModel(**kw)
    field = None if not fields else (fields[0] if len(fields) == 1 else CompositeWind(fields))
    return field, drag


class MujocoPlant:
    """Seven (or N + 1) quadrotors in MuJoCo behind the plant interface of ``plants.py``."""

    name = "mujoco"

    def __init__(self, scenario: Scenario):
        if scenario.mujoco is None:
            raise ValueError("MujocoPlant needs a scenario with plant = 'mujoco'")
        self.scenario = scenario
        mj = scenario.mujoco
        self.model, self.index, params = load_swarm(mj.model)
        self.model.opt.timestep = scenario.dt
        self.disc_areas = rotor_disc_areas(self.model, self.index, source=mj.model)  # (N+1, 4) [m^2]
        if self.index.n_followers != scenario.n_followers:
            from ptf_mujoco.base.errors import ScenarioError

            raise ScenarioError(scenario.path, "model", f"{mj.model} has {self.index.n_followers} followers; "
                                f"the graph has {scenario.n_followers}", f"a model with {scenario.n_followers} followers")
        self.params = params
        self.design = inner_loop_design(self.params, mj.inner_dt, mj.inner_loop)
        self.data = mujoco.MjData(self.model)
        self.dt = mj.outer_dt
        self.inner_dt = mj.inner_dt
        self.n_inner = int(round(mj.outer_dt / mj.inner_dt))
        self.n_physics = int(round(mj.inner_dt / scenario.dt))
        n = self.index.n_vehicles
        common = dict(tilt_max=mj.tilt_max, speed_max=mj.speed_max, vspeed_max=mj.vspeed_max)
        self._common = common
        self._kp_pos = np.array(self.design.pos_kp)
        self.configure(smooth_command=False)
        self.wind, self.drag = build_wind(scenario, n)
        self._force_dist = mj.force_disturbance
        self._loss = scenario.faults.rotor_loss
        self._has_force = bool(np.any(self._force_dist.offset != 0) or np.any(self._force_dist.cos != 0)
                               or np.any(self._force_dist.sin != 0))
        self._body = self.index.body_id
        self._thrust = np.empty((n, 4))
        self._xfrc = np.zeros((n, 3))
        # air velocity at each body [m/s]; stays zero (still air) without wind
        self._air = np.zeros((n, 3))
        # the drag coefficients as the compiled inner step takes them: linear, quadratic
        self._drag_coeffs = np.ascontiguousarray(np.stack([self.drag.linear, self.drag.quadratic]))
        self._no_force = np.zeros((0, 3))
        # rotor downwash between the vehicles (ptf_mujoco.vehicle.downwash), where the scenario has it
        self.downwash = DownwashModel.of_model(self.model, self.index) if mj.downwash else None
        self._dw = self.downwash.coefficients if self.downwash is not None else np.zeros(0)
        self._bind_views()
        self._init_separation()
        # Command and acceleration feed-forward of all N + 1 vehicles for the one inner
        # loop: row 0 the leader (its position mode as a velocity command), rows 1: the
        # followers.
        # (The two share one buffer, the compiled inner step's input.)
        self._cmdff = np.zeros((2, n, 3))
        self._cmd = self._cmdff[0]
        self._acc_ff = self._cmdff[1]
        loss = self._loss
        # rotor loss for the compiled inner step: start, row, rotor column, thrust factor
        self._loss_row = (np.array([np.inf, 0.0, 0.0, 1.0]) if loss is None else
                          np.array([loss.start, loss.follower, loss.rotor - 1, 1.0 - loss.fraction]))
        # the compiled law period (see period_kernel), bound on the first step after a reset
        self.fused_period = True
        # one block of the plan for the whole run where it fits (no table end mid-flight)
        run_inner = int(round(scenario.duration / mj.inner_dt)) + self.n_inner + 1
        self.REFERENCE_BLOCK = min(max(type(self).REFERENCE_BLOCK, run_inner), self.REFERENCE_BLOCK_MAX)
        self.reset()

    #: Inner-loop steps of each precomputed block of the leader's plan [-]: at least
    #: this many, and as many as the scenario's run needs up to :attr:`REFERENCE_BLOCK_MAX`
    #: (set per plant; the plan is the same whatever the block, element by element).
    REFERENCE_BLOCK = 1024
    #: The longest block [-] (131 s at the default 2 ms inner step, 6.3 MB of table).
    REFERENCE_BLOCK_MAX = 65536
    #: Outer-loop steps of each precomputed block of :meth:`leader_reference` [-].
    OUTER_BLOCK = 256

    def _bind_views(self) -> None:
        """Views of the vehicles' rows in ``qpos``, ``qvel``, ``ctrl`` and ``xfrc_applied``.

        When the swarm's free joints, actuators and bodies are laid out in vehicle order
        without gaps (as the generator writes them), state is read and commands written
        through reshaped views of MuJoCo's buffers, with no index arithmetic per step;
        otherwise through the index arrays of :class:`SwarmIndex`.
        """
        idx, d, n = self.index, self.data, self.index.n_vehicles
        m = self.model
        self._qpos_view = self._qvel_view = self._ctrl_view = self._xfrc_view = self._act_force = None
        if (m.nq == 7 * n and np.array_equal(idx.qpos_adr, 7 * np.arange(n))
                and m.nv == 6 * n and np.array_equal(idx.qvel_adr, 6 * np.arange(n))):
            self._qpos_view = d.qpos.reshape(n, 7)
            self._qvel_view = d.qvel.reshape(n, 6)
        if m.nu == 4 * n and np.array_equal(idx.actuator_id.ravel(), np.arange(4 * n)):
            self._ctrl_view = d.ctrl.reshape(n, 4)
            self._act_force = d.actuator_force.reshape(n, 4)  # the rotor thrusts applied
        b0 = int(idx.body_id[0])
        if np.array_equal(idx.body_id, b0 + np.arange(n)):
            self._xfrc_view = d.xfrc_applied[b0:b0 + n, :3]
        qp, qv = self._qpos_view, self._qvel_view
        self._state_views = None if qp is None else (qp[:, :3], qv[:, :3], qp[:, 3:], qv[:, 3:])

    def _state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Positions, linear velocities, quaternions, angular velocities (N+1 rows).

        Views of MuJoCo's state where the layout allows (valid until the next step).
        """
        if self._state_views is not None:
            return self._state_views
        idx, d = self.index, self.data
        return (idx.positions(d), idx.linear_velocities(d), idx.quaternions(d),
                idx.angular_velocities(d))

    def _reference_block(self, k0: int) -> None:
        """Precompute the leader's plan and the force disturbance from inner step ``k0``.

        The same element-wise expressions as :meth:`leader_reference` and the force
        disturbance, evaluated on a vector of the times ``k dt`` instead of one scalar
        at a time (numpy gives equal results either way). Nothing writes into the
        tables, so the block a reset asks for again is kept.
        """
        key = (k0, self.REFERENCE_BLOCK)
        if getattr(self, "_ref_key", None) == key:  # the same block again (a reset): the table is unchanged
            return
        self._ref_key = key
        sc = self.scenario
        ks = (k0 + np.arange(self.REFERENCE_BLOCK)) * self.n_physics
        t = ks * sc.dt
        v = sc.leader_velocity
        self._ref_k0 = k0
        self._ref_p = sc.leader_position + v.integral(t)
        self._ref_v = v(t)
        self._ref_a = v.derivative(t)
        self._ref_force = self._force_dist(t) if self._has_force else None
        self._ref_force_rows = (self._no_force if self._ref_force is None else
                                np.ascontiguousarray(np.broadcast_to(self._ref_force, (t.size, 3)), dtype=float))
        # the plan as one (3, K, 3) table for the compiled inner step
        self._ref = np.ascontiguousarray(np.stack(np.broadcast_arrays(self._ref_p, self._ref_v, self._ref_a)),
                                         dtype=float)

    # ------------------------------------------------------------------ interface
    def configure(self, *, smooth_command: bool) -> None:
        """Set up the followers' inner loop for a formation law.

        ``smooth_command``: the velocity command is a smooth trajectory of its own (a
        realisation's feed-forward decides this: ``realise.Flown.setpoint_weight_one``),
        so the command prefilter (setpoint weight b < 1, which softens steps) would only
        add lag: the followers then use b = 1.
        """
        b = 1.0 if smooth_command else self.design.vel_setpoint_weight
        weights = np.full(self.index.n_vehicles, float(b))
        weights[0] = self.design.vel_setpoint_weight  # the leader's position mode
        # One controller for all N + 1 vehicles: the leader's position loop runs here
        # (step), so the controller sees it as a velocity command with feed-forward.
        self.ctrl = CascadeController(self.design, self.params, n_vehicles=self.index.n_vehicles,
                                      setpoint_weight=weights, **self._common)
        self._compiled_for = None  # the controller _compiled was found for

    def reset(self) -> None:
        sc = self.scenario
        mujoco.mj_resetData(self.model, self.data)
        pos = np.vstack([sc.leader_position, sc.follower_positions])
        self.index.set_poses(self.data, pos, np.array([1.0, 0.0, 0.0, 0.0]))
        self.index.set_velocities(self.data, np.zeros(3), np.zeros(3))
        hover = np.full((self.index.n_vehicles, 4), self.params.hover_thrust)
        self.index.set_controls(self.data, hover)
        self.index.set_rotor_states(self.data, hover)
        mujoco.mj_forward(self.model, self.data)
        self.ctrl.reset()
        self._reference_block(0)
        self._outer_block(0)
        self._k_inner = 0
        if self.wind is not None:
            self.wind.reset()
        self.t = 0.0
        self.k_physics = 0
        self.vel_cmd = np.zeros((sc.n_followers, 3))
        self.saturated = np.zeros(sc.n_followers, dtype=bool)
        self.saturated_steps = np.zeros(sc.n_followers)
        self.inner_steps = 0
        self._cmd[:] = 0.0
        self._acc_ff[:] = 0.0
        self._air[:] = 0.0
        self._read()
        self._reset_separation()
        self._track_separation()
        self._hit[:] = -1  # no hull contact recorded
        self._period = None  # the compiled period's arguments are bound again on the next step
        self._stepper = None  # and the compiled physics steps'

    def _read(self, state: np.ndarray | None = None) -> None:
        """Positions and linear velocities of the vehicles (N+1 rows), copied from MuJoCo.

        ``state`` (2, N+1, 3): the two already read (by the compiled law period).
        """
        if state is None:
            d = self.data
            self.positions = self.index.positions(d)
            self.velocities = self.index.linear_velocities(d)
        else:
            self.positions, self.velocities = state[0], state[1]
        self.follower_positions = self.positions[1:]
        self.follower_velocity = self.velocities[1:]
        self.leader_position = self.positions[0]
        self.leader_velocity = self.velocities[0]

    def leader_reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The leader's plan at time t [s]: position (3,) [m], velocity (3,) [m/s], acceleration (3,) [m/s^2].

        At the outer-loop times ``k * outer_dt`` the values come from a table
        precomputed per block (read-only rows, equal to the direct evaluation).
        """
        k = int(round(t / self.dt))
        j = k - self._outer_k0
        if k * self.dt == t and 0 <= j < self.OUTER_BLOCK:
            return self._outer_p[j], self._outer_v[j], self._outer_a[j]
        if k * self.dt == t and j >= self.OUTER_BLOCK:
            self._outer_block(k)
            return self._outer_p[0], self._outer_v[0], self._outer_a[0]
        sc = self.scenario
        v = sc.leader_velocity
        return sc.leader_position + v.integral(t), v(t), v.derivative(t)

    def _outer_block(self, k0: int) -> None:
        """Tabulate the leader's plan at the outer-loop times ``k dt``, k >= k0."""
        sc = self.scenario
        v = sc.leader_velocity
        t = (k0 + np.arange(self.OUTER_BLOCK)) * self.dt
        self._outer_k0 = k0
        self._outer_p = sc.leader_position + v.integral(t)
        self._outer_v = v(t)
        self._outer_a = v.derivative(t)
        for a in (self._outer_p, self._outer_v, self._outer_a):
            a.setflags(write=False)

    def _compiled(self):
        """The compiled inner step, or None where the controller or buffer layout rule it out.

        It needs the numba backend of the controller and the view layout of
        :meth:`_bind_views` (state, controls and applied forces). Found once per
        controller (:meth:`configure` makes a new one).
        """
        ctrl = self.ctrl
        if self._compiled_for is not ctrl:
            self._compiled_inner = self._find_compiled()
            self._compiled_for = ctrl
        return self._compiled_inner

    def _find_compiled(self):
        """:meth:`_compiled`'s answer for the current controller."""
        if self.ctrl.backend != "numba" or self._state_views is None or self._ctrl_view is None:
            return None
        if self._xfrc_view is None:
            return None
        if self._ref_p.shape != (self.REFERENCE_BLOCK, 3):
            return None
        from .plant_kernel import plant_inner_step

        return plant_inner_step

    def step(self, u: np.ndarray, acc_ff: np.ndarray | None = None) -> None:
        """Advance one outer-loop interval with follower velocity commands u (N, 3) [m/s].

        ``acc_ff`` (N, 3) or (3,) [m/s^2] is an optional acceleration feed-forward for the
        followers' inner loop (used only by the leader-state feed-forward option).
        """
        inner = self._compiled()
        if inner is not None:
            self._step_compiled(inner, u, acc_ff)
            return
        d, idx = self.data, self.index
        ctrl, cmd, aff = self.ctrl, self._cmd, self._acc_ff
        cmd[1:] = u
        if acc_ff is None:
            aff[1:] = 0.0  # adding zero is exact
        else:
            aff[1:] = acc_ff
        kp_pos, inner_dt, n_physics, dt = self._kp_pos, self.inner_dt, self.n_physics, self.scenario.dt
        loss = self._loss
        ctrl_view = self._ctrl_view
        sat_count = np.zeros(self.index.n_vehicles)
        lead_cmd = cmd[0]
        for _ in range(self.n_inner):
            k = self._k_inner - self._ref_k0
            if k >= self.REFERENCE_BLOCK:
                self._reference_block(self._k_inner)
                k = 0
            pos, vel, quat, omega = self._state()
            # the leader's position mode: kp (p_ref - p) + v_ref, with acc_ff = a_ref
            lead_cmd[...] = position_command(kp_pos, self._ref_p[k], pos[0], self._ref_v[k])
            aff[0] = self._ref_a[k]
            thrust, sat = ctrl.step(pos, vel, quat, omega, cmd, inner_dt, acc_ff=aff)
            if loss is not None and self.t >= loss.start:
                thrust[loss.follower, loss.rotor - 1] *= 1.0 - loss.fraction
            if ctrl_view is not None:
                ctrl_view[...] = thrust
            else:
                idx.set_controls(d, thrust)
            self._thrust = thrust
            sat_count += sat
            self._apply_forces(k)
            self._physics(n_physics)
            self._k_inner += 1
            self.k_physics += n_physics
            self.t = self.k_physics * dt
        self._end_interval(sat_count)

    def _step_compiled(self, inner, u: np.ndarray, acc_ff: np.ndarray | None) -> None:
        """:meth:`step` with one compiled call per inner step (the numba backend).

        The same operations as the loop of :meth:`step`: the leader's command, the
        controller update, the rotor loss, the controls, the drag and the force
        disturbance are done by ``inner`` (:func:`ptf_mujoco.plant.plant_kernel.plant_inner_step`)
        on MuJoCo's buffers; the wind field's air velocity (when there is wind) stays
        here, and the physics steps with their contact check go to
        :func:`~ptf_mujoco.plant.plant_kernel.physics_steps` (to :meth:`_physics` where
        MuJoCo's C library or its contacts cannot be reached). Without wind, and where
        :meth:`period_kernel` has the compiled law period, the whole interval goes to
        :meth:`_step_period` instead.
        """
        ctrl = self.ctrl
        cmd, aff = self._cmd, self._acc_ff
        cmd[1:] = u
        if acc_ff is None:
            aff[1:] = 0.0  # adding zero is exact
        else:
            aff[1:] = acc_ff
        inner_dt, n_physics, dt = self.inner_dt, self.n_physics, self.scenario.dt
        ks = ctrl.kernel_state(inner_dt)  # the controller's own buffers, the same every period
        par, flags = ks.par, ks.flags | ks.kernel.F_ACC_FF
        thrust, status, out, rot = ks.thrust, ks.status, ks.out, ks.rotation
        kv, integ, pref, est = ks.kv, ks.integrator, ks.prefilter, ks.rotor_estimate
        qpos, qvel = self._qpos_view, self._qvel_view
        ctrl_view, loss, cmdff = self._ctrl_view, self._loss_row, self._cmdff
        wind, air, drag = self.wind, self._air, self._drag_coeffs
        xfrc = self._xfrc_view
        # saturation counts of this interval: one buffer, read within the interval only
        # (_count_interval)
        sat_count = self.sat_count_buffer()
        sat_count[:] = 0.0
        if wind is None and self.fused_period:
            period = self.period_kernel()
            if period is not None:
                self._step_period(period, ks, flags, sat_count)
                return
        stepper = self._compiled_physics()  # the physics steps with their contact check, compiled
        if stepper is not None:
            mj, ncon, contacts, geom_vehicle, hit = self._step_args
        for _ in range(self.n_inner):
            k = self._k_inner - self._ref_k0
            if k >= self.REFERENCE_BLOCK:
                self._reference_block(self._k_inner)
                k = 0
            if wind is not None:
                air[...] = wind.velocity(self.t, qpos[:, :3])
            inner(par, kv, qpos, qvel, cmdff, self._ref, k, flags, inner_dt, integ, pref, est, thrust,
                  status, out, rot, sat_count, ctrl_view, loss, self.t, xfrc, self._ref_force_rows, air, drag)
            if self.downwash is not None:
                self._downwash_into(qpos, xfrc)
            if stepper is not None:
                stepper(mj, n_physics, self.k_physics, ncon, contacts, geom_vehicle, hit)
            else:
                self._physics(n_physics)
            self._k_inner += 1
            self.k_physics += n_physics
            self.t = self.k_physics * dt
        self._thrust = thrust
        self._end_interval(sat_count)

    def _physics(self, n: int) -> None:
        """``n`` physics steps through MuJoCo's bindings, the contacts checked after each.

        Where MuJoCo has contacts (``ncon > 0``) and no hull contact is recorded yet,
        :meth:`_vehicle_contact` looks for one; the first is recorded in ``_hit`` with the
        physics step of the state it belongs to (MuJoCo's contacts after an ``mj_step``
        are those of the state the step started from: collision detection runs in its
        ``mj_forward``, before the integration). :meth:`_check_contacts` reports it at the
        interval's end. The same steps as one ``mj_step(nstep=n)`` call, bit for bit.
        """
        m, d, hit = self.model, self.data, self._hit
        for s in range(n):
            mujoco.mj_step(m, d)
            if d.ncon and hit[0] < 0:
                pair = self._vehicle_contact()
                if pair is not None:
                    hit[:] = (self.k_physics + s, *pair)

    def _compiled_physics(self):
        """:func:`~ptf_mujoco.plant.plant_kernel.physics_steps`, or None where it cannot run here.

        It needs MuJoCo's C ``mj_step`` in this process
        (:func:`~ptf_mujoco.plant.plant_kernel.mj_step_address`), a view of its contact
        count (:func:`~ptf_mujoco.plant.plant_kernel.ncon_view`) and the contacts' layout
        (:func:`~ptf_mujoco.plant.plant_kernel.contact_layout`). Binds, once after
        :meth:`reset`, ``_step_args``: the step's addresses, the count's view, the layout,
        the geoms' vehicle rows and the record of a hull contact, in its order.
        """
        if self._stepper is None:
            self._stepper = False
            from . import plant_kernel as kern

            address = kern.mj_step_address()
            ncon = kern.ncon_view(self.model, self.data)
            layout = kern.contact_layout(self.model, self.data)
            if address is not None and ncon is not None and layout is not None:
                mj = np.array([address, self.model._address, self.data._address], dtype=np.int64)
                self._step_args = (mj, ncon, layout, self._geom_vehicle, self._hit)
                self._stepper = kern.physics_steps
        return self._stepper or None

    def _downwash_into(self, qpos: np.ndarray, xfrc: np.ndarray) -> None:
        """The downwash added into the force rows ``xfrc`` (compiled), from MuJoCo's applied rotor thrusts."""
        from .plant_kernel import downwash_into  # (numba: loaded where the compiled inner step is)

        act = self._act_force if self._act_force is not None else self.index.rotor_thrusts(self.data)
        downwash_into(qpos, act, self._dw, xfrc)

    def sat_count_buffer(self) -> np.ndarray:
        """(N+1,) the saturation counts of an interval: one buffer, read within the interval only."""
        sat_count = getattr(self, "_sat_count", None)
        if sat_count is None:
            sat_count = self._sat_count = np.zeros(self.index.n_vehicles)
        return sat_count

    def period_kernel(self):
        """The compiled law period, or None where it cannot run here.

        It needs the compiled inner step (:meth:`_compiled`) and the compiled physics
        steps with their contact check (:meth:`_compiled_physics`: MuJoCo's C library in
        this process, its contact count and contacts); the wind field
        (a Python object evaluated per inner step) rules it out, and so does
        ``fused_period = False`` (then each inner step is one compiled call, as with
        wind). Binds, on the first step after :meth:`reset`, the constant arguments of
        :func:`~ptf_mujoco.plant.plant_kernel.plant_period`.
        """
        if self._period is None:
            self._period = False
            if self._compiled() is not None and self._compiled_physics() is not None:
                from . import plant_kernel as kern

                if self._act_force is not None:
                    mj = self.scenario.mujoco
                    self._mj_args = self._step_args[0]
                    self._pairs = np.ascontiguousarray(np.stack([self._pair_i, self._pair_j]), dtype=np.int64)
                    self._gap = np.empty(self._pair_i.size)
                    self._close = np.empty(self._pair_i.size, dtype=np.int64)
                    self._sep_out = np.empty(3)
                    self._warn_number = self.data.warning.number  # a view of the counts
                    self._fatal = np.ascontiguousarray(self._fatal_idx, dtype=np.int64)
                    self._limits = np.array([mj.altitude_min, mj.bound * mj.bound, self.HULL_MARGIN])
                    self._bind_exact(kern)
                    self._period = kern
        return self._period or None

    def _bind_exact(self, kern) -> None:
        """What compiled code needs for :meth:`_exact_separation` and the contact test.

        ``exact_args``: the addresses of ``mj_kinematics`` and ``mj_geomDistance``, the
        ``mjModel`` and the ``mjData`` (int64, (4,)); ``ncon``: a view of MuJoCo's contact
        count (:func:`~ptf_mujoco.plant.plant_kernel.ncon_view`); ``geom_start`` and
        ``geom_ab``: each pair's geom pairs as arrays. ``exact_args`` is None where any of
        these is missing here (compiled code then leaves close pairs to Python).
        """
        kin, dist = kern.mj_function_address("mj_kinematics"), kern.mj_function_address("mj_geomDistance")
        ncon = kern.ncon_view(self.model, self.data)
        counts = [len(g) for g in self._pair_geoms]
        self.geom_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self.geom_ab = np.array([ab for g in self._pair_geoms for ab in g], dtype=np.int64).reshape(-1, 2)
        self.ncon = ncon if ncon is not None else np.zeros(1, dtype=np.int32)
        self.exact_args = (None if kin is None or dist is None or ncon is None
                           else np.array([kin, dist, self.model._address, self.data._address], dtype=np.int64))

    def _step_period(self, period, ks, flags: int, sat_count: np.ndarray) -> None:
        """One outer interval in one compiled call (two where the plan's table ends within it).

        The same inner steps as the loop of :meth:`_step_compiled` (bit for bit: the same
        compiled inner step, and the same ``mj_step``), then :meth:`_end_interval`'s
        book-keeping with the read-back, the separation prefilter and the cheap envelope
        test done by :func:`~ptf_mujoco.plant.plant_kernel.period_end`. Python runs the exact
        hull distances only for pairs within :attr:`HULL_MARGIN`, the report of a hull
        contact (found by the compiled check after every physics step) and the detailed
        checks only when the cheap test trips.
        """
        kern = period  # ptf_mujoco.plant.plant_kernel
        inner_dt, n_physics, dt = self.inner_dt, self.n_physics, self.scenario.dt
        par, kv, integ, pref, est = ks.par, ks.kv, ks.integrator, ks.prefilter, ks.rotor_estimate
        thrust, status, out, rot = ks.thrust, ks.status, ks.out, ks.rotation
        qpos, qvel, cmdff, ctrl_view, xfrc = self._qpos_view, self._qvel_view, self._cmdff, self._ctrl_view, self._xfrc_view
        loss, air, drag, mj = self._loss_row, self._air, self._drag_coeffs, self._mj_args
        n = self.n_inner
        k = self._k_inner - self._ref_k0
        room = self.REFERENCE_BLOCK - k
        if room < n:  # the table of the plan ends within this interval: the rest on the next one
            if room > 0:
                kern.plant_steps(par, kv, qpos, qvel, cmdff, self._ref, k, room, flags, inner_dt, integ, pref,
                                 est, thrust, status, out, rot, sat_count, ctrl_view, loss, xfrc,
                                 self._ref_force_rows, air, drag, mj, n_physics, self.k_physics, dt, self._dw,
                                 self._act_force, *self._step_args[1:])
                self._k_inner += room
                self.k_physics += room * n_physics
                n -= room
            self._reference_block(self._k_inner)
            k = 0
        state = np.empty((2, self.index.n_vehicles, 3))
        code = kern.plant_period(par, kv, qpos, qvel, cmdff, self._ref, k, n, flags, inner_dt, integ, pref, est,
                                 thrust, status, out, rot, sat_count, ctrl_view, loss, xfrc, self._ref_force_rows,
                                 air, drag, mj, n_physics, self.k_physics, dt, self._dw, self._act_force,
                                 *self._step_args[1:], *self._end_args(state))
        self._k_inner += n
        self.k_physics += n * n_physics
        self.t = self.k_physics * dt
        self._thrust = thrust
        self._end_period(code, sat_count, state)

    def _end_args(self, state: np.ndarray) -> tuple:
        """The arguments of :func:`~ptf_mujoco.plant.plant_kernel.period_end` after ``qpos`` and ``qvel``.

        ``state`` (2, N+1, 3) is its output buffer.
        """
        return (state, self._pairs, self._pair_rsum, self._gap, self._close, self._sep_bound[0], self._sep_out,
                self._warn_number, self._fatal, self._limits)

    def _end_period(self, code: int, sat_count: np.ndarray, state: np.ndarray) -> None:
        """:meth:`_end_interval` after the compiled book-keeping, whose status is ``code``.

        ``state`` (2, N+1, 3): the positions and velocities it read. What the status
        flags runs here: the exact distances of the pairs within the margin, a new
        smallest lower bound, the detailed checks; a hull contact the compiled steps
        recorded is reported (:meth:`_check_contacts`). The same order as
        :meth:`_end_interval`: separation, contacts, envelope.
        """
        self._count_interval(sat_count)
        self._read(state)
        self.book(code)

    # ------------------------------------------------------------------ compiled runs of law periods
    def segment_start(self) -> tuple[int, int, tuple, tuple]:
        """Where a compiled run of law periods (``flight_kernel.fly_periods``) starts.

        Returns
        -------
        k_ref : int
            The plan table's row of the next inner step.
        room : int
            Inner steps left in the table.
        sep_bound, sep_exact : tuple
            The separation records so far: (distance [m], pair, time [s]) each.
        """
        k_ref = self._k_inner - self._ref_k0
        return k_ref, self.REFERENCE_BLOCK - k_ref, self._sep_bound, self._sep_exact

    def segment_args(self, ks, sat_count: np.ndarray) -> tuple:
        """The plant's arguments of ``fly_periods``, in its order from ``par`` to ``hit``.

        ``ks``: the controller's kernel state (``ctrl.kernel_state``); ``sat_count``: the
        :meth:`sat_count_buffer`. Valid while :meth:`period_kernel` is not None.
        """
        flags = ks.flags | ks.kernel.F_ACC_FF
        return (ks.par, ks.kv, self._qpos_view, self._qvel_view, self._cmdff, self._ref, flags, self.inner_dt,
                ks.integrator, ks.prefilter, ks.rotor_estimate, ks.thrust, ks.status, ks.out, ks.rotation,
                sat_count, self._ctrl_view, self._loss_row, self._xfrc_view, self._ref_force_rows, self._air,
                self._drag_coeffs, self._mj_args, self.n_inner, self.n_physics, self.scenario.dt, self._dw,
                self._pairs, self._pair_rsum, self._gap, self._close, self._sep_out, self._warn_number,
                self._fatal, self._limits, self._act_force, self.exact_args is not None,
                self.exact_args if self.exact_args is not None else np.zeros(4, dtype=np.int64), self.ncon,
                self.geom_start, self.geom_ab, *self._step_args[2:])

    def segment_done(self, ks, k_ref: int, k_physics: int, periods: int, state: np.ndarray, floats: np.ndarray,
                     sat_count: np.ndarray) -> None:
        """Bring the Python-side state up to date after ``periods`` law periods flown in compiled code.

        ``k_ref`` and ``k_physics``: the plan row and physics step reached; ``state``
        (2, N+1, 3): the positions and velocities at the end; ``floats``: ``fly_periods``'s
        (7,) floats (the separation records in entries 1-6); ``sat_count``: the last
        period's saturation counts.
        """
        if not periods:
            return
        self._k_inner = self._ref_k0 + int(k_ref)
        self.k_physics = int(k_physics)
        self.t = self.k_physics * self.scenario.dt
        self.inner_steps += periods * self.n_inner
        self.vel_cmd = ks.out[1:, 7:].copy()
        self.saturated = sat_count[1:] > 0
        self._read(state.copy())
        self._sep_bound = (float(floats[1]), int(floats[2]), float(floats[3]))
        self._sep_exact = (float(floats[4]), int(floats[5]), float(floats[6]))

    def book(self, code: int) -> None:
        """What the compiled book-keeping's status ``code`` leaves to Python, after the read-back.

        The exact distances of the pairs within the margin, a new smallest lower bound,
        the report of a hull contact (:meth:`_check_contacts`) and the detailed checks,
        in that order.
        """
        kern = self._period
        if code & kern.PERIOD_CLOSE:
            self._exact_separation(self._close[:int(self._sep_out[2])].tolist(), self._gap)
        if code & kern.PERIOD_BOUND:
            self._sep_bound = (float(self._sep_out[0]), int(self._sep_out[1]), self.t)
        self._check_contacts()
        if code & kern.PERIOD_TRIP:
            self._check_detail()

    def _count_interval(self, sat_count: np.ndarray) -> None:
        """Saturation counts and the limited command of the interval just flown.

        ``sat_count`` (N+1,) counts the inner steps in which each vehicle saturated.
        """
        self.inner_steps += self.n_inner
        self.saturated_steps += sat_count[1:]
        self.vel_cmd = self.ctrl.vel_cmd_limited[1:].copy()
        self.saturated = sat_count[1:] > 0

    def _end_interval(self, sat_count: np.ndarray) -> None:
        """Book-keeping after one outer interval, shared by the per-inner-step paths.

        ``sat_count`` (N+1,) counts the inner steps in which each vehicle saturated.
        """
        self._count_interval(sat_count)
        self._read()
        self._track_separation()
        self._check()

    def _apply_forces(self, k: int) -> None:
        """Drag on every body plus the followers' force disturbance, into ``xfrc_applied``.

        ``k`` is this inner step's row of the tabulated force disturbance. Without wind
        the air is at rest and the drag comes from the body velocities alone.
        """
        pos, vel, quat, _ = self._state()
        if self.wind is not None:
            self._air[...] = self.wind.velocity(self.t, pos)
        f = self.drag.force(self._air, vel, rotation=quat_to_rotmat(quat))
        if self._has_force:
            f[1:] += self._ref_force[k]
        if self.downwash is not None:
            f += self.downwash.forces(pos, self.index.rotor_thrusts(self.data).sum(axis=1))
        if self._xfrc_view is not None:
            self._xfrc_view[...] = f
        else:
            self._xfrc[...] = f
            self.data.xfrc_applied[self._body, :3] = f

    # ------------------------------------------------------------------ separation
    #: Prefilter margin of the hull separation [m]: the exact distance is computed for
    #: the pairs whose bounding spheres are less than this apart.
    HULL_MARGIN = 0.5

    def _init_separation(self) -> None:
        """Pairs of vehicles and their hulls, for the contact check and the separation."""
        hulls = VehicleHulls.from_model(self.model, self.index, source=self.scenario.mujoco.model)
        self.hulls = hulls
        i, j = np.triu_indices(self.index.n_vehicles, 1)
        self._pair_i, self._pair_j = i, j
        # the vehicle row of every geom (-1: none), for the compiled contact check
        self._geom_vehicle = np.ascontiguousarray(hulls.geom_vehicle, dtype=np.int64)
        # the first hull contact since the last report: physics step, the two vehicle
        # rows (smaller first); step -1: none
        self._hit = np.full(3, -1, dtype=np.int64)
        self._pair_rsum = hulls.radius[i] + hulls.radius[j]
        # every pair of collision geoms of each vehicle pair (one pair for the generated model)
        self._pair_geoms = [[(int(a), int(b)) for a in hulls.geoms[p] for b in hulls.geoms[q]]
                            for p, q in zip(i, j)]

    def _reset_separation(self) -> None:
        # (distance [m], pair index, t [s]): the smallest exact hull distance seen, and the
        # smallest lower bound of the pairs that stayed outside the prefilter
        self._sep_exact = (np.inf, -1, np.nan)
        self._sep_bound = (np.inf, -1, np.nan)

    def _track_separation(self) -> None:
        """Update the smallest hull separation with the current state (time ``self.t``).

        A centre-distance prefilter on all pairs; the exact distance
        (``mj_geomDistance`` on current kinematics) only for pairs whose bounding spheres
        are within :attr:`HULL_MARGIN`.
        """
        if not self._pair_i.size:  # a lone vehicle
            return
        pos = self.positions
        diff = pos[self._pair_i] - pos[self._pair_j]
        gap = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        gap -= self._pair_rsum  # lower bound of each pair's hull distance
        p = int(gap.argmin())
        g = float(gap[p])
        if not g < self.HULL_MARGIN:
            if g < self._sep_bound[0]:  # (NaN compares false: a diverged state is skipped)
                self._sep_bound = (g, p, self.t)
            return
        close = gap < self.HULL_MARGIN
        self._exact_separation(np.flatnonzero(close).tolist(), gap)
        if not close.all():
            gap[close] = np.inf
            p = int(gap.argmin())
            g = float(gap[p])
            if g < self._sep_bound[0]:
                self._sep_bound = (g, p, self.t)

    def _exact_separation(self, close: list[int], gap: np.ndarray) -> None:
        """The exact hull distances of the pairs ``close``, into the smallest separation.

        ``close``: indices of the pairs whose bounding spheres are within
        :attr:`HULL_MARGIN`; ``gap`` (P,) [m]: every pair's centre distance minus its
        bounding radii. ``mj_geomDistance`` runs on the current kinematics.
        """
        m, d, geom_distance = self.model, self.data, mujoco.mj_geomDistance
        mujoco.mj_kinematics(m, d)  # geom poses of the current state (no effect on the run)
        best = self._sep_exact
        rsum = self._pair_rsum
        for q in close:
            r = float(gap[q] + 2.0 * rsum[q])  # above any hull distance of the pair
            pairs = self._pair_geoms[q]
            if len(pairs) == 1:
                dist = geom_distance(m, d, pairs[0][0], pairs[0][1], r, None)
            else:
                dist = min(geom_distance(m, d, a, b, r, None) for a, b in pairs)
            if dist < best[0]:
                best = (dist, q, self.t)
        self._sep_exact = best

    def separation_report(self) -> dict:
        """The smallest distance between two vehicles' hulls since :meth:`reset`.

        Sampled at the reset and after every outer interval. Pairs whose bounding
        spheres come within :attr:`HULL_MARGIN` get MuJoCo's exact geom distance
        (negative: penetration depth); the others only the lower bound centre distance
        minus both bounding radii, which is at least the margin.

        Returns
        -------
        dict
            ``min_hull_separation`` [m]: the smallest exact distance when it is no larger
            than every lower bound, otherwise the smallest lower bound;
            ``min_hull_separation_exact`` (bool): which of the two it is;
            ``min_hull_pair`` ([name, name], swarm order) and ``min_hull_time`` [s]:
            where and when. Without any finite sample (a lone vehicle, or a state not
            finite from the start): ``None``, ``False``, ``[]`` and ``None``.
        """
        exact, bound = self._sep_exact, self._sep_bound
        is_exact = exact[1] >= 0 and exact[0] <= bound[0]
        dist, pair, t = exact if is_exact else bound
        if pair < 0:
            return {"min_hull_separation": None, "min_hull_separation_exact": False,
                    "min_hull_pair": [], "min_hull_time": None}
        names = self.index.names
        return {
            "min_hull_separation": float(dist),
            "min_hull_separation_exact": bool(is_exact),
            "min_hull_pair": [names[int(self._pair_i[pair])], names[int(self._pair_j[pair])]],
            "min_hull_time": float(t),
        }

    _fatal_idx = np.array([int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                            mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADCTRL)])

    def _check(self) -> None:
        """Stop a run that has left the physically meaningful envelope.

        A cheap combined test runs every outer step; only when it trips do the
        individual checks below run, to name the vehicle and the cause. Before them, a
        hull contact of any physics step of the interval is reported
        (:meth:`_check_contacts`): the contacts are checked after every physics step
        (:meth:`_physics`), so a touch that begins and ends within one outer interval is
        caught too.
        """
        self._check_contacts()
        if not self._within_envelope():
            self._check_detail()

    def _within_envelope(self) -> bool:
        """The cheap combined test of :meth:`_check` (numpy; the compiled period has its twin).

        True when the state is finite, no fatal MuJoCo warning was counted, every vehicle
        is above the lowest altitude, upright and within the bound of the leader. False
        sends the state to the detailed checks, which name the cause (or find none, for
        a borderline state).
        """
        d = self.data
        mj = self.scenario.mujoco
        pos = self.positions
        q12 = self.index.quaternions(d)[:, 1:3]
        rel = pos - pos[0]
        # one sum is non-finite iff some entry is (or the state is astronomically large,
        # which the detailed checks then report as beyond the bound)
        return bool(np.isfinite(d.qpos.sum() + d.qvel.sum())
                    and not d.warning.number[self._fatal_idx].any()
                    and pos[:, 2].min() >= mj.altitude_min
                    # body z axis points down <=> its world-z component 1 - 2 (qx^2 + qy^2) < 0
                    # (MuJoCo keeps free-joint quaternions unit); the margin sends borderline
                    # cases to the exact test
                    and np.einsum("ij,ij->i", q12, q12).max() < 0.5 - 1e-9
                    and np.einsum("ij,ij->i", rel, rel).max() <= mj.bound * mj.bound)

    def _check_contacts(self) -> None:
        """Raise :class:`CollisionError` for a contact between two vehicles' hulls.

        The first one recorded by the physics steps since the last report (``_hit``, at
        its physics step's time; the record is cleared), or else one among the contacts
        MuJoCo holds now (those of the last step, or of a state set and forwarded from
        outside), at the plant's time. Contacts with the ground or within one vehicle
        raise nothing.
        """
        hit = self._hit
        names = self.index.names
        if hit[0] >= 0:
            k, a, b = (int(x) for x in hit)
            hit[:] = -1
            raise CollisionError((names[a], names[b]), k * self.scenario.dt)
        if self.data.ncon:
            pair = self._vehicle_contact()
            if pair is not None:
                raise CollisionError((names[pair[0]], names[pair[1]]), self.t)

    def _vehicle_contact(self) -> tuple[int, int] | None:
        """The first of MuJoCo's contacts between two vehicles' hulls: their rows, smaller first.

        None where there is none: contacts with the ground, within one vehicle, of
        flex elements (geom id -1) or in the margin's gap (``exclude`` > 0) are no
        touch between vehicles.
        """
        d = self.data
        n = d.ncon
        geom = d.contact.geom[:n]
        owner = np.where(geom >= 0, self.hulls.geom_vehicle[geom], -1)  # (ncon, 2) vehicle rows, -1: none
        hit = (owner[:, 0] >= 0) & (owner[:, 1] >= 0) & (owner[:, 0] != owner[:, 1])
        hit &= d.contact.exclude[:n] == 0  # a contact in the margin's gap is no touch
        if not hit.any():
            return None
        a, b = sorted(int(r) for r in owner[int(np.flatnonzero(hit)[0])])
        return a, b

    def _check_detail(self) -> None:
        mj = self.scenario.mujoco
        names = self.index.names
        if not np.all(np.isfinite(self.data.qpos)) or not np.all(np.isfinite(self.data.qvel)):
            bad = np.flatnonzero(~np.isfinite(self.positions).all(axis=1) | ~np.isfinite(self.velocities).all(axis=1))
            who = names[int(bad[0])] if bad.size else "the model"
            raise SimulationError(f"{who}: state is not finite at t = {self.t:.3f} s (physics diverged)")
        for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                  mujoco.mjtWarning.mjWARN_BADCTRL):
            if self.data.warning[w].number > 0:
                raise SimulationError(f"MuJoCo warning {w.name} at t = {self.t:.3f} s (physics diverged "
                                      f"or a control was not finite)")
        z = self.positions[:, 2]
        low = np.flatnonzero(z < mj.altitude_min)
        if low.size:
            i = int(low[0])
            raise SimulationError(f"{names[i]}: altitude {z[i]:.3f} m below {mj.altitude_min:g} m at t = {self.t:.3f} s (crashed)")
        up_z = quat_to_rotmat(self.index.quaternions(self.data))[:, 2, 2]
        flip = np.flatnonzero(up_z < 0)
        if flip.size:
            i = int(flip[0])
            raise SimulationError(f"{names[i]}: flipped (body z axis points down) at t = {self.t:.3f} s")
        dist = np.linalg.norm(self.positions - self.positions[0], axis=1)
        far = np.flatnonzero(dist > mj.bound)
        if far.size:
            i = int(far[0])
            raise SimulationError(f"{names[i]}: {dist[i]:.1f} m from the leader, beyond the {mj.bound:g} m bound, at t = {self.t:.3f} s")

    def warnings(self) -> dict:
        """MuJoCo warning counts of the current run, by name (only those that occurred)."""
        return {name: int(self.data.warning[w].number) for name, w in mujoco.mjtWarning.__members__.items()
                if name != "mjNWARNING" and self.data.warning[w].number > 0}

    def sample_extras(self) -> dict:
        """State arrays stored with every sample (see RunResult.extras)."""
        return {
            "quat": self.index.quaternions(self.data).copy(),
            "rotor_thrust": self.index.rotor_thrusts(self.data).copy(),
            "wind": self._air.copy(),
        }

    def interval_extras(self) -> dict:
        """What the last :meth:`step` did: stored with the sample at the interval's start."""
        return {"saturated": self.saturated.copy(), "vel_cmd": self.vel_cmd.copy()}

    #: No whole run in one compiled call (that is the kinematic plant's).
    compiled_run = False
    #: Runs of law periods fly compiled where ``ptf_mujoco.flight.flight_kernel`` covers the run.
    compiled_periods = True

    @property
    def vehicle_limits(self):
        """The vehicles' speed and tilt limits, for the verdict before the flight.

        Returns
        -------
        VehicleLimits
            ``speed_max``, ``vspeed_max`` [m/s] of the scenario's ``[mujoco]`` table and
            ``accel_max`` = g tan(tilt_max) [m/s^2] with the model's g.
        """
        import math

        from .kinematic import VehicleLimits

        mj = self.scenario.mujoco
        return VehicleLimits(mj.speed_max, mj.vspeed_max, self.params.gravity * math.tan(mj.tilt_max))

    def vehicle_report(self):
        """What the vehicles did since :meth:`reset`.

        Returns
        -------
        VehicleReport
            :meth:`separation_report` (hulls), the saturated share of the followers'
            inner steps, :meth:`warnings`, the vehicles' names and rotor disc areas
            (N + 1, 4) [m^2].
        """
        from .kinematic import VehicleReport

        n = self.scenario.n_followers
        return VehicleReport(**self.separation_report(),
                             saturation_fraction=float(self.saturated_steps.sum() / max(1, self.inner_steps * n)),
                             warnings=self.warnings(), names=tuple(self.index.names), disc_areas=self.disc_areas,
                             downwash=self.downwash)

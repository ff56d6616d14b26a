"""Rotor downwash between vehicles (ptf_mujoco.vehicle.downwash): momentum theory, the
measured Crazyflie forces it is fitted to, its compiled twin, and a vehicle flying in another's wake."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import SCENARIOS
from scipy import integrate

from ptf_mujoco.plant import plant_kernel as kern
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.vehicle.downwash import AIR_DENSITY, DownwashModel

G = 9.80665
#: Crazyflie 2.0: motors 46 mm from the centre, 45 mm propellers (span radius 69 mm);
#: 34 g with its markers, as flown by Shi et al. (Neural-Swarm, ICRA 2020).
CF_SPAN, CF_MASS_G = 0.046 + 0.0225, 34.0
#: The X2 of this testbed: rotor hubs at (+-0.14, +-0.18) m, 0.13 m discs; 1.325 kg.
X2_SPAN, X2_HOVER = math.hypot(0.14, 0.18) + 0.13, 1.325 * G


def test_the_crazyflie_forces_it_was_fitted_to():
    # Neural-Swarm: about 10 g on a 34 g vehicle 0.2 m below another, 4 g at 0.5 m
    # (two figures, two constants; 0.1 g is the precision of the figures' rounding)
    cf = DownwashModel(CF_SPAN)
    assert CF_MASS_G * cf.fraction(0.2, 0.0) == pytest.approx(10.0, abs=0.1)
    assert CF_MASS_G * cf.fraction(0.5, 0.0) == pytest.approx(4.0, abs=0.1)


def test_the_wake_carries_the_thrust_as_its_momentum_flux():
    # momentum theory: the wake's momentum flux rho * integral(u^2 dA) is the thrust, at
    # every distance below the vehicle (X2 at hover thrust); quadrature to 1e-6
    dw = DownwashModel(X2_SPAN)
    for dz in (0.1, 0.5, 2.0, 8.0):
        uc, s = float(dw.jet_velocity(dz, X2_HOVER)), float(dw.width(dz))

        def flux(r):
            return AIR_DENSITY * (uc * math.exp(-r * r / (2 * s * s))) ** 2 * 2 * math.pi * r

        total, _ = integrate.quad(flux, 0.0, 20.0 * s)
        assert total == pytest.approx(X2_HOVER, rel=1e-6)
    # a receiver that spans the whole wake takes all of it, never more
    assert DownwashModel(1e3, origin=dw.origin).fraction(1.0, 0.0) == pytest.approx(1.0, abs=1e-12)
    grid = dw.fraction(*np.meshgrid(np.linspace(1e-3, 10, 50), np.linspace(0, 5, 50)))
    assert (grid > 0).all() and (grid < 1).all()


def test_far_below_the_jet_decays_as_a_round_jet():
    # the self-similar round jet: centreline velocity times the distance from the virtual
    # origin is constant, and the width grows linearly (Pope, Turbulent Flows, sec. 5.1)
    dw = DownwashModel(X2_SPAN)
    dz = np.array([0.5, 1.0, 2.0, 4.0, 8.0])
    assert np.allclose(dw.jet_velocity(dz, X2_HOVER) * (dz + dw.origin),
                       dw.jet_velocity(0.5, X2_HOVER) * (0.5 + dw.origin), rtol=1e-12)
    assert np.allclose(np.diff(dw.width(dz)) / np.diff(dz), dw.spread, rtol=1e-12)


def test_only_a_vehicle_below_feels_it_and_less_when_aside():
    dw = DownwashModel(X2_SPAN)
    assert dw.fraction(0.0, 0.0) == 0.0 and dw.fraction(-1.0, 0.0) == 0.0
    r = np.linspace(0.0, 3.0, 31)
    assert np.all(np.diff(dw.fraction(1.0, r)) < 0)
    f = dw.forces(np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0], [5.0, 0.0, 2.0]]), np.full(3, X2_HOVER))
    assert f[0, 2] == 0.0 and f[1, 2] == pytest.approx(-X2_HOVER * float(dw.fraction(1.0, 0.0)), rel=1e-12)
    assert np.all(f[:, :2] == 0.0) and -1e-9 < f[2, 2] <= 0.0  # 5 m aside: all but nothing


def test_the_model_of_the_shipped_swarm_has_the_x2s_span():
    from ptf_mujoco.vehicle.model import load_swarm

    model, index, _ = load_swarm(SCENARIOS.parent / "models" / "quad_swarm.xml")
    assert DownwashModel.of_model(model, index).span_radius == pytest.approx(X2_SPAN, abs=1e-9)


def test_the_compiled_twin_gives_the_numpy_forces():
    # 50 random swarms of 7 vehicles within 3 m: the same forces to rounding (1e-12 N)
    dw = DownwashModel(X2_SPAN)
    rng = np.random.default_rng(3)
    for _ in range(50):
        qpos = np.zeros((7, 7))
        qpos[:, :3] = rng.uniform(-1.5, 1.5, (7, 3))
        thrust = rng.uniform(1.0, 5.0, (7, 4))
        xfrc = rng.normal(size=(7, 3))
        expected = xfrc + dw.forces(qpos[:, :3], thrust.sum(axis=1))
        kern.downwash_into(qpos, thrust, dw.coefficients, xfrc)
        assert np.allclose(xfrc, expected, rtol=0, atol=1e-12)


def _stacked_scenario(duration: float, downwash: bool = False):
    """hexagon_case1's swarm holding still (no leader motion, no force disturbance), follower 1
    1 m under the leader, the others at their slots."""
    import dataclasses

    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=duration)
    zero = np.zeros(3)
    lv = dataclasses.replace(base.leader_velocity, offset=zero, cos=zero, sin=zero)
    mj = dataclasses.replace(base.mujoco, downwash=downwash, force_disturbance=dataclasses.replace(
        base.mujoco.force_disturbance, offset=zero, cos=zero, sin=zero))
    pos = base.leader_position + base.offsets
    pos[0] = base.leader_position - (0.0, 0.0, 1.0)
    return dataclasses.replace(base, leader_velocity=lv, mujoco=mj, follower_positions=pos)


def _stacked(downwash: bool, backend_env: str | None, monkeypatch):
    """:func:`_stacked_scenario`'s plant held still for 6 s (zero velocity commands)."""
    from ptf_mujoco.flight.runner import make_plant

    if backend_env:
        monkeypatch.setenv("PTF_MUJOCO_NO_JIT", backend_env)
    sc = _stacked_scenario(6.0, downwash)
    plant = make_plant(sc)
    plant.reset()
    hold = np.zeros((sc.n_followers, 3))
    for _ in range(600):  # 6 s of zero velocity commands
        plant.step(hold)
    return plant


@pytest.mark.parametrize("backend_env", [None, "1"], ids=["compiled", "numpy"])
def test_a_vehicle_under_another_carries_the_wake_with_its_rotors(backend_env, monkeypatch):
    # follower 1 holds (zero velocity command) 1 m below the leader: the wake pushes it
    # down until its velocity loop's integrator makes up the force, so in the steady state
    # its rotors carry its weight plus the downwash the model gives at the leader's
    # thrust where it came to rest (momentum balance; 0.5 % for the loop's residual)
    still = _stacked(False, backend_env, monkeypatch)
    wake = _stacked(True, backend_env, monkeypatch)
    lead, low = wake.positions[0], wake.positions[1]
    thrusts = wake.index.rotor_thrusts(wake.data).sum(axis=1)
    base = still.index.rotor_thrusts(still.data).sum(axis=1)
    expected = -wake.downwash.forces(wake.positions, thrusts)[1, 2]  # the leader's wake and the edges of the others'
    assert thrusts[1] - base[1] == pytest.approx(expected, rel=0.005)
    # almost all of it from the leader: between the model's 1 m and 1.5 m values at hover
    # thrust (it sags a little first); the followers' wakes 1.5 m aside add about 2 %
    below = thrusts[0] * float(wake.downwash.fraction(lead[2] - low[2], np.hypot(*(lead[:2] - low[:2]))))
    assert below == pytest.approx(expected, rel=0.03)
    assert X2_HOVER * float(wake.downwash.fraction(1.5, 0.0)) < below < X2_HOVER * float(wake.downwash.fraction(1.0, 0.0))
    assert thrusts[0] - base[0] == pytest.approx(0.0, abs=1e-3)  # the leader above feels nothing
    assert np.abs(wake.velocities[1]).max() < 1e-3  # at rest again


@pytest.mark.parametrize("text, base, message", [
    ("downwash = false\n", "hexagon_case1.toml", None),
    ("downwash = 1\n", "hexagon_case1.toml", "downwash: must be true or false, got 1"),
    ("downwash = true\n", "paper_example1_case1.toml", "downwash: is only used by plant = 'mujoco'"),
])
def test_the_scenario_switch(tmp_path, text, base, message):
    from conftest import write_toml

    from ptf_mujoco.base.errors import ScenarioError

    path = write_toml(tmp_path, text, extends=base)
    if message is None:
        assert load_scenario(path).mujoco.downwash is False
        assert load_scenario(SCENARIOS / base).mujoco.downwash is True  # on unless turned off
        assert load_scenario(SCENARIOS / "paper_example1_case1.toml").mujoco is None  # kinematic: none
    else:
        with pytest.raises(ScenarioError, match=message):
            load_scenario(path)


def test_a_run_with_downwash_samples_and_records_the_force_on_each_vehicle(tmp_path):
    # the samples carry the force the model gives at each sample's positions and thrusts
    # (what the plant applied in that law period's first inner step), and the recording
    # draws it as arrows of 0.1 m per newton from each vehicle
    import dataclasses

    from rerun.chunk import RrdReader

    from ptf_mujoco.flight.runner import make_plant, run_controller
    from ptf_mujoco.record import rrd

    base = _stacked_scenario(2.0)
    sc = dataclasses.replace(base, mujoco=dataclasses.replace(base.mujoco, downwash=True))
    run = run_controller(sc, sc.controllers[0], make_plant(sc))
    res = run.result
    pos = np.concatenate([res.leader_pos[:, None], res.follower_pos], axis=1)
    forces = res.extras["downwash"]
    assert forces.shape == pos.shape
    model = DownwashModel(X2_SPAN)
    assert np.allclose(forces, model.forces(pos, res.extras["rotor_thrust"].sum(axis=-1)), rtol=1e-9, atol=1e-12)
    # and the plant applies it: after one law period from rest, the vertical force MuJoCo
    # holds for each body is that of the model at the state of its last inner step (drag
    # of millimetres per second: well under 1e-3 N)
    plant = make_plant(sc)
    plant.reset()
    plant.step(np.zeros((sc.n_followers, 3)))
    applied = plant.data.xfrc_applied[plant.index.body_id, 2]
    assert np.allclose(applied, forces[0, :, 2], atol=2e-3) and applied[1] < -3.0
    # at the start follower 1 hovers 1 m under the leader: its wake's 3.93 N at hover thrust,
    # and about 2 % from the followers' wakes 1.5 m aside; the leader has only the far edges
    # of the wakes of the slots 0.25 m above it, 1.5 m aside (below a milligram-force)
    assert forces[0, 1, 2] == pytest.approx(-X2_HOVER * float(model.fraction(1.0, 0.0)), rel=0.05)
    assert np.abs(forces[:, 0]).max() < 1e-4
    path = rrd.record_run(res, tmp_path / "dw.rrd", edges=sc.topology.edges(), slot_offsets=sc.offsets)
    rows = 0
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == "/world/downwash" and not chunk.is_static:
            rows += chunk.num_rows
    assert rows == len(res.t)  # one arrow batch per sample (geometry stride 1)
    plain = run_controller(base, base.controllers[0], make_plant(base))
    assert "downwash" not in plain.result.extras


# --- the collision filter's vertical spacing ----------------------------------------------

from ptf_controllers.safety import VerticalSpacing  # noqa: E402
from ptf_mujoco.vehicle.downwash import (  # noqa: E402
    SCALE_MAX,
    filter_spacing,
    force_step_peak,
    hull_reach,
    vertical_spacing,
)

#: hexagon_case1's vertical loop (pole placement at vel_wn = 4 rad/s, zeta 0.8: kp = 2 zeta wn,
#: ki = wn^2), setpoint weight 0.5 and the X2's 20 ms rotor lag.
KP, KI, B, TAU = 2 * 0.8 * 4.0, 16.0, 0.5, 0.02


def test_the_force_step_against_the_second_order_response_and_scipy():
    from scipy import signal

    # Without position feedback and rotor lag, x/f = 1 / (s^2 + kp s + ki): its step peaks at
    # (1 + overshoot) / ki, overshoot exp(-zeta pi / sqrt(1 - zeta^2)) (the standard second-order
    # step; the grid's 20000 steps resolve the peak to 1e-8 relative)
    zeta = KP / (2 * math.sqrt(KI))
    peak = (1 + math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))) / KI
    assert force_step_peak(KP, KI, setpoint_weight=B, track_gain=0.0) == pytest.approx(peak, rel=1e-6)
    # With the tracking law's slope k and the rotor lag: against scipy's step response of the
    # transfer function written out by hand,
    #   X/F = (tau s + 1) s / (tau s^4 + s^3 + kp s^2 + (b kp k + ki) s + ki k)
    # on a 1e-4 s grid (the peak's flatness makes the grid's error 1e-7 relative)
    k = 7.4057 / 2
    tf = signal.TransferFunction([TAU, 1.0, 0.0], [TAU, 1.0, KP, B * KP * k + KI, KI * k])
    _, x = signal.step(tf, T=np.linspace(0.0, 10.0, 100001))
    assert force_step_peak(KP, KI, setpoint_weight=B, track_gain=k, motor_tau=TAU) == pytest.approx(x.max(), rel=1e-5)
    # position feedback only helps: the peak is below the velocity loop's alone
    assert x.max() < peak


#: The X2's flat hull (controllers/safety.py, from models/README.md): radius 0.358 m, half-height 0.02 m.
DISC, HALF = math.hypot(0.14, 0.18) + 0.13, 0.02
TILT = math.radians(35.0)  # hexagon_case1's tilt_max_deg


def test_the_spacing_leaves_the_tilted_hulls_clear_of_each_other_under_the_models_own_push():
    # Independent of the root finder: at the spacing, the model's own force (DownwashModel.forces)
    # on a vehicle directly below a hovering X2, through the cascade's peak, pushes it down by
    # exactly the spacing minus the two hulls' reach at the tilt limit (rel 1e-9: a root to 1e-12 m)
    dw = DownwashModel(X2_SPAN)
    k = 7.4057 / 2
    peak = force_step_peak(KP, KI, setpoint_weight=B, track_gain=k, motor_tau=TAU)
    mass = X2_HOVER / G
    reach = 2 * hull_reach(DISC, HALF, TILT)
    # the reach by hand: 0.358 sin 35 + 0.02 cos 35 = 0.2217 m per hull
    assert reach == pytest.approx(2 * (0.35806 * 0.573576 + 0.02 * 0.819152), rel=1e-4)

    def push(dz):
        pos = np.array([[0.0, 0.0, 3.0 + dz], [0.0, 0.0, 3.0]])
        return -dw.forces(pos, np.array([X2_HOVER, X2_HOVER]))[1, 2] / mass * peak

    dz = vertical_spacing(dw, peak=peak, gravity=G, reach=reach)
    assert dz - reach == pytest.approx(push(dz), rel=1e-9)
    # physical bounds: more than the hulls' reach, less than the reach plus the push of the
    # strongest wake the model has (the whole thrust at the rotor plane, g * peak)
    assert reach < dz < reach + G * peak
    # for the X2 under hexagon_case1's loop: 0.44 m of hulls and 0.12-0.14 m of push (5.6 N of
    # the model at 0.5-0.6 m, 0.024 m per N), so 0.55-0.6 m: the filter's old 2.0 at D = 1.1 m
    assert 0.55 < dz < 0.60
    assert VerticalSpacing(dz, scale_max=SCALE_MAX).scale(1.1) == pytest.approx(1.1 / dz)
    with pytest.raises(ValueError, match="reach"):
        vertical_spacing(dw, peak=peak, gravity=G, reach=0.0)


def test_the_filters_ellipsoid_holds_the_wake_below_its_axis_value():
    # With D and s = D / dz, the filter's boundary is r^2 + (D dz' / dz)^2 = D^2 (r horizontal,
    # dz' vertical). The wake is narrow (width 0.26 (dz + 1.3 m)), so on that boundary, below
    # the upper vehicle, its force is largest on the axis: the spacing bounds it everywhere the
    # filter lets a vehicle be (grid of 2001 points on the boundary; exact at the axis)
    dw = DownwashModel(X2_SPAN)
    dist = 1.1
    dz = vertical_spacing(dw, peak=force_step_peak(KP, KI, setpoint_weight=B, track_gain=3.7, motor_tau=TAU),
                          gravity=G, reach=2 * hull_reach(DISC, HALF, TILT))
    s = VerticalSpacing(dz, scale_max=SCALE_MAX).scale(dist)
    assert s == pytest.approx(dist / dz)
    th = np.linspace(0.0, math.pi / 2, 2001)
    r, down = dist * np.sin(th), dist * np.cos(th) / s
    share = dw.fraction(down, r)
    assert share.max() == pytest.approx(float(dw.fraction(dz, 0.0)), rel=1e-12)
    assert int(np.argmax(share)) == 0
    # the scale is capped where the wake needs no spacing (the hull's aspect ratio would allow more)
    assert VerticalSpacing(0.0, scale_max=SCALE_MAX).scale(dist) == 10.0
    assert VerticalSpacing(0.05, scale_max=SCALE_MAX).scale(dist) == 10.0


def test_the_scenario_default_and_what_flies(tmp_path):
    from conftest import write_toml

    from ptf_mujoco.flight.feasibility import VehicleEnvelope, flown_for
    from ptf_mujoco.plant.mujoco_plant import MujocoPlant

    sc = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=1.0)
    spec = sc.controllers[0]
    # the loader marks it (2, the default, until vehicles are known); the flight replaces it
    assert sc.mujoco.downwash and spec.safety_vertical_scale == 2.0 and spec.safety_vertical_from == "downwash"
    plant = MujocoPlant(sc)
    env = VehicleEnvelope.of(plant)
    info = flown_for(sc, spec, env).flown["safety"]
    # what flies: the spacing of the plant's own wake and inner loop under the tracking law's
    # slope (inner bandwidth / separation), and s = D / spacing
    dz = filter_spacing(plant.downwash, plant.design, gravity=plant.params.gravity,
                        track_gain=env.inner_bandwidth / spec.separation, tilt=sc.mujoco.tilt_max,
                        disc_radius=DISC, half_height=HALF)
    assert info["vertical_scale_from"] == "downwash"
    assert info["vertical_spacing"] == pytest.approx(dz, rel=1e-12)
    assert info["vertical_scale"] == pytest.approx(info["distance"] / dz, rel=1e-12)
    assert 0.55 < dz < 0.60  # (the bound of the test above, for the X2)
    # an explicit scale wins; without downwash the old default, 2
    given = load_scenario(write_toml(tmp_path, "[[controllers]]\nkind = 'ptf'\ntp = 7.0\nalpha = 1.5\n"
                                     "sign = 'tanh'\nrealisation = 'reference'\nsafety_vertical_scale = 1.5\n",
                                     extends="hexagon_case1.toml"), duration=1.0)
    assert given.controllers[0].safety_vertical_scale == 1.5
    info = flown_for(given, given.controllers[0], env).flown["safety"]
    assert info["vertical_scale"] == 1.5 and info["vertical_scale_from"] == "scenario"
    assert "vertical_spacing" not in info
    off = load_scenario(write_toml(tmp_path, "downwash = false\n", "off.toml", extends="hexagon_case1.toml"))
    assert off.controllers[0].safety_vertical_scale == 2.0
    assert off.controllers[0].safety_vertical_from == "default"

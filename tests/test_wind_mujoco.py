"""Wind and drag on the vehicles in MuJoCo: a hovering vehicle holds position in a steady
wind and leans into it by the angle that drag and weight predict; in still air a vehicle
flying at constant speed leans by the angle its own drag predicts, and one at rest feels
no drag; the compiled and numpy plants apply the same drag."""

import dataclasses

import numpy as np
import pytest
from conftest import SCENARIOS
from ptf_controllers.cascade import quat_to_rotmat

from ptf_mujoco.vehicle.aero import DragModel
from ptf_mujoco.flight.runner import run_controller
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.vehicle.model import load_model, swarm_params


def _rot_y(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def predicted_tilt(wind_x, mass, g, drag: DragModel):
    """Pitch angle at which thrust along body z balances weight and drag (fixed point).

    Drag acts along body axes, so it depends on the tilt itself; iterate.
    """
    theta = 0.0
    for _ in range(50):
        f = drag.force(np.array([[wind_x, 0.0, 0.0]]), np.zeros((1, 3)), rotation=_rot_y(theta)[None])[0]
        # thrust T (sin th, 0, cos th) + f + (0, 0, -m g) = 0
        theta = np.arctan2(-f[0], mass * g - f[2])
    return theta, f


@pytest.mark.parametrize("wind_x", [3.0, 6.0])
def test_hovering_vehicle_holds_position_and_leans_into_steady_wind(wind_x):
    base = load_scenario(SCENARIOS / "hexagon_case1.toml")
    sc = dataclasses.replace(
        base,
        duration=8.0,
        leader_velocity=dataclasses.replace(base.leader_velocity, offset=np.zeros(3), cos=np.zeros(3), sin=np.zeros(3)),
        follower_positions=base.leader_position + base.offsets,
        mujoco=dataclasses.replace(
            base.mujoco,
            force_disturbance=dataclasses.replace(base.mujoco.force_disturbance, cos=np.zeros(3)),
            wind=dataclasses.replace(base.mujoco.wind, mean=np.array([wind_x, 0.0, 0.0])),
        ),
    )
    run = run_controller(sc, sc.controllers[0])
    assert run.ok and run.extra["mujoco_warnings"] == {}
    t = run.result.t
    late = t >= 6.0
    # the leader flies position mode on a fixed point: integral action removes the offset
    drift = np.linalg.norm(run.result.leader_pos[late] - sc.leader_position, axis=1).max()
    assert drift < 0.02  # 2 cm: what is left of the transient 6 s after the wind started
    # lean: thrust axis (body z) tilted against the wind
    r = quat_to_rotmat(run.result.extras["quat"][late, 0])
    tilt = np.arctan2(r[:, 0, 2], r[:, 2, 2]).mean()  # pitch of body z about world y
    params = swarm_params(load_model())
    theta, f = predicted_tilt(wind_x, params.mass, params.gravity, DragModel())
    assert f[0] > 0 and tilt < 0  # wind pushes +x, the vehicle leans toward -x
    # 0.05 deg: the prediction is the exact static balance (same mass, gravity and drag
    # model as the simulation); what remains is the transient 6 s after the wind started
    print(f"wind {wind_x} m/s: tilt {np.degrees(tilt):.3f} deg, predicted {np.degrees(theta):.3f} deg, drift {drift:.4f} m")
    assert np.degrees(abs(tilt - theta)) < 0.05


def _translating(speed_x: float, duration: float | None = None):
    """hexagon_case1 (``duration`` [s]: shortened) with the followers at their slots and the
    leader's plan a constant velocity (speed_x, 0, 0); no wind, no force disturbance, no downwash."""
    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=duration)
    zero = np.zeros(3)
    lv = dataclasses.replace(base.leader_velocity, offset=np.array([speed_x, 0.0, 0.0]), cos=zero, sin=zero)
    mj = dataclasses.replace(base.mujoco, downwash=False, force_disturbance=dataclasses.replace(
        base.mujoco.force_disturbance, offset=zero, cos=zero, sin=zero))  # (drag alone: no wakes either)
    assert not np.any(mj.wind.mean) and mj.wind.sinusoid is None and mj.wind.dryden is None
    return dataclasses.replace(base, leader_velocity=lv, follower_positions=base.leader_position + base.offsets,
                               mujoco=mj)


@pytest.mark.parametrize("speed", [3.0, 6.0])
def test_a_vehicle_flying_at_constant_speed_in_still_air_leans_as_drag_predicts(speed):
    from ptf_mujoco.plant.mujoco_plant import MujocoPlant

    plant = MujocoPlant(_translating(speed))
    plant.reset()
    assert plant.wind is None  # still air: the drag comes from the body velocities alone
    u = np.tile([speed, 0.0, 0.0], (plant.scenario.n_followers, 1))
    tilts, vels = [], []
    for k in range(round(8.0 / plant.dt)):
        plant.step(u)
        if plant.t >= 6.0:
            r = quat_to_rotmat(plant.index.quaternions(plant.data))
            tilts.append(np.arctan2(r[:, 0, 2], r[:, 2, 2]))  # pitch of body z about world y
            vels.append(plant.velocities.copy())
    tilt = np.mean(tilts, axis=0)  # (N + 1,): leader and followers
    vel = np.mean(vels, axis=0)
    np.testing.assert_allclose(vel, np.tile([speed, 0.0, 0.0], (7, 1)), atol=2e-3)
    params = swarm_params(load_model())
    # flying at +speed through still air is the relative wind of a -speed wind at rest
    theta, f = predicted_tilt(-speed, params.mass, params.gravity, DragModel())
    assert f[0] < 0 and theta > 0  # the drag holds the vehicle back; it leans forward
    # 0.05 deg, as for the steady wind: the prediction is the exact static balance, and
    # 6 s after the start of the flight the transient has decayed below it
    print(f"{speed} m/s in still air: tilt {np.degrees(tilt).round(3)} deg, predicted {np.degrees(theta):.3f} deg")
    assert np.degrees(np.abs(tilt - theta)).max() < 0.05


def test_a_vehicle_hovering_at_rest_feels_no_drag():
    from ptf_mujoco.plant.mujoco_plant import MujocoPlant

    plant = MujocoPlant(_translating(0.0))
    plant.reset()
    u = np.zeros((plant.scenario.n_followers, 3))
    plant.step(u)
    # the first interval started at rest: zero velocity, zero drag (and nothing else)
    force = plant.data.xfrc_applied[plant.index.body_id]
    drift = np.abs(plant.velocities).max()
    assert drift < 1e-9
    assert np.abs(force).max() <= 1.0 * drift  # the linear coefficient, 0.59 N/(m/s), bounds it
    for _ in range(100):
        plant.step(u)
    assert np.abs(plant.velocities).max() < 1e-9
    assert np.abs(plant.data.xfrc_applied[plant.index.body_id]).max() < 1e-9


@pytest.mark.parametrize("wind", [False, True], ids=["still_air", "steady_wind"])
def test_the_compiled_and_numpy_plants_apply_the_same_drag(wind, monkeypatch):
    pytest.importorskip("numba")
    from ptf_controllers.cascade import NO_JIT_ENV

    from ptf_mujoco.plant.mujoco_plant import MujocoPlant

    sc = _translating(2.0, duration=1.0)
    if wind:
        sc = dataclasses.replace(sc, mujoco=dataclasses.replace(
            sc.mujoco, wind=dataclasses.replace(sc.mujoco.wind, mean=np.array([-3.0, 1.0, 0.0]))))
    u = np.tile([2.0, 0.5, 0.2], (sc.n_followers, 1))
    runs = {}
    for backend in ("numba", "numpy"):
        if backend == "numpy":
            monkeypatch.setenv(NO_JIT_ENV, "1")
        else:
            monkeypatch.delenv(NO_JIT_ENV, raising=False)
        plant = MujocoPlant(sc)
        assert plant.ctrl.backend == backend
        plant.reset()
        rows = []
        for _ in range(100):
            plant.step(u)
            rows.append(np.hstack([plant.positions, plant.velocities,
                                   plant.data.xfrc_applied[plant.index.body_id, :3]]))
        runs[backend] = np.array(rows)
    fast, ref = runs["numba"], runs["numpy"]
    assert np.abs(ref[-1, :, 6:]).max() > 0.5  # drag of about 1 N does act
    # the backends differ only in the order of a few sums (see ptf_controllers.cascade_kernel)
    np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)

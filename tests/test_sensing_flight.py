"""A [sensing] table flown: the law sees every vehicle's position through its sensor and estimator.

``ptf_mujoco.flight.sensing.Localisation`` samples each vehicle's own fix through the
scenario's sensor channel and predicts it to the present with one constant-velocity
Kalman filter per vehicle; the run loop hands those estimates to the law in place of the
state. The references here are physical: an ideal sensor changes nothing (the same run,
bit for bit), latency is taken out by the prediction (the error is the filter's, not
speed times latency), and a sensor that sees nothing of the truth cannot keep a run at
the ideal one's error.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SCENARIOS, ideal_sensing, write_toml

from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.flight.runner import make_plant, run_controller
from ptf_mujoco.flight.sensing import Localisation
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.scenario.sensing import PRESETS


def _with(tmp_path, table: str, duration: float = 8.0):
    if "preset" not in table:  # fields on the ideal preset (hexagon_case1's own is mocap)
        table = f'preset = "ideal"\n{table}'
    return load_scenario(write_toml(tmp_path, f"[sensing]\n{table}\n", extends="hexagon_case1.toml"),
                         duration=duration)


def _fly(sc):
    return run_controller(sc, sc.controllers[0], make_plant(sc))


def test_an_ideal_sensor_flies_the_run_without_one_bit_for_bit(tmp_path):
    sc = _with(tmp_path, 'preset = "ideal"', duration=3.0)
    # the run without a sensor: hexagon_case1 with its [sensing] table taken out
    text = (SCENARIOS / "hexagon_case1.toml").read_text()
    lines, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("["):
            skip = line.strip() == "[sensing]"
        if not skip:
            lines.append(line)
    bare = "".join(lines)
    assert "[sensing]" not in bare and "[[controllers]]" in bare
    plain = load_scenario(write_toml(tmp_path, bare, "plain.toml"), duration=3.0)
    assert plain.sensing == PRESETS["ideal"] and plain.name == "hexagon_case1"
    a, b = _fly(sc), _fly(plain)
    assert sc.sensing.is_ideal(sc.mujoco.outer_dt)
    assert np.array_equal(a.result.follower_pos, b.result.follower_pos)
    assert np.array_equal(a.result.u, b.result.u)


@pytest.mark.parametrize("imu_noise", [None, 0.05], ids=["constant-velocity", "inertial"])
def test_latency_is_predicted_out_of_what_the_law_sees(imu_noise):
    # a vehicle moving at 2 m/s seen by an RTK-like fix 50 ms late at 10 Hz with no noise:
    # uncompensated, the law would see it 0.1 m behind (v * latency). Without inertial
    # aiding, once the filters have learnt the velocity (from rest: a second), the
    # constant-velocity prediction puts it within a millimetre, a hundredth of the lag;
    # with a 0.05 m/s^2 accelerometer, the exact late fixes pin the track's drift (a
    # random walk of 0.05 m/s^2 over 0.15 s: well under a millimetre) from the start
    import dataclasses

    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=2.0)
    sens = dataclasses.replace(base.sensing, preset="rtk", position_noise=0.0, latency=0.05, rate=10.0,
                               imu_noise=imu_noise)
    loc = Localisation(dataclasses.replace(base, sensing=sens))
    n = base.n_followers + 1
    velocity = np.tile([2.0, 0.0, 0.0], (n, 1))
    worst = 0.0
    for k in range(300):
        t = 0.01 * k
        truth = velocity * t
        est, vel = loc(t, truth, velocity)
        if t >= (1.0 if imu_noise is None else 0.2):
            worst = max(worst, float(np.abs(est - truth).max()))
            assert np.allclose(vel, velocity, rtol=0.0, atol=0.02)  # 1 % of the speed
    assert worst < 1e-3 and loc.samples == n * 30  # 10 Hz from 0 to 2.9 s, each delivered by 2.95 s


def test_the_accelerometer_carries_the_estimate_between_fixes():
    # a vehicle accelerating at 1 m/s^2 seen at 10 Hz, 50 ms late, with 2 cm of noise:
    # with a 0.35 m/s^2 accelerometer the estimate's error stays at the fix noise's order
    # (within 3 sigma of 2 cm per axis after the first second), while the
    # constant-velocity filter, tuned to the vehicles' 6.9 m/s^2 envelope, is worse
    # (its prediction across the latency and the 0.1 s gaps)
    import dataclasses

    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=2.0)
    worst = {}
    for imu in (0.35, None):
        sens = dataclasses.replace(base.sensing, preset="rtk", position_noise=0.02, latency=0.05, rate=10.0,
                                   imu_noise=imu)
        loc = Localisation(dataclasses.replace(base, sensing=sens))
        n = base.n_followers + 1
        acc = np.tile([1.0, 0.0, 0.0], (n, 1))
        errors = []
        for k in range(500):
            t = 0.01 * k
            est, _ = loc(t, 0.5 * acc * t * t, acc * t)
            if t >= 1.0:
                errors.append(np.abs(est - 0.5 * acc * t * t).max())
        worst[imu] = max(errors)
    assert worst[0.35] < 3 * 0.02
    assert worst[None] > 1.5 * worst[0.35]


def _unaided(tmp_path, preset: str):
    """The preset without inertial aiding (its estimator the constant-velocity one)."""
    import dataclasses

    sc = _with(tmp_path, f'preset = "{preset}"')
    return dataclasses.replace(sc, sensing=dataclasses.replace(sc.sensing, imu_noise=None))


def test_motion_capture_flies_as_ideal_and_rtk_needs_the_accelerometer(tmp_path):
    # mocap (1 mm, 10 ms, 100 Hz, inertial aiding): the estimate is within millimetres, so
    # the error after T_p stays within 1 cm of the ideal run's; rtk (2 cm, 50 ms, 10 Hz):
    # with the accelerometer at half or less of the rtk run without it, whose
    # constant-velocity estimate of the leader drives the stiff reference layer (README,
    # Sensing), which does not hold 0.10 m
    ideal = _fly(ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml", duration=8.0))).metrics.max_error_after_tp
    mocap = _fly(_with(tmp_path, 'preset = "mocap"'))
    rtk = _fly(_with(tmp_path, 'preset = "rtk"')).metrics.max_error_after_tp
    rtk_cv = _fly(_unaided(tmp_path, "rtk")).metrics.max_error_after_tp
    assert mocap.summary_record.status == "ok"
    assert abs(mocap.metrics.max_error_after_tp - ideal) < 0.01
    assert rtk < 0.5 * rtk_cv and rtk_cv > 0.10


def test_a_sensor_on_points_is_refused(tmp_path):
    path = write_toml(tmp_path, '[sensing]\npreset = "mocap"\n', extends="paper_example1_case1.toml")
    with pytest.raises(ScenarioError, match="sensing: a sensor other than 'ideal' is only flown by plant = 'mujoco'"):
        load_scenario(path)


def test_the_estimate_floor_lies_between_the_riccati_bounds(tmp_path):
    # the drift filter's steady state from the discrete algebraic Riccati equation of the
    # constant-velocity model sampled at the fix rate (scipy, an independent reference):
    # the worst variance over a law period lies between the a-posteriori variance (just
    # after a fix) and the a-priori one (a whole sample period after it)
    import scipy.linalg

    from ptf_mujoco.flight.sensing import estimate_sigma

    sc = _with(tmp_path, 'preset = "rtk"\nlatency = 0.0', duration=2.0)
    s = sc.sensing
    T, q, r = 1.0 / s.rate, s.imu_noise ** 2 * sc.mujoco.outer_dt, s.position_noise ** 2
    F = np.array([[1.0, T], [0.0, 1.0]])
    Q = q * np.array([[T ** 3 / 3, T ** 2 / 2], [T ** 2 / 2, T]])
    H = np.array([[1.0, 0.0]])
    prior = scipy.linalg.solve_discrete_are(F.T, H.T, Q, np.array([[r]]))
    gain = prior @ H.T / (H @ prior @ H.T + r)
    post = (np.eye(2) - gain @ H) @ prior
    var = estimate_sigma(sc) ** 2
    assert post[0, 0] < var < prior[0, 0]


def test_the_verdict_says_no_tp_holds_where_the_sensor_alone_breaks_the_tolerance(tmp_path):
    # rtk's floor (3 sigma of the follower-leader estimate error, about 0.1 m) exceeds the
    # share of the 0.10 m tolerance the flight leaves (SENSING_SHARE): infeasible at any
    # T_p, the sweep's 33 % of rtk starts within 0.10 m say why; mocap's floor is 4 mm
    from ptf_mujoco.flight.feasibility import SENSING_SHARE, VehicleEnvelope, feasibility_report

    for preset, feasible in (("rtk", False), ("mocap", True)):
        sc = _with(tmp_path, f'preset = "{preset}"')
        spec = sc.controllers[0]
        v = feasibility_report(sc, spec, VehicleEnvelope.of(make_plant(sc)), spec.tp)
        assert v["feasible"] is feasible
        assert (v["sensing_floor"] > SENSING_SHARE * sc.settle_tol) is (not feasible)
        if not feasible:
            assert v["min_feasible_tp"] == float("inf")
    ideal = ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml", duration=8.0))
    assert "sensing_floor" not in feasibility_report(ideal, ideal.controllers[0],
                                                     VehicleEnvelope.of(make_plant(ideal)), 7.0)


def test_lost_fixes_raise_the_floor_by_the_gap_they_leave(tmp_path):
    # with loss p the floor takes the n fixes in a row lost with probability p**n >= 1e-3:
    # more loss, a longer gap, a higher floor; none lost, the floor of the sensor without loss
    import dataclasses

    from ptf_mujoco.flight.sensing import formation_error_floor

    sc = _with(tmp_path, 'preset = "rtk"', duration=2.0)
    floors = [formation_error_floor(dataclasses.replace(sc, sensing=dataclasses.replace(sc.sensing, loss=p)))
              for p in (0.0, 1e-4, 0.05, 0.3, 0.8)]
    assert floors[0] == formation_error_floor(sc)
    assert floors[0] == floors[1]  # 1e-4 < 1e-3 already for one lost fix: no gap counts
    assert floors[1] < floors[2] < floors[3] < floors[4]  # gaps of 2, 5 and 30 fixes

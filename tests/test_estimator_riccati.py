"""The inertially aided localisation against the steady-state Kalman filter of its sensor.

Each vehicle's drift filter (``ptf_mujoco.flight.sensing.Localisation`` with ``imu_noise``)
is a Kalman filter of the dead-reckoned track's drift: the continuous white-noise
acceleration model with the accelerometer's density q = imu_noise^2 * 10 ms, sampled by
fixes of variance r = position_noise^2 every 1 / rate, each fused at its time stamp and
predicted to the present. Its steady state is the discrete algebraic Riccati equation of
that model over one sample period (scipy.linalg.solve_discrete_are, independent of the
project's filter code), and the estimate of the present is the posterior predicted over
its age: from ``latency`` (just delivered) to ``latency`` + 1 / rate - one law period
(just before the next delivery). That is the reference here for

- ``estimate_sigma``, the floor the verdict takes (``formation_error_floor``): the
  recursion's worst variance is the Riccati solution predicted over the largest age;
- what flies: the actual errors of the estimates of a swarm, at each age, have the
  Riccati variance (the filter is matched to the accelerometer and the fixes it is given,
  so its covariance is its error's);
- the matched filter is the least-error one: the same fixes through a filter that trusts
  the accelerometer four times more, or four times less, err more (the Kalman filter's
  optimality among linear estimators, Anderson and Moore, *Optimal Filtering*, 1979,
  Sec. 3.1).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import SCENARIOS
from scipy.linalg import solve_discrete_are

from ptf_mujoco.flight.sensing import IMU_STEP, estimate_sigma, imu_psd
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.scenario.sensing import PRESETS

DT = 0.01  # hexagon_case1's law period (rates.outer_dt) [s]


def _riccati_present(q: float, r: float, period: float, ages) -> np.ndarray:
    """Steady-state position variance [m^2] of the estimate predicted ``ages`` [s] past its fix."""
    F = np.array([[1.0, period], [0.0, 1.0]])
    Q = q * np.array([[period ** 3 / 3, period ** 2 / 2], [period ** 2 / 2, period]])
    H = np.array([[1.0, 0.0]])
    prior = solve_discrete_are(F.T, H.T, Q, np.array([[r]]))  # predicted covariance at a fix
    gain = prior @ H.T / (H @ prior @ H.T + r)
    post = (np.eye(2) - gain @ H) @ prior
    out = []
    for a in np.atleast_1d(ages):
        Fa = np.array([[1.0, a], [0.0, 1.0]])
        Qa = q * np.array([[a ** 3 / 3, a ** 2 / 2], [a ** 2 / 2, a]])
        out.append((Fa @ post @ Fa.T + Qa)[0, 0])
    return np.array(out)


def _scenario(spec, duration: float = 8.0):
    sc = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=duration)
    return dataclasses.replace(sc, sensing=spec)


@pytest.mark.parametrize("preset", ["mocap", "rtk", "uwb"])
def test_the_floor_is_the_riccati_solution_predicted_over_the_largest_age(preset):
    spec = PRESETS[preset]
    period = 1.0 / spec.rate
    worst_age = spec.latency + period - DT  # the last law period before the next delivery
    ref = math.sqrt(_riccati_present(imu_psd(spec), spec.position_noise ** 2, period, worst_age)[0])
    # the recursion stops when its worst variance changes by <= 1e-9 relative over ten
    # sample periods; the Riccati iteration converges geometrically, so 1e-6 is ample
    assert estimate_sigma(_scenario(spec)) == pytest.approx(ref, rel=1e-6)
    assert spec.imu_noise ** 2 * IMU_STEP == imu_psd(spec)


def test_rtk_figures_of_the_floor():
    # the numbers the docs quote (docs/sensing.md, "What limits rtk"), from the Riccati
    # equation alone: 2 cm at 10 Hz, 50 ms late, an accelerometer of 0.35 m/s^2 over 10 ms
    spec = PRESETS["rtk"]
    var = _riccati_present(imu_psd(spec), 0.02 ** 2, 0.1, [0.05, 0.14])
    assert np.sqrt(var) * 1e3 == pytest.approx([11.6, 13.4], abs=0.05)
    assert 3 * math.sqrt(6) * estimate_sigma(_scenario(spec)) == pytest.approx(0.099, abs=5e-4)


def _errors(spec, q_scale: float = 1.0, seconds: float = 300.0):
    """Errors [m] of a still swarm's estimates (the drift filter's errors do not depend on
    the motion: the track cancels it), by age of the newest fix, from the compiled
    localisation (bit for bit the Python one: tests/test_sensing_kernel.py)."""
    from ptf_mujoco.flight.sensing_kernel import CompiledLocalisation

    sc = _scenario(spec, duration=seconds)
    n = int(round(seconds / DT)) + 1
    loc = CompiledLocalisation(sc, n)
    loc.q *= q_scale  # the filter's trust in the accelerometer; the accelerometer itself unchanged
    p, v = np.zeros((7, 3)), np.zeros((7, 3))
    by_age: dict[int, list] = {}
    for k in range(n):
        est, _ = loc(k * DT, p, v)
        if k * DT < 20.0:  # from a known start to the steady state: 20 s, fifty time constants
            continue
        age = int(round((k * DT - loc.stamp[0]) / DT))
        by_age.setdefault(age, []).append(est.copy())
    return {a: np.stack(e) for a, e in by_age.items()}


def test_the_flown_estimates_err_as_the_riccati_solution_says():
    spec = PRESETS["rtk"]
    errors = _errors(spec)
    ages = sorted(errors)
    assert ages == list(range(5, 15))  # 50 ms (just delivered) to 140 ms (just before the next)
    ref = _riccati_present(imu_psd(spec), spec.position_noise ** 2, 0.1, np.array(ages) * DT)
    got = np.array([errors[a].var() for a in ages])
    # 280 s of 7 vehicles x 3 axes, one sample per age every 0.1 s: 58 800 samples per age,
    # correlated over the filter's time constant (about 0.4 s: (q / (r T))^(-1/4)), so some
    # 21 x 280 / (2 x 0.4) = 7 350 independent ones; a sample variance's relative std is
    # sqrt(2 / n) = 1.6 %, and 8 % is five of them
    assert got == pytest.approx(ref, rel=0.08)


def test_the_matched_filter_errs_least():
    # the same accelerometer and fixes, the filter's process density four times off either
    # way: more error at every age (Kalman optimality); the differences, 10 % and more of the
    # variance (checked against the Riccati sensitivity), are well beyond the 1.6 % sampling std
    spec = PRESETS["rtk"]
    matched = _errors(spec, seconds=120.0)
    for scale in (0.25, 4.0):
        off = _errors(spec, scale, seconds=120.0)
        mean_matched = np.mean([matched[a].var() for a in matched])
        mean_off = np.mean([off[a].var() for a in off])
        assert mean_off > 1.05 * mean_matched, scale

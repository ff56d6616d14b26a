"""A sensed run flown compiled (ptf_mujoco.flight.sensing_kernel inside flight_kernel.fly_periods)
against the run loop's Python path (ptf_mujoco.flight.sensing.Localisation).

Both read the same pre-drawn tables of random numbers (sensing.FixDraws, ImuDraws) and do
the same operations in the same order, so the runs must agree bit for bit; the tables
must be the numbers the channel drew fix by fix before (the same stream, in the same
order) and have the sigma the sensor states.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
import pytest
from conftest import SCENARIOS, record_segment_exits

from ptf_mujoco.flight.runner import make_plant, run_controller
from ptf_mujoco.flight.sensing import (
    FixDraws,
    ImuDraws,
    Localisation,
    SensorChannel,
    fix_schedule,
    imu_rng,
    sensing_rng,
)
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.scenario.sensing import PRESETS
from ptf_mujoco.scenario.spec import SensingSpec

FIELDS = ("t", "leader_pos", "follower_pos", "u", "follower_vel", "leader_vel")
no_jit = pytest.mark.skipif(bool(os.environ.get("PTF_MUJOCO_NO_JIT")),
                            reason="compares the compiled runs of periods with the Python loop")


def _scenario(sensing: SensingSpec | None = None, duration: float = 2.5):
    sc = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=duration)
    return sc if sensing is None else dataclasses.replace(sc, sensing=sensing)


def _both(sc, monkeypatch):
    """(compiled run, Python run, whether the compiled periods flew the first, the periods they localised)."""
    from ptf_mujoco.flight import flight_kernel, sensing_kernel

    plant = make_plant(sc)
    taken, localised = [], []
    real = flight_kernel.segments_for

    def counted(*a, **k):
        seg = real(*a, **k)
        taken.append(seg is not None and seg.localisation is not None)
        if seg is not None and seg.localisation is not None:
            localised.append(seg.localisation)
        return seg

    monkeypatch.setattr(flight_kernel, "segments_for", counted)
    fast = run_controller(sc, sc.controllers[0], plant)
    monkeypatch.setattr(flight_kernel, "segments_for", lambda *a, **k: None)
    slow = run_controller(sc, sc.controllers[0], plant)
    assert isinstance(localised[0], sensing_kernel.CompiledLocalisation)
    return fast, slow, taken, localised[0]


def _same(fast, slow):
    for f in FIELDS:
        assert np.array_equal(getattr(fast.result, f), getattr(slow.result, f)), f
    assert list(fast.result.extras) == list(slow.result.extras)
    for key, arr in slow.result.extras.items():
        assert np.array_equal(fast.result.extras[key], arr), key
    assert json.dumps(fast.summary(), sort_keys=True, default=str) == json.dumps(slow.summary(), sort_keys=True,
                                                                                  default=str)


@no_jit
@pytest.mark.parametrize("preset", ["mocap", "rtk"])
def test_a_sensed_run_flies_compiled_and_gives_the_python_runs_bits(preset, monkeypatch):
    # mocap: 1 mm, 10 ms, 100 Hz (a fix every law period, delivered at the next); rtk: 2 cm,
    # 50 ms, 10 Hz (a fix every 10 periods, delivered 5 later); both with the accelerometer
    sc = _scenario(PRESETS[preset], duration=2.5)
    fast, slow, taken, loc = _both(sc, monkeypatch)
    assert taken == [True]  # the compiled periods, with the compiled localisation, flew the run
    _same(fast, slow)
    n_periods = int(round(2.5 / 0.01)) + 1
    rate = PRESETS[preset].rate
    # fixes at 0, 1 / rate, ... 2.5 s; the one at 2.5 s is still in flight at the end
    # (latency > 0): every other delivered, one sample per vehicle
    assert loc.samples == 7 * int(round(2.5 * rate))
    assert loc.lints[0] == n_periods - 1  # localised up to the last period


@no_jit
@pytest.mark.parametrize("imu", ["aided", "constant-velocity"])
def test_a_sensed_run_across_plan_tables_and_with_loss_gives_the_same_bits(imu, monkeypatch):
    # the plant's least plan block (1024 inner steps, 2.048 s): the compiled periods hand
    # back at its end and Python flies that period through the same localisation state;
    # and lost fixes (30 %), read from the same table on both paths; with the accelerometer
    # and without it (imu_noise absent: the constant-velocity filter of the fixes)
    extra = {} if imu == "aided" else {"imu_noise": None}
    sc = _scenario(dataclasses.replace(PRESETS["rtk"], loss=0.3, rate=50.0, latency=0.03, **extra), duration=2.3)
    from ptf_mujoco.flight import flight_kernel

    plant = make_plant(sc)
    plant.REFERENCE_BLOCK = 1024
    seen = record_segment_exits(monkeypatch)
    fast = run_controller(sc, sc.controllers[0], plant)
    monkeypatch.setattr(flight_kernel, "segments_for", lambda *a, **k: None)
    slow = run_controller(sc, sc.controllers[0], plant)
    assert flight_kernel.TABLE in seen
    _same(fast, slow)


@no_jit
@pytest.mark.parametrize("preset", ["mocap", "rtk"])
def test_a_constant_velocity_run_flies_compiled_and_gives_the_python_runs_bits(preset, monkeypatch):
    # the sensor without an accelerometer (imu_noise absent): each vehicle's filter is the
    # constant-velocity model of its fixes (estimator_for), compiled as the aided one is
    sc = _scenario(dataclasses.replace(PRESETS[preset], imu_noise=None), duration=2.5)
    fast, slow, taken, loc = _both(sc, monkeypatch)
    assert taken == [True] and not loc.aided
    _same(fast, slow)
    # every fix but the one still in flight at the end delivered, one sample per vehicle
    assert loc.samples == 7 * int(round(2.5 * PRESETS[preset].rate))


@pytest.mark.parametrize("aided", [True, False], ids=["inertial", "constant-velocity"])
@pytest.mark.parametrize("preset", ["mocap", "rtk", "uwb"])
def test_the_compiled_localisation_gives_the_python_ones_estimates_bit_for_bit(preset, aided):
    # driven by hand with states of a vehicle swarm accelerating (not a run): every
    # period's estimates the same to the bit, and the same samples delivered
    from ptf_mujoco.flight.sensing_kernel import CompiledLocalisation

    spec = dataclasses.replace(PRESETS[preset], loss=0.2)
    sc = _scenario(spec if aided else dataclasses.replace(spec, imu_noise=None), duration=1.5)
    n_periods = 151
    py, cc = Localisation(sc), CompiledLocalisation(sc, n_periods)
    rng = np.random.default_rng(7)
    p, v = rng.normal(0.0, 2.0, (7, 3)), np.zeros((7, 3))
    for k in range(n_periods):
        a, b = py(0.01 * k, p, v), cc(0.01 * k, p, v)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), k
        acc = rng.normal(0.0, 3.0, (7, 3))
        p, v = p + 0.01 * v + 0.5e-4 * acc, v + 0.01 * acc
    assert py.samples == cc.samples > 0


def test_the_tables_are_the_channels_draws_fix_by_fix():
    # the tables draw from the same streams as drawing fix by fix did: fix i's noise, then
    # its losses (one Generator call each), and the accelerometers' rows period by period
    spec = SensingSpec(position_noise=0.01, loss=0.25)
    rng = sensing_rng(3)
    ref_noise, ref_keep = [], []
    for _ in range(40):
        ref_noise.append(rng.normal(0.0, 0.01, (5, 3)))
        ref_keep.append(rng.random(5) >= 0.25)
    d = FixDraws(spec, 5, sensing_rng(3), n_fixes=10).upto(40)  # grown on demand past its first ten
    assert np.array_equal(d.noise[:40], np.stack(ref_noise)) and np.array_equal(d.keep[:40], np.stack(ref_keep))
    rng = sensing_rng(3)
    ref = np.stack([rng.normal(0.0, 0.02, (5, 3)) for _ in range(40)])
    assert np.array_equal(FixDraws(SensingSpec(position_noise=0.02), 5, sensing_rng(3), n_fixes=40).noise[:40], ref)
    rng = imu_rng(4)
    ref = np.stack([rng.normal(0.0, 0.1, (7, 3)) for _ in range(30)])
    assert np.array_equal(ImuDraws(0.1, 7, imu_rng(4), n_rows=5).upto(30).dv[:30], ref)


def test_the_tables_noise_has_the_stated_sigma():
    # n Gaussian draws: the sample mean has std sigma / sqrt(n) and the sample std a
    # relative std of 1 / sqrt(2 n); 5 of each (a false alarm about 1 in 1.7 million)
    sc = _scenario(PRESETS["mocap"], duration=20.0)
    from ptf_mujoco.flight.sensing_kernel import CompiledLocalisation

    cc = CompiledLocalisation(sc, 2001)
    for table, sigma in ((cc.fix_noise, 0.001), (cc.dv_noise, math.sqrt(0.35 ** 2 * 0.01 * 0.01))):
        n = table.size
        assert abs(table.mean()) < 5 * sigma / math.sqrt(n)
        assert abs(table.std() / sigma - 1.0) < 5 / math.sqrt(2 * n)
    # the losses: a kept fraction of 1 - p over n Bernoulli draws, std sqrt(p (1 - p) / n)
    p = 0.3
    keep = FixDraws(SensingSpec(loss=p), 7, sensing_rng(1), n_fixes=3000).keep
    assert abs((~keep).mean() - p) < 5 * math.sqrt(p * (1 - p) / keep.size)


@pytest.mark.parametrize("spec", [PRESETS["mocap"], PRESETS["rtk"], PRESETS["uwb"],
                                  SensingSpec(latency=0.013, rate=30.0), SensingSpec(latency=0.0, rate=100.0),
                                  SensingSpec(latency=0.2, rate=7.0)])
def test_the_fix_schedule_is_the_channels(spec):
    # the schedule is what the channel itself takes and delivers, period by period
    dt, n = 0.01, 400
    taken, due = fix_schedule(spec, dt, n)
    ch = SensorChannel(spec, [[0, 0]], dt, sensing_rng(0))
    got, stamps = 0, []
    for k in range(n):
        m = ch(k * dt, np.zeros((1, 3)))
        got += m.link.size
        stamps += list(m.stamp)
        assert due[k] == got, k
    assert np.array_equal(np.rint(np.array(stamps) / dt).astype(int), taken[:len(stamps)])
    assert np.all(np.diff(taken) >= 1)


def test_the_estimate_floor_is_computed_once_per_sensor_and_law_period():
    # the cached floor is the recursion's own value (run again uncached) and a second
    # scenario with the same sensor and law period (another seed, another duration) hits it
    from ptf_mujoco.flight.sensing import _estimate_sigma, estimate_sigma, law_period

    sc = _scenario(PRESETS["rtk"], duration=2.0)
    first = estimate_sigma(sc)
    hits = _estimate_sigma.cache_info().hits
    again = estimate_sigma(dataclasses.replace(sc, seed=sc.seed + 5, duration=9.0))
    assert again == first and _estimate_sigma.cache_info().hits == hits + 1
    assert _estimate_sigma.__wrapped__(sc.sensing, law_period(sc), None, None, 1, 1e-3) == first

"""The typed run summary (flight.summary.RunSummary) and the plant protocol behind it.

The reference entries below are what the code wrote into summary.json before the summary
was typed: the runner's entry of a 1-s flight of hexagon_case1 (MuJoCo) and of
paper_example1_case1 (kinematic), read from ``ptf-mujoco run ... --duration 1`` of the
tree before the change. Runs are deterministic and bit-identical (tests/test_golden.py),
so every number must come back to the last bit.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import inspect
import json
import math
import types
import typing

import numpy as np
import pytest
from conftest import SCENARIOS, ideal_sensing

from ptf_controllers.design import PTFDesign
from ptf_mujoco.api import FlightResult, fly_spec, load_scenario
from ptf_mujoco.flight import runner
from ptf_mujoco.flight.feasibility import VehicleEnvelope
from ptf_mujoco.flight.metrics import Metrics
from ptf_mujoco.flight.runner import make_plant, run_controller
from ptf_mujoco.flight.summary import (
    Collision,
    ControllerRun,
    LinkDrop,
    Recording,
    RotorPower,
    RunSummary,
    VehicleSummary,
)
from ptf_mujoco.plant.kinematic import KinematicPlant, VehicleLimits, VehicleReport

# --------------------------------------------------------------------------- the reference entries
#: Keys of the runner's entry, in the order summary.json has them (before the change; the
#: metrics' detour, added since, after final_error).
KINEMATIC_KEYS = ["controller", "label", "settling_time", "settle_tol", "tp", "max_error_after_tp",
                  "rms_error_after_tp", "energy", "final_error", "detour", "design", "alpha_flown", "c_flown", "flown",
                  "status", "t_end"]
MUJOCO_KEYS = KINEMATIC_KEYS + ["feasibility", "feasible", "min_separation", "min_hull_separation",
                                "min_hull_separation_exact", "min_hull_pair", "min_hull_time", "saturation_fraction",
                                "mujoco_warnings", "rotor_power"]
DESIGN_KEYS = ["c", "alpha", "gamma", "gamma_max", "alpha_at_gamma_max", "epsilon", "lambda_min_H_bar", "zeta_max",
               "phi", "rho_1", "rho_2", "fixed_time_bound", "tp", "d_max", "u0_max", "lambda"]
MUJOCO_NESTED = {
    "flown": ["realisation", "c", "alpha", "reference", "tracking", "safety"],
    "feasibility": ["feasible", "tp", "per_follower", "speed_max", "vspeed_max", "accel_max", "reach_time",
                    "predicted_settling", "predicted_settling_slow", "margin", "min_feasible_tp", "collision_avoidance",
                    "preview_backend", "preview_periods"],
    "rotor_power": ["model", "air_density", "vehicles", "mean_W", "peak_W", "energy_J"],
}
KINEMATIC_NESTED = {"flown": ["realisation", "c", "alpha", "boundary_layer", "outer_gain", "inner_bandwidth",
                              "separation_required", "separation_ok", "feedforward", "theorem1", "safety"]}
#: Values of the reference entries (JSON: null where the number was not finite).
MUJOCO_VALUES = {
    "controller": "ptf", "label": "ptf_vehicle", "settling_time": None, "settle_tol": 0.1, "tp": 7.0,
    "max_error_after_tp": None, "rms_error_after_tp": None, "energy": 14.250256764942536,
    "final_error": 3.5825358576864628, "alpha_flown": 1.5, "c_flown": 124.55680702778929, "status": "ok", "t_end": 1.0,
    "feasible": True, "min_separation": 0.7215071376127872, "min_hull_separation": 0.2562825657085934,
    "min_hull_separation_exact": True, "min_hull_pair": ["follower1", "follower3"], "min_hull_time": 0.25,
    "saturation_fraction": 0.679, "mujoco_warnings": {},
}
MUJOCO_NESTED_VALUES = {
    ("design", "phi"): 104.84171718246233, ("design", "rho_1"): 1.4453973190771652,
    ("flown", "tracking", "gain"): 3.7028710694918137, ("flown", "tracking", "brake_accel"): 3.4345179749186263,
    ("feasibility", "reach_time"): 1.5150000000000001, ("feasibility", "predicted_settling"): 3.75,
    ("feasibility", "predicted_settling_slow"): 4.34, ("feasibility", "min_feasible_tp"): 5.207999999999999,
    ("feasibility", "accel_max"): 6.869035949837253, ("feasibility", "preview_periods"): 701,
    ("feasibility", "per_follower"): [1.5150000000000001, 1.346, 1.065, 0.713, 0.628, 0.972],
    ("rotor_power", "energy_J"): [73.72500044677263, 77.58977013036277, 74.09001583464976, 84.68071282739476,
                                  80.19231413312191, 87.3155624089278, 82.42952088281872],
    ("rotor_power", "peak_W"): [87.98621365272167, 94.21347631524071, 119.75642490311051, 101.48318941085935,
                                96.69128318119161, 202.62630177810797, 111.43438805579206],
}
KINEMATIC_VALUES = {
    "controller": "ptf", "label": "ptf", "settling_time": 0.01, "settle_tol": 0.05, "tp": 2.0,
    "max_error_after_tp": None, "rms_error_after_tp": None, "energy": 99966.61980173219,
    "final_error": 0.008971121413615684, "alpha_flown": 1.5, "c_flown": 222.44248197117946, "status": "ok",
    "t_end": 1.0,
}
KINEMATIC_NESTED_VALUES = {("design", "phi"): 185.4730050693091, ("design", "c"): 222.44248197117946,
                           ("flown", "theorem1", "phi"): 185.4730050693091}


def _nested(entry: dict, path: tuple):
    for key in path:
        entry = entry[key]
    return entry


@pytest.fixture(scope="module")
def mujoco_run():
    # without the downwash: the entry pins the run loop and the plant as they were written
    # (the default's downwash and the spacing derived from it are tests/test_downwash.py's)
    sc = ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml", duration=1.0))
    sc = dataclasses.replace(sc, mujoco=dataclasses.replace(sc.mujoco, downwash=False))
    plant = make_plant(sc)
    return sc, plant, run_controller(sc, sc.controllers[0], plant)


@pytest.fixture(scope="module")
def kinematic_run():
    sc = load_scenario(SCENARIOS / "paper_example1_case1.toml", duration=1.0)
    return sc, run_controller(sc, sc.controllers[0])


@pytest.mark.parametrize("which", ["mujoco", "kinematic"])
def test_the_entry_is_the_one_written_before(which, request):
    run = request.getfixturevalue(f"{which}_run")[-1]
    keys, nested, values, deep = {
        "mujoco": (MUJOCO_KEYS, MUJOCO_NESTED, MUJOCO_VALUES, MUJOCO_NESTED_VALUES),
        "kinematic": (KINEMATIC_KEYS, KINEMATIC_NESTED, KINEMATIC_VALUES, KINEMATIC_NESTED_VALUES),
    }[which]
    entry = json.loads(json.dumps(run.summary_record.to_dict()))  # what summary.json reads back
    assert list(entry) == keys  # the same keys, in the same order
    assert list(entry["design"]) == DESIGN_KEYS
    for key, sub in nested.items():
        assert list(entry[key]) == sub, key
    for key, value in values.items():  # bit-identical runs: exact equality
        assert entry[key] == value, key
    for path, value in deep.items():
        assert _nested(entry, path) == value, path
    # ControllerRun.summary() is the same entry
    assert run.summary() == run.summary_record.to_dict()


def test_the_cli_and_api_entry_ends_with_the_recording(mujoco_run, kinematic_run):
    sc, plant, _ = mujoco_run
    f = fly_spec(sc, sc.controllers[0], plant)
    assert list(f.summary) == MUJOCO_KEYS + ["recording"] and f.summary["recording"] is None
    ksc, _ = kinematic_run
    k = fly_spec(ksc, ksc.controllers[0])
    assert list(k.summary) == KINEMATIC_KEYS + ["recording"] and k.summary["recording"] is None
    # a recording written, then one that failed: the entry's last keys
    done = f.with_recording("/x/trace.rrd")
    assert done.summary["recording"] == "/x/trace.rrd" and "recording_error" not in done.summary
    bad = f.with_recording(None, "OSError: disk full")
    assert list(bad.summary)[-2:] == ["recording", "recording_error"]
    assert bad.summary["recording"] is None and bad.summary["recording_error"] == "OSError: disk full"
    # the run itself is untouched by either
    assert f.run.summary_record.recording is None and f.summary["recording"] is None


# --------------------------------------------------------------------------- types
def _conforms(value, hint) -> bool:
    """Whether ``value`` is of the annotated type (unions, Optional, tuple[X, ...], Mapping[K, V], list[X])."""
    origin = typing.get_origin(hint)
    if hint is typing.Any:
        return True
    if origin in (typing.Union, types.UnionType):
        return any(_conforms(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if origin is tuple:
        args = typing.get_args(hint)
        return isinstance(value, tuple) and all(_conforms(v, args[0]) for v in value)
    if origin is list:
        return isinstance(value, list) and all(_conforms(v, typing.get_args(hint)[0]) for v in value)
    if origin in (dict, collections.abc.Mapping):
        k, v = typing.get_args(hint)
        return isinstance(value, collections.abc.Mapping) and all(
            _conforms(a, k) and _conforms(b, v) for a, b in value.items())
    if hint is float:
        return isinstance(value, float)  # not an int, not a numpy scalar
    return isinstance(value, hint)


def _assert_typed(obj) -> None:
    hints = typing.get_type_hints(type(obj))
    for f in dataclasses.fields(obj):
        assert _conforms(getattr(obj, f.name), hints[f.name]), (type(obj).__name__, f.name, getattr(obj, f.name))


def test_the_fields_have_their_types(mujoco_run, kinematic_run):
    rec = mujoco_run[-1].summary_record
    _assert_typed(rec)
    assert isinstance(rec.vehicles, VehicleSummary)
    _assert_typed(rec.vehicles)
    _assert_typed(rec.vehicles.rotor_power)
    assert isinstance(rec.metrics, Metrics) and isinstance(rec.design, PTFDesign)
    assert rec.feasible is True and rec.ok and rec.faults is None and rec.collision is None
    # the nested record holds the plant's numbers as the entry has them
    assert rec.vehicles.min_separation == MUJOCO_VALUES["min_separation"]
    assert rec.vehicles.rotor_power.vehicles == ("leader", *(f"follower{i}" for i in range(1, 7)))
    kin = kinematic_run[-1].summary_record
    _assert_typed(kin)
    assert kin.vehicles is None and kin.feasibility is None and kin.feasible is None
    # the metrics are the numbers themselves, not JSON's nulls: never settled by 1 s is inf
    assert math.isinf(rec.metrics.settling_time) and math.isnan(rec.metrics.max_error_after_tp)


def test_a_failed_run_has_its_collision_and_its_types():
    sc = ideal_sensing(load_scenario(SCENARIOS / "hexagon_unfiltered.toml", duration=1.0))
    sc = dataclasses.replace(sc, mujoco=dataclasses.replace(sc.mujoco, downwash=False))  # (as the entry was written)
    rec = run_controller(sc, sc.controllers[0]).summary_record
    _assert_typed(rec)
    # the reference run collided: follower3 and follower4, first touching at the physics step
    # of 0.390 s, within the law period that ends at 0.4 s (the end of the flight)
    assert rec.status == "failed" and rec.reason == "collision: follower3 and follower4 touch at t = 0.390 s"
    assert rec.collision.vehicles == ("follower3", "follower4") and rec.t_end == 0.4
    assert rec.collision.t == pytest.approx(0.39, abs=1e-9)
    entry = rec.to_dict()
    assert list(entry)[14:18] == ["status", "t_end", "reason", "collision"]
    assert entry["collision"] == {"vehicles": ["follower3", "follower4"], "t": rec.collision.t}
    assert entry["min_hull_separation"] == -0.006114228954200772  # the reference: 6 mm of penetration


def test_inconsistent_records_are_refused(kinematic_run):
    rec = kinematic_run[-1].summary_record
    with pytest.raises(ValueError, match="a failed run has a reason"):
        dataclasses.replace(rec, status="failed")
    with pytest.raises(ValueError, match="a failed run has a reason"):
        dataclasses.replace(rec, reason="why")
    with pytest.raises(ValueError, match="status 'done'"):
        dataclasses.replace(rec, status="done")
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.status = "failed"


# --------------------------------------------------------------------------- round trip
def test_to_dict_is_json_and_reads_back(mujoco_run):
    rec = mujoco_run[-1].summary_record
    drop = LinkDrop(receiver=4, sender=3, start=14.0, end=16.0, breaks_spanning_tree=True, unreachable=(4, 5, 6))
    full = dataclasses.replace(rec, status="failed", reason="collision: follower1 and follower2 touch at t = 0.5 s",
                               collision=Collision(("follower1", "follower2"), 0.5), faults=(drop,),
                               recording=Recording(None, "OSError: disk full"))
    for r in (rec, full):
        entry = r.to_dict()
        text = json.dumps(entry, allow_nan=False)  # JSON-safe: no NaN or Infinity in it
        back = RunSummary.from_dict(json.loads(text))
        assert back.to_dict() == entry
        # every typed part comes back equal; the metrics where they were finite
        for name in ("controller", "label", "design", "alpha_flown", "c_flown", "status", "t_end", "reason",
                     "collision", "faults", "vehicles", "recording"):
            assert getattr(back, name) == getattr(r, name), name
        assert back.metrics.energy == r.metrics.energy and math.isinf(back.metrics.settling_time)
    assert full.to_dict()["faults"] == {"link_drops": [{"receiver": 4, "sender": 3, "start": 14.0, "end": 16.0,
                                                        "breaks_spanning_tree": True, "unreachable": [4, 5, 6],
                                                        "worst_during": [], "worst_after": []}]}


def test_rotor_power_takes_exactly_the_keys_of_power_summary():
    d = {"model": "m", "air_density": 1.225, "vehicles": ["leader", "follower1"], "mean_W": [1.0, 2.0],
         "peak_W": [3.0, 4.0], "energy_J": [5.0, 7.0]}
    p = RotorPower.from_dict(d)
    assert p.to_dict() == d
    assert p.followers_energy == 7.0  # the followers' mean: vehicle 0 is the leader
    with pytest.raises(ValueError, match="are not"):
        RotorPower.from_dict({**d, "extra_W": [0.0, 0.0]})


# --------------------------------------------------------------------------- ControllerRun
def test_controller_run_extra_is_the_outcome_and_takes_only_a_summary(kinematic_run):
    # the compiled kinematic flight builds its RunSummary as the run loop does
    sc, run = kinematic_run
    assert run.extra == {"status": "ok", "t_end": 1.0}
    failed = RunSummary.build(run.spec, run.metrics, run.flown, t_end=0.5, failure="follower1: diverged")
    again = ControllerRun(run.spec, run.result, run.metrics, run.design, run.flown, failed)
    assert again.summary_record.status == "failed" and not again.ok
    assert again.extra == {"status": "failed", "t_end": 0.5, "reason": "follower1: diverged"}
    with pytest.raises(TypeError, match="summary_record: a RunSummary, got dict"):
        ControllerRun(run.spec, run.result, run.metrics, run.design, run.flown, {"status": "ok", "t_end": 1.0})


# --------------------------------------------------------------------------- the plant protocol
def test_the_plants_say_what_the_run_loop_needs(mujoco_run):
    sc, plant, run = mujoco_run
    kin = KinematicPlant(load_scenario(SCENARIOS / "paper_example1_case1.toml", duration=0.01))
    assert (kin.compiled_run, kin.compiled_periods, kin.vehicle_limits, kin.vehicle_report()) == (True, False, None,
                                                                                                  None)
    assert (plant.compiled_run, plant.compiled_periods) == (False, True)
    lim = plant.vehicle_limits
    mj = sc.mujoco
    # g tan(tilt_max) with the model's g: the verdict's accel_max of the reference entry
    assert lim == VehicleLimits(mj.speed_max, mj.vspeed_max, plant.params.gravity * math.tan(mj.tilt_max))
    assert lim.accel_max == MUJOCO_NESTED_VALUES[("feasibility", "accel_max")]
    rep = plant.vehicle_report()  # the plant still holds the 1-s run
    assert isinstance(rep, VehicleReport) and rep.min_hull_separation == MUJOCO_VALUES["min_hull_separation"]
    assert rep.saturation_fraction == MUJOCO_VALUES["saturation_fraction"]
    assert rep.names == ("leader", *(f"follower{i}" for i in range(1, 7)))
    assert rep.disc_areas.shape == (sc.n_followers + 1, 4) and np.all(rep.disc_areas > 0)


def test_the_envelope_comes_from_the_plants_limits(mujoco_run):
    # the scenario's [mujoco] limits (speed 6 m/s, vertical 3 m/s, tilt 35 deg, so
    # g tan(35 deg) of horizontal acceleration) and the law's period; none for points
    sc, plant, _ = mujoco_run
    env = VehicleEnvelope.of(plant)
    assert (env.dt, env.speed_max, env.vspeed_max) == (sc.mujoco.outer_dt, 6.0, 3.0)
    assert env.accel_max == pytest.approx(plant.params.gravity * math.tan(math.radians(35.0)), rel=1e-12)
    ksc = load_scenario(SCENARIOS / "paper_example1_case1.toml", duration=0.01)
    kin = VehicleEnvelope.of(KinematicPlant(ksc))
    assert math.isinf(kin.speed_max) and math.isinf(kin.vspeed_max) and kin.accel_max is None


def test_run_controller_asks_the_plant_not_the_scenario():
    source = inspect.getsource(runner.run_controller)
    assert "scenario.plant" not in source and "MujocoPlant" not in source and "KinematicPlant" not in source
    # make_plant is the one place that picks a class by the scenario's plant
    assert "scenario.plant" in inspect.getsource(runner.make_plant)


def test_a_plant_without_vehicles_gets_no_verdict_and_no_vehicle_entries():
    # a kinematic plant that declines the compiled run: the Python loop flies it (10 ms,
    # 1000 steps), asks for no verdict (before_flight is not called) and gives the entry
    # of the compiled run
    sc = load_scenario(SCENARIOS / "paper_example1_case1.toml", duration=0.01)
    run = run_controller(sc, sc.controllers[0])

    class Plain(KinematicPlant):
        compiled_run = False

    calls = []
    slow = run_controller(sc, sc.controllers[0], Plain(sc), before_flight=lambda spec, v: calls.append(v))
    assert calls == [] and slow.summary_record.vehicles is None and slow.summary_record.feasibility is None
    a, b = slow.summary(), run.summary()
    assert list(a) == list(b) == KINEMATIC_KEYS
    # the compiled kinematic flight and the Python loop agree to rounding (tests/test_kinematic_kernel.py
    # bounds it); the non-metric entries are the same
    for key in ("design", "flown", "status", "t_end", "controller", "label", "tp", "settle_tol"):
        assert a[key] == b[key], key


def test_flight_result_reads_the_record(mujoco_run):
    sc, plant, run = mujoco_run
    f = FlightResult(run, sc)
    assert f.record.metrics is run.summary_record.metrics
    assert f.min_separation == MUJOCO_VALUES["min_separation"] and f.feasible is True
    assert f.min_hull_separation == MUJOCO_VALUES["min_hull_separation"] and f.status == "ok" and f.reason is None
    assert math.isinf(f.settling_time) and math.isnan(f.max_error_after_tp) and f.energy == MUJOCO_VALUES["energy"]
    assert f.tp == 7.0 and f.settle_tol == 0.1


def test_each_link_drop_reports_every_followers_worst_error_during_and_after_it():
    # a drop that keeps the spanning tree leaves the formation within its tolerance (the
    # tree still carries the leader to everyone); one that cuts followers 4-6 off lets
    # them lose the leader, who moves at about 1 m/s, by more than a metre in its 2 s
    from conftest import shared_flight

    kept = shared_flight("faults/link_drop.toml", duration=18.0).run.summary_record.faults[0]
    cut = shared_flight("faults/link_drop_tree.toml", duration=18.0).run.summary_record.faults[0]
    tol = load_scenario(SCENARIOS / "faults" / "link_drop.toml").settle_tol
    assert len(kept.worst_during) == 6 and max(kept.worst_during) <= tol and max(kept.worst_after) <= tol
    assert cut.unreachable == (4, 5, 6)
    assert min(cut.worst_during[i - 1] for i in cut.unreachable) > 1.0
    assert LinkDrop.from_dict(json.loads(json.dumps(cut.to_dict()))) == cut

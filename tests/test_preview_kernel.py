"""The verdict's compiled preview against the numpy reference.

The compiled preview (ptf_mujoco.flight.preview_kernel) flies the same operations as the numpy
preview (ptf_mujoco.flight.feasibility.predict_settling) for both brackets in one pass and
stops once every bracket is settled and the filter passes the commands through. Its
answers must be the numpy verdict's, to the precision the CLI prints, on starts never
used while tuning (tests/data/verdict_regression.toml: 3 random envelope starts of
their own seed on each of four graphs, at T_p = 4 s, where some starts are infeasible
and their smallest feasible T_p is confirmed by previews of its own).
benchmarks/bench_verdict.py runs the same check on 100 starts.
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

import pytest
from conftest import SCENARIOS

from ptf_mujoco.flight.feasibility import VehicleEnvelope, feasibility_report
from ptf_mujoco.flight.runner import make_plant
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.sweep.run import load_sweep

SWEEP = Path(__file__).resolve().parent / "data" / "verdict_regression.toml"
KEYS = ("feasible", "predicted_settling", "predicted_settling_slow", "min_feasible_tp", "reach_time")

pytestmark = pytest.mark.skipif(bool(os.environ.get("PTF_MUJOCO_NO_JIT")),
                                reason="compares the compiled backend with the numpy one")


def _verdict(sc, plant, *, numpy: bool) -> dict:
    old = os.environ.pop("PTF_MUJOCO_NO_JIT", None)
    if numpy:
        os.environ["PTF_MUJOCO_NO_JIT"] = "1"
    try:
        spec = sc.controllers[0]
        return feasibility_report(sc, spec, VehicleEnvelope.of(plant), spec.tp)
    finally:
        os.environ.pop("PTF_MUJOCO_NO_JIT", None)
        if old is not None:
            os.environ["PTF_MUJOCO_NO_JIT"] = old


@lru_cache(maxsize=None)
def _scenarios():
    plan = load_sweep(SWEEP).plan
    return [plan.scenario(k, g) for k in range(plan.samples) for g in plan.groups]


@lru_cache(maxsize=None)
def _pair(index: int) -> tuple[dict, dict]:
    """The numpy (reference) and the compiled verdict of one regression start."""
    sc = _scenarios()[index]
    plant = make_plant(sc)
    return _verdict(sc, plant, numpy=True), _verdict(sc, plant, numpy=False)


def _printed(x) -> str:
    """As ``ptf-mujoco run`` prints a verdict's numbers (4 significant digits)."""
    return str(x) if isinstance(x, bool) or x is None else format(x, ".4g")


class TestAgainstNumpy:
    """One class, so that xdist's loadscope keeps the cached verdicts on one worker."""

    @pytest.mark.parametrize("index", range(12))
    def test_compiled_verdict_gives_the_numpy_verdicts_answers(self, index):
        ref, new = _pair(index)
        assert (ref["preview_backend"], new["preview_backend"]) == ("numpy", "numba")
        # the same float operations in the same order (but for the rotor wash's terms, equal to
        # rounding: preview_kernel's docstring), and the compiled preview stops once settled:
        # the answers must be equal as printed (4 significant digits; the settling times are
        # multiples of the 10 ms law period, so this is equality)
        assert {k: _printed(new[k]) for k in KEYS} == {k: _printed(ref[k]) for k in KEYS}

    def test_the_regression_starts_include_feasible_and_infeasible_ones(self):
        # the check above exercises the smallest feasible T_p's own previews only on
        # starts infeasible at 4 s (the verdict calls most of the envelope's starts
        # infeasible at 4 s), and the early stop only on feasible ones
        feasible = [_pair(i)[0]["feasible"] for i in range(12)]
        assert 0 < sum(feasible) < 12


def test_a_settled_preview_stops_early():
    # hexagon_case1 settles in the preview by 4.4 s of its 20 s horizon (both brackets);
    # the compiled preview must stop well before the horizon: within the settling time
    # plus the quiet window (10 / k = 2.7 s for the tracking slope k = 3.7 1/s) plus the
    # time the error takes from settle_tol down to the quiet threshold
    sc = load_scenario(SCENARIOS / "hexagon_case1.toml")
    plant = make_plant(sc)
    spec = sc.controllers[0]
    d = feasibility_report(sc, spec, VehicleEnvelope.of(plant), spec.tp)
    assert d["preview_backend"] == "numba"
    horizon_periods = round(sc.duration / sc.mujoco.outer_dt) + 1
    assert d["preview_periods"] < 0.6 * horizon_periods
    assert d["feasible"] is True


def test_min_feasible_tp_is_left_out_only_when_asked():
    # at T_p = 1 s hexagon_case1 is infeasible (reach 1.5 s): its smallest feasible T_p
    # needs previews of its own, which min_feasible_tp=False skips
    sc = load_scenario(SCENARIOS / "hexagon_case1.toml", overrides={"tp": 1.0})
    plant = make_plant(sc)
    spec = sc.controllers[0]
    full = feasibility_report(sc, spec, VehicleEnvelope.of(plant), 1.0)
    lean = feasibility_report(sc, spec, VehicleEnvelope.of(plant), 1.0, min_feasible_tp=False)
    assert full["feasible"] is False and lean["feasible"] is False
    assert full["min_feasible_tp"] >= full["reach_time"] and lean["min_feasible_tp"] is None
    assert lean["predicted_settling"] == full["predicted_settling"]

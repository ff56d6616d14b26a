"""Prescribed time on the vehicles, from starts the project never tuned on.

Twenty starts drawn at random (seed 4242, tests/data/envelope_regression.toml) in the
envelope the scenarios promise -- followers anywhere within 6 m of the leader
horizontally, 1.5-5 m up, at least 1 m apart -- each flown in MuJoCo on two graphs: the
paper's and the undirected path in which only follower 1 hears the leader. Every run
must settle by the scenario's T_p (7 s, which comes from the design, not from these
flights), stay within settle_tol = 0.10 m after it (the project's requirement), and
never bring two vehicles into contact (MuJoCo contacts are on: a contact ends the run as
failed). And the verdict printed before the flight must not have promised what the
flight did not deliver.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import fly_sweep_start

from ptf_mujoco.flight.runner import make_plant, run_controller
from ptf_mujoco.sweep.run import load_sweep

SWEEP = Path(__file__).resolve().parent / "data" / "envelope_regression.toml"


def _plan():
    return load_sweep(SWEEP).plan


@pytest.mark.parametrize("graph", ["base", "path"])
@pytest.mark.parametrize("sample", range(20))
def test_unseen_start_settles_by_tp_without_contact(sample, graph):
    """Settled by T_p, held within settle_tol, no contact: every start, both graphs."""
    sc, run = fly_sweep_start(SWEEP, sample, graph)
    s = run.summary()
    assert s["status"] == "ok", s.get("reason")  # a collision would be status failed, reason "collision: ..."
    assert s["tp"] == sc.controllers[0].tp
    assert s["settling_time"] <= s["tp"]
    assert s["max_error_after_tp"] <= sc.settle_tol
    assert s["min_hull_separation"] > 0.0  # MuJoCo's distance between the collision hulls


class _CalledInfeasible(Exception):
    """Raised from run_controller's ``before_flight`` hook: the verdict said infeasible."""


def _fly_if_feasible(spec, verdict) -> None:
    """Stop a run before its vehicles fly when the verdict does not promise T_p (nothing is asked of that flight)."""
    if not verdict["feasible"]:
        raise _CalledInfeasible


@pytest.mark.parametrize("graph", ["base", "path"])
def test_the_verdict_never_promises_what_the_flight_misses_at_a_tighter_tp(graph):
    """At T_p = 5 s some starts of the envelope miss (README: 97 % settle): a verdict of
    feasible must never be one of them. Ten starts, T_p overridden to 5 s; only the
    starts the verdict calls feasible are flown."""
    plan = _plan()
    group = next(g for g in plan.groups if g.graph == graph)
    from ptf_mujoco.scenario import parse_scenario

    for sample in range(10):
        sc = parse_scenario(plan.scenario_data(sample, group), file=plan.base_file, overrides={"tp": 5.0})
        try:
            s = run_controller(sc, sc.controllers[0], make_plant(sc), before_flight=_fly_if_feasible).summary()
        except _CalledInfeasible:
            continue
        assert s["feasible"]  # the verdict handed to before_flight is the one in the summary
        assert s["status"] == "ok" and s["settling_time"] <= 5.0, (sample, s["settling_time"])

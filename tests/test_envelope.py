"""Prescribed time on the vehicles, from starts the project never tuned on.

Twenty starts drawn at random (seed 4242, tests/data/envelope_regression.toml) in the
envelope the scenarios promise -- followers anywhere within 6 m of the leader
horizontally, 1.5-5 m up, at least 1 m apart -- each flown in MuJoCo on two graphs: the
paper's and the undirected path in which only follower 1 hears the leader. Every run
must settle by the scenario's T_p = 5 s, stay within settle_tol = 0.10 m after it (the
project's requirement), and never bring two vehicles into contact (MuJoCo contacts are
on: a contact ends the run as failed). And the verdict printed before the flight must
not have promised what the flight did not deliver.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import pytest

from ptf_mujoco.runner import make_plant, run_controller
from ptf_mujoco.sweep import load_sweep

SWEEP = Path(__file__).resolve().parent / "data" / "envelope_regression.toml"


@lru_cache(maxsize=None)
def _plan():
    return load_sweep(SWEEP).plan


def _fly(sample: int, graph: str):
    plan = _plan()
    group = next(g for g in plan.groups if g.graph == graph)
    sc = plan.scenario(sample, group)
    return sc, run_controller(sc, sc.controllers[0], make_plant(sc))


@pytest.mark.parametrize("graph", ["base", "path"])
@pytest.mark.parametrize("sample", range(20))
def test_unseen_start_settles_by_tp_without_contact(sample, graph):
    sc, run = _fly(sample, graph)
    s = run.summary()
    assert s["status"] == "ok", s.get("reason")  # a collision would be status failed, reason "collision: ..."
    assert s["settling_time"] <= s["tp"] == 5.0
    assert s["max_error_after_tp"] <= sc.settle_tol
    assert s["min_hull_separation"] > 0.0  # MuJoCo's distance between the collision hulls
    if s["feasible"]:
        assert s["settling_time"] <= s["tp"]

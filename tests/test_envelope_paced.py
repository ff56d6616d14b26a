"""Paced references hold their prescribed time from starts the project never tuned on.

Twenty starts drawn at random (seed 5151, tests/data/envelope_paced_regression.toml) in the
envelope of the sweeps -- followers anywhere within 6 m of the leader horizontally, 1.5-5 m
up, at least 1 m apart -- each flown in MuJoCo by ``hexagon_paced`` on the paper's graph and
on the undirected path in which only follower 1 hears the leader. Every run must settle by
the scenario's T_p (which comes from the verdict's design rule over a tuning sweep, not from
these flights), stay within settle_tol = 0.10 m after it, and never bring two vehicles into
contact (a contact ends the run as failed). The verdict printed before the flight must be
right: a start it calls feasible settles by T_p, and its min_feasible_tp, the smallest T_p
it would call feasible, is no earlier than the flight's own settling time.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import fly_sweep_start

SWEEP = Path(__file__).resolve().parent / "data" / "envelope_paced_regression.toml"


@pytest.mark.parametrize("graph", ["base", "path"])
@pytest.mark.parametrize("sample", range(20))
def test_unseen_start_settles_by_the_paced_tp_without_contact(sample, graph):
    sc, run = fly_sweep_start(SWEEP, sample, graph)
    s = run.summary()
    assert s["status"] == "ok", s.get("reason")
    assert s["tp"] == sc.controllers[0].tp
    assert s["settling_time"] <= s["tp"]
    assert s["max_error_after_tp"] <= sc.settle_tol
    assert s["min_hull_separation"] > 0.0
    feas = s["feasibility"]
    if feas["feasible"]:  # never a promise the flight did not keep
        assert s["settling_time"] <= s["tp"]
    # the smallest T_p the verdict would call feasible is no earlier than this flight settled
    # (it asks (1 + margin) x the preview's settling time of T_p; an optimistic preview would not)
    assert feas["min_feasible_tp"] >= s["settling_time"], (feas["min_feasible_tp"], s["settling_time"])

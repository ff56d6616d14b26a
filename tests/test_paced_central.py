"""The centralised via-point planner (ptf_controllers.paced.plan_via_points_centralised) and
the paced controller's ``deconfliction`` option."""

import numpy as np
import pytest
from conftest import hexagon_offsets, write_toml
from test_paced import _envelope_start, dense_worst

from ptf_controllers.paced import (
    MIN_LEVER,
    extra_length,
    plan_via_points,
    plan_via_points_centralised,
)
from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.flight.runner import run_controller
from ptf_mujoco.scenario import load_scenario

W = np.array([1.0, 1.0, 1.914**2])  # the X2's filter metric under hexagon_case1 (s = 1.91)
DIST = 1.1 * 1.1  # 1.1 x the filter's D = 1.1 m


def test_the_centralised_plan_clears_every_closing_pair_and_is_no_larger_than_the_distributed():
    # 30 envelope starts of a seed of their own. The constraint set is the distributed
    # planner's (closing_clearance), so its plan, where it clears every pair, is a feasible
    # point of the same problem: a valid reference for the objective sum |c_k|^2. The
    # centralised planner starts from it and keeps it where it finds nothing smaller, so it
    # can never be larger; the distributed rounds push each pair apart along W r at its worst
    # sample, pair by pair, in 5 cm steps, which is not the least total, so a local optimiser
    # improves on it wherever a pair conflicts. Asserted:
    # every plan clears the dense grid (6 cm: a closing pair's 3 m/s x 21 ms between the
    # planner's 201 samples, as in test_paced), it is never larger, and it is strictly smaller
    # on at least 25 of 30 starts (the optimiser's own answer, not the distributed plan kept).
    rng = np.random.default_rng(20260511)
    slots = np.vstack([np.zeros(3), hexagon_offsets()])
    smaller = 0
    for _ in range(30):
        rel = _envelope_start(rng)
        dist_bumps, dist_conf, dist_left = plan_via_points(4.2, rel, slots, DIST, W)
        info = {}
        bumps, conflicts, left = plan_via_points_centralised(4.2, rel, slots, DIST, W, info=info)
        assert conflicts == dist_conf  # the same pairs conflict without via-points
        assert np.all(bumps[0] == 0.0)  # the leader keeps its path
        assert np.linalg.norm(bumps, axis=1).max() <= 3.0 + 1e-6
        if left == 0:
            assert dense_worst(4.2, rel, slots, bumps, W) >= DIST - 0.06
        if dist_left == 0:
            assert left == 0
            assert np.sum(bumps**2) <= np.sum(dist_bumps**2) + 1e-12
            smaller += int(np.sum(bumps**2) < np.sum(dist_bumps**2) - 1e-9)
        assert info["objective"] == pytest.approx(np.sum(bumps**2), abs=1e-12)
        assert info["iterations"] <= 12 * 100  # bounded: rounds x maxiter
    assert smaller >= 25


def test_two_followers_swapping_head_on_get_the_closed_form_via_points():
    # Followers 1 and 2 swap places along x, 2 L apart, 2 dz apart in height, 20 m from the
    # leader (which never comes near). Their relative position is r = (2 L u, 0, 2 dz) +
    # (1 - u^2) (c_1 - c_2) with u = 2 s - 1; sum |c|^2 for a given difference is least at
    # c_1 = -c_2, and a height difference costs 1 / s^2 of a horizontal one in the metric
    # diag(1, 1, s^2), so the optimum is vertical, c_1 = -c_2 = (0, 0, c / 2), with the pair's
    # closest approach (u = 0, where it stops closing) on the distance:
    # s (2 dz + c) = D, i.e. c = D / s - 2 dz, and sum |c|^2 = c^2 / 2. The planner checks a
    # grid of 201 samples: the sample before u = 0 (u = -0.019) would allow 0.8 % less, the
    # tolerance here (1 %).
    L, Y, dz = 3.0, 20.0, 0.01
    rel = np.array([[0, 0, 0], [-L, Y, dz], [L, Y, -dz]])
    slots = np.array([[0, 0, 0], [L, Y, dz], [-L, Y, -dz]])
    info = {}
    bumps, conflicts, left = plan_via_points_centralised(4.2, rel, slots, DIST, W, info=info)
    assert conflicts == [(1, 2)] and left == 0 and info["status"] == "optimised"
    c = DIST / np.sqrt(W[2]) - 2 * dz
    np.testing.assert_allclose(bumps[1], [0, 0, c / 2], atol=0.01 * c)
    np.testing.assert_allclose(bumps[2], -bumps[1], atol=1e-6)
    assert np.sum(bumps**2) == pytest.approx(c * c / 2, rel=0.01)
    # the distributed rounds push along W r, mostly along the line of approach here: larger
    dist_bumps, _, dist_left = plan_via_points(4.2, rel, slots, DIST, W)
    assert dist_left == 0 and np.sum(dist_bumps**2) > np.sum(bumps**2)


def test_extra_length_is_the_bent_paths_excess_over_the_straight_line():
    # a straight path has none; a via-point c perpendicular to the straight line a -> h bends
    # it into the parabola x = s |h - a|, y = 4 s (1 - s) |c|, whose length is the closed form
    # of the arc length of a parabola (checked on a 2001-point polyline: error < 1e-6 m)
    rel = np.array([[0, 0, 0], [0, 0, 0.0]])
    slots = np.array([[0, 0, 0], [4.0, 0, 0]])
    assert extra_length(rel, slots, np.zeros((2, 3)))[1] == pytest.approx(0.0, abs=1e-12)
    bumps = np.array([[0, 0, 0], [0, 1.0, 0]])
    # y = 4 s (1 - s) with x = 4 s: y = x (4 - x) / 4, y' = 1 - x / 2; length = the integral
    # of sqrt(1 + y'^2) over [0, 4], = 2 (sqrt(2) + asinh(1)) with t = 1 - x / 2
    exact = 2.0 * (np.sqrt(2.0) + np.arcsinh(1.0))
    assert extra_length(rel, slots, bumps)[1] == pytest.approx(exact - 4.0, abs=1e-6)


_PACED = ("[[controllers]]\nkind = 'ptf'\nlabel = 'c'\ntp = 4.8\nalpha = 1.5\nsign = 'tanh'\n"
          "reference_fraction = 0.5\nseparation = 2.0\n")


def test_the_deconfliction_option_parses_and_defaults_to_the_distributed_planner(tmp_path):
    sc = load_scenario(write_toml(tmp_path, _PACED + "realisation = 'paced'\ndeconfliction = 'centralised'\n",
                                  extends="hexagon_case1.toml"))
    assert sc.controllers[0].deconfliction == "centralised"
    sc = load_scenario(write_toml(tmp_path, _PACED + "realisation = 'paced'\n", extends="hexagon_case1.toml"))
    assert sc.controllers[0].deconfliction == "via_points"


@pytest.mark.parametrize("extra, pattern", [
    ("realisation = 'paced'\ndeconfliction = 'central'\n",
     r"controllers\[0\]\.deconfliction: 'central' is not allowed \(valid: via_points, centralised\)"),
    ("realisation = 'paced'\ndeconfliction = 2\n", r"controllers\[0\]\.deconfliction: must be a string"),
    ("realisation = 'reference'\ndeconfliction = 'centralised'\n",
     r"controllers\[0\]\.deconfliction: is an option of realisation = 'paced'"),
    ("realisation = 'paced'\ndeconfliction = 'centralised'\nsafety = 'none'\n",
     r"controllers\[0\]\.deconfliction: 'centralised' plans against the collision filter's distance"),
])
def test_bad_deconfliction_is_a_one_line_error_naming_the_file_and_field(tmp_path, extra, pattern):
    path = write_toml(tmp_path, _PACED + extra, extends="hexagon_case1.toml")
    with pytest.raises(ScenarioError, match=pattern) as err:
        load_scenario(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_a_centralised_flight_records_its_plan(tmp_path):
    # 1 s of hexagon_paced with the option: the summary's pacing says which planner flew and
    # what it planned; its totals are recomputed here from the tracker's via-points and the
    # starts it measured (the sum of |c_k| to rounding; the extra length by the parabola's
    # polyline, to 1e-9 m), and the plan is no larger than the distributed one on those starts
    path = write_toml(tmp_path, _PACED + "realisation = 'paced'\ndeconfliction = 'centralised'\n",
                      extends="hexagon_paced.toml")
    sc = load_scenario(path, duration=1.0)
    run = run_controller(sc, sc.controllers[0], min_feasible_tp=False)
    pacing = run.flown.flown["pacing"]
    tr = run.flown.tracker
    assert pacing["deconfliction"] == "centralised" and pacing["planner_status"] == "optimised"
    assert pacing["conflicts_left"] == 0 and pacing["planner_time"] > 0.0
    assert pacing["via_point_total"] == pytest.approx(np.linalg.norm(tr.bumps, axis=1).sum(), rel=1e-12)
    rel = np.vstack([np.zeros(3), tr.lead_offset + tr.offsets])
    slots = np.vstack([np.zeros(3), tr.offsets])
    bumps = np.vstack([np.zeros(3), tr.bumps])
    s = np.linspace(0.0, 1.0, 2001)[:, None, None]
    pos = (1 - s) * rel + s * slots + 4 * s * (1 - s) * bumps
    excess = np.linalg.norm(np.diff(pos, axis=0), axis=2).sum(axis=0) - np.linalg.norm(slots - rel, axis=1)
    assert pacing["extra_length"] == pytest.approx(excess.sum(), abs=1e-9)
    dist_bumps, _, _ = plan_via_points(pacing["t_arrive"], rel, slots, pacing["planning_distance"], tr.metric)
    assert np.sum(bumps**2) <= np.sum(dist_bumps**2) + 1e-12

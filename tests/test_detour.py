"""The detour metric (ptf_mujoco.flight.metrics.detours, Metrics.detour) against analytic paths.

Every run here is made by hand: the follower's path relative to the leader is a known
curve (a straight line, a semicircle, an out-and-back), and the leader flies a circle
underneath it, which must not count. The detour is the polyline length through the
samples less the distance made good towards the slot, so the references are closed forms:

- a straight path: its polyline is exact, so 0 up to rounding (:func:`_rounding`: a few
  eps of the positions' magnitude per sample summed);
- a semicircle of radius R from a to b: pi R - 2 R = (pi/2 - 1) 2R; its polyline through
  N + 1 equally spaced samples is 2 N R sin(pi / 2N), short of the arc by at most
  pi R (pi/N)^2 / 24 (sin x >= x - x^3/6), the sampling error the tolerance allows.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ptf_mujoco.flight.metrics import compute_metrics, detours
from ptf_mujoco.flight.result import RunResult

ROUND = 1e-12  # rounding of sums of O(1..10 m) lengths (tests/test_units.py's module doc)
EPS = np.finfo(float).eps
DT = 0.01  # sample spacing [s], as the MuJoCo scenarios sample


def _leader(t: np.ndarray) -> np.ndarray:
    """A leader on a 3 m circle, climbing: its motion is no follower's detour."""
    return np.stack([3.0 * np.cos(0.4 * t), 3.0 * np.sin(0.4 * t), 1.0 + 0.2 * t], axis=1)


def _run(rel: np.ndarray, offsets: np.ndarray) -> RunResult:
    """A run whose followers fly ``rel`` (K, N, 3) relative to the leader."""
    k = rel.shape[0]
    t = np.arange(k) * DT
    lead = _leader(t)
    return RunResult(controller="ptf", t=t, leader_pos=lead, follower_pos=lead[:, None, :] + rel,
                     offsets=offsets, u=np.zeros_like(rel))


def _rounding(run: RunResult) -> float:
    """What rounding can leave of a detour that is 0 exactly [m]: each r = p_i - p_0 is off by
    up to eps max|p|, each of the K - 1 segment lengths by twice that, and the two gaps
    |xi_i| by as much again (a generous 4 eps max|p| per sample)."""
    return 4.0 * run.t.size * EPS * float(np.abs(run.follower_pos).max() + np.abs(run.leader_pos).max())


def _hold(path: np.ndarray, extra: int) -> np.ndarray:
    """``path`` (K, 3) followed by ``extra`` samples at its last point."""
    return np.concatenate([path, np.repeat(path[-1:], extra, axis=0)])


def _semicircle(centre, radius: float, n: int) -> np.ndarray:
    """n + 1 samples equally spaced on a half circle in the x-y plane, from centre + (R, 0, 0)
    to centre - (R, 0, 0)."""
    th = np.linspace(0.0, math.pi, n + 1)
    return np.asarray(centre) + radius * np.stack([np.cos(th), np.sin(th), np.zeros_like(th)], axis=1)


def test_a_straight_flight_to_the_slot_has_no_detour_at_any_speed():
    # from (4, -3, 1) to the slot (-1, 1, 0) (6.48 m), with a speed that rises and falls
    # (smoothstep), then hovering there; the leader circles underneath
    start, slot = np.array([4.0, -3.0, 1.0]), np.array([-1.0, 1.0, 0.0])
    s = np.linspace(0.0, 1.0, 301)
    path = _hold(start + (3 * s**2 - 2 * s**3)[:, None] * (slot - start), 100)
    run = _run(path[:, None, :], slot[None])
    m = compute_metrics(run, settle_tol=0.1, tp=None, energy=0.0)
    assert math.isfinite(m.settling_time) and m.settling_time < run.t[300]  # settled on the way in
    assert abs(m.detour) <= _rounding(run)  # a straight polyline is exact: 0 up to rounding
    # over the whole run, hovering at the slot adds nothing either
    assert abs(detours(run, math.inf)[0]) <= _rounding(run)


def test_a_semicircle_to_the_slot_has_detour_pi_over_2_minus_1_times_the_chord():
    radius, n = 1.5, 400
    path = _hold(_semicircle([0.5, 0.0, 0.3], radius, n), 50)
    slot = path[-1]
    run = _run(path[:, None, :], slot[None])
    d = compute_metrics(run, settle_tol=1e-6, tp=None, energy=0.0).detour
    # the polyline's closed form, to rounding
    assert d == pytest.approx(2 * n * radius * math.sin(math.pi / (2 * n)) - 2 * radius, abs=_rounding(run))
    # the continuous path's, within the sampling's chord-against-arc error (module doc)
    sampling = math.pi * radius * (math.pi / n) ** 2 / 24
    assert sampling < 1e-4
    assert abs(d - (math.pi / 2 - 1) * 2 * radius) <= sampling + _rounding(run)


def test_the_path_ends_at_the_settling_time_and_an_orbit_within_tol_after_it_does_not_count():
    # straight in from 2 m, then two turns of a 0.04 m circle through the slot (at most
    # 0.08 m from it, inside settle_tol = 0.1):
    # the orbit is after the settling time, so the detour is the straight flight's, 0
    slot = np.array([1.0, 0.0, 0.0])
    line = slot + np.linspace(1.0, 0.0, 201)[:, None] * np.array([0.0, 2.0, 0.0])
    th = np.linspace(0.0, 4 * math.pi, 801)[1:]
    orbit = slot + 0.04 * np.stack([np.sin(th), 1 - np.cos(th), np.zeros_like(th)], axis=1)
    path = np.concatenate([line, orbit])
    run = _run(path[:, None, :], slot[None])
    m = compute_metrics(run, settle_tol=0.1, tp=None, energy=0.0)
    assert m.settling_time <= run.t[200]
    assert abs(m.detour) <= _rounding(run)
    # the whole run would count the orbit: two turns of 2 pi 0.04 m (less the polyline's
    # error, (2 pi / 400)^2 / 24 relative), plus the made-good term of where it ends (0)
    whole = detours(run, math.inf)[0]
    assert whole == pytest.approx(2 * 2 * math.pi * 0.04, rel=(2 * math.pi / 400) ** 2 / 24 + ROUND)


def test_a_run_that_never_settles_counts_its_whole_path_less_the_distance_made_good():
    # 2 m from the slot along +x; flies 1 m further away, then 0.5 m back, and ends 2.5 m
    # from the slot: path 1.5 m, made good 2 - 2.5 = -0.5 m, detour 2.0 m
    slot = np.zeros(3)
    x = np.concatenate([np.linspace(2.0, 3.0, 101), np.linspace(3.0, 2.5, 51)[1:]])
    path = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    run = _run(path[:, None, :], slot[None])
    m = compute_metrics(run, settle_tol=0.1, tp=None, energy=0.0)
    assert m.settling_time == math.inf
    assert m.detour == pytest.approx(2.0, abs=_rounding(run))


def test_a_follower_that_never_moves_has_no_detour():
    # stuck 2 m from its slot: nothing flown, nothing made good
    rel = np.repeat(np.array([[[2.0, 0.0, 0.0]]]), 50, axis=0)
    run = _run(rel, np.zeros((1, 3)))
    m = compute_metrics(run, settle_tol=0.1, tp=None, energy=0.0)
    assert m.settling_time == math.inf and abs(m.detour) <= _rounding(run)


def test_the_runs_detour_is_the_largest_followers():
    # follower 1 straight in (0), follower 2 on a 1 m semicircle ((pi/2 - 1) 2 m, sampled),
    # follower 3 on a 0.5 m one; all arrive at the same sample
    n = 200
    straight = np.array([3.0, 0.0, 0.0]) + np.linspace(0.0, 1.0, n + 1)[:, None] * np.array([-2.0, 0.0, 0.0])
    big, small = _semicircle([0.0, 3.0, 0.0], 1.0, n), _semicircle([0.0, -3.0, 0.0], 0.5, n)
    rel = np.stack([_hold(straight, 20), _hold(big, 20), _hold(small, 20)], axis=1)
    run = _run(rel, rel[-1])
    per = detours(run, compute_metrics(run, settle_tol=1e-6, tp=None, energy=0.0).settling_time)
    polyline = [0.0] + [2 * n * r * math.sin(math.pi / (2 * n)) - 2 * r for r in (1.0, 0.5)]
    np.testing.assert_allclose(per, polyline, rtol=0, atol=_rounding(run))
    assert compute_metrics(run, settle_tol=1e-6, tp=None, energy=0.0).detour == per[1]


def test_a_run_that_settles_at_its_first_sample_has_no_detour():
    rel = np.zeros((20, 2, 3))
    rel[:, 1, 0] = 0.01 * np.sin(np.arange(20))  # a jitter within tol from the start
    run = _run(rel, np.zeros((2, 3)))
    m = compute_metrics(run, settle_tol=0.1, tp=None, energy=0.0)
    assert m.settling_time == 0.0 and m.detour == 0.0


def test_summary_entries_carry_the_detour_and_older_ones_read_back_without_it():
    from ptf_mujoco.flight.summary import RunSummary

    path = _hold(_semicircle([1.0, 0.0, 0.0], 1.0, 100), 10)
    run = _run(path[:, None, :], path[-1:])
    m = compute_metrics(run, settle_tol=1e-6, tp=None, energy=0.0)
    entry = {"controller": "ptf", "label": "ptf", **m.to_dict(), "flown": {}, "status": "ok", "t_end": 1.1}
    assert list(m.to_dict())[-1] == "detour"
    assert RunSummary.from_dict(entry).metrics == m
    del entry["detour"]  # a summary.json written before the detour was measured
    assert math.isnan(RunSummary.from_dict(entry).metrics.detour)

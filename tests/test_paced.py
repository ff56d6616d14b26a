"""Paced references (ptf_controllers.paced, realisation = "paced"): the time law, the planner,
the leader-frame paths, and flights whose arrival T_p sets."""

import dataclasses

import numpy as np
import pytest
from conftest import PAPER_B, PAPER_L, SCENARIOS, hexagon_offsets, write_toml

from ptf_controllers.graph import Topology
from ptf_controllers.paced import (
    MIN_LEVER,
    PacedTracking,
    arrival_time,
    closing_clearance,
    min_jerk,
    min_jerk_accel,
    path_peaks,
    plan_via_points,
    relative_paths,
    wake_exposure,
)
from ptf_controllers.ptf import PTFLaw
from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.flight.runner import run_controller
from ptf_mujoco.scenario import load_scenario



def test_the_minimum_jerk_law_against_its_closed_form():
    # s = 10 t^3 - 15 t^4 + 6 t^5: 0 and 1 at the ends with zero slope, 1/2 at the middle where
    # its slope peaks at 15/8 (Hogan 1984); clipped outside [0, 1]
    tau = np.array([-0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 1.5])
    s, ds = min_jerk(tau)
    np.testing.assert_allclose(s, [0, 0, 0.103515625, 0.5, 0.896484375, 1, 1], atol=1e-15)
    np.testing.assert_allclose(ds, [0, 0, 30 * 0.25**2 * 0.75**2, 1.875, 30 * 0.75**2 * 0.25**2, 0, 0], atol=1e-15)
    grid = np.linspace(0, 1, 100001)
    assert min_jerk(grid)[1].max() == pytest.approx(1.875, abs=1e-9)


def test_the_peaks_of_a_straight_paced_path_are_the_minimum_jerk_law_s():
    # along a straight path of length L the speed peaks at 15/8 L / T_a (tau = 1/2) and the
    # acceleration at 10 / sqrt(3) L / T_a^2 (tau = 1/2 -+ sqrt(3)/6), Hogan's closed form; the
    # planner's grid of 201 samples holds the speed's peak exactly and the acceleration's to
    # (grid step)^2 of its curvature there (< 1e-3 relative)
    x = np.linspace(0, 1, 100001)
    assert min_jerk_accel(x).max() == pytest.approx(10 / np.sqrt(3), rel=1e-9)
    a = np.array([[0, 0, 0], [6.0, 0.0, 0.0], [0.0, 1.0, 2.0]])
    h = np.array([[0, 0, 0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    v, vz, acc = path_peaks(2.5, a, h, np.zeros((3, 3)))
    assert v == pytest.approx(15 / 8 * 5.0 / 2.5, rel=1e-12)
    assert vz == pytest.approx(15 / 8 * 2.0 / 2.5, rel=1e-12)
    assert acc == pytest.approx(10 / np.sqrt(3) * 5.0 / 2.5**2, rel=1e-3)


def test_the_arrival_stretches_to_the_vehicles_limits():
    # one follower 8 m from its slot at T_a = 2.4 s would plan 15/8 * 8 / 2.4 = 6.25 m/s: with a
    # 4.2 m/s limit T_a becomes 15/8 * 8 / 4.2 = 3.571 s; with a 3.0 m/s^2 acceleration limit
    # instead, 10/sqrt(3) * 8 / T_a^2 = 3 gives T_a = 3.923 s (the larger one wins)
    topo = Topology(np.array([[0.0]]), np.array([1.0]))
    law = PTFLaw(topo, c=1.0, alpha=1.5, sign="tanh", boundary_layer=0.01)
    for speed, accel, want in ((4.2, None, 15 / 8 * 8 / 4.2), (None, 3.0, np.sqrt(10 / np.sqrt(3) * 8 / 3.0)),
                               (4.2, 3.0, np.sqrt(10 / np.sqrt(3) * 8 / 3.0))):
        tr = PacedTracking(law, topo, h_max=0.01, track_gain=2.0, brake_accel=1e12, t_arrive=2.4, offsets=np.zeros((1, 3)))
        tr.speed_limit, tr.accel_limit = speed, accel
        tr.reset(np.array([[8.0, 0.0, 3.0]]))
        tr(0.0, 0.01, np.array([[8.0, 0.0, 3.0]]), np.array([0.0, 0.0, 3.0]))
        assert tr.t_arrive == pytest.approx(want, rel=2e-3), (speed, accel)


def _steady(v0, a0=(0.0, 0.0, 0.0)):
    """A leader's plan of constant velocity v0 [m/s] (and acceleration a0 [m/s^2]), as path_peaks takes it."""
    return lambda t: (np.broadcast_to(np.asarray(v0, float), (len(t), 3)),
                      np.broadcast_to(np.asarray(a0, float), (len(t), 3)))


def test_the_arrival_counts_the_leaders_motion():
    # One follower 8 m behind its slot along x: relative to the leader its speed peaks at
    # 15/8 * 8 / T_a = 15 / T_a (tau = 1/2, on the planner's grid). Its own speed is that plus
    # the leader's: with a 4.2 m/s limit and the leader at 1.5 m/s the same way, 15 / T_a + 1.5
    # = 4.2 gives T_a = 15 / 2.7 = 5.556 s; the leader at 1.5 m/s the other way leaves
    # max(1.5, 15 / T_a - 1.5) = 4.2, T_a = 15 / 5.7 = 2.632 s; relative to the leader alone,
    # 15 / 4.2 = 3.571 s. The bisection stops within rtol = 1e-4 of the arrival.
    a = np.array([[0, 0, 0], [-8.0, 0.0, 0.0]])
    h = np.zeros((2, 3))
    c = np.zeros((2, 3))
    limits = (4.2, None, None)
    assert arrival_time(2.4, a, h, c, limits) == pytest.approx(15 / 4.2, rel=1e-12)
    assert arrival_time(2.4, a, h, c, limits, _steady((1.5, 0, 0))) == pytest.approx(15 / 2.7, rel=2e-4)
    assert arrival_time(2.4, a, h, c, limits, _steady((-1.5, 0, 0))) == pytest.approx(15 / 5.7, rel=2e-4)
    # the leader's acceleration adds to the path's: 10/sqrt(3) * 8 / T_a^2 + 1 = 3 m/s^2 along x
    acc = (None, None, 3.0)
    assert arrival_time(2.4, a, h, c, acc, _steady((0, 0, 0), (1.0, 0, 0))) == pytest.approx(
        np.sqrt(10 / np.sqrt(3) * 8 / 2.0), rel=2e-4)
    # a start that asks nothing arrives at the pace's time; a leader faster than the limit
    # leaves no arrival within the limit: the latest one searched, 4 x the pace's
    assert arrival_time(2.4, a, a, c, limits, _steady((1.5, 0, 0))) == 2.4
    assert arrival_time(2.4, a, h, c, limits, _steady((5.0, 0, 0))) == pytest.approx(4 * 2.4)


def test_the_flown_plan_keeps_the_vehicles_own_speeds_within_their_share():
    # hexagon_paced from random envelope starts: the planned paths plus the leader's planned
    # velocity keep within realise.PACE_SPEED_SHARE (0.9) of the speed, climb and tilt limits
    # (the same 201-sample grid), and where T_a was stretched one of them is at its share
    from ptf_mujoco.flight.feasibility import VehicleEnvelope, flown_for
    from ptf_mujoco.flight.realise import PACE_SPEED_SHARE, PLAN_WAKE_SHARE
    from ptf_mujoco.flight.runner import make_plant

    base = load_scenario(SCENARIOS / "hexagon_paced.toml")
    env = VehicleEnvelope.of(make_plant(base))
    limits = np.array([env.speed_max, env.vspeed_max, env.accel_max]) * PACE_SPEED_SHARE
    rng = np.random.default_rng(11)
    stretched = kept = 0
    for _ in range(6):
        sc = dataclasses.replace(base, follower_positions=base.leader_position + _envelope_start(rng)[1:])
        flown = flown_for(sc, sc.controllers[0], env)
        pb = sc.follower_positions - sc.offsets
        flown.reset(pb)
        flown.command(0.0, env.dt, flown.law, pb, sc.leader_position, np.zeros_like(pb), np.zeros(3))
        tr = flown.tracker
        rel = np.vstack([np.zeros(3), tr.lead_offset + tr.offsets])
        slots = np.vstack([np.zeros(3), tr.offsets])
        bumps = np.vstack([np.zeros(3), tr.bumps])
        assert tr.plan["limits_frame"] == "own"
        # hexagon_paced flies in the rotor wash: the plan kept out of it where that cost no time
        assert tr.plan["wake_share"] == (PLAN_WAKE_SHARE if tr.plan["wake_kept"] else None)
        kept += tr.plan["wake_kept"]
        if tr.plan["wake_kept"]:  # and never at the cost of a pair within the planning distance
            margin = closing_clearance(tr.t_pace, rel, slots, bumps, tr.distance, tr.metric)[0]
            assert np.all(margin >= 0.0), margin
        np.testing.assert_allclose(tr.plan["path_limits"], limits, rtol=1e-12)
        peaks = np.array(path_peaks(tr.t_arrive, rel, slots, bumps, leader=tr.leader_plan))
        assert np.all(peaks <= limits * (1 + 1e-9)), (peaks, limits)
        if tr.t_arrive > tr.t_pace:
            stretched += 1
            assert np.max(peaks / limits) >= 1 - 1e-3, peaks / limits  # the bisection's rtol, and the grid
    assert stretched >= 1  # (hexagon_paced's T_p = 5 s stretches some envelope starts)
    assert kept >= 1


def test_the_feed_forward_leads_the_time_law_by_the_lead():
    # a follower on its plan with the leader at rest: the command is the time law's mean
    # velocity over [t + lead, t + dt + lead] (no correction on the plan, the references still)
    topo = Topology(np.array([[0.0]]), np.array([1.0]))
    law = PTFLaw(topo, c=1.0, alpha=1.5, sign="tanh", boundary_layer=0.01)
    tr = PacedTracking(law, topo, h_max=0.01, track_gain=2.0, brake_accel=1e12, t_arrive=3.0, offsets=np.zeros((1, 3)))
    tr.lead = 0.21
    p0 = np.array([0.0, 0.0, 3.0])
    start = np.array([[4.0, 0.0, 3.0]])
    tr.reset(start)
    t, dt = 0.0, 0.01
    for _ in range(100):
        q = tr.planned(t) if tr.bumps is not None else start
        u = tr(t, dt, q, p0)
        s1, s0 = min_jerk((t + dt + 0.21) / 3.0)[0], min_jerk((t + 0.21) / 3.0)[0]
        np.testing.assert_allclose(u, [[-(s1 - s0) * 4.0 / dt, 0.0, 0.0]], atol=1e-9)
        t += dt


def test_the_relative_paths_run_from_the_starts_to_the_slots_with_their_own_velocity():
    rng = np.random.default_rng(5)
    a, h, c = rng.normal(size=(3, 4, 3))
    a[0] = h[0] = c[0] = 0.0  # the leader's row
    s, pos, vel = relative_paths(4.0, a, h, c, samples=4001)
    np.testing.assert_allclose(pos[0], a, atol=1e-15)
    np.testing.assert_allclose(pos[-1], h, atol=1e-15)
    # the velocity is the time derivative of the positions: central differences on a 1 ms grid
    # agree to O(dt^2) of the path's third derivative (< 1e-5 m/s here)
    fd = (pos[2:] - pos[:-2]) / (2 * 4.0 / 4000)
    np.testing.assert_allclose(vel[1:-1], fd, atol=1e-5)


def _envelope_start(rng, n=6):
    """A start as the envelope sweeps draw them: within 6 m of the leader, 1.5-5 m up (the leader
    at 3 m), at least 1 m apart (the leader included); relative to the leader."""
    pts = [np.zeros(3)]
    while len(pts) < n + 1:
        r, th = 6.0 * np.sqrt(rng.random()), 2 * np.pi * rng.random()
        p = np.array([r * np.cos(th), r * np.sin(th), rng.uniform(1.5, 5.0) - 3.0])
        if all(np.linalg.norm(p - q) >= 1.0 for q in pts):
            pts.append(p)
    return np.array(pts)


def dense_worst(t_arrive, rel, slots, bumps, w):
    """The closest any closing pair comes, away from its starts and slots, on a 2001-sample
    grid: the paths and velocities written out here, not the planner's own code."""
    tau = np.linspace(0, 1, 2001)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    ds = 30 * tau**2 * (1 - tau) ** 2 / t_arrive
    lever = 4 * s * (1 - s)
    p = (1 - s)[:, None, None] * rel + s[:, None, None] * slots + lever[:, None, None] * bumps
    v = ds[:, None, None] * (slots - rel + (4 * (1 - 2 * s))[:, None, None] * bumps)
    r, rv = p[:, :, None] - p[:, None], v[:, :, None] - v[:, None]
    d = np.sqrt(np.einsum("...k,k,...k->...", r, w, r))
    closing = np.einsum("...k,k,...k->...", r, w, rv) < 0
    live = (lever >= MIN_LEVER)[:, None, None] & closing
    iu = np.triu_indices(len(rel), 1)
    return np.where(live, d, np.inf)[:, iu[0], iu[1]].min()


def test_the_planned_paths_keep_every_closing_pair_outside_the_distance():
    # 40 starts of a seed of their own; an independent dense check (2001 samples, the paths
    # written out here) of what the planner promises: wherever a pair closes in, away from the
    # starts and slots (4 s (1 - s) >= MIN_LEVER), it is at least the planning distance apart
    # in the filter's metric. On the envelope's seed 2 the planner cleared 50 of 50 starts;
    # here at least 38 of 40 must be cleared, and every one it says is clear must be.
    rng = np.random.default_rng(20261217)
    w = np.array([1.0, 1.0, 1.914**2])  # the X2's filter metric under hexagon_case1 (s = 1.91)
    dist = 1.1 * 1.1
    slots = np.vstack([np.zeros(3), hexagon_offsets()])
    cleared = 0
    for _ in range(40):
        rel = _envelope_start(rng)
        bumps, conflicts, left = plan_via_points(4.2, rel, slots, dist, w)
        assert np.all(bumps[0] == 0.0)  # the leader keeps its path
        worst = dense_worst(4.2, rel, slots, bumps, w)
        if left == 0:
            cleared += 1
            # the planner samples 201 points; between them a closing pair moves at most
            # 3 m/s x 21 ms = 6 cm (the paths' relative speed at T_a = 4.2 s, via-points included)
            assert worst >= dist - 0.06
    assert cleared >= 38


def _wake():
    """hexagon_case1's wake model (the X2's span radius) and its coefficients."""
    from ptf_mujoco.vehicle.downwash import DownwashModel

    model = DownwashModel(span_radius=0.358)
    return model, model.coefficients


def test_the_wake_exposure_is_the_downwash_models_share():
    # two followers holding still relative to the leader (start = slot), one 1.2 m above and
    # 0.4 m beside the other: the share on the lower one is DownwashModel.fraction(1.2, 0.4) at
    # every sample, indexed [upper, lower], nothing the other way; the direction is the
    # horizontal unit vector from the lower to the upper one
    model, wake = _wake()
    rel = np.array([[0, 0, 0], [0.4, 0.0, 1.2], [0.0, 0.0, 0.0]]) + [0.0, 5.0, 0.0]
    rel[0] = 0.0
    share, _, direction, need = wake_exposure(4.0, rel, rel, np.zeros((3, 3)), wake, share_max=0.05)
    assert share[1, 2] == pytest.approx(float(model.fraction(1.2, 0.4)), rel=1e-12)
    assert share[2, 1] == 0.0
    np.testing.assert_allclose(direction[1, 2], [1.0, 0.0, 0.0], atol=1e-12)
    # and how much farther beside it must be for 0.05: where fraction(1.2, r) = 0.05
    assert float(model.fraction(1.2, 0.4 + need[1, 2])) == pytest.approx(0.05, rel=1e-9)
    assert need[2, 1] == 0.0


def test_the_plan_moves_a_vehicle_out_of_the_wake_it_would_cross_under():
    # follower 2 flies under follower 1's path, 1.5 m below it (outside the filter's distance
    # in its metric, so no distance conflict), crossing straight beneath it mid-way: a share of
    # 0.21 at the crossing. With the wake the plan pushes the pair apart sideways, half each,
    # by what it takes at the worst sample plus the rounds' step (5 cm at the lever), until no
    # sample of the stretch a via-point moves is above the share, every via-point horizontal.
    model, wake = _wake()
    w = np.array([1.0, 1.0, 1.914**2])
    rel = np.array([[0, 0, 0], [-3.0, 6.0, 1.5], [3.0, 6.0, 0.0]])
    slots = np.array([[0, 0, 0], [3.0, 6.0, 1.5], [-3.0, 6.0, 0.0]])
    bare, _, left0 = plan_via_points(4.0, rel, slots, 1.21, w)
    assert left0 == 0 and np.all(bare == 0.0)
    assert wake_exposure(4.0, rel, slots, bare, wake)[0][1, 2] > 0.2
    bumps, conflicts, left = plan_via_points(4.0, rel, slots, 1.21, w, wake=wake, wake_share=0.1)
    assert (1, 2) in conflicts and left == 0
    assert wake_exposure(4.0, rel, slots, bumps, wake)[0][1, 2] <= 0.1
    np.testing.assert_allclose(bumps[:, 2], 0.0, atol=1e-15)
    np.testing.assert_allclose(bumps[1], -bumps[2], atol=1e-12)
    # a follower whose via-point has reached wake_via moves no more for a wake (0: none does,
    # and the plan is the distance rounds' alone)
    capped, _, capped_left = plan_via_points(4.0, rel, slots, 1.21, w, wake=wake, wake_share=0.1, wake_via=0.0)
    np.testing.assert_array_equal(capped, bare)
    assert capped_left == 1  # (the pair left in the wake)
    # the share just passed: the pair is at most one step's push (0.05 m at the lever) beyond
    # where the share is 0.1, that is |c_1 - c_2| lever < the crossing's width there + 0.05
    sigma = model.width(1.5)
    need = sigma * np.sqrt(np.log(-np.expm1(-model.span_radius**2 / sigma**2) / 0.1))
    assert np.linalg.norm(bumps[1] - bumps[2]) <= need + 0.05 + 1e-9


def test_the_wake_rounds_are_kept_only_where_they_do_not_delay_the_arrival():
    # the crossing above on a tracker: with no limits, T_a stays the pace's and the plan keeps
    # the wake's via-points; with an acceleration limit that the straight paths just meet at
    # the pace (a still leader), the sideways detour adds its own acceleration where theirs
    # peaks and would stretch T_a, so the plan drops it and flies the distance rounds'
    # via-points (none here)
    _, wake = _wake()
    topo = Topology(np.zeros((2, 2)), np.array([1.0, 1.0]))
    law = PTFLaw(topo, c=1.0, alpha=1.5, sign="tanh", boundary_layer=0.01)
    leader = np.array([0.0, 0.0, 3.0])
    start = leader + np.array([[-3.0, 6.0, 1.5], [3.0, 6.0, 0.0]])
    slots = np.array([[3.0, 6.0, 1.5], [-3.0, 6.0, 0.0]])
    rel = np.vstack([np.zeros(3), start - leader])
    straight = path_peaks(4.0, rel, np.vstack([np.zeros(3), slots]), np.zeros((3, 3)), leader=_steady((0, 0, 0)))[2]
    for limit, kept in ((None, True), (straight * (1 + 1e-9), False)):
        tr = PacedTracking(law, topo, h_max=0.01, track_gain=2.0, brake_accel=1e12, t_arrive=4.0, offsets=slots,
                           distance=1.21, metric=(1.0, 1.0, 1.914**2))
        tr.wake, tr.wake_share = wake, 0.1
        tr.accel_limit, tr.leader_plan = limit, _steady((0, 0, 0))
        tr.reset(start - slots)
        tr(0.0, 0.01, start - slots, leader)
        assert tr.plan["wake_kept"] is kept
        assert tr.t_arrive == pytest.approx(4.0, rel=1e-3)
        if kept:
            assert tr.plan["wake_share"] == 0.1 and np.linalg.norm(tr.bumps, axis=1).min() > 0.1
        else:
            assert tr.plan["wake_share"] is None and np.all(tr.bumps == 0.0)


def test_closing_clearance_ignores_pairs_that_open():
    # two vehicles moving straight apart: never closing, no margin however close they start
    rel = np.array([[0, 0, 0], [0.5, 0, 0], [-0.5, 0, 0.0]])
    slots = np.array([[0, 0, 0], [3.0, 0, 0], [-3.0, 0, 0]])
    m, _, _ = closing_clearance(4.0, rel, slots, np.zeros((3, 3)), 1.2, np.ones(3))
    assert np.isinf(m[1, 2]) and np.isinf(m[0, 1])
    # head on through each other: the pair closes and comes within the distance
    slots2 = np.array([[0, 0, 0], [-3.0, 0.1, 0], [3.0, -0.1, 0.0]])
    rel2 = np.array([[0, 0, 0], [3.0, 0, 0], [-3.0, 0, 0.0]])
    m2, _, _ = closing_clearance(4.0, rel2, slots2, np.zeros((3, 3)), 1.2, np.ones(3))
    assert m2[1, 2] < 0


def test_the_planned_relative_paths_do_not_depend_on_the_leader():
    # With the references at the leader (r_i = p_0), q_i - q_j is (1 - s)(d_i - d_j) +
    # 4 s (1 - s)(c_i - c_j): two leaders on different paths give the same relative plan
    topo = Topology.from_laplacian(PAPER_L, PAPER_B)
    law = PTFLaw(topo, c=1.0, alpha=1.5, sign="tanh", boundary_layer=0.1)
    offsets = hexagon_offsets()
    rng = np.random.default_rng(3)
    start = _envelope_start(rng)[1:] - offsets  # formation-corrected, the leader at the origin
    out = []
    for lead in (lambda t: np.zeros(3), lambda t: np.array([2.0 * t, np.sin(3 * t), 0.2 * t * t])):
        tr = PacedTracking(law, topo, t_arrive=4.2, offsets=offsets, distance=1.21, metric=(1, 1, 3.66),
                           h_max=0.01, track_gain=3.7, brake_accel=3.4)
        tr.reset(start)
        tr(0.0, 0.01, start, lead(0.0))
        rel = []
        for t in np.linspace(0.0, 4.2, 8):
            q = tr.planned(t, r=np.repeat(lead(t)[None], 6, axis=0))
            rel.append(q - q[0])
        out.append(np.array(rel))
    np.testing.assert_allclose(out[0], out[1], atol=1e-12)


def _paced(tp: float, duration: float):
    sc = load_scenario(SCENARIOS / "hexagon_paced.toml", duration=duration)
    return sc, dataclasses.replace(sc.controllers[0], tp=tp)


def test_the_prescribed_time_paces_the_flight():
    # The planned references arrive at T_a = 0.6 T_p: 3.0 s and 4.2 s at T_p = 5 s and 7 s. The
    # vehicles track the plan with the tracking layer's lag, so neither flight settles before
    # its plan does, less 0.3 s (about the lag 1 / k = 0.27 s), and both settle by T_p; the
    # later T_p settles no earlier and flies gentler over the same 8 s (less command energy:
    # the same paths on a slower time law)
    runs = {}
    for tp in (5.0, 7.0):
        sc, spec = _paced(tp, 8.0)
        run = run_controller(sc, spec, min_feasible_tp=False)
        pacing = run.flown.flown["pacing"]
        assert pacing["t_arrive"] == pytest.approx(0.6 * tp) and pacing["conflicts_left"] == 0
        tr = run.flown.tracker
        # when the plan itself comes within settle_tol of the formation and stays (the
        # references at the leader: the plan's error is (1 - s) d + 4 s (1 - s) c)
        t = np.arange(0, tp, 0.01)
        s = min_jerk(t / tr.t_arrive)[0]
        err = np.linalg.norm((1 - s)[:, None, None] * tr.lead_offset
                             + (4 * s * (1 - s))[:, None, None] * tr.bumps, axis=2).max(axis=1)
        planned = t[np.flatnonzero(err > sc.settle_tol)[-1] + 1]
        settle = run.metrics.settling_time
        assert planned - 0.3 <= settle <= tp, (tp, planned, settle)
        runs[tp] = run
    assert runs[7.0].metrics.settling_time >= runs[5.0].metrics.settling_time
    assert runs[7.0].metrics.energy < runs[5.0].metrics.energy


@pytest.mark.parametrize("extra, field, fragment", [
    ("pace_fraction = 0.4\n", "pace_fraction", "out of range (valid: a number >= 0.5 and <= 1)"),
    ("pace_fraction = 1.5\n", "pace_fraction", "out of range (valid: a number >= 0.5 and <= 1)"),
])
def test_bad_pace_fractions_name_the_field_and_the_range(tmp_path, extra, field, fragment):
    text = ("[[controllers]]\nkind = 'ptf'\ntp = 7.0\nalpha = 1.5\nsign = 'tanh'\nrealisation = 'paced'\n"
            "reference_fraction = 0.5\n" + extra)
    with pytest.raises(ScenarioError, match=rf"controllers\[0\]\.{field}: .*{fragment.replace('(', '[(]').replace(')', '[)]')}"):
        load_scenario(write_toml(tmp_path, text, extends="hexagon_case1.toml"))


def test_pace_fraction_belongs_to_the_paced_realisation(tmp_path):
    text = ("[[controllers]]\nkind = 'ptf'\ntp = 7.0\nalpha = 1.5\nsign = 'tanh'\nrealisation = 'reference'\n"
            "pace_fraction = 0.7\n")
    with pytest.raises(ScenarioError, match=r"pace_fraction: is an option of realisation = 'paced'"):
        load_scenario(write_toml(tmp_path, text, extends="hexagon_case1.toml"))
    sc = load_scenario(SCENARIOS / "hexagon_paced.toml")
    assert sc.controllers[0].realisation == "paced" and sc.controllers[0].pace_fraction == 0.6

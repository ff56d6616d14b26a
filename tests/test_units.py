"""Unit tests of the building blocks, each against a hand-computed or analytic reference.

Tolerances: every ``rel``/``abs``/``atol`` states where it comes from. "Rounding" means a
few ulps of the operands' magnitude: the reference and the code evaluate the same closed
form in a different order, so they agree to ~1e-15 relative; 1e-12 leaves margin.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import PAPER_B, PAPER_L, SCENARIOS, ideal_sensing
from ptf_controllers.baselines import FixedTimeLaw, LinearConsensusLaw, TVPrescribedLaw
from ptf_controllers.design import alpha_roots, design_ptf, gamma_max, gamma_of_alpha
from ptf_controllers.graph import Topology
from ptf_controllers.ptf import PTFLaw, local_error, neighbour_velocity_feedforward, sig

from ptf_mujoco.flight.feasibility import check_feasibility, reach_distance
from ptf_mujoco.flight.metrics import (
    compute_metrics,
    min_separation,
    sampling_band,
    settling_time,
)
from ptf_mujoco.flight.realise import build_flown
from ptf_mujoco.flight.result import RunResult
from ptf_mujoco.flight.runner import _Measurement
from ptf_mujoco.scenario import FaultSpec, Sinusoid, load_scenario

ROUND = 1e-12  # rounding bound for O(1..100) operands evaluated in a different order (see module doc)

PAPER_H = np.array(PAPER_L, float) + np.diag(np.array(PAPER_B, float))


@pytest.fixture
def chain():
    """leader -> follower 1 (b_1 = 0.5), follower 1 -> follower 2 (a_21 = 2)."""
    return Topology([[0.0, 0.0], [2.0, 0.0]], [0.5, 0.0])


def _eq19(alpha: float, n: int, zeta_max: float) -> float:
    """Eq. 19 written out independently of ptf_controllers.design."""
    K = 2.0 * n * zeta_max
    b1 = n * K ** (-2.0 * alpha / (alpha + 1.0))
    return 2.0 * (alpha - 1.0) * b1 / (2.0 * (alpha - 1.0) * b1 + alpha + 1.0)


# ============================================================================ 1. metrics
def test_settling_time_is_the_first_sample_time_when_the_error_never_exceeds_tol():
    t = np.array([0.5, 1.0, 1.5, 2.0])
    # an error exactly at tol is not "above" it
    assert settling_time(t, np.array([0.1, 0.05, 0.1, 0.0]), 0.1) == 0.5


def test_settling_time_is_inf_when_the_error_is_above_tol_at_the_last_sample():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert settling_time(t, np.array([0.0, 0.0, 0.0, 0.2]), 0.1) == math.inf


def test_settling_time_is_the_sample_after_the_last_exceedance():
    t = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.25])
    # above tol at 0, 0.5 (after dipping below at 0.25): last exceedance at index 2 -> t[3]
    err = np.array([1.0, 0.05, 2.0, 0.05, 0.1, 0.0])
    assert settling_time(t, err, 0.1) == 0.75


def _hand_run() -> RunResult:
    """Two followers in the plane, leader fixed at (1, 1), zero offsets; |xi| are 3-4-5 lengths."""
    t = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    xi = np.array(
        [
            [[3.0, 4.0], [0.0, 0.0]],  # |xi| = 5, 0
            [[0.0, 2.0], [1.0, 0.0]],  # 2, 1
            [[0.6, 0.8], [0.0, 0.0]],  # 1, 0     <- t = tp = 1.0
            [[0.0, 0.0], [0.0, 2.0]],  # 0, 2
            [[0.3, 0.4], [0.0, 0.0]],  # 0.5, 0
        ]
    )
    lead = np.ones((5, 2))
    return RunResult(controller="ptf", t=t, leader_pos=lead, follower_pos=xi + lead[:, None, :],
                     offsets=np.zeros((2, 2)), u=np.zeros((5, 2, 2)))


def test_compute_metrics_takes_max_and_rms_over_the_window_from_tp_including_the_sample_at_tp():
    m = compute_metrics(_hand_run(), settle_tol=0.6, tp=1.0, energy=12.5)
    # samples t = 1.0, 1.5, 2.0: per-follower |xi| = (1, 0), (0, 2), (0.5, 0)
    assert m.max_error_after_tp == pytest.approx(2.0, rel=ROUND)
    # sqrt((1 + 0 + 0 + 4 + 0.25 + 0) / 6)
    assert m.rms_error_after_tp == pytest.approx(math.sqrt(5.25 / 6), rel=ROUND)
    assert m.final_error == pytest.approx(0.5, rel=ROUND)
    # e(t) = 5, 2, 1, 2, 0.5: last above 0.6 at t = 1.5 -> settles at 2.0
    assert m.settling_time == 2.0
    assert m.tp == 1.0 and m.settle_tol == 0.6


def test_compute_metrics_without_tp_uses_the_whole_run():
    m = compute_metrics(_hand_run(), settle_tol=0.6, tp=None, energy=0.0)
    assert m.max_error_after_tp == pytest.approx(5.0, rel=ROUND)
    # squares: 25, 0, 4, 1, 1, 0, 0, 4, 0.25, 0 over 10 entries
    assert m.rms_error_after_tp == pytest.approx(math.sqrt(35.25 / 10), rel=ROUND)
    assert m.tp is None


def test_compute_metrics_gives_nan_errors_after_tp_when_tp_is_past_the_last_sample():
    m = compute_metrics(_hand_run(), settle_tol=0.6, tp=5.0, energy=1.0)
    assert math.isnan(m.max_error_after_tp)
    assert math.isnan(m.rms_error_after_tp)
    assert m.final_error == pytest.approx(0.5, rel=ROUND)  # the rest is unaffected


def test_min_separation_is_the_closest_pair_over_the_run_leader_included():
    lead = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    fol = np.array(
        [
            [[3.0, 0.0, 0.0], [0.0, 4.0, 0.0]],  # pairs: 3, 4, 5
            [[1.0, 2.0, 2.0], [4.0, 6.0, 2.0]],  # 3, sqrt(56), 5
            [[10.0, 0.3, 0.4], [0.0, 0.0, 0.0]],  # 0.5 (leader-follower), 10, sqrt(100.25)
        ]
    )
    r = RunResult(controller="x", t=np.arange(3.0), leader_pos=lead, follower_pos=fol,
                  offsets=np.zeros((2, 3)), u=np.zeros((3, 2, 3)))
    assert min_separation(r) == pytest.approx(0.5, rel=ROUND)


def test_sampling_band_of_a_one_follower_graph_matches_the_hand_computation():
    topo = Topology.from_laplacian([[0.0]], [2.0])
    band = sampling_band(topo, c=3.0, dt=0.01, d_max=0.5, u0_max=1.0, dimension=3)
    # H = [[2]]: ||H||_inf = 2, b_max = 2, ||H^-1||_inf = 0.5
    # step = 0.01 (2 (3 + 0.5) + 2 * 1) = 0.09; band = sqrt(3) * 0.5 * 0.09
    assert band == pytest.approx(math.sqrt(3) * 0.045, rel=ROUND)


# ============================================================================ 2. ptf_controllers.ptf
def test_sig_keeps_the_sign_and_raises_the_magnitude_to_the_power():
    x = np.array([-4.0, 0.0, 9.0, -0.25, 4.0, -2.0])
    np.testing.assert_allclose(sig(x[:3], 0.5), [-2.0, 0.0, 3.0], rtol=ROUND, atol=0)
    np.testing.assert_allclose(sig(x[3:5], 1.5), [-0.125, 8.0], rtol=ROUND, atol=0)
    np.testing.assert_allclose(sig(x[5:], 3.0), [-8.0], rtol=ROUND, atol=0)
    assert sig(np.array(0.0), 2.5) == 0.0


def test_local_error_equals_h_times_the_formation_error_row_wise(paper_topology):
    rng = np.random.default_rng(1)
    p_bar = rng.uniform(-5, 5, (6, 3))
    p0 = rng.uniform(-5, 5, 3)
    # rows of L sum to zero, so L p_bar + B (p_bar - p0) = H (p_bar - 1 p0^T)
    # |entries| <= 4 * 10: absolute rounding bound ~1e-14, 1e-12 with margin
    np.testing.assert_allclose(local_error(paper_topology, p_bar, p0), PAPER_H @ (p_bar - p0), atol=ROUND, rtol=0)


def test_local_error_of_a_two_follower_chain_matches_the_hand_computation(chain):
    p0 = np.array([1.0, 2.0])
    p_bar = np.array([[2.0, 0.0], [5.0, 4.0]])
    # delta_1 = b_1 (p_bar_1 - p0) = 0.5 (1, -2); delta_2 = a_21 (p_bar_2 - p_bar_1) = 2 (3, 4)
    np.testing.assert_array_equal(local_error(chain, p_bar, p0), [[0.5, -1.0], [6.0, 8.0]])


def test_ptf_law_commands_a_follower_ahead_of_its_slot_backwards_along_that_axis():
    topo = Topology([[0.0, 0.0], [1.0, 0.0]], [1.0, 0.0])
    law = PTFLaw(topo, c=2.0, alpha=2.0)
    p0 = np.array([1.0, -1.0, 0.5])
    p_bar = np.array([p0 + [0.3, 0.0, 0.0], p0 + [0.3, 0.0, 0.0]])
    u = law(0.0, p_bar, p0)
    # delta_1 = (0.3, 0, 0), delta_2 = 0: u_1x = -c (1 + 0.3^2) = -2.18, all else 0
    np.testing.assert_allclose(u, [[-2.18, 0.0, 0.0], [0.0, 0.0, 0.0]], rtol=ROUND, atol=ROUND)
    assert u[0, 0] < 0


def test_ptf_tanh_mode_approaches_sgn_mode_as_the_boundary_layer_shrinks(chain):
    c = 3.0
    p0 = np.array([0.0, 0.0])
    p_bar = np.array([[0.6, -1.0], [0.9, -0.7]])  # delta = [[0.3, -0.5], [0.6, 0.6]]
    d_min = 0.3  # smallest |delta| entry, by hand
    u_sgn = PTFLaw(chain, c=c, alpha=1.5)(0.0, p_bar, p0)
    gaps = []
    for phi in (1.0, 0.1, 0.01, 0.001):
        u_tanh = PTFLaw(chain, c=c, alpha=1.5, sign="tanh", boundary_layer=phi)(0.0, p_bar, p0)
        gap = np.abs(u_tanh - u_sgn).max()
        # |u_tanh - u_sgn| = c (1 - tanh(|delta| / phi)) <= 2 c exp(-2 |delta| / phi), plus rounding
        assert gap <= 2 * c * math.exp(-2 * d_min / phi) + ROUND
        gaps.append(gap)
    assert gaps == sorted(gaps, reverse=True) and gaps[0] > gaps[1]


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"c": 0.0, "alpha": 1.5}, r"c = 0 must be > 0"),
        ({"c": -1.0, "alpha": 1.5}, r"c = -1 must be > 0"),
        ({"c": 1.0, "alpha": 1.0}, r"alpha = 1 must be > 1"),
        ({"c": 1.0, "alpha": 0.5}, r"alpha = 0.5 must be > 1"),
        ({"c": 1.0, "alpha": 1.5, "sign": "tanh"}, r"boundary_layer > 0"),
        ({"c": 1.0, "alpha": 1.5, "sign": "tanh", "boundary_layer": 0.0}, r"boundary_layer > 0"),
        ({"c": 1.0, "alpha": 1.5, "sign": "sat"}, r"not one of"),
    ],
)
def test_ptf_law_rejects_invalid_parameters(chain, kw, match):
    with pytest.raises(ValueError, match=match):
        PTFLaw(chain, **kw)


def test_neighbour_velocity_feedforward_is_the_in_degree_weighted_mean_on_the_paper_graph(paper_topology):
    v = np.array([[1.0, 0.0, -1.0], [2.0, 4.0, 6.0], [0.0, 0.0, 0.0],
                  [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [7.0, -1.0, 3.0]])
    v0 = np.array([3.0, 0.5, 0.0])
    ff = neighbour_velocity_feedforward(paper_topology, v, v0)
    # follower 1 receives 2, 6 and the leader, weight 1 each: (v2 + v6 + v0) / 3
    np.testing.assert_allclose(ff[0], [12.0 / 3, 3.5 / 3, 9.0 / 3], rtol=ROUND, atol=ROUND)
    # follower 2 receives follower 1 only
    np.testing.assert_allclose(ff[1], v[0], rtol=ROUND, atol=0)


def test_neighbour_velocity_feedforward_is_zero_for_a_follower_without_in_links():
    # a dropped link leaves follower 2 with no in-links at all
    topo = Topology([[0.0, 0.0], [0.0, 0.0]], [2.0, 0.0], require_spanning_tree=False)
    v = np.array([[1.0, 2.0], [3.0, 4.0]])
    v0 = np.array([-1.0, 5.0])
    with np.errstate(all="raise"):  # no 0/0 on the way
        ff = neighbour_velocity_feedforward(topo, v, v0)
    np.testing.assert_array_equal(ff, [[-1.0, 5.0], [0.0, 0.0]])


# ============================================================================ 3. baselines
def test_fixed_time_law_matches_its_formula_on_hand_values():
    topo = Topology([[0.0]], [1.0])
    law = FixedTimeLaw(topo, a=1.0, b=2.0, a1=1.5, b1=9.0, g1=8.0)  # exponents 1/2 and 3/2
    p0 = np.array([1.0, 1.0])
    p_bar = np.array([[-3.0, 1.25]])  # e = -delta = p0 - p_bar = (4, -0.25)
    u = law(0.0, p_bar, p0)
    # e = 4: 1.5 * 2 + 9 * 8 + 8 = 83; e = -0.25: -(1.5 * 0.5 + 9 * 0.125 + 8) = -9.875
    np.testing.assert_allclose(u, [[83.0, -9.875]], rtol=ROUND, atol=0)


def test_fixed_time_law_at_unit_error_is_the_sum_of_its_gains_whatever_the_exponents():
    topo = Topology([[0.0]], [1.0])
    u = FixedTimeLaw(topo)(0.0, np.array([[-1.0, 0.0]]), np.array([0.0, 0.0]))  # a = 4, b = 9
    # |e| = 1 makes every sig term 1: 1.5 + 9 + 8 = 18.5; e = 0 gives 0
    np.testing.assert_allclose(u, [[18.5, 0.0]], rtol=ROUND, atol=0)


def test_fixed_time_law_rejects_exponents_outside_zero_a_b():
    with pytest.raises(ValueError, match=r"0 < a < b"):
        FixedTimeLaw(Topology([[0.0]], [1.0]), a=9.0, b=4.0)


def test_tv_prescribed_gain_is_eta_over_remaining_time_and_zero_from_t_pre(paper_topology):
    law = TVPrescribedLaw(paper_topology, eta=8.0, t_pre=2.0)
    assert law.gain(0.0) == pytest.approx(4.0, rel=ROUND)
    assert law.gain(1.0) == pytest.approx(8.0, rel=ROUND)
    assert law.gain(1.5) == pytest.approx(16.0, rel=ROUND)
    # 2 - 1.9 carries ~1e-16 absolute rounding, ~1e-15 relative to 0.1: within ROUND
    assert law.gain(1.9) == pytest.approx(80.0, rel=ROUND)
    assert law.gain(2.0) == 0.0 and law.gain(3.0) == 0.0
    p_bar = np.arange(18.0).reshape(6, 3)
    np.testing.assert_array_equal(law(2.5, p_bar, np.zeros(3)), np.zeros((6, 3)))


def test_tv_prescribed_gain_is_capped_at_one_over_dt_times_the_largest_diagonal_of_h(paper_topology):
    law = TVPrescribedLaw(paper_topology, eta=8.0, t_pre=2.0, dt=0.01)
    # diag(H) = (3, 1, 2, 1, 1, 1): cap = 1 / (0.01 * 3)
    assert law.gain_cap == pytest.approx(100.0 / 3.0, rel=ROUND)
    assert law.gain(1.9) == pytest.approx(100.0 / 3.0, rel=ROUND)  # 80 uncapped
    assert law.gain(1.0) == pytest.approx(8.0, rel=ROUND)  # below the cap: untouched


def test_tv_prescribed_law_is_minus_gain_times_delta(chain):
    law = TVPrescribedLaw(chain, eta=8.0, t_pre=2.0)
    p_bar = np.array([[2.0, 0.0], [5.0, 4.0]])
    # delta = [[0.5, -1], [6, 8]] (see the chain test above), gain(1) = 8
    np.testing.assert_allclose(law(1.0, p_bar, np.array([1.0, 2.0])), [[-4.0, 8.0], [-48.0, -64.0]], rtol=ROUND)


def test_linear_consensus_law_is_minus_k_delta(chain):
    law = LinearConsensusLaw(chain, k=1.5)
    p_bar = np.array([[2.0, 0.0], [5.0, 4.0]])
    np.testing.assert_allclose(law(0.0, p_bar, np.array([1.0, 2.0])), [[-0.75, 1.5], [-9.0, -12.0]], rtol=ROUND)


# ============================================================================ 4. graph
def test_removing_the_only_leader_link_of_a_chain_cuts_off_every_follower(chain):
    cut = chain.without_link(1, 0)
    assert cut.unreachable == [1, 2]
    np.testing.assert_array_equal(cut.leader_links, [0.0, 0.0])
    assert chain.unreachable == [] and chain.leader_links[0] == 0.5  # the original is untouched


def test_removing_the_link_into_the_tail_of_a_chain_cuts_off_the_tail(chain):
    cut = chain.without_link(2, 1)
    assert cut.unreachable == [2]
    np.testing.assert_array_equal(cut.adjacency, np.zeros((2, 2)))


def test_removing_a_redundant_link_keeps_the_spanning_tree(paper_topology):
    # follower 1 also hears the leader and follower 2; 6 is still reached via 1 -> 2 -> 3 ... -> 6
    assert paper_topology.without_link(1, 6).unreachable == []


def test_edges_are_receiver_sender_pairs_leader_links_first(chain, paper_topology):
    np.testing.assert_array_equal(chain.edges(), [[1, 0], [2, 1]])
    e = paper_topology.edges()
    assert e.dtype.kind == "i"
    assert [tuple(x) for x in e[:2]] == [(1, 0), (3, 0)]
    assert set(map(tuple, e)) == {(1, 0), (3, 0), (1, 2), (1, 6), (2, 1), (3, 2), (4, 3), (5, 4), (6, 5)}
    assert len(e) == 9


# ============================================================================ 5. design
@pytest.mark.parametrize("n, zeta_max", [(6, 7.0), (1, 2.0), (3, 1.5)])
def test_peak_of_eq19_is_at_the_analytic_maximiser(n, zeta_max):
    # g = 2 r / (2 r + 1) rises with r = (alpha - 1) beta_1 / (alpha + 1), so maximise r.
    # With s = alpha / (alpha + 1) (alpha = s / (1 - s)): p = 2 alpha / (alpha + 1) = 2 s and
    # (alpha - 1) / (alpha + 1) = 2 s - 1, so r = N (2 s - 1) K^(-2 s), K = 2 N zeta_max.
    # d ln r / ds = 2 / (2 s - 1) - 2 ln K = 0  ->  s* = (1 + 1 / ln K) / 2, a maximum
    # (d^2 ln r / ds^2 = -4 / (2 s - 1)^2 < 0), inside s in (1/2, 1) iff K > e.
    # There r* = N K^-1 e^-1 / ln K.
    K = 2 * n * zeta_max
    assert K > math.e
    s = (1 + 1 / math.log(K)) / 2
    a_star = s / (1 - s)
    r_star = n / (K * math.e * math.log(K))
    g_star = 2 * r_star / (2 * r_star + 1)
    g_max, a_peak = gamma_max(n, zeta_max)
    # an implementation may locate the peak numerically: at a flat maximum that finds alpha only
    # to ~sqrt(machine eps) relative (g changes by ~(d alpha)^2): 1e-6 on alpha, g to rounding
    assert a_peak == pytest.approx(a_star, rel=1e-6)
    assert g_max == pytest.approx(g_star, rel=1e-10)  # (1e-6)^2 curvature term plus rounding
    if (n, zeta_max) == (6, 7.0):
        # the paper's graph: r* = 6 / (84 e ln 84) = 5.9306e-3, 2 r* / (2 r* + 1) to 5 digits by hand
        assert g_max == pytest.approx(0.011722, abs=1e-6)


def test_eq19_tends_to_its_large_alpha_asymptote():
    n, zeta_max = 6, 7.0
    K = 2 * n * zeta_max
    b = n / K**2
    g_inf = 2 * b / (2 * b + 1)
    assert g_inf == pytest.approx(1.6978e-3, abs=1e-7)  # 5 significant digits by hand
    alpha = 1e6
    # ln r - ln b = ln(1 - 2 / (alpha + 1)) + 2 ln K / (alpha + 1): |.| <= 2 (1 + ln K) / alpha
    # to first order, and g's relative change is at most r's (g = 2 r / (2 r + 1))
    assert gamma_of_alpha(alpha, n, zeta_max) == pytest.approx(g_inf, rel=2 * (1 + math.log(K)) / alpha)


@pytest.mark.parametrize("gamma", [0.007, 0.010])
def test_a_gamma_above_the_asymptote_has_two_roots_either_side_of_the_peak(paper_topology, gamma):
    roots = alpha_roots(gamma, 6, 7.0)
    assert len(roots) == 2
    s = (1 + 1 / math.log(84)) / 2  # the analytic maximiser (see the peak test), K = 84
    a_star = s / (1 - s)
    assert roots[0] < a_star < roots[1]
    for a in roots:
        # brentq to xtol 1e-12 in alpha, |dg/dalpha| <= 1e-2 here: residual << 1e-12
        assert _eq19(a, 6, 7.0) == pytest.approx(gamma, abs=1e-12)


def test_a_gamma_below_the_large_alpha_asymptote_has_only_the_low_root(paper_topology):
    # asymptote 2 b / (2 b + 1) = 1.6978e-3 (b = 6 / 84^2): g falls towards it from the peak and
    # never reaches 0.001 again, so eq. 19 has one root, below the peak
    d = design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, gamma=0.001)
    assert len(d.alpha) == 1
    assert 1 < d.alpha[0] < d.alpha_at_gamma_max
    # brentq's xtol 1e-14 in alpha, and g' = O(1) near alpha = 1: residual well below 1e-12
    assert _eq19(d.alpha[0], 6, 7.0) == pytest.approx(0.001, abs=1e-12)


def test_on_a_one_follower_graph_eq19_rises_to_its_supremum_with_one_root_per_gamma():
    topo = Topology.from_laplacian([[0.0]], [1.0])  # N = 1, zeta = 1, K = 2 < e
    # K < e: s* = (1 + 1 / ln 2) / 2 > 1, so r(s) rises on all of s in (1/2, 1) and g rises to
    # its supremum 2 b / (2 b + 1) = 1/3 at alpha -> inf (b = N / K^2 = 1/4)
    # alpha = 3: p = 3/2, r = (1/2) 2^(-3/2) = sqrt(2) / 8, gamma = 2 r / (2 r + 1) = sqrt(2) / (4 + sqrt(2))
    gamma = math.sqrt(2) / (4 + math.sqrt(2))
    d = design_ptf(topo, tp=1.0, d_max=0.0, u0_max=0.0, gamma=gamma)
    assert len(d.alpha) == 1
    # g'(3) = O(0.1): alpha to brentq's xtol plus gamma's rounding / g' ~ 1e-14
    assert d.alpha[0] == pytest.approx(3.0, abs=1e-9)
    assert _eq19(d.alpha[0], 1, 1.0) == pytest.approx(gamma, abs=1e-12)
    # the supremum, reported as gamma_max (the bound of the feasible range (0, 1/3))
    assert d.gamma_max == pytest.approx(1 / 3, rel=1e-9)  # analytic value; allows a numerical limit to 1e-9


# ============================================================================ 6. realise: the direct realisation
@pytest.fixture(scope="module")
def hexagon():
    return ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml"))  # (the [faults] model alone)


def test_published_sgn_law_has_infinite_outer_gain_and_fails_the_separation_check():
    paper = load_scenario(SCENARIOS / "hexagon_paper_gains.toml")
    f = build_flown(paper.controllers[0], paper, dt=0.01, inner_bandwidth=7.4, accel_max=6.87)
    assert f.realisation == "direct" and f.flown["outer_gain"] == math.inf
    assert f.flown["separation_ok"] is False
    assert f.flown["boundary_layer"] is None
    # Theorem 1 holds for the published gains on the integrator model: phi = c lambda_min(H_bar)/2 - eps
    # with c = 222.44, lambda_min(H_bar) = 1.79048, eps = 13.667 (README, Algorithm 1 figures)
    assert f.flown["theorem1"]["phi"] == pytest.approx(222.442 * 1.79048 / 2 - 13.667, rel=1e-4)
    assert f.flown["theorem1"]["holds"] is True


# ============================================================================ 7. runner._Measurement
def test_measurement_latency_returns_the_state_of_three_calls_ago_velocities_included(hexagon):
    dt = 0.01
    sc = dataclasses.replace(hexagon, faults=FaultSpec(latency=3 * dt))
    m = _Measurement(sc, dt)
    seen = []
    for k in range(8):
        p = np.full((6, 3), float(k))
        p0 = np.array([k, -k, 2 * k], float)
        v = np.full((6, 3), 10.0 + k)
        v0 = np.array([-k, k, 0.5 * k])
        seen.append(tuple(np.array(x) for x in m(k * dt, p, p0, v, v0)))
    for k, (pm, p0m, vm, v0m) in enumerate(seen):
        j = max(0, k - 3)  # the first state until the buffer has filled
        np.testing.assert_array_equal(pm, np.full((6, 3), float(j)))
        np.testing.assert_array_equal(p0m, [j, -j, 2 * j])
        np.testing.assert_array_equal(vm, np.full((6, 3), 10.0 + j))
        np.testing.assert_array_equal(v0m, [-j, j, 0.5 * j])


def test_measurement_noise_has_the_requested_standard_deviation_on_positions_only(hexagon):
    sigma, calls = 0.05, 500
    sc = dataclasses.replace(hexagon, faults=FaultSpec(position_noise=sigma))
    m = _Measurement(sc, 0.01)
    p = np.arange(18.0).reshape(6, 3)
    p0 = np.array([1.0, 2.0, 3.0])
    v = np.ones((6, 3))
    v0 = np.array([0.5, 0.0, -0.5])
    errs = []
    for _ in range(calls):
        pm, p0m, vm, v0m = m(0.0, p, p0, v, v0)
        errs.append(np.concatenate([(pm - p).ravel(), p0m - p0]))
        np.testing.assert_array_equal(vm, v)
        np.testing.assert_array_equal(v0m, v0)
    e = np.concatenate(errs)  # 500 * 21 = 10500 samples
    n = e.size
    # standard error of a Gaussian sample std is sigma / sqrt(2 (n - 1)); of the mean sigma / sqrt(n): 5 of each
    assert e.std(ddof=1) == pytest.approx(sigma, abs=5 * sigma / math.sqrt(2 * (n - 1)))
    assert abs(e.mean()) <= 5 * sigma / math.sqrt(n)


# ============================================================================ 8. feasibility
def test_reach_distance_accelerates_then_cruises_and_is_continuous_at_the_switch():
    v, a = 4.0, 2.0  # t_acc = 2 s
    t = np.array([0.0, 1.0, 2.0, 3.0, 5.0])
    # 0.5 a t^2 for t < 2: 0, 1; then v (t - v / (2 a)) = 4 (t - 1): 4, 8, 16
    np.testing.assert_allclose(reach_distance(t, v, a), [0.0, 1.0, 4.0, 8.0, 16.0], rtol=ROUND, atol=0)
    t_acc = v / a
    below = reach_distance(np.nextafter(t_acc, 0.0), v, a)
    # both branches give v^2 / (2 a) = 4 at t_acc; one ulp of t moves 0.5 a t^2 by ~a t ulp ~ 1e-15
    assert below == pytest.approx(v * v / (2 * a), abs=ROUND)
    assert reach_distance(t_acc, v, a) == pytest.approx(v * v / (2 * a), abs=ROUND)


@pytest.mark.parametrize("start", [[10.0, 0.0, 0.0], [6.0, 8.0, 0.0], [0.0, 0.0, 10.0]])
def test_a_follower_at_rest_ten_metres_from_a_static_slot_arrives_at_two_and_a_half_seconds(start):
    def still(t):
        return np.zeros((np.size(t), 3))

    kw = dict(follower_positions=np.array([start]), offsets=np.zeros((1, 3)), leader_path=still,
              speed_max=5.0, vspeed_max=5.0, accel_max=5.0, horizon=5.0)
    f = check_feasibility(tp=3.0, **kw)
    # accelerate 1 s (2.5 m), cruise 7.5 m at 5 m/s: 10 / 5 + 5 / (2 * 5) = 2.5 s; the search grid
    # is 1 ms, so the first grid time with reach >= 10 m is within one step of 2.5 s
    assert f.per_follower[0] == pytest.approx(2.5, abs=1e-3 + 1e-9)
    assert f.min_tp == f.per_follower[0] and f.feasible
    assert not check_feasibility(tp=2.0, **kw).feasible


def test_a_follower_already_at_its_slot_arrives_at_time_zero():
    f = check_feasibility(tp=1.0, follower_positions=np.array([[1.0, 2.0, 3.0]]), offsets=np.array([[1.0, 2.0, 3.0]]),
                          leader_path=lambda t: np.zeros((np.size(t), 3)), speed_max=5.0, vspeed_max=5.0,
                          accel_max=5.0, horizon=2.0)
    assert f.per_follower == (0.0,) and f.feasible


# ============================================================================ 9. Sinusoid
@pytest.fixture
def sinusoid():
    return Sinusoid(offset=np.array([0.5, 1.0, 0.0]), cos=np.array([1.5, 2.0, 1.0]),
                    sin=np.array([7.0, 3.0, 1.0]), omega=np.array([0.0, 2.0, 4.0]))


def test_sinusoid_integral_matches_the_hand_value_including_a_zero_frequency_axis(sinusoid):
    t = math.pi / 4  # omega t = 0, pi/2, pi
    # axis 0 (omega = 0): 0.5 t + 1.5 t (cos(0) = 1), the sin term is 0: 2 t
    # axis 1: t + 2 sin(pi/2) / 2 + 3 (1 - cos(pi/2)) / 2 = t + 2.5
    # axis 2: sin(pi) / 4 + (1 - cos(pi)) / 4 = 0.5
    np.testing.assert_allclose(sinusoid.integral(t), [2 * t, t + 2.5, 0.5], rtol=ROUND, atol=ROUND)
    np.testing.assert_array_equal(sinusoid.integral(0.0), [0.0, 0.0, 0.0])


def test_sinusoid_integral_matches_the_closed_form_over_an_array_of_times(sinusoid):
    t = np.linspace(0.0, 7.0, 29)
    w = np.array([2.0, 4.0])
    ref = np.column_stack([
        2.0 * t,
        1.0 * t + 2.0 * np.sin(w[0] * t) / w[0] + 3.0 * (1 - np.cos(w[0] * t)) / w[0],
        np.sin(w[1] * t) / w[1] + (1 - np.cos(w[1] * t)) / w[1],
    ])
    got = sinusoid.integral(t)
    assert got.shape == (29, 3)
    np.testing.assert_allclose(got, ref, rtol=ROUND, atol=ROUND)


def test_sinusoid_derivative_matches_the_hand_value_and_is_zero_on_a_zero_frequency_axis(sinusoid):
    t = math.pi / 4
    # omega (sin cos(omega t) - cos sin(omega t)): axis 0: 0; axis 1: 2 (0 - 2) = -4; axis 2: 4 (-1 - 0) = -4
    np.testing.assert_allclose(sinusoid.derivative(t), [0.0, -4.0, -4.0], rtol=ROUND, atol=ROUND)
    ts = np.linspace(0.0, 3.0, 7)
    d = sinusoid.derivative(ts)
    assert d.shape == (7, 3)
    np.testing.assert_array_equal(d[:, 0], 0.0)
    np.testing.assert_allclose(d[:, 2], 4.0 * (np.cos(4.0 * ts) - np.sin(4.0 * ts)), rtol=ROUND, atol=ROUND)


def test_the_runs_energy_is_the_mean_over_followers_of_the_integral_of_the_squared_command():
    # energy = (1/N) sum_i int |u_i|^2 dt, summed over the law's steps (zero-order hold):
    # a law that commands u_i = (i, 2) [m/s] to follower i = 1..6 for 0.01 s gives
    # (1/6) sum_i (i^2 + 4) * 0.01 = (91/6 + 4) * 0.01 m^2/s, to the rounding of 1000 sums
    import ptf_mujoco as ptf

    sc = ptf.load_scenario("paper_example1_case1", duration=0.01)

    class Constant:
        topology = sc.topology

        def __call__(self, t, p_bar, p0):
            return np.column_stack([np.arange(1.0, 7.0), np.full(6, 2.0)])

    r = ptf.fly(sc, Constant())
    assert r.summary["energy"] == pytest.approx((91.0 / 6.0 + 4.0) * 0.01, rel=1e-12)

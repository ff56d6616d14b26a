import numpy as np
import pytest
from ptf_controllers.design import (
    DesignError,
    alpha_roots,
    design_ptf,
    gamma_max,
    gamma_of_alpha,
)


def test_example1_design_matches_hand_computation(paper_topology):
    d = design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, alpha=1.5)
    # epsilon = ||Z L||_inf d_max + ||Z B||_inf u0_max = 14 * 0.5 + (10/3) * 2 (rows 2 and 3 of Z L, Z B)
    assert d.epsilon == pytest.approx(7 + 20 / 3, rel=1e-12)
    assert d.zeta_max == pytest.approx(7.0, rel=1e-12)
    gamma = gamma_of_alpha(1.5, 6, 7.0)
    c = (4 + 2 * d.epsilon * gamma * 2.0) / (d.lambda_ * gamma * 2.0)
    assert d.gamma == pytest.approx(gamma, rel=1e-12)
    assert d.c == pytest.approx(c, rel=1e-12)
    assert d.lambda_ == pytest.approx(d.lambda_min_H_bar / 2, rel=1e-12)
    assert d.phi > 0


@pytest.mark.parametrize("gamma", [0.007, 0.008, 0.010])
def test_both_alpha_roots_satisfy_eq19(paper_topology, gamma):
    d = design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, gamma=gamma)
    assert len(d.alpha) == 2 and 1 < d.alpha[0] < d.alpha_at_gamma_max < d.alpha[1]
    for a in d.alpha:
        # brentq's xtol on alpha is 1e-12; eq. 19's slope is O(1e-2) here, so gamma to 1e-12
        assert gamma_of_alpha(a, 6, d.zeta_max) == pytest.approx(gamma, abs=1e-12)


@pytest.mark.parametrize("tp", [0.5, 2.0, 5.0, 37.0])
def test_corollary1_fixed_time_bound_equals_tp(paper_topology, tp):
    for kw in ({"alpha": 1.5}, {"gamma": 0.009}):
        d = design_ptf(paper_topology, tp=tp, d_max=0.5, u0_max=2.0, **kw)
        # the bound is algebraically T_p; only rounding remains
        assert d.fixed_time_bound == pytest.approx(tp, rel=1e-12)


def test_smaller_gamma_gives_larger_gain(paper_topology):
    # Remark 7: c falls as gamma grows
    cs = [design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, gamma=g).c for g in (0.007, 0.008, 0.010)]
    assert cs[0] > cs[1] > cs[2]


def test_gamma_max_is_the_peak_of_eq19(paper_topology):
    g_max, a_peak = gamma_max(6, 7.0)
    a = np.linspace(1.0001, 20, 20000)
    g = gamma_of_alpha(a, 6, 7.0)
    # grid spacing 1e-3 in alpha near a flat maximum: error O(1e-6) relative
    assert g_max == pytest.approx(g.max(), rel=1e-5)
    assert a_peak == pytest.approx(a[np.argmax(g)], abs=2e-3)
    assert alpha_roots(g_max, 6, 7.0) == [a_peak]


def test_gamma_out_of_range_names_the_feasible_range(paper_topology):
    with pytest.raises(DesignError, match=r"valid: 0 < gamma <= 0\.01172"):
        design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, gamma=0.02)
    with pytest.raises(DesignError, match=r"valid: 0 < gamma"):
        design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, gamma=-0.1)


@pytest.mark.parametrize("tp", [0.0, -1.0, float("inf")])
def test_non_positive_tp_is_rejected(paper_topology, tp):
    with pytest.raises(DesignError, match="tp"):
        design_ptf(paper_topology, tp=tp, d_max=0.5, u0_max=2.0, alpha=1.5)


def test_alpha_at_most_one_is_rejected(paper_topology):
    with pytest.raises(DesignError, match="1 < alpha"):
        design_ptf(paper_topology, tp=2.0, d_max=0.5, u0_max=2.0, alpha=1.0)

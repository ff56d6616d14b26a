"""ConeFilter (ptf_controllers.safety_cone): the collision-cone barrier through a first-order lag.

References that do not come from the filter: the cone's geometry (a pair on parallel tracks
2 D apart has its relative velocity outside every cone), the barrier's rate along the lag model
by finite differences, the halves' algebra, a flight through the exact discretisation of the
lag at 100 Hz, and the speed set's definition.
"""

import math

import numpy as np
import pytest

from ptf_controllers.safety_cone import ConeFilter

D = 1.0
TAU = 1.0 / 7.4  # s: the X2's velocity loop, omega_v = 7.4 rad/s (docs/safety.md)
DT = 0.01  # s: the law period
FAR = np.array([0.0, 0.0, -100.0])  # a leader out of the sensing range


def _cone_h(rho, om):
    """The C3BF barrier, written from its definition (module docstring), not from the filter."""
    sig = math.sqrt(rho @ rho - D**2)
    return rho @ om + math.sqrt(om @ om) * sig


def _lag_step(p, v, u, dt=DT):
    """Exact step of p' = v, v' = (u - v) / tau with u held."""
    a = math.exp(-dt / TAU)
    return p + u * dt + (v - u) * TAU * (1.0 - a), u + (v - u) * a


def test_parallel_tracks_at_two_d_are_never_modified():
    # relative velocity along x, offset 2 D along y: the line misses the ball of radius D by
    # 2 D at every instant, so -omega is outside the cone (h > 0) from any position on the tracks
    filt = ConeFilter(D, tau=TAU, kappa_cone=7.4, kappa=3.0)
    v = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    for x in np.linspace(-4.0, 4.0, 81):
        p = np.array([FAR, [x, 0.0, 0.0], [-x, 2.0 * D, 0.0]])
        u = filt(p, v, np.zeros(3), v=v)
        assert not filt.report.modified.any(), x
        assert np.array_equal(u, v)


@pytest.mark.parametrize("kappa_c", [3.7, 7.4, 14.8])
def test_head_on_pair_is_modified_and_keeps_its_distance(kappa_c):
    # two followers 12 m apart flying at each other at 4 m/s each, y offset 0.1 m (nearly head-on),
    # commands at 100 Hz through the exact lag. Allowance: the rows hold at the samples (A1); between
    # two samples the relative path leaves the straight line of the sample's relative velocity by at
    # most a dt^2 / 2, a = |u_i - u_j - w| / tau <= (12 + 12) / tau = 178 m/s^2 (speed set 6 m/s
    # each, relative speed at most 12 m/s), i.e. 8.9 mm; once for the bend of the path within a
    # period and once for the miss of the line of a sample that a previous period's bend left just
    # inside the cone: 2 x 8.9 mm = 0.018 m.
    allowance = 2 * 0.5 * (24.0 / TAU) * DT**2
    filt = ConeFilter(D, tau=TAU, kappa_cone=kappa_c, kappa=3.0)
    v_nom = np.array([[4.0, 0.0, 0.0], [-4.0, 0.0, 0.0]])
    p = np.array([[-6.0, 0.05, 0.0], [6.0, -0.05, 0.0]])
    v = v_nom.copy()
    dmin, modified = np.inf, 0
    for _ in range(500):
        u = filt(np.vstack([FAR, p]), v_nom, np.zeros(3), v=v)
        modified += int(filt.report.modified.any())
        p, v = _lag_step(p, v, u)
        dmin = min(dmin, float(np.linalg.norm(p[0] - p[1])))
    assert modified > 0
    assert dmin >= D - allowance, dmin
    assert p[0, 0] > p[1, 0] + D  # they passed each other


def _random_state(rng, n=4):
    p = np.vstack([rng.uniform(-3, 3, 3), rng.uniform(-3, 3, (n, 3))])
    v = rng.uniform(-3, 3, (n, 3))
    return p, v, rng.uniform(-1, 1, 3), rng.uniform(-4, 4, (n, 3)), rng.uniform(-2, 2, (n, 3))


def test_halves_add_up_to_the_pairs_row():
    rng = np.random.default_rng(4)
    filt = ConeFilter(D, tau=TAU, kappa_cone=7.4, kappa=3.0, vertical_scale=1.5, sensing_range=50.0, min_speed=0.05)
    s = np.array([1.0, 1.0, 1.5])
    checked = 0
    for _ in range(200):
        p, v, v0, _, anchor = _random_state(rng)
        for anch in (None, anchor):
            normal, lb, cone, _, _ = filt.rows(p, v0, v, anch)
            for i in range(v.shape[0]):
                for j in range(v.shape[0]):
                    if i == j or not cone[i, j + 1]:
                        continue
                    # the pair's row from the formulas: c . (u_i - u_j) >= beta
                    rho, w = s * (p[i + 1] - p[j + 1]), v[i] - v[j]
                    om = s * w
                    sig, on = math.sqrt(rho @ rho - D**2), math.sqrt(om @ om)
                    c = s * (rho + sig * om / on)
                    beta = c @ w - TAU * (on**2 + on * (rho @ om) / sig + 7.4 * _cone_h(rho, om))
                    np.testing.assert_allclose(normal[i, j + 1], c, rtol=1e-12, atol=1e-12)
                    np.testing.assert_allclose(normal[j, i + 1], -c, rtol=1e-12, atol=1e-12)
                    # halves n_ij . u_i >= lb_ij and n_ji . u_j >= lb_ji add up to c . (u_i - u_j) >= beta
                    assert lb[i, j + 1] + lb[j, i + 1] == pytest.approx(beta, rel=1e-10, abs=1e-10)
                    checked += 1
                # the leader's row is whole, at u_0 = v0: c . (u_i - v0) >= beta
                if cone[i, 0]:
                    rho, w = s * (p[i + 1] - p[0]), v[i] - v0
                    om = s * w
                    sig, on = math.sqrt(rho @ rho - D**2), math.sqrt(om @ om)
                    c = s * (rho + sig * om / on)
                    beta = c @ w - TAU * (on**2 + on * (rho @ om) / sig + 7.4 * _cone_h(rho, om))
                    assert lb[i, 0] == pytest.approx(beta + c @ v0, rel=1e-10, abs=1e-10)
    assert checked > 100


def test_row_is_the_barrier_rate_along_the_lag():
    # the row's margin c . (u_i - u_j) - beta equals tau (dh/dt + kappa_c h) along the lag model,
    # dh/dt by central differences of h on the exact lag (error O(eps^2): tolerance 1e-5 relative)
    rng = np.random.default_rng(7)
    kc = 5.0
    filt = ConeFilter(D, tau=TAU, kappa_cone=kc, kappa=3.0, sensing_range=50.0, min_speed=0.05)
    eps = 1e-5
    for _ in range(100):
        p, v, v0, u, _ = _random_state(rng, n=2)
        normal, lb, cone, _, _ = filt.rows(p, v0, v)
        if not cone[0, 2]:
            continue
        hs = []
        for e in (-eps, eps):
            q, w = _lag_step(p[1:], v, u, dt=e)
            hs.append(_cone_h(q[0] - q[1], w[0] - w[1]))
        dh = (hs[1] - hs[0]) / (2 * eps)
        h = _cone_h(p[1] - p[2], v[0] - v[1])
        margin = normal[0, 2] @ u[0] - lb[0, 2] + normal[1, 1] @ u[1] - lb[1, 1]
        assert margin == pytest.approx(TAU * (dh + kc * h), rel=1e-5, abs=1e-6)


def test_rows_and_speed_set_hold_at_the_output():
    rng = np.random.default_rng(11)
    filt = ConeFilter(D, tau=TAU, kappa_cone=7.4, kappa=3.0, sensing_range=50.0)
    hit = 0
    for _ in range(300):
        p, v, v0, v_nom, anchor = _random_state(rng)
        anch = anchor if rng.random() < 0.5 else None
        u = filt(p, v_nom, v0, anch, v=v)
        # speed set: the polygon is inside the disc (tolerance: DAQP's 1e-9 m/s on unit rows)
        assert (np.hypot(u[:, 0], u[:, 1]) <= 6.0 + 1e-7).all()
        assert (np.abs(u[:, 2]) <= 3.0 + 1e-7).all()
        normal, lb, _, _, _ = filt.rows(p, v0, v, anch)
        nrm = np.linalg.norm(normal, axis=-1)
        margin = np.einsum("ijk,ik->ij", normal, u) - lb
        for i in range(u.shape[0]):
            if filt.report.modified[i] and filt.report.n_infeasible == 0:
                ok = nrm[i] > 0
                assert (margin[i][ok] >= -1e-7 * nrm[i][ok]).all()  # DAQP's tolerance on unit rows
                hit += 1
            elif not filt.report.modified[i]:
                assert np.array_equal(u[i], v_nom[i])
    assert hit > 50


def test_needs_measured_velocities():
    with pytest.raises(ValueError, match="measured velocities"):
        ConeFilter()(np.zeros((2, 3)), np.zeros((1, 3)), np.zeros(3))

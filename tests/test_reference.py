"""The two-layer realisation: reference states under the PTF law, braking-limited tracking.

No MuJoCo here: the reference layer is checked against Theorem 1 (its states are the
paper's single integrators), against the linearised lag formula that sets its boundary
layer, and its compiled twin against the numpy code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PAPER_B, PAPER_L
from ptf_controllers.design import design_ptf
from ptf_controllers.graph import Topology
from ptf_controllers.ptf import PTFLaw
from ptf_controllers.reference import ReferenceTracking, braking_gain


def _graphs() -> dict[str, Topology]:
    chain = np.zeros((6, 6))
    ring = np.zeros((6, 6))
    path = np.zeros((6, 6))
    for i in range(6):
        ring[i, i] = 2.0
        ring[i, (i - 1) % 6] = ring[i, (i + 1) % 6] = -1.0
    for i in range(1, 6):
        chain[i, i - 1], chain[i, i] = -1.0, 1.0
    for i in range(5):
        path[i, i] += 1.0
        path[i + 1, i + 1] += 1.0
        path[i, i + 1] = path[i + 1, i] = -1.0
    return {
        "base": Topology.from_laplacian(PAPER_L, PAPER_B),
        "chain": Topology.from_laplacian(chain, [1, 0, 0, 0, 0, 0]),
        "ring": Topology.from_laplacian(ring, [1] * 6),
        "path": Topology.from_laplacian(path, [1, 0, 0, 0, 0, 0]),
    }


GRAPHS = _graphs()


def _layer(topo: Topology, *, tr: float, band: float, u0: float, kernel=None, dt: float = 0.01):
    d = design_ptf(topo, tp=tr, d_max=0.0, u0_max=u0, alpha=1.5)
    g = float(np.linalg.solve(topo.H, np.ones(topo.n_followers)).max())
    phi = d.c * band / (g * u0)
    law = PTFLaw(topo, c=d.c, alpha=1.5, sign="tanh", boundary_layer=phi)
    h_max = min(dt, phi / (d.c * float(np.diag(topo.H).max())))
    return ReferenceTracking(law, topo, h_max=h_max, track_gain=3.7, brake_accel=3.4, kernel=kernel), d, phi, g


# ------------------------------------------------------------------ braking-limited tracking
def test_braking_gain_is_linear_near_zero_and_continuous_with_slope_k_at_the_joint():
    k, a = 3.7, 3.4
    e_lin = a / k**2
    e = np.array([[0.5 * e_lin, 0.0, 0.0], [e_lin, 0.0, 0.0], [e_lin * (1 + 1e-7), 0.0, 0.0]])
    f = braking_gain(e, k, a)[:, 0]
    assert f[0] == pytest.approx(k * 0.5 * e_lin, rel=1e-12)
    assert f[1] == pytest.approx(a / k, rel=1e-12)  # k e_lin = a / k
    # slope just beyond the joint equals k (to the finite-difference step)
    assert (f[2] - f[1]) / (e_lin * 1e-7) == pytest.approx(k, rel=1e-5)


def test_braking_gain_beyond_the_joint_is_the_speed_that_stops_at_the_reference():
    # v = sqrt(2 a (|e| - e_lin/2)): braking at a from v covers v^2 / (2 a) = |e| - e_lin / 2,
    # which leaves the remaining e_lin / 2 to the linear zone (exact algebra)
    k, a = 3.7, 3.4
    e = np.array([[3.0, 4.0, 0.0]])  # |e| = 5 m
    v = braking_gain(e, k, a)
    speed = float(np.linalg.norm(v))
    assert speed**2 / (2 * a) == pytest.approx(5.0 - 0.5 * a / k**2, rel=1e-12)
    assert np.allclose(np.cross(v[0], e[0]), 0.0)  # parallel to the error
    assert np.all(braking_gain(np.zeros((2, 3)), k, a) == 0.0)


# ------------------------------------------------------------------ reference layer = Theorem 1
@pytest.mark.parametrize("name", sorted(GRAPHS))
def test_reference_states_reach_the_formation_by_their_prescribed_time(name):
    """Theorem 1 on the references: max_i |r_i - p_0| <= the layer's band by T_r, from 8 m away.

    The band is the lag a tanh law keeps behind a leader at u0 (next test); with exact
    sgn it would be zero. Tolerance: 2 x band, since the leader here accelerates.
    """
    topo = GRAPHS[name]
    tr, band, u0 = 2.5, 0.01, 2.0
    ref, d, phi, g = _layer(topo, tr=tr, band=band, u0=u0)
    rng = np.random.default_rng(7)
    ref.reset(rng.uniform(-8.0, 8.0, (6, 3)))
    dt = 0.01
    for k in range(int(round(tr / dt))):
        t = k * dt
        p0 = np.array([0.8 * t + math.sin(0.8 * t) / 0.8, math.sin(2 * t) / 2, 0.0])  # |v0|_inf <= 1.8 < u0
        ref.advance(t, dt, p0)
    p0 = np.array([0.8 * tr + math.sin(0.8 * tr) / 0.8, math.sin(2 * tr) / 2, 0.0])
    assert ref.reference_error(p0).max() <= 2 * band * math.sqrt(3)
    assert d.phi > 0  # Theorem 1's condition holds for the designed gains


def test_reference_lag_behind_a_constant_velocity_leader_matches_the_linearised_formula():
    """In the tanh layer the law is -(c/phi) delta: a leader at constant v0 leaves
    r - p0 = -(phi/c) H^-1 1 v0 per axis (steady state of the linear system). Tolerance: the
    leader is held over each 1 ms interval, which moves the comparison by at most
    |v0| dt = 1 mm, plus 1 % for the tanh's cubic term (delta/phi ~ 0.05 here)."""
    topo = GRAPHS["path"]
    ref, d, phi, g = _layer(topo, tr=2.5, band=0.02, u0=2.0)
    v0 = np.array([1.0, 0.0, 0.0])
    ref.reset(np.zeros((6, 3)))
    dt = 0.001  # a short hold so the staircase leader adds little
    for k in range(6000):
        ref.advance(k * dt, dt, v0 * (k * dt))
    lag = ref.r - v0 * (6000 * dt)
    expect = -(phi / d.c) * np.linalg.solve(topo.H, np.ones(6))
    assert np.abs(lag[:, 0] - expect).max() <= 1.0 * dt + 0.01 * np.abs(expect).max()
    assert np.abs(lag[:, 1:]).max() < 1e-12  # no motion, no lag, in the other axes


def test_compiled_reference_step_equals_the_numpy_code():
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import advance_ptf_tanh

    for name in ("base", "path"):
        topo = GRAPHS[name]
        a, *_ = _layer(topo, tr=2.5, band=0.01, u0=2.0)
        b, *_ = _layer(topo, tr=2.5, band=0.01, u0=2.0, kernel=advance_ptf_tanh)
        start = np.random.default_rng(3).uniform(-6.0, 6.0, (6, 3))
        a.reset(start)
        b.reset(start)
        for k in range(150):
            p0 = np.array([0.01 * k, 0.0, 3.0])
            wa = a(k * 0.01, 0.01, start, p0)
            wb = b(k * 0.01, 0.01, start, p0)
            # same expressions; H @ r is summed by BLAS in numpy and left to right here
            assert np.allclose(wa, wb, rtol=1e-9, atol=1e-9)
        assert a.substeps == b.substeps


def test_leader_tracker_follows_a_constant_velocity_without_lag_and_cuts_noise():
    """The alpha-beta tracker is a type-2 loop: zero steady-state error for a ramp; with
    poles at -omega_f its position noise is sqrt((2a^2 + 2b - 3ab) / (a (4 - 2a - b))) of the
    measurement's (Kalata's alpha-beta variance ratio), 0.36 at omega_f dt = 0.148."""
    topo = GRAPHS["base"]
    ref, *_ = _layer(topo, tr=2.5, band=0.01, u0=2.0)
    ref.leader_bandwidth = 14.8
    dt = 0.01
    ref.reset(np.zeros((6, 3)))
    v0 = np.array([1.5, -0.5, 0.2])
    for k in range(400):
        est = ref.leader_estimate(dt, v0 * k * dt)
    assert np.allclose(est, v0 * 399 * dt, atol=1e-9)
    rng = np.random.default_rng(1)
    ref.reset(np.zeros((6, 3)))
    err = []
    for k in range(20000):
        est = ref.leader_estimate(dt, rng.normal(0.0, 0.02, 3))
        if k > 200:
            err.append(est)
    a, b = 2 * 0.148, 0.148**2
    ratio = math.sqrt((2 * a * a + 2 * b - 3 * a * b) / (a * (4 - 2 * a - b)))
    # 5 %: the standard error of a standard deviation from ~60000 correlated samples
    assert np.std(err) == pytest.approx(0.02 * ratio, rel=0.05)

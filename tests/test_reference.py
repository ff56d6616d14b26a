"""The two-layer realisation: reference states under the PTF law, braking-limited tracking.

No MuJoCo here: the reference layer is checked against Theorem 1 (its states are the
paper's single integrators), against the linearised lag formula that sets its boundary
layer, and its compiled twin, for every law it compiles, against the numpy code (to
rounding) and against its own earlier, plain form (to the bit).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PAPER_B, PAPER_L
from ptf_controllers.baselines import FixedTimeLaw, LinearConsensusLaw, TVPrescribedLaw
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


# ------------------------------------------------------------------ compiled twins
# The compiled reference layer (reference_kernel) runs the numpy code's float operations
# in the same order, with two exceptions: numpy sums H @ r in BLAS (its own order, fused
# multiply-adds) where the kernel sums left to right, and numpy's vectorised pow and tanh
# may differ from the C library's (which the kernel calls) by an ulp or two. Each substep
# therefore differs by rounding only. Bound, per substep, with S the largest |r|, |p0|:
#  - delta_i: |d delta_i| <= N eps (sum_j |H_ij| |r_j| + b_i |p0|) <= 2 N eps H_ii S, and the
#    step scales it by h s_i <= 1 / max_i H_ii: at most 2 N eps S in r;
#  - u: an ulp or two of pow and tanh, and the step h (whose slope bound moved with delta),
#    each a few eps of |h u| <= h s |delta| <= 2 S: 16 eps S in all, generously;
#  - an earlier difference is not amplified: I - h S H is a non-expansion in the inf-norm
#    for the step the substep rule picks.
# So after K substeps the references differ by at most K (2 N + 16) eps S. The substep
# counts are equal: a count changes only where a remainder dt - s lands within rounding
# of dt 1e-12, the loop's end test.
EPS = float(np.finfo(float).eps)


def _tolerance(substeps: int, n_followers: int, scale: float) -> float:
    """The bound above on max |r_numpy - r_compiled| [m] after ``substeps`` substeps."""
    return substeps * (2 * n_followers + 16) * EPS * scale


def _random_topology(rng: np.random.Generator, n: int) -> Topology:
    """A weighted digraph on n followers with a directed spanning tree rooted at the leader.

    Followers join in a random order, each receiving from the leader or from one who
    joined before it (the tree); a quarter of the other links are added on top.
    """
    return Topology(*_random_links(rng, n, 0.25))


def _random_links(rng: np.random.Generator, n: int, density: float) -> tuple[np.ndarray, np.ndarray]:
    """Adjacency a (n, n) and leader links b (n,) of a random weighted digraph with a spanning tree.

    Followers join in a random order, each receiving from the leader or from one who joined
    before it; ``density`` is the chance of each further link (0: the tree, 1: complete).
    """
    order = rng.permutation(n)
    a = np.zeros((n, n))
    b = np.zeros(n)
    b[order[0]] = rng.uniform(0.5, 2.0)
    for k in range(1, n):
        parent = int(rng.integers(-1, k))  # -1: the leader
        if parent < 0:
            b[order[k]] = rng.uniform(0.5, 2.0)
        else:
            a[order[k], order[parent]] = rng.uniform(0.5, 2.0)
    extra = rng.random((n, n)) < density
    np.fill_diagonal(extra, False)
    a[extra] = rng.uniform(0.2, 2.0, int(extra.sum()))
    return a, b


def _compilable_laws(topo: Topology, dt: float) -> dict:
    """Every law the kernel has a code for, with the numpy special cases of pow covered."""
    return {
        "ptf_alpha_1.5": PTFLaw(topo, c=6.0, alpha=1.5, sign="tanh", boundary_layer=0.04),  # |d|^0.5: sqrt
        "ptf_alpha_1.8": PTFLaw(topo, c=6.0, alpha=1.8, sign="tanh", boundary_layer=0.04),  # general pow
        "fixed_time": FixedTimeLaw(topo, sign="tanh", boundary_layer=0.05),  # the paper's gains
        # t_pre inside the run: the gain rises to its cap within it, then drops to zero
        "tv_prescribed": TVPrescribedLaw(topo, eta=8.0, t_pre=0.6, dt=dt),
        "linear": LinearConsensusLaw(topo, k=150.0),
    }


LAW_NAMES = sorted(_compilable_laws(GRAPHS["base"], 0.01))


@pytest.mark.parametrize("seed", [21, 22, 23])
@pytest.mark.parametrize("name", LAW_NAMES)
def test_compiled_reference_layer_equals_the_numpy_code_on_random_graphs(name, seed):
    """One law period at a time (leader tracker, references, tracking) through both backends."""
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import advance_law

    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 9))
    topo = _random_topology(rng, n)
    dt, h_max, k_track = 0.01, 0.004, 3.7  # h_max < dt: several substeps, remainders
    law = _compilable_laws(topo, dt)[name]
    kw = dict(h_max=h_max, track_gain=k_track, brake_accel=3.4, leader_bandwidth=14.8)
    ref_np = ReferenceTracking(law, topo, **kw)
    ref_jit = ReferenceTracking(law, topo, **kw, kernel=advance_law)
    start = rng.uniform(-8.0, 8.0, (n, 3))
    ref_np.reset(start)
    ref_jit.reset(start)
    p00, v0 = rng.uniform(-3.0, 3.0, 3), rng.uniform(-1.0, 1.0, 3)
    scale = float(np.abs(start).max())
    for k in range(100):
        t = k * dt
        p0 = p00 + v0 * t + rng.normal(0.0, 0.01, 3)  # a noisy leader, as measured
        p_bar = ref_np.r + rng.normal(0.0, 0.3, (n, 3))  # vehicles off their references
        cmd_np = ref_np(t, dt, p_bar, p0)
        cmd_jit = ref_jit(t, dt, p_bar, p0)
        scale = max(scale, float(np.abs(ref_np.r).max()), float(np.abs(p0).max()))
        tol = _tolerance(ref_np.substeps, n, scale)
        if k == 0:  # one interval
            assert np.abs(ref_jit.r - ref_np.r).max() <= tol
        # the command: the mean velocity 2 tol / dt, the tracking law's slope k times tol,
        # and a few eps of the tracking correction (norm, sqrt, division)
        assert np.abs(cmd_jit - cmd_np).max() <= 2 * tol / dt + k_track * tol + 8 * EPS * np.abs(cmd_np).max()
        assert ref_jit.substeps == ref_np.substeps
    assert np.abs(ref_jit.r - ref_np.r).max() <= _tolerance(ref_np.substeps, n, scale)  # many intervals
    assert ref_np.substeps >= 300  # at least ceil(dt / h_max) = 3 substeps per interval
    if name != "tv_prescribed":  # its capped slope, 1 / dt, never shortens a step below h_max
        assert ref_np.substeps > 300  # the slope bound shortened some: the step rule was exercised
    assert np.abs(ref_np.r - start).max() > 1.0  # and the references moved (metres)


def test_compiled_advance_uses_the_graph_of_the_law_it_is_given():
    """A dropped link changes the graph per interval: the kernel must take the law's, not the tracker's."""
    pytest.importorskip("numba")
    import copy

    from ptf_controllers.reference_kernel import advance_law

    topo = GRAPHS["base"]
    law = FixedTimeLaw(topo, sign="tanh", boundary_layer=0.05)
    dropped = copy.copy(law)
    dropped.topology = topo.without_link(2, 1)  # follower 2 no longer hears follower 1
    refs = [ReferenceTracking(law, topo, h_max=0.01, track_gain=3.7, brake_accel=3.4, kernel=kern)
            for kern in (None, advance_law, advance_law)]
    start = np.random.default_rng(4).uniform(-6.0, 6.0, (6, 3))
    for ref in refs:
        ref.reset(start)
    p0 = np.array([1.0, -2.0, 3.0])
    for k in range(50):
        refs[0].advance(k * 0.01, 0.01, p0, law=dropped)
        refs[1].advance(k * 0.01, 0.01, p0, law=dropped)
        refs[2].advance(k * 0.01, 0.01, p0)  # the full graph, for contrast
    tol = _tolerance(refs[0].substeps, 6, 8.0)  # |r|, |p0| stay within 6 m and 3 m
    assert np.abs(refs[1].r - refs[0].r).max() <= tol
    assert refs[1].substeps == refs[0].substeps
    # follower 2 receives nobody: its reference stays where it started; on the full graph it moves
    assert np.array_equal(refs[1].r[1], start[1])
    assert np.abs(refs[2].r[1] - start[1]).max() > 1.0


def test_advance_ptf_tanh_is_advance_law_with_the_ptf_code():
    """The wrapper runs the same compiled loop: identical bits, identical counts."""
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import LAW_PTF_TANH, advance_law, advance_ptf_tanh

    topo = GRAPHS["path"]
    c, alpha, phi = 4.0, 1.5, 0.02
    r1 = np.random.default_rng(9).uniform(-5.0, 5.0, (6, 3))
    r2 = r1.copy()
    p0 = np.array([0.5, 0.0, 2.0])
    n1 = advance_ptf_tanh(topo.H, topo.leader_links, r1, p0, c, alpha, phi, 0.01, 0.05)
    n2 = advance_law(LAW_PTF_TANH, topo.H, topo.leader_links, r2, p0, 0.0, np.array([c, alpha, phi]), 0.01, 0.05)
    assert n1 == n2 > 5  # the tanh layer's slope c / phi = 200 1/s forces steps < 5 ms
    assert np.array_equal(r1, r2)


def test_compiled_leader_tracker_equals_the_numpy_code_exactly():
    """Elementwise adds and products only, in the same order, and numba compiles without fused
    multiply-adds (no fast-math): the two trackers agree to the last bit, restarts included."""
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import leader_estimate_into

    topo = GRAPHS["base"]
    ref, *_ = _layer(topo, tr=2.5, band=0.01, u0=2.0)
    ref.leader_bandwidth = 14.8
    state = np.zeros(7)
    out = np.empty(3)
    rng = np.random.default_rng(2)
    v0 = np.array([1.5, -0.5, 0.2])
    for k in range(600):
        if k == 300:  # a reset: both start again at the next measurement, at rest
            ref.reset(np.zeros((6, 3)))
            state[:] = 0.0
        p0 = v0 * k * 0.01 + rng.normal(0.0, 0.02, 3)
        est = ref.leader_estimate(0.01, p0)
        leader_estimate_into(state, p0, 14.8, 0.01, out)
        assert np.array_equal(out, est), k
    assert np.array_equal(state[3:6], ref._v0_est)  # the velocity estimate too


def test_kernel_spec_names_the_compilable_laws_and_refuses_the_rest():
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import (
        LAW_FIXED_TIME,
        LAW_LINEAR,
        LAW_PTF_TANH,
        LAW_TV_PRESCRIBED,
        kernel_spec,
    )

    topo = GRAPHS["base"]
    kind, lp = kernel_spec(PTFLaw(topo, c=2.0, alpha=1.5, sign="tanh", boundary_layer=0.1))
    assert kind == LAW_PTF_TANH and lp.tolist() == [2.0, 1.5, 0.1]
    kind, lp = kernel_spec(FixedTimeLaw(topo, sign="tanh", boundary_layer=0.05))
    assert kind == LAW_FIXED_TIME and lp.tolist() == [4.0, 9.0, 1.5, 9.0, 8.0, 0.05]
    tv = TVPrescribedLaw(topo, eta=8.0, t_pre=3.5, dt=0.01)
    kind, lp = kernel_spec(tv)
    assert kind == LAW_TV_PRESCRIBED and lp.tolist() == [8.0, 3.5, tv.gain_cap]
    assert tv.gain_cap == 1.0 / (0.01 * 3.0)  # max_i H_ii = 3 on the paper's graph
    kind, lp = kernel_spec(LinearConsensusLaw(topo, k=2.5))
    assert kind == LAW_LINEAR and lp.tolist() == [2.5]

    class Stiffer(LinearConsensusLaw):  # a subclass may change the law: not compiled
        def __call__(self, t, p_bar, p0):
            return 2.0 * super().__call__(t, p_bar, p0)

    for law in (PTFLaw(topo, c=2.0, alpha=1.5), FixedTimeLaw(topo), Stiffer(topo)):
        assert kernel_spec(law) is None


@pytest.mark.parametrize("compiled", [False, True])
def test_an_unbounded_slope_is_an_error_not_an_endless_loop(compiled):
    """eq. 34 without a gain cap has slope bound inf: the step would be 0 s, so both backends refuse."""
    kernel = None
    if compiled:
        pytest.importorskip("numba")
        from ptf_controllers.reference_kernel import advance_law as kernel
    topo = GRAPHS["base"]
    law = TVPrescribedLaw(topo, eta=8.0, t_pre=3.5)
    ref = ReferenceTracking(law, topo, h_max=0.01, track_gain=3.7, brake_accel=3.4, kernel=kernel)
    ref.reset(np.zeros((6, 3)))
    with pytest.raises(ValueError, match="slope bound is infinite"):
        ref.advance(0.0, 0.01, np.ones(3))


# ------------------------------------------------------------------ compiled twin = its frozen form
# The compiled reference layer is pinned to the bit against the form it had before its substeps
# were specialised (every H_ij summed, one loop for all laws, tanh always called): a change of
# speed must not change a single result. _frozen_advance_law below is that form, kept here.
def _frozen_kernel():
    """The frozen kernel, compiled on first use (no on-disk cache: a test's own function)."""
    from numba import njit

    @njit(cache=False)
    def scalar_pow(x, y):
        if y == 0.5:
            return math.sqrt(x)
        if y == 2.0:
            return x * x
        if y == -1.0:
            return 1.0 / x
        return x ** y

    @njit(cache=False)
    def sign(x):
        return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)

    @njit(cache=False)
    def frozen_advance_law(kind, H, b, r, p0, t, lp, h_max, dt):
        n_f, n = r.shape
        dmax = 0.0
        for i in range(n_f):
            if H[i, i] > dmax:
                dmax = H[i, i]
        c = e_pow = e_slope = inv_phi = phi = 0.0
        a1 = b1 = g1 = ratio = ex_core = ex_high = core_gain = slope_base = slope_high = slope_layer = 0.0
        eta = t_pre = cap = 0.0
        if kind == 0:
            c, e_pow, phi = lp[0], lp[1], lp[2]
            e_slope = e_pow - 1.0
            inv_phi = 1.0 / phi
        elif kind == 1:
            ratio = lp[0] / lp[1]
            a1, b1, g1, phi = lp[2], lp[3], lp[4], lp[5]
            ex_core = 1.0 - ratio
            ex_high = 1.0 + ratio
            core_gain = phi ** (ex_core - 1.0)
            slope_base = a1 * phi ** -ratio
            slope_high = b1 * (1.0 + ratio)
            slope_layer = g1 / phi
        elif kind == 2:
            eta, t_pre, cap = lp[0], lp[1], lp[2]
        elif kind == 3:
            c = lp[0]
        else:
            raise ValueError("advance_law: unknown law code")
        delta = np.empty((n_f, n))
        s = 0.0
        count = 0
        while s < dt * (1.0 - 1e-12):
            d_top = 0.0
            for i in range(n_f):
                for a in range(n):
                    acc = 0.0
                    for j in range(n_f):
                        acc += H[i, j] * r[j, a]
                    d = acc - b[i] * p0[a]
                    delta[i, a] = d
                    if abs(d) > d_top or d != d:
                        d_top = abs(d)
            if kind == 2:
                steep = cap
            elif kind == 3:
                steep = c
            elif kind == 0:
                steep = c * (inv_phi + e_pow * scalar_pow(d_top, e_slope))
            else:
                steep = slope_base + slope_high * scalar_pow(d_top, ratio) + slope_layer
            steep *= dmax
            if steep == math.inf:
                raise ValueError("the law's slope bound is infinite: the reference layer needs a bounded slope")
            h = dt - s
            if h_max < h:
                h = h_max
            if steep > 0 and 1.0 / steep < h:
                h = 1.0 / steep
            if kind == 0:
                for i in range(n_f):
                    for a in range(n):
                        d = delta[i, a]
                        u = -c * (math.tanh(d / phi) + scalar_pow(abs(d), e_pow) * sign(d))
                        r[i, a] += h * u
            elif kind == 1:
                for i in range(n_f):
                    for a in range(n):
                        e = -delta[i, a]
                        ae = abs(e)
                        sg = sign(e)
                        core = e * core_gain if ae < phi else scalar_pow(ae, ex_core) * sg
                        u = a1 * core + b1 * (scalar_pow(ae, ex_high) * sg) + g1 * math.tanh(e / phi)
                        r[i, a] += h * u
            else:
                if kind == 3:
                    k = c
                else:
                    tt = t + s
                    if tt >= t_pre:
                        k = 0.0
                    else:
                        k = eta / (t_pre - tt)
                        if cap < k:
                            k = cap
                if k != 0.0:
                    for i in range(n_f):
                        for a in range(n):
                            r[i, a] += h * (-k * delta[i, a])
            s += h
            count += 1
        return count

    return frozen_advance_law


_FROZEN = []


def _frozen():
    if not _FROZEN:
        _FROZEN.append(_frozen_kernel())
    return _FROZEN[0]


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether a and b hold the same float64 bit patterns, NaNs aside: the same entries NaN.

    Bits, so that -0.0 differs from +0.0. A NaN's sign and payload are not results: LLVM
    keeps neither (it may turn -(k d) into (-k) d, flipping a NaN's sign), so the same
    source compiled in two places may give either NaN.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    nan = np.isnan(a)
    return bool(np.array_equal(nan, np.isnan(b)) and np.array_equal(a[~nan].view(np.int64), b[~nan].view(np.int64)))


def _random_h(rng: np.random.Generator, n: int, density: float) -> tuple[np.ndarray, np.ndarray]:
    """H = L + B and b of a random weighted digraph on n followers with a spanning tree.

    Followers join in a random order, each receiving from the leader or from one who joined
    before it; ``density`` is the chance of each further link (0: the tree, 1: complete).
    """
    a, b = _random_links(rng, n, density)
    return np.diag(a.sum(axis=1) + b) - a, b


def _law_specs(rng: np.random.Generator, h_max: float) -> list[tuple[str, int, np.ndarray]]:
    """Every law code, with each of _scalar_pow's exact forms reached (alpha - 1 = 0.5, 1, 2)."""
    from ptf_controllers.reference_kernel import LAW_FIXED_TIME, LAW_LINEAR, LAW_PTF_TANH, LAW_TV_PRESCRIBED

    phi = float(rng.uniform(0.02, 0.2))
    return [
        ("ptf_alpha_1.5", LAW_PTF_TANH, np.array([rng.uniform(1.0, 150.0), 1.5, phi])),
        ("ptf_alpha_2", LAW_PTF_TANH, np.array([rng.uniform(1.0, 20.0), 2.0, phi])),
        ("ptf_alpha_3", LAW_PTF_TANH, np.array([rng.uniform(0.5, 5.0), 3.0, phi])),
        ("ptf_alpha_1.8", LAW_PTF_TANH, np.array([rng.uniform(1.0, 50.0), 1.8, phi])),
        ("fixed_time", LAW_FIXED_TIME, np.array([4.0, 9.0, 1.5, 9.0, 8.0, phi])),
        ("fixed_time_1/3", LAW_FIXED_TIME, np.array([1.0, 3.0, 2.0, 3.0, 5.0, phi])),
        # t_pre within the run: the gain climbs to its cap, then drops to zero
        ("tv_prescribed", LAW_TV_PRESCRIBED, np.array([8.0, 0.25, 1.0 / (3.0 * h_max)])),
        ("linear", LAW_LINEAR, np.array([rng.uniform(1.0, 200.0)])),
    ]


@pytest.mark.parametrize("seed", range(8))
def test_compiled_reference_layer_is_bit_identical_to_its_frozen_form(seed):
    """Random graphs (trees to complete, 4-24 followers), n = 3 and 2, every law code, references
    from 0.01 m to 60 m off (the tanh saturated and not), 40 intervals each: the same bits of r
    after every interval and the same substep counts. No tolerance: the change must be exact."""
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import TANH_SATURATION, advance_law

    frozen = _frozen()
    rng = np.random.default_rng(100 + seed)
    saturated = unsaturated = 0
    for n_f, density in ((int(rng.integers(4, 9)), 0.0), (int(rng.integers(4, 25)), 0.15),
                         (int(rng.integers(12, 25)), 0.6), (int(rng.integers(4, 9)), 1.0)):
        H, b = _random_h(rng, n_f, density)
        for n in (3, 2):
            dt = 0.01
            h_max = float(rng.choice([0.00028, 0.001, 0.004, 0.01]))
            for name, kind, lp in _law_specs(rng, h_max):
                spread = float(rng.choice([0.01, 0.5, 8.0, 60.0]))
                p0 = rng.uniform(-5.0, 5.0, n)
                r_new = p0 + rng.uniform(-spread, spread, (n_f, n))
                r_old = r_new.copy()
                v0 = rng.uniform(-2.0, 2.0, n)
                for k in range(40):
                    t = k * dt
                    if kind in (0, 1):
                        x = np.abs(H @ r_old - b[:, None] * p0) / lp[-1]
                        saturated += int(np.sum(x >= TANH_SATURATION))
                        unsaturated += int(np.sum(x < TANH_SATURATION))
                    n_old = frozen(kind, H, b, r_old, p0, t, lp, h_max, dt)
                    n_new = advance_law(kind, H, b, r_new, p0, t, lp, h_max, dt)
                    assert n_new == n_old, (name, n_f, n, k)
                    assert _same_bits(r_new, r_old), (name, n_f, n, k)
                    p0 = p0 + v0 * dt + rng.normal(0.0, 0.01, n)
    assert saturated > 100 and unsaturated > 100  # both branches of the tanh were run


def test_compiled_reference_layer_is_bit_identical_where_zeros_and_non_finite_values_meet():
    """The edge cases of skipping H's zeros: references at exactly 0.0 and -0.0 (signed zeros
    survive), a follower nobody hears with H_jj = 0 (its column all zero), and references that
    are inf or NaN (0 * inf is NaN in the full sum): the frozen form's bits in every case, and
    NaN in the same entries."""
    pytest.importorskip("numba")
    from ptf_controllers.reference_kernel import advance_law

    frozen = _frozen()
    rng = np.random.default_rng(5)
    H, b = _random_h(rng, 6, 0.2)
    H_iso = H.copy()  # follower 5 receives nobody, and nobody hears it
    H_iso[5, :] = 0.0
    H_iso[:, 5] = 0.0
    b_iso = b.copy()
    b_iso[5] = 0.0
    H_rowonly = H_iso.copy()  # follower 5 hears follower 0, nobody hears 5, H_55 = 0
    H_rowonly[5, 0] = -1.0
    cases = []
    for HH, bb in ((H, b), (H_iso, b_iso), (H_rowonly, b_iso)):
        zeros = np.zeros((6, 3))
        zeros[::2] = -0.0
        cases.append((HH, bb, zeros, np.zeros(3)))
        cases.append((HH, bb, zeros, np.array([-0.0, 0.0, -0.0])))
        for bad in (math.inf, -math.inf, math.nan):
            for row in (0, 5):
                r = rng.uniform(-3.0, 3.0, (6, 3))
                r[row, 1] = bad
                cases.append((HH, bb, r, rng.uniform(-1.0, 1.0, 3)))
        p0 = np.array([1.0, math.inf, 0.0])
        cases.append((HH, bb, rng.uniform(-3.0, 3.0, (6, 3)), p0))
    laws = _law_specs(rng, 0.001)
    checked = 0
    for HH, bb, r, p0 in cases:
        for name, kind, lp in laws:
            r_old, r_new = r.copy(), r.copy()
            try:
                n_old = frozen(kind, HH, bb, r_old, p0, 0.0, lp, 0.001, 0.01)
            except ValueError as err:  # an infinite slope bound: both must refuse alike
                with pytest.raises(ValueError, match=str(err)):
                    advance_law(kind, HH, bb, r_new, p0, 0.0, lp, 0.001, 0.01)
                assert _same_bits(r_new, r_old)
                continue
            n_new = advance_law(kind, HH, bb, r_new, p0, 0.0, lp, 0.001, 0.01)
            assert n_new == n_old, name
            assert _same_bits(r_new, r_old), name
            checked += 1
    assert checked > 200


def test_compiled_tanh_is_exactly_one_from_the_saturation_threshold_on():
    """TANH_SATURATION is where the kernel stops calling tanh, so tanh must be exactly +-1.0 there
    and beyond: every double of the 2^22 from 22.0 up and of the 2^22 below -22.0 (doublewise at
    the threshold), 2^20 log-uniform samples over [22, 1e308] and inf; and the kernel's
    _tanh(x) is math.tanh(x) bit for bit on both sides of the threshold. tanh(19) < 1 shows the
    threshold is not far beyond where rounding makes tanh 1 (55 ln(2) / 2 = 19.06)."""
    pytest.importorskip("numba")
    from numba import njit
    from ptf_controllers.reference_kernel import TANH_SATURATION, _tanh

    @njit(cache=False)
    def count_not_one(start_bits, count, sign):
        bits = np.empty(1, dtype=np.int64)
        value = bits.view(np.float64)
        bad = 0
        for k in range(count):
            bits[0] = start_bits + k
            if math.tanh(sign * value[0]) != sign:
                bad += 1
        return bad

    @njit(cache=False)
    def mismatches(xs):
        bad = 0
        for x in xs:
            a = _tanh(x)
            b = math.tanh(x)
            if a != b or math.copysign(1.0, a) != math.copysign(1.0, b):
                bad += 1
        return bad

    start = int(np.array([TANH_SATURATION]).view(np.int64)[0])
    assert count_not_one(start, 1 << 22, 1.0) == 0
    assert count_not_one(start, 1 << 22, -1.0) == 0
    rng = np.random.default_rng(11)
    far = np.exp(rng.uniform(math.log(22.0), math.log(1e308), 1 << 20))
    assert mismatches(np.concatenate([far, -far, [math.inf, -math.inf]])) == 0
    assert math.tanh(19.0) < 1.0
    near = np.array([TANH_SATURATION]).view(np.int64)[0] + np.arange(-(1 << 18), 1 << 18)
    near = near.view(np.float64)
    small = rng.uniform(-30.0, 30.0, 1 << 18)
    xs = np.concatenate([near, -near, small, [0.0, -0.0, math.nan]])
    assert mismatches(xs[~np.isnan(xs)]) == 0
    assert math.isnan(_tanh(math.nan))

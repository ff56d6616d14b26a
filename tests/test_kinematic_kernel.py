"""The compiled kinematic flight (ptf_mujoco.flight.kinematic_kernel) against the Python loop of the runner.

The kernel does the numpy laws' float operations in their order: the local error is
summed over j in order with fused multiply-adds, as BLAS dgemm sums ``H @ p_bar`` (in
1-D numpy calls dgemv, which orders the sum otherwise: the same numbers only on graphs
whose rows are chains of exact products, as the paper's is), then the same elementwise
expressions, the same Euler step and the same energy sum. What differs: powers and tanh
come from the C library, while numpy's SIMD routines differ from it by one unit in the
last place (ulp) for a share of the arguments (here about 5 % for pow, 30 % for tanh).

So, at equal positions, a command differs from numpy's by a few ulp of itself (every
term of these laws has the sign of the command: no cancellation), plus in 1-D the sum
order's rounding of delta through the law's slope. The positions then differ by the
rounding those differences leave in the Euler sum: at most one position ulp per step
and run (``_position_tol``); the commands at the samples by the same few ulp plus the
positions' difference through the law's slope (``_command_tol``). On the paper's
examples the positions come out identical to the last bit.

A sgn law turns a rounding difference into a jump of 2 c dt if some delta_i comes
within that difference (~1e-15 m) of zero at a step; the command tolerance leaves no
room for such a jump, so the runs below also assert that none happened.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import SCENARIOS
from ptf_controllers.baselines import FixedTimeLaw
from ptf_controllers.graph import Topology
from ptf_controllers.ptf import PTFLaw

from ptf_mujoco.flight import kinematic_kernel
from ptf_mujoco.plant.kinematic import KinematicPlant
from ptf_mujoco.flight.runner import run_controller
from ptf_mujoco.scenario import ControllerSpec, FaultSpec, LinkDrop, Sinusoid, load_scenario

EPS = np.finfo(float).eps
#: A command's own rounding, in ulp of itself: one from pow and one from tanh in each of
#: at most three same-signed terms, and the final products (observed: at most 2).
U_ULPS = 8

# the kernel on, whatever the environment says (each test forces the Python loop itself)
pytestmark = pytest.mark.usefixtures("compiled_backend")


def _python(sc, spec, monkeypatch):
    """The runner's Python loop (the numpy reference), forced by ``PTF_MUJOCO_NO_JIT``."""
    with monkeypatch.context() as m:
        m.setenv("PTF_MUJOCO_NO_JIT", "1")
        assert kinematic_kernel.run_compiled(sc, spec) is None
        return run_controller(sc, spec)


def _compiled(sc, spec):
    run = kinematic_kernel.run_compiled(sc, spec)
    assert run is not None, spec.label
    return run


def _position_tol(sc, *runs) -> float:
    """One ulp of the largest position per Euler step, for each run (either may round)."""
    steps = int(round(sc.duration / sc.dt))
    pmax = max(np.abs(r.result.follower_pos).max() for r in runs)
    return 2.0 * steps * EPS * pmax


def _smooth_slope(law, delta: np.ndarray) -> np.ndarray:
    """|du_i / d delta_i| per entry [1/s] on the law's side of the sgn switch (sgn's own slope is 0 there).

    The law's ``slope`` bound where it is finite; for the sgn laws that of their other
    terms: c alpha |delta|^(alpha - 1) (eq. 13), a1 (1 - r) |e|^-r + b1 (1 + r) |e|^r (eq. 33).
    """
    s = law.slope(delta)
    if np.isfinite(s).all():
        return s
    d = np.abs(delta)
    if type(law) is PTFLaw:
        return law.c * law.alpha * d ** (law.alpha - 1.0)
    assert type(law) is FixedTimeLaw
    r = law.a / law.b
    with np.errstate(divide="ignore"):
        low = np.where(d > 0, law.a1 * (1.0 - r) * d ** -r, 0.0)
    return low + law.b1 * (1.0 + r) * d ** r


def _command_tol(sc, run, dp: np.ndarray) -> np.ndarray:
    """What the commands of ``run`` (K, N, n) may differ by from a run whose positions differ by dp (K,) [m/s].

    U_ULPS ulp of the command; and the local error's difference through the law's slope:
    sum_j |h_ij| dp from the positions, plus 2 (N + 1) eps times the sum of the terms'
    magnitudes (sum_j |h_ij| |p_bar_j| + b_i |p0|) for two orders of the sum.
    """
    law, r = run.flown.law, run.result
    H, b = law.topology.H, law.topology.leader_links
    p_bar = r.follower_pos - r.offsets[None]
    delta = np.einsum("ij,kja->kia", H, p_bar) - b[None, :, None] * r.leader_pos[:, None, :]
    size = np.einsum("ij,kja->kia", np.abs(H), np.abs(p_bar)) + b[None, :, None] * np.abs(r.leader_pos)[:, None, :]
    ddelta = np.abs(H).sum(axis=1)[None, :, None] * dp[:, None, None] + 2 * (sc.n_followers + 1) * EPS * size
    return U_ULPS * EPS * np.abs(r.u) + _smooth_slope(law, delta) * ddelta


def _assert_same_run(sc, a, b):
    """Run ``a`` (compiled) against ``b`` (Python loop): arrays, energy, metrics, summary."""
    ra, rb = a.result, b.result
    assert ra.controller == rb.controller and ra.extras == rb.extras == {}
    for name in ("t", "leader_pos", "leader_vel", "offsets"):  # the same numpy tables, taken at the same steps
        np.testing.assert_array_equal(getattr(ra, name), getattr(rb, name), err_msg=name)
    tol = _position_tol(sc, a, b)
    np.testing.assert_allclose(ra.follower_pos, rb.follower_pos, rtol=0, atol=tol)
    dp = np.abs(ra.follower_pos - rb.follower_pos).max(axis=(1, 2))
    utol = _command_tol(sc, b, dp)
    du = np.abs(ra.u - rb.u)
    assert (du <= utol).all(), float(np.max(du - utol))
    # u + d: the same disturbance samples added to those commands (one more rounding)
    assert (np.abs(ra.follower_vel - rb.follower_vel) <= utol + 2 * EPS * np.abs(rb.follower_vel)).all()
    # energy: (dt / N) sum_k |u_k|^2, summed in the same order; a step's |u|^2 moves by
    # at most 2 sum |u| utol, whose largest value over the samples bounds it over the run
    etol = 2.0 * sc.duration / sc.n_followers * (np.abs(rb.u) * utol).sum(axis=(1, 2)).max()
    assert a.metrics.energy == pytest.approx(b.metrics.energy, rel=4 * EPS, abs=etol)
    ma, mb = a.metrics.to_dict(), b.metrics.to_dict()
    # the settling time is a sample time: the same unless e(t) is within `tol` of settle_tol at a sample
    assert ma.pop("settling_time") == mb.pop("settling_time")
    for key in ("max_error_after_tp", "rms_error_after_tp", "final_error"):  # norms of position differences
        x, y = ma.pop(key), mb.pop(key)
        assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=0, abs=2 * tol), key
    # the detour (to the same settling sample): K - 1 segment lengths and two gaps, each such a
    # norm of differences of the positions, each within 2 tol twice over
    x, y = ma.pop("detour"), mb.pop("detour")
    assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=0, abs=4 * tol * (ra.t.size + 1))
    ma.pop("energy"), mb.pop("energy")
    assert ma == mb
    assert a.extra == b.extra  # status, t_end and a failure's message
    sa, sb = a.summary(), b.summary()
    for key in a.metrics.to_dict():
        sa.pop(key), sb.pop(key)
    assert sa == sb  # design, gains flown and their conditions


# --------------------------------------------------------------------------- the paper's examples
PAPER = ("paper_example1_case1", "paper_example1_case2", "paper_example2", "paper_example3")


@pytest.mark.parametrize("name", PAPER)
def test_paper_examples_shortened_fly_the_same_as_the_python_loop(name, monkeypatch):
    # 50 ms: 5000 steps at 10 us, through the PTF laws' transient (settled at 10-20 ms,
    # README) into the sgn chattering, and the first part of (33), (34) and linear consensus
    sc = load_scenario(SCENARIOS / f"{name}.toml", duration=0.05)
    for spec in sc.controllers:
        a, b = _compiled(sc, spec), _python(sc, spec, monkeypatch)
        _assert_same_run(sc, a, b)
        assert a.result.t.size == 51 and a.extra["status"] == "ok"


def test_run_controller_flies_the_kernel_and_leaves_the_plant_where_the_python_loop_does(monkeypatch):
    sc = load_scenario(SCENARIOS / "paper_example3.toml", duration=0.01)
    spec = sc.controllers[0]
    calls = []
    kernel = kinematic_kernel.fly_steps

    def counted(*args):
        calls.append(1)
        return kernel(*args)

    plant_a, plant_b = KinematicPlant(sc), KinematicPlant(sc)
    with monkeypatch.context() as m:
        m.setattr(kinematic_kernel, "fly_steps", counted)
        a = run_controller(sc, spec, plant_a)
    assert calls == [1]
    with monkeypatch.context() as m:
        m.setenv("PTF_MUJOCO_NO_JIT", "1")
        b = run_controller(sc, spec, plant_b)
    assert calls == [1]  # the Python loop did not call it
    _assert_same_run(sc, a, b)
    # 1000 steps of 10 us: the plant is at its last step with the state the loop left
    assert plant_a.k == plant_b.k == 1000 and plant_a.t == plant_b.t
    np.testing.assert_allclose(plant_a.follower_positions, plant_b.follower_positions, rtol=0,
                               atol=_position_tol(sc, a, b))
    # the velocity over the last step: its command plus d, within the commands' tolerance
    np.testing.assert_allclose(plant_a.follower_velocity, plant_b.follower_velocity, rtol=0,
                               atol=_command_tol(sc, b, np.full(b.result.t.size, _position_tol(sc, a, b))).max())


# --------------------------------------------------------------------------- random graphs and starts
def _random_scenario(rng, base):
    """A random graph with a directed spanning tree from the leader, random weights and starts."""
    N = int(rng.integers(3, 9))
    n = int(rng.integers(1, 4))
    a = np.zeros((N, N))
    b = np.zeros(N)
    for i in range(N):  # a spanning tree: each follower hears the leader or an earlier follower
        parent = int(rng.integers(-1, i))
        if parent < 0:
            b[i] = rng.uniform(0.5, 2.0)
        else:
            a[i, parent] = rng.uniform(0.5, 2.0)
    extra = rng.random((N, N)) < 0.3
    np.fill_diagonal(extra, False)
    a[extra] = rng.uniform(0.5, 2.0, extra.sum())
    b[rng.random(N) < 0.3] = rng.uniform(0.5, 2.0)
    topo = Topology(a, b)
    leader_v = Sinusoid(offset=rng.uniform(-0.5, 0.5, n), cos=rng.uniform(-1, 1, n), sin=rng.uniform(-1, 1, n),
                        omega=rng.uniform(0.5, 2.0, n))
    dist = Sinusoid(offset=np.zeros(n), cos=np.zeros(n), sin=rng.uniform(-0.4, 0.4, n), omega=rng.uniform(0.5, 2, n))
    offsets = rng.uniform(-2.0, 2.0, (N, n))
    p0 = rng.uniform(-1.0, 1.0, n)
    return dataclasses.replace(
        base, topology=topo, dimension=n, duration=1.0, dt=1e-3, sample_dt=0.01, leader_position=p0,
        leader_velocity=leader_v, disturbance=dist, offsets=offsets,
        follower_positions=p0 + offsets + rng.uniform(-3.0, 3.0, (N, n)),
        d_max=dist.bound(), u0_max=leader_v.bound(), controllers=())


#: Every law and option the kernel flies, with gains for which forward Euler at dt = 1 ms
#: is stable on these graphs (slope times dt times max h_ii below 2).
LAWS = (
    ControllerSpec("ptf", "ptf_sgn", tp=2.0, alpha=1.5, c=3.0),
    ControllerSpec("ptf", "ptf_tanh", tp=2.0, alpha=1.7, c=3.0, sign="tanh", boundary_layer=0.05),
    ControllerSpec("fixed_time", "fixed_time_sgn", params=dict(a=4.0, b=9.0, a1=1.5, b1=2.0, g1=2.0)),
    ControllerSpec("fixed_time", "fixed_time_tanh", params=dict(a=4.0, b=9.0, a1=1.5, b1=2.0, g1=2.0),
                   sign="tanh", boundary_layer=0.1),
    ControllerSpec("tv_prescribed", "tv_prescribed", params=dict(eta=4.0, t_pre=0.7)),
    ControllerSpec("linear", "linear", params=dict(k=2.0)),
)


@pytest.mark.parametrize("seed", range(6))
def test_random_graphs_and_starts_fly_the_same_as_the_python_loop(seed, monkeypatch):
    base = load_scenario(SCENARIOS / "paper_example1_case1.toml")
    sc = _random_scenario(np.random.default_rng(1000 + seed), base)
    for spec in LAWS:
        a, b = _compiled(sc, spec), _python(sc, spec, monkeypatch)
        _assert_same_run(sc, a, b)
        assert a.extra["status"] == "ok" and a.result.t.size == 101


# --------------------------------------------------------------------------- diverging runs
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the numpy loop's, as it diverges
@pytest.mark.parametrize("dt, k, reason", [
    # k dt = 3: each step maps the error e to -2 e; the command -k e overflows first
    (1e-2, 300.0, "follower1: the law's command is not finite at t = "),
    # k dt = 4 at dt = 2 s: e -> -3 e, and the position overflows while k e is still finite
    (2.0, 2.0, "follower1: position is not finite at t = "),
])
def test_a_diverging_run_fails_with_the_python_loops_samples_and_message(dt, k, reason, monkeypatch):
    base = load_scenario(SCENARIOS / "paper_example1_case1.toml")
    sc = dataclasses.replace(base, topology=Topology([[0.0]], [1.0]), dimension=1, dt=dt, sample_dt=dt,
                             duration=2000 * dt, leader_position=np.zeros(1),
                             leader_velocity=Sinusoid(np.zeros(1), np.zeros(1), np.zeros(1), np.ones(1)),
                             disturbance=Sinusoid(np.zeros(1), np.zeros(1), np.zeros(1), np.ones(1)),
                             offsets=np.zeros((1, 1)), follower_positions=np.ones((1, 1)), controllers=())
    spec = ControllerSpec("linear", "linear", params=dict(k=k))
    a, b = _compiled(sc, spec), _python(sc, spec, monkeypatch)
    assert a.extra["status"] == "failed" and a.extra["reason"].startswith(reason)
    # the error grows by 2 or 3 per step from 1 m: it leaves the floats (1.8e308) after
    # log(1.8e308) / log(2 or 3), that is 646-1025 steps, long before the 2000 of the run
    assert 600 < a.result.t.size < 1100
    assert a.extra == b.extra
    np.testing.assert_array_equal(a.result.t, b.result.t)
    # one follower (H = [1], a one-term sum) under a linear law (no pow, no tanh): the
    # two loops do the same operations on the same numbers, so nothing rounds differently
    np.testing.assert_array_equal(a.result.follower_pos, b.result.follower_pos)
    np.testing.assert_array_equal(a.result.u, b.result.u)
    assert a.metrics.energy == b.metrics.energy


# --------------------------------------------------------------------------- what it leaves to the Python loop
@pytest.mark.parametrize("change", [
    dict(faults=FaultSpec(link_drops=(LinkDrop(receiver=2, sender=1, start=0.0, end=0.001),))),
    dict(faults=FaultSpec(position_noise=0.01)),
])
def test_faults_fly_in_the_python_loop(change):
    sc = dataclasses.replace(load_scenario(SCENARIOS / "paper_example1_case1.toml", duration=0.002), **change)
    assert kinematic_kernel.run_compiled(sc, sc.controllers[0]) is None
    assert run_controller(sc, sc.controllers[0]).extra["status"] == "ok"


@pytest.mark.parametrize("change", [
    dict(feedforward="neighbour_velocity"),
    dict(kind="python", law="saturated_linear:SaturatedLinear"),
    dict(realisation="reference", sign="tanh"),
    dict(safety="cbf"),
    dict(gains="matched", sign="tanh"),
])
def test_options_it_does_not_cover_are_not_flown(change):
    sc = load_scenario(SCENARIOS / "paper_example1_case1.toml")
    spec = dataclasses.replace(sc.controllers[0], **change)
    assert not kinematic_kernel.covers(sc, spec)
    assert kinematic_kernel.covers(sc, sc.controllers[0])

"""The MuJoCo plant's law period in one compiled call (``ptf_mujoco.plant.plant_kernel.plant_period``).

Held against the plant's other two paths: the loop of one compiled inner step per Python
iteration with ``mujoco.mj_step`` between them (``fused_period = False``, the path that
wind takes), and the numpy book-keeping after an interval (read-back, separation,
checks). The compiled period runs the same compiled inner step and MuJoCo's own C
``mj_step``, so every comparison here is exact (bit for bit), not within a tolerance.
"""

from __future__ import annotations

import dataclasses
import sys

import mujoco
import numpy as np
import pytest
from conftest import SCENARIOS

pytest.importorskip("numba")


from ptf_mujoco.plant import plant_kernel as kern  # noqa: E402
from ptf_mujoco.base.errors import SimulationError  # noqa: E402
from ptf_mujoco.plant.mujoco_plant import MujocoPlant  # noqa: E402
from ptf_mujoco.scenario import load_scenario  # noqa: E402

W = mujoco.mjtWarning

# the compiled inner step on, whatever the environment says
pytestmark = pytest.mark.usefixtures("compiled_backend")


def _scenario(name: str = "hexagon_case1.toml", **changes):
    return dataclasses.replace(load_scenario(SCENARIOS / name), **changes)


def _plant(scenario, *, fused: bool, block: int | None = None) -> MujocoPlant:
    plant = MujocoPlant(scenario)
    plant.fused_period = fused
    if block is not None:
        plant.REFERENCE_BLOCK = block  # the plan's table ends inside many periods
    plant.reset()
    return plant


def _commands(n_periods: int, n_followers: int, scale: float) -> np.ndarray:
    """(K, N, 3) smooth velocity commands [m/s], a different phase per follower and axis."""
    j = np.arange(n_periods)[:, None, None]
    phase = np.arange(3 * n_followers).reshape(n_followers, 3)
    return scale * np.sin(0.01 * j + phase)


def _kick(plant: MujocoPlant) -> None:
    """Follower 2 at 1e11 m/s: MuJoCo's velocity check (mjMAXVAL = 1e10) warns and resets."""
    plant._qvel_view[2, 0] = 1e11


def _fly(plant: MujocoPlant, commands: np.ndarray, kick_at: int = -1) -> tuple[dict, str | None]:
    """Step ``plant`` through ``commands``; everything it exposes per period, and the failure.

    Before period ``kick_at``, :func:`_kick` the state.
    """
    keys = ("positions", "velocities", "qpos", "qvel", "act", "ctrl", "xfrc", "time", "t", "sat_steps",
            "vel_cmd", "saturated")
    trace: dict = {key: [] for key in keys}
    failure = None
    for j, u in enumerate(commands):
        if j == kick_at:
            _kick(plant)
        try:
            plant.step(u)
        except SimulationError as exc:
            failure = f"{type(exc).__name__}: {exc}"
        d = plant.data
        for key, value in (("positions", plant.positions), ("velocities", plant.velocities),
                           ("qpos", d.qpos), ("qvel", d.qvel), ("act", d.act), ("ctrl", d.ctrl),
                           ("xfrc", d.xfrc_applied), ("time", d.time), ("t", plant.t),
                           ("sat_steps", plant.saturated_steps), ("vel_cmd", plant.vel_cmd),
                           ("saturated", plant.saturated)):
            trace[key].append(np.array(value, copy=True))
        if failure is not None:
            break
    return {key: np.array(v) for key, v in trace.items()}, failure


def _assert_same_flight(a: MujocoPlant, b: MujocoPlant, commands: np.ndarray, kick_at: int = -1) -> str | None:
    """Fly both plants; assert every per-period array, the failure and the reports equal."""
    (ta, fa), (tb, fb) = _fly(a, commands, kick_at), _fly(b, commands, kick_at)
    assert fa == fb
    for key in ta:
        np.testing.assert_array_equal(ta[key], tb[key], err_msg=key)  # exact: see the module docstring
    assert a.separation_report() == b.separation_report()
    assert a.warnings() == b.warnings()
    assert (a.inner_steps, a.k_physics, a._k_inner) == (b.inner_steps, b.k_physics, b._k_inner)
    return fa


# ---- the flight --------------------------------------------------------------------------------


@pytest.mark.parametrize("case", ["collision", "divergence", "plan_table_splits_periods", "rotor_loss_mid_period"])
def test_one_call_per_period_flies_bit_identical_to_one_call_per_inner_step(case):
    kick_at = -1
    if case == "divergence":
        # MuJoCo's own check inside mj_step (called from compiled code) counts the warning
        sc, block, commands, kick_at = _scenario(duration=0.5), None, np.zeros((20, 6, 3)), 10
    elif case == "collision":
        # hexagon_case1's start positions with commands that fly follower 3 into follower 4
        sc, block, commands = _scenario(duration=1.5), None, _commands(150, 6, 0.3)
    elif case == "plan_table_splits_periods":
        # a 7-row table: its end falls at every offset within a 5-step period
        sc, block, commands = _scenario(duration=1.0), 7, _commands(100, 6, 0.05)
    else:
        # the loss starts at 0.505 s, between the third and the fourth inner step of a period
        base = _scenario("faults/rotor_loss.toml", duration=1.0)
        faults = dataclasses.replace(base.faults, rotor_loss=dataclasses.replace(base.faults.rotor_loss, start=0.505))
        sc, block, commands = dataclasses.replace(base, faults=faults), None, _commands(100, 6, 0.05)
    fused, looped = _plant(sc, fused=True, block=block), _plant(sc, fused=False, block=block)
    failure = _assert_same_flight(fused, looped, commands, kick_at)
    if sys.platform.startswith("linux"):
        assert fused.period_kernel() is not None  # the flight above did take the compiled period
    if case == "collision":
        prefix = "CollisionError: collision: follower3 and follower4 touch at t = "
        assert failure.startswith(prefix)
        # reported at the end of the law period of the contact, with the time of its
        # physics step: the period's start to its last step's, 1 ms before its end
        # (tests/test_contacts_step.py holds the step to MuJoCo's own contacts)
        t = float(failure[len(prefix):].split()[0])
        assert fused.t - fused.dt - 1e-9 <= t <= fused.t - fused.scenario.dt + 1e-9
    elif case == "divergence":
        assert failure == ("SimulationError: MuJoCo warning mjWARN_BADQVEL at t = 0.110 s "
                           "(physics diverged or a control was not finite)")
        assert fused.warnings() == {"mjWARN_BADQVEL": 1}
    else:
        assert failure is None
    if case == "rotor_loss_mid_period":
        # the loss acted, from the period ending at 0.51 s on: without it, the flight is
        # the same up to 0.50 s and not after
        healthy = _plant(dataclasses.replace(sc, faults=dataclasses.replace(sc.faults, rotor_loss=None)), fused=True)
        with_loss = _plant(sc, fused=True)
        (a, _), (b, _) = _fly(with_loss, commands), _fly(healthy, commands)
        np.testing.assert_array_equal(a["qpos"][:50], b["qpos"][:50])
        assert not np.array_equal(a["qpos"][50], b["qpos"][50])


def test_without_the_c_library_the_plant_steps_each_inner_step_and_flies_the_same(monkeypatch):
    sc = _scenario(duration=0.5)
    fused = _plant(sc, fused=True)
    commands = _commands(50, 6, 0.1)
    trace_fused, _ = _fly(fused, commands)
    monkeypatch.setattr(kern, "mj_step_address", lambda: None)
    fallback = _plant(sc, fused=True)
    trace_fallback, _ = _fly(fallback, commands)
    assert fallback.period_kernel() is None
    for key in trace_fused:
        np.testing.assert_array_equal(trace_fused[key], trace_fallback[key], err_msg=key)


def test_a_wind_field_keeps_the_per_inner_step_path():
    sc = _scenario("hexagon_wind.toml", duration=0.2)
    plant = _plant(sc, fused=True)
    assert plant.wind is not None
    for u in _commands(20, 6, 0.1):
        plant.step(u)
    assert plant._period is None  # never bound: the wind's velocity is evaluated per inner step


# ---- the book-keeping on crafted states ----------------------------------------------------------


def _set_follower(plant: MujocoPlant, row: int, *, pos=None, quat=None, vel=None) -> None:
    qpos, qvel = plant._qpos_view, plant._qvel_view
    if pos is not None:
        qpos[row, :3] = pos
    if quat is not None:
        qpos[row, 3:] = quat
    if vel is not None:
        qvel[row, :3] = vel


def _tilted(angle: float) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation by ``angle`` [rad] about the body x axis."""
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def _craft(plant: MujocoPlant, case: str) -> bool:
    """Put ``plant`` into the state ``case``; whether that state is outside the envelope."""
    mj = plant.scenario.mujoco
    lead = plant._qpos_view[0, :3].copy()
    d = plant.data
    if case == "as_reset":
        return False
    if case == "nan_position":
        _set_follower(plant, 2, pos=[np.nan, 1.0, 3.0])
        return True
    if case == "nan_velocity":
        _set_follower(plant, 3, vel=[0.0, np.nan, 0.0])
        return True
    if case == "inf_quaternion":
        _set_follower(plant, 1, quat=[1.0, np.inf, 0.0, 0.0])
        return True
    if case == "below_altitude":
        _set_follower(plant, 4, pos=[lead[0], lead[1] + 2.0, mj.altitude_min - 1e-9])
        return True
    if case == "at_altitude":  # the test is z >= altitude_min
        _set_follower(plant, 4, pos=[lead[0], lead[1] + 2.0, mj.altitude_min])
        return False
    if case == "flipped":
        _set_follower(plant, 5, quat=[0.0, 1.0, 0.0, 0.0])
        return True
    if case == "tilted_89_deg":  # qx^2 = sin^2(44.5 deg) = 0.491, below the 0.5 - 1e-9 threshold
        _set_follower(plant, 5, quat=_tilted(np.radians(89.0)))
        return False
    if case == "tilted_90_deg":  # qx^2 = 0.5 (to rounding): the borderline case goes to the exact test
        _set_follower(plant, 5, quat=_tilted(np.radians(90.0)))
        return True
    direction = np.array([2.0, -1.0, 2.0]) / 3.0  # unit, all three components non-zero
    if case == "beyond_bound":
        _set_follower(plant, 6, pos=lead + (mj.bound + 1e-6) * direction)
        return True
    if case == "within_bound":
        _set_follower(plant, 6, pos=lead + (mj.bound - 1e-6) * direction)
        return False
    if case.startswith("warning_"):
        name = case[len("warning_"):]
        d.warning[getattr(W, name)].number = 1
        return name in ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADCTRL")
    if case == "contact":
        # follower 3 on top of follower 4's hull: MuJoCo finds the contact, the state is fine
        _set_follower(plant, 3, pos=plant._qpos_view[4, :3] + [0.05, 0.0, 0.0])
        mujoco.mj_forward(plant.model, d)
        assert d.ncon > 0
        return False
    raise AssertionError(case)


CASES = ["as_reset", "nan_position", "nan_velocity", "inf_quaternion", "below_altitude", "at_altitude",
         "flipped", "tilted_89_deg", "tilted_90_deg", "beyond_bound", "within_bound",
         "warning_mjWARN_BADQACC", "warning_mjWARN_BADQPOS", "warning_mjWARN_BADQVEL", "warning_mjWARN_BADCTRL",
         "warning_mjWARN_CONTACTFULL", "contact"]


def _outcome(fn) -> str | None:
    try:
        fn()
    except SimulationError as exc:
        return f"{type(exc).__name__}: {exc}"
    return None


@pytest.mark.parametrize("case", CASES)
def test_compiled_check_trips_exactly_when_the_numpy_one_does(case):
    sc = _scenario(duration=1.0)
    numpy_side, compiled = _plant(sc, fused=True), _plant(sc, fused=True)
    assert compiled.period_kernel() is not None or not sys.platform.startswith("linux")
    if compiled.period_kernel() is None:
        pytest.skip("MuJoCo's C library is not reachable here: no compiled period to check")
    outside = _craft(numpy_side, case)
    assert _craft(compiled, case) == outside
    # the cheap tests: numpy's combined test against the compiled status bit
    numpy_side._read()
    state = np.empty((2, compiled.index.n_vehicles, 3))
    code = kern.period_end(compiled._qpos_view, compiled._qvel_view, *compiled._end_args(state))
    assert (not numpy_side._within_envelope()) == outside
    assert bool(code & kern.PERIOD_TRIP) == outside
    np.testing.assert_array_equal(state[0], numpy_side.positions)  # the read-back
    np.testing.assert_array_equal(state[1], numpy_side.velocities)
    # the whole book-keeping: the same failure (or none), the same separation record
    expected = _outcome(lambda: (numpy_side._track_separation(), numpy_side._check()))
    got = _outcome(lambda: compiled._end_period(code, np.zeros(compiled.index.n_vehicles), state))
    assert got == expected
    assert compiled.separation_report() == numpy_side.separation_report()
    if case == "contact":
        assert expected == "CollisionError: collision: follower3 and follower4 touch at t = 0.000 s"
    elif case != "tilted_90_deg":  # (there z_body . z = 0 to rounding: flipped or not, by an ulp)
        # a state outside the envelope is named by the detailed checks, one inside is not
        assert (expected is not None) == outside


def test_compiled_separation_prefilter_matches_the_numpy_one_on_random_states():
    sc = _scenario(duration=1.0)
    numpy_side, compiled = _plant(sc, fused=True), _plant(sc, fused=True)
    if compiled.period_kernel() is None:
        pytest.skip("MuJoCo's C library is not reachable here: no compiled period to check")
    rng = np.random.default_rng(7)
    n = compiled.index.n_vehicles
    kinds = set()
    for k in range(200):
        # vehicles in a 3 m box: some pairs within the 0.5 m margin, some not, now and then none
        spread = 3.0 if k % 4 else 12.0
        pos = np.array([3.0, 2.0, 3.0]) + rng.uniform(-0.5, 0.5, size=(n, 3)) * spread
        pos[:, 2] = np.maximum(pos[:, 2], 0.5)
        if k == 150:
            pos[2, 1] = np.nan  # a diverged state: the prefilter skips it (and the check trips)
        for plant in (numpy_side, compiled):
            plant._qpos_view[:, :3] = pos
            plant.t = 0.01 * k
        numpy_side._read()
        state = np.empty((2, n, 3))
        code = kern.period_end(compiled._qpos_view, compiled._qvel_view, *compiled._end_args(state))
        kinds.add(code & (kern.PERIOD_CLOSE | kern.PERIOD_BOUND))
        # the lower bounds, bit for bit: the numpy code's expression
        diff = numpy_side.positions[numpy_side._pair_i] - numpy_side.positions[numpy_side._pair_j]
        gap = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - numpy_side._pair_rsum
        np.testing.assert_array_equal(compiled._gap, gap)
        expected = _outcome(lambda: (numpy_side._track_separation(), numpy_side._check()))
        got = _outcome(lambda: compiled._end_period(code, np.zeros(n), state))
        assert got == expected
        assert compiled._sep_exact == numpy_side._sep_exact
        assert compiled._sep_bound == numpy_side._sep_bound
    # every branch was taken: close pairs alone, with a new bound, a new bound alone, nothing
    assert kinds == {0, kern.PERIOD_CLOSE, kern.PERIOD_BOUND, kern.PERIOD_CLOSE | kern.PERIOD_BOUND}
    assert compiled.separation_report() == numpy_side.separation_report()

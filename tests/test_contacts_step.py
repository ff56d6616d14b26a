"""Contacts between vehicles are checked after every physics step, in every plant path.

The reference throughout is MuJoCo itself, stepped apart from the plant: the inputs of
every physics step the plant takes (``ctrl`` and ``xfrc_applied``, read by a
``mjcb_control`` callback, which MuJoCo calls inside each step's ``mj_forward`` whether
the step is called from Python or from compiled code) are replayed with ``mj_step`` on a
copy of the plant's ``mjData`` made at its reset, and after each replayed step the
copy's contacts are looked through for two different vehicles' hulls (geoms named
``{vehicle}_hull``, not the plant's tables). MuJoCo's contacts after an ``mj_step`` are
those of the state the step started from (collision detection runs in its
``mj_forward``, before the integration), so a contact seen after the step from time t
belongs to the state at t: the time the plant reports.

The replay is the plant's flight bit for bit (the same model, state and inputs), which
each test checks, so the first touching step is the same step in both: the times are
compared to half a physics step, the only slack being that MuJoCo's ``time`` is a running
sum of dt while the plant counts steps (``k dt``).
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
import pytest
from conftest import SCENARIOS, ideal_sensing

from ptf_mujoco.base.errors import CollisionError
from ptf_mujoco.plant.mujoco_plant import MujocoPlant
from ptf_mujoco.scenario import load_scenario
from ptf_mujoco.vehicle.swarm import X2

#: Radius of every vehicle's collision cylinder [m].
R = X2.hull_radius

#: The plant's paths through a law period: the numpy reference (``PTF_MUJOCO_NO_JIT=1``,
#: one Python ``mj_step`` per physics step), the compiled inner step with the compiled
#: physics steps per inner step (``fused_period = False``, the path wind takes) and the
#: whole period in one compiled call.
PATHS = ["numpy", "compiled_inner", "compiled_period"]


class Replay:
    """Records the inputs of every physics step of ``plant.data`` and replays them on a copy.

    Use as a context manager around the flight, after ``plant.reset()``.
    """

    def __init__(self, plant: MujocoPlant):
        self.plant = plant
        self.start = copy.copy(plant.data)  # the state after the reset, warm start and all
        self.address = plant.data._address
        self.inputs: list[tuple[float, np.ndarray, np.ndarray]] = []

    def __call__(self, model, data) -> None:  # mjcb_control: inside every mj_forward of any mjData
        if data._address == self.address:
            self.inputs.append((float(data.time), data.ctrl.copy(), data.xfrc_applied.copy()))

    def __enter__(self) -> Replay:
        mujoco.set_mjcb_control(self)
        return self

    def __exit__(self, *exc) -> None:
        mujoco.set_mjcb_control(None)

    def steps(self) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """The inputs of each ``mj_step``: an ``mj_forward`` outside a step (a reset) does not
        advance the time, so of entries with one time only the last is a step's."""
        out = []
        for entry in self.inputs:
            if out and out[-1][0] == entry[0]:
                out[-1] = entry
            else:
                out.append(entry)
        return out

    def run(self) -> tuple[mujoco.MjData, list[tuple[float, set]]]:
        """Replay on the copy: the copy at the end and, per step, (its start time, the pairs
        of vehicle names whose hulls MuJoCo reports in contact after it)."""
        m, d = self.plant.model, self.start
        hull = {m.geom(f"{name}_hull").id: name for name in self.plant.index.names}
        touching = []
        for _, ctrl, xfrc in self.steps():
            d.ctrl[:] = ctrl
            d.xfrc_applied[:] = xfrc
            t0 = d.time
            mujoco.mj_step(m, d)
            pairs = {tuple(sorted((hull[c.geom[0]], hull[c.geom[1]]))) for c in d.contact[:d.ncon]
                     if c.geom[0] in hull and c.geom[1] in hull and hull[c.geom[0]] != hull[c.geom[1]]
                     and c.exclude == 0}
            touching.append((t0, pairs))
        return d, touching


def _still(positions, *, outer_dt: float | None = None, altitude_min: float | None = None):
    """hexagon_case1 with the leader holding its start point, no force disturbance and the
    followers at ``positions``; optionally another law period or lowest altitude."""
    base = ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml", duration=4.0))
    zero = np.zeros(3)
    lv = dataclasses.replace(base.leader_velocity, offset=zero, cos=zero, sin=zero)
    mj = dataclasses.replace(base.mujoco, force_disturbance=dataclasses.replace(
        base.mujoco.force_disturbance, offset=zero, cos=zero, sin=zero))
    if outer_dt is not None:
        mj = dataclasses.replace(mj, outer_dt=outer_dt)
    if altitude_min is not None:
        mj = dataclasses.replace(mj, altitude_min=altitude_min)
    return dataclasses.replace(base, leader_velocity=lv, mujoco=mj, follower_positions=np.asarray(positions, float))


def _pair(d0: float, offset: float, **kw):
    """follower2 and follower5 ``d0`` apart in x and ``offset`` apart in y, 4 m from the
    leader in y (the other followers' slots lie within 1.5 m of it)."""
    sc = _still(np.zeros((6, 3)))
    pos = sc.leader_position + sc.offsets
    mid = sc.leader_position + np.array([0.0, 4.0, 0.0])
    half = 0.5 * np.array([d0, offset, 0.0])
    pos[1], pos[4] = mid - half, mid + half
    return _still(pos, **kw)


def _plant(scenario, path: str, monkeypatch) -> MujocoPlant:
    from ptf_controllers.cascade import NO_JIT_ENV

    if path == "numpy":
        monkeypatch.setenv(NO_JIT_ENV, "1")
    else:
        pytest.importorskip("numba")
        monkeypatch.delenv(NO_JIT_ENV, raising=False)
    plant = MujocoPlant(scenario)
    plant.fused_period = path == "compiled_period"
    plant.reset()
    assert plant.ctrl.backend == ("numpy" if path == "numpy" else "numba")
    return plant


def _fly_head_on(plant: MujocoPlant, speed: float, duration: float) -> CollisionError | None:
    """follower2 to +x, follower5 to -x at ``speed`` [m/s] each; the collision, if any."""
    u = np.zeros((plant.scenario.n_followers, 3))
    u[1, 0], u[4, 0] = speed, -speed
    try:
        for _ in range(round(duration / plant.dt)):
            plant.step(u)
    except CollisionError as exc:
        return exc
    return None


def _assert_replayed(plant: MujocoPlant, replay: Replay) -> list[tuple[float, set]]:
    """Replay the flight; assert it is the plant's (bit for bit) and return its contacts."""
    d, touching = replay.run()
    assert len(touching) == plant.k_physics
    np.testing.assert_array_equal(d.qpos, plant.data.qpos)
    np.testing.assert_array_equal(d.qvel, plant.data.qvel)
    return touching


# ---- (1) the reported time is the physics step's ------------------------------------------------


@pytest.mark.parametrize("path", PATHS)
def test_a_head_on_collision_is_reported_at_the_physics_step_of_the_first_hull_contact(path, monkeypatch):
    # 2 m apart, 0.5 m/s each: the hulls meet near 1.5 s, 4 ms into a 10 ms law period
    plant = _plant(_pair(2.0, 0.0), path, monkeypatch)
    with Replay(plant) as replay:
        err = _fly_head_on(plant, 0.5, 3.0)
    assert err is not None and err.vehicles == ("follower2", "follower5")
    touching = _assert_replayed(plant, replay)
    first = next(t for t, pairs in touching if ("follower2", "follower5") in pairs)
    dt, law = plant.scenario.dt, plant.dt
    # the same physics step (half a step: MuJoCo's time is a running sum, the plant's k dt)
    assert abs(err.t - first) < 0.5 * dt
    # the premise: the touch starts within a law period, not at its last step (which the
    # check at the period's end alone would have seen, reported at the period's end)
    k_period = int(np.floor(first / law + 1e-9))
    into = round(first / dt) - round(k_period * law / dt)  # physics steps into its period
    assert 0 < into < round(law / dt) - 1
    # the run is stopped at the end of that period, with the contact's time
    assert plant.t == pytest.approx((k_period + 1) * law, abs=1e-12)
    assert str(err) == f"collision: follower2 and follower5 touch at t = {first:.3f} s"


def test_the_python_and_the_compiled_paths_report_the_same_collision(monkeypatch):
    # the numpy reference is not bit-identical to the compiled kernels (tests/test_golden:
    # within about 3e-12 m), which could move a touch at a step's boundary by one step
    errors = {}
    for path in PATHS:
        errors[path] = _fly_head_on(_plant(_pair(2.0, 0.0), path, monkeypatch), 0.5, 3.0)
    assert len({e.vehicles for e in errors.values()}) == 1
    ts = [e.t for e in errors.values()]
    dt = 0.001  # hexagon_case1's physics step [s]
    assert max(ts) - min(ts) <= dt + 1e-9
    assert errors["compiled_inner"].t == errors["compiled_period"].t  # the same kernels and steps: exact


def test_a_run_of_compiled_law_periods_reports_the_physics_step_of_the_contact(monkeypatch):
    # hexagon_unfiltered (the two-layer law without the collision filter) flown through the
    # run loop, whose compiled runs of law periods (flight_kernel.fly_periods) take the
    # plant's compiled steps: followers collide within its first second (README)
    pytest.importorskip("numba")
    from ptf_controllers.cascade import NO_JIT_ENV

    from ptf_mujoco.flight import flight_kernel
    from ptf_mujoco.flight.runner import make_plant, run_controller

    monkeypatch.delenv(NO_JIT_ENV, raising=False)
    handed = []
    real = flight_kernel.Segments.fly

    def fly(self, k, j):
        out = real(self, k, j)
        handed.append(out[:2])
        return out

    monkeypatch.setattr(flight_kernel.Segments, "fly", fly)
    sc = ideal_sensing(load_scenario(SCENARIOS / "hexagon_unfiltered.toml", duration=1.0))
    plant = make_plant(sc)
    plant.reset()  # the run's own reset gives this state again (and is left out of the replay)
    with Replay(plant) as replay:
        run = run_controller(sc, sc.controllers[0], plant)
    assert (flight_kernel.BOOK, flight_kernel.PERIOD_CONTACT) in handed  # the contact came from fly_periods
    hit = run.extra["collision"]
    touching = _assert_replayed(plant, replay)
    first, pairs = next((t, p) for t, p in touching if p)
    assert tuple(hit["vehicles"]) in pairs
    assert abs(hit["t"] - first) < 0.5 * sc.dt  # the same step, as above
    assert run.extra["reason"] == f"collision: {hit['vehicles'][0]} and {hit['vehicles'][1]} touch at t = {first:.3f} s"
    # the run's samples end at the end of the law period of the contact
    law = plant.dt
    assert run.result.t[-1] - law - 1e-9 < hit["t"] <= run.result.t[-1] - sc.dt + 1e-9


# ---- (2) a touch within one law period ---------------------------------------------------------


@pytest.mark.parametrize("path", PATHS)
def test_a_brief_touch_that_ends_within_a_law_period_is_reported(path, monkeypatch):
    # A glancing pass: the two hulls' axes pass 0.2 mm closer than their radii's sum, at a
    # closing speed of 2 m/s, so their rims overlap along a chord of 2 sqrt(4 R 0.2 mm) =
    # 34 mm (straight paths, 17 ms) and, pushed apart by the contact, for less. The law
    # period is 0.1 s, so that the touch falls well within one period: with constant
    # commands the flight is the same at any law period (the inner loop and physics do not
    # see it), only the checks at the periods' ends move.
    law = 0.1
    plant = _plant(_pair(2.0, 2 * R - 2e-4, outer_dt=law), path, monkeypatch)
    with Replay(plant) as replay:
        err = _fly_head_on(plant, 1.0, 2.5)
    assert err is not None and err.vehicles == ("follower2", "follower5")
    touching = _assert_replayed(plant, replay)
    dt = plant.scenario.dt
    steps = [round(t / dt) for t, pairs in touching if ("follower2", "follower5") in pairs]
    assert abs(err.t - steps[0] * dt) < 0.5 * dt  # the first touching step, as in (1)
    # the premise: every touching state lies in one law period, none at its last step,
    # whose contacts are all that a check at the period's end sees (those of the state
    # the last step started from): that check would have found no touch at all
    per = round(law / dt)
    assert len({s // per for s in steps}) == 1
    assert all(s % per != per - 1 for s in steps)
    period_ends = {t for t, pairs in touching if round(t / dt) % per == per - 1 and pairs}
    assert not period_ends
    assert max(steps) - min(steps) + 1 < 17  # shorter than the straight-path chord's 17 ms
    # reported at the end of that period, where MuJoCo holds no hull contact any more
    assert plant.t == pytest.approx((steps[0] // per + 1) * law, abs=1e-12)
    assert plant._vehicle_contact() is None


# ---- (3) contacts that are no collision --------------------------------------------------------


@pytest.mark.parametrize("path", PATHS)
def test_a_vehicle_pressed_onto_the_ground_does_not_stop_the_flight(path, monkeypatch):
    # follower3 0.5 m up, commanded down at 0.5 m/s for 2 s: it lands within about a second
    # and is pressed onto the ground for the rest (the lowest altitude 0, below the resting
    # hull's half height, so that the crash check does not end the flight either)
    sc = _still(np.zeros((6, 3)))
    pos = sc.leader_position + sc.offsets
    pos[2, 2] = 0.5
    plant = _plant(_still(pos, altitude_min=0.0), path, monkeypatch)
    u = np.zeros((6, 3))
    u[2, 2] = -0.5
    ground = plant.model.geom("ground").id
    hull3 = plant.model.geom("follower3_hull").id
    with_ground = 0
    for _ in range(round(2.0 / plant.dt)):
        plant.step(u)  # raises on a collision
        d = plant.data
        geoms = {tuple(sorted(int(g) for g in c.geom)) for c in d.contact[:d.ncon]}
        with_ground += geoms == {tuple(sorted((ground, hull3)))}
    # the premise: MuJoCo held follower3's contact with the ground at the end of most
    # periods of the second second (and no other)
    assert with_ground > 50
    assert plant.positions[3, 2] < X2.hull_half_height + 1e-3
    assert plant._hit[0] == -1


def test_the_compiled_contact_check_reads_the_contacts_mujoco_lists(monkeypatch):
    # crafted states, forwarded: follower3 resting on the ground (4 contacts: ground and
    # hull) and, in some, follower4 set into follower2; the compiled reader of MuJoCo's
    # contact array must find the pair where, and only where, the bindings' view lists it
    pytest.importorskip("numba")
    from ptf_mujoco.plant import plant_kernel as kern

    plant = _plant(_pair(2.0, 0.0), "compiled_period", monkeypatch)
    layout = kern.contact_layout(plant.model, plant.data)
    if layout is None or kern.ncon_view(plant.model, plant.data) is None:
        pytest.skip("MuJoCo's contacts cannot be reached from compiled code here")
    m, d, q = plant.model, plant.data, plant._qpos_view
    hull = {m.geom(f"{name}_hull").id: row for row, name in enumerate(plant.index.names)}
    for case in ("ground_only", "ground_and_pair", "pair_only"):
        plant.reset()
        if case.startswith("ground"):
            q[3, 2] = X2.hull_half_height - 1e-3  # 1 mm into the ground
        if "pair" in case:
            q[4, :3] = q[2, :3] + [0.5, 0.0, 0.0]  # centres 0.5 m apart: 0.22 m of overlap
        mujoco.mj_forward(m, d)
        listed = {tuple(sorted((hull[c.geom[0]], hull[c.geom[1]]))) for c in d.contact[:d.ncon]
                  if c.geom[0] in hull and c.geom[1] in hull and c.exclude == 0}
        hit = np.full(3, -1, dtype=np.int64)
        kern.vehicle_contact(d._address, layout, d.ncon, plant._geom_vehicle, 7, hit)
        assert d.ncon > 0, case
        if case == "ground_and_pair":  # the ground's contacts come first: the reader looks past them
            assert m.geom("ground").id in d.contact.geom[0]
        expect = (7, 2, 4) if listed else (-1, -1, -1)
        assert listed == ({(2, 4)} if "pair" in case else set()), case
        assert tuple(hit) == expect, case
        assert plant._vehicle_contact() == (None if not listed else (2, 4)), case

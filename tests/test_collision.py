"""Vehicles touching in MuJoCo: the contact ends the run, and the hull separation is tracked."""

from __future__ import annotations

import dataclasses
import pickle

import mujoco
import numpy as np
import pytest
from conftest import SCENARIOS

from ptf_mujoco.vehicle.aero import DragModel
from ptf_mujoco.base.errors import CollisionError, SimulationError
from ptf_mujoco.plant.mujoco_plant import MujocoPlant
from ptf_mujoco.flight.runner import run_controller
from ptf_mujoco.scenario import load_scenario, parse_scenario
from ptf_mujoco.vehicle.swarm import X2

#: Radius and half-height of the collision cylinder of every vehicle [m].
R, H = X2.hull_radius, X2.hull_half_height


def _still(positions: np.ndarray | None = None, duration: float = 4.0):
    """hexagon_case1 with the leader holding its start point, no force disturbance and
    the followers at ``positions`` (default: their formation slots)."""
    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=duration)
    zero = np.zeros(3)
    lv = dataclasses.replace(base.leader_velocity, offset=zero, cos=zero, sin=zero)
    mj = dataclasses.replace(base.mujoco, force_disturbance=dataclasses.replace(
        base.mujoco.force_disturbance, offset=zero, cos=zero, sin=zero))
    pos = base.leader_position + base.offsets if positions is None else positions
    return dataclasses.replace(base, leader_velocity=lv, mujoco=mj, follower_positions=np.asarray(pos, dtype=float))


def _pair_apart(gap_vector, centre=(0.0, 4.0, 0.0)):
    """Slots for every follower, but follower2 and follower5 at ``centre -+ gap/2`` (from
    the leader), away from the others (their slots lie within 1.5 m of the leader)."""
    sc = _still()
    pos = sc.follower_positions.copy()
    mid = sc.leader_position + np.asarray(centre, dtype=float)
    half = 0.5 * np.asarray(gap_vector, dtype=float)
    pos[1], pos[4] = mid - half, mid + half
    return dataclasses.replace(sc, follower_positions=pos)


def _without_vehicle_contacts(plant: MujocoPlant) -> None:
    """Drop the vehicle bit from every hull's conaffinity: hulls then touch only the ground."""
    for geoms in plant.hulls.geoms:
        plant.model.geom_conaffinity[geoms] &= ~2


# ---- the error ---------------------------------------------------------------------------


def test_collision_error_names_the_pair_and_time_and_is_a_simulation_error():
    err = CollisionError(("follower2", "follower5"), 1.2344)
    assert isinstance(err, SimulationError)
    assert str(err) == "collision: follower2 and follower5 touch at t = 1.234 s"
    assert err.vehicles == ("follower2", "follower5") and err.t == 1.2344
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err) and back.vehicles == err.vehicles and back.t == err.t


# ---- flying two vehicles into each other ----------------------------------------------------


def test_two_followers_flown_head_on_collide_at_the_predicted_time():
    speed, d0 = 0.5, 2.0  # each [m/s]; start centre distance [m]
    plant = MujocoPlant(_pair_apart([d0, 0.0, 0.0]))
    plant.reset()
    u = np.zeros((plant.scenario.n_followers, 3))
    u[1, 0], u[4, 0] = speed, -speed  # follower2 to +x, follower5 to -x: head on
    with pytest.raises(CollisionError) as info:
        for _ in range(round(4.0 / plant.dt)):
            plant.step(u)
    err = info.value
    assert err.vehicles == ("follower2", "follower5")
    assert str(err).startswith("collision: follower2 and follower5 touch at t = ")
    # Analytic closing time. Each vehicle's velocity follows the inner loop's predicted
    # response to a step of `speed` (design.step_xy, the linear cascade without drag);
    # the drag it leaves out, F = DragModel at `speed` (0.30 N), is a disturbance the
    # velocity integrator takes over, and by the final-value theorem it leaves each
    # vehicle F / (m ki) behind (14 mm, 28 ms at 0.5 m/s). The hulls touch when the two
    # displacements close the gap d0 - 2 R between the cylinders' rims.
    pred = plant.design.step_xy
    x = speed * np.concatenate([[0.0], np.cumsum(0.5 * (pred.v[1:] + pred.v[:-1]) * np.diff(pred.t))])
    drag = -DragModel().force(np.zeros((1, 3)), np.array([[speed, 0.0, 0.0]]))[0, 0]
    lag = drag / (plant.params.mass * plant.design.vel_ki[0]) / speed
    t_touch = float(np.interp(d0 - 2 * R, 2 * x, pred.t)) + lag
    # Window -10 ms .. +30 ms. The contacts are checked after every 1 ms physics step and
    # the contact is reported with the time of the first state in which the hulls
    # overlap: 0 to 1 ms after they first touch. The linear prediction omits the first
    # tens of milliseconds in which the tilt kick exceeds the attitude loop's linear
    # range (measured with drag off, when the contact was still seen at the end of its
    # 10 ms law period: 12-16 ms late at 0.25-0.5 m/s, 0-11 ms of that the detection);
    # the drag's lag has not fully reached its final value at contact (earlier); the
    # pitch at 0.5 m/s (1.3 deg) moves the rims by under 0.5 mm (1 ms).
    print(f"contact seen at {err.t:.3f} s, predicted {t_touch:.3f} s")
    assert t_touch - 0.010 <= err.t <= t_touch + 0.030
    # the plant's own tracking has the pair within the hulls' reach at the collision
    rep = plant.separation_report()
    assert rep["min_hull_pair"] == ["follower2", "follower5"] and rep["min_hull_separation_exact"]
    assert rep["min_hull_separation"] < 0.005


def _converging_scenario() -> dict:
    """A scenario file's content, as a dict: six followers, a linear consensus law whose
    slots for followers 2 and 5 are 0.3 m apart (the hulls are 0.72 m across), starting
    2.5 m apart."""
    hexagon = [[1.5 * np.cos(a), 1.5 * np.sin(a), 0.0] for a in np.radians(np.arange(0, 360, 60))]
    offsets = [list(map(float, o)) for o in hexagon]
    offsets[1] = [0.0, 4.0, 0.0]
    offsets[4] = [0.3, 4.0, 0.0]
    start = [[3.0 + o[0], 2.0 + o[1], 3.0 + o[2]] for o in offsets]
    start[1] = [1.75, 6.0, 3.0]
    start[4] = [4.25, 6.0, 3.0]
    return {
        "name": "converging_pair",
        "plant": "mujoco",
        "dimension": 3,
        "duration": 6.0,
        "dt": 0.001,
        "sample_dt": 0.01,
        "settle_tol": 0.1,
        "rates": {"inner_dt": 0.002, "outer_dt": 0.01},
        "graph": {"adjacency": np.zeros((6, 6)).tolist(), "leader_links": [1, 1, 1, 1, 1, 1]},
        "bounds": {"d_max": 0.1, "u0_max": 0.1},
        "leader": {"position": [3.0, 2.0, 3.0]},
        "formation": {"offsets": offsets},
        "followers": {"positions": start},
        "controllers": [{"kind": "linear", "k": 1.0}],
    }


def test_a_run_that_flies_two_followers_together_fails_with_a_collision_reason():
    scenario = parse_scenario(_converging_scenario())
    spec = scenario.controllers[0]
    if hasattr(spec, "safety"):  # a collision-avoidance filter would keep them apart: off
        spec = dataclasses.replace(spec, safety="none")
    run = run_controller(scenario, spec)
    assert run.extra["status"] == "failed"
    reason = run.extra["reason"]
    assert reason.startswith("collision: follower2 and follower5 touch at t = "), reason
    t = float(reason.split("t = ")[1].split()[0])
    # the samples stop at the end of the law period in which the contact was seen: the
    # contact's time is that of one of the period's physics states, from its start to
    # its last step's (1 ms before its end; 1e-9 s: the reason's time is rounded to 1 ms,
    # a multiple of the step)
    law, dt = scenario.mujoco.outer_dt, scenario.dt
    assert run.result.t[-1] - law - 1e-9 <= t <= run.result.t[-1] - dt + 1e-9
    gap = np.linalg.norm(run.result.follower_pos[-1, 1] - run.result.follower_pos[-1, 4])
    assert gap < 2 * R  # the centres are within one hull diameter


# ---- hull separation ----------------------------------------------------------------------


@pytest.mark.parametrize("gap_vector, expected", [
    ([1.0, 0.0, 0.0], 1.0 - 2 * R),           # side by side: rim to rim
    ([0.6, 0.8, 0.0], 1.0 - 2 * R),           # any horizontal direction: cylinders
    ([0.0, 0.0, 0.5], 0.5 - 2 * H),           # stacked: bottom face to top face
], ids=["along_x", "oblique", "stacked"])
def test_separation_report_gives_the_exact_hull_distance_of_two_level_vehicles(gap_vector, expected):
    plant = MujocoPlant(_pair_apart(gap_vector))
    plant.reset()
    rep = plant.separation_report()
    assert rep["min_hull_separation_exact"] is True
    assert rep["min_hull_pair"] == ["follower2", "follower5"]
    assert rep["min_hull_time"] == 0.0
    assert rep["min_hull_separation"] == pytest.approx(expected, abs=1e-9)
    assert rep["min_hull_separation"] < np.linalg.norm(gap_vector)  # below the centre distance


def test_separation_report_is_a_lower_bound_when_no_pair_comes_within_the_prefilter():
    sc = _still()  # at the slots: leader and followers 1.52 m apart (1.5 m across, 0.25 m in height)
    pos = sc.follower_positions
    centres = np.vstack([sc.leader_position, pos])
    plant = MujocoPlant(sc)
    plant.reset()
    rep = plant.separation_report()
    dist = np.linalg.norm(centres[:, None] - centres[None], axis=-1)[np.triu_indices(7, 1)]
    rb = plant.hulls.radius[0]  # bounding-sphere radius of the cylinder, sqrt(R^2 + H^2)
    assert rb == pytest.approx(np.hypot(R, H), rel=1e-12)
    assert rep["min_hull_separation_exact"] is False
    assert rep["min_hull_separation"] == pytest.approx(dist.min() - 2 * rb, abs=1e-12)
    assert rep["min_hull_separation"] >= plant.HULL_MARGIN
    # a lower bound: the exact distance of that pair is larger (0.812 against 0.804 m)
    a, b = (plant.model.geom(f"{n}_hull").id for n in rep["min_hull_pair"])
    exact = mujoco.mj_geomDistance(plant.model, plant.data, a, b, 10.0, None)
    assert rep["min_hull_separation"] < exact


def test_reset_clears_the_separation_record():
    plant = MujocoPlant(_pair_apart([1.0, 0.0, 0.0]))
    plant.reset()
    u = np.zeros((plant.scenario.n_followers, 3))
    u[1, 0], u[4, 0] = 0.5, -0.5
    for _ in range(20):
        plant.step(u)
    closer = plant.separation_report()
    assert closer["min_hull_separation"] < 1.0 - 2 * R and closer["min_hull_time"] > 0
    plant.reset()
    again = plant.separation_report()
    assert again["min_hull_time"] == 0.0
    assert again["min_hull_separation"] == pytest.approx(1.0 - 2 * R, abs=1e-9)


# ---- a formation flight without contact is unchanged --------------------------------------


def test_a_formation_flight_without_contact_runs_as_with_vehicle_contacts_switched_off():
    # hexagon_case1's law, leader plan and disturbance over its first 2 s, the followers
    # started at their slots (the scenario's own start positions make followers cross
    # paths within the first second)
    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=2.0)
    sc = dataclasses.replace(base, follower_positions=base.leader_position + base.offsets)
    runs = []
    for contacts in (True, False):
        plant = MujocoPlant(sc)
        if not contacts:
            _without_vehicle_contacts(plant)
        run = run_controller(sc, sc.controllers[0], plant)
        assert run.ok, run.extra.get("reason")
        runs.append((run, plant.separation_report()))
    (on, rep_on), (off, rep_off) = runs
    assert rep_on == rep_off and rep_on["min_hull_separation"] > 0.1
    for name in ("follower_pos", "leader_pos", "u", "follower_vel"):
        np.testing.assert_array_equal(getattr(on.result, name), getattr(off.result, name), err_msg=name)
    np.testing.assert_array_equal(on.result.extras["rotor_thrust"], off.result.extras["rotor_thrust"])


def test_the_shipped_hexagon_case1_is_stopped_by_a_contact_exactly_when_its_hulls_touch():
    # hexagon_case1 as shipped, first 2 s, flown with and without vehicle contacts. Where
    # the hulls never touch, the two runs are identical and ok. Where they do (the start
    # positions are 0.87 m apart and followers cross paths), the run with contacts
    # stops with a collision and is identical to the other up to it.
    sc = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=2.0)
    (on, rep_on), (off, rep_off) = [_fly(sc, contacts) for contacts in (True, False)]
    assert off.ok, off.extra.get("reason")
    if rep_off["min_hull_separation"] > 0.0:
        assert on.ok, on.extra.get("reason")
        assert rep_on == rep_off
        np.testing.assert_array_equal(on.result.follower_pos, off.result.follower_pos)
        np.testing.assert_array_equal(on.result.u, off.result.u)
    else:
        assert on.extra["status"] == "failed" and on.extra["reason"].startswith("collision: ")
        k = len(on.result.t) - 2  # the last sample before the interval of the contact
        np.testing.assert_array_equal(on.result.follower_pos[:k], off.result.follower_pos[:k])


def _fly(sc, contacts: bool):
    plant = MujocoPlant(sc)
    if not contacts:
        _without_vehicle_contacts(plant)
    run = run_controller(sc, sc.controllers[0], plant)
    return run, plant.separation_report()


def test_the_verdict_vouches_only_for_the_filter_settings_it_was_validated_with(tmp_path):
    # The preview has no contacts, so the verdict's "feasible" rests on the filter keeping the
    # vehicles apart, which the envelope sweep checked at the inner loop's rules only: a barrier
    # rate above recommended_kappa (0.4 omega_v; twice it collided in 6-7 of 100 envelope starts),
    # a distance below recommended_distance, or a vertical scale above the scenario's default
    # gets no vouching, with the reason; the defaults (and a gentler rate) keep it.
    from conftest import write_toml

    from ptf_controllers.safety import recommended_kappa
    from ptf_mujoco.flight.feasibility import VehicleEnvelope, feasibility_report
    from ptf_mujoco.flight.runner import make_plant

    base = load_scenario(SCENARIOS / "hexagon_case1.toml", duration=1.0)
    env = VehicleEnvelope.of(make_plant(base))
    k_rec = recommended_kappa(env.inner_bandwidth)

    def verdict(extra: str):
        text = ("[[controllers]]\nkind = 'ptf'\nlabel = 'x'\ntp = 7.0\nalpha = 1.5\nsign = 'tanh'\n"
                "realisation = 'reference'\nseparation = 2.0\n" + extra)
        sc = load_scenario(write_toml(tmp_path, text, extends="hexagon_case1.toml"), duration=1.0)
        return feasibility_report(sc, sc.controllers[0], env, 7.0)

    ok = verdict("")
    assert ok["collision_avoidance"] and "collision_avoidance_problem" not in ok
    assert verdict(f"safety_kappa = {0.5 * k_rec}\n")["collision_avoidance"]
    for extra, word in ((f"safety_kappa = {2.0 * k_rec}\n", "safety_kappa"),
                        ("safety_distance = 0.8\n", "safety_distance"),
                        ("safety_vertical_scale = 5.0\n", "safety_vertical_scale")):
        v = verdict(extra)
        assert v["collision_avoidance"] is False and v["feasible"] is False, extra
        assert v["collision_avoidance_problem"].startswith(word) and v["min_feasible_tp"] == float("inf")

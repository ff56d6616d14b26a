"""Robustness: validated inputs, detected failures, safe outputs, reproducible runs, faults."""

import dataclasses
import json
import shutil
import signal
import time

import numpy as np
import pytest
from conftest import SCENARIOS, cli, shared_flight, shortened, start_cli, write_toml

from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.flight.metrics import max_error
from ptf_mujoco.flight.runner import run_controller
from ptf_mujoco.scenario import load_scenario

HEX = (SCENARIOS / "hexagon_case1.toml").read_text()


BAD_VEHICLE_INPUTS = [
    ("outer rate not a multiple", HEX.replace("outer_dt = 0.01 ", "outer_dt = 0.015 "),
     "rates.outer_dt: 0.015 s is not an integer multiple of rates.inner_dt = 0.002 s"),
    ("inner rate not a multiple", HEX.replace("inner_dt = 0.002 ", "inner_dt = 0.0025 "),
     "rates.inner_dt: 0.0025 s is not an integer multiple of dt = 0.001 s"),
    ("sample rate not a multiple of the law", HEX.replace("sample_dt = 0.01 ", "sample_dt = 0.005 "),
     "sample_dt: 0.005 s is not an integer multiple of rates.outer_dt"),
    ("negative turbulence", HEX + "\n[wind]\ndryden = { sigma = [-1.0, 1.0, 0.5], length = [30.0, 30.0, 5.0], airspeed = 2.0 }\n",
     "wind.dryden.sigma: has entries out of range (valid: >= 0)"),
    ("coincident slots", HEX.replace('hexagon = { radius = 1.5, altitude_offsets = [0.25, -0.25, 0.25, -0.25, 0.25, -0.25] }',
                                     "offsets = [[1, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [-1, 0, 0], [0, 0, 1]]"),
     "formation.offsets: followers 1 and 2 share one slot (valid: distinct formation slots)"),
    ("nested unknown key", HEX.replace("tilt_max_deg", "tilt_max_degrees"),
     "vehicle.tilt_max_degrees: unknown key; did you mean 'tilt_max_deg'?"),
    ("non-finite position", HEX.replace("[0.5, 1.0, 3.0]", "[0.5, nan, 3.0]"), "followers.positions: must be finite"),
    ("link that does not exist", HEX + "\n[[faults.link_drop]]\nreceiver = 4\nsender = 1\nstart = 1.0\nend = 2.0\n",
     "faults.link_drop[0].sender: follower 4 does not receive follower 1 (valid: a link of the graph)"),
    ("latency not a multiple", HEX + "\n[faults]\nlatency = 0.015\n",
     "faults.latency: 0.015 s is not a multiple of the law's period 0.01 s"),
    ("rotor out of range", HEX + "\n[faults]\nrotor_loss = { follower = 2, rotor = 5, fraction = 0.5, start = 1.0 }\n",
     "faults.rotor_loss.rotor: 5 is out of range (valid: an integer >= 1 and <= 4)"),
    ("speed limit out of range", HEX.replace("speed_max = 6.0 ", "speed_max = 0.0 "),
     "vehicle.speed_max: 0 is out of range (valid: a number > 0 and <= 30)"),
    ("missing model", HEX.replace('plant = "mujoco"', 'plant = "mujoco"\nmodel = "nowhere.xml"'),
     "model: file 'nowhere.xml' not found"),
    ("kinematic velocity disturbance on vehicles", HEX + "\n[disturbance]\nsin = [0.4, 0.5, 0.0]\n",
     "disturbance: is a velocity disturbance of the kinematic plant"),
]


@pytest.mark.parametrize("name, text, fragment", BAD_VEHICLE_INPUTS, ids=[b[0] for b in BAD_VEHICLE_INPUTS])
def test_bad_vehicle_scenario_gives_one_line_error_and_exit_2(tmp_path, name, text, fragment):
    sc = write_toml(tmp_path, text)
    r = cli("run", sc, "--out", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ptf-mujoco: error: {sc}: "), r.stderr
    assert fragment in lines[0]
    assert not (tmp_path / "out" / "summary.json").exists()


def test_extends_missing_and_cyclic_are_rejected(tmp_path):
    a = write_toml(tmp_path, 'extends = "b.toml"\n', "a.toml")
    with pytest.raises(ScenarioError, match=r"a\.toml: extends: 'b\.toml' not found"):
        load_scenario(a)
    write_toml(tmp_path, 'extends = "a.toml"\n', "b.toml")
    with pytest.raises(ScenarioError, match="a cycle"):
        load_scenario(a)


def test_crash_is_detected_named_and_still_recorded(tmp_path):
    # losing a whole rotor flips the vehicle: the run stops, names it and the time,
    # and what was computed (summary and recording) is kept, marked failed
    sc = write_toml(tmp_path, "duration = 4.0\n"
                    "[faults]\nrotor_loss = { follower = 2, rotor = 3, fraction = 1.0, start = 1.0 }\n",
                    extends="hexagon_case1.toml")
    out = tmp_path / "out"
    r = cli("run", sc, "--out", out)
    assert r.returncode == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "failed" and s["runs"][0]["status"] == "failed"
    assert "follower2" in s["reason"] and "t = 1." in s["reason"]
    assert (out / "trace.rrd").stat().st_size > 0
    assert "FAILED" in r.stderr


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """One ``run`` of Example 1 case 1 cut to 50 ms, seed 7: (scenario file, output folder, process)."""
    tmp = tmp_path_factory.mktemp("short_run")
    sc = write_toml(tmp, shortened("paper_example1_case1.toml", 0.05))
    return sc, tmp / "o", cli("run", sc, "--out", tmp / "o", "--seed", "7")


def test_normal_run_is_marked_ok_with_seed_versions_and_hash(short_run, tmp_path):
    sc, out, r = short_run
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "ok" and s["seed"] == 7
    assert len(s["scenario_sha256"]) == 64
    assert s["versions"]["mujoco"] and s["versions"]["ptf-mujoco"]
    cli("run", sc, "--out", tmp_path / "o2", "--seed", "8")
    assert json.loads((tmp_path / "o2" / "summary.json").read_text())["scenario_sha256"] != s["scenario_sha256"]


def test_existing_results_are_not_overwritten_without_force(short_run, tmp_path):
    sc, done, r = short_run
    assert r.returncode == 0, r.stderr
    out = tmp_path / "o"
    shutil.copytree(done, out)  # the results of a finished run, in a folder of this test's own
    before = (out / "summary.json").read_text()
    r = cli("run", sc, "--out", out)
    assert r.returncode == 2 and "--force" in r.stderr
    assert (out / "summary.json").read_text() == before
    assert cli("run", sc, "--out", out, "--force").returncode == 0


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL])
def test_a_run_killed_midway_leaves_no_complete_looking_file(tmp_path, sig):
    # 200 s of flight take well over 10 s of wall time; the kill lands 2 s in
    sc = write_toml(tmp_path, "duration = 200.0\n", extends="hexagon_case2.toml")
    out = tmp_path / "o"
    proc = start_cli("run", sc, "--out", out)
    deadline = time.time() + 60
    while not out.exists() and time.time() < deadline:  # the folder appears once input is validated
        time.sleep(0.05)
    time.sleep(2.0)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    proc.send_signal(sig)
    proc.communicate(timeout=60)
    assert proc.returncode != 0
    assert not (out / "summary.json").exists()
    assert not (out / "trace.rrd").exists()


def test_a_failed_json_write_leaves_neither_the_file_nor_a_temporary(tmp_path, monkeypatch):
    from ptf_mujoco.base import io

    target = tmp_path / "summary.json"

    def explode(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(io.json, "dump", explode)
    with pytest.raises(OSError, match="disk full"):
        io.write_json_atomic(target, {"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_same_seed_gives_bit_identical_trajectories_and_another_seed_does_not():
    sc = load_scenario(SCENARIOS / "hexagon_wind.toml", duration=1.0)
    a = run_controller(sc, sc.controllers[0]).result
    b = run_controller(sc, sc.controllers[0]).result
    np.testing.assert_array_equal(a.follower_pos, b.follower_pos)
    np.testing.assert_array_equal(a.extras["wind"], b.extras["wind"])
    c = run_controller(dataclasses.replace(sc, seed=1), sc.controllers[0]).result
    assert not np.array_equal(a.extras["wind"], c.extras["wind"])


# ----------------------------------------------------------------------------- faults
FAULT_T = 14.0  # every fault scenario injects at t = 14 s, after T_p = 7 s


def flight(name):
    """The scenario ``name`` (hexagon_case1 or a file of scenarios/faults/) and its first
    controller's run, flown once over 18 s (read-only arrays)."""
    f = shared_flight(f"{name}.toml" if name == "hexagon_case1" else f"faults/{name}.toml", duration=18.0)
    return f.scenario, f.run


def error_after(run, t0, t1=np.inf):
    t = run.result.t
    e = max_error(run.result)
    return e[(t >= t0) & (t < t1)].max()


def test_rotor_loss_degrades_the_formation_but_it_recovers():
    _, base = flight("hexagon_case1")
    _, run = flight("rotor_loss")
    assert run.ok
    # the follower with 60 % less thrust on one rotor is knocked out of its slot...
    assert error_after(run, FAULT_T, FAULT_T + 2) > 1.5 * error_after(base, FAULT_T, FAULT_T + 2)
    # ...and the integrators bring it back within the 0.10 m requirement
    assert error_after(run, 17.0) <= 0.10


def test_link_drop_that_keeps_the_tree_is_reported_as_such():
    _, run = flight("link_drop")
    (d,) = run.summary_record.faults
    assert d.breaks_spanning_tree is False and d.unreachable == ()
    assert run.metrics.max_error_after_tp <= 0.10


def test_link_drop_that_breaks_the_tree_names_the_cut_off_followers():
    _, base = flight("hexagon_case1")
    _, run = flight("link_drop_tree")
    (d,) = run.summary_record.faults
    assert d.breaks_spanning_tree is True and d.unreachable == (4, 5, 6)
    # summary.json writes it as before: one entry of link_drops under faults
    assert run.summary()["faults"]["link_drops"][0]["unreachable"] == [4, 5, 6]

    def follower_error(r, i, t0, t1):
        t = r.result.t
        sel = (t >= t0) & (t < t1)
        return np.linalg.norm(r.result.xi[sel, i - 1], axis=1).max()

    # Cut off from the leader for 2 s (14-16 s), followers 4-6 lose the only path to p_0
    # (positions only, as in the paper); follower 4 carries on with follower 3's reference
    # predicted at its last rate, which this leader (accelerating at up to 2 m/s^2) leaves:
    # the prediction is off by more than half of the 2.35 m the leader's own constant-velocity
    # prediction misses it by over the drop (test_link_bridge), the tracking layer lagging it...
    assert follower_error(run, 4, FAULT_T, 16.0) > 0.5 * 2.35
    # once the link is back (16 s) the references find the leader again: two seconds later
    # the error is below a third of its peak (the full recovery, to 0.10 m, takes 2.2 s)
    assert follower_error(run, 4, 17.9, 18.01) < follower_error(run, 4, FAULT_T, 16.5) / 3
    assert follower_error(base, 4, FAULT_T, 16.0) <= 0.10


def test_measurement_noise_and_latency_cost_accuracy():
    _, base = flight("hexagon_case1")
    sc, run = flight("noise_latency")
    assert sc.faults.position_noise == 0.02 and sc.faults.latency == 0.05
    assert run.ok
    assert run.metrics.rms_error_after_tp > base.metrics.rms_error_after_tp


def test_gust_beyond_the_design_bound_pushes_the_formation_out_and_it_recovers():
    _, base = flight("hexagon_case1")
    sc, run = flight("strong_gust")
    assert sc.mujoco.wind.gust["amplitude"][1] == 8.0 and sc.d_max == 0.5
    assert run.ok
    # the gust pushes: the error rises by more than 2 cm (ten times its sample-to-sample
    # change in the undisturbed flight) over the intact run in the same window...
    assert error_after(run, FAULT_T, FAULT_T + 3) > error_after(base, FAULT_T, FAULT_T + 3) + 0.02
    # ...and the formation is back within the 0.10 m requirement after it
    assert error_after(run, FAULT_T + 3) <= 0.10


def test_an_error_from_an_extended_base_names_the_file_it_came_from(tmp_path):
    write_toml(tmp_path, "duration = -1.0\n", "base.toml", extends="paper_example1_case1.toml")
    child = write_toml(tmp_path, 'extends = "base.toml"\nname = "child"\n', "child.toml")
    with pytest.raises(ScenarioError, match=r"base\.toml: duration: -1 is out of range"):
        load_scenario(child)
    # a value set by the extending file is blamed on it, even when it breaks a base's table
    broken = write_toml(tmp_path, "[graph]\nleader_links = [0, 0, 0, 0, 0, 0]\n", "broken.toml",
                        extends="paper_example1_case1.toml")
    with pytest.raises(ScenarioError, match=r"broken\.toml: graph: graph has no directed spanning tree"):
        load_scenario(broken)

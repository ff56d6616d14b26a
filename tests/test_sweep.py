"""ptf-mujoco sweep: reproducible runs, resumption, validation, statistics, backends.

The sweeps here fly the quick kinematic base (scenarios/sweeps/kinematic_base.toml,
about 0.25 s a run) and, once, two 1-s MuJoCo runs.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, SCENARIOS, SWEEPS, start_cli, write_toml

from ptf_mujoco.sweep import run as sw
from ptf_mujoco.sweep import stats
from ptf_mujoco.cli import main

TINY = SWEEPS / "tiny_kinematic.toml"
SAMPLES = 2  # 2 samples x 4 groups = 8 runs


def _without_wall(path: Path) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    col = rows[0].index("wall_s")
    return [r[:col] + r[col + 1:] for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The tiny sweep flown once in this process (one worker)."""
    out = tmp_path_factory.mktemp("sweep") / "ref"
    assert sw.run_sweep(TINY, out=out, workers=1, samples=SAMPLES, stream=io.StringIO()) == 0
    return out


def test_outputs(reference):
    header = (reference / "runs.csv").read_text().splitlines()[0].split(",")
    for col in ("sample", "graph", "tp", "controller", "seed", "faults", "status", "reason", "settling_time",
                "settled_by_tp", "max_error_after_tp", "detour", "min_separation", "min_hull_separation", "feasible",
                "predicted_settling", "min_feasible_tp", "energy", "saturation_fraction", "wall_s",
                "p1_x", "p6_y"):
        assert col in header
    rows = _without_wall(reference / "runs.csv")
    assert len(rows) == 1 + 4 * SAMPLES
    summary = json.loads((reference / "sweep.json").read_text())
    assert len(summary["groups"]) == 4 and summary["samples"] == SAMPLES
    assert summary["sweep_sha256"] and summary["versions"]["numpy"]
    for g in summary["groups"]:
        assert g["runs"] == SAMPLES and g["ok"] + g["failed"] == SAMPLES
        f = g["settled_by_tp_fraction"]
        assert f["low"] <= f["value"] <= f["high"]
        assert set(g["settling_time"]) == {"p50", "p90", "p99", "max"}
        assert (reference / g["worst"]["folder"] / "summary.json").is_file()
    for name in ("settling.png", "start_vs_settling.png"):
        assert (reference / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_same_file_same_runs_any_worker_count(reference, tmp_path):
    out = tmp_path / "two"
    assert sw.run_sweep(TINY, out=out, workers=2, samples=SAMPLES, stream=io.StringIO()) == 0
    assert _without_wall(out / "runs.csv") == _without_wall(reference / "runs.csv")
    assert _groups(out) == _groups(reference)


def test_common_random_numbers(reference):
    rows = list(csv.DictReader(io.StringIO((reference / "runs.csv").read_text())))
    starts = {}
    for r in rows:
        p = tuple(r[k] for k in r if k.startswith("p") and k[1:2].isdigit())
        assert starts.setdefault(r["sample"], p) == p  # the same start in every group


def _wait_for_rows(path: Path, proc: subprocess.Popen, n: int, timeout: float = 300.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if path.is_file() and path.read_text().count("\n") >= 1 + n:
            return
        time.sleep(0.02)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as in a background job: the command must undo it


@pytest.mark.parametrize("how", ["kill", "interrupt"])
def test_resume_after_stop(reference, tmp_path, how):
    out = tmp_path / how
    proc = start_cli("sweep", TINY, "--out", out, "--workers", 1, "--samples", SAMPLES,
                     cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                     start_new_session=True, preexec_fn=_ignore_sigint if how == "interrupt" else None)
    _wait_for_rows(out / "runs.csv", proc, 2)
    stopped = proc.poll() is None
    if stopped:
        os.kill(proc.pid, signal.SIGKILL if how == "kill" else signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    if stopped and how == "interrupt":
        assert proc.returncode == 130
        assert len(err.strip().splitlines()) == 1 and "--resume" in err
    if stopped:
        assert len(_without_wall(out / "runs.csv")) < 1 + 4 * SAMPLES  # some runs are missing
    assert main(["sweep", str(TINY), "--out", str(out), "--workers", "1", "--samples", str(SAMPLES),
                 "--resume"]) == 0
    assert _without_wall(out / "runs.csv") == _without_wall(reference / "runs.csv")
    assert _groups(out) == _groups(reference)


def test_resume_reads_a_file_from_before_the_detour_column(reference, tmp_path):
    # the reference sweep's state and its first three rows, written without the detour
    # column (as before it existed): --resume keeps those rows, with an empty detour, and
    # flies the other five, which are the reference's to the bit
    out = tmp_path / "old"
    out.mkdir()
    (out / ".sweep-state.json").write_text((reference / ".sweep-state.json").read_text())
    ref = list(csv.reader(io.StringIO((reference / "runs.csv").read_text())))
    col = ref[0].index("detour")
    (out / "runs.csv").write_text("".join(sw._csv_line(r[:col] + r[col + 1:]) for r in ref[:4]))
    assert main(["sweep", str(TINY), "--out", str(out), "--workers", "1", "--samples", str(SAMPLES),
                 "--resume"]) == 0
    got = _without_wall(out / "runs.csv")
    want = _without_wall(reference / "runs.csv")
    assert got[0] == want[0] and got[4:] == want[4:]
    assert [r[col] for r in got[1:4]] == ["", "", ""] and all(r[col] != "" for r in want[1:])
    assert [r[:col] + r[col + 1:] for r in got[1:4]] == [r[:col] + r[col + 1:] for r in want[1:4]]
    # each group's detour statistics count the runs that have one: 4 groups, 2 samples
    assert [g["detour_runs"] for g in _groups(out)] == [1, 1, 1, 2]
    # any other header is another sweep's
    (out / "runs.csv").write_text("".join(sw._csv_line(r[:col - 1] + r[col + 1:]) for r in ref[:4]))
    assert main(["sweep", str(TINY), "--out", str(out), "--workers", "1", "--samples", str(SAMPLES),
                 "--resume"]) == 2


def _groups(out: Path) -> list[dict]:
    return json.loads((out / "sweep.json").read_text())["groups"]


def test_refuses_results_without_force_or_resume(reference, capsys):
    assert main(["sweep", str(TINY), "--out", str(reference), "--samples", str(SAMPLES)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and "--resume" in err


GOOD_STARTS = "[starts]\nhorizontal_radius = 2.0\nmin_spacing = 0.1\n"
BAD = {
    "unknown key": ("sampels = 3\n" + GOOD_STARTS, "sampels", "did you mean 'samples'"),
    "negative radius": ("samples = 2\n[starts]\nhorizontal_radius = -1.0\n", "starts.horizontal_radius", "range"),
    "radius not a number": ("samples = 2\n[starts]\nhorizontal_radius = \"6\"\n", "starts.horizontal_radius", "number"),
    "unknown graph": ("samples = 2\n" + GOOD_STARTS + "[vary]\ngraph = [\"ring\"]\n", "vary.graph", "ring"),
    "unknown controller": ("samples = 2\n" + GOOD_STARTS + "[vary]\ncontrollers = [\"pft\"]\n", "vary.controllers",
                           "did you mean 'ptf'"),
    "spacing beyond the packing bound": ("samples = 2\n[starts]\nhorizontal_radius = 1.0\nmin_spacing = 3.0\n",
                                         "starts.min_spacing", "packing bound"),
    "spacing that random draws cannot reach": (
        "samples = 2\n[starts]\nhorizontal_radius = 1.0\nmin_spacing = 1.3\n", "starts.min_spacing", "draws"),
    "altitude on a 2-D base": ("samples = 2\n[starts]\nhorizontal_radius = 1.0\naltitude = [1, 2]\n",
                               "starts.altitude", "2-D"),
    "graph without a spanning tree": (
        "samples = 2\n" + GOOD_STARTS + "[vary]\ngraph = [\"cut\"]\n[graphs.cut]\n"
        "laplacian = [[0,0,0,0,0,0],[0,0,0,0,0,0],[0,-1,1,0,0,0],[0,0,-1,1,0,0],[0,0,0,-1,1,0],[0,0,0,0,-1,1]]\n"
        "leader_links = [1,0,0,0,0,0]\n", "graphs.cut", "follower"),
    "duration off the sample grid": ("samples = 2\nduration = 1.00005\n" + GOOD_STARTS, "duration", "multiple"),
    "tp out of range": ("samples = 2\n" + GOOD_STARTS + "[vary]\ntp = [0.0]\n", "vary.tp", "range"),
    # vary.sensing: each entry checked as a scenario's [sensing] table, the error naming the entry
    "sensing not a list": ("samples = 2\n" + GOOD_STARTS + "[vary]\nsensing = \"mocap\"\n", "vary.sensing",
                           "list of [sensing] tables"),
    "sensing entry not a table": ("samples = 2\n" + GOOD_STARTS + "[vary]\nsensing = [3]\n", "vary.sensing[0]",
                                  "must be a table"),
    "sensing negative noise": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\npreset = \"ideal\"\n"
                               "[[vary.sensing]]\npreset = \"ideal\"\nposition_noise = -0.01\n",
                               "vary.sensing[1].position_noise", "(valid: a number >= 0)"),
    "sensing latency beyond the duration": ("samples = 2\nduration = 2.0\n" + GOOD_STARTS +
                                            "[[vary.sensing]]\nlatency = 3.0\n", "vary.sensing[0].latency",
                                            "(valid: a number >= 0 and <= 2)"),
    "sensing loss of every sample": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\nloss = 1.0\n",
                                     "vary.sensing[0].loss", "(valid: a number >= 0 and < 1)"),
    "sensing unknown key": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\npositon_noise = 0.01\n",
                            "vary.sensing[0].positon_noise", "did you mean 'position_noise'"),
    "sensing unknown preset": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\npreset = \"rkt\"\n",
                               "vary.sensing[0].preset", "did you mean 'rtk'"),
    "sensing on a kinematic base": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\npreset = \"mocap\"\n",
                                    "vary.sensing[0]", "plant = 'mujoco'"),
    "sensing twice the same": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\npreset = \"ideal\"\n"
                               "[[vary.sensing]]\nposition_noise = 0.0\n", "vary.sensing[1]",
                               "vary.sensing[0]'s"),
    "sensing label twice": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\nlabel = \"a\"\n"
                            "[[vary.sensing]]\nlabel = \"a\"\nlatency = 0.0\n", "vary.sensing[1].label",
                            "distinct labels"),
    "sensing label not a name": ("samples = 2\n" + GOOD_STARTS + "[[vary.sensing]]\nlabel = \"a b\"\n",
                                 "vary.sensing[0].label", "cannot name a group"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_sweep_file(tmp_path, capsys, case):
    text, field, words = BAD[case]
    path = write_toml(tmp_path, f'base = "{SWEEPS / "kinematic_base.toml"}"\n' + text, "bad.toml")
    out = tmp_path / "out"
    t0 = time.monotonic()
    assert main(["sweep", str(path), "--out", str(out)]) == 2
    assert time.monotonic() - t0 < 60  # an impossible spacing is reported, not searched for ever
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"ptf-mujoco: error: {path}: {field}:"), err
    assert words in err, err
    assert not out.exists()


def test_starts_spaced_inside_the_region():
    s = sw.load_sweep(SWEEPS / "hexagon_envelope.toml", samples=30)
    starts, leader = s.plan.starts, s.leader_position
    assert starts.shape == (30, 6, 3)
    pts = np.concatenate([np.broadcast_to(leader, (30, 1, 3)), starts], axis=1)
    d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1)
    d[:, np.arange(7), np.arange(7)] = np.inf
    assert d.min() >= 1.0
    assert np.linalg.norm(starts[..., :2] - leader[:2], axis=-1).max() <= 6.0
    assert starts[..., 2].min() >= 1.5 and starts[..., 2].max() <= 5.0
    assert list(dict.fromkeys(g.graph for g in s.plan.groups)) == ["base", "chain", "ring", "path"]
    # start k depends on (seed, k) only: a longer sweep begins with the same starts
    assert np.array_equal(sw.load_sweep(SWEEPS / "hexagon_envelope.toml", samples=5).plan.starts, starts[:5])


def test_wilson_interval():
    # 8 of 10 at 95 %: p = 0.8, z = 1.96: centre (0.8 + z^2/20) / (1 + z^2/10) = 0.71674,
    # half-width z / (1 + z^2/10) * sqrt(0.016 + z^2/400) = 0.22658
    low, high = stats.wilson(8, 10)
    assert low == pytest.approx(0.49016, abs=2e-5) and high == pytest.approx(0.94332, abs=2e-5)
    assert stats.wilson(0, 5)[0] == 0.0 and stats.wilson(5, 5)[1] == 1.0
    assert stats.wilson(0, 0) is None


def test_quantiles_keep_never():
    q = stats.quantiles([1.0, 2.0, math.inf, 3.0])
    assert q == {"p50": 2.0, "p90": math.inf, "p99": math.inf, "max": math.inf}


#: A sensing sweep on the hexagon: the sensors of the groups, as the file gives them.
SENSING_SWEEP = """
name = "sensing_cells"
samples = 2
seed = 3
duration = 1.0
[starts]
around = "slots"
horizontal_radius = 1.0
altitude = 0.5
min_spacing = 1.0
[[vary.sensing]]
preset = "ideal"
[[vary.sensing]]
preset = "rtk"
position_noise = 0.04
latency = 0.1
[[vary.sensing]]
preset = "mocap"
rate = 50.0
label = "slow_mocap"
[[vary.sensing]]
preset = "uwb"
loss = 0.2
imu_noise = 0.1
"""


def _sensing_sweep(folder: Path, base: str = "hexagon_case1.toml", text: str = SENSING_SWEEP) -> Path:
    return write_toml(folder, f'base = "{SCENARIOS / base}"\n' + text, "sensing_cells.toml")


def test_vary_sensing_groups_fly_the_sensor_given(tmp_path):
    from ptf_mujoco.scenario.spec import SensingSpec

    s = sw.load_sweep(_sensing_sweep(tmp_path))
    groups = s.plan.groups
    assert s.varied == ("sensing",) and len(groups) == 4
    # the sensors expected, typed in from the sweep file above and the presets' figures in
    # docs/sensing.md (mocap 1 mm / 10 ms / 100 Hz, rtk 2 cm / 50 ms / 10 Hz, uwb 10 cm /
    # 20 ms / 50 Hz, accelerometer 0.35 m/s^2): not read back from PRESETS
    expected = [
        SensingSpec(preset="ideal", position_noise=0.0, latency=0.0, rate=None, loss=0.0, imu_noise=None),
        SensingSpec(preset="rtk", position_noise=0.04, latency=0.1, rate=10.0, loss=0.0, imu_noise=0.35),
        SensingSpec(preset="mocap", position_noise=0.001, latency=0.01, rate=50.0, loss=0.0, imu_noise=0.35),
        SensingSpec(preset="uwb", position_noise=0.1, latency=0.02, rate=50.0, loss=0.2, imu_noise=0.1),
    ]
    names = ["ideal/0mm/0ms/100Hz", "rtk/40mm/100ms/10Hz", "slow_mocap", "uwb/100mm/20ms/50Hz/loss0.2/imu0.1"]
    plain = sw.load_sweep(_sensing_sweep(tmp_path, text=SENSING_SWEEP.split("[[vary.sensing]]")[0]))
    for g, spec, name in zip(groups, expected, names):
        assert g.sensing == name and g.sensing_spec == spec
        for k in range(2):
            sc = s.plan.scenario(k, g)
            assert sc.sensing == spec  # exactly the sensor given, every field
            # everything else is the plain sweep's scenario: the same start, graph and law
            other = s.plan.scenario_data(k, g)
            assert other.pop("sensing") == {f: v for f, v in dataclasses.asdict(spec).items()
                                            if f in SENSING_SWEEP.split("[[vary.sensing]]")[1 + g.index]}
            base = plain.plan.scenario_data(k, plain.plan.groups[0])
            base.pop("sensing", None)  # the base's own sensor, if it has one
            assert other == base
    # the labels and slugs name the cell: noise [mm], latency [ms], rate [Hz]
    assert groups[1].label(s.varied) == "base tp=7 ptf_vehicle sensing=rtk/40mm/100ms/10Hz"
    assert groups[2].label(s.varied) == "base tp=7 ptf_vehicle sensing=slow_mocap:mocap/1mm/10ms/50Hz"
    assert groups[1].slug(s.varied) == "01_base_tp7_ptf_vehicle_sensingrtk-40mm-100ms-10Hz"
    # a sweep that does not vary the sensor keeps the base's, and its groups' labels do not change
    g0 = plain.plan.groups[0]
    assert g0.sensing == "base" and g0.label(plain.varied) == "base tp=7 ptf_vehicle"
    from ptf_mujoco.scenario import load_scenario

    assert plain.plan.scenario(0, g0).sensing == load_scenario(SCENARIOS / "hexagon_case1.toml").sensing


@pytest.fixture(scope="module")
def hexagon(tmp_path_factory) -> Path:
    """The tiny MuJoCo sweep (2 runs of 1 s) flown once in this process (one worker)."""
    out = tmp_path_factory.mktemp("sweep") / "hex"
    assert sw.run_sweep(SWEEPS / "tiny_hexagon.toml", out=out, workers=1, stream=io.StringIO()) == 0
    return out


def test_mujoco_sweep(hexagon):
    rows = list(csv.DictReader(io.StringIO((hexagon / "runs.csv").read_text())))
    assert len(rows) == 2
    for r in rows:  # a run may fail (e.g. a collision): the sweep records it and goes on
        assert r["status"] in ("ok", "failed") and r["feasible"] in ("true", "false"), r
        assert r["status"] == "failed" or float(r["min_separation"]) > 0, r
    worst = json.loads((hexagon / "sweep.json").read_text())["groups"][0]["worst"]
    assert (hexagon / worst["recording"]).is_file()


def test_mujoco_sweep_same_rows_with_two_workers(hexagon, tmp_path):
    # the vehicle path (model, inner loop, kernels, verdict) in forked workers gives the
    # rows of the in-process run to the last digit: exact equality, no tolerance
    out = tmp_path / "hex2"
    assert sw.run_sweep(SWEEPS / "tiny_hexagon.toml", out=out, workers=2, stream=io.StringIO()) == 0
    assert _without_wall(out / "runs.csv") == _without_wall(hexagon / "runs.csv")
    assert _groups(out) == _groups(hexagon)


def _inline(table: dict) -> str:
    """A flat TOML table of strings and numbers as an inline table."""
    return "{ " + ", ".join(f"{k} = " + (f'"{v}"' if isinstance(v, str) else repr(v)) for k, v in table.items()) + " }"


def test_sensing_sweep_runs(hexagon, tmp_path):
    from ptf_mujoco.scenario import load_scenario

    # tiny_hexagon's base, starts and seeds through two sensors: the base's own [sensing]
    # table given again as a cell, and rtk at 4 cm and 100 ms
    own = load_scenario(SCENARIOS / "hexagon_case1.toml").raw.get("sensing", {"preset": "ideal"})
    text = SENSING_SWEEP.split("[[vary.sensing]]")[0] + (
        f"[vary]\nsensing = [{_inline(own)}, {_inline({'preset': 'rtk', 'position_noise': 0.04, 'latency': 0.1})}]\n")
    path = _sensing_sweep(tmp_path, text=text)
    names = [g.sensing for g in sw.load_sweep(path).plan.groups]
    out = tmp_path / "sens"
    assert sw.run_sweep(path, out=out, workers=1, stream=io.StringIO()) == 0
    rows = list(csv.DictReader(io.StringIO((out / "runs.csv").read_text())))
    assert names[1] == "rtk/40mm/100ms/10Hz"
    assert [(r["sample"], r["sensing"]) for r in rows] == [(k, c) for k in "01" for c in names]
    rtk = [r for r in rows if r["sensing"] == names[1]]
    assert all((r["sensing_noise"], r["sensing_latency"], r["sensing_rate"]) == ("0.04", "0.1", "10.0") for r in rtk)
    # the base's own sensor as a cell flies the base's runs, bit for bit: its rows are
    # tiny_hexagon's (the same base, starts and seeds) in every result column
    base = list(csv.DictReader(io.StringIO((hexagon / "runs.csv").read_text())))
    results = sw.COLUMNS[sw.COLUMNS.index("status"):sw.COLUMNS.index("wall_s")]
    same = [r for r in rows if r["sensing"] == names[0]]
    assert [[r[c] for c in results] for r in same] == [[r[c] for c in results] for r in base]
    # the rtk sensor reaches the flight: 4 cm of noise and 100 ms late moves every run
    assert all(a["min_separation"] != b["min_separation"] for a, b in zip(same, rtk))
    groups = json.loads((out / "sweep.json").read_text())["groups"]
    assert groups[1]["sensing_spec"]["cell"] == "40mm/100ms/10Hz"
    assert groups[1]["sensing_spec"]["position_noise"] == 0.04 and groups[1]["sensing_spec"]["rate"] == 10.0
    assert groups[1]["worst"]["folder"] == "worst/01_base_tp7_ptf_vehicle_sensingrtk-40mm-100ms-10Hz"
    for g in groups:
        w = g["error_within_tol"]
        assert w["tol"] == 0.10 and w["count"] <= g["runs"] == 2  # hexagon_case1's settle_tol


@pytest.mark.parametrize("method", ["fork", "spawn"])
def test_workers_warm_up_once(reference, method):
    # two runs of the tiny sweep on 2 workers, started either way
    plan = sw.load_sweep(TINY, samples=SAMPLES).plan
    tasks = plan.tasks()[:2]
    rows = {}
    report = sw._run_local(plan, tasks, 2, lambda k, gi, row: rows.__setitem__((k, gi), row), method=method)
    expected = {(int(r[0]), i % len(plan.groups)): r  # canonical order: sample-major, then the groups
                for i, r in enumerate(_without_wall(reference / "runs.csv")[1:3])}
    wall = sw.COLUMNS.index("wall_s")
    assert {key: r[:wall] + r[wall + 1:] for key, r in rows.items()} == expected  # exact, as in the file
    assert report["start_method"] == method and len(report["workers"]) == 2  # each reports its warm-up once
    assert sum(w["runs"] for w in report["workers"].values()) == len(tasks)  # every run flown once
    flown = [w["warm_up_runs"] for w in report["workers"].values()]
    # a forked worker inherits its parent's warm-up (no run of its own); a spawned one
    # flies one warm-up run per controller label, in its initializer, before its first run
    assert flown == ([0, 0] if method == "fork" else [len(plan.labels)] * 2)
    if method == "fork":
        assert report["parent_warm_up"] is not None


def test_handout_longest_first():
    plan = sw.load_sweep(TINY, samples=SAMPLES).plan
    tasks = plan.tasks()
    order = sw.handout_order(plan, tasks)
    assert sorted(order) == sorted(tasks)
    # duration 2.5 s and T_p 2.0 / 2.2 s: every verdict previews max(D, T_p) = 2.5 s, so the
    # expected lengths tie and the canonical order stays
    assert order == tasks
    from dataclasses import replace

    short = replace(plan, duration=2.1)  # now the T_p = 2.2 s groups preview longer: first
    order = sw.handout_order(short, tasks)
    tps = [plan.groups[gi].tp for _, gi in order]
    assert tps == sorted(tps, reverse=True) and order[:len(tasks) // 2] == [t for t in tasks
                                                                         if plan.groups[t[1]].tp == 2.2]


def test_ray_backend_equals_local(reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    assert sw.run_sweep(TINY, out=out, workers=2, samples=SAMPLES, backend="ray", stream=io.StringIO()) == 0
    assert _without_wall(out / "runs.csv") == _without_wall(reference / "runs.csv")


def test_ray_missing_names_the_extra(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    out = tmp_path / "noray"
    assert main(["sweep", str(TINY), "--out", str(out), "--samples", "1", "--backend", "ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "ptf-mujoco[cluster]" in err
    assert not out.exists()

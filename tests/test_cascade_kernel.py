"""The compiled inner loop (numba) against the numpy reference of CascadeController."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ptf_controllers.cascade import NO_JIT_ENV, CascadeController, design_inner_loop
from ptf_controllers.params import VehicleParams

ROOT = Path(__file__).resolve().parent.parent
from conftest import X2  # noqa: E402  (the X2-class vehicle, typed in: no MuJoCo needed)

#: Largest difference allowed between the backends on one update (a few ulp of 13 N).
TOL = 1e-12
MODES = ("velocity", "velocity_weights", "velocity_yaw", "position", "position_ff_measured")


@pytest.fixture(scope="module", params=[0.02, 0.0], ids=["motor_tau=20ms", "no_motor_lag"])
def setup(request: pytest.FixtureRequest):
    params = VehicleParams(**X2, motor_tau=request.param)
    return params, design_inner_loop(params, sample_time=0.002)


def _pair(params, design, m: int, monkeypatch: pytest.MonkeyPatch, **kw):
    """A numba-backed and a numpy-backed controller of the same configuration."""
    monkeypatch.delenv(NO_JIT_ENV, raising=False)
    fast = CascadeController(design, params, n_vehicles=m, **kw)
    monkeypatch.setenv(NO_JIT_ENV, "1")
    ref = CascadeController(design, params, n_vehicles=m, **kw)
    monkeypatch.delenv(NO_JIT_ENV)
    return fast, ref


def _random_state(rng: np.random.Generator, m: int, scale: float):
    pos = rng.normal(scale=2.0, size=(m, 3))
    vel = rng.normal(scale=scale, size=(m, 3))
    axis = rng.normal(size=(m, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, min(0.35 * scale, 2.5), size=m)
    quat = np.hstack([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis])
    quat *= rng.uniform(0.9, 1.1, size=(m, 1))  # not normalised: the law normalises
    omega = rng.normal(scale=0.5 * scale, size=(m, 3))
    return pos, vel, quat, omega


def _compare(a: CascadeController, b: CascadeController, out_a, out_b) -> float:
    """Largest difference of every output and state; flags must agree exactly."""
    worst = float(np.max(np.abs(out_a[0] - out_b[0])))
    assert np.array_equal(out_a[1], out_b[1])
    for name in ("integrator", "prefilter", "rotor_estimate", "vel_cmd_limited", "acc_des",
                 "wrench"):
        worst = max(worst, float(np.max(np.abs(getattr(a, name) - getattr(b, name)))))
    for name in ("speed_limited", "tilt_limited", "thrust_limited"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    return worst


@pytest.mark.parametrize("m", [1, 7, 25])
@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("scale", [1.0, 6.0], ids=["moderate", "saturating"])
def test_kernel_matches_numpy_reference(setup, m, mode, scale, monkeypatch):
    pytest.importorskip("numba")
    params, design = setup
    kw = {"setpoint_weight": np.linspace(0.2, 1.0, m)} if mode == "velocity_weights" else {}
    fast, ref = _pair(params, design, m, monkeypatch, **kw)
    assert fast.backend == "numba" and ref.backend == "numpy"
    rng = np.random.default_rng(1000 * m + int(scale))
    worst = 0.0
    flags_seen = np.zeros(3, dtype=bool)
    for k in range(120):
        pos, vel, quat, omega = _random_state(rng, m, scale)
        cmd = rng.normal(scale=3.0 * scale, size=(m, 3))
        kwargs: dict = {}
        vel_cmd = cmd
        if mode.startswith("position"):
            kwargs = {"pos_ref": pos + cmd, "vel_ref": rng.normal(size=(m, 3))}
            vel_cmd = None
        if mode == "velocity_yaw":
            kwargs["yaw_ref"] = rng.uniform(-math.pi, math.pi, size=m) if k % 2 else 0.7
        if mode == "position_ff_measured":
            kwargs["acc_ff"] = rng.normal(scale=scale, size=(m, 3))
            kwargs["rotor_thrust"] = rng.uniform(0.0, 13.0, size=(m, 4))
        dt = 0.001 if k % 40 == 0 else 0.002
        out_a = fast.step(pos, vel, quat, omega, vel_cmd, dt, **kwargs)
        out_b = ref.step(pos, vel, quat, omega, vel_cmd, dt, **kwargs)
        worst = max(worst, _compare(fast, ref, out_a, out_b))
        flags_seen |= [fast.speed_limited.any(), fast.tilt_limited.any(), fast.thrust_limited.any()]
    assert worst <= TOL
    if scale > 1.0:
        assert flags_seen.all()  # the saturating case did exercise every limit


def test_kernel_handles_reset_and_returns_fresh_arrays(setup, monkeypatch):
    pytest.importorskip("numba")
    params, design = setup
    m = 7
    fast, ref = _pair(params, design, m, monkeypatch)
    rng = np.random.default_rng(3)
    kept = []
    for k in range(30):
        pos, vel, quat, omega = _random_state(rng, m, 1.0)
        if k == 15:
            thrust0 = rng.uniform(2.0, 4.0, size=(m, 4))
            mask = np.arange(m) % 2 == 0
            for c in (fast, ref):
                c.reset(velocity=vel, rotor_thrust=thrust0, mask=mask)
        cmd = rng.normal(scale=2.0, size=(m, 3))
        out_a = fast.step(pos, vel, quat, omega, cmd, 0.002)
        out_b = ref.step(pos, vel, quat, omega, cmd, 0.002)
        assert _compare(fast, ref, out_a, out_b) <= TOL
        kept.append((out_a[0], out_a[0].copy()))
    for live, frozen in kept:  # a later update never overwrites an earlier result
        assert np.array_equal(live, frozen)


def test_kernel_rejects_wrong_mode_arguments_like_the_reference(setup, monkeypatch):
    pytest.importorskip("numba")
    params, design = setup
    fast, _ = _pair(params, design, 2, monkeypatch)
    z = np.zeros((2, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (2, 1))
    with pytest.raises(ValueError):
        fast.step(z, z, q, z, None, 0.002)
    with pytest.raises(ValueError):
        fast.step(z, z, q, z, z, 0.002, pos_ref=z)
    with pytest.raises(ValueError):
        fast.step(z, z, q, z, np.zeros((3, 3)), 0.002)  # wrong number of rows


def test_backend_attribute_names_the_path_that_runs(setup, monkeypatch):
    params, design = setup
    monkeypatch.setenv(NO_JIT_ENV, "1")
    assert CascadeController(design, params, n_vehicles=1).backend == "numpy"
    monkeypatch.delenv(NO_JIT_ENV)
    try:
        import numba  # noqa: F401
    except ImportError:
        expected = "numpy"
    else:
        expected = "numba"
    assert CascadeController(design, params, n_vehicles=1).backend == expected


def test_environment_variable_selects_numpy_in_a_fresh_process():
    code = (
        "from ptf_controllers.cascade import CascadeController, design_inner_loop\n"
        "from ptf_controllers.params import VehicleParams\n"
        f"p = VehicleParams(**{X2!r}, motor_tau=0.02)\n"
        "c = CascadeController(design_inner_loop(p), p, n_vehicles=3)\n"
        "import sys\n"
        "print(c.backend, 'numba' in sys.modules)\n"
    )
    env = dict(os.environ, **{NO_JIT_ENV: "1"})
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["numpy", "False"]


def test_importing_the_controller_module_does_not_import_numba():
    code = "import sys, ptf_controllers.cascade; print('numba' in sys.modules)"
    env = {k: v for k, v in os.environ.items() if k != NO_JIT_ENV}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    assert out.stdout.strip() == "False"


# ---- the plant's compiled step (ptf_mujoco.plant_kernel) ------------------------------------------------------


def _drag_reference(air, qpos, qvel, linear, quadratic):
    """The numpy drag: ptf_mujoco.wind.DragModel along the body axes of each row."""
    from ptf_controllers.cascade import quat_to_rotmat

    from ptf_mujoco.aero import DragModel

    drag = DragModel(linear=linear, quadratic=quadratic)
    return drag.force(air, qvel[:, :3], rotation=quat_to_rotmat(qpos[:, 3:]))


@pytest.mark.parametrize("m", [1, 7, 25])
@pytest.mark.parametrize("still", [True, False], ids=["still_air", "wind"])
def test_compiled_drag_matches_the_numpy_drag_model(m, still):
    pytest.importorskip("numba")
    from ptf_mujoco import plant_kernel as kern
    from ptf_mujoco.aero import X2_LINEAR_DRAG, X2_QUADRATIC_DRAG

    rng = np.random.default_rng(7 * m + still)
    worst = 0.0
    for coeffs in ((X2_LINEAR_DRAG, X2_QUADRATIC_DRAG), (rng.uniform(0, 1, 3), rng.uniform(0, 0.1, 3))):
        drag = np.ascontiguousarray(np.stack([np.broadcast_to(c, 3) for c in coeffs]), dtype=float)
        for _ in range(50):
            pos, vel, quat, omega = _random_state(rng, m, 6.0)
            qpos = np.hstack([pos, quat])
            qvel = np.hstack([vel, omega])
            air = np.zeros((m, 3)) if still else rng.normal(scale=5.0, size=(m, 3))
            xfrc = np.full((m, 3), np.nan)
            kern.drag_forces(qpos, qvel, air, drag, xfrc)
            ref = _drag_reference(air, qpos, qvel, drag[0], drag[1])
            worst = max(worst, float(np.max(np.abs(xfrc - ref))))
    assert worst <= TOL  # forces up to ~10 N: a few ulp
    # at rest in still air: exactly no force
    qpos = np.hstack([np.zeros((m, 3)), quat])
    xfrc = np.full((m, 3), np.nan)
    kern.drag_forces(qpos, np.zeros((m, 6)), np.zeros((m, 3)), drag, xfrc)
    assert np.all(xfrc == 0.0)


def test_plant_inner_step_writes_drag_plus_the_followers_force_disturbance(setup, monkeypatch):
    pytest.importorskip("numba")
    params, design = setup
    m = 7
    fast, _ = _pair(params, design, m, monkeypatch)
    from ptf_mujoco.plant_kernel import plant_inner_step
    rng = np.random.default_rng(11)
    pos, vel, quat, omega = _random_state(rng, m, 2.0)
    qpos, qvel = np.hstack([pos, quat]), np.hstack([vel, omega])
    drag = np.array([[0.59, 0.59, 0.0], [0.018, 0.018, 0.036]])
    air = rng.normal(scale=3.0, size=(m, 3))
    blocks = 8
    ref = np.ascontiguousarray(rng.normal(size=(3, blocks, 3)))
    force = np.ascontiguousarray(rng.normal(size=(blocks, 3)))
    k = 5
    for rows in (force, np.zeros((0, 3))):
        ks = fast.kernel_state(0.002)
        thrust = ks.thrust
        xfrc = np.full((m, 3), np.nan)
        ctrl = np.zeros((m, 4))
        plant_inner_step(ks.par, ks.kv, qpos, qvel, np.zeros((2, m, 3)), ref, k, ks.flags | ks.kernel.F_ACC_FF,
                         0.002, ks.integrator, ks.prefilter, ks.rotor_estimate, thrust, ks.status, ks.out,
                         np.zeros(m), ctrl, np.array([np.inf, 0.0, 0.0, 1.0]), 0.0, xfrc, rows, air, drag)
        expected = _drag_reference(air, qpos, qvel, drag[0], drag[1])
        if rows.shape[0]:
            expected[1:] += rows[k]  # the leader (row 0) gets drag only
        np.testing.assert_allclose(xfrc, expected, rtol=0, atol=TOL)
        assert np.array_equal(ctrl, thrust)

"""What the test modules share: paths, the paper's graph, the X2 vehicle, random vehicle
states, the command line, scenario files, a synthetic run, and the flights that several
tests read.

Plain names are imported by the modules (``from conftest import SCENARIOS, cli``); the
fixtures are requested by name. Nothing heavy is imported here at collection: the project's
modules are imported inside the functions that need them.
"""

from __future__ import annotations

import functools
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
SWEEPS = SCENARIOS / "sweeps"
DATA = ROOT / "tests" / "data"

PAPER_L = [
    [2, -1, 0, 0, 0, -1],
    [-1, 1, 0, 0, 0, 0],
    [0, -1, 1, 0, 0, 0],
    [0, 0, -1, 1, 0, 0],
    [0, 0, 0, -1, 1, 0],
    [0, 0, 0, 0, -1, 1],
]
PAPER_B = [1, 0, 1, 0, 0, 0]

# The X2-class vehicle of models/quad_swarm.xml, typed in so controller tests need no
# MuJoCo (tests/test_model.py checks the model against these numbers).
X2 = dict(
    mass=1.325,
    inertia=(0.03593, 0.02469, 0.060528),
    gravity=9.81,
    rotor_xy=((-0.14, -0.18), (-0.14, 0.18), (0.14, 0.18), (0.14, -0.18)),
    yaw_coeff=(0.0201, -0.0201, 0.0201, -0.0201),
    thrust_min=0.0,
    thrust_max=13.0,
)

#: The rotor lags [s] the controller tests are run with: the model's 20 ms, and none.
MOTOR_TAUS = (0.02, 0.0)


# ============================================================================ graph and vehicle
@pytest.fixture
def paper_topology():
    from ptf_controllers.graph import Topology

    return Topology.from_laplacian(PAPER_L, PAPER_B)


def x2_params(motor_tau: float):
    """The typed-in X2 (:data:`X2`) with rotor lag ``motor_tau`` [s]: a VehicleParams."""
    from ptf_controllers.params import VehicleParams

    return VehicleParams(**X2, motor_tau=motor_tau)


@pytest.fixture(scope="module", params=MOTOR_TAUS, ids=["motor_tau=20ms", "no_motor_lag"])
def vehicle(request: pytest.FixtureRequest):
    """The X2 vehicle, once with the model's 20 ms rotor lag and once without (no MuJoCo)."""
    return x2_params(request.param)


@pytest.fixture(scope="module")
def lagged_vehicle():
    """The X2 vehicle with its 20 ms rotor lag, so every attitude gain (ka too) is designed."""
    return x2_params(MOTOR_TAUS[0])


@pytest.fixture(scope="module")
def model():
    """The committed swarm model, compiled (models/quad_swarm.xml)."""
    from ptf_mujoco.vehicle.model import load_model

    return load_model()


@pytest.fixture(scope="module")
def index(model):
    """Vectorised state access for ``model``."""
    from ptf_mujoco.vehicle.model import SwarmIndex

    return SwarmIndex.from_model(model)


# ============================================================================ random states
def random_vehicle_state(rng: np.random.Generator, m: int, scale: float = 1.0, *,
                         unnormalised: bool = False) -> tuple[np.ndarray, ...]:
    """A random state of ``m`` vehicles for the inner loop, drawn from ``rng``.

    Parameters
    ----------
    rng : numpy.random.Generator
        The draws, in this order: positions, velocities, rotation axes, angles, (norm
        factors,) body rates.
    m : int
        Number of vehicles.
    scale : float, optional
        Spread of the velocities [m/s] and of the body rates (0.5 scale rad/s); the tilt
        is uniform in [0, min(0.35 scale, 2.5)] rad (0.35 rad, about 20 deg, at scale 1),
        any heading.
    unnormalised : bool, optional
        Scale each quaternion by a factor uniform in [0.9, 1.1] (one more draw, after the
        angles): the controllers normalise what they are given.

    Returns
    -------
    pos : (m, 3) ndarray
        Positions [m], standard deviation 2 m.
    vel : (m, 3) ndarray
        Velocities [m/s].
    quat : (m, 4) ndarray
        Orientations, w x y z.
    omega : (m, 3) ndarray
        Body rates [rad/s].
    """
    pos = rng.normal(scale=2.0, size=(m, 3))
    vel = rng.normal(scale=scale, size=(m, 3))
    axis = rng.normal(size=(m, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0.0, min(0.35 * scale, 2.5), size=m)
    quat = np.hstack([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis])
    if unnormalised:
        quat *= rng.uniform(0.9, 1.1, size=(m, 1))
    omega = rng.normal(scale=0.5 * scale, size=(m, 3))
    return pos, vel, quat, omega


def hexagon_offsets(radius: float = 1.5, phase: float = 0.0) -> np.ndarray:
    """(6, 3) slots of the hexagon scenarios [m]: radius ``radius`` [m], slot j at
    ``phase`` + 60 j deg [rad], alternately 0.25 m above and below the centre."""
    ang = phase + np.arange(6) * np.pi / 3
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), 0.25 * (-1.0) ** np.arange(6)], axis=1)


@pytest.fixture
def compiled_backend(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled kernels on, whatever the environment says (``PTF_MUJOCO_NO_JIT`` unset)."""
    from ptf_controllers.cascade import NO_JIT_ENV

    monkeypatch.delenv(NO_JIT_ENV, raising=False)


# ============================================================================ the command line
def cli(*args: Any, cwd: str | Path | None = None, env: dict | None = None,
        timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """``python -m ptf_mujoco.cli ARGS`` in a fresh process, run to its end.

    Every argument is passed as ``str(arg)``; stdout and stderr come back as text. The
    process runs in ``cwd`` with ``env`` (default: this process's) and is killed after
    ``timeout`` [s] (subprocess.TimeoutExpired fails the test).
    """
    return subprocess.run([sys.executable, "-m", "ptf_mujoco.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)


def start_cli(*args: Any, cwd: str | Path | None = None, env: dict | None = None,
              **popen: Any) -> subprocess.Popen[str]:
    """``python -m ptf_mujoco.cli ARGS`` started in the background, for a test that stops it.

    stdout and stderr are pipes read as text (``proc.communicate()``); ``popen`` goes to
    subprocess.Popen (``start_new_session``, ``preexec_fn``).
    """
    return subprocess.Popen([sys.executable, "-m", "ptf_mujoco.cli", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)


# ============================================================================ scenario files
def write_toml(folder: Path, text: str, name: str = "s.toml", *, extends: str | Path | None = None) -> Path:
    """Write ``text`` to ``folder / name`` and return that path.

    With ``extends`` (a file of scenarios/, as ``"hexagon_case1.toml"``, or any path) the
    file begins with ``extends = "<its absolute path>"``, so that it reads the same from
    any folder.
    """
    if extends is not None:
        text = f'extends = "{SCENARIOS / extends}"\n' + text
    path = folder / name
    path.write_text(text)
    return path


_DURATION_LINE = re.compile(r"^duration = [^\s#]+", re.MULTILINE)


def shortened(file: str, duration: float) -> str:
    """The text of ``scenarios/<file>`` with its top-level ``duration = ...`` [s] set to
    ``duration`` (the rest of the file, comments included, as it is).

    Raises
    ------
    ValueError
        The file does not have exactly one such line.
    """
    text = (SCENARIOS / file).read_text()
    new, count = _DURATION_LINE.subn(f"duration = {duration!r}", text)
    if count != 1:
        raise ValueError(f"scenarios/{file}: duration: {count} top-level lines 'duration = ...' (valid: exactly 1)")
    return new


# ============================================================================ a synthetic run
def make_run(k: int = 200, n: int = 6, *, extras: bool = True, velocities: bool = True, dim: int = 3):
    """A RunResult made up, not flown: the leader on a circle, followers on a hexagon
    around it converging to their slots.

    Parameters
    ----------
    k : int, optional
        Number of samples, 0.01 s apart (t = 0 to (k - 1) 0.01 s).
    n : int, optional
        Number of followers.
    extras : bool, optional
        The MuJoCo plant's extras: ``quat`` (k, n+1, 4), ``rotor_thrust`` (k, n+1, 4) [N]
        (0.60-0.63 N), ``saturated`` (k, n) (follower 1 over the first k // 4 samples),
        ``wind`` (k, n+1, 3) [m/s] (1.5, 0, 0.2) everywhere, ``vel_cmd`` (k, n, dim) [m/s]
        (equal to u); none when False.
    velocities : bool, optional
        ``follower_vel`` and ``leader_vel`` [m/s]; None when False.
    dim : int, optional
        2 or 3 spatial dimensions.
    """
    from ptf_mujoco.flight.result import RunResult

    dt = 0.01
    t = np.arange(k) * dt
    leader = np.stack([2.0 * np.cos(0.3 * t), 2.0 * np.sin(0.3 * t), 1.0 + 0.1 * t], axis=1)
    ang = np.arange(n) * 2.0 * np.pi / n
    h = np.stack([np.cos(ang), np.sin(ang), 0.2 * (-1.0) ** np.arange(n)], axis=1)
    phase = t[:, None, None] + np.arange(n)[None, :, None]
    wobble = 0.3 * np.exp(-t)[:, None, None] * np.sin(phase)
    followers = leader[:, None, :] + h[None] + wobble
    vel = np.gradient(followers, t, axis=0)
    u = vel + 0.05
    leader, followers, h, u, vel = (a[..., :dim] for a in (leader, followers, h, u, vel))
    ex: dict[str, np.ndarray] = {}
    if extras:
        quat = np.zeros((k, n + 1, 4))
        quat[..., 0] = np.cos(0.1 * t)[:, None]
        quat[..., 3] = np.sin(0.1 * t)[:, None]
        sat = np.zeros((k, n), dtype=bool)
        sat[: k // 4, 0] = True
        ex = {
            "quat": quat,
            "rotor_thrust": 0.6 + 0.01 * np.arange(4)[None, None, :] * np.ones((k, n + 1, 1)),
            "saturated": sat,
            "wind": np.tile([1.5, 0.0, 0.2], (k, n + 1, 1)),
            "vel_cmd": u.copy(),
        }
    return RunResult(
        controller="ptf",
        t=t,
        leader_pos=leader,
        follower_pos=followers,
        offsets=h,
        u=u,
        follower_vel=vel if velocities else None,
        leader_vel=np.gradient(leader, t, axis=0) if velocities else None,
        extras=ex,
    )


# ============================================================================ shared flights
@dataclass(frozen=True)
class SharedFlight:
    """One scenario flown once for every test that reads it.

    Attributes
    ----------
    scenario : Scenario
        What was flown, as ``load_scenario`` gave it.
    plant : Plant
        The plant it was flown on (``make_plant(scenario)``), every controller from the
        same initial state, as ``run_scenario`` flies them.
    runs : tuple of ControllerRun
        The runs, in the order of the scenario's ``[[controllers]]``. Their arrays are
        read-only: a test that changes one works on a copy of its own.
    """

    scenario: Any
    plant: Any
    runs: tuple

    @property
    def run(self):
        """The first controller's run (the only one of the hexagon scenarios)."""
        return self.runs[0]

    @property
    def by_label(self) -> dict:
        """The runs by their controllers' labels."""
        return {r.spec.label: r for r in self.runs}


def shared_flight(file: str, *, duration: float | None = None, overrides: dict | None = None,
                  labels: tuple[str, ...] | None = None) -> SharedFlight:
    """``scenarios/<file>`` flown once in this test process, and the same flight ever after.

    The scenario is ``load_scenario(SCENARIOS / file, overrides=overrides,
    duration=duration)`` (its own seed); every controller (or those labelled ``labels``)
    flies on one plant, as ``run_scenario`` flies them. The flights are kept for the life
    of the process under (file, duration, overrides, labels, backend): the backend is the
    compiled one unless ``PTF_MUJOCO_NO_JIT`` is set when the flight is asked for.

    Under pytest-xdist (``-n auto --dist loadscope``) each worker is a process of its own:
    a flight is flown once per worker that runs a test asking for it, and a module or
    class whose tests share one runs on one worker.

    Parameters
    ----------
    file : str
        A scenario file relative to scenarios/ (``"hexagon_case1.toml"``,
        ``"faults/rotor_loss.toml"``).
    duration : float, optional
        Replaces the scenario's duration [s].
    overrides : dict, optional
        ``load_scenario``'s overrides of the "ptf" controllers (``tp``, ``gamma``, ``alpha``).
    labels : tuple of str, optional
        Fly only the controllers with these labels.
    """
    from ptf_controllers.cascade import NO_JIT_ENV

    key_overrides = tuple(sorted((overrides or {}).items()))
    key_labels = None if labels is None else tuple(sorted(labels))
    return _fly_once(file, duration, key_overrides, key_labels, bool(os.environ.get(NO_JIT_ENV)))


@functools.cache
def _fly_once(file: str, duration: float | None, overrides: tuple, labels: tuple | None,
              numpy_backend: bool) -> SharedFlight:
    """The one cache of :func:`shared_flight` (``numpy_backend`` keys it; the environment flies it)."""
    from ptf_mujoco.flight.runner import make_plant, run_controller
    from ptf_mujoco.scenario import load_scenario

    scenario = load_scenario(SCENARIOS / file, overrides=dict(overrides) or None, duration=duration)
    plant = make_plant(scenario)
    runs = tuple(run_controller(scenario, spec, plant) for spec in scenario.controllers
                 if labels is None or spec.label in labels)
    for run in runs:
        result = run.result
        for array in (result.t, result.leader_pos, result.follower_pos, result.offsets, result.u,
                      result.follower_vel, result.leader_vel, *result.extras.values()):
            if isinstance(array, np.ndarray):
                array.flags.writeable = False
    return SharedFlight(scenario, plant, runs)


def ideal_sensing(scenario):
    """``scenario`` with its followers measuring the true state ([sensing] preset "ideal"): for
    tests of the plant, the run loop and the compiled paths as they fly without a sensor (the
    hexagon scenarios fly motion capture, which tests/test_sensing*.py test)."""
    import dataclasses

    from ptf_mujoco.scenario.sensing import PRESETS

    return dataclasses.replace(scenario, sensing=PRESETS["ideal"])


def record_segment_exits(monkeypatch) -> list:
    """Spy on ``flight_kernel.Segments.fly``: the list returned fills with each call's exit
    reason (DONE, BOOK, TABLE, NOT_FINITE), the compiled run of periods otherwise unchanged."""
    from ptf_mujoco.flight import flight_kernel

    seen: list = []
    real = flight_kernel.Segments.fly

    def fly(self, k, j):
        out = real(self, k, j)
        seen.append(out[0])
        return out

    monkeypatch.setattr(flight_kernel.Segments, "fly", fly)
    return seen


@functools.lru_cache(maxsize=None)
def _sweep_plan(path: str):
    from ptf_mujoco.sweep.run import load_sweep

    return load_sweep(path).plan


def fly_sweep_start(path, sample: int, graph: str):
    """Start ``sample`` of a sweep file, flown on ``graph`` in MuJoCo: (scenario, ControllerRun)."""
    from ptf_mujoco.flight.runner import make_plant, run_controller

    plan = _sweep_plan(str(path))
    group = next(g for g in plan.groups if g.graph == graph)
    sc = plan.scenario(sample, group)
    return sc, run_controller(sc, sc.controllers[0], make_plant(sc))

"""The exact hull distances and the contact count read by compiled code (ptf_mujoco.plant.plant_kernel).

Inside a compiled run of law periods, the pairs whose bounding spheres come within the
margin get MuJoCo's exact distance through ``mj_kinematics`` and ``mj_geomDistance``
called by address, and MuJoCo's contact count ``ncon`` is read through a view of the
``mjData`` field. These are the same C functions on the same state as the Python path
(``MujocoPlant._exact_separation``, ``data.ncon``), so the tests ask for equality, not a
tolerance.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest
from conftest import SCENARIOS, ideal_sensing

from ptf_mujoco.flight.runner import make_plant, run_controller
from ptf_mujoco.plant import plant_kernel as kern
from ptf_mujoco.scenario import load_scenario

pytestmark = pytest.mark.skipif(bool(os.environ.get("PTF_MUJOCO_NO_JIT")), reason="compiled code only")


def _plant():
    sc = ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml", duration=0.5))
    plant = make_plant(sc)
    plant.reset()
    assert plant.period_kernel() is not None and plant.exact_args is not None
    return plant


def _scatter(plant, rng, spread: float) -> None:
    """Put the vehicles at random level positions within ``spread`` of (0, 0, 3) m and update the kinematics."""
    m, d = plant.model, plant.data
    n = plant.index.n_vehicles
    q = d.qpos.reshape(n, 7)
    q[:, :3] = (0.0, 0.0, 3.0) + rng.uniform(-spread, spread, (n, 3)) * (1.0, 1.0, 0.3)
    q[:, 3:] = (1.0, 0.0, 0.0, 0.0)
    mujoco.mj_forward(m, d)


def test_the_contact_count_view_is_mujocos_ncon_in_every_state():
    # 60 random packings from apart to interpenetrating: the view reads what the
    # bindings report, contacts or none (both occur, or the test would prove nothing)
    plant = _plant()
    view = plant.ncon
    rng = np.random.default_rng(5)
    seen = set()
    for spread in np.linspace(0.2, 3.0, 60):
        _scatter(plant, rng, spread)
        assert int(view[0]) == plant.data.ncon
        seen.add(plant.data.ncon > 0)
    assert seen == {True, False}


def test_compiled_exact_distances_equal_the_python_ones():
    # 40 random packings with pairs inside the margin: the same smallest distance, pair
    # and time, bit for bit (the same C calls on the same state)
    plant = _plant()
    rng = np.random.default_rng(11)
    kin, dist, model, data = plant.exact_args
    n_compared = 0
    for _ in range(40):
        _scatter(plant, rng, 1.2)
        pos = plant.data.qpos.reshape(-1, 7)[:, :3]
        diff = pos[plant._pair_i] - pos[plant._pair_j]
        gap = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - plant._pair_rsum
        close = np.flatnonzero(gap < plant.HULL_MARGIN)
        if not close.size:
            continue
        n_compared += 1
        plant._sep_exact = (np.inf, -1, np.nan)
        plant._exact_separation(close.tolist(), gap)
        best = np.array([np.inf, -1.0, np.nan])
        buf = np.zeros(gap.size, dtype=np.int64)
        buf[:close.size] = close
        kern.exact_separation(kin, dist, model, data, buf, close.size, gap, plant._pair_rsum, plant.geom_start,
                              plant.geom_ab, plant.t, best)
        assert (best[0], int(best[1])) == plant._sep_exact[:2]
        assert best[2] == plant._sep_exact[2] or (np.isnan(best[2]) and np.isnan(plant._sep_exact[2]))
    assert n_compared >= 30


def test_hexagon_case1s_close_start_stays_in_compiled_code_and_is_measured_exactly():
    # hexagon_case1 starts with pairs inside the margin (its first 0.3 s): those periods
    # no longer hand back to Python (one compiled call flies the whole second), and the
    # report is still the exact distance
    from unittest import mock

    from ptf_mujoco.flight import flight_kernel

    sc = ideal_sensing(load_scenario(SCENARIOS / "hexagon_case1.toml", duration=1.0))
    real = flight_kernel.Segments.fly
    with mock.patch.object(flight_kernel.Segments, "fly", autospec=True, side_effect=real) as spy:
        run = run_controller(sc, sc.controllers[0], make_plant(sc))
    assert spy.call_count == 1
    assert run.extra["min_hull_separation_exact"] is True

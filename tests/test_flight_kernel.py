"""Runs of law periods in one compiled call (ptf_mujoco.flight.flight_kernel) against the run loop's Python path.

The compiled runs do the run loop's operations in its order, so every array of the run
(trajectories, commands, samples, the plant's extras) and every entry of its summary
must be the same bit for bit as when every period goes through Python. The cases cover
pairs within the separation margin (the start of hexagon_case1: their exact distances
are taken in compiled code), the exits back to Python: the end of the plant's plan table
(hexagon_case1 flown with the least block, 1024 inner steps, 2.048 s at the default
rates; a plant sizes it to its whole run otherwise) and a collision (hexagon_unfiltered,
no filter: the command kernel without it); and 25 vehicles (hexagon_rings24).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from conftest import SCENARIOS, ideal_sensing, record_segment_exits

from ptf_mujoco.flight.runner import make_plant, run_controller
from ptf_mujoco.scenario import load_scenario

pytestmark = pytest.mark.skipif(bool(os.environ.get("PTF_MUJOCO_NO_JIT")),
                                reason="compares the compiled runs of periods with the Python loop")

FIELDS = ("t", "leader_pos", "follower_pos", "u", "follower_vel", "leader_vel")


def _both(name: str, duration: float, monkeypatch):
    from ptf_mujoco.flight import flight_kernel

    sc = ideal_sensing(load_scenario(SCENARIOS / f"{name}.toml", duration=duration))
    plant = make_plant(sc)
    if name == "hexagon_case1":  # the least block of the plan: its tables end within the run
        plant.REFERENCE_BLOCK = 1024
    calls = []
    real = flight_kernel.segments_for

    def counted(*a, **k):
        seg = real(*a, **k)
        calls.append(seg is not None)
        return seg

    monkeypatch.setattr(flight_kernel, "segments_for", counted)
    fast = run_controller(sc, sc.controllers[0], plant)
    monkeypatch.setattr(flight_kernel, "segments_for", lambda *a, **k: None)
    slow = run_controller(sc, sc.controllers[0], plant)
    assert calls == [True]  # the compiled runs did fly the first
    return fast, slow


@pytest.mark.parametrize("name, duration", [("hexagon_case1", 4.5), ("hexagon_case2", 2.5),
                                            ("hexagon_unfiltered", 1.0), ("hexagon_rings24", 1.0)])
def test_compiled_runs_of_periods_give_the_python_loops_run_bit_for_bit(name, duration, monkeypatch):
    fast, slow = _both(name, duration, monkeypatch)
    for f in FIELDS:
        assert np.array_equal(getattr(fast.result, f), getattr(slow.result, f)), f
    assert list(fast.result.extras) == list(slow.result.extras)
    for key, arr in slow.result.extras.items():
        assert arr.dtype == fast.result.extras[key].dtype and np.array_equal(fast.result.extras[key], arr), key
    # as JSON text: NaN entries (no error after T_p in a run shorter than T_p) compare equal
    assert json.dumps(fast.summary(), sort_keys=True, default=str) == json.dumps(slow.summary(), sort_keys=True,
                                                                                  default=str)


def test_the_cases_reach_every_exit(monkeypatch):
    # the comparison above means something only if the runs did hand back to Python:
    # hexagon_case1 starts with pairs within the margin, 4.5 s crosses two plan tables
    # (2.048 s each), and hexagon_unfiltered collides (README: within 0.4 s)
    from ptf_mujoco.flight import flight_kernel

    seen = record_segment_exits(monkeypatch)
    for name, duration in (("hexagon_case1", 4.5), ("hexagon_unfiltered", 1.0)):
        sc = ideal_sensing(load_scenario(SCENARIOS / f"{name}.toml", duration=duration))
        plant = make_plant(sc)
        plant.REFERENCE_BLOCK = 1024  # the least block: tables end at 2.048 s and 4.096 s
        run = run_controller(sc, sc.controllers[0], plant)
    assert run.extra["reason"].startswith("collision: ")
    assert {flight_kernel.BOOK, flight_kernel.TABLE, flight_kernel.DONE} <= set(seen)

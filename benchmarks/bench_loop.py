"""How close the formation loop runs to bare MuJoCo: one process, one scenario.

Run by hand (not a test)::

    python benchmarks/bench_loop.py [--quick] [--repeats R] [--scenario FILE]

Times, each as the median of ``R`` repeats:

1. **bare physics**: ``mj_step`` on the scenario's model (``models/quad_swarm.xml``)
   with fixed hover controls, for the scenario's number of physics steps, in one
   ``mj_step(nstep=...)`` call (the floor no controller can go below);
2. **loop**: the full scenario with recording off (``runner.run_scenario``: plant
   reset, formation law, inner loop, sampling, metrics and feasibility report);
3. **loop + recording**: 2 plus ``record.record_run`` of every run to a temporary
   ``.rrd`` file.

run interleaved (1, 2, 3, 1, 2, 3, ...) so that a noisy machine's drifts hit all three
alike. Prints seconds, microseconds per physics step, the real-time factor (simulated /
wall time) and the ratios 2/1 and 3/2, with ``nproc`` and the CPU model.
Gains are designed once (python-control, in-process cache) in an untimed warm-up.
``--quick`` shortens the scenario to 4 s.

A last line times the **plant alone**: ``MujocoPlant.step`` with a fixed hover command
(zero velocity for the followers, the leader on its plan) over the scenario's law
periods, interleaved with bare physics again, as the ratio plant / bare physics (the
cost of the inner loop, drag, checks and separation tracking on top of ``mj_step``),
the median of the ratios of each repeat's two runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_SCENARIO = ROOT / "scenarios" / "hexagon_case1.toml"


def cpu_model() -> str:
    """CPU model name from ``/proc/cpuinfo`` (``platform.processor()`` elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def median_time(fn: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """Median and all wall-clock times [s] of ``repeats`` calls of ``fn``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def bare_physics(scenario) -> Callable[[], None]:
    """A callable that steps the scenario's model ``scenario.n_steps`` times at hover."""
    import mujoco

    from ptf_mujoco.vehicle import SwarmIndex, load_model, swarm_params

    model = load_model(scenario.mujoco.model)
    model.opt.timestep = scenario.dt
    index = SwarmIndex.from_model(model)
    params = swarm_params(model, index)
    data = mujoco.MjData(model)
    n = scenario.n_steps

    def run() -> None:
        mujoco.mj_resetData(model, data)
        pos = np.vstack([scenario.leader_position, scenario.follower_positions])
        index.set_poses(data, pos, np.array([1.0, 0.0, 0.0, 0.0]))
        hover = np.full((index.n_vehicles, 4), params.hover_thrust)
        index.set_controls(data, hover)
        index.set_rotor_states(data, hover)
        mujoco.mj_step(model, data, nstep=n)

    return run


def plant_alone(scenario) -> Callable[[], None]:
    """A callable that resets a ``MujocoPlant`` and steps it over the scenario's law periods.

    The followers' velocity command is zero (hover) throughout; the leader flies its
    plan. No law, no sampling: only the plant's work per period.
    """
    from ptf_mujoco.mujoco_plant import MujocoPlant

    plant = MujocoPlant(scenario)
    n_periods = int(round(scenario.duration / plant.dt))
    hover = np.zeros((scenario.n_followers, 3))

    def run() -> None:
        plant.reset()
        for _ in range(n_periods):
            plant.step(hover)

    return run


def print_plant_alone(scenario, repeats: int) -> None:
    """Time :func:`plant_alone` interleaved with :func:`bare_physics`; print the ratio."""
    from ptf_mujoco.mujoco_plant import MujocoPlant

    bare, plant = bare_physics(scenario), plant_alone(scenario)
    plant()  # untimed: loads (or compiles) the plant's kernels
    tb, tp = [], []
    for _ in range(repeats):
        tb.append(median_time(bare, 1)[0])
        tp.append(median_time(plant, 1)[0])
    b, p = statistics.median(tb), statistics.median(tp)
    ratio = statistics.median(x / y for x, y in zip(tp, tb))  # each repeat against its own bare run
    probe = MujocoPlant(scenario)
    path = ("one compiled call per law period" if probe._period_kernel() is not None else
            "one compiled call per inner step" if probe._compiled() is not None else "numpy")
    print(f"plant alone (MujocoPlant.step, hover command, {path}): {p:.3f} s against bare physics "
          f"{b:.3f} s; ratio plant / bare physics (median of the repeats' ratios): {ratio:.2f}")


def main(argv: list[str] | None = None) -> int:
    """Command-line entry; prints the table, returns 0."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorten the scenario to 4 s")
    ap.add_argument("--repeats", type=int, default=5, help="repeats per measurement (median)")
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="a MuJoCo scenario")
    args = ap.parse_args(argv)

    from ptf_mujoco.record import record_run
    from ptf_mujoco.runner import run_scenario
    from ptf_mujoco.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.quick:
        scenario = dataclasses.replace(scenario, duration=4.0)
    n_steps = scenario.n_steps
    print(f"nproc {os.cpu_count()}, CPU {cpu_model()}, python {platform.python_version()}, "
          f"numpy {np.__version__}")
    import mujoco

    print(f"mujoco {mujoco.__version__}; scenario {scenario.name}: {scenario.duration:g} s simulated, "
          f"{n_steps} physics steps of {scenario.dt * 1e3:g} ms, inner loop "
          f"{scenario.mujoco.inner_dt * 1e3:g} ms, law {scenario.mujoco.outer_dt * 1e3:g} ms, "
          f"{scenario.n_followers + 1} vehicles; median of {args.repeats}")

    t0 = time.perf_counter()
    run_scenario(dataclasses.replace(scenario, duration=0.1))  # designs the gains (cached)
    warm = time.perf_counter() - t0

    tmp = tempfile.TemporaryDirectory(prefix="ptf-bench-")
    edges = scenario.topology.edges()

    def loop() -> None:
        run_scenario(scenario)

    def loop_rec() -> None:
        for i, r in enumerate(run_scenario(scenario)):
            record_run(r.result, Path(tmp.name) / f"trace{i}.rrd", edges=edges,
                       slot_offsets=scenario.offsets)

    # interleaved (bare, loop, loop + recording) per repeat, so slow drifts of a noisy
    # machine hit all three alike
    labels = ("bare physics", "loop, no recording", "loop + recording")
    fns = (bare_physics(scenario), loop, loop_rec)
    times: list[list[float]] = [[], [], []]
    for _ in range(args.repeats):
        for i, fn in enumerate(fns):
            times[i].append(median_time(fn, 1)[0])
    rows = [(label, statistics.median(ts), ts) for label, ts in zip(labels, times)]
    tmp.cleanup()

    print(f"warm-up (gain design, python-control import, numba load or compile): {warm:.2f} s, untimed")
    from ptf_mujoco.mujoco_plant import MujocoPlant

    probe = MujocoPlant(scenario)
    fused = probe._compiled() is not None
    print(f"inner loop backend: {probe.ctrl.backend}"
          f"{' (one compiled call per inner step)' if fused else ''}; "
          f"set PTF_MUJOCO_NO_JIT=1 for the numpy reference")
    print(f"{'':22s} {'seconds':>8s} {'us/step':>8s} {'RT factor':>9s}   all runs [s]")
    for i, (label, med, times) in enumerate(rows, 1):
        print(f"{i}. {label:19s} {med:8.3f} {med / n_steps * 1e6:8.1f} {scenario.duration / med:9.1f}   "
              + " ".join(f"{t:.3f}" for t in times))
    b, l, r = (row[1] for row in rows)
    print(f"ratio 2/1 (loop / bare physics): {l / b:.2f}")
    print(f"ratio 3/2 (recording on / off):  {r / l:.3f}")
    print_plant_alone(scenario, args.repeats)
    return 0


if __name__ == "__main__":
    sys.exit(main())

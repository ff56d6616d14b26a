"""CPU per call of the collision-avoidance layer (``SafetyFilter.__call__``) on a flight's own states,
leader-anchored and anchored elsewhere, against one bare MuJoCo physics step.

Run by hand (not a test)::

    python benchmarks/bench_backstop.py [--scenario FILE] [--start K] [--kappa K] [--repeats 7]

The states: the scenario's first controller (default ``scenarios/hexagon_paced.toml``:
seven vehicles on paced references with the CBF filter) is flown once per anchor --
``leader`` (the filter without an anchor: every row relative to the leader's velocity),
``plan`` (paced specs only: each follower's planned velocity) and ``measured`` (each
follower's measured velocity) -- and every call its filter gets in the flight (one a
law period; the verdict's previews left out) is kept: positions, nominal commands, the
leader's velocity and the anchor. ``--start K`` flies from the K-th start of
``scenarios/sweeps/hexagon_envelope_paced.toml`` (the paced sweep's draws; its base-graph
group of ``--tp``, 7 s by default) instead of the scenario's own; ``--kappa`` replaces the filter's barrier rate. A period *binds* where
the filter changes a follower's command (``report.modified``).

The timings, each the best of ``--repeats`` loops, every loop one pass over a flight's
states in their order, interleaved (physics, then each case in turn, repeat after
repeat) so that a noisy machine's drifts hit all alike:

* **physics step**: ``bench_loop.bare_physics`` -- ``mj_step`` at hover, the scenario's
  model, ``--physics-steps`` steps in one call -- per step: the reference;
* for every flight, ``anchor=None`` (the present filter) and, for ``plan`` and
  ``measured``, the flight's own anchors, each on the compiled kernel (numba) and on the
  numpy reference (DAQP for the QPs), made with the flown filter's parameters.

It prints a markdown table: per case the periods, how many bind, microseconds per call
over all periods and over the binding ones, each also as a ratio to one physics step,
and numpy / numba. The law runs every ``outer_dt / dt`` physics steps (10 on the hexagon
scenarios), so a ratio of r to a physics step is r / 10 of a law period's physics.
Wall-clock (``time.perf_counter``), like bench_safety.py: loops of microsecond calls.
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_loop import bare_physics, cpu_model  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)

from ptf_controllers.safety import SafetyFilter  # noqa: E402

DEFAULT_SCENARIO = ROOT / "scenarios" / "hexagon_paced.toml"
STARTS = ROOT / "scenarios" / "sweeps" / "hexagon_envelope_paced.toml"
#: Largest difference allowed between the two backends' commands [m/s] (tests/test_safety_kernel.py's).
BACKENDS_AGREE = 1e-9


@dataclasses.dataclass
class States:
    """The calls one flight's filter got, in order: (K, N+1, 3), (K, N, 3), (K, 3), (K, N, 3) or None."""

    anchor: str
    p: np.ndarray
    v_nom: np.ndarray
    v0: np.ndarray
    anchors: np.ndarray | None
    filt: SafetyFilter

    def subset(self, keep: np.ndarray) -> States:
        """The states where ``keep`` is True."""
        return States(self.anchor, self.p[keep], self.v_nom[keep], self.v0[keep],
                      None if self.anchors is None else self.anchors[keep], self.filt)


def fly_and_keep(scenario, spec) -> States:
    """Fly ``spec`` on ``scenario`` with a spy on ``SafetyFilter.__call__``; keep the flight's own calls."""
    from ptf_mujoco.flight.runner import make_plant, run_controller

    calls = []
    orig = SafetyFilter.__call__

    def spy(self, p, v_nom, v0, anchor=None):
        calls.append((self, np.array(p, float), np.array(v_nom, float), np.array(v0, float),
                      None if anchor is None else np.array(anchor, float)))
        return orig(self, p, v_nom, v0, anchor)

    SafetyFilter.__call__ = spy
    try:
        run = run_controller(scenario, spec, make_plant(scenario))
    finally:
        SafetyFilter.__call__ = orig
    if not calls:
        raise SystemExit(f"{scenario.name} {spec.label}: its filter was never called (safety = 'cbf'?)")
    filt = calls[-1][0]  # the flight's filter: the verdict's previews fly their own, before it
    mine = [c for c in calls if c[0] is filt]
    anchors = None if mine[0][4] is None else np.stack([c[4] for c in mine])
    m = run.summary_record.metrics
    print(f"flight with anchor {spec.safety_anchor or 'default'}: {run.summary_record.status}, settled "
          f"{m.settling_time:.2f} s, detour {m.detour:.2f} m, {len(mine)} filter calls")
    return States(spec.safety_anchor, np.stack([c[1] for c in mine]), np.stack([c[2] for c in mine]),
                  np.stack([c[3] for c in mine]), anchors, filt)


def twin(filt: SafetyFilter, backend: str, kappa: float | None) -> SafetyFilter:
    """A filter with ``filt``'s parameters (as realise builds it) on ``backend``."""
    vertical = filt.vertical_spacing if filt.vertical_spacing is not None else filt.vertical_scale
    return SafetyFilter(filt.distance, kappa=filt.kappa if kappa is None else kappa, vertical_scale=vertical,
                        sensing_range=filt.sensing_range, speed_max=filt.speed_max, vspeed_max=filt.vspeed_max,
                        sides=filt.sides, backend=backend)


def one_pass(filt: SafetyFilter, s: States, anchored: bool):
    """A callable: the filter on every state of ``s`` in order."""
    p, v_nom, v0 = s.p, s.v_nom, s.v0
    a = s.anchors if anchored else [None] * len(p)

    def run():
        for k in range(len(p)):
            filt(p[k], v_nom[k], v0[k], a[k])

    return run


def outputs(filt: SafetyFilter, s: States, anchored: bool) -> tuple[np.ndarray, np.ndarray]:
    """The filtered commands of every state and whether the call changed any follower's command."""
    out, binds = [], []
    for k in range(len(s.p)):
        out.append(filt(s.p[k], s.v_nom[k], s.v0[k], s.anchors[k] if anchored else None))
        binds.append(bool(filt.report.modified.any()))
    return np.stack(out), np.array(binds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="a MuJoCo scenario with safety = 'cbf'")
    ap.add_argument("--start", type=int, default=None, help="fly from this start of the paced sweep's draws")
    ap.add_argument("--tp", type=float, default=7.0, help="with --start: the sweep's group of this T_p [s]")
    ap.add_argument("--kappa", type=float, default=None, help="time the filter with this barrier rate [1/s]")
    ap.add_argument("--repeats", type=int, default=7, help="timing loops; the best is kept")
    ap.add_argument("--physics-steps", type=int, default=2000, help="physics steps per reference loop")
    args = ap.parse_args(argv)

    from ptf_mujoco.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.start is not None:
        from ptf_mujoco.sweep.plan import load_sweep

        plan = load_sweep(STARTS, samples=args.start + 1).plan
        group = next((g for g in plan.groups if g.graph == "base" and g.tp == args.tp), None)
        if group is None:
            raise SystemExit(f"--tp {args.tp:g}: {STARTS.name} has no base-graph group of that T_p")
        scenario = plan.scenario(args.start, group)
    spec = scenario.controllers[0]
    anchors = ["leader", "measured"] + (["plan"] if spec.realisation == "paced" else [])
    flights = [fly_and_keep(scenario, dataclasses.replace(spec, safety_anchor=a)) for a in anchors]
    filt = flights[0].filt
    filters = {"numba": twin(filt, "numba", args.kappa), "numpy": twin(filt, "numpy", args.kappa)}
    if filters["numba"].backend != "numba":
        del filters["numba"]
        print("numba is not importable: the numpy backend only")

    cases = {}  # (flight anchor, call, backend) -> (flight, anchored, binding mask)
    for s in flights:
        for anchored in ([False] if s.anchors is None else [False, True]):
            call = f"anchor={s.anchor}" if anchored else "anchor=None"
            got = {}
            for backend, f in filters.items():
                got[backend] = outputs(f, s, anchored)  # the first call also compiles (or loads) the kernel
                cases[(s.anchor, call, backend)] = (s, anchored, got[backend][1])
            if len(got) == 2:
                err = float(np.abs(got["numba"][0] - got["numpy"][0]).max())
                assert err <= BACKENDS_AGREE, (s.anchor, call, err)
                assert (got["numba"][1] == got["numpy"][1]).all(), (s.anchor, call)
    # every case twice: a pass over all its flight's periods, and one over the binding ones alone
    passes = {}
    for key, (s, anchored, binds) in cases.items():
        f = filters[key[2]]
        passes[key + ("all",)] = (one_pass(f, s, anchored), len(s.p))
        if binds.any():
            passes[key + ("binding",)] = (one_pass(f, s.subset(binds), anchored), int(binds.sum()))

    physics = bare_physics(load_scenario(args.scenario, duration=args.physics_steps * scenario.dt))
    physics()  # warm
    best = {key: np.inf for key in passes}
    best_phys = np.inf
    for _ in range(args.repeats):  # interleaved
        t0 = time.perf_counter()
        physics()
        best_phys = min(best_phys, (time.perf_counter() - t0) / args.physics_steps)
        for key, (run, n) in passes.items():
            t0 = time.perf_counter()
            run()
            best[key] = min(best[key], (time.perf_counter() - t0) / n)

    per_period = round(scenario.mujoco.outer_dt / scenario.dt)
    ref = filters["numpy"]
    print(f"\npython {platform.python_version()}, numpy {np.__version__}, {cpu_model()}; best of {args.repeats} "
          f"loops, wall clock")
    print(f"{scenario.name}: {scenario.n_followers + 1} vehicles, filter D = {ref.distance:g} m, "
          f"kappa = {ref.kappa:g} 1/s, vertical scale {ref.vertical_scale:.3g}; one physics step (mj_step at "
          f"hover, {args.physics_steps} steps) {best_phys * 1e6:.1f} us; the law runs every {per_period} steps\n")
    print("| flight's anchor | call | backend | periods | binding | us/call | / physics step | "
          "us/call binding | / physics step | numpy / numba |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for key, (s, _, binds) in cases.items():
        t = best[key + ("all",)]
        tb = best.get(key + ("binding",))
        bcell = "- | -" if tb is None else f"{tb * 1e6:.1f} | {tb / best_phys:.2f}"
        ratio = ""
        if key[2] == "numpy" and key[:2] + ("numba",) in cases:
            ratio = f"{t / best[key[:2] + ('numba', 'all')]:.1f}"
        print(f"| {key[0]} | {key[1]} | {key[2]} | {len(s.p)} | {int(binds.sum())} | {t * 1e6:.1f} | "
              f"{t / best_phys:.2f} | {bcell} | {ratio} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

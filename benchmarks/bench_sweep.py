"""Speed of ``ptf-mujoco sweep`` on the hexagon: per-run fixed cost, worker scaling, real-time factor.

    python benchmarks/bench_sweep.py [--samples 6] [--repeats 3] [--workers 2] [--rounds 3]

Three measurements, all within this one run of the script (the ratios are what count):

1. Fixed cost per run. A worker flies every run as: build the run's scenario (deep copy
   and ``parse_scenario``), construct the plant, ``run_controller``, format the row.
   The fixed cost F is what that costs whatever the run's length: the scenario, the
   plant, the row, and a run of one law period (the law's set-up and the metrics), less
   that run's feasibility verdict (``runner.feasibility_report``, timed by a wrapper).
   The verdict flies previews of the law from the run's own start over max(D, T_p), so it
   is per-run work that no cache can share; it is reported on its own. The loop time of
   a 20-s run is its run_controller time less its verdict. The whole-run times T(D1) and
   T(20 s) are printed as well, D1 = max(T_p + 1, 5) s.
2. Worker scaling: runs of scenarios/sweeps/hexagon_envelope.toml (8 s each, from a
   start that flies them in full, on each of its graphs) flown by one worker (in this process, as ``--workers 1`` does) and by a pool of N
   spawned workers. Both end to end (including the workers' start: imports, model,
   inner-loop design, the compiled kernel's cache) and in steady state (from the
   N-th finished run to the last, so each worker's first run, which pays its start, is left out).
   The two alternate over several rounds, since other work on the machine skews single rounds.
3. Aggregate real-time factor: simulated seconds flown per wall-clock second.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ptf_mujoco import sweep as sw  # noqa: E402


def full_length_sample(plan, group, duration: float, tries: int = 20) -> int:
    """The first start whose run flies the whole ``duration`` (a failed run stops early)."""
    from dataclasses import replace

    from ptf_mujoco.runner import make_plant, run_controller

    plan = replace(plan, duration=duration)
    for k in range(min(tries, plan.samples)):
        sc = plan.scenario(k, group)
        spec = next(x for x in sc.controllers if x.label == group.controller)
        s = run_controller(sc, spec, make_plant(sc)).summary()
        if s.get("status", "ok") == "ok":
            return k
        print(f"   (start {k} fails: {s.get('reason')})")
    print(f"   note: none of the first {tries} starts flies {duration:g} s without failing; timing start 0")
    return 0


_VERDICT = [0.0]  # seconds spent in runner.feasibility_report, when it can be timed


def _time_verdict() -> bool:
    """Wrap runner.feasibility_report with a timer (the run's verdict: previews flown from its start)."""
    from ptf_mujoco import runner

    inner = getattr(runner, "feasibility_report", None)
    if inner is None or getattr(inner, "_timed", False):
        return inner is not None

    def timed(*a, **kw):
        t = time.perf_counter()
        try:
            return inner(*a, **kw)
        finally:
            _VERDICT[0] += time.perf_counter() - t

    timed._timed = True
    runner.feasibility_report = timed
    return True


def per_run_times(plan, group, duration: float, repeats: int, k: int = 0) -> dict:
    """Median times [s] of the parts of one worker run of ``duration`` simulated seconds from start k."""
    from dataclasses import replace

    from ptf_mujoco.runner import make_plant, run_controller

    plan = replace(plan, duration=duration)
    parts = {"scenario": [], "plant": [], "run": [], "verdict": [], "row": [], "total": []}
    for _ in range(repeats):
        _VERDICT[0] = 0.0
        t0 = time.perf_counter()
        sc = plan.scenario(k, group)
        spec = next(x for x in sc.controllers if x.label == group.controller)
        t1 = time.perf_counter()
        plant = make_plant(sc)
        t2 = time.perf_counter()
        s = run_controller(sc, spec, plant).summary()
        t3 = time.perf_counter()
        sw.row_from_summary(plan, k, group, s, 0.0)
        t4 = time.perf_counter()
        if s.get("status", "ok") != "ok":
            print(f"   note: the {duration:g}-s run from start {k} failed: {s.get('reason')}")
        for key, val in zip(parts, (t1 - t0, t2 - t1, t3 - t2, _VERDICT[0], t4 - t3, t4 - t0)):
            parts[key].append(val)
    return {k: statistics.median(v) for k, v in parts.items()}


def _cpu() -> float:
    """CPU seconds of this process and of its finished (joined) children."""
    import resource

    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def sweep_wall(plan, tasks, workers: int) -> dict:
    """Wall time of flying ``tasks``: end to end and in steady state; CPU time used."""
    stamps = []
    c0, t0 = _cpu(), time.perf_counter()
    sw._run_local(plan, tasks, workers, lambda k, gi, row: stamps.append(time.perf_counter()))
    end, c1 = time.perf_counter(), _cpu()
    steady_runs = len(stamps) - workers
    steady = (stamps[-1] - stamps[workers - 1]) / steady_runs if steady_runs > 0 else float("nan")
    return {"wall": end - t0, "per_run_end_to_end": (end - t0) / len(tasks), "per_run_steady": steady,
            "cpu_per_run": (c1 - c0) / len(tasks)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=6, help="starts per graph for the scaling test (4 graphs)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each per-run timing")
    ap.add_argument("--workers", type=int, default=2, help="pool size to compare with one worker")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds of the scaling test")
    args = ap.parse_args()

    sweep = sw.load_sweep(ROOT / "scenarios" / "sweeps" / "hexagon_envelope.toml", samples=20)
    plan = sweep.plan
    group = plan.groups[0]
    tp = group.tp or 0.0
    import os

    jit = "numpy (PTF_MUJOCO_NO_JIT=1)" if os.environ.get("PTF_MUJOCO_NO_JIT") == "1" else "compiled if numba loads"
    print(f"hexagon_case1 runs from hexagon_envelope starts; T_p = {tp:g} s; inner loop: {jit}")
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} (other work on the machine skews the ratios)")

    timed = _time_verdict()
    per_run_times(plan, group, 0.01, 1)  # this process's start: imports, design, kernel
    d1, d2 = max(tp + 1.0, 5.0), 20.0
    k = full_length_sample(plan, group, d2)
    print(f"   timing start {k} (it flies {d2:g} s)")
    tiny = per_run_times(plan, group, 0.01, args.repeats, k)
    t1 = per_run_times(plan, group, d1, args.repeats, k)
    t2 = per_run_times(plan, group, d2, args.repeats, k)
    slope = (t2["total"] - t1["total"]) / (d2 - d1)
    fixed_fit = t1["total"] - slope * d1
    # what a run costs whatever its length: its scenario, plant, row, and the set-up inside
    # run_controller (a run of one law period, less its verdict's previews)
    direct = tiny["scenario"] + tiny["plant"] + tiny["row"] + tiny["run"] - (tiny["verdict"] if timed else 0.0)
    loop20 = t2["run"] - (t2["verdict"] if timed else 0.0)
    print("\n1. per run (median of %d)" % args.repeats)
    print(f"   scenario build + parse      {1e3 * tiny['scenario']:8.2f} ms")
    print(f"   plant construction          {1e3 * tiny['plant']:8.2f} ms")
    print(f"   run of one law period       {1e3 * tiny['run']:8.2f} ms, of which the verdict {1e3 * tiny['verdict']:.2f} ms")
    print(f"   row                         {1e3 * tiny['row']:8.2f} ms")
    print(f"   fixed cost F                {1e3 * direct:8.2f} ms (the above, less the verdict)")
    print(f"   loop of a 20-s run          {loop20:8.3f} s ({d2 / loop20:.1f}x real time; run_controller less its verdict)")
    print(f"   F / loop time               {100 * direct / loop20:8.2f} %   (target <= 5 %)")
    if timed:
        print(f"   the verdict (previews flown from each run's start, not shareable between runs): "
              f"{1e3 * t1['verdict']:.0f} ms at {d1:g} s, {1e3 * t2['verdict']:.0f} ms at {d2:g} s, "
              f"{100 * t2['verdict'] / t2['total']:.0f} % of a {d2:g}-s run")
    print(f"   whole run T({d1:g} s) = {t1['total']:.3f} s, T({d2:g} s) = {t2['total']:.3f} s; "
          f"the straight line through them meets 0 s at {1e3 * fixed_fit:.1f} ms")

    dur = plan.duration
    k8 = full_length_sample(plan, group, dur)
    tasks = [(k8, g.index) for g in plan.groups] * args.samples  # all full-length runs
    print(f"\n2. {len(tasks)} runs of {dur:g} s (start {k8} on each graph), "
          f"{args.rounds} rounds alternating 1 and {args.workers} workers")
    ratios, ratios_e2e, rt, rt_e2e = [], [], [], []
    for rnd in range(args.rounds):
        load0 = os.getloadavg()[0]
        one = sweep_wall(plan, tasks, 1)
        many = sweep_wall(plan, tasks, args.workers)
        for name, r in (("1 worker", one), (f"{args.workers} workers", many)):
            print(f"   round {rnd + 1} {name:<10} wall {r['wall']:6.2f} s, {1e3 * r['per_run_end_to_end']:6.1f} ms/run "
                  f"end to end, {1e3 * r['per_run_steady']:6.1f} ms/run steady, {1e3 * r['cpu_per_run']:6.1f} ms CPU/run")
        ratios.append(one["per_run_steady"] / many["per_run_steady"])
        ratios_e2e.append(one["wall"] / many["wall"])
        rt.append(dur / many["per_run_steady"])
        rt_e2e.append(dur / many["per_run_end_to_end"])
        print(f"   round {rnd + 1} speed-up {ratios[-1]:.2f}x steady, {ratios_e2e[-1]:.2f}x end to end; "
              f"load average {load0:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"   speed-up steady state        median {statistics.median(ratios):.2f}x, best {max(ratios):.2f}x"
          f"   (target >= 1.7x)")
    print(f"   speed-up end to end          median {statistics.median(ratios_e2e):.2f}x, best {max(ratios_e2e):.2f}x")
    print("\n3. aggregate")
    print(f"   {args.workers} workers steady state     median {statistics.median(rt):.1f}x, best {max(rt):.1f}x real time"
          f"   (target >= 50x)")
    print(f"   {args.workers} workers end to end       median {statistics.median(rt_e2e):.1f}x, best {max(rt_e2e):.1f}x real time")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What each part of a sensor's estimate costs the formation: a sweep's starts flown with one
part of the sensor or its filter changed (counterfactuals, not scenarios: nothing here is
shipped), and the share of starts whose max error after T_p is within the tolerance.

    python benchmarks/sensing_counterfactuals.py SWEEP.toml N_STARTS VARIANT [VARIANT ...]

The sweep's first N_STARTS starts of its first group are flown once per variant, compiled
(the inertially aided localisation, ``ptf_mujoco.flight.sensing_kernel``), on two worker
processes. Variants (join several with commas, e.g. ``q=0.25,lat=0``):

- ``base``: the sweep as it is;
- ``q=S``: the drift filter's process density times S, the accelerometer unchanged (a
  filter that trusts its accelerometer 1 / S times as much as it deserves);
- ``imu=S``: the accelerometer's error times S, the filter matched to it;
- ``fix=S``: the fixes' noise times S, the filter matched to it;
- ``lat=L``: latency L [s]; ``rate=R``: R fixes a second;
- ``leader_exact``: the leader's estimate is its true state (no fix noise, a perfect
  accelerometer); ``followers_exact``: the followers' are.

docs/sensing.md ("What limits rtk") quotes what this printed for
``scenarios/sweeps/hexagon_sensing_rtk.toml`` at the seeds given there.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import sys

import numpy as np

_ORIGINAL = []


def _patch(variant: str) -> None:
    """Apply the filter-side parts of ``variant`` to every CompiledLocalisation built after."""
    from ptf_mujoco.flight import sensing_kernel

    if not _ORIGINAL:
        _ORIGINAL.append(sensing_kernel.CompiledLocalisation.__init__)
    original = _ORIGINAL[0]

    def init(self, scenario, n_periods):
        original(self, scenario, n_periods)
        for v in variant.split(","):
            if v.startswith("q="):
                self.q *= float(v[2:])
            elif v.startswith("imu="):
                s = float(v[4:])
                self.dv_noise *= s
                self.q *= s * s
            elif v.startswith("fix="):
                s = float(v[4:])
                self.fix_noise *= s
                self.r *= s * s
            elif v == "leader_exact":
                self.fix_noise[:, 0] = 0.0
                self.dv_noise[:, 0] = 0.0
            elif v == "followers_exact":
                self.fix_noise[:, 1:] = 0.0
                self.dv_noise[:, 1:] = 0.0

    sensing_kernel.CompiledLocalisation.__init__ = init


def _fly(task: tuple[str, int, str]) -> float:
    path, k, variant = task
    _patch(variant)
    import ptf_mujoco as ptf
    from ptf_mujoco.sweep.plan import load_sweep

    plan = load_sweep(path).plan
    sc = plan.scenario(k, plan.groups[0])
    spec = sc.sensing
    for v in variant.split(","):
        if v.startswith("lat="):
            spec = dataclasses.replace(spec, latency=float(v[4:]))
        elif v.startswith("rate="):
            spec = dataclasses.replace(spec, rate=float(v[5:]))
    return ptf.fly(dataclasses.replace(sc, sensing=spec)).max_error_after_tp


def main(argv: list[str]) -> None:
    if len(argv) < 3:
        raise SystemExit(__doc__)
    path, n = argv[0], int(argv[1])
    from ptf_mujoco.sweep.plan import load_sweep

    tol = load_sweep(path).plan.scenario(0, load_sweep(path).plan.groups[0]).settle_tol
    ctx = mp.get_context("spawn")
    for variant in argv[2:]:
        with ctx.Pool(2) as pool:
            e = np.array(pool.map(_fly, [(path, k, variant) for k in range(n)], chunksize=4))
        ok = int((e <= tol).sum())
        q = np.nanpercentile(e, [50, 90, 99])
        print(f"{variant:28s} within {tol:g} m: {ok}/{n}   p50 {q[0]:.4f}  p90 {q[1]:.4f}  p99 {q[2]:.4f}"
              f"  max {np.nanmax(e):.4f} m", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])

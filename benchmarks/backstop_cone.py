"""The collision-cone filter (``ptf_controllers.safety_cone.ConeFilter``) against the distance
filter (``SafetyFilter``, as the scenarios build it), on envelope starts of the paced and the
two-layer scenario.

Run by hand (not a test; one process, several minutes)::

    python benchmarks/backstop_cone.py --sweep-paced FILE --sweep-two-layer FILE [--samples 40]
        [--kappa-cone 3.7 7.4 14.8] [--json OUT]

Each sweep file gives the starts (``load_sweep(path, samples=N).plan``; its first group).
Every start is flown with the filter the scenario builds ("present") and with a ConeFilter
per ``--kappa-cone`` (in units of omega_v when ``--ratio`` is given, else 1/s). The cone
filter replaces the present one inside ``ptf_mujoco.flight.realise._safety_filter`` (this
script patches the module attribute; realise.py is unchanged): it keeps the present filter's
D, vertical scale, speed set and sensing range, takes the present kappa for its distance
rows, and tau = 1 / omega_v of the flight's velocity loop. An adapter gives it the
followers' measured velocities, which ``Flown.command`` does not pass to its filter: the
flight's ``Flown.command`` is wrapped so that the ``v`` it gets is kept for the filter's
call. The adapter has ``backend = "numpy"``, so the compiled law period (which runs the
distance filter's kernel) is not used for cone flights.

CPU per filter call: in every cone flight the adapter times the cone call and, on the same
inputs, a numpy-backend SafetyFilter with the present parameters (``time.process_time`` is
too coarse for microsecond calls; ``time.perf_counter`` over each call, summed).

Per configuration it prints: settled by T_p, settling p50 / p90 (inf counts as not settled),
failed runs (reason), contacts, the smallest hull gap (summary ``min_hull_separation``; min
and p10 over starts), and us per filter call.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import ptf_mujoco.flight.realise as realise  # noqa: E402
from ptf_controllers.safety import SafetyFilter  # noqa: E402
from ptf_controllers.safety_cone import ConeFilter  # noqa: E402


class ConeAdapter:
    """``Flown.command``'s filter: ``self(p, u, v0, anchor)`` -> ConeFilter with the kept ``v``.

    ``timing``: also time a numpy SafetyFilter (the present parameters) on every call.
    """

    backend = "numpy"

    def __init__(self, cone: ConeFilter, present: SafetyFilter, timing: bool = True):
        self.cone = cone
        self.distance = cone.distance
        self.vertical_scale = cone.vertical_scale
        self.vertical_spacing = getattr(present, "vertical_spacing", None)
        self.sensing_range = cone.sensing_range
        self.recommended = getattr(present, "recommended", None)
        self.v = None
        self.timing = timing
        self.ref = SafetyFilter(present.distance, kappa=present.kappa, vertical_scale=present.vertical_scale,
                                sensing_range=present.sensing_range, speed_max=present.speed_max,
                                vspeed_max=present.vspeed_max, sides=present.sides, backend="numpy")
        self.calls = 0
        self.t_cone = 0.0
        self.t_ref = 0.0
        self.modified = 0
        self.ref_modified = 0
        self.infeasible = 0
        self.report = None

    def __call__(self, p, v_nom, v0, anchor=None):
        if self.v is None:
            raise RuntimeError("ConeAdapter: no measured velocities kept (Flown.command not wrapped)")
        t0 = time.perf_counter()
        out = self.cone(p, v_nom, v0, anchor, v=self.v)
        t1 = time.perf_counter()
        self.report = self.cone.report
        if self.timing:
            self.ref(p, v_nom, v0, anchor)
            self.t_ref += time.perf_counter() - t1
            self.ref_modified += int(self.ref.report.modified.any())
        self.t_cone += t1 - t0
        self.calls += 1
        self.modified += int(self.cone.report.modified.any())
        self.infeasible += self.cone.report.n_infeasible
        return out


def fly(scenario, make_filter):
    """One flight; ``make_filter(present, tau)`` -> the filter to fly, or None for the present one."""
    from ptf_mujoco.flight.runner import make_plant, run_controller

    spec = scenario.controllers[0]
    orig_sf, orig_build = realise._safety_filter, realise.build_flown
    made = []

    def patched_sf(spec_, scenario_, inner_bandwidth):
        filt, info = orig_sf(spec_, scenario_, inner_bandwidth)
        if make_filter is None:
            return filt, info
        tau = 1.0 / inner_bandwidth
        ad = make_filter(filt, tau)
        made.append(ad)
        info = dict(info, mode="cone", kappa_cone=ad.cone.kappa_cone, tau=tau)
        return ad, info

    def patched_build(*a, **k):
        flown = orig_build(*a, **k)
        if isinstance(flown.safety, ConeAdapter):
            ad, cmd = flown.safety, flown.command

            def command(t, dt, law, p_bar, p0, v, v0, bridge=None):
                ad.v = v
                return cmd(t, dt, law, p_bar, p0, v, v0, bridge)

            flown.command = command
        return flown

    realise._safety_filter = patched_sf
    realise.build_flown = patched_build
    try:
        run = run_controller(scenario, spec, make_plant(scenario))
    finally:
        realise._safety_filter, realise.build_flown = orig_sf, orig_build
    s = run.summary_record
    ad = made[-1] if made else None  # the flight's own (the verdict's previews build theirs first)
    tp = spec.tp if spec.tp is not None else scenario.tp
    rec = {"status": s.status, "reason": s.reason, "settling": float(s.metrics.settling_time), "tp": float(tp),
           "collision": s.collision is not None if hasattr(s, "collision") else None,
           "min_hull": None if s.vehicles is None else s.vehicles.min_hull_separation}
    if ad is not None:
        rec.update(calls=ad.calls, t_cone=ad.t_cone, t_ref=ad.t_ref, modified=ad.modified,
                   ref_modified=ad.ref_modified, infeasible=ad.infeasible)
    return rec


def cone_maker(kappa_cone: float, ratio: bool, timing: bool, mode: str = "cone"):
    def make(present, tau):
        kc = kappa_cone / tau if ratio else kappa_cone
        cone = ConeFilter(present.distance, tau=tau, kappa_cone=kc, kappa=present.kappa, mode=mode,
                          vertical_scale=present.vertical_scale, sensing_range=present.sensing_range,
                          speed_max=present.speed_max, vspeed_max=present.vspeed_max, sides=present.sides)
        return ConeAdapter(cone, present, timing)
    return make


def summarise(name, recs):
    st = np.array([r["settling"] for r in recs])
    tp = recs[0]["tp"]
    ok = [r for r in recs if r["status"] == "ok"]
    failed = [r for r in recs if r["status"] != "ok"]
    settled = int(np.sum(st <= tp + 1e-9))
    fin = np.where(np.isfinite(st), st, np.inf)
    hull = np.array([r["min_hull"] if r["min_hull"] is not None else np.nan for r in recs], float)
    line = {"config": name, "n": len(recs), "settled_by_tp": settled, "failed": len(failed),
            "contacts": int(sum(1 for r in failed if r["reason"] and "contact" in r["reason"].lower()
                                or r.get("collision"))),
            # an order statistic (no interpolation), so that a start that never settles counts as inf
            "settle_p50": float(np.percentile(fin, 50, method="higher")),
            "settle_p90": float(np.percentile(fin, 90, method="higher")),
            "hull_min": float(np.nanmin(hull)), "hull_p10": float(np.nanpercentile(hull, 10)),
            "reasons": sorted({(r["reason"] or "")[:80] for r in failed})}
    if "calls" in recs[0]:
        calls = sum(r["calls"] for r in recs)
        line.update(us_cone=1e6 * sum(r["t_cone"] for r in recs) / calls,
                    us_present_numpy=1e6 * sum(r["t_ref"] for r in recs) / calls,
                    binding_share=sum(r["modified"] for r in recs) / calls,
                    present_binding_share=sum(r["ref_modified"] for r in recs) / calls,
                    infeasible=sum(r["infeasible"] for r in recs))
    return line


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep-paced", type=Path, required=True)
    ap.add_argument("--sweep-two-layer", type=Path, required=True)
    ap.add_argument("--samples", type=int, default=40)
    ap.add_argument("--kappa-cone", type=float, nargs="+", default=[0.5, 1.0, 2.0])
    ap.add_argument("--either", type=float, nargs="*", default=[],
                    help="kappa_c of ConeFilter(mode='either') flights (units as --kappa-cone)")
    ap.add_argument("--ratio", action="store_true", help="--kappa-cone in units of omega_v")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)

    from ptf_mujoco.sweep.plan import load_sweep

    out = []
    for label, path in (("paced", args.sweep_paced), ("two-layer", args.sweep_two_layer)):
        plan = load_sweep(path, samples=args.samples).plan
        scenarios = [plan.scenario(k, plan.groups[0]) for k in range(args.samples)]
        configs = [("present", None)] + [
            (f"cone kappa_c={k:g}{' omega_v' if args.ratio else ' 1/s'}", cone_maker(k, args.ratio, True))
            for k in args.kappa_cone] + [
            (f"either kappa_c={k:g}{' omega_v' if args.ratio else ' 1/s'}", cone_maker(k, args.ratio, True, "either"))
            for k in args.either]
        for name, make in configs:
            t0 = time.process_time()
            recs = [fly(sc, make) for sc in scenarios]
            line = summarise(f"{label} / {name}", recs)
            line["cpu_s"] = time.process_time() - t0
            line["runs"] = recs
            out.append(line)
            show = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in line.items() if k != "runs"}
            print(json.dumps(show), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=lambda o: None if o is None else str(o)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

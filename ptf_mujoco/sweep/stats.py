"""A sweep's statistics: Wilson intervals, nearest-rank quantiles, per-group summaries, the plots and the markdown table."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ptf_mujoco.base.text import fmt

if TYPE_CHECKING:
    from .plan import Sweep


#: Two-sided 95 % normal quantile, for the Wilson score interval.
Z95 = 1.959963984540054
# --------------------------------------------------------------------------- statistics
def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion k/n (None for n = 0)."""
    if n <= 0:
        return None
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def quantiles(values: list[float]) -> dict:
    """p50, p90, p99 (nearest rank) and max; inf stays inf. Empty -> all None."""
    v = sorted(values)
    if not v:
        return {"p50": None, "p90": None, "p99": None, "max": None}
    def rank(p):
        return v[max(0, math.ceil(p / 100.0 * len(v)) - 1)]
    return {"p50": rank(50), "p90": rank(90), "p99": rank(99), "max": v[-1]}


def _num(text: str) -> float | None:
    return None if text == "" else float(text)


def _json_inf(d: dict) -> dict:
    """inf as the string "inf" (JSON has no infinity; io's writer would make it null)."""
    return {k: ("inf" if isinstance(v, float) and math.isinf(v) else v) for k, v in d.items()}


def group_stats(rows: list[dict], settle_tol: float | None = None) -> dict:
    """One group's summary (sweep.json's ``groups``; docs/sweep.md, "Outputs").

    ``settle_tol`` [m]: with it, ``error_within_tol`` counts the runs whose max error after
    T_p is at most that (a failed run, or one without the error, does not count).
    """
    n = len(rows)
    ok = sum(r["status"] == "ok" for r in rows)
    coll = sum(r["reason"].startswith("collision") for r in rows)
    settled = sum(r["settled_by_tp"] == "true" for r in rows)
    settling = [math.inf if r["status"] != "ok" or _num(r["settling_time"]) is None else _num(r["settling_time"])
                for r in rows]
    err = [x for x in (_num(r["max_error_after_tp"]) for r in rows) if x is not None and not math.isnan(x)]
    missed = sum(r["feasible"] == "true" and r["settled_by_tp"] != "true" for r in rows)
    feasible = sum(r["feasible"] == "true" for r in rows)
    ci = wilson(settled, n)
    within = None
    if settle_tol is not None:
        k = sum(r["status"] == "ok" and (e := _num(r["max_error_after_tp"])) is not None and e <= settle_tol
                for r in rows)
        cw = wilson(k, n)
        within = {"tol": settle_tol, "count": k, "value": k / n if n else None, "low": cw[0] if cw else None,
                  "high": cw[1] if cw else None, "confidence": 0.95, "method": "wilson"}
    return {
        "runs": n, "ok": ok, "failed": n - ok, "collisions": coll, "settled_by_tp": settled,
        "settled_by_tp_fraction": {"value": settled / n if n else None, "low": ci[0] if ci else None,
                                   "high": ci[1] if ci else None, "confidence": 0.95, "method": "wilson"},
        "settling_time": _json_inf(quantiles(settling)),
        "max_error_after_tp": quantiles(err),
        "feasible": feasible,
        "feasible_but_missed": missed,
        "error_within_tol": within,
        # max over followers of the path flown relative to the leader beyond the distance made
        # good towards the slot, up to settling [m] (metrics.detours); only the runs that have one
        "detour": quantiles(_column(rows, "detour")),
        "detour_runs": len(_column(rows, "detour")),
        "energy": quantiles(_column(rows, "energy")),  # (1/N) sum_i integral |u_i|^2 dt [m^2/s]
        "rotor_energy": quantiles(_column(rows, "rotor_energy")),  # [J] per follower
        "saturation_fraction": quantiles(_column(rows, "saturation_fraction")),
    }


def _column(rows: list[dict], key: str) -> list[float]:
    """The finite numbers of one column (a column older files lack counts as empty)."""
    vals = (_num(r.get(key, "")) for r in rows)
    return [x for x in vals if x is not None and math.isfinite(x)]


def _worst(rows: list[dict]) -> dict | None:
    """Failures first, then the largest max_error_after_tp (NaN counts as largest)."""
    def badness(r):
        e = _num(r["max_error_after_tp"])
        e = math.inf if e is None or math.isnan(e) else e
        return (r["status"] != "ok", e, -int(r["sample"]))
    return max(rows, key=badness) if rows else None


def _plots(out: Path, sweep: Sweep, by_group: dict[int, list[dict]]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sweep.plan.groups
    ncol = min(4, len(groups))
    nrow = math.ceil(len(groups) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 3.0 * nrow), squeeze=False, sharex=True)
    finite_all = [float(r["settling_time"]) for rows in by_group.values() for r in rows
                  if r["status"] == "ok" and r["settling_time"] not in ("", "inf")]
    top = max([sweep.plan.duration or 0.0] + finite_all + [g.tp or 0.0 for g in groups]) or 1.0
    bins = np.linspace(0.0, top, 41)
    for ax, g in zip(axes.ravel(), groups):
        rows = by_group.get(g.index, [])
        vals = [float(r["settling_time"]) for r in rows if r["status"] == "ok" and r["settling_time"] not in ("", "inf")]
        never = len(rows) - len(vals)
        ax.hist(vals, bins=bins, color="tab:blue")
        if g.tp is not None:
            ax.axvline(g.tp, color="tab:red", ls="--", label=f"T_p = {g.tp:g} s")
            ax.legend(fontsize=7, loc="upper left")
        ax.set_title(f"{g.label(sweep.varied)}\n{len(rows)} runs, {never} never settled or failed", fontsize=8)
        ax.set_xlabel("settling time [s]", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(groups):]:
        ax.set_visible(False)
    fig.suptitle(f"{sweep.name}: settling time", fontsize=10)
    fig.tight_layout()
    p1 = out / "settling.png"
    fig.savefig(p1, dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7.0, 4.5))
    cap = top * 1.05
    for g in groups:
        rows = by_group.get(g.index, [])
        xs, ys = [], []
        for r in rows:
            k = int(r["sample"])
            xs.append(float(np.max(np.linalg.norm(sweep.plan.starts[k] - sweep.slots, axis=1))))
            y = _num(r["settling_time"])
            ys.append(cap if r["status"] != "ok" or y is None or math.isinf(y) else y)
        ax.scatter(xs, ys, s=8, alpha=0.6, label=g.label(sweep.varied))
    ax.axhline(cap, color="0.6", lw=0.8, ls=":")
    ax.text(0.0, cap, " never / failed", va="bottom", fontsize=7, color="0.4", transform=ax.get_yaxis_transform())
    ax.set_xlabel("max over followers of the start's distance from its slot [m]")
    ax.set_ylabel("settling time [s]")
    ax.set_title(f"{sweep.name}: start distance against settling time", fontsize=10)
    ax.legend(fontsize=7, markerscale=2)
    fig.tight_layout()
    p2 = out / "start_vs_settling.png"
    fig.savefig(p2, dpi=110)
    plt.close(fig)
    return [p1, p2]


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def markdown_table(sweep: Sweep, stats: list[dict]) -> str:
    lines = ["| group | runs | settled by T_p (95 % CI) | settling p50 / p90 / max [s] | "
             "max error after T_p p50 / p99 / max [m] | detour p50 / max [m] | collisions | called feasible | "
             "feasible but missed | command energy p50 [m^2/s] | rotor energy p50 [J/vehicle] | saturated p50 [%] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for g, s in zip(sweep.plan.groups, stats):
        f = s["settled_by_tp_fraction"]
        frac = "-" if f["value"] is None else f"{f['value']:.2f} ({f['low']:.2f}-{f['high']:.2f})"
        st = s["settling_time"]
        sett = " / ".join(fmt(math.inf if st[k] == "inf" else st[k], ".2f") for k in ("p50", "p90", "max"))
        err = " / ".join(fmt(s["max_error_after_tp"][k], ".3f") for k in ("p50", "p99", "max"))
        det = " / ".join(fmt(s["detour"][k], ".2f") for k in ("p50", "max"))
        if 0 < s["detour_runs"] < s["runs"]:  # rows resumed from a file without the column, or not finite
            det += f" ({s['detour_runs']} runs)"
        lines.append(f"| {g.label(sweep.varied)} | {s['runs']} | {frac} | {sett} | {err} | {det} | {s['collisions']} | "
                     f"{s['feasible']} | {s['feasible_but_missed']} | "
                     f"{fmt(s['energy']['p50'], '.1f')} | {fmt(s['rotor_energy']['p50'], '.0f')} | "
                     f"{_pct(s['saturation_fraction']['p50'])} |")
    return "\n".join(lines)

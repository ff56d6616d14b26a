"""Regenerate the pictures in docs/img from the scenarios.

    python docs/make_images.py            # the matplotlib pages (needs ptf-mujoco[plot])
    python docs/make_images.py --rerun    # also a screenshot of the Rerun viewer
    python docs/make_images.py --sensing  # also the error after T_p against sensor noise and latency
    python docs/make_images.py --sensing-sweep [DIR]  # also the plot and table of a finished
        # `ptf-mujoco sweep scenarios/sweeps/hexagon_sensing.toml` (DIR: its output folder,
        # default out/sweeps/hexagon_sensing)
    python docs/make_images.py --only --settling-vs-tp [LABEL=]DIR [[LABEL=]DIR ...]
        # settling time against T_p and against the start's distance from finished sweeps'
        # output folders (runs.csv, sweep.json); folders given the same LABEL are one series

The screenshot runs the Rerun viewer headless (``rerun --headless``, driven through
``rerun.experimental.ViewerClient``); it needs a Vulkan driver, on a machine without a
GPU Mesa's software one (lavapipe: ``apt-get install mesa-vulkan-drivers``), selected with
``VK_ICD_FILENAMES=/usr/share/vulkan/icd.d/lvp_icd.x86_64.json``. No X server is needed.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from ptf_mujoco.record.plot import plot_run
from ptf_mujoco.record.rrd import record_run
from ptf_mujoco.flight.runner import run_scenario
from ptf_mujoco.flight.summary import ControllerRun
from ptf_mujoco.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"


def _run(name: str) -> tuple[Scenario, ControllerRun]:
    scenario = load_scenario(str(ROOT / "scenarios" / f"{name}.toml"))
    return scenario, run_scenario(scenario)[0]


def _page(name: str) -> Path:
    scenario, run = _run(name)
    spec = run.spec
    law = spec.label
    if run.c is not None:
        law += f": T_p = {spec.tp:g} s, c = {run.c:.3g} m/s"
    status = "" if run.ok else f"  [stopped: {run.extra.get('reason')}]"
    return plot_run(
        run.result,
        IMG / f"{name}.png",
        title=f"{scenario.name} ({law}){status}",
        tp=spec.tp,
        settle_tol=scenario.settle_tol,
    )


def _screenshot(name: str, at: float, port: int) -> Path:
    """Record ``name`` and photograph the Rerun viewer showing it at ``sim_time = at``."""
    import rerun as rr
    import rerun.blueprint as rrb
    from rerun.experimental import ViewerClient

    scenario, run = _run(name)
    res = run.result
    k = int(np.searchsorted(res.t, at))
    target = np.asarray(res.leader_pos[k], dtype=float)
    out = IMG / f"{name}_rerun.png"
    with tempfile.TemporaryDirectory() as tmp:
        rrd = record_run(res, Path(tmp) / "trace.rrd", edges=scenario.topology.edges(),
                         slot_offsets=scenario.offsets,
                         recording_id=f"{scenario.name}/{run.spec.label}")
        viewer = ViewerClient.spawn(headless=True, port=port, hide_welcome_screen=True)
        try:
            viewer.open(str(rrd))
            deadline = time.monotonic() + 60.0
            while viewer.get_state().loading and time.monotonic() < deadline:
                time.sleep(0.5)
            state = viewer.get_state()
            store = state.active_recording
            location = next(r.location for r in state.recordings if r.store_id == store)
            # The recorded layout, side panels closed, the camera near the formation.
            view3d = rrb.Spatial3DView(
                origin="world", name="Formation (3-D)",
                eye_controls=rrb.EyeControls3D(position=target + [-3.0, -6.5, 4.5],
                                               look_target=target, eye_up=[0.0, 0.0, 1.0]),
            )
            plots = rrb.Vertical(
                rrb.TimeSeriesView(origin="metrics/error", name="Formation error [m]"),
                rrb.TimeSeriesView(origin="metrics/velocity/follower1",
                                   name="Velocity follower1 [m/s]"),
            )
            blueprint = rrb.Blueprint(rrb.Horizontal(view3d, plots, column_shares=[3, 2]),
                                      collapse_panels=True)
            # The viewer files an opened .rrd under its own application id (a dataset id).
            rec = rr.RecordingStream(store.split(":")[1])
            rec.connect_grpc(viewer.url)
            rec.send_blueprint(blueprint, make_active=True)
            rec.flush()
            rec.disconnect()
            time.sleep(1.0)
            viewer.set_location(location)
            viewer.set_time("sim_time", duration=float(res.t[k]), play_state="paused",
                            recording=store)
            time.sleep(2.0)
            out.write_bytes(viewer.take_screenshot())
        finally:
            viewer.quit()
    return out


#: The sensing grid: fix noise [m] and latency [s], at each preset's rate, with the accelerometer.
SENSING_NOISE = (0.001, 0.003, 0.01, 0.02, 0.05, 0.1)
SENSING_LATENCY = (0.01, 0.05, 0.1)


def _sensing_grid() -> Path:
    """hexagon_case1 (20 s, T_p = 7 s as shipped) through a grid of sensors: the max error after T_p."""
    import dataclasses

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ptf_mujoco.scenario import SENSING_PRESETS

    base = load_scenario(str(ROOT / "scenarios" / "hexagon_case1.toml"))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, rate in zip(axes, (100.0, 10.0)):
        for latency in SENSING_LATENCY:
            errors = []
            for noise in SENSING_NOISE:
                sens = dataclasses.replace(SENSING_PRESETS["rtk"], preset="grid", position_noise=noise,
                                           latency=latency, rate=rate)
                run = run_scenario(dataclasses.replace(base, sensing=sens))[0]
                errors.append(run.metrics.max_error_after_tp)
                print(f"rate {rate:g} Hz, latency {latency:g} s, noise {noise:g} m: {errors[-1]:.3f} m")
            ax.semilogx(SENSING_NOISE, errors, "o-", label=f"latency {latency * 1e3:g} ms")
        for name, spec in SENSING_PRESETS.items():
            if spec.rate == rate:
                ax.axvline(spec.position_noise, color="0.6", lw=0.8, ls=":")
                ax.text(spec.position_noise, 0.02, f" {name}", color="0.4", fontsize=8, rotation=90,
                        transform=ax.get_xaxis_transform())
        ax.axhline(base.settle_tol, color="k", lw=0.8, ls="--", label="settle_tol")
        ax.set_ylim(0.0, 0.3)
        ax.set_title(f"fixes at {rate:g} Hz, accelerometer 0.35 m/s^2")
        ax.set_xlabel("fix noise, one sigma per axis [m]")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("max formation error after T_p = 7 s [m]")
    axes[0].legend(fontsize=8)
    fig.suptitle("hexagon_case1 (20 s) seen through a sensor")
    fig.tight_layout()
    out = IMG / "sensing_grid.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


#: Where ``ptf-mujoco sweep scenarios/sweeps/hexagon_sensing.toml`` writes by default.
SENSING_SWEEP_OUT = ROOT / "out" / "sweeps" / "hexagon_sensing"


def _sensing_cells(folder: Path) -> tuple[dict, list[dict]]:
    """A finished sensing sweep's sweep.json and its groups, each with its sensor."""
    import json

    path = Path(folder) / "sweep.json"
    if not path.is_file():
        raise SystemExit(f"{path}: not found; first run: ptf-mujoco sweep scenarios/sweeps/hexagon_sensing.toml")
    summary = json.loads(path.read_text(encoding="utf-8"))
    groups = [g for g in summary["groups"] if g.get("sensing_spec")]
    if "sensing" not in summary["varied"] or not groups:
        raise SystemExit(f"{path}: this sweep does not vary the sensor (vary.sensing)")
    return summary, groups


def sensing_sweep_table(folder: Path = SENSING_SWEEP_OUT) -> str:
    """The markdown table of a sensing sweep: per sensor, the runs whose max error after T_p
    is within the tolerance, that error's median, 90th percentile and max over the starts
    (nearest rank: with 50 starts the p99 is the max), collisions and the runs the
    feasibility verdict called feasible."""
    summary, groups = _sensing_cells(folder)
    tol = summary["settle_tol"]
    lines = [f"| sensor | noise [mm] | latency [ms] | rate [Hz] | max error after T_p <= {tol:g} m | "
             "median [m] | p90 [m] | max [m] | collisions | called feasible |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for g in groups:
        sp, e, w = g["sensing_spec"], g["max_error_after_tp"], g["error_within_tol"]
        err = [("-" if e[k] is None else f"{e[k]:.3f}") for k in ("p50", "p90", "max")]
        lines.append(f"| {sp['preset']} | {sp['position_noise'] * 1e3:g} | {sp['latency'] * 1e3:g} | {sp['rate']:g} | "
                     f"{w['count']}/{g['runs']} ({100 * w['value']:.0f} %) | {' | '.join(err)} | "
                     f"{g['collisions']} | {g['feasible']} |")
    return "\n".join(lines)


def sensing_sweep_grid(folder: Path = SENSING_SWEEP_OUT) -> str:
    """The same sweep as a grid, one row per preset and noise, one column per latency (the
    preset's latencies in increasing order): the runs within the tolerance, and the median /
    max of the max error after T_p [m]; then the collisions and the runs called feasible,
    summed over the row's latencies."""
    summary, groups = _sensing_cells(folder)
    rows: dict = {}
    for g in groups:
        sp = g["sensing_spec"]
        rows.setdefault((sp["preset"], sp["rate"], sp["position_noise"]), {})[sp["latency"]] = g
    width = max(len(r) for r in rows.values())
    names = ["shortest", "middle", "longest"] if width == 3 else [f"latency {i + 1}" for i in range(width)]
    tol = summary["settle_tol"]
    head = " | ".join(f"{x}: within {tol:g} m, median / max [m]" for x in names)
    lines = [f"| sensor, rate | noise [mm] | latencies [ms] | {head} | collisions | called feasible |",
             "|---" * (5 + width) + "|"]
    for (preset, rate, noise), cells in rows.items():
        lat = sorted(cells)
        cols = []
        for latency in lat:
            g = cells[latency]
            e = g["max_error_after_tp"]
            cols.append(f"{g['error_within_tol']['count']}/{g['runs']}, {e['p50']:.3f} / {e['max']:.3f}")
        cols += [""] * (width - len(cols))
        lines.append(f"| {preset}, {rate:g} Hz | {noise * 1e3:g} | {', '.join(f'{x * 1e3:g}' for x in lat)} | "
                     f"{' | '.join(cols)} | {sum(c['collisions'] for c in cells.values())} | "
                     f"{sum(c['feasible'] for c in cells.values())} of {sum(c['runs'] for c in cells.values())} |")
    return "\n".join(lines)


def _sensing_sweep(folder: Path = SENSING_SWEEP_OUT) -> Path:
    """The error after T_p of a sensing sweep against the fixes' noise: one panel per preset
    (at its own rate), one colour per latency, the median over the starts (solid) and the
    90th percentile (dashed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ptf_mujoco.scenario import SENSING_PRESETS

    summary, groups = _sensing_cells(folder)
    tol = summary["settle_tol"]
    ideal = [g for g in groups if g["sensing_spec"]["preset"] == "ideal"]
    presets = list(dict.fromkeys(g["sensing_spec"]["preset"] for g in groups if g not in ideal))
    fig, axes = plt.subplots(1, len(presets), figsize=(4.6 * len(presets), 4.4), squeeze=False)
    for ax, name in zip(axes[0], presets):
        cells = [g for g in groups if g["sensing_spec"]["preset"] == name]
        latencies = sorted({g["sensing_spec"]["latency"] for g in cells})
        rates = sorted({g["sensing_spec"]["rate"] for g in cells})
        colours = plt.cm.viridis(np.linspace(0.0, 0.8, len(latencies)))
        top = tol
        for latency, colour in zip(latencies, colours):
            line = sorted((g for g in cells if g["sensing_spec"]["latency"] == latency),
                          key=lambda g: g["sensing_spec"]["position_noise"])
            noise = [g["sensing_spec"]["position_noise"] * 1e3 for g in line]
            p50 = [g["max_error_after_tp"]["p50"] for g in line]
            p90 = [g["max_error_after_tp"]["p90"] for g in line]
            ax.plot(noise, p50, "o-", color=colour, label=f"latency {latency * 1e3:g} ms")
            ax.plot(noise, p90, "s--", color=colour, ms=4, alpha=0.8)
            top = max(top, *p90)
        preset = SENSING_PRESETS.get(name)
        nominal = [g for g in cells if preset is not None
                   and g["sensing_spec"]["position_noise"] == preset.position_noise
                   and g["sensing_spec"]["latency"] == preset.latency]
        for g in nominal:
            ax.plot(g["sensing_spec"]["position_noise"] * 1e3, g["max_error_after_tp"]["p50"], "o", ms=13, mfc="none",
                    mec="tab:red", mew=1.5, label=f"the preset ({preset.position_noise * 1e3:g} mm, "
                                                  f"{preset.latency * 1e3:g} ms)")
        if ideal:
            ax.axhline(ideal[0]["max_error_after_tp"]["p50"], color="0.5", lw=1.0, ls=":",
                       label="ideal sensing (median)")
        ax.axhline(tol, color="k", lw=0.8, ls="--", label=f"settle_tol {tol:g} m")
        ax.set_xscale("log")
        ticks = sorted({g["sensing_spec"]["position_noise"] * 1e3 for g in cells})
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_ylim(0.0, 1.12 * top)
        rate = "/".join(f"{r:g}" for r in rates)
        ax.set_title(f"{name} at {rate} Hz", fontsize=10)
        ax.set_xlabel("fix noise, one sigma per axis [mm]")
        ax.grid(True, which="major", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel("max formation error after T_p [m]")
    n = groups[0]["runs"]
    fig.suptitle(f"{summary['sweep']}: hexagon_case1 (T_p = 7 s, {summary['duration']:g} s runs), {n} random "
                 "starts per sensor; solid: median over the starts, dashed: 90th percentile", fontsize=10)
    fig.tight_layout()
    out = IMG / "sensing_sweep.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _sweep_slots(folder: Path, summary: dict) -> np.ndarray:
    """(N, n) the formation slots at t = 0 of a finished sweep: its base's leader position plus
    offsets, from its sweep file (:func:`ptf_mujoco.sweep.plan.load_sweep`)."""
    from ptf_mujoco.sweep.plan import load_sweep

    path = Path(summary["sweep_file"])
    if not path.is_file():
        raise SystemExit(f"{folder / 'sweep.json'}: its sweep file {path} is gone (the slots come from it)")
    sweep = load_sweep(path, samples=1)
    if sweep.base_sha256 != summary["base_sha256"]:
        print(f"note: {folder}: the base {sweep.base} changed since the sweep flew; its slots are today's")
    return np.asarray(sweep.slots, dtype=float)  # the base's leader position plus its offsets


def sweep_settling(folder: Path) -> tuple[dict, list[dict]]:
    """A finished sweep's runs for :func:`settling_vs_tp`: its sweep.json, and per run of
    runs.csv a dict of its key columns (str), ``tp`` [s], ``settling`` [s] (inf where it never
    settled or the run failed) and ``start_distance`` [m], the largest over followers of the
    start's distance from its slot relative to the leader, |p_i(0) - p_0(0) - h_i|."""
    import csv
    import json

    folder = Path(folder)
    for name in ("runs.csv", "sweep.json"):
        if not (folder / name).is_file():
            raise SystemExit(f"{folder / name}: not found; is {folder} a finished sweep's output folder?")
    summary = json.loads((folder / "sweep.json").read_text(encoding="utf-8"))
    slots = _sweep_slots(folder, summary)
    rows = list(csv.DictReader((folder / "runs.csv").open(encoding="utf-8", newline="")))
    axes = "xyz"[: slots.shape[1]]
    cols = [[f"p{i + 1}_{a}" for a in axes] for i in range(slots.shape[0])]
    out = []
    for r in rows:
        if None in r.values() or None in r:  # a torn last line (a sweep still flying or killed)
            continue
        start = np.array([[float(r[c]) for c in follower] for follower in cols])
        settle = r["settling_time"]
        settling = np.inf if r["status"] != "ok" or settle in ("", "inf", "nan") else float(settle)
        out.append({**{k: r[k] for k in ("graph", "controller", "seed", "faults", "sensing")}, "tp": float(r["tp"]),
                    "settling": settling,
                    "start_distance": float(np.linalg.norm(start - slots, axis=1).max())})
    return summary, out


def _series(folders) -> dict[str, list[dict]]:
    """The runs of every series: ``folders`` holds paths or (label, path) pairs; a folder's
    runs are one series per value of the columns it varies besides T_p (controller, graph,
    seed, faults, sensing), named by the label (default the folder's name) and those values."""
    series: dict[str, list[dict]] = {}
    for item in folders:
        label, folder = (item if isinstance(item, tuple) else (Path(item).name, item))
        _, runs = sweep_settling(Path(folder))
        varying = [k for k in ("controller", "graph", "seed", "faults", "sensing") if len({r[k] for r in runs}) > 1]
        for r in runs:
            name = " ".join([label] + [r[k] for k in varying])
            series.setdefault(name, []).append(r)
    return series


def _nearest_rank(values: np.ndarray, q: float) -> float:
    """The q-th percentile by nearest rank (ptf_mujoco.sweep.stats.quantiles' rule): inf stays inf."""
    v = np.sort(values)
    return float(v[max(0, int(np.ceil(q / 100.0 * v.size)) - 1)])


def settling_vs_tp(folders, out: Path | None = None) -> Path:
    """Two panels from finished sweeps' output folders (runs.csv, sweep.json): the settling
    time against T_p, per series its p10 / p50 / p90 over the starts (nearest rank, the runs
    that never settled or failed counting as infinite) as a band and bars over the runs
    themselves, with the line settling = T_p; and the settling time against the start's
    distance from its slot (the largest over followers, relative to the leader). Runs that
    never settled or failed sit on a dotted line at the top of both.

    Parameters
    ----------
    folders : sequence of path or (label, path)
        Sweep output folders. Folders with the same label make one series (e.g. one
        variant flown at different T_p in several sweeps); the default label is the
        folder's name.
    out : path, optional
        The PNG; default docs/img/settling_vs_tp.png.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = _series(folders)
    tps = sorted({r["tp"] for runs in series.values() for r in runs})
    finite = [r["settling"] for runs in series.values() for r in runs if np.isfinite(r["settling"])]
    cap = 1.08 * max(finite + tps)
    gap = min(np.diff(tps)) if len(tps) > 1 else 1.0
    width = 0.6 * gap / max(1, len(series))  # a series' share of the gap between T_p
    colours = plt.cm.tab10(np.arange(len(series)) % 10)
    markers = "osD^vP*X"
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13.0, 5.0))
    rng = np.random.default_rng(0)  # the jitter of the runs' dots: the same picture every time
    at = {tp: [name for name, runs in series.items() if any(r["tp"] == tp for r in runs)] for tp in tps}
    for (name, runs), colour in zip(series.items(), colours):
        xs, bands = [], []
        for tp in sorted({r["tp"] for r in runs}):
            shift = (at[tp].index(name) - (len(at[tp]) - 1) / 2) * width  # side by side where they share T_p
            v = np.array([r["settling"] for r in runs if r["tp"] == tp])
            q = [min(_nearest_rank(v, p), cap) for p in (10, 50, 90)]
            xs.append(tp + shift)
            bands.append(q)
            y = np.minimum(v, cap)
            ax.scatter(tp + shift + rng.uniform(-0.3, 0.3, v.size) * width, y, s=5, color=colour, alpha=0.25,
                       lw=0)
            never = int(np.isinf(v).sum())
            if never:
                ax.annotate(f"{never}", (tp + shift, cap), textcoords="offset points", xytext=(0, 3), ha="center",
                            fontsize=7, color=colour)
        b = np.array(bands)
        n = " / ".join(f"{sum(r['tp'] == tp for r in runs)}" for tp in sorted({r["tp"] for r in runs}))
        ax.fill_between(xs, b[:, 0], b[:, 2], color=colour, alpha=0.15, lw=0)
        ax.errorbar(xs, b[:, 1], yerr=[b[:, 1] - b[:, 0], b[:, 2] - b[:, 1]], fmt="o-", color=colour, capsize=4,
                    ms=5, label=f"{name} ({n} runs)")
        for tp, mk in zip(tps, markers * len(tps)):
            pts = [r for r in runs if r["tp"] == tp]
            if pts:
                bx.scatter([r["start_distance"] for r in pts], [min(r["settling"], cap) for r in pts], s=12,
                           marker=mk, color=colour, alpha=0.55, lw=0)
    line = np.array([tps[0] - 0.5 * gap, tps[-1] + 0.5 * gap])
    ax.plot(line, line, "k--", lw=1.0, label="settling = T_p")
    never = any(np.isinf(r["settling"]) for runs in series.values() for r in runs)
    for a in (ax, bx):
        if never:
            a.axhline(cap, color="0.6", lw=0.8, ls=":")
            a.text(0.0, cap, " never / failed", va="bottom", fontsize=7, color="0.4",
                   transform=a.get_yaxis_transform())
        a.set_ylim(0.0, cap * 1.06)
        a.set_ylabel("settling time [s]")
        a.grid(True, alpha=0.3)
    ax.set_xticks(tps, [f"{t:g}" for t in tps])
    ax.set_xlim(*line)
    ax.set_xlabel("T_p [s]")
    ax.set_title("settling time against T_p: p10 / p50 / p90 over the starts (band and bars), every run (dots)",
                 fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    for tp, mk in zip(tps, markers * len(tps)):
        bx.axhline(tp, color="0.5", lw=0.6, ls="--")
        bx.scatter([], [], marker=mk, color="0.3", s=14, label=f"T_p = {tp:g} s (dashed)")
    for (name, _), colour in zip(series.items(), colours):
        bx.scatter([], [], marker="s", color=colour, s=14, label=name)
    bx.set_xlabel("start's distance from its slot relative to the leader, max over followers [m]")
    bx.set_title("settling time against the start's distance", fontsize=9)
    bx.legend(fontsize=7, loc="lower right", ncol=2)
    fig.tight_layout()
    out = IMG / "settling_vs_tp.png" if out is None else Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _folder_arg(text: str) -> tuple[str, Path] | Path:
    """``DIR`` or ``LABEL=DIR`` (a DIR that exists is taken whole)."""
    if Path(text).is_dir() or "=" not in text:
        return Path(text)
    label, folder = text.split("=", 1)
    return label, Path(folder)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rerun", action="store_true", help="also take the viewer screenshot")
    parser.add_argument("--at", type=float, default=16.0, help="sim_time of the screenshot [s]")
    parser.add_argument("--port", type=int, default=9877, help="port of the headless viewer")
    parser.add_argument("--sensing", action="store_true", help="also the sensing grid (36 flights)")
    parser.add_argument("--sensing-sweep", nargs="?", const=str(SENSING_SWEEP_OUT), default=None, metavar="DIR",
                        help="also the plot and table of a finished hexagon_sensing sweep "
                             f"(its output folder; default {SENSING_SWEEP_OUT.relative_to(ROOT)})")
    parser.add_argument("--settling-vs-tp", nargs="+", type=_folder_arg, default=None, metavar="[LABEL=]DIR",
                        help="also settling time against T_p and against the start's distance, from finished "
                             "sweeps' output folders (the same LABEL: one series)")
    parser.add_argument("--only", action="store_true", help="skip the pages (with --sensing-sweep or "
                                                            "--settling-vs-tp: no flights)")
    args = parser.parse_args()
    IMG.mkdir(parents=True, exist_ok=True)
    for name in () if args.only else ("hexagon_case1", "hexagon_paper_gains"):
        print("wrote", _page(name))
    if args.rerun:
        print("wrote", _screenshot("hexagon_case1", args.at, args.port))
    if args.sensing:
        print("wrote", _sensing_grid())
    if args.sensing_sweep:
        print("wrote", _sensing_sweep(Path(args.sensing_sweep)))
        print(sensing_sweep_table(Path(args.sensing_sweep)))
        print()
        print(sensing_sweep_grid(Path(args.sensing_sweep)))
    if args.settling_vs_tp:
        print("wrote", settling_vs_tp(args.settling_vs_tp))


if __name__ == "__main__":
    main()

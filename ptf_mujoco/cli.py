"""Command line: ``ptf-mujoco design | run | table | sweep | scenarios | vehicle | view``.

A shell over the Python API (:mod:`ptf_mujoco.api`): ``design`` is :func:`~ptf_mujoco.api.design`,
``run`` and ``table`` fly each controller with :func:`~ptf_mujoco.api.fly_spec` and read
the :class:`~ptf_mujoco.api.FlightResult`; what is left here is arguments, printing and
the output folder. Scenario files are read by :func:`ptf_mujoco.scenario.load_scenario`
(the API's ``load_scenario`` names its keyword overrides "(override)" in its errors; the
command line's options are read as the file's own values are).

Errors a user can cause (a bad scenario, an infeasible design) print one line
``ptf-mujoco: error: FILE: FIELD: problem (valid: ...)`` and exit with status 2.
Heavy imports (numpy, scipy, mujoco, rerun, python-control) happen inside the
command that needs them, so ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
from pathlib import Path

from .base.text import fmt, versions

EXIT_USAGE = 2


_SCENARIO_HELP = "scenario TOML file, or the name of a shipped scenario (see `ptf-mujoco scenarios`)"

#: Each command's examples, shown at the end of its --help.
EXAMPLES = {
    "design": "ptf-mujoco design paper_example2 --gamma 0.008\n  ptf-mujoco design hexagon_case1 --tp 5 --json",
    "run": "ptf-mujoco run hexagon_case1\n  ptf-mujoco run hexagon_case1 --tp 5 --duration 8 --no-rrd --out out/tp5",
    "table": "ptf-mujoco table paper_example1_case1 paper_example3 --windows 0,1,2,4",
    "sweep": "ptf-mujoco sweep tiny_hexagon --workers 2\n  ptf-mujoco sweep hexagon_envelope --resume",
    "scenarios": "ptf-mujoco scenarios",
    "view": "ptf-mujoco view out/hexagon_case1/trace.rrd",
    "vehicle": "ptf-mujoco vehicle\n  ptf-mujoco vehicle --scenario hexagon_case1",
}


def _command(sub, name: str, help: str):
    """A subcommand whose --help ends with its examples (:data:`EXAMPLES`)."""
    return sub.add_parser(name, help=help, epilog=f"example:\n  {EXAMPLES[name]}",
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="ptf-mujoco",
        description="Distributed prescribed-time formation control (Ren et al., Drones 2025) "
        "on kinematic agents and MuJoCo quadrotors.",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    d = _command(sub, "design", "Algorithm 1: PTF gains for a scenario's topology and bounds")
    d.add_argument("scenario", type=Path, help=_SCENARIO_HELP)
    g = d.add_mutually_exclusive_group()
    g.add_argument("--gamma", type=float, help="design parameter gamma in (0, gamma_max]")
    g.add_argument("--alpha", type=float, help="exponent alpha > 1 (gamma follows from eq. 19)")
    d.add_argument("--tp", type=float, help="prescribed time T_p [s]")
    d.add_argument("--json", action="store_true", help="print one JSON object instead of a table")

    r = _command(sub, "run", "run every controller of a scenario and write DIR/summary.json")
    r.add_argument("scenario", type=Path, help=_SCENARIO_HELP)
    r.add_argument("--out", type=Path, help="output folder (default: out/<scenario name>)")
    r.add_argument("--no-rrd", action="store_true",
                   help="do not write the rerun recording DIR/trace.rrd (one trace_<label>.rrd per controller when "
                        "the scenario has several), written for kinematic and MuJoCo runs alike")
    r.add_argument("--seed", type=_seed, help="replace the scenario's seed, an integer >= 0 (all randomness derives from it)")
    r.add_argument("--tp", type=float, help="replace the prescribed time T_p [s] of every ptf (and python) controller")
    r.add_argument("--duration", type=float, help="replace the simulated duration [s]")
    r.add_argument("--force", action="store_true",
                   help="overwrite results already in the output folder (the default folder's results of an "
                        "earlier run of the same scenario are replaced without it)")

    t = _command(sub, "table", "run scenarios (no recording) and print a markdown results table")
    t.add_argument("scenarios", nargs="+", type=Path, help="scenario TOML files or shipped scenario names")
    t.add_argument("--windows", type=_windows, metavar="T0,T1,...",
                   help="also give max_i |xi_i| over each window [T0, T1), [T1, T2), ... [s]")

    s = _command(sub, "sweep", "fly a base scenario from many random starts over a grid of variants "
                       "(Monte-Carlo envelope; see docs/sweep.md)")
    s.add_argument("sweep", type=Path, help="sweep TOML file, or the name of a shipped sweep "
                   "(see `ptf-mujoco scenarios`)")
    s.add_argument("--out", type=Path, help="output folder (default: out/sweeps/<sweep name>)")
    s.add_argument("--workers", type=_positive, help="parallel runs (default: the CPUs available)")
    s.add_argument("--backend", choices=("local", "ray"), default="local",
                   help="local worker processes, or Ray tasks (needs the 'cluster' extra)")
    s.add_argument("--address", help="Ray cluster address HOST:PORT (default: start a local Ray)")
    s.add_argument("--samples", type=_positive, help="replace the sweep file's number of starts per group")
    s.add_argument("--resume", action="store_true", help="fly only the runs missing from DIR/runs.csv")
    s.add_argument("--force", action="store_true", help="delete the results already in the output folder")

    _command(sub, "scenarios", "list the shipped scenarios and sweeps (run them by name)")

    w = _command(sub, "view", "open a recording in the rerun viewer")
    w.add_argument("recording", type=Path, help=".rrd file written by `run`")

    v = _command(sub, "vehicle", "vehicle parameters, inner-loop gains, bandwidths and margins")
    v.add_argument("model", nargs="?", type=Path, help="MJCF model (default: models/quad_swarm.xml)")
    v.add_argument("--scenario", type=Path,
                   help="take the model, inner-loop rate and [inner_loop] pole targets from a mujoco scenario")
    return p


def _windows(text: str) -> list[float]:
    try:
        edges = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--windows: {text!r} is not a comma-separated list of times") from None
    if len(edges) < 2 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise argparse.ArgumentTypeError(f"--windows: {text!r} (valid: at least two increasing times [s])")
    return edges


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (valid: an integer >= 1)") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is out of range (valid: an integer >= 1)")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seed: {text!r} is not an integer (valid: an integer >= 0)") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"--seed: {value} is out of range (valid: an integer >= 0)")
    return value


def main(argv: list[str] | None = None) -> int:
    import signal

    # Ctrl-C must interrupt even when the parent shell ignores SIGINT (background jobs, CI)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    args = _parser().parse_args(argv)
    from ptf_mujoco.base.errors import PTFError

    try:
        commands = {"design": _design, "run": _run, "vehicle": _vehicle, "table": _table, "view": _view,
                    "sweep": _sweep, "scenarios": _scenarios}
        return commands[args.command](args)
    except PTFError as exc:
        print(f"ptf-mujoco: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("ptf-mujoco: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader went away (``ptf-mujoco scenarios | head``): stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


def _overrides(args) -> dict:
    o = {}
    for key in ("tp", "gamma", "alpha"):
        val = getattr(args, key, None)
        if val is not None:
            o[key] = val
    return o


def _design(args) -> int:
    from ptf_mujoco.api import design
    from ptf_mujoco.scenario import load_scenario

    scenario = load_scenario(args.scenario, overrides=_overrides(args))
    d = design(scenario).to_dict()
    if args.json:
        print(json.dumps(d))
        return 0
    rows = [
        ("T_p [s]", d["tp"]), ("gamma", d["gamma"]), ("gamma_max", d["gamma_max"]),
        ("alpha (eq. 19 roots)", ", ".join(f"{a:.6g}" for a in d["alpha"])),
        ("c [m/s]", d["c"]), ("epsilon [m/s]", d["epsilon"]),
        ("lambda = lambda_min(H_bar)/2", d["lambda"]), ("lambda_min(H_bar)", d["lambda_min_H_bar"]),
        ("zeta_max", d["zeta_max"]), ("phi", d["phi"]), ("rho_1", d["rho_1"]), ("rho_2", d["rho_2"]),
        ("fixed-time bound [s]", d["fixed_time_bound"]),
    ]
    print(f"Algorithm 1 for {scenario.path} (d_max = {scenario.d_max:g}, u0_max = {scenario.u0_max:g})")
    for k, v in rows:
        print(f"  {k:<30} {v if isinstance(v, str) else f'{v:.6g}'}")
    return 0


def _secs(x) -> str:
    """A time with its unit, or "never"."""
    text = fmt(x)
    return text if text in ("never", "-") else f"{text} s"


EXIT_FAILED_RUN = 1


def _prepare_out(out: Path, force: bool, *, scenario=None) -> Path:
    """Create the output folder; refuse to mix with an earlier run's results unless forced.

    Returns the folder to write into: ``out`` itself, or, where ``scenario`` is given (the
    default folder) and ``out`` holds the results of an earlier run of that same scenario
    file, a new folder beside it that :func:`_swap_in` puts in its place once the run is
    complete (the earlier results stay as they were until then).
    """
    from ptf_mujoco.base.errors import ScenarioError

    if out.exists() and not out.is_dir():
        raise ScenarioError(out, "--out", "exists and is not a folder")
    old = [out / "summary.json", *sorted(out.glob("trace*.rrd"))] if out.is_dir() else []
    old = [p for p in old if p.exists()]
    if old and not force and scenario is not None and _earlier_run_of(out, scenario):
        import tempfile

        return Path(tempfile.mkdtemp(prefix=f".{out.name}.new-", dir=out.parent))
    if old and not force:
        raise ScenarioError(out, "--out", f"already holds results ({', '.join(p.name for p in old)}); "
                            "use --force to overwrite or choose another folder")
    out.mkdir(parents=True, exist_ok=True)
    for p in old:  # forced: remove them first, so an interrupted run leaves no stale result
        p.unlink()
    return out


def _earlier_run_of(out: Path, scenario) -> bool:
    """Whether ``out`` holds only an earlier run's results of this scenario file (summary.json says so)."""
    import json

    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        return False
    if not isinstance(summary, dict) or not isinstance(summary.get("scenario_file"), str):
        return False
    # the same file however it was named (a relative name is one from this folder, as out/ is)
    if Path(summary["scenario_file"]).resolve() != Path(scenario.path).resolve():
        return False
    ours = {"summary.json"} | {p.name for p in out.glob("trace*.rrd")}
    return all(p.name in ours for p in out.iterdir())


def _swap_in(work: Path, out: Path) -> None:
    """Put the complete results in ``work`` in place of the earlier ones in ``out``."""
    import shutil

    if work == out:
        return
    old = out.with_name(f"{work.name}.old")
    out.rename(old)
    work.rename(out)
    shutil.rmtree(old, ignore_errors=True)


def _run(args) -> int:
    from ptf_mujoco.flight.runner import make_plant
    from ptf_mujoco.scenario import load_scenario

    overrides = None if args.tp is None else {"tp": args.tp}
    scenario = load_scenario(args.scenario, seed=args.seed, overrides=overrides, duration=args.duration)
    plant = make_plant(scenario)  # a model that does not load is bad input: fail before any output
    out = args.out if args.out is not None else Path("out") / scenario.name
    work = _prepare_out(out, args.force, scenario=scenario if args.out is None else None)
    try:
        return _fly_and_write(args, scenario, plant, out, work)
    finally:
        if work != out and work.exists():  # interrupted or failed before the swap: the earlier results stay
            import shutil

            shutil.rmtree(work, ignore_errors=True)


def _fly_and_write(args, scenario, plant, out: Path, work: Path) -> int:
    """The runs of ``_run``, written into ``work`` and, once complete, put in place at ``out``."""
    from ptf_mujoco.api import fly_spec
    from ptf_mujoco.base.io import write_json_atomic

    announce = functools.partial(_announce, settle_tol=scenario.settle_tol)
    flights = [fly_spec(scenario, spec, plant, before_flight=announce) for spec in scenario.controllers]
    print(f"{scenario.name}: {scenario.plant} plant, {scenario.duration:g} s, dt = {scenario.dt:g} s, "
          f"settle_tol = {scenario.settle_tol:g} m, seed = {scenario.seed}")
    print(_table_header())
    for f in flights:
        print(_table_row(f.label, f.record.metrics))
    for f in flights:
        if not f.record.ok:
            print(f"{f.label}: FAILED: {f.record.reason}", file=sys.stderr)
    for f in flights:
        if f.record.vehicles is not None:
            print(_vehicle_line(f.label, f.record))
    if not args.no_rrd:
        flights = [_record(f, work, out, len(flights)) for f in flights]
    failed = [f for f in flights if not f.record.ok]
    record_failed = any(f.record.recording.error is not None for f in flights)
    entries = [f.summary for f in flights]
    summary = {
        "scenario": scenario.name,
        "scenario_file": scenario.path,
        "scenario_sha256": scenario.digest(),
        "plant": scenario.plant,
        "duration": scenario.duration,
        "physics_dt": scenario.dt,
        "seed": scenario.seed,
        "status": "failed" if failed else "ok",
        "versions": versions(),
        "runs": entries,
    }
    summary["design_bounds"] = _design_bounds(scenario)
    if not summary["design_bounds"]["hold"]:
        print("warning: the scenario's signals exceed the design bounds d_max / u0_max "
              f"({summary['design_bounds']})", file=sys.stderr)
    if failed:
        summary["reason"] = "; ".join(f"{f.label}: {f.record.reason}" for f in failed)
    write_json_atomic(work / "summary.json", summary)
    _swap_in(work, out)
    print(f"wrote {out / 'summary.json'}")
    return EXIT_FAILED_RUN if failed or record_failed else 0


def _record(flight, work: Path, out: Path, n_runs: int):
    """``flight`` recorded into ``work`` (a FlightResult whose entry names the file at ``out``, or the error)."""
    name = "trace.rrd" if n_runs == 1 else f"trace_{flight.label}.rrd"
    try:
        flight.to_rerun(work / name)
    except Exception as exc:  # the results stand without their recording
        error = f"{type(exc).__name__}: {exc}"
        print(f"{flight.label}: recording not written: {error}", file=sys.stderr)
        return flight.with_recording(None, error)
    print(f"wrote {out / name}")
    return flight.with_recording(str(out / name))


def _vehicle_line(label: str, record) -> str:
    """What a run on vehicles did: its verdict, the closest approach and the saturation."""
    f, v = record.feasibility, record.vehicles
    verdict = "feasible" if f["feasible"] else "NOT feasible"
    return (f"{label}: T_p = {fmt(record.metrics.tp)} s is {verdict} (reach {_secs(f['reach_time'])}, "
            f"predicted settling {_secs(f['predicted_settling'])}); min separation "
            f"{v.min_separation:.3f} m between centres, {fmt(v.min_hull_separation, '.3f')} m between hulls; "
            f"saturated {100 * v.saturation_fraction:.1f} % of steps")


def _announce(spec, verdict: dict, *, settle_tol: float) -> None:
    """The feasibility verdict of one controller, printed before it flies (stderr when infeasible)."""
    if verdict.get("predicted_settling") is None:
        print(f"{spec.label}: no verdict before the flight ({verdict.get('preview_error', 'no preview')})",
              file=sys.stderr)
        return
    tp = verdict.get("tp")
    if verdict["feasible"]:
        print(f"{spec.label}: before the flight: T_p = {fmt(tp)} s is feasible (reach {_secs(verdict['reach_time'])}, "
              f"predicted settling {_secs(verdict['predicted_settling'])})")
    else:
        least = verdict["min_feasible_tp"]
        from ptf_mujoco.flight.feasibility import SENSING_SHARE

        floor = verdict.get("sensing_floor")
        if not verdict.get("collision_avoidance", True):
            why = verdict.get("collision_avoidance_problem", "safety = 'none': nothing keeps the vehicles apart")
            least = f"none without collision avoidance ({why})"
        elif floor is not None and floor > SENSING_SHARE * settle_tol:
            least = (f"none with this sensor: estimation alone leaves {fmt(floor, '.3f')} m of formation error, "
                     f"more than the {fmt(SENSING_SHARE * settle_tol, '.3f')} m of the tolerance it may take")
        else:
            least = "none: the preview never settles" if math.isinf(least) else f"{fmt(least)} s"
        print(f"{spec.label}: before the flight: T_p = {fmt(tp)} s is NOT feasible from this start (reach "
              f"{_secs(verdict['reach_time'])}, predicted settling {_secs(verdict['predicted_settling'])}); "
              f"smallest feasible T_p {least}", file=sys.stderr)


def _design_bounds(scenario) -> dict:
    """Do the scenario's own signals respect the bounds Algorithm 1 was given?

    Theorem 1 assumes |d_i| <= d_max and |u_0| <= u0_max (infinity norm). On the kinematic
    plant both are checked; on vehicles the leader's planned velocity is (the disturbance
    there is a force or wind, not a velocity).
    """
    lead = scenario.leader_velocity.bound()
    d = {"u0_max": scenario.u0_max, "leader_velocity_bound": lead}
    hold = lead <= scenario.u0_max + 1e-12
    if scenario.plant == "kinematic":
        dist = scenario.disturbance.bound()
        d.update(d_max=scenario.d_max, disturbance_bound=dist)
        hold = hold and dist <= scenario.d_max + 1e-12
    d["hold"] = bool(hold)
    return d


def _table_header() -> str:
    return (f"{'label':<22} {'T_p [s]':>8} {'settle [s]':>10} {'max>T_p [m]':>12} {'rms>T_p [m]':>12} "
            f"{'energy':>12}")


def _table_row(label: str, m) -> str:
    return (f"{label:<22} {fmt(m.tp):>8} {fmt(m.settling_time):>10} {fmt(m.max_error_after_tp):>12} "
            f"{fmt(m.rms_error_after_tp):>12} {fmt(m.energy):>12}")


def _table(args) -> int:
    from ptf_mujoco.api import fly_spec
    from ptf_mujoco.flight.metrics import max_error
    from ptf_mujoco.flight.runner import make_plant
    from ptf_mujoco.scenario import load_scenario

    scenarios = [load_scenario(p) for p in args.scenarios]  # validate all before running any
    edges = args.windows or []
    windows = list(zip(edges, edges[1:]))
    head = "| scenario | plant | controller | T_p [s] | settling [s] | max error after T_p [m] " \
           "| RMS error after T_p [m] | energy [m^2/s] |"
    head += "".join(f" max error {a:g}-{b:g} s [m] |" for a, b in windows)
    vehicles = any(sc.plant == "mujoco" for sc in scenarios)
    if vehicles:  # what the vehicles spend (momentum theory), and how hard they were pushed
        head += " status | rotor energy [J/vehicle] | peak rotor power [W] | saturated [% of steps] |"
    print(head)
    print("|---" * (8 + len(windows) + 4 * vehicles) + "|", flush=True)
    from tqdm import tqdm

    bar = tqdm(total=sum(len(sc.controllers) for sc in scenarios), unit="run", file=sys.stderr,
               disable=not sys.stderr.isatty(), dynamic_ncols=True)
    for sc in scenarios:
        plant = make_plant(sc)
        for spec in sc.controllers:
            bar.set_description(f"{sc.name}/{spec.label}")
            r = fly_spec(sc, spec, plant)
            bar.update(1)
            m = r.record.metrics
            row = (f"| {sc.name} | {sc.plant} | {r.label} | {fmt(m.tp)} | {fmt(m.settling_time)} | "
                   f"{fmt(m.max_error_after_tp, '.3f')} | {fmt(m.rms_error_after_tp, '.3f')} | {fmt(m.energy)} |")
            if windows:
                e, t = max_error(r.run.result), r.t
                for a, b in windows:
                    sel = (t >= a - 1e-9) & (t < b - 1e-9) if b < t[-1] + 1e-9 else (t >= a - 1e-9)
                    row += f" {fmt(float(e[sel].max()) if sel.any() else None, '.3f')} |"
            if vehicles:
                row += _vehicle_cells(r.record)
            bar.write(row, file=sys.stdout)
            sys.stdout.flush()
    bar.close()
    return 0


def _vehicle_cells(record) -> str:
    """Table cells of a run (a RunSummary): status, followers' mean rotor energy and peak power, saturation."""
    v = record.vehicles
    power = None if v is None else v.rotor_power
    if power is None:  # no vehicles (or no sample of their rotors)
        return " " + record.status + " | n/a | n/a | n/a |"
    peak = max(power.peak_W[1:])  # vehicle 0 is the leader
    return (f" {record.status} | {power.followers_energy:.0f} | {peak:.0f} | "
            f"{100 * v.saturation_fraction:.1f} |")


def _sweep(args) -> int:
    from ptf_mujoco.sweep.run import run_sweep

    return run_sweep(args.sweep, out=args.out, workers=args.workers, backend=args.backend, address=args.address,
                     samples=args.samples, resume=args.resume, force=args.force)


def _scenarios(args) -> int:
    """The shipped scenarios and sweeps, by the names `run`, `table` and `sweep` accept."""
    from ptf_mujoco.base.paths import SCENARIOS_DIR
    from ptf_mujoco.scenario import load_scenario, shipped_files
    from ptf_mujoco.scenario.tomltable import read_toml
    from ptf_mujoco.sweep.run import load_sweep

    print("scenarios (ptf-mujoco run NAME):")
    for f in shipped_files():
        sc = load_scenario(f)
        name = f.relative_to(SCENARIOS_DIR).with_suffix("").as_posix()
        print(f"  {name:<28} {sc.plant:<9} {len(sc.controllers)} controller(s)  {sc.description}")
    print("sweeps (ptf-mujoco sweep NAME):")
    for f in shipped_files("sweeps"):
        if "base" not in read_toml(f)[0]:
            continue  # a base scenario kept beside the sweeps that use it
        sw = load_sweep(f)
        print(f"  {f.stem:<28} {len(sw.plan.groups)} group(s) x {sw.plan.samples} starts  {sw.description}")
    print(f"(files in {SCENARIOS_DIR})")
    return 0


def _view(args) -> int:
    from ptf_mujoco.base.errors import ScenarioError
    from ptf_mujoco.record.rrd import view

    if not args.recording.is_file():
        raise ScenarioError(args.recording, "", "no such recording")
    view(args.recording, wait=True)
    return 0


def _vehicle(args) -> int:
    from ptf_mujoco.vehicle.report import report

    if args.scenario is None:
        print(report(args.model))
        return 0
    from ptf_mujoco.base.errors import ScenarioError
    from ptf_mujoco.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if scenario.mujoco is None:
        raise ScenarioError(args.scenario, "plant", "is not 'mujoco': it has no vehicles", "mujoco")
    if args.model is not None:
        raise ScenarioError(args.scenario, "model", "give either MODEL or --scenario, not both")
    m = scenario.mujoco
    print(report(m.model, sample_time=m.inner_dt, options=m.inner_loop))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

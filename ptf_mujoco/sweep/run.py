"""Monte-Carlo sweeps: one base scenario flown from many random starts, over a grid of variants.

A sweep file (TOML) names a base scenario, how follower starts are drawn, and which
values to vary (T_p, graph, controller, scenario seed, faults). Every combination of
the varied values is a *group*; every group is flown from the same ``samples`` starts
(common random numbers: start k is drawn from (seed, k) alone). See ``docs/sweep.md``.

Runs are independent, so they are flown in worker processes (``local`` backend) or as
Ray tasks (``ray`` backend). A local worker warms up once (:func:`warm_up`; forked
from the warmed-up command where that is safe, :func:`start_method`) and then takes one
run at a time, the longest first. Each finished run is appended to ``runs.csv`` at once;
at the end the file is rewritten in canonical order, so a finished sweep's files do
not depend on worker timing, on the backend, or on an interruption and ``--resume``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

from ptf_mujoco.base.errors import PTFError, ScenarioError
from ptf_mujoco.base.io import replace_durably, write_json_atomic
from ptf_mujoco.flight.summary import RunSummary

from .plan import (
    Group,
    Plan,
    Sweep,
    _cell,
    load_sweep,
)
from .stats import (
    _plots,
    _worst,
    group_stats,
    markdown_table,
)

#: Files and folders a sweep writes into its output folder.
OUTPUTS = ("runs.csv", "sweep.json", "settling.png", "start_vs_settling.png", "worst", ".sweep-state.json")


#: runs.csv columns before the start positions p{i}_x, p{i}_y, p{i}_z.
COLUMNS = ("sample", "graph", "tp", "controller", "seed", "faults", "sensing", "sensing_noise", "sensing_latency",
           "sensing_rate", "status", "reason", "settling_time",
           "settled_by_tp", "max_error_after_tp", "rms_error_after_tp", "detour", "min_separation",
           "min_hull_separation",
           "feasible", "predicted_settling", "predicted_settling_slow", "margin", "speed_limited", "min_feasible_tp",
           "energy", "rotor_energy", "saturation_fraction",
           "wall_s")
#: Result columns added after runs.csv was first written. --resume reads a file from
#: before them (its header is this one without them) with these cells empty; those runs
#: are not flown again, so their group statistics of these columns count fewer runs.
ADDED_COLUMNS = ("detour", "predicted_settling_slow", "margin", "speed_limited")
#: Columns that identify a run (the rest are its results).
KEY_COLUMNS = ("sample", "graph", "tp", "controller", "seed", "faults", "sensing")
_STATUS = COLUMNS.index("status")


# --------------------------------------------------------------------------- one run

def columns(n_followers: int, dim: int) -> list[str]:
    axes = "xyz"[:dim]
    return list(COLUMNS) + [f"p{i + 1}_{a}" for i in range(n_followers) for a in axes]


def fly(plan: Plan, sample: int, group_index: int) -> list[str]:
    """Fly one run; its runs.csv row (strings). A run that raises is a failed row."""
    from ptf_mujoco.flight.runner import make_plant, run_controller

    t0 = time.perf_counter()
    g = plan.groups[group_index]
    record = error = None
    try:
        sc = plan.scenario(sample, g)
        spec = next(x for x in sc.controllers if x.label == g.controller)
        record = run_controller(sc, spec, make_plant(sc)).summary_record
    except PTFError as exc:
        error = f"error: {exc}"
    except Exception as exc:  # a crash in one run is that run's result, not the sweep's end
        error = f"error: {type(exc).__name__}: {exc}"
    return row_from_summary(plan, sample, g, record, time.perf_counter() - t0, error=error)


def row_from_summary(plan: Plan, sample: int, g: Group, s: RunSummary | None, wall: float, *,
                     error: str | None = None) -> list[str]:
    """One run's runs.csv row (strings, :data:`COLUMNS` then the start positions).

    Parameters
    ----------
    plan : Plan
        The sweep's plan (the start positions of ``sample``).
    sample : int
        The start's index.
    g : Group
        The run's group.
    s : RunSummary or None
        The run's summary; None for a run that raised before it had one.
    wall : float
        The run's wall time [s].
    error : str, optional
        Why a run without a summary failed (its ``reason``).
    """
    if s is None:  # only the failure is known
        status, reason, settling, metrics, feas, v = "failed", error, None, None, {}, None
    else:
        status, reason, settling, metrics, v = s.status, s.reason, s.metrics.settling_time, s.metrics, s.vehicles
        feas = s.feasibility or {}
    settled = None
    if settling is not None and g.tp is not None:
        settled = status == "ok" and float(settling) <= g.tp
    elif status != "ok":
        settled = False
    power = None if v is None else v.rotor_power
    values = {
        "sample": sample, "graph": g.graph, "tp": g.tp, "controller": g.controller, "seed": g.seed,
        "faults": g.faults, "sensing": g.sensing,
        "sensing_noise": None if g.sensing_spec is None else g.sensing_spec.position_noise,
        "sensing_latency": None if g.sensing_spec is None else g.sensing_spec.latency,
        "sensing_rate": g.sensing_rate, "status": status, "reason": reason, "settling_time": settling,
        "settled_by_tp": settled, "max_error_after_tp": None if metrics is None else metrics.max_error_after_tp,
        "rms_error_after_tp": None if metrics is None else metrics.rms_error_after_tp,
        "detour": None if metrics is None else metrics.detour,
        "min_separation": None if v is None else v.min_separation,
        "min_hull_separation": None if v is None else v.min_hull_separation,
        "feasible": None if s is None else s.feasible,
        "predicted_settling": feas.get("predicted_settling"),
        "predicted_settling_slow": feas.get("predicted_settling_slow"), "margin": feas.get("margin"),
        "speed_limited": feas.get("speed_limited"), "min_feasible_tp": feas.get("min_feasible_tp"),
        "energy": None if metrics is None else metrics.energy,
        "rotor_energy": None if power is None else power.followers_energy,
        "saturation_fraction": None if v is None else v.saturation_fraction, "wall_s": wall,
    }
    row = [_cell(values[c]) for c in COLUMNS]
    row += [_cell(float(x)) for x in plan.starts[sample].ravel()]
    return row


# --------------------------------------------------------------------------- workers
_WORKER: dict = {}
#: (base scenario file, controller label) pairs whose warm-up run this process has flown
#: (a forked worker inherits the set with the rest of its parent's memory).
_WARM: set = set()


def warm_up(plan: Plan) -> tuple[float, int]:
    """Pay, once in this process, what every run of ``plan`` needs and no run owns.

    For each controller label the plan flies, one throw-away run of one sample period
    (``sample_dt`` of the base) from start 0 of that label's first group: it imports the
    plant, law, filter and verdict modules, compiles the model (``vehicle.load_model``
    keeps it per process), designs the inner loop (``mujoco_plant.inner_loop_design``),
    loads the numba kernels from their cache (or compiles them once) and fills any
    other per-process cache a run reads. Its row is discarded, so the sweep's rows do not
    depend on it. A label this process (or the process it was forked from) has warmed up
    before is skipped.

    Parameters
    ----------
    plan : Plan
        The sweep's plan.

    Returns
    -------
    seconds : float
        Wall time spent [s] (microseconds when everything was warm already).
    runs : int
        Warm-up runs flown (0 when everything was warm already).
    """
    t0 = time.perf_counter()
    runs = 0
    for g in plan.groups:
        key = (plan.base_file, g.controller)
        if key in _WARM:
            continue
        _WARM.add(key)
        try:
            period = plan.scenario(0, g).sample_dt
        except Exception:  # a scenario that does not build: its runs report the error
            continue
        fly(dataclasses.replace(plan, duration=period), 0, g.index)  # fly() turns any error into a row
        runs += 1
    return time.perf_counter() - t0, runs


def _watch_parent(parent: int) -> None:
    """End this worker when the process that started it is gone (killed, not joined)."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(plan: Plan, parent: int, warm_q) -> None:
    """The pool's initializer: runs once in each worker, before its first run.

    Puts (pid, (warm-up [s], warm-up runs)) on ``warm_q``, whether or not the worker
    then gets a run.
    """
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends the pool
    _WORKER["plan"] = plan
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    warm_q.put((os.getpid(), warm_up(plan)))  # a forked worker finds it done: (~0 s, 0 runs)


def _worker_fly(task: tuple[int, int]) -> tuple[int, int, list[str], int, float]:
    """One run in a worker: (sample, group index, row, worker pid, the run's CPU time [s])."""
    sample, gi = task
    c0 = time.process_time()
    row = fly(_WORKER["plan"], sample, gi)
    return sample, gi, row, os.getpid(), time.process_time() - c0


def fly_batch(plan: Plan, batch: list[tuple[int, int]]) -> list[tuple[int, int, list[str]]]:
    """A batch of runs in one task (the Ray backend's unit of work)."""
    return [(k, gi, fly(plan, k, gi)) for k, gi in batch]


def handout_order(plan: Plan, tasks: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """``tasks`` in the order they are handed to the workers: the longest first.

    Every run of a sweep flies the same duration D, and its feasibility verdict previews
    the law over max(D, T_p); so a run costs about a D + b max(D, T_p) and a group with a
    T_p beyond D is flown first. Runs of equal expected length keep the canonical order
    (a stable sort). The order affects when rows arrive, never what they hold.

    Parameters
    ----------
    plan : Plan
        The sweep's plan.
    tasks : list of (sample, group index)
        The runs to fly.

    Returns
    -------
    list of (sample, group index)
        The same runs, reordered.
    """
    if not tasks:
        return []
    # the base's duration when the sweep keeps it (start 0 of every group was parsed by load_sweep)
    d = plan.duration if plan.duration is not None else plan.scenario(0, plan.groups[0]).duration
    return sorted(tasks, key=lambda t: -max(d, plan.groups[t[1]].tp or 0.0))


def start_method() -> str:
    """How the local backend starts its workers: ``"fork"`` where that is safe, else ``"spawn"``.

    Why fork: a forked worker is a copy of its parent after :func:`warm_up` -- imports
    (about 0.5 s), the compiled model, the inner-loop design (python-control's import and
    the design, about 1.2 s), the numba kernels (about 0.2 s from their cache) -- so the
    warm-up is paid once per sweep, by the parent, which needs it anyway to fly the worst
    runs again after the sweep. Spawned workers pay it each at their start (about 2.2 s,
    in parallel with each other), and the parent once more at the end.

    Why it is safe here: fork copies only the calling thread, so it breaks a child only
    if another thread holds a lock that the child then takes. Fork is chosen only when
    this process runs no other Python thread (the sweep's progress bar runs without
    tqdm's monitor thread); numpy's and scipy's OpenBLAS stop their thread pools in a
    ``pthread_atfork`` handler; numba starts threads only for parallel kernels (the
    project has none); MuJoCo starts none unless a thread pool is bound (none is).
    Spawn where fork is missing (Windows) or unsafe with the system's frameworks
    (macOS), and where other Python threads run (a program that embeds the sweep); then
    each worker's initializer does the whole warm-up itself.
    """
    import multiprocessing as mp

    if sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods() and threading.active_count() == 1:
        return "fork"
    return "spawn"


def _run_local(plan: Plan, tasks, workers: int, emit, *, method: str | None = None) -> dict:
    """Fly ``tasks`` on ``workers`` processes, calling ``emit(sample, group, row)`` as each run ends.

    One run at a time per worker (``imap_unordered`` with chunksize 1): a worker takes
    the next run as soon as it hands in its last, so no worker idles while runs wait;
    the runs are handed out longest first (:func:`handout_order`).

    Parameters
    ----------
    plan : Plan
        The sweep's plan.
    tasks : list of (sample, group index)
        The runs to fly.
    workers : int
        Processes; 1 (or a single task) flies them in this process.
    emit : callable
        Called in this process with (sample, group index, row) for every finished run.
    method : {"fork", "spawn"}, optional
        The workers' start method; default :func:`start_method`.

    Returns
    -------
    dict
        How the work went (rows aside): ``start_method`` (None in this process),
        ``parent_warm_up`` [s] (this process's warm-up before it forked the workers, or
        before its own runs; None for spawn) and ``workers``: per worker pid a dict of
        ``warm_up_s`` [s] and ``warm_up_runs`` (its initializer's warm-up), ``runs`` (runs
        it flew) and ``run_cpu_s`` (their CPU time [s]).
    """
    tasks = handout_order(plan, list(tasks))
    if workers <= 1 or len(tasks) <= 1:
        secs, n = warm_up(plan)
        c0 = time.process_time()
        for k, gi in tasks:
            emit(k, gi, fly(plan, k, gi))
        me = {"warm_up_s": secs, "warm_up_runs": n, "runs": len(tasks), "run_cpu_s": time.process_time() - c0}
        return {"start_method": None, "parent_warm_up": secs, "workers": {os.getpid(): me}}
    import multiprocessing as mp

    method = method or start_method()
    parent_warm = warm_up(plan)[0] if method == "fork" else None  # the workers inherit it
    per: dict[int, dict] = {}
    ctx = mp.get_context(method)
    warm_q = ctx.SimpleQueue()
    pool = ctx.Pool(min(workers, len(tasks)), initializer=_worker_init, initargs=(plan, os.getpid(), warm_q))
    try:
        for k, gi, row, pid, cpu in pool.imap_unordered(_worker_fly, tasks, chunksize=1):
            emit(k, gi, row)
            w = per.setdefault(pid, {"runs": 0, "run_cpu_s": 0.0})
            w["runs"] += 1
            w["run_cpu_s"] += cpu
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
    while not warm_q.empty():
        pid, (secs, n) = warm_q.get()
        per.setdefault(pid, {"runs": 0, "run_cpu_s": 0.0}).update(warm_up_s=secs, warm_up_runs=n)
    warm_q.close()
    return {"start_method": method, "parent_warm_up": parent_warm, "workers": per}


def _import_ray():
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage report from a testbed
    try:
        import ray
    except ImportError:
        raise PTFError("--backend ray needs Ray, which is not installed: pip install 'ptf-mujoco[cluster]'") from None
    return ray


def _run_ray(plan: Plan, tasks, workers: int, address: str | None, emit) -> None:
    ray = _import_ray()
    import logging

    kw = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING, ignore_reinit_error=True)
    try:
        if address:
            ray.init(address=address, **kw)
        else:
            ray.init(num_cpus=workers, **kw)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PTFError(f"--address {address}: cannot connect to Ray: {first}") from None
    try:
        cpus = max(1, int(ray.cluster_resources().get("CPU", workers)))
        size = max(1, min(32, math.ceil(len(tasks) / (4 * cpus))))  # several batches per CPU, few tasks
        remote = ray.remote(num_cpus=1, max_retries=2)(fly_batch)
        plan_ref = ray.put(plan)
        pending = [remote.remote(plan_ref, tasks[i:i + size]) for i in range(0, len(tasks), size)]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for k, gi, row in ray.get(done[0]):
                    emit(k, gi, row)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        ray.shutdown()


# --------------------------------------------------------------------------- output files
def _csv_line(row: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(row)
    return buf.getvalue()


def _write_text_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        replace_durably(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_rows(path: Path, header: list[str]) -> list[list[str]]:
    """Complete rows of a runs.csv, laid out as ``header`` (a torn last line, from a killed sweep, is dropped).

    A file written before some of :data:`ADDED_COLUMNS` existed (its header is ``header``
    without them, in the same order) is read with those cells empty; any other header is
    another sweep's.
    """
    text = path.read_text(encoding="utf-8")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the last line was being written
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return []
    old = rows[0]
    if old != header and [c for c in header if c in old or c not in ADDED_COLUMNS] != old:
        raise ScenarioError(path, "--resume", "its columns are not this sweep's", "use --force to start over")
    complete = [r for r in rows[1:] if len(r) == len(old)]
    if old == header:
        return complete
    at = [old.index(c) if c in old else None for c in header]
    return [[r[i] if i is not None else "" for i in at] for r in complete]


def _prepare(out: Path, force: bool, resume: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ScenarioError(out, "--out", "exists and is not a folder")
    if force and resume:
        raise ScenarioError(out, "--force", "give either --force or --resume, not both")
    if out.is_dir() and any(out.iterdir()) and not (force or resume):
        names = sorted(p.name for p in out.iterdir())
        raise ScenarioError(out, "--out", f"is not empty ({', '.join(names[:4])}{', ...' if len(names) > 4 else ''}); "
                            "use --resume to continue a sweep, --force to start over, or choose another folder")
    out.mkdir(parents=True, exist_ok=True)
    if force:
        for name in OUTPUTS:
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()


def _fly_worst(out: Path, sweep: Sweep, group: Group, sample: int) -> dict:
    """Fly a group's worst run again, with its recording and its summary."""
    from ptf_mujoco.flight.runner import make_plant, run_controller

    folder = out / "worst" / group.slug(sweep.varied)
    folder.mkdir(parents=True, exist_ok=True)
    sc = sweep.plan.scenario(sample, group)
    spec = next(x for x in sc.controllers if x.label == group.controller)
    try:
        run = run_controller(sc, spec, make_plant(sc))
    except Exception as exc:  # the same error the sweep's row records
        reason = f"error: {type(exc).__name__}: {exc}"
        write_json_atomic(folder / "summary.json", {"sweep": sweep.name, "sample": sample, "status": "failed",
                                                    "reason": " ".join(reason.split())})
        return {"sample": sample, "folder": str(folder.relative_to(out)), "recording": None}
    from ptf_mujoco.record.rrd import record_run

    record = run.summary_record
    try:
        path = record_run(run.result, folder / "trace.rrd", edges=sc.topology.edges(), slot_offsets=sc.offsets,
                          recording_id=f"{sweep.name}/{group.slug(sweep.varied)}/sample{sample}",
                          tp=run.metrics.tp, settle_tol=sc.settle_tol,
                          geometry_stride=max(1, round(0.01 / sc.sample_dt)))
        record = record.with_recording(str(path))
    except Exception as exc:  # the summary stands without its recording
        record = record.with_recording(None, f"{type(exc).__name__}: {exc}")
    summary = {"sweep": sweep.name, "sample": sample, "group": group.label(sweep.varied), "scenario": sc.name,
               "scenario_sha256": sc.digest(), "plant": sc.plant, "duration": sc.duration, "seed": sc.seed,
               "follower_positions": sc.follower_positions, "status": record.status, "runs": [record.to_dict()]}
    write_json_atomic(folder / "summary.json", summary)
    rec = None if record.recording.path is None else str((folder / "trace.rrd").relative_to(out))
    return {"sample": sample, "folder": str(folder.relative_to(out)), "recording": rec}


def _sensing_json(g: Group) -> dict | None:
    """The sensor a group flies, as sweep.json holds it (``rate`` resolved to samples per second [Hz])."""
    spec = g.sensing_spec
    if spec is None:
        return None
    return {"preset": spec.preset, "position_noise": spec.position_noise, "latency": spec.latency,
            "rate": g.sensing_rate, "loss": spec.loss, "imu_noise": spec.imu_noise, "cell": g.cell()}


# --------------------------------------------------------------------------- the command
def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def run_sweep(path: str | Path, *, out: Path | None = None, workers: int | None = None, backend: str = "local",
              address: str | None = None, samples: int | None = None, resume: bool = False,
              force: bool = False, stream=None) -> int:
    """``ptf-mujoco sweep``: validate, fly the missing runs, write the outputs. Returns the exit status."""
    stream = sys.stdout if stream is None else stream
    sweep = load_sweep(path, samples=samples)
    if address and backend != "ray":
        raise ScenarioError(path, "--address", "is for --backend ray")
    if backend == "ray":
        _import_ray()  # before anything is written
    workers = workers or default_workers()
    plan = sweep.plan
    out = Path("out") / "sweeps" / sweep.name if out is None else Path(out)
    header = columns(plan.starts.shape[1], plan.starts.shape[2])
    state_path = out / ".sweep-state.json"
    kept: dict[tuple[int, int], list[str]] = {}
    if resume and state_path.is_file():
        import json

        try:
            state = json.loads(state_path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            state = {}
        if state.get("sweep_sha256") != sweep.sha256 or state.get("base_sha256") != sweep.base_sha256:
            raise ScenarioError(out, "--resume", "these results come from another version of the sweep or its base",
                                "use --force to start over")
    _prepare(out, force, resume)
    by_key = {g.key(): g.index for g in plan.groups}
    csv_path = out / "runs.csv"
    if resume and csv_path.is_file():
        for r in read_rows(csv_path, header):
            gi = by_key.get(tuple(r[1:len(KEY_COLUMNS)]))
            k = int(r[0])
            if gi is not None and k < plan.samples:
                kept[(k, gi)] = r
    write_json_atomic(state_path, {"sweep_sha256": sweep.sha256, "base_sha256": sweep.base_sha256})
    # start the file from the rows kept (also drops a torn last line), then append
    _write_text_atomic(csv_path, "".join(_csv_line(r) for r in [header, *kept.values()]))
    tasks = [t for t in plan.tasks() if t not in kept]
    rows = dict(kept)
    failures = sum(r[_STATUS] != "ok" for r in kept.values())
    total = len(plan.tasks())
    from tqdm import tqdm

    class _Bar(tqdm):
        monitor_interval = 0  # no monitor thread: the workers may be forked while the bar exists (start_method)

    bar = _Bar(total=total, initial=len(kept), desc=sweep.name, unit="run", file=sys.stderr,
               disable=not sys.stderr.isatty(), dynamic_ncols=True)
    bar.set_postfix(failed=failures)
    fh = open(csv_path, "a", encoding="utf-8", newline="")

    def emit(k: int, gi: int, row: list[str]) -> None:
        nonlocal failures
        fh.write(_csv_line(row))
        fh.flush()
        rows[(k, gi)] = row
        failures += row[_STATUS] != "ok"
        bar.update(1)
        bar.set_postfix(failed=failures, refresh=False)

    try:
        if tasks and backend == "ray":
            _run_ray(plan, tasks, workers, address, emit)
        elif tasks:
            _run_local(plan, tasks, workers, emit)
    except KeyboardInterrupt:
        fh.close()
        bar.close()
        print(f"ptf-mujoco: interrupted: {len(rows)} of {total} runs are in {csv_path}; "
              f"continue with --resume", file=sys.stderr)
        return 130
    finally:
        fh.close()
        bar.close()

    ordered = [rows[t] for t in plan.tasks()]
    _write_text_atomic(csv_path, "".join(_csv_line(r) for r in [header, *ordered]))
    print(f"wrote {csv_path} ({len(ordered)} runs, {failures} failed)", file=stream)
    by_group: dict[int, list[dict]] = {g.index: [] for g in plan.groups}
    for (k, gi), r in zip(plan.tasks(), ordered):
        by_group[gi].append(dict(zip(header, r)))
    stats = [group_stats(by_group[g.index], sweep.settle_tol) for g in plan.groups]
    from ptf_mujoco.base.text import versions

    worst = {}
    for g in plan.groups:
        w = _worst(by_group[g.index])
        if w is not None:
            worst[g.index] = _fly_worst(out, sweep, g, int(w["sample"]))
    groups_json = []
    for g, s in zip(plan.groups, stats):
        groups_json.append({"label": g.label(sweep.varied), "graph": g.graph, "tp": g.tp, "controller": g.controller,
                            "seed": g.seed, "faults": g.faults, "sensing": g.sensing,
                            "sensing_spec": _sensing_json(g), **s, "worst": worst.get(g.index)})
    summary = {
        "sweep": sweep.name, "description": sweep.description, "sweep_file": sweep.path, "sweep_sha256": sweep.sha256,
        "base": sweep.base, "base_sha256": sweep.base_sha256, "plant": sweep.plant, "seed": sweep.seed,
        "samples": plan.samples, "duration": plan.duration, "settle_tol": sweep.settle_tol,
        "varied": list(sweep.varied), "runs": len(ordered),
        "versions": versions(), "groups": groups_json,
    }
    path_json = write_json_atomic(out / "sweep.json", summary)
    print(f"wrote {path_json}", file=stream)
    for p in _plots(out, sweep, by_group):
        print(f"wrote {p}", file=stream)
    print(f"wrote {out / 'worst'} (the worst run of each group, flown again)", file=stream)
    print(file=stream)
    print(markdown_table(sweep, stats), file=stream)
    return 0

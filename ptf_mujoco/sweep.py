"""Monte-Carlo sweeps: one base scenario flown from many random starts, over a grid of variants.

A sweep file (TOML) names a base scenario, how follower starts are drawn, and which
values to vary (T_p, graph, controller, scenario seed, faults). Every combination of
the varied values is a *group*; every group is flown from the same ``samples`` starts
(common random numbers: start k is drawn from (seed, k) alone). See ``docs/sweep.md``.

Runs are independent, so they are flown in worker processes (``local`` backend) or as
Ray tasks (``ray`` backend). Each finished run is appended to ``runs.csv`` at once;
at the end the file is rewritten in canonical order, so a finished sweep's files do
not depend on worker timing, on the backend, or on an interruption and ``--resume``.
"""

from __future__ import annotations

import copy
import csv
import difflib
import hashlib
import io
import itertools
import math
import os
import re
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import PTFError, ScenarioError
from .io import replace_durably, write_json_atomic

#: Draws of one follower's start before an impossible spacing is reported.
MAX_ATTEMPTS = 2000
#: Two-sided 95 % normal quantile, for the Wilson score interval.
Z95 = 1.959963984540054
#: Files and folders a sweep writes into its output folder.
OUTPUTS = ("runs.csv", "sweep.json", "settling.png", "start_vs_settling.png", "worst", ".sweep-state.json")

_TOP_KEYS = ("name", "description", "base", "samples", "seed", "duration", "starts", "vary", "graphs")
_START_KEYS = ("around", "horizontal_radius", "altitude", "min_spacing")
_VARY_KEYS = ("tp", "graph", "controllers", "seed", "faults")
_GRAPH_KEYS = ("laplacian", "adjacency", "leader_links")
_NAME = re.compile(r"[A-Za-z0-9_.-]+")

#: runs.csv columns before the start positions p{i}_x, p{i}_y, p{i}_z.
COLUMNS = ("sample", "graph", "tp", "controller", "seed", "faults", "status", "reason", "settling_time",
           "settled_by_tp", "max_error_after_tp", "rms_error_after_tp", "min_separation", "min_hull_separation",
           "feasible", "predicted_settling", "min_feasible_tp", "energy", "rotor_energy", "saturation_fraction",
           "wall_s")
#: Columns that identify a run (the rest are its results).
KEY_COLUMNS = ("sample", "graph", "tp", "controller", "seed", "faults")


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Group:
    """One combination of the varied values; ``tp``/``seed`` hold the values flown."""

    index: int
    graph: str
    tp_override: float | None
    controller: str
    seed: int
    faults: str  # "base", "none" or the fault file as the sweep file names it
    tp: float | None  # the T_p the run is judged by

    def key(self) -> tuple[str, ...]:
        """The group's values as they appear in runs.csv (without the sample)."""
        return (self.graph, _cell(self.tp), self.controller, _cell(self.seed), self.faults)

    def label(self, varied: tuple[str, ...]) -> str:
        """A short name: graph, T_p and controller, plus seed and faults where varied."""
        parts = [self.graph, f"tp={_fmt(self.tp)}", self.controller]
        if "seed" in varied:
            parts.append(f"seed={self.seed}")
        if "faults" in varied:
            parts.append(f"faults={Path(self.faults).stem}")
        return " ".join(parts)

    def slug(self, varied: tuple[str, ...]) -> str:
        text = self.label(varied).replace(" ", "_").replace("=", "")
        return f"{self.index:02d}_" + re.sub(r"[^A-Za-z0-9_.-]", "-", text)


@dataclass(frozen=True)
class Plan:
    """Everything a worker needs to fly any run of the sweep (picklable)."""

    base_file: str
    base_raw: dict
    duration: float | None
    labels: tuple[str, ...]  # the base's controllers that the sweep flies
    graphs: dict  # name -> [graph] table ("base" -> None: keep the base's)
    faults: dict  # label -> [faults] table; "none" -> None (no faults); "base" -> keep
    groups: tuple[Group, ...]
    starts: np.ndarray  # (samples, N, n) follower starts [m]

    @property
    def samples(self) -> int:
        return int(self.starts.shape[0])

    def tasks(self) -> list[tuple[int, int]]:
        """Every run as (sample, group index), in the canonical order: sample-major."""
        return [(k, g.index) for k in range(self.samples) for g in self.groups]

    def scenario_data(self, sample: int, group: Group) -> dict:
        data = copy.deepcopy(self.base_raw)
        fol = dict(data.get("followers") or {})
        fol["positions"] = self.starts[sample].tolist()
        data["followers"] = fol
        if self.graphs.get(group.graph) is not None:
            data["graph"] = copy.deepcopy(self.graphs[group.graph])
        if self.duration is not None:
            data["duration"] = self.duration
        data["seed"] = group.seed
        if group.faults == "none":
            data.pop("faults", None)
        elif group.faults != "base":
            data["faults"] = copy.deepcopy(self.faults[group.faults])
        data["controllers"] = [c for c in data["controllers"] if _label_of(c) in self.labels]
        return data

    def scenario(self, sample: int, group: Group):
        from .scenario import parse_scenario

        over = None if group.tp_override is None else {"tp": group.tp_override}
        return parse_scenario(self.scenario_data(sample, group), file=self.base_file, overrides=over)


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file."""

    path: str
    name: str
    description: str
    base: str
    seed: int
    sha256: str
    base_sha256: str
    varied: tuple[str, ...]  # which of _VARY_KEYS the file varies
    plan: Plan
    leader_position: np.ndarray  # (n,) [m]
    slots: np.ndarray  # (N, n) formation slots at t = 0 [m]
    plant: str


def _label_of(entry: dict) -> str:
    return entry.get("label", entry.get("kind")) if isinstance(entry, dict) else None


# --------------------------------------------------------------------------- reading
def load_sweep(path: str | Path, *, samples: int | None = None) -> Sweep:
    """Read and validate a sweep file; every group is parsed once, every start drawn.

    Raises
    ------
    ScenarioError
        One line naming the file and the field (the sweep file, or the base or fault
        scenario that holds the bad value).
    """
    from .scenario import _Table, load_scenario, resolve_file, tomllib

    path = resolve_file(path, folder="sweeps", what="sweep")
    file = str(path)
    try:
        text = path.read_bytes()
        data = tomllib.loads(text.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(file, "", "not a UTF-8 text file") from None
    top = _Table(file, "", data, _TOP_KEYS)
    name = top.str("name", path.stem)
    if not _NAME.fullmatch(name):
        raise top.err("name", f"'{name}' has characters a folder name cannot safely hold",
                      "letters, digits, '_', '.', '-'")
    description = top.str("description", "")
    base_name = top.str("base")
    base_path = path.parent / base_name
    if not base_path.is_file():
        raise top.err("base", f"'{base_name}' not found", "a scenario file, relative to the sweep file")
    base = load_scenario(base_path)
    n_samples = top.int("samples", 1 if samples is not None else None, lo=1, hi=1_000_000)
    n_samples = n_samples if samples is None else samples  # --samples replaces it (after checking it)
    seed = top.int("seed", 0, lo=0)
    duration = top.float("duration", required=False, lo=0.0, lo_open=True)

    N, n = base.n_followers, base.dimension
    st = top.table("starts", _START_KEYS)
    around = st.str("around", "leader", choices=("leader", "slots"))
    radius = st.float("horizontal_radius", lo=0.0)
    spacing = st.float("min_spacing", 0.0, lo=0.0)
    vertical = None
    if n < 3:
        if st.has("altitude"):
            raise st.err("altitude", f"the base is {n}-D: it has no altitude", "leave altitude out")
    elif around == "leader":
        alt = st.array("altitude", (2,))
        if alt[1] < alt[0]:
            raise st.err("altitude", f"[{alt[0]:g}, {alt[1]:g}] is not an interval", "[low, high] with low <= high [m]")
        vertical = (float(alt[0]), float(alt[1]))
    else:
        half = st.float("altitude", 0.0, lo=0.0)
        vertical = (-half, half)

    leader = np.asarray(base.leader_position, dtype=float)
    slots = leader + np.asarray(base.offsets, dtype=float)
    centres = np.broadcast_to(leader, (N, n)) if around == "leader" else slots
    height = 0.0 if vertical is None else vertical[1] - vertical[0]
    regions = 1 if around == "leader" else N
    _check_packing(st, N, regions, spacing, radius, height, n)

    graphs = {"base": None}
    raw_graphs = data.get("graphs", {})
    if not isinstance(raw_graphs, dict):
        raise top.err("graphs", "must be a table of graph tables ([graphs.NAME])")
    for gname, table in raw_graphs.items():
        if gname == "base":
            raise ScenarioError(file, "graphs.base", "'base' names the base scenario's graph", "another name")
        if not _NAME.fullmatch(gname):
            raise ScenarioError(file, f"graphs.{gname}", "bad graph name", "letters, digits, '_', '.', '-'")
        _Table(file, f"graphs.{gname}", table, _GRAPH_KEYS)
        graphs[gname] = table

    vt = top.table("vary", _VARY_KEYS, required=False) or _Table(file, "vary", {}, _VARY_KEYS)
    labels_all = tuple(_label_of(c) for c in base.raw["controllers"])
    tps = _list(vt, "tp", float, lo=0.0) or [None]
    graph_names = _list(vt, "graph", str) or ["base"]
    for g in graph_names:
        if g not in graphs:
            close = difflib.get_close_matches(g, list(graphs), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise vt.err("graph", f"'{g}' is not a graph{hint}", "base or a [graphs.NAME] table: " + ", ".join(graphs))
    ctrls = _list(vt, "controllers", str) or list(labels_all)
    for c in ctrls:
        if c not in labels_all:
            close = difflib.get_close_matches(c, labels_all, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise vt.err("controllers", f"'{c}' is not a controller label of the base{hint}", ", ".join(labels_all))
    if tps != [None]:
        kinds = {s.label: s.kind for s in base.controllers}
        other = [c for c in ctrls if kinds[c] != "ptf"]
        if other:
            raise vt.err("tp", f"overrides the T_p of 'ptf' controllers only; {other} are not",
                         "select ptf controllers with vary.controllers")
    seeds = _list(vt, "seed", int, lo=0) or [base.seed]
    fault_labels = _list(vt, "faults", str) or ["base"]
    faults: dict = {}
    for f in fault_labels:
        if f in ("none", "base"):
            continue
        fpath = path.parent / f
        if not fpath.is_file():
            raise vt.err("faults", f"'{f}' not found", "'none', 'base' or a scenario file relative to the sweep file")
        table = load_scenario(fpath).raw.get("faults")
        if table is None:
            raise ScenarioError(str(fpath), "faults", "missing: this scenario has no [faults] table", "a [faults] table")
        faults[f] = table
    varied = tuple(k for k in _VARY_KEYS if vt.has(k))

    starts = draw_all_starts(st, n_samples, seed, leader, centres, radius, vertical, spacing, around)
    labels = tuple(c for c in labels_all if c in ctrls)
    prelim = Plan(str(base_path), base.raw, duration, labels, graphs, faults, (), starts)
    groups = []
    for graph, tp, ctrl, sd, flt in itertools.product(graph_names, tps, ctrls, seeds, fault_labels):
        g = Group(len(groups), graph, tp, ctrl, sd, flt, None)
        try:
            sc = prelim.scenario(0, g)
        except ScenarioError as exc:
            raise _blame(exc, file, g, duration, path.parent) from None
        spec = next(s for s in sc.controllers if s.label == ctrl)
        groups.append(Group(g.index, graph, tp, ctrl, sd, flt, spec.tp if spec.tp is not None else sc.tp))
    plan = Plan(str(base_path), base.raw, duration, labels, graphs, faults, tuple(groups), starts)
    return Sweep(path=file, name=name, description=description, base=str(base_path), seed=seed,
                 sha256=hashlib.sha256(text).hexdigest(), base_sha256=base.digest(), varied=varied, plan=plan,
                 leader_position=leader, slots=slots, plant=base.plant)


def _list(tab, key: str, kind: type, lo: float | None = None) -> list | None:
    """A non-empty list of distinct values of one type (None when the key is absent)."""
    if not tab.has(key):
        return None
    v = tab.data[key]
    what = {float: "numbers", int: "integers", str: "strings"}[kind]
    valid = f"a non-empty list of distinct {what}" + (f" >= {lo:g}" if lo is not None else "")
    if not isinstance(v, list) or not v:
        raise tab.err(key, f"must be a non-empty list, got {v!r}", valid)
    out = []
    for x in v:
        ok = isinstance(x, str) if kind is str else (isinstance(x, (int, float)) and not isinstance(x, bool))
        if kind is int and not isinstance(x, int):
            ok = False
        if not ok or (kind is float and not math.isfinite(x)):
            raise tab.err(key, f"{x!r} is not allowed", valid)
        if lo is not None and (x < lo or (kind is float and x <= lo)):
            raise tab.err(key, f"{x!r} is out of range", valid)
        out.append(kind(x))
    if len(set(out)) != len(out):
        raise tab.err(key, "has repeated values", valid)
    return out


def _blame(exc: ScenarioError, file: str, g: Group, duration, folder: Path) -> ScenarioError:
    """Point an error of a run's scenario at the file that set the bad value."""
    f = exc.field
    if g.graph != "base" and (f == "graph" or f.startswith("graph.")):
        return ScenarioError(file, f"graphs.{g.graph}" + f[len("graph"):], exc.problem, exc.valid)
    if g.faults not in ("base", "none") and f.startswith("faults"):
        context = "" if g.graph == "base" else f" (with the sweep's graph '{g.graph}')"
        return ScenarioError(str(folder / g.faults), f, exc.problem + context, exc.valid)
    if duration is not None and f == "duration":
        return ScenarioError(file, "duration", exc.problem, exc.valid)
    if f.startswith("followers"):
        return ScenarioError(file, "starts", exc.problem, exc.valid)
    if g.tp_override is not None and f.startswith("controllers") and (f.endswith(".tp") or f.endswith(".alpha")
                                                                       or f.endswith(".gamma")):
        return ScenarioError(file, "vary.tp", f"T_p = {g.tp_override:g} s: {exc.problem}", exc.valid)
    return exc


# --------------------------------------------------------------------------- starts
def _packing_bound(points: int, regions: int, radius: float, height: float, dim: int) -> float:
    """The largest spacing for which ``points`` balls of that diameter fit, by volume,
    into ``regions`` copies of the start region grown by half the spacing [m]."""
    def fits(s: float) -> bool:
        if dim == 1:
            return (points - regions) * s <= regions * 2.0 * radius + 1e-12 if points > regions else True
        if dim == 2:
            return points * (s / 2) ** 2 <= regions * (radius + s / 2) ** 2
        return points * s ** 3 / 6.0 <= regions * (radius + s / 2) ** 2 * (height + s)

    hi = 1.0
    while fits(hi) and hi < 1e9:
        hi *= 2.0
    if fits(hi):
        return math.inf
    lo = 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def _check_packing(st, n_followers: int, regions: int, spacing: float, radius: float, height: float,
                   dim: int) -> None:
    if spacing <= 0.0 or n_followers < 2 and regions == 1:
        return
    bound = _packing_bound(n_followers, regions, radius, height, dim)
    if spacing > bound:
        where = f"a disc of radius {radius:g} m" if dim >= 2 else f"an interval of half-width {radius:g} m"
        if dim == 3:
            where += f" and {height:g} m of altitude"
        raise st.err("min_spacing", f"{spacing:g} m cannot hold: {n_followers} followers do not fit in {where} "
                     f"at that spacing", f"at most {bound:.3g} m by a packing bound")


def draw_start(rng: np.random.Generator, leader: np.ndarray, centres: np.ndarray, radius: float,
               vertical: tuple[float, float] | None, spacing: float, around: str) -> tuple[np.ndarray | None, int]:
    """One sample's follower starts (N, n), each follower redrawn until spaced.

    Returns (starts, 0), or (None, i) when follower i (1-based) could not be placed in
    :data:`MAX_ATTEMPTS` draws.
    """
    N, n = centres.shape
    placed = [np.asarray(leader, dtype=float)]
    out = np.empty((N, n))
    s2 = spacing * spacing
    for i in range(N):
        for _ in range(MAX_ATTEMPTS):
            u = rng.random(3)  # always three numbers: the stream does not depend on the dimension
            p = np.array(centres[i], dtype=float)
            if n == 1:
                p[0] += radius * (2.0 * u[0] - 1.0)
            else:
                r, th = radius * math.sqrt(u[0]), 2.0 * math.pi * u[1]
                p[0] += r * math.cos(th)
                p[1] += r * math.sin(th)
            if n == 3:
                lo, hi = vertical
                z = lo + (hi - lo) * u[2]
                p[2] = z if around == "leader" else centres[i][2] + z
            if spacing <= 0.0 or all(float(np.dot(p - q, p - q)) >= s2 for q in placed):
                break
        else:
            return None, i + 1
        placed.append(p)
        out[i] = p
    return out, 0


def sample_rng(seed: int, sample: int) -> np.random.Generator:
    """The generator of start ``sample``: from (seed, sample) alone."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(sample)]))


def draw_all_starts(st, samples: int, seed: int, leader, centres, radius, vertical, spacing, around) -> np.ndarray:
    out = np.empty((samples, *centres.shape))
    for k in range(samples):
        pts, bad = draw_start(sample_rng(seed, k), leader, centres, radius, vertical, spacing, around)
        if pts is None:
            raise st.err("min_spacing", f"{spacing:g} m: follower {bad} of sample {k} could not be placed in "
                         f"{MAX_ATTEMPTS} draws", "a smaller min_spacing or a larger start region")
        out[k] = pts
    return out


# --------------------------------------------------------------------------- one run
def _cell(v) -> str:
    """A CSV cell: floats repr-exact (round trip), booleans true/false, None empty."""
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return " ".join(str(v).split())  # one line: a row is one line of the file


def _fmt(x, spec: str = ".4g") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    return format(x, spec)


def columns(n_followers: int, dim: int) -> list[str]:
    axes = "xyz"[:dim]
    return list(COLUMNS) + [f"p{i + 1}_{a}" for i in range(n_followers) for a in axes]


def fly(plan: Plan, sample: int, group_index: int) -> list[str]:
    """Fly one run; its runs.csv row (strings). A run that raises is a failed row."""
    from .runner import make_plant, run_controller

    t0 = time.perf_counter()
    g = plan.groups[group_index]
    s: dict = {}
    try:
        sc = plan.scenario(sample, g)
        spec = next(x for x in sc.controllers if x.label == g.controller)
        run = run_controller(sc, spec, make_plant(sc))
        s = run.summary()
    except PTFError as exc:
        s = {"status": "failed", "reason": f"error: {exc}"}
    except Exception as exc:  # a crash in one run is that run's result, not the sweep's end
        s = {"status": "failed", "reason": f"error: {type(exc).__name__}: {exc}"}
    return row_from_summary(plan, sample, g, s, time.perf_counter() - t0)


def _rotor_energy(s: dict) -> float | None:
    """The followers' mean rotor energy [J] of a run on vehicles (vehicle 0 is the leader)."""
    power = s.get("rotor_power")
    if not power:
        return None
    energy = power["energy_J"][1:]
    return float(sum(energy) / len(energy))


def row_from_summary(plan: Plan, sample: int, g: Group, s: dict, wall: float) -> list[str]:
    feas = s.get("feasibility") or {}
    status = s.get("status", "ok")
    settling = s.get("settling_time")
    settled = None
    if settling is not None and g.tp is not None:
        settled = status == "ok" and float(settling) <= g.tp
    elif status != "ok":
        settled = False
    values = {
        "sample": sample, "graph": g.graph, "tp": g.tp, "controller": g.controller, "seed": g.seed,
        "faults": g.faults, "status": status, "reason": s.get("reason"), "settling_time": settling,
        "settled_by_tp": settled, "max_error_after_tp": s.get("max_error_after_tp"),
        "rms_error_after_tp": s.get("rms_error_after_tp"), "min_separation": s.get("min_separation"),
        "min_hull_separation": s.get("min_hull_separation"), "feasible": s.get("feasible"),
        "predicted_settling": feas.get("predicted_settling"), "min_feasible_tp": feas.get("min_feasible_tp"),
        "energy": s.get("energy"), "rotor_energy": _rotor_energy(s),
        "saturation_fraction": s.get("saturation_fraction"), "wall_s": wall,
    }
    row = [_cell(values[c]) for c in COLUMNS]
    row += [_cell(float(x)) for x in plan.starts[sample].ravel()]
    return row


# --------------------------------------------------------------------------- workers
_WORKER: dict = {}


def _watch_parent(parent: int) -> None:
    """End this worker when the process that started it is gone (killed, not joined)."""
    while True:
        time.sleep(0.5)
        if os.getppid() != parent:
            os._exit(1)


def _worker_init(plan: Plan, parent: int) -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and ends the pool
    _WORKER["plan"] = plan
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _worker_fly(task: tuple[int, int]) -> tuple[int, int, list[str]]:
    sample, gi = task
    return sample, gi, fly(_WORKER["plan"], sample, gi)


def fly_batch(plan: Plan, batch: list[tuple[int, int]]) -> list[tuple[int, int, list[str]]]:
    """A batch of runs in one task (the Ray backend's unit of work)."""
    return [(k, gi, fly(plan, k, gi)) for k, gi in batch]


def _run_local(plan: Plan, tasks, workers: int, emit) -> None:
    if workers <= 1 or len(tasks) <= 1:
        for k, gi in tasks:
            emit(k, gi, fly(plan, k, gi))
        return
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no fork after mujoco/numba were imported
    pool = ctx.Pool(min(workers, len(tasks)), initializer=_worker_init, initargs=(plan, os.getpid()))
    try:
        for k, gi, row in pool.imap_unordered(_worker_fly, tasks, chunksize=1):
            emit(k, gi, row)
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()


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
    """Complete rows of a runs.csv (a torn last line, from a killed sweep, is dropped)."""
    text = path.read_text(encoding="utf-8")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # the last line was being written
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return []
    if rows[0] != header:
        raise ScenarioError(path, "--resume", "its columns are not this sweep's", "use --force to start over")
    return [r for r in rows[1:] if len(r) == len(header)]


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


def group_stats(rows: list[dict]) -> dict:
    n = len(rows)
    ok = sum(r["status"] == "ok" for r in rows)
    coll = sum(r["reason"].startswith("collision") for r in rows)
    settled = sum(r["settled_by_tp"] == "true" for r in rows)
    settling = [math.inf if r["status"] != "ok" or _num(r["settling_time"]) is None else _num(r["settling_time"])
                for r in rows]
    err = [x for x in (_num(r["max_error_after_tp"]) for r in rows) if x is not None and not math.isnan(x)]
    missed = sum(r["feasible"] == "true" and r["settled_by_tp"] != "true" for r in rows)
    ci = wilson(settled, n)
    return {
        "runs": n, "ok": ok, "failed": n - ok, "collisions": coll, "settled_by_tp": settled,
        "settled_by_tp_fraction": {"value": settled / n if n else None, "low": ci[0] if ci else None,
                                   "high": ci[1] if ci else None, "confidence": 0.95, "method": "wilson"},
        "settling_time": _json_inf(quantiles(settling)),
        "max_error_after_tp": quantiles(err),
        "feasible_but_missed": missed,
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


def _fly_worst(out: Path, sweep: Sweep, group: Group, sample: int) -> dict:
    """Fly a group's worst run again, with its recording (vehicles) and its summary."""
    from .runner import make_plant, run_controller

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
    entry = run.summary()
    entry["recording"] = None
    if sc.plant == "mujoco":
        from .record import record_run

        try:
            path = record_run(run.result, folder / "trace.rrd", edges=sc.topology.edges(), slot_offsets=sc.offsets,
                              recording_id=f"{sweep.name}/{group.slug(sweep.varied)}/sample{sample}")
            entry["recording"] = str(path)
        except Exception as exc:  # the summary stands without its recording
            entry["recording_error"] = f"{type(exc).__name__}: {exc}"
    summary = {"sweep": sweep.name, "sample": sample, "group": group.label(sweep.varied), "scenario": sc.name,
               "scenario_sha256": sc.digest(), "plant": sc.plant, "duration": sc.duration, "seed": sc.seed,
               "follower_positions": sc.follower_positions, "status": entry.get("status", "ok"), "runs": [entry]}
    write_json_atomic(folder / "summary.json", summary)
    rec = None if entry["recording"] is None else str((folder / "trace.rrd").relative_to(out))
    return {"sample": sample, "folder": str(folder.relative_to(out)), "recording": rec}


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def markdown_table(sweep: Sweep, stats: list[dict]) -> str:
    lines = ["| group | runs | settled by T_p (95 % CI) | settling p50 / p90 / max [s] | "
             "max error after T_p p99 [m] | collisions | feasible but missed | command energy p50 [m^2/s] | "
             "rotor energy p50 [J/vehicle] | saturated p50 [%] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for g, s in zip(sweep.plan.groups, stats):
        f = s["settled_by_tp_fraction"]
        frac = "-" if f["value"] is None else f"{f['value']:.2f} ({f['low']:.2f}-{f['high']:.2f})"
        st = s["settling_time"]
        sett = " / ".join(_fmt(math.inf if st[k] == "inf" else st[k], ".2f") for k in ("p50", "p90", "max"))
        lines.append(f"| {g.label(sweep.varied)} | {s['runs']} | {frac} | {sett} | "
                     f"{_fmt(s['max_error_after_tp']['p99'], '.3f')} | {s['collisions']} | {s['feasible_but_missed']} | "
                     f"{_fmt(s['energy']['p50'], '.1f')} | {_fmt(s['rotor_energy']['p50'], '.0f')} | "
                     f"{_pct(s['saturation_fraction']['p50'])} |")
    return "\n".join(lines)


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
            gi = by_key.get(tuple(r[1:6]))
            k = int(r[0])
            if gi is not None and k < plan.samples:
                kept[(k, gi)] = r
    write_json_atomic(state_path, {"sweep_sha256": sweep.sha256, "base_sha256": sweep.base_sha256})
    # start the file from the rows kept (also drops a torn last line), then append
    _write_text_atomic(csv_path, "".join(_csv_line(r) for r in [header, *kept.values()]))
    tasks = [t for t in plan.tasks() if t not in kept]
    rows = dict(kept)
    failures = sum(r[6] != "ok" for r in kept.values())
    total = len(plan.tasks())
    from tqdm import tqdm

    bar = tqdm(total=total, initial=len(kept), desc=sweep.name, unit="run", file=sys.stderr,
               disable=not sys.stderr.isatty(), dynamic_ncols=True)
    bar.set_postfix(failed=failures)
    fh = open(csv_path, "a", encoding="utf-8", newline="")

    def emit(k: int, gi: int, row: list[str]) -> None:
        nonlocal failures
        fh.write(_csv_line(row))
        fh.flush()
        rows[(k, gi)] = row
        failures += row[6] != "ok"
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
    stats = [group_stats(by_group[g.index]) for g in plan.groups]
    from .cli import _versions

    worst = {}
    for g in plan.groups:
        w = _worst(by_group[g.index])
        if w is not None:
            worst[g.index] = _fly_worst(out, sweep, g, int(w["sample"]))
    groups_json = []
    for g, s in zip(plan.groups, stats):
        groups_json.append({"label": g.label(sweep.varied), "graph": g.graph, "tp": g.tp, "controller": g.controller,
                            "seed": g.seed, "faults": g.faults, **s, "worst": worst.get(g.index)})
    summary = {
        "sweep": sweep.name, "description": sweep.description, "sweep_file": sweep.path, "sweep_sha256": sweep.sha256,
        "base": sweep.base, "base_sha256": sweep.base_sha256, "plant": sweep.plant, "seed": sweep.seed,
        "samples": plan.samples, "duration": plan.duration, "varied": list(sweep.varied), "runs": len(ordered),
        "versions": _versions(), "groups": groups_json,
    }
    path_json = write_json_atomic(out / "sweep.json", summary)
    print(f"wrote {path_json}", file=stream)
    for p in _plots(out, sweep, by_group):
        print(f"wrote {p}", file=stream)
    print(f"wrote {out / 'worst'} (the worst run of each group, flown again)", file=stream)
    print(file=stream)
    print(markdown_table(sweep, stats), file=stream)
    return 0

"""What a sweep file asks for: its validated plan (groups of variants of a base scenario) and the random starts, drawn once."""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.base.text import fmt
from ptf_mujoco.scenario.spec import SensingSpec
from ptf_mujoco.scenario.tomltable import Table, read_toml

#: Draws of one follower's start before an impossible spacing is reported.
MAX_ATTEMPTS = 2000
_TOP_KEYS = ("name", "description", "base", "samples", "seed", "duration", "starts", "vary", "graphs",
             "seed_per_start")
_START_KEYS = ("around", "horizontal_radius", "altitude", "min_spacing")
_VARY_KEYS = ("tp", "graph", "controllers", "seed", "faults", "sensing")
_GRAPH_KEYS = ("laplacian", "adjacency", "leader_links")
_NAME = re.compile(r"[A-Za-z0-9_.-]+")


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


def sensing_cell(spec: SensingSpec, rate: float) -> str:
    """A sensor in a few characters: noise [mm], latency [ms] and rate [Hz], e.g.
    ``20mm/50ms/10Hz``; the loss and the accelerometer noise [m/s^2] where they are not the
    preset's (``/loss0.3``, ``/imu0.1``, ``/noimu``)."""
    from ptf_mujoco.scenario.sensing import PRESETS

    text = f"{spec.position_noise * 1e3:.4g}mm/{spec.latency * 1e3:.4g}ms/{rate:.4g}Hz"
    if spec.loss:
        text += f"/loss{spec.loss:.4g}"
    preset = PRESETS.get(spec.preset)
    if preset is not None and spec.imu_noise != preset.imu_noise:
        text += "/noimu" if spec.imu_noise is None else f"/imu{spec.imu_noise:.4g}"
    return text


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
    sensing: str = "base"  # "base" or the name of a vary.sensing entry (its label, or its preset and cell)
    sensing_spec: SensingSpec | None = None  # the [sensing] the runs fly (the scenario's, resolved)
    sensing_rate: float | None = None  # its samples per second, a rate of None resolved to the law's [Hz]

    def key(self) -> tuple[str, ...]:
        """The group's values as they appear in runs.csv (without the sample)."""
        return (self.graph, _cell(self.tp), self.controller, _cell(self.seed), self.faults, self.sensing)

    def cell(self) -> str:
        """The sensor the group flies (:func:`sensing_cell`); empty before it is resolved."""
        return "" if self.sensing_spec is None else sensing_cell(self.sensing_spec, self.sensing_rate)

    def label(self, varied: tuple[str, ...]) -> str:
        """A short name: graph, T_p and controller, plus seed, faults and sensing where varied."""
        parts = [self.graph, f"tp={fmt(self.tp)}", self.controller]
        if "seed" in varied:
            parts.append(f"seed={self.seed}")
        if "faults" in varied:
            parts.append(f"faults={Path(self.faults).stem}")
        if "sensing" in varied:
            cell = f"{self.sensing_spec.preset}/{self.cell()}" if self.sensing_spec is not None else ""
            parts.append(f"sensing={self.sensing}" if self.sensing == cell else f"sensing={self.sensing}:{cell}")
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
    seed_per_start: bool = False  # each run's scenario seed: its group's plus its sample index
    sensing: dict | None = None  # name -> [sensing] table (vary.sensing, without its label); "base": keep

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
        # the scenario seed (wind turbulence, measurement and sensor noise): the group's,
        # or with seed_per_start a draw of its own for every start
        data["seed"] = group.seed + sample if self.seed_per_start else group.seed
        if group.faults == "none":
            data.pop("faults", None)
        elif group.faults != "base":
            data["faults"] = copy.deepcopy(self.faults[group.faults])
        if group.sensing != "base":
            data["sensing"] = copy.deepcopy(self.sensing[group.sensing])
        data["controllers"] = [c for c in data["controllers"] if _label_of(c) in self.labels]
        return data

    def scenario(self, sample: int, group: Group):
        from ptf_mujoco.scenario import parse_scenario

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
    settle_tol: float = 0.0  # the base's settling tolerance [m]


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
    from ptf_mujoco.scenario import load_scenario, resolve_file

    path = resolve_file(path, folder="sweeps", what="sweep")
    file = str(path)
    data, text = read_toml(path)
    top = Table(file, "", data, _TOP_KEYS)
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
    seed_per_start = top.bool("seed_per_start", False)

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
        Table(file, f"graphs.{gname}", table, _GRAPH_KEYS)
        graphs[gname] = table

    vt = top.table("vary", _VARY_KEYS, required=False) or Table(file, "vary", {}, _VARY_KEYS)
    labels_all = tuple(_label_of(c) for c in base.raw["controllers"])
    tps = vt.list("tp", float, lo=0.0) or [None]
    graph_names = vt.list("graph", str) or ["base"]
    for g in graph_names:
        if g not in graphs:
            raise vt.not_one_of("graph", g, graphs, "a graph", "base or a [graphs.NAME] table: " + ", ".join(graphs))
    ctrls = vt.list("controllers", str) or list(labels_all)
    for c in ctrls:
        if c not in labels_all:
            raise vt.not_one_of("controllers", c, labels_all, "a controller label of the base", ", ".join(labels_all))
    if tps != [None]:
        kinds = {s.label: s.kind for s in base.controllers}
        other = [c for c in ctrls if kinds[c] != "ptf"]
        if other:
            raise vt.err("tp", f"overrides the T_p of 'ptf' controllers only; {other} are not",
                         "select ptf controllers with vary.controllers")
    seeds = vt.list("seed", int, lo=0) or [base.seed]
    fault_labels = vt.list("faults", str) or ["base"]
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
    prelim = Plan(str(base_path), base.raw, duration, labels, graphs, faults, (), starts, seed_per_start)
    # vary.sensing: each entry is validated as a scenario's [sensing] table, with the first
    # values of the other factors, and named (its label, or its preset and the sensor it resolves to)
    sensing: dict = {}
    where: dict = {}  # name -> its index in vary.sensing
    first = Group(0, graph_names[0], tps[0], ctrls[0], seeds[0], fault_labels[0], None)
    for k, (label, table) in enumerate(_sensing_entries(vt, file)):
        g = dataclasses.replace(first, sensing=f"#{k}")
        try:
            sc = dataclasses.replace(prelim, sensing={g.sensing: table}).scenario(0, g)
        except ScenarioError as exc:
            raise _blame(exc, file, g, duration, path.parent, k) from None
        sname = label or f"{sc.sensing.preset}/{sensing_cell(sc.sensing, _rate(sc))}"
        if sname in sensing:
            what = f"label '{label}'" if label else f"sensor {sname}"
            raise ScenarioError(file, f"vary.sensing[{k}]" + (".label" if label else ""),
                                f"the {what} is also vary.sensing[{where[sname]}]'s",
                                "distinct sensors, or distinct labels")
        sensing[sname], where[sname] = table, k
    prelim = dataclasses.replace(prelim, sensing=sensing)
    groups = []
    for graph, tp, ctrl, sd, flt, sens in itertools.product(graph_names, tps, ctrls, seeds, fault_labels,
                                                             list(sensing) or ["base"]):
        g = Group(len(groups), graph, tp, ctrl, sd, flt, None, sens)
        try:
            sc = prelim.scenario(0, g)
        except ScenarioError as exc:
            raise _blame(exc, file, g, duration, path.parent, where.get(sens)) from None
        spec = next(s for s in sc.controllers if s.label == ctrl)
        groups.append(Group(g.index, graph, tp, ctrl, sd, flt, spec.tp if spec.tp is not None else sc.tp,
                            sens, sc.sensing, _rate(sc)))
    plan = Plan(str(base_path), base.raw, duration, labels, graphs, faults, tuple(groups), starts, seed_per_start,
                sensing)
    return Sweep(path=file, name=name, description=description, base=str(base_path), seed=seed,
                 sha256=hashlib.sha256(text).hexdigest(), base_sha256=base.digest(), varied=varied, plan=plan,
                 leader_position=leader, slots=slots, plant=base.plant, settle_tol=base.settle_tol)


def _rate(sc) -> float:
    """The samples per second of a scenario's sensor: its rate, or one per law period [Hz]."""
    law_dt = sc.mujoco.outer_dt if sc.mujoco is not None else sc.dt
    return 1.0 / sc.sensing.sample_period(law_dt)


def _sensing_entries(vt: Table, file: str) -> list[tuple[str | None, dict]]:
    """``vary.sensing``: (label or None, the [sensing] table without its label) per entry."""
    if not vt.has("sensing"):
        return []
    # the keys of a scenario's [sensing] table are SensingSpec's fields, plus the entry's label
    keys = tuple(f.name for f in dataclasses.fields(SensingSpec)) + ("label",)
    entries = vt.data["sensing"]
    if not isinstance(entries, list) or not entries:
        raise vt.err("sensing", f"must be a non-empty list of [sensing] tables, got {entries!r}",
                     "a list of tables with the keys " + ", ".join(keys))
    out = []
    for k, entry in enumerate(entries):
        t = Table(file, f"vary.sensing[{k}]", entry, keys)
        label = t.str("label") if t.has("label") else None
        if label is not None and (not _NAME.fullmatch(label) or label == "base"):
            raise t.err("label", f"'{label}' cannot name a group", "letters, digits, '_', '.', '-', not 'base'")
        out.append((label, {key: v for key, v in entry.items() if key != "label"}))
    return out


def _blame(exc: ScenarioError, file: str, g: Group, duration, folder: Path,
           sensing_at: int | None = None) -> ScenarioError:
    """Point an error of a run's scenario at the file that set the bad value
    (``sensing_at``: the index in vary.sensing of the group's sensor, if it has one)."""
    f = exc.field
    if sensing_at is not None and (f == "sensing" or f.startswith("sensing.")):
        return ScenarioError(file, f"vary.sensing[{sensing_at}]" + f[len("sensing"):], exc.problem, exc.valid)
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

"""Scenario files (TOML) -> frozen, validated dataclasses.

Every field is typed and range-checked here, in one place; a problem raises
:class:`~ptf_mujoco.errors.ScenarioError` with a one-line message
``FILE: FIELD: what is wrong (valid: ...)``. Unknown keys are rejected with the
closest valid name suggested.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ptf_controllers.design import ALPHA_MAX, DesignError, design_ptf
from ptf_controllers.graph import Topology, TopologyError

from .errors import ScenarioError

PLANTS = ("kinematic", "mujoco")
CONTROLLER_KINDS = ("ptf", "fixed_time", "tv_prescribed", "linear", "python")


# --------------------------------------------------------------------------- signals
@dataclass(frozen=True)
class Sinusoid:
    """Vector signal s(t) = offset + cos * cos(omega t) + sin * sin(omega t), per axis.

    All arrays have shape (n,); omega in rad/s, the rest in the signal's unit.
    """

    offset: np.ndarray
    cos: np.ndarray
    sin: np.ndarray
    omega: np.ndarray

    def __call__(self, t):
        """Value at time(s) t: scalar t -> (n,), (K,) t -> (K, n)."""
        wt = np.multiply.outer(np.asarray(t, dtype=float), self.omega)
        return self.offset + self.cos * np.cos(wt) + self.sin * np.sin(wt)

    def integral(self, t):
        """Integral of s from 0 to t (exact): scalar t -> (n,), (K,) t -> (K, n)."""
        t = np.asarray(t, dtype=float)
        tt = t[..., None]
        w = self.omega
        safe = np.where(w == 0, 1.0, w)
        wt = tt * w
        cos_part = np.where(w == 0, tt, np.sin(wt) / safe)  # integral of cos(w t)
        sin_part = np.where(w == 0, 0.0, (1.0 - np.cos(wt)) / safe)  # integral of sin(w t)
        return self.offset * tt + self.cos * cos_part + self.sin * sin_part

    def derivative(self, t):
        """Time derivative ds/dt: scalar t -> (n,), (K,) t -> (K, n)."""
        wt = np.multiply.outer(np.asarray(t, dtype=float), self.omega)
        return self.omega * (self.sin * np.cos(wt) - self.cos * np.sin(wt))

    def bound(self) -> float:
        """An upper bound on max_t |s(t)|_inf."""
        return float(np.max(np.abs(self.offset) + np.hypot(self.cos, self.sin)))


# --------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class ControllerSpec:
    """One formation controller to run. Unused fields keep their defaults."""

    kind: str
    label: str
    tp: float | None = None  # prescribed time [s] (ptf)
    alpha: float | None = None  # exponent > 1 (ptf)
    gamma: float | None = None  # Algorithm 1 parameter (ptf)
    alpha_root: str = "low"  # which eq. 19 root to fly when designed from gamma
    sign: str = "sgn"  # "sgn" or "tanh" (ptf)
    boundary_layer: float | str | None = None  # tanh boundary layer [m], or "auto" (mujoco)
    c: float | None = None  # gain override [m/s]; None: Algorithm 1's c (ptf)
    feedforward: str = "none"  # "none", "neighbour_velocity" or "leader_state": beyond the paper (mujoco)
    separation: float = 3.0  # required inner/outer bandwidth ratio for boundary_layer = "auto"
    params: dict = field(default_factory=dict)  # gains of the baselines
    realisation: str = "direct"  # "direct" or "reference" (ptf; see ptf_mujoco.realise)
    reference_fraction: float = 0.5  # T_r / T_p of the reference layer (realisation = "reference")
    reference_band: float | None = None  # reference lag behind a leader at u0_max [m]; None: settle_tol / 10
    track_gain: float | None = None  # tracking slope [1/s]; None: inner bandwidth / separation
    brake_fraction: float = 0.5  # share of g tan(tilt_max) the tracking law plans to brake with
    safety: str = "none"  # "cbf": collision-avoidance filter on the commands (ptf_controllers.safety), or "none"
    safety_distance: float | None = None  # CBF centre distance [m]; None: recommended from the inner loop
    safety_kappa: float | None = None  # CBF rate [1/s]; None: recommended from the inner loop
    safety_vertical_scale: float = 2.0  # s of the CBF metric diag(1, 1, s): vehicles pass D / s apart vertically
    gains: str = "published"  # "published" (as given) or "matched" (from the inner loop; see ptf_controllers.matched)
    law: str | None = None  # "package.module:ClassOrFactory" of a user law (python); ``params`` are its keywords
    law_object: object = field(default=None, compare=False, repr=False)  # a user law object itself (python)


@dataclass(frozen=True)
class LinkDrop:
    """Follower ``receiver`` stops hearing ``sender`` (0 = leader) during [start, end) [s]."""

    receiver: int
    sender: int
    start: float
    end: float


@dataclass(frozen=True)
class RotorLoss:
    """From ``start`` [s], rotor ``rotor`` (1-4) of follower ``follower`` delivers
    (1 - fraction) of the commanded thrust."""

    follower: int
    rotor: int
    fraction: float
    start: float


@dataclass(frozen=True)
class FaultSpec:
    """Injected faults (all optional)."""

    link_drops: tuple[LinkDrop, ...] = ()
    rotor_loss: RotorLoss | None = None
    position_noise: float = 0.0  # standard deviation of measured positions, per axis [m]
    latency: float = 0.0  # age of the positions the law sees [s], a multiple of the law's period

    @property
    def any(self) -> bool:
        return bool(self.link_drops or self.rotor_loss or self.position_noise or self.latency)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Positions in m, times in s, velocities in m/s."""

    path: str
    name: str
    description: str
    plant: str
    dimension: int
    duration: float
    dt: float  # integration (kinematic) or physics (mujoco) step [s]
    sample_dt: float  # interval of the stored samples [s]
    settle_tol: float  # settling tolerance on max_i |xi_i| (Euclidean norm per follower) [m]
    seed: int
    topology: Topology
    d_max: float
    u0_max: float
    leader_position: np.ndarray  # (n,)
    leader_velocity: Sinusoid
    disturbance: Sinusoid
    offsets: np.ndarray  # (N, n)
    follower_positions: np.ndarray  # (N, n)
    controllers: tuple[ControllerSpec, ...]
    mujoco: "MujocoSpec | None" = None
    faults: FaultSpec = field(default_factory=FaultSpec)
    raw: dict = field(repr=False, default_factory=dict)
    overrides: dict = field(repr=False, default_factory=dict)

    @property
    def n_followers(self) -> int:
        return self.topology.n_followers

    def digest(self) -> str:
        """SHA-256 of the resolved scenario (after ``extends``, overrides and seed)."""
        import hashlib
        import json

        text = json.dumps({"scenario": self.raw, "overrides": self.overrides}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    @property
    def tp(self) -> float | None:
        """The scenario's prescribed time [s]: that of its first controller that has one.

        Metrics "after T_p" of controllers without their own T_p use it, so that all
        controllers of a comparison are judged over the same window.
        """
        return next((c.tp for c in self.controllers if c.tp is not None), None)

    @property
    def n_steps(self) -> int:
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class WindSpec:
    """Wind acting on every vehicle through the drag model (all optional)."""

    mean: np.ndarray  # (3,) mean wind [m/s]
    sinusoid: dict | None  # {"amplitude": (3,), "omega": (3,), "phase": (3,)} [m/s, rad/s, rad]
    dryden: dict | None  # {"sigma": (3,) [m/s], "length": (3,) [m], "airspeed": [m/s]}
    gust: dict | None  # {"start": [s], "duration": [s], "amplitude": (3,) [m/s]}
    drag_linear: np.ndarray | None  # (3,) body-axis linear drag [N/(m/s)]; None: wind.py default
    drag_quadratic: np.ndarray | None  # (3,) quadratic drag [N/(m/s)^2]; None: default


@dataclass(frozen=True)
class MujocoSpec:
    """Settings that only the MuJoCo plant uses."""

    model: str  # MJCF path
    inner_dt: float  # inner-loop period [s], multiple of the physics step dt
    outer_dt: float  # formation-law period [s], multiple of inner_dt
    speed_max: float  # horizontal speed limit of the velocity command [m/s]
    vspeed_max: float  # vertical speed limit [m/s]
    tilt_max: float  # tilt limit [rad]
    force_disturbance: Sinusoid  # force on every follower [N], world frame
    wind: WindSpec
    inner_loop: dict  # keyword options of ptf_controllers.cascade.design_inner_loop (vel_wn, att_wn, ...)
    altitude_min: float  # below this a vehicle counts as crashed [m]
    bound: float  # a vehicle farther than this from the leader counts as lost [m]


# --------------------------------------------------------------------------- reader
class _Table:
    """Typed access to one TOML table; records which keys were read."""

    def __init__(self, file: str, prefix: str, data: Any, allowed: tuple[str, ...]):
        self.file, self.prefix = file, prefix
        if not isinstance(data, dict):
            raise ScenarioError(file, prefix or "(top level)", f"must be a table, got {type(data).__name__}")
        self.data = data
        for key in data:
            if key not in allowed:
                close = difflib.get_close_matches(key, allowed, n=1)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                raise ScenarioError(file, self.name(key), f"unknown key{hint}", ", ".join(allowed))

    def name(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def err(self, key: str, problem: str, valid: str | None = None) -> ScenarioError:
        return ScenarioError(self.file, self.name(key), problem, valid)

    def has(self, key: str) -> bool:
        return key in self.data

    def table(self, key: str, allowed: tuple[str, ...], *, required: bool = True) -> "_Table | None":
        if key not in self.data:
            if required:
                raise self.err(key, "missing table")
            return None
        return _Table(self.file, self.name(key), self.data[key], allowed)

    def str(self, key: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        if key not in self.data:
            if default is None:
                raise self.err(key, "missing", ", ".join(choices) if choices else "a string")
            return default
        v = self.data[key]
        if not isinstance(v, str):
            raise self.err(key, f"must be a string, got {v!r}")
        if choices and v not in choices:
            raise self.err(key, f"'{v}' is not allowed", ", ".join(choices))
        return v

    def float(self, key: str, default: float | None = None, *, lo: float | None = None,
              hi: float | None = None, lo_open: bool = False, required: bool = True) -> float | None:
        valid = _range_text(lo, hi, lo_open)
        if key not in self.data:
            if default is None and required:
                raise self.err(key, "missing", valid)
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"must be a number, got {v!r}", valid)
        v = float(v)
        if not math.isfinite(v):
            raise self.err(key, f"must be finite, got {v}", valid)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise self.err(key, f"{v:g} is out of range", valid)
        if hi is not None and v > hi:
            raise self.err(key, f"{v:g} is out of range", valid)
        return v

    def int(self, key: str, default: int | None = None, *, lo: int | None = None, hi: int | None = None) -> int:
        valid = _range_text(lo, hi, False, integer=True)
        if key not in self.data:
            if default is None:
                raise self.err(key, "missing", valid)
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}", valid)
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.err(key, f"{v} is out of range", valid)
        return v

    def array(self, key: str, shape: tuple[int | None, ...], *, default=None, lo: float | None = None) -> np.ndarray:
        shape_text = " x ".join("n" if s is None else str(s) for s in shape)
        if key not in self.data:
            if default is None:
                raise self.err(key, "missing", f"an array of shape {shape_text}")
            return np.array(default, dtype=float)
        v = self.data[key]
        try:
            if any(isinstance(x, bool) for x in np.array(v, dtype=object).ravel()):
                raise TypeError("booleans are not numbers")
            arr = np.array(v, dtype=float)
        except (TypeError, ValueError):
            raise self.err(key, "must be a (nested) list of numbers", f"an array of shape {shape_text}") from None
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            raise self.err(key, f"has shape {arr.shape}", f"an array of shape {shape_text}")
        if not np.all(np.isfinite(arr)):
            raise self.err(key, "must be finite")
        if lo is not None and np.any(arr < lo):
            raise self.err(key, "has entries out of range", f">= {lo:g}")
        return arr


def _is_multiple(value: float, base: float) -> bool:
    """value = k * base for an integer k >= 1 (to 1e-9 relative)."""
    r = value / base
    return round(r) >= 1 and abs(r - round(r)) <= 1e-9 * max(1.0, r)


def _range_text(lo, hi, lo_open: bool, integer: bool = False) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"<= {hi:g}")
    kind = "an integer" if integer else "a number"
    return f"{kind} {' and '.join(parts)}" if parts else kind


def _sinusoid(tab: _Table | None, n: int) -> Sinusoid:
    zeros = np.zeros(n)
    if tab is None:
        return Sinusoid(zeros, zeros, zeros, zeros)
    return Sinusoid(
        offset=tab.array("offset", (n,), default=zeros),
        cos=tab.array("cos", (n,), default=zeros),
        sin=tab.array("sin", (n,), default=zeros),
        omega=tab.array("omega", (n,), default=zeros, lo=0.0),
    )


_SIN_KEYS = ("offset", "cos", "sin", "omega")
_TOP_KEYS = ("name", "description", "plant", "dimension", "duration", "dt", "sample_dt",
             "settle_tol", "seed", "graph", "bounds", "leader", "disturbance", "formation",
             "followers", "controllers", "model", "rates", "vehicle", "force_disturbance", "wind",
             "safety", "inner_loop", "faults")
_SAFETY_KEYS = ("safety", "safety_distance", "safety_kappa", "safety_vertical_scale")
_REFERENCE_KEYS = ("reference_band", "track_gain", "brake_fraction")
# the realisation options every comparison law shares (ptf_mujoco.realise)
_REALISE_KEYS = ("realisation", "feedforward", "gains", "separation") + _REFERENCE_KEYS + _SAFETY_KEYS
_CONTROLLER_KEYS = {
    "ptf": ("kind", "label", "tp", "alpha", "gamma", "alpha_root", "sign", "boundary_layer",
            "c", "feedforward", "separation", "realisation", "reference_fraction", "reference_band",
            "track_gain", "brake_fraction", "gains") + _SAFETY_KEYS,
    "fixed_time": ("kind", "label", "a", "b", "a1", "b1", "g1", "sign", "boundary_layer") + _REALISE_KEYS,
    "tv_prescribed": ("kind", "label", "eta", "t_pre") + _REALISE_KEYS,
    "linear": ("kind", "label", "k") + _REALISE_KEYS,
    "python": ("kind", "label", "law", "params", "tp", "realisation", "separation", "track_gain",
               "brake_fraction") + _SAFETY_KEYS,
}


def shipped_files(folder: str = "") -> list[Path]:
    """The shipped scenario files (``folder = "sweeps"``: sweep files), sorted by name."""
    from . import SCENARIOS_DIR

    base = SCENARIOS_DIR / folder
    if folder:
        return sorted(base.glob("*.toml"))
    return sorted([*base.glob("*.toml"), *base.glob("faults/*.toml")])


def resolve_file(path_or_name: str | Path, *, folder: str = "", what: str = "scenario") -> Path:
    """A file as given, or the name of a shipped one: ``hexagon_case1``, ``faults/rotor_loss``
    (``folder = "sweeps"``: ``hexagon_envelope``), with or without ``.toml``.

    Raises
    ------
    ScenarioError
        Neither exists: one line listing the shipped names.
    """
    from . import SCENARIOS_DIR

    path = Path(path_or_name)
    if path.is_file():
        return path
    if not path.is_absolute():
        name = path if path.suffix == ".toml" else path.with_name(path.name + ".toml")
        shipped = SCENARIOS_DIR / folder / name
        if shipped.is_file():
            return shipped
    root = SCENARIOS_DIR / folder
    names = ", ".join(f.relative_to(root).with_suffix("").as_posix() for f in shipped_files(folder))
    raise ScenarioError(str(path_or_name), "", f"no such {what} file, nor a shipped {what} of that name",
                        f"a TOML file, or one of {names}")


def load_scenario(path: str | Path, *, overrides: dict | None = None, seed: int | None = None) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        A TOML file, or the name of a shipped scenario (:func:`resolve_file`).
    overrides : dict, optional
        Values that replace those of every "ptf" controller: ``tp``, ``gamma``, ``alpha``
        (``tp`` also replaces that of every "python" controller).
    seed : int, optional
        Replaces the scenario's ``seed`` (all randomness of a run derives from it).

    Raises
    ------
    ScenarioError
        One line naming the file, the field and the valid range.
    """
    path = resolve_file(path)
    file = str(path)
    origin: dict[str, str] = {}
    data = _read_toml(path, chain=(), origin=origin)
    if seed is not None:
        data["seed"] = seed
    try:
        return parse_scenario(data, file=file, overrides=overrides)
    except ScenarioError as exc:
        source = _origin_of(exc.field, origin)
        if source is None or source == exc.file:
            raise
        raise ScenarioError(source, exc.field, exc.problem, exc.valid) from None


def _leaves(data: dict, file: str, prefix: str = "") -> dict[str, str]:
    """Dotted key path -> the file that set it, for every value of a parsed TOML table."""
    out = {}
    for key, val in data.items():
        name = f"{prefix}{key}"
        out[name] = file
        if isinstance(val, dict):
            out.update(_leaves(val, file, name + "."))
    return out


def _origin_of(field_name: str, origin: dict[str, str]) -> str | None:
    """The file that set the (innermost known part of the) field an error names."""
    parts = re.sub(r"\[\d+\]", "", field_name).split(".")
    for n in range(len(parts), 0, -1):
        src = origin.get(".".join(parts[:n]))
        if src is not None:
            return src
    return None


def _read_toml(path: Path, chain: tuple[Path, ...], origin: dict[str, str]) -> dict:
    """Parse a scenario file, resolving ``extends = "other.toml"`` (relative to the file).

    The extending file's tables are merged into the base's key by key; arrays and
    values replace the base's. ``[[controllers]]`` of the extending file, when given,
    replace the base's controllers. ``origin`` receives, for every key path, the file
    that set it, so errors can name the file a bad value came from.
    """
    file = str(path)
    if not path.is_file():
        raise ScenarioError(file, "", "no such scenario file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, "", f"not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(file, "", "not a UTF-8 text file") from None
    base = data.pop("extends", None)
    if base is None:
        origin.update(_leaves(data, file))
        return data
    if not isinstance(base, str):
        raise ScenarioError(file, "extends", f"must be a file name, got {base!r}")
    base_path = (path.parent / base).resolve()
    if base_path in chain or base_path == path.resolve():
        raise ScenarioError(file, "extends", f"'{base}' extends itself (a cycle)")
    if not base_path.is_file():
        raise ScenarioError(file, "extends", f"'{base}' not found", "a scenario file beside this one")
    merged = _merge(_read_toml(base_path, chain + (path.resolve(),), origin), data)
    origin.update(_leaves(data, file))
    return merged


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, val in over.items():
        if isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], val)
        else:
            out[key] = val
    return out


def parse_scenario(data: dict, *, file: str = "<scenario>", overrides: dict | None = None) -> Scenario:
    """Validate a scenario given as a dict (the parsed TOML)."""
    top = _Table(file, "", data, _TOP_KEYS)
    name = top.str("name", Path(file).stem)
    description = top.str("description", "")
    plant = top.str("plant", "kinematic", choices=PLANTS)
    n = top.int("dimension", 3 if plant == "mujoco" else 2, lo=1, hi=3)
    if plant == "mujoco" and n != 3:
        raise top.err("dimension", f"{n} is not allowed for plant 'mujoco'", "3")
    duration = top.float("duration", lo=0.0, lo_open=True)
    dt = top.float("dt", 1e-5 if plant == "kinematic" else 1e-3, lo=0.0, lo_open=True, hi=0.1)
    if dt > duration:
        raise top.err("dt", f"{dt:g} s is longer than the duration {duration:g} s")
    default_sample = 0.01 if plant == "mujoco" else max(dt, 1e-3)  # mujoco: the default law period
    sample_dt = top.float("sample_dt", default_sample, lo=0.0, lo_open=True)
    if not _is_multiple(sample_dt, dt):
        raise top.err("sample_dt", f"{sample_dt:g} s is not an integer multiple of dt = {dt:g} s",
                      "k * dt for an integer k >= 1")
    if not _is_multiple(duration, sample_dt):
        raise top.err("duration", f"{duration:g} s is not an integer multiple of sample_dt = {sample_dt:g} s",
                      "k * sample_dt for an integer k >= 1")
    settle_tol = top.float("settle_tol", lo=0.0, lo_open=True)
    seed = top.int("seed", 0, lo=0)

    g = top.table("graph", ("laplacian", "adjacency", "leader_links"))
    if g.has("laplacian") == g.has("adjacency"):
        raise g.err("laplacian", "give exactly one of laplacian and adjacency")
    key = "laplacian" if g.has("laplacian") else "adjacency"
    mat = g.array(key, (None, None))
    n_f = mat.shape[0]
    if mat.shape != (n_f, n_f) or n_f == 0:
        raise g.err(key, f"has shape {mat.shape}", "a square N x N matrix with N >= 1")
    links = g.array("leader_links", (n_f,), lo=0.0)
    try:
        topology = (Topology.from_laplacian if key == "laplacian" else Topology)(mat, links)
    except TopologyError as exc:
        raise ScenarioError(file, "graph", str(exc)) from None  # the matrix and the links together

    b = top.table("bounds", ("d_max", "u0_max"))
    d_max = b.float("d_max", lo=0.0)
    u0_max = b.float("u0_max", lo=0.0)

    lead = top.table("leader", ("position", "velocity"))
    leader_position = lead.array("position", (n,))
    leader_velocity = _sinusoid(lead.table("velocity", _SIN_KEYS, required=False), n)
    if plant == "mujoco" and top.has("disturbance"):
        raise top.err("disturbance", "is a velocity disturbance of the kinematic plant; "
                      "on vehicles use [force_disturbance] or [wind]")
    disturbance = _sinusoid(top.table("disturbance", _SIN_KEYS, required=False), n)

    form = top.table("formation", ("offsets", "hexagon"))
    if form.has("offsets") == form.has("hexagon"):
        raise form.err("offsets", "give exactly one of offsets and hexagon")
    offsets = form.array("offsets", (n_f, n)) if form.has("offsets") else _hexagon(form, n_f, n)
    if plant == "mujoco":  # vehicles cannot share a slot; kinematic points may (consensus, h = 0)
        _check_distinct(form, "offsets", offsets)
    fol = top.table("followers", ("positions",))
    follower_positions = fol.array("positions", (n_f, n))
    if plant == "mujoco":  # two vehicles cannot start in one place
        _check_distinct(fol, "positions", follower_positions, "distinct start positions", "start at one point")

    controllers = _controllers(top, file, overrides or {}, plant)
    _check_designs(file, controllers, topology, d_max, u0_max)
    _check_python_laws(file, controllers, topology)
    faults = _faults(top, topology, plant, duration)
    if plant == "mujoco":
        mj = _mujoco_spec(top, file, dt)
        if not _is_multiple(sample_dt, mj.outer_dt):
            raise top.err("sample_dt", f"{sample_dt:g} s is not an integer multiple of rates.outer_dt = "
                          f"{mj.outer_dt:g} s", "k * outer_dt for an integer k >= 1")
    else:
        for key in ("model", "rates", "vehicle", "force_disturbance", "wind", "safety", "inner_loop"):
            if top.has(key):
                raise top.err(key, "is only used by plant = 'mujoco'")
        for idx, spec in enumerate(controllers):
            if spec.kind == "ptf" and spec.realisation == "direct" and (
                    spec.boundary_layer == "auto" or spec.feedforward != "none" or spec.gains == "matched"):
                raise ScenarioError(file, f"controllers[{idx}]", "boundary_layer = 'auto', gains = 'matched' "
                                    "and feedforward need plant = 'mujoco' (they come from the inner loop)")
        mj = None
    law_dt = mj.outer_dt if mj is not None else dt
    if faults.latency:
        if not _is_multiple(faults.latency, law_dt):
            raise ScenarioError(file, "faults.latency", f"{faults.latency:g} s is not a multiple of the law's "
                                f"period {law_dt:g} s", f"k * {law_dt:g} s")
    return Scenario(
        path=file, name=name, description=description, plant=plant, dimension=n,
        duration=duration, dt=dt, sample_dt=sample_dt, settle_tol=settle_tol, seed=seed,
        topology=topology, d_max=d_max, u0_max=u0_max, leader_position=leader_position,
        leader_velocity=leader_velocity, disturbance=disturbance, offsets=offsets,
        follower_positions=follower_positions, controllers=controllers, mujoco=mj, faults=faults, raw=data,
        overrides=dict(overrides or {}),
    )


def _hexagon(form: _Table, n_f: int, n: int) -> np.ndarray:
    """Offsets of a regular polygon (a hexagon for six followers) around the leader."""
    hx = form.table("hexagon", ("radius", "normal", "phase_deg", "altitude_offsets"))
    radius = hx.float("radius", lo=0.0, lo_open=True)
    if n < 2:
        raise hx.err("radius", f"a hexagon needs dimension >= 2, got {n}")
    phase = math.radians(hx.float("phase_deg", 0.0))
    ang = phase + 2.0 * math.pi * np.arange(n_f) / n_f
    circle = np.stack([np.cos(ang), np.sin(ang)], axis=1) * radius
    if n == 2:
        for key in ("normal", "altitude_offsets"):
            if hx.has(key):
                raise hx.err(key, "needs dimension = 3")
        return circle
    normal = hx.array("normal", (3,), default=[0.0, 0.0, 1.0])
    norm = np.linalg.norm(normal)
    if norm < 1e-9:
        raise hx.err("normal", "must be a non-zero vector")
    normal = normal / norm
    # in-plane axes: e1 is the world x axis projected into the plane (or y if x is normal)
    ref = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - normal * (ref @ normal)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    offsets = circle[:, :1] * e1 + circle[:, 1:] * e2
    offsets[:, 2] += hx.array("altitude_offsets", (n_f,), default=np.zeros(n_f))
    return offsets


def _mujoco_spec(top: _Table, file: str, dt: float) -> MujocoSpec:
    from . import MODELS_DIR

    model = top.str("model", "models/quad_swarm.xml")
    mpath = Path(model)
    if not mpath.is_absolute():
        # beside the scenario file; else "models/NAME" is a shipped model (package data)
        beside = Path(file).parent / mpath
        shipped = MODELS_DIR.joinpath(*mpath.parts[1:]) if mpath.parts[0] == "models" else beside
        mpath = beside if beside.exists() else shipped
    if not mpath.is_file():
        raise top.err("model", f"file '{model}' not found", "an MJCF file")
    rates = top.table("rates", ("inner_dt", "outer_dt"), required=False) or _Table(file, "rates", {}, ())
    inner = rates.float("inner_dt", dt, lo=0.0, lo_open=True)
    outer = rates.float("outer_dt", 0.01, lo=0.0, lo_open=True)
    for key, val, base, base_name in (("inner_dt", inner, dt, "dt"), ("outer_dt", outer, inner, "rates.inner_dt")):
        if not _is_multiple(val, base):
            raise rates.err(key, f"{val:g} s is not an integer multiple of {base_name} = {base:g} s",
                            f"k * {base_name} for an integer k >= 1")
    veh = top.table("vehicle", ("speed_max", "vspeed_max", "tilt_max_deg"), required=False) \
        or _Table(file, "vehicle", {}, ())
    speed_max = veh.float("speed_max", 6.0, lo=0.0, lo_open=True, hi=30.0)
    vspeed_max = veh.float("vspeed_max", 3.0, lo=0.0, lo_open=True, hi=30.0)
    tilt = veh.float("tilt_max_deg", 35.0, lo=0.0, lo_open=True, hi=80.0)
    force = _sinusoid(top.table("force_disturbance", _SIN_KEYS, required=False), 3)
    safety = top.table("safety", ("altitude_min", "bound"), required=False) or _Table(file, "safety", {}, ())
    il = top.table("inner_loop", ("att_wn", "att_zeta", "vel_wn", "vel_zeta", "pos_wn"), required=False)
    inner_loop = {}
    if il is not None:
        for key in il.data:
            inner_loop[key] = il.float(key, lo=0.0, lo_open=True, hi=2.0 if key.endswith("zeta") else 200.0)
    return MujocoSpec(
        inner_loop=inner_loop,
        model=str(mpath), inner_dt=inner, outer_dt=outer, speed_max=speed_max, vspeed_max=vspeed_max,
        tilt_max=math.radians(tilt), force_disturbance=force, wind=_wind_spec(top),
        altitude_min=safety.float("altitude_min", 0.05, lo=0.0), bound=safety.float("bound", 100.0, lo=0.0, lo_open=True),
    )


def _wind_spec(top: _Table) -> WindSpec:
    w = top.table("wind", ("mean", "sinusoid", "dryden", "gust", "drag"), required=False)
    if w is None:
        return WindSpec(np.zeros(3), None, None, None, None, None)
    sin = dry = gust = None
    t = w.table("sinusoid", ("amplitude", "omega", "phase"), required=False)
    if t is not None:
        sin = {"amplitude": t.array("amplitude", (3,)), "omega": t.array("omega", (3,), lo=0.0),
               "phase": t.array("phase", (3,), default=np.zeros(3))}
    t = w.table("dryden", ("sigma", "length", "airspeed"), required=False)
    if t is not None:
        dry = {"sigma": t.array("sigma", (3,), lo=0.0), "length": t.array("length", (3,), lo=1e-6),
               "airspeed": t.float("airspeed", lo=0.0, lo_open=True)}
    t = w.table("gust", ("start", "duration", "amplitude"), required=False)
    if t is not None:
        gust = {"start": t.float("start", lo=0.0), "duration": t.float("duration", lo=0.0, lo_open=True),
                "amplitude": t.array("amplitude", (3,))}
    d = w.table("drag", ("linear", "quadratic"), required=False)
    lin = quad = None
    if d is not None:
        lin = d.array("linear", (3,), lo=0.0) if d.has("linear") else None
        quad = d.array("quadratic", (3,), lo=0.0) if d.has("quadratic") else None
    return WindSpec(w.array("mean", (3,), default=np.zeros(3)), sin, dry, gust, lin, quad)


def _faults(top: _Table, topology: Topology, plant: str, duration: float) -> FaultSpec:
    f = top.table("faults", ("link_drop", "rotor_loss", "position_noise", "latency"), required=False)
    if f is None:
        return FaultSpec()
    n_f = topology.n_followers
    drops = []
    raw = f.data.get("link_drop", [])
    if not isinstance(raw, list):
        raise f.err("link_drop", "must be an array of tables ([[faults.link_drop]])")
    for i, entry in enumerate(raw):
        t = _Table(f.file, f"faults.link_drop[{i}]", entry, ("receiver", "sender", "start", "end"))
        rcv = t.int("receiver", lo=1, hi=n_f)
        snd = t.int("sender", lo=0, hi=n_f)
        exists = topology.leader_links[rcv - 1] > 0 if snd == 0 else topology.adjacency[rcv - 1, snd - 1] > 0
        if not exists:
            raise t.err("sender", f"follower {rcv} does not receive {'the leader' if snd == 0 else f'follower {snd}'}",
                        "a link of the graph")
        start = t.float("start", lo=0.0)
        end = t.float("end", lo=start, lo_open=True)
        drops.append(LinkDrop(rcv, snd, start, end))
    loss = None
    if f.has("rotor_loss"):
        if plant != "mujoco":
            raise f.err("rotor_loss", "needs plant = 'mujoco'")
        t = f.table("rotor_loss", ("follower", "rotor", "fraction", "start"))
        loss = RotorLoss(t.int("follower", lo=1, hi=n_f), t.int("rotor", lo=1, hi=4),
                         t.float("fraction", lo=0.0, hi=1.0), t.float("start", lo=0.0))
    return FaultSpec(tuple(drops), loss, f.float("position_noise", 0.0, lo=0.0), f.float("latency", 0.0, lo=0.0))


def _check_distinct(tab: _Table, key: str, pts: np.ndarray, valid: str = "distinct formation slots",
                    what: str = "share one slot") -> None:
    diff = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(diff, np.inf)
    if np.any(diff < 1e-9):
        i, j = np.unravel_index(np.argmin(diff), diff.shape)
        raise tab.err(key, f"followers {min(i, j) + 1} and {max(i, j) + 1} {what}", valid)


def _controllers(top: _Table, file: str, overrides: dict, plant: str) -> tuple[ControllerSpec, ...]:
    raw = top.data.get("controllers")
    if raw is None:
        raise top.err("controllers", "missing: give at least one [[controllers]] table")
    if not isinstance(raw, list) or not raw:
        raise top.err("controllers", "must be a non-empty array of tables ([[controllers]])")
    specs = []
    for idx, entry in enumerate(raw):
        prefix = f"controllers[{idx}]"
        if not isinstance(entry, dict):
            raise ScenarioError(file, prefix, "must be a table")
        kind = entry.get("kind")
        if kind not in CONTROLLER_KINDS:
            raise ScenarioError(file, f"{prefix}.kind", f"{kind!r} is not a controller kind",
                                ", ".join(CONTROLLER_KINDS))
        tab = _Table(file, prefix, entry, _CONTROLLER_KEYS[kind])
        label = tab.str("label", kind)
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", label):
            raise tab.err("label", f"'{label}' has characters a file name cannot safely hold",
                          "letters, digits, '_', '.', '-'")
        if kind == "ptf":
            specs.append(_ptf_spec(tab, label, overrides))
        elif kind == "fixed_time":
            p = {k: tab.float(k, d, lo=0.0) for k, d in
                 (("a", 4.0), ("b", 9.0), ("a1", 1.5), ("b1", 9.0), ("g1", 8.0))}
            if not 0 < p["a"] < p["b"]:
                raise tab.err("a", f"a = {p['a']:g}, b = {p['b']:g}", "0 < a < b")
            specs.append(ControllerSpec(kind, label, params=p, **_baseline_options(tab, kind, plant)))
        elif kind == "tv_prescribed":
            p = {"eta": tab.float("eta", 8.0, lo=0.0, lo_open=True),
                 "t_pre": tab.float("t_pre", lo=0.0, lo_open=True)}
            opts = _baseline_options(tab, kind, plant)
            # flown directly, t_pre is the law's prescribed time and the metrics' T_p; on
            # reference states it is the reference layer's, and the scenario's T_p judges
            tp = p["t_pre"] if opts["realisation"] == "direct" else None
            specs.append(ControllerSpec(kind, label, tp=tp, params=p, **opts))
        elif kind == "python":
            specs.append(_python_spec(tab, label, overrides))
        else:
            specs.append(ControllerSpec(kind, label, params={"k": tab.float("k", 2.0, lo=0.0, lo_open=True)},
                                        **_baseline_options(tab, kind, plant)))
    for idx, entry in enumerate(raw):  # the safety filter: an option of every kind
        tab = _Table(file, f"controllers[{idx}]", entry, tuple(entry))
        mode = tab.str("safety", "cbf" if plant == "mujoco" else "none", choices=("cbf", "none"))
        dist = tab.float("safety_distance", required=False, lo=0.0, lo_open=True)
        kappa = tab.float("safety_kappa", required=False, lo=0.0, lo_open=True)
        vscale = tab.float("safety_vertical_scale", 2.0, lo=0.0, lo_open=True, hi=10.0)
        if mode == "none":
            for key in ("safety_distance", "safety_kappa", "safety_vertical_scale"):
                if tab.has(key):
                    raise tab.err(key, "is an option of safety = 'cbf'")
        specs[idx] = dataclasses.replace(specs[idx], safety=mode, safety_distance=dist, safety_kappa=kappa,
                                         safety_vertical_scale=vscale)
    labels = [s.label for s in specs]
    dup = {x for x in labels if labels.count(x) > 1}
    if dup:
        raise top.err("controllers", f"labels {sorted(dup)} are used more than once", "distinct labels")
    return tuple(specs)


def _check_designs(file: str, specs, topology: Topology, d_max: float, u0_max: float) -> None:
    """Algorithm 1 must succeed for every "ptf" controller (gamma within (0, gamma_max])."""
    for idx, spec in enumerate(specs):
        if spec.kind != "ptf":
            continue
        try:
            design_ptf(topology, tp=spec.tp, d_max=d_max, u0_max=u0_max, gamma=spec.gamma, alpha=spec.alpha)
        except DesignError as exc:
            key = "gamma" if spec.gamma is not None else "alpha"
            raise ScenarioError(file, f"controllers[{idx}].{key}", str(exc)) from None


def _ptf_spec(tab: _Table, label: str, overrides: dict) -> ControllerSpec:
    data = dict(tab.data)
    if "tp" in overrides:
        data["tp"] = overrides["tp"]
    if "gamma" in overrides or "alpha" in overrides:
        data.pop("gamma", None)
        data.pop("alpha", None)
        data.update({k: overrides[k] for k in ("gamma", "alpha") if k in overrides})
    tab = _Table(tab.file, tab.prefix, data, tuple(data))
    tp = tab.float("tp", lo=0.0, lo_open=True)
    if tab.has("gamma") == tab.has("alpha"):
        raise tab.err("gamma", "give exactly one of gamma and alpha")
    alpha = tab.float("alpha", required=False, lo=1.0, lo_open=True, hi=ALPHA_MAX)
    gamma = tab.float("gamma", required=False, lo=0.0, hi=1.0, lo_open=True)
    root = tab.str("alpha_root", "low", choices=("low", "high"))
    sign = tab.str("sign", "sgn", choices=("sgn", "tanh"))
    if tab.data.get("boundary_layer") == "auto":
        bl = "auto"
    else:
        bl = tab.float("boundary_layer", required=False, lo=0.0, lo_open=True)
    if sign == "tanh" and bl is None and tab.data.get("realisation") != "reference" and \
            tab.data.get("gains") != "matched":
        raise tab.err("boundary_layer", "missing: sign = 'tanh' needs a boundary layer", "a number > 0 [m] or 'auto'")
    c = tab.float("c", required=False, lo=0.0, lo_open=True)
    ff = tab.str("feedforward", "none", choices=("none", "neighbour_velocity", "leader_state"))
    sep = tab.float("separation", 3.0, lo=0.0, lo_open=True)
    real = tab.str("realisation", "direct", choices=("direct", "reference"))
    gains = tab.str("gains", "published", choices=("published", "matched"))
    if gains == "matched":
        if real != "direct":
            raise tab.err("gains", "'matched' is a direct-realisation option for ptf (the reference layer's "
                          "gains come from Algorithm 1)", "published")
        for key in ("c", "boundary_layer"):
            if tab.has(key):
                raise tab.err(key, "is set by gains = 'matched' (from the slope budget)", "leave it out")
        if sign != "tanh":
            raise tab.err("sign", "gains = 'matched' smooths sgn", "tanh")
    extra = {"gains": gains}
    if real == "reference":
        if sign != "tanh":
            raise tab.err("sign", f"'{sign}' cannot drive reference states (their Euler substeps need a "
                          "bounded slope)", "tanh")
        if ff != "none":
            raise tab.err("feedforward", f"'{ff}' is a direct-realisation option; the reference realisation "
                          "feeds forward its own reference velocity", "none")
        extra.update(
            reference_fraction=tab.float("reference_fraction", 0.5, lo=0.0, lo_open=True, hi=1.0),
            reference_band=tab.float("reference_band", required=False, lo=0.0, lo_open=True),
            track_gain=tab.float("track_gain", required=False, lo=0.0, lo_open=True),
            brake_fraction=tab.float("brake_fraction", 0.5, lo=0.0, lo_open=True, hi=1.0),
        )
    else:
        for key in ("reference_fraction", "reference_band", "track_gain", "brake_fraction"):
            if tab.has(key):
                raise tab.err(key, "is an option of realisation = 'reference'")
    return ControllerSpec("ptf", label, tp=tp, alpha=alpha, gamma=gamma, alpha_root=root,
                          sign=sign, boundary_layer=bl, c=c, feedforward=ff, separation=sep,
                          realisation=real, **extra)


def _baseline_options(tab: _Table, kind: str, plant: str) -> dict:
    """The realisation options of a comparison law (fixed_time, tv_prescribed, linear)."""
    real = tab.str("realisation", "direct", choices=("direct", "reference"))
    gains = tab.str("gains", "published", choices=("published", "matched"))
    ff = tab.str("feedforward", "none", choices=("none", "neighbour_velocity", "leader_state"))
    sep = tab.float("separation", 3.0, lo=0.0, lo_open=True)
    out = dict(realisation=real, gains=gains, feedforward=ff, separation=sep)
    if kind == "fixed_time":
        sign = tab.str("sign", "sgn", choices=("sgn", "tanh"))
        bl = tab.float("boundary_layer", required=False, lo=0.0, lo_open=True)
        if gains == "matched" and (tab.has("sign") or bl is not None):
            raise tab.err("boundary_layer" if bl is not None else "sign", "is set by gains = 'matched' (a tanh "
                          "layer from the slope budget)", "leave it out, or gains = 'published'")
        if real == "direct" and sign == "tanh" and bl is None and gains == "published":
            raise tab.err("boundary_layer", "missing: sign = 'tanh' needs a boundary layer", "a number > 0 [m]")
        if real == "reference" and sign == "sgn" and tab.has("sign"):
            raise tab.err("sign", "'sgn' cannot drive reference states (their Euler substeps need a bounded "
                          "slope)", "tanh")
        out.update(sign="tanh" if real == "reference" or gains == "matched" else sign, boundary_layer=bl)
    if real == "reference":
        if ff != "none":
            raise tab.err("feedforward", f"'{ff}' is a direct-realisation option; the reference realisation "
                          "feeds forward its own reference velocity", "none")
        out.update(reference_band=tab.float("reference_band", required=False, lo=0.0, lo_open=True),
                   track_gain=tab.float("track_gain", required=False, lo=0.0, lo_open=True),
                   brake_fraction=tab.float("brake_fraction", 0.5, lo=0.0, lo_open=True, hi=1.0))
    else:
        for key in _REFERENCE_KEYS:
            if tab.has(key):
                raise tab.err(key, "is an option of realisation = 'reference'")
        if plant != "mujoco" and (gains == "matched" or ff != "none"):
            key = "gains" if gains == "matched" else "feedforward"
            raise tab.err(key, "needs plant = 'mujoco' when flown directly (it comes from the inner loop)")
    return out


def _python_spec(tab: _Table, label: str, overrides: dict) -> ControllerSpec:
    """A user law: ``law = "package.module:ClassOrFactory"`` with ``[controllers.params]``."""
    law = tab.str("law", choices=None) if tab.has("law") else None
    if law is None:
        raise tab.err("law", "missing", "\"package.module:ClassOrFactory\"")
    if not re.fullmatch(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*", law):
        raise tab.err("law", f"'{law}' is not an import path", "\"package.module:ClassOrFactory\"")
    params = tab.data.get("params", {})
    if not isinstance(params, dict):
        raise tab.err("params", f"must be a table, got {type(params).__name__}", "[controllers.params]")
    if "topology" in params:
        raise tab.err("params.topology", "is reserved: the factory receives the scenario's graph as topology=")
    data = dict(tab.data)
    if "tp" in overrides:
        data["tp"] = overrides["tp"]
    tab = _Table(tab.file, tab.prefix, data, tuple(data))
    tp = tab.float("tp", required=False, lo=0.0, lo_open=True)
    real = tab.str("realisation", "direct", choices=("direct", "reference"))
    extra = {}
    if real == "reference":
        extra.update(separation=tab.float("separation", 3.0, lo=0.0, lo_open=True),
                     track_gain=tab.float("track_gain", required=False, lo=0.0, lo_open=True),
                     brake_fraction=tab.float("brake_fraction", 0.5, lo=0.0, lo_open=True, hi=1.0))
    else:
        for key in ("separation", "track_gain", "brake_fraction"):
            if tab.has(key):
                raise tab.err(key, "is an option of realisation = 'reference'")
    return ControllerSpec("python", label, tp=tp, law=law, params=dict(params), realisation=real, **extra)


def resolve_law(path: str, *, search: str | Path | None = None):
    """The object an import path ``"package.module:Attribute"`` names.

    The module is imported as usual; when it is not found there, it is looked for in the
    folder ``search`` too (a scenario's own folder, so that a law kept beside its scenario
    file needs no install).

    Raises
    ------
    ImportError, AttributeError
        With a one-line message naming what is missing.
    """
    import importlib

    module_name, _, attr = path.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if search is None or exc.name != module_name.split(".")[0]:
            raise ImportError(f"no module named '{exc.name}'") from None
        folder = str(Path(search).resolve())
        sys.path.insert(0, folder)
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc2:
            raise ImportError(f"no module named '{exc2.name}' (searched sys.path and {folder})") from None
        finally:
            if folder in sys.path:
                sys.path.remove(folder)
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise AttributeError(f"module '{module_name}' has no attribute '{attr}'")
        obj = getattr(obj, part)
    return obj


def build_python_law(spec: ControllerSpec, topology: Topology, *, search: str | Path | None = None):
    """The law object of a "python" controller: ``factory(topology=..., **params)``.

    ``topology`` is passed when the factory takes it (a parameter named ``topology``, or
    ``**kwargs``); a factory that does not must give its law a ``topology`` itself.
    """
    import inspect

    factory = resolve_law(spec.law, search=search)
    if not callable(factory):
        raise TypeError(f"'{spec.law}' is not callable")
    kwargs = dict(spec.params)
    try:
        sig = inspect.signature(factory)
        takes = "topology" in sig.parameters or any(
            p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())
    except (TypeError, ValueError):
        takes = True
    if takes:
        kwargs["topology"] = topology
    law = factory(**kwargs)
    if not callable(law):
        raise TypeError(f"{spec.law}(...) returned a {type(law).__name__}, which is not callable")
    if not isinstance(getattr(law, "topology", None), Topology):
        raise TypeError(f"{spec.law}(...) returned a law without a 'topology' attribute (a Topology)")
    return law


def _check_python_laws(file: str, specs, topology: Topology) -> None:
    """Every "python" law must import, build from its params, and match the graph."""
    for idx, spec in enumerate(specs):
        if spec.kind != "python" or spec.law_object is not None:
            continue
        prefix = f"controllers[{idx}]"
        try:
            factory = resolve_law(spec.law, search=Path(file).parent)
        except (ImportError, AttributeError) as exc:
            raise ScenarioError(file, f"{prefix}.law", f"'{spec.law}': {exc}") from None
        except Exception as exc:  # the module itself failed while importing
            raise ScenarioError(file, f"{prefix}.law", f"importing '{spec.law}' raised "
                                f"{type(exc).__name__}: {_one_line(exc)}") from None
        if not callable(factory):
            raise ScenarioError(file, f"{prefix}.law", f"'{spec.law}' is a {type(factory).__name__}, not a class "
                                "or factory")
        try:
            law = build_python_law(spec, topology, search=Path(file).parent)
        except Exception as exc:
            raise ScenarioError(file, f"{prefix}.params", f"{spec.law}(...) failed: "
                                f"{type(exc).__name__}: {_one_line(exc)}") from None
        n = law.topology.n_followers
        if n != topology.n_followers:
            raise ScenarioError(file, f"{prefix}.law", f"the law's topology has {n} followers, the scenario's "
                                f"graph {topology.n_followers}")
        if spec.realisation == "reference" and not callable(getattr(law, "slope", None)):
            raise ScenarioError(file, f"{prefix}.realisation", "'reference' needs the law to have a method "
                                "slope(delta) (a bound on |du_i/ddelta_i| [1/s])", "direct")


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__

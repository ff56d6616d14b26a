"""Scenario files (TOML) -> frozen, validated dataclasses.

Every field is typed and range-checked here, in one place; a problem raises
:class:`~ptf_mujoco.base.errors.ScenarioError` with a one-line message
``FILE: FIELD: what is wrong (valid: ...)``. Unknown keys are rejected with the
closest valid name suggested.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ptf_controllers.graph import Topology, TopologyError
from ptf_mujoco.base.errors import ScenarioError

from .controllers import (
    _check_designs,
    _check_python_laws,
    _controllers,
    vertical_scales,
)
from .spec import (
    PLANTS,
    FaultSpec,
    LinkDrop,
    MujocoSpec,
    RotorLoss,
    Scenario,
    SensingSpec,
    Sinusoid,
    WindSpec,
)
from .tomltable import Table, is_multiple, read_toml


def _sinusoid(tab: Table | None, n: int) -> Sinusoid:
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
             "safety", "inner_loop", "faults", "downwash",
             "sensing")
def shipped_files(folder: str = "") -> list[Path]:
    """The shipped scenario files (``folder = "sweeps"``: sweep files), sorted by name."""
    from ptf_mujoco.base.paths import SCENARIOS_DIR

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
    from ptf_mujoco.base.paths import SCENARIOS_DIR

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


def load_scenario(path: str | Path, *, overrides: dict | None = None, seed: int | None = None,
                  duration: float | None = None) -> Scenario:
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
    duration : float, optional
        Replaces the scenario's ``duration`` [s].

    Raises
    ------
    ScenarioError
        One line naming the file, the field and the valid range.
    """
    path = resolve_file(path)
    file = str(path)
    origin: dict[str, str] = {}
    data = _read_toml(path, chain=(), origin=origin)
    for key, value in (("seed", seed), ("duration", duration)):
        if value is not None:  # given here, so an error in it names this file
            data[key] = value
            origin[key] = file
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
    data, _ = read_toml(path)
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
    top = Table(file, "", data, _TOP_KEYS)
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
    if not is_multiple(sample_dt, dt):
        raise top.err("sample_dt", f"{sample_dt:g} s is not an integer multiple of dt = {dt:g} s",
                      "k * dt for an integer k >= 1")
    if not is_multiple(duration, sample_dt):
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
        if not is_multiple(sample_dt, mj.outer_dt):
            raise top.err("sample_dt", f"{sample_dt:g} s is not an integer multiple of rates.outer_dt = "
                          f"{mj.outer_dt:g} s", "k * outer_dt for an integer k >= 1")
    else:
        for key in ("model", "rates", "vehicle", "force_disturbance", "wind", "safety", "inner_loop", "downwash"):
            if top.has(key):
                raise top.err(key, "is only used by plant = 'mujoco'")
        for idx, spec in enumerate(controllers):
            if spec.kind == "ptf" and spec.realisation == "direct" and (
                    spec.boundary_layer == "auto" or spec.feedforward != "none" or spec.gains == "matched"):
                raise ScenarioError(file, f"controllers[{idx}]", "boundary_layer = 'auto', gains = 'matched' "
                                    "and feedforward need plant = 'mujoco' (they come from the inner loop)")
        mj = None
    controllers = vertical_scales(controllers, mj is not None and mj.downwash)
    law_dt = mj.outer_dt if mj is not None else dt
    if faults.latency:
        if not is_multiple(faults.latency, law_dt):
            raise ScenarioError(file, "faults.latency", f"{faults.latency:g} s is not a multiple of the law's "
                                f"period {law_dt:g} s", f"k * {law_dt:g} s")
    sensing = _sensing(top, law_dt, duration)
    if plant != "mujoco" and not sensing.is_ideal(law_dt):
        # the estimators model vehicles (their acceleration envelope); points see their state
        raise top.err("sensing", "a sensor other than 'ideal' is only flown by plant = 'mujoco'",
                      "preset = 'ideal', or plant = 'mujoco'")
    return Scenario(
        path=file, name=name, description=description, plant=plant, dimension=n,
        duration=duration, dt=dt, sample_dt=sample_dt, settle_tol=settle_tol, seed=seed,
        topology=topology, d_max=d_max, u0_max=u0_max, leader_position=leader_position,
        leader_velocity=leader_velocity, disturbance=disturbance, offsets=offsets,
        follower_positions=follower_positions, controllers=controllers, mujoco=mj, faults=faults,
        sensing=sensing, raw=data,
        overrides=dict(overrides or {}),
    )


def _hexagon(form: Table, n_f: int, n: int) -> np.ndarray:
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


def _mujoco_spec(top: Table, file: str, dt: float) -> MujocoSpec:
    from ptf_mujoco.base.paths import MODELS_DIR

    model = top.str("model", "models/quad_swarm.xml")
    mpath = Path(model)
    if not mpath.is_absolute():
        # beside the scenario file; else "models/NAME" is a shipped model (package data)
        beside = Path(file).parent / mpath
        shipped = MODELS_DIR.joinpath(*mpath.parts[1:]) if mpath.parts[0] == "models" else beside
        mpath = beside if beside.exists() else shipped
    if not mpath.is_file():
        raise top.err("model", f"file '{model}' not found", "an MJCF file")
    rates = top.table("rates", ("inner_dt", "outer_dt"), required=False) or Table(file, "rates", {}, ())
    inner = rates.float("inner_dt", dt, lo=0.0, lo_open=True)
    outer = rates.float("outer_dt", 0.01, lo=0.0, lo_open=True)
    for key, val, base, base_name in (("inner_dt", inner, dt, "dt"), ("outer_dt", outer, inner, "rates.inner_dt")):
        if not is_multiple(val, base):
            raise rates.err(key, f"{val:g} s is not an integer multiple of {base_name} = {base:g} s",
                            f"k * {base_name} for an integer k >= 1")
    veh = top.table("vehicle", ("speed_max", "vspeed_max", "tilt_max_deg"), required=False) \
        or Table(file, "vehicle", {}, ())
    speed_max = veh.float("speed_max", 6.0, lo=0.0, lo_open=True, hi=30.0)
    vspeed_max = veh.float("vspeed_max", 3.0, lo=0.0, lo_open=True, hi=30.0)
    tilt = veh.float("tilt_max_deg", 35.0, lo=0.0, lo_open=True, hi=80.0)
    force = _sinusoid(top.table("force_disturbance", _SIN_KEYS, required=False), 3)
    safety = top.table("safety", ("altitude_min", "bound"), required=False) or Table(file, "safety", {}, ())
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
        # rotor downwash between the vehicles: on unless the scenario says downwash = false
        downwash=top.bool("downwash", True),
    )


def _wind_spec(top: Table) -> WindSpec:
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


def _faults(top: Table, topology: Topology, plant: str, duration: float) -> FaultSpec:
    f = top.table("faults", ("link_drop", "rotor_loss", "position_noise", "latency"), required=False)
    if f is None:
        return FaultSpec()
    n_f = topology.n_followers
    drops = []
    raw = f.data.get("link_drop", [])
    if not isinstance(raw, list):
        raise f.err("link_drop", "must be an array of tables ([[faults.link_drop]])")
    for i, entry in enumerate(raw):
        t = Table(f.file, f"faults.link_drop[{i}]", entry, ("receiver", "sender", "start", "end"))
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


_SENSING_KEYS = ("preset", "position_noise", "latency", "rate", "loss", "imu_noise")


def _sensing(top: Table, law_dt: float, duration: float) -> SensingSpec:
    """The ``[sensing]`` table: a preset (:data:`~ptf_mujoco.scenario.sensing.PRESETS`), its fields
    replaced by those given. No table: the ``ideal`` preset.

    Ranges: ``position_noise`` >= 0 [m]; ``imu_noise`` > 0 [m/s^2] (a perfect accelerometer would make every fix unused); 0 <= ``latency`` <= ``duration`` [s];
    0 < ``rate`` <= 1 / ``law_dt`` [Hz] (at most one sample per law period, also when the rate
    comes from the preset); 0 <= ``loss`` < 1.
    """
    from .sensing import PRESETS

    tab = top.table("sensing", _SENSING_KEYS, required=False)
    if tab is None:
        return PRESETS["ideal"]
    name = tab.str("preset", "ideal")
    if name not in PRESETS:
        raise tab.not_one_of("preset", name, PRESETS, "a sensing preset", ", ".join(PRESETS))
    base = PRESETS[name]
    noise = tab.float("position_noise", base.position_noise, lo=0.0)
    latency = tab.float("latency", base.latency, lo=0.0, hi=duration)
    law_rate = 1.0 / law_dt
    rate_valid = f"a number > 0 and <= {law_rate:g}, 1 / the law's period of {law_dt:g} s"
    rate = tab.float("rate", lo=0.0, lo_open=True, required=False)
    if rate is None:
        rate = base.rate
        if rate is not None and rate > law_rate * (1.0 + 1e-9):
            raise tab.err("rate", f"preset '{name}' samples at {rate:g} Hz, faster than the law's {law_rate:g} Hz; "
                          "set sensing.rate", rate_valid)
    elif rate > law_rate * (1.0 + 1e-9):
        raise tab.err("rate", f"{rate:g} Hz is faster than the law's {law_rate:g} Hz", rate_valid)
    loss_valid = "a number >= 0 and < 1"
    loss = tab.float("loss", base.loss, lo=0.0, hi=1.0)
    if loss >= 1.0:
        raise tab.err("loss", f"{loss:g} would lose every sample", loss_valid)
    imu = tab.float("imu_noise", base.imu_noise, lo=0.0, lo_open=True, required=False)
    return SensingSpec(preset=name, position_noise=noise, latency=latency, rate=rate, loss=loss, imu_noise=imu)


def _check_distinct(tab: Table, key: str, pts: np.ndarray, valid: str = "distinct formation slots",
                    what: str = "share one slot") -> None:
    diff = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(diff, np.inf)
    if np.any(diff < 1e-9):
        i, j = np.unravel_index(np.argmin(diff), diff.shape)
        raise tab.err(key, f"followers {min(i, j) + 1} and {max(i, j) + 1} {what}", valid)


"""The [[controllers]] tables of a scenario: every kind's keys, the realisation options, user laws."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from ptf_controllers.design import ALPHA_MAX, DesignError, design_ptf
from ptf_controllers.graph import Topology
from ptf_controllers.paced import DECONFLICTIONS
from ptf_mujoco.base.errors import ScenarioError

from .spec import (
    CONTROLLER_KINDS,
    ControllerSpec,
)
from .tomltable import Table
from .user_law import build_python_law, resolve_law

_SAFETY_KEYS = ("safety", "safety_distance", "safety_kappa", "safety_vertical_scale", "safety_anchor")
#: What a follower's half of a pair's barrier may be taken relative to (SafetyFilter's anchor).
SAFETY_ANCHORS = ("leader", "plan", "measured")
_REFERENCE_KEYS = ("reference_band", "track_gain", "brake_fraction")
# the realisation options every comparison law shares (ptf_mujoco.flight.realise)
_REALISE_KEYS = ("realisation", "feedforward", "gains", "separation") + _REFERENCE_KEYS + _SAFETY_KEYS
_CONTROLLER_KEYS = {
    "ptf": ("kind", "label", "tp", "alpha", "gamma", "alpha_root", "sign", "boundary_layer", "c",
            "reference_fraction", "pace_fraction", "deconfliction") + _REALISE_KEYS,
    "fixed_time": ("kind", "label", "a", "b", "a1", "b1", "g1", "sign", "boundary_layer") + _REALISE_KEYS,
    "tv_prescribed": ("kind", "label", "eta", "t_pre") + _REALISE_KEYS,
    "linear": ("kind", "label", "k") + _REALISE_KEYS,
    "python": ("kind", "label", "law", "params", "tp", "realisation", "separation", "track_gain",
               "brake_fraction") + _SAFETY_KEYS,
}


def _controllers(top: Table, file: str, overrides: dict, plant: str) -> tuple[ControllerSpec, ...]:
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
        tab = Table(file, prefix, entry, _CONTROLLER_KEYS[kind])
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
        tab = Table(file, f"controllers[{idx}]", entry, tuple(entry))
        mode = tab.str("safety", "cbf" if plant == "mujoco" else "none", choices=("cbf", "none"))
        dist = tab.float("safety_distance", required=False, lo=0.0, lo_open=True)
        kappa = tab.float("safety_kappa", required=False, lo=0.0, lo_open=True)
        # not given: 2.0, or derived from the downwash where the scenario flies with it (load.py)
        vscale = tab.float("safety_vertical_scale", required=False, lo=0.0, lo_open=True, hi=10.0)
        anchor = tab.str("safety_anchor", None, choices=SAFETY_ANCHORS) if tab.has("safety_anchor") else None
        if mode == "none":
            for key in ("safety_distance", "safety_kappa", "safety_vertical_scale", "safety_anchor"):
                if tab.has(key):
                    raise tab.err(key, "is an option of safety = 'cbf'")
        if mode == "none" and specs[idx].deconfliction == "centralised":
            raise tab.err("deconfliction", "'centralised' plans against the collision filter's distance: it needs "
                          "safety = 'cbf'", "via_points")
        if anchor == "plan" and specs[idx].realisation != "paced":
            raise tab.err("safety_anchor", "'plan' needs realisation = 'paced' (the planned velocities)",
                          "'leader' or 'measured'")
        specs[idx] = dataclasses.replace(specs[idx], safety=mode, safety_distance=dist, safety_kappa=kappa,
                                         safety_vertical_scale=vscale, safety_anchor=anchor,
                                         safety_vertical_from="default" if vscale is None else "scenario")
    labels = [s.label for s in specs]
    dup = {x for x in labels if labels.count(x) > 1}
    if dup:
        raise top.err("controllers", f"labels {sorted(dup)} are used more than once", "distinct labels")
    return tuple(specs)


#: The filter's vertical scale where a scenario flies without downwash and gives none.
VERTICAL_SCALE_DEFAULT = 2.0


def vertical_scales(specs, downwash: bool) -> tuple[ControllerSpec, ...]:
    """The specs with the vertical scale they fly where the scenario gives none:
    :data:`VERTICAL_SCALE_DEFAULT`, marked ``safety_vertical_from = "downwash"`` where the
    scenario flies with downwash, so that the flight replaces it by the spacing derived from
    the vehicles' wake and inner loop (``ptf_mujoco.vehicle.downwash.filter_spacing``, in
    ``flight.feasibility.flown_for``; a law realised without vehicles keeps the default)."""
    out = []
    for spec in specs:
        if spec.safety_vertical_scale is None:
            derive = downwash and spec.safety == "cbf"
            spec = dataclasses.replace(spec, safety_vertical_scale=VERTICAL_SCALE_DEFAULT,
                                       safety_vertical_from="downwash" if derive else "default")
        out.append(spec)
    return tuple(out)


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


#: The options of the reference realisation, each with its range and default.
_REFERENCE_OPTIONS = {
    "reference_fraction": lambda t: t.float("reference_fraction", 0.5, lo=0.0, lo_open=True, hi=1.0),
    "reference_band": lambda t: t.float("reference_band", required=False, lo=0.0, lo_open=True),
    "track_gain": lambda t: t.float("track_gain", required=False, lo=0.0, lo_open=True),
    "brake_fraction": lambda t: t.float("brake_fraction", 0.5, lo=0.0, lo_open=True, hi=1.0),
    "separation": lambda t: t.float("separation", 3.0, lo=0.0, lo_open=True),
}


def _reference_options(tab: Table, real: str, keys: tuple[str, ...], *, feedforward: str | None = None) -> dict:
    """The reference-realisation options ``keys`` of a controller table (an error for any of
    them when it flies directly, and for a direct-realisation feed-forward when it does not)."""
    if real not in ("reference", "paced"):
        for key in keys:
            if tab.has(key):
                raise tab.err(key, "is an option of realisation = 'reference'")
        return {}
    if feedforward not in (None, "none"):
        raise tab.err("feedforward", f"'{feedforward}' is a direct-realisation option; the reference realisation "
                      "feeds forward its own reference velocity", "none")
    return {key: _REFERENCE_OPTIONS[key](tab) for key in keys}


def _ptf_spec(tab: Table, label: str, overrides: dict) -> ControllerSpec:
    data = dict(tab.data)
    if "tp" in overrides:
        data["tp"] = overrides["tp"]
    if "gamma" in overrides or "alpha" in overrides:
        data.pop("gamma", None)
        data.pop("alpha", None)
        data.update({k: overrides[k] for k in ("gamma", "alpha") if k in overrides})
    tab = Table(tab.file, tab.prefix, data, tuple(data))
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
    if sign == "tanh" and bl is None and tab.data.get("realisation") not in ("reference", "paced") and \
            tab.data.get("gains") != "matched":
        raise tab.err("boundary_layer", "missing: sign = 'tanh' needs a boundary layer", "a number > 0 [m] or 'auto'")
    c = tab.float("c", required=False, lo=0.0, lo_open=True)
    common = _realise_options(tab, paced=True)
    real, gains, ff = common["realisation"], common["gains"], common["feedforward"]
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
    if real in ("reference", "paced"):
        if sign != "tanh":
            raise tab.err("sign", f"'{sign}' cannot drive reference states (their Euler substeps need a "
                          "bounded slope)", "tanh")
    extra.update(_reference_options(tab, real, ("reference_fraction",) + _REFERENCE_KEYS, feedforward=ff))
    if real == "paced":
        # T_a = pace_fraction T_p, no earlier than the references' T_r = reference_fraction T_p
        lo = extra["reference_fraction"]
        extra["pace_fraction"] = tab.float("pace_fraction", max(PACE_FRACTION, lo), lo=lo, hi=1.0)
        extra["deconfliction"] = tab.str("deconfliction", "via_points", choices=DECONFLICTIONS)
    else:
        for key in ("pace_fraction", "deconfliction"):
            if tab.has(key):
                raise tab.err(key, "is an option of realisation = 'paced'")
    return ControllerSpec("ptf", label, tp=tp, alpha=alpha, gamma=gamma, alpha_root=root,
                          sign=sign, boundary_layer=bl, c=c, feedforward=ff, separation=common["separation"],
                          realisation=real, **extra)


#: T_a / T_p of the paced references where a controller gives none (realisation = "paced").
PACE_FRACTION = 0.6


def _realise_options(tab: Table, *, paced: bool = False) -> dict:
    """The options every law shares: realisation, gains, feed-forward (direct), separation
    (``paced``: the law may fly on paced references, ``realisation = "paced"``)."""
    choices = ("direct", "reference", "paced") if paced else ("direct", "reference")
    return dict(realisation=tab.str("realisation", "direct", choices=choices),
                gains=tab.str("gains", "published", choices=("published", "matched")),
                feedforward=tab.str("feedforward", "none", choices=("none", "neighbour_velocity", "leader_state")),
                separation=tab.float("separation", 3.0, lo=0.0, lo_open=True))


def _baseline_options(tab: Table, kind: str, plant: str) -> dict:
    """The realisation options of a comparison law (fixed_time, tv_prescribed, linear)."""
    out = _realise_options(tab)
    real, gains, ff = out["realisation"], out["gains"], out["feedforward"]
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
    out.update(_reference_options(tab, real, _REFERENCE_KEYS, feedforward=ff))
    if real == "direct":
        if plant != "mujoco" and (gains == "matched" or ff != "none"):
            key = "gains" if gains == "matched" else "feedforward"
            raise tab.err(key, "needs plant = 'mujoco' when flown directly (it comes from the inner loop)")
    return out


def _python_spec(tab: Table, label: str, overrides: dict) -> ControllerSpec:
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
    tab = Table(tab.file, tab.prefix, data, tuple(data))
    tp = tab.float("tp", required=False, lo=0.0, lo_open=True)
    real = tab.str("realisation", "direct", choices=("direct", "reference"))
    extra = _reference_options(tab, real, ("separation", "track_gain", "brake_fraction"))
    return ControllerSpec("python", label, tp=tp, law=law, params=dict(params), realisation=real, **extra)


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

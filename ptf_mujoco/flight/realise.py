"""How a formation law is realised on a plant: what the followers' command is, per interval.

Two realisations of a "ptf" controller (``realisation`` in the scenario):

- ``"direct"``: the law's output is the velocity command, u = law(t, p_bar, p_0), with
  the options of earlier versions (``c`` override, tanh with ``boundary_layer``,
  ``feedforward``). On the kinematic plant this is exactly the paper's closed loop.
- ``"reference"``: the two-layer realisation of :mod:`ptf_controllers.reference`. The law
  runs, with Algorithm 1's gains for T_r = ``reference_fraction`` T_p, on reference
  states exchanged over the graph; each vehicle tracks its own reference within its
  braking envelope. Theorem 1 holds for the references as proved (they are single
  integrators with no disturbance); what is left to the vehicles is tracking, whose
  time the feasibility preview predicts.

The comparison laws (fixed_time, tv_prescribed, linear) fly through the same two
realisations, with the same options (feed-forward when direct, smoothing of sgn, the
safety filter) and, with ``gains = "matched"``, gains designed from the same inner-loop
model (:mod:`ptf_controllers.matched`). A user law (kind "python") flies directly by
default, or through the reference realisation when it has a ``slope(delta)`` method;
it is wrapped in :class:`CheckedLaw`, so that a law breaking the protocol ends the run
as failed with a message naming it.
The same :class:`Flown` object serves the run loop and the feasibility preview, so the
preview flies exactly the command the vehicles get.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass

import numpy as np

from ptf_controllers.baselines import FixedTimeLaw, LinearConsensusLaw, TVPrescribedLaw
from ptf_controllers.design import PTFDesign, design_ptf
from ptf_controllers.matched import (
    fixed_time_layer,
    matched_at_zero,
    matched_gains,
    slope_budget,
    spectral_radius,
)
from ptf_controllers.ptf import PTFLaw, neighbour_velocity_feedforward
from ptf_controllers.paced import PacedTracking
from ptf_controllers.reference import BridgedLinks, ReferenceTracking
from ptf_mujoco.base.errors import SimulationError
from ptf_mujoco.scenario import ControllerSpec, Scenario
from ptf_mujoco.scenario.user_law import build_python_law


class LawError(SimulationError):
    """A user law broke the protocol: it raised, or returned the wrong shape or a non-finite value."""


class CheckedLaw:
    """A user law behind the protocol's checks: ``u = law(t, p_bar, p0)``, u of shape (N, n), finite.

    The law gets copies of its inputs, so it cannot change the runner's arrays, and its
    output is copied, so the runner cannot change the law's. A breach raises
    :class:`LawError` with a one-line message naming the law's label. ``topology`` is the
    wrapped law's; setting it (as a link-drop fault does on a copy) sets it on a shallow
    copy of the wrapped law.
    """

    def __init__(self, law, label: str, n_followers: int, dimension: int):
        self._law = law
        self.label = label
        self.shape = (n_followers, dimension)

    @property
    def topology(self):
        return self._law.topology

    @topology.setter
    def topology(self, value) -> None:
        law = copy.copy(self._law)
        law.topology = value
        self._law = law

    @property
    def wrapped(self):
        """The user's law object."""
        return self._law

    def _checked(self, what: str, t: float | None, out, shape: tuple) -> np.ndarray:
        at = "" if t is None else f" at t = {t:.6g} s"
        try:
            arr = np.array(out, dtype=float)
        except (TypeError, ValueError):
            raise LawError(f"law '{self.label}' {what} a {type(out).__name__} that is not an array of numbers"
                           f"{at}") from None
        if arr.shape != shape:
            raise LawError(f"law '{self.label}' {what} shape {arr.shape}, expected {shape}{at}")
        if not np.isfinite(arr).all():
            row = int(np.flatnonzero(~np.isfinite(arr).reshape(shape[0], -1).all(axis=1))[0]) + 1
            raise LawError(f"law '{self.label}' {what} a non-finite value for follower {row}{at}")
        return arr

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        try:
            u = self._law(t, np.array(p_bar, dtype=float), np.array(p0, dtype=float))
        except Exception as exc:
            text = " ".join(str(exc).split())
            raise LawError(f"law '{self.label}' raised {type(exc).__name__}"
                           f"{': ' + text if text else ''} at t = {t:.6g} s") from None
        return self._checked("returned", t, u, self.shape)

    def slope(self, delta: np.ndarray) -> np.ndarray:
        """The wrapped law's slope bound [1/s], checked like its output (and >= 0)."""
        try:
            s = self._law.slope(np.array(delta, dtype=float))
        except Exception as exc:
            text = " ".join(str(exc).split())
            raise LawError(f"law '{self.label}': slope() raised {type(exc).__name__}"
                           f"{': ' + text if text else ''}") from None
        s = self._checked("slope() returned", None, s, np.shape(delta))
        if (s < 0).any():
            raise LawError(f"law '{self.label}': slope() returned a negative value")
        return s


def design_for(spec: ControllerSpec, scenario: Scenario, *, tp: float | None = None,
               d_max: float | None = None) -> PTFDesign:
    """Algorithm 1 for a "ptf" controller spec on the scenario's topology and bounds.

    ``tp`` and ``d_max`` replace the spec's T_p and the scenario's d_max (the reference
    layer is designed for its own T_r and has no disturbance).
    """
    return design_ptf(scenario.topology, tp=spec.tp if tp is None else tp,
                      d_max=scenario.d_max if d_max is None else d_max,
                      u0_max=scenario.u0_max, gamma=spec.gamma, alpha=spec.alpha)


def theorem1_conditions(design: PTFDesign, c: float, alpha: float) -> dict:
    """Theorem 1's conditions for gains (c, alpha) on the design's graph and bounds.

    phi = c lambda_min(H_bar) / 2 - epsilon must be > 0 and alpha > 1. The fixed-time
    bound of Corollary 1 scales as 1 / c for the flown c (the design's gives T_p).
    """
    phi = 0.5 * c * design.lambda_min_H_bar - design.epsilon
    return {"phi": float(phi), "alpha": float(alpha), "epsilon": float(design.epsilon),
            "holds": bool(phi > 0 and alpha > 1)}


def leader_gain(topology) -> float:
    """max_i (H^-1 1)_i: how much of a leader speed u0 a linearised law keeps as lag per unit gain."""
    return float(np.linalg.solve(topology.H, np.ones(topology.n_followers)).max())


@dataclass
class Flown:
    """One controller as it flies: the law, its realisation, and the summary of both."""

    kind: str
    law: object
    design: PTFDesign | None
    realisation: str  # "direct" or "reference"
    flown: dict  # gains and conditions that actually hold (for the summary)
    feedforward: str = "none"  # direct realisation only
    tracker: ReferenceTracking | None = None
    safety: object | None = None  # a ptf_controllers.safety.SafetyFilter, or None
    offsets: np.ndarray | None = None  # (N, n) formation offsets, for the filter's positions
    #: What each follower's half of a pair's barrier is taken relative to (the filter's anchor):
    #: "leader", "plan" (the time law's velocities, paced) or "measured" (the followers' velocities).
    safety_anchor: str = "leader"

    @property
    def alpha(self) -> float | None:
        return self.flown.get("alpha")

    @property
    def c(self) -> float | None:
        return self.flown.get("c")

    @property
    def uses_leader_acceleration(self) -> bool:
        return self.realisation == "direct" and self.feedforward == "leader_state"

    @property
    def setpoint_weight_one(self) -> bool:
        """Whether the followers' inner loop should take the command unfiltered (b = 1).

        True where the command is a smooth trajectory of its own: the leader-state
        feed-forward, and the reference realisation's tracking command.
        """
        return self.feedforward == "leader_state" or self.realisation in ("reference", "paced")

    #: The compiled law period (:attr:`kernel`): (kind, law constants, filter constants or None).
    kernel: tuple | None = None

    def reset(self, p_bar: np.ndarray) -> None:
        if self.tracker is not None:
            self.tracker.reset(p_bar)
            self._est = np.zeros(2 * self.tracker.r.shape[1] + 1)  # the compiled leader tracker
            bw = self.tracker.leader_bandwidth
            self._leader_bw = -1.0 if bw is None else float(bw)

    @property
    def bridges(self) -> bool:
        """Whether a lost link can be bridged by a prediction (:class:`BridgedLinks`): every
        law but a user law (whose rows are its own business), which loses the link instead."""
        return not isinstance(self.law, CheckedLaw)

    def command(self, t: float, dt: float, law, p_bar: np.ndarray, p0: np.ndarray,
                v: np.ndarray, v0: np.ndarray, bridge: BridgedLinks | None = None) -> np.ndarray:
        """Velocity commands (N, n) [m/s] for [t, t + dt] from what the followers measure.

        ``law`` is the law on the graph in force at t (links may drop out). With
        :attr:`kernel` set, the whole period is one compiled call
        (``ptf_controllers.command_kernel.reference_command_into``: the same steps as
        the numpy code below, on the tracker's reference states). With ``bridge``, the
        receivers of lost links use the senders' predicted states instead
        (:meth:`heard` gives what a sender's receivers last heard).
        """
        if self.kernel is not None:
            if bridge is None:
                return self._command_compiled(t, dt, law, p_bar, p0, v0)
            u = self._compiled_tracking_bridged(t, dt, law, p_bar, p0, bridge)
        elif self.tracker is not None:
            u = self.tracker(t, dt, p_bar, p0, law=law, bridge=bridge,
                             **({"v0": v0} if self.realisation == "paced" else {}))
        else:
            n, pb, vv = len(p_bar), p_bar, v
            if bridge is not None:  # the law on the bridged graph, the stand-ins holding the predictions
                law = bridge.law(law)
                pb, vv = np.concatenate([p_bar, bridge.states(t)]), np.concatenate([v, bridge.rate])
            u = law(t, pb, p0)[:n]
            if self.feedforward == "neighbour_velocity":
                u = u + neighbour_velocity_feedforward(law.topology, vv, v0)[:n]
            elif self.feedforward == "leader_state":
                u = u + v0
        if self.safety is not None:
            anchor = None
            if self.safety_anchor == "plan":  # every follower's plan, which every follower knows
                anchor = v0 + self.tracker.pace_velocity
            elif self.safety_anchor == "measured":
                anchor = v
            u = self.safety(np.vstack([p0, p_bar + self.offsets]), u, v0, anchor)
        return u

    def heard(self, dt: float, p_bar: np.ndarray, p0: np.ndarray, v: np.ndarray, v0: np.ndarray,
              r_before: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """What each vehicle's receivers hold of it after a law period: (N + 1, n) states at
        its end and their rates, row 0 the leader.

        The leader: its measured position, moved on by dt at its measured velocity. A
        follower: its reference state and the reference's mean velocity over the period
        (``r_before``: the references at its start), or for the direct realisation its
        measured formation-corrected position, moved on by dt, and its measured velocity.
        """
        lead = np.asarray(p0, dtype=float) + dt * np.asarray(v0, dtype=float)
        if self.tracker is not None:
            r = self.tracker.r
            rate = np.zeros_like(r) if r_before is None else (r - r_before) / dt
            return np.vstack([lead, r]), np.vstack([v0, rate])
        return np.vstack([lead, p_bar + dt * v]), np.vstack([v0, v])

    def _compiled_tracking_bridged(self, t, dt, law, p_bar, p0, bridge: BridgedLinks) -> np.ndarray:
        """The tracking layer's command (before the filter) of the compiled period with lost links
        bridged, in its pieces: the leader tracker (on this object's compiled state, as
        :meth:`_command_compiled` keeps it) and the tracking law compiled, the references
        advanced on the bridged graph."""
        from ptf_controllers.reference_kernel import braking_gain_into, leader_estimate_into

        tr = self.tracker
        p0 = np.asarray(p0, dtype=float)
        p0e = p0.copy()
        if self._leader_bw > 0:
            leader_estimate_into(self._est, p0, self._leader_bw, float(dt), p0e)
        corr = np.empty_like(tr.r)
        braking_gain_into(tr.r - p_bar, tr.track_gain, tr.brake_accel, corr)
        return tr.advance(t, dt, p0e, law, bridge) + corr

    def _command_compiled(self, t, dt, law, p_bar, p0, v0) -> np.ndarray:
        from ptf_controllers.command_kernel import reference_command_into

        tr, topo = self.tracker, law.topology
        kind, lp, cfg = self.kernel
        out = np.empty_like(tr.r)
        # p_bar, p0 and v0 come as float64 C-contiguous arrays (the plant's rows, a difference
        # of arrays); numba would compile a variant of its own for any other layout
        _, steps = reference_command_into(
            kind, topo.H, topo.leader_links, lp, tr.h_max, tr.track_gain, tr.brake_accel, self._leader_bw,
            self._est, tr.r, p_bar, p0, v0, self._offsets_c, t, dt, cfg is not None, self._cfg, out)
        tr.substeps += steps
        return out


def _kernel_for(law):
    """The compiled reference step for ``law``, or None (numpy, the reference code).

    Every law ``reference_kernel.kernel_spec`` has a code for (PTF and fixed-time with
    tanh, time-varying prescribed-time, linear) gets ``reference_kernel.advance_law``;
    exact sgn, a user law, a missing numba or ``PTF_MUJOCO_NO_JIT`` get None.
    """
    if os.environ.get("PTF_MUJOCO_NO_JIT"):
        return None
    try:
        from ptf_controllers.reference_kernel import advance_law, kernel_spec
    except ImportError:
        return None
    return advance_law if kernel_spec(law) is not None else None


def build_flown(spec: ControllerSpec, scenario: Scenario, *, dt: float,
                inner_bandwidth: float | None = None, accel_max: float | None = None,
                downwash=None) -> Flown:
    """The law of a spec and its realisation, with the safety filter where asked for.

    ``inner_bandwidth`` [rad/s] is the velocity loop's -3 dB bandwidth and ``accel_max``
    [m/s^2] the largest horizontal acceleration the tilt limit allows (vehicles only);
    ``downwash``, the wake the vehicles fly in (a ``DownwashModel``, None: none), is what
    the paced plan keeps the vehicles out of.
    """
    flown = _law_and_realisation(spec, scenario, dt=dt, inner_bandwidth=inner_bandwidth, accel_max=accel_max)
    if spec.safety == "cbf":
        flown.safety, flown.flown["safety"] = _safety_filter(spec, scenario, inner_bandwidth)
        flown.offsets = scenario.offsets
        flown.safety_anchor = safety_anchor(spec)
        flown.flown["safety"]["anchor"] = flown.safety_anchor
    else:
        flown.flown["safety"] = {"mode": "none"}
    if flown.realisation == "paced":
        _plan_against(flown, scenario, accel_max, inner_bandwidth, downwash)
    flown.kernel = _command_kernel(flown)
    if flown.kernel is not None:
        flown._offsets_c = np.ascontiguousarray(scenario.offsets, dtype=float)
        flown._cfg = np.zeros(1) if flown.kernel[2] is None else flown.kernel[2]
    return flown


#: The paced references' planning distance, in units of the collision filter's distance D:
#: the planned paths keep this much farther apart than the filter's boundary, so that
#: tracking errors of the vehicles do not put them on it.
PLAN_MARGIN = 1.1


#: Vertically the paced plan keeps this many times the filter's vertical spacing D / s between
#: a pair that passes one above the other. The filter lets a pair pass at D / s (0.575 m on
#: the X2: the hulls' reach at the tilt limit and the wake's overshoot, nothing more), and
#: the vehicles fly up to 0.32 m off their plan vertically in the hardest tuning flights
#: (seed 2, T_p = 4 s): 0.575 + 0.32 = 0.9 m, 1.5 times D / s. Without it a pair of the
#: first validation seed (29) passed 0.674 m apart vertically with 1.4 cm between hulls.
PLAN_VERTICAL = 1.5


#: The share of the speed limits and of the tilt's acceleration the paced paths may plan with,
#: the leader's planned motion included (the rest is the tracking layer's, to catch up). Chosen
#: on 100 starts of the tuning seed (2) at T_p = 4 s: 0.85, 0.9, 0.95 and 1 settled 98, 100, 98
#: and 98 of them by T_p; 0.9 with the acceleration's share apart at 0.75 or 0.8, 98 and 100.
PACE_SPEED_SHARE = 0.9


#: The largest share of a vehicle's thrust its wake may put on another below it along the
#: paced paths: above it the plan moves the pair apart sideways (where that does not delay the
#: arrival, ``paced.WAKE_DELAY``). Chosen on 100 starts of the tuning seed (2), 11 s runs: the
#: median rotor energy at T_p = 4 / 7 / 10 s was 757.8 / 750.2 / 750.2 J without it (10 s
#: below 7 s for 47 % of the starts; 745.6 / 744.2 J at 7 / 10 s without downwash, on seed
#: 37's first 100 starts); with rounds that pushed 5 cm at a time, 757.9 / 748.8 / 748.0 J at
#: 0.1 (66 %) and 757.9 / 748.2 / 746.6 J at 0.05 (82 %); with the pushes by what the wake
#: model says it takes (7 times faster), 758.1 / 748.2 / 746.3 J at 0.05 (83 %), and with
#: them capped at the planning distance and no pair left inside (what ships), 758.2 / 748.3 /
#: 746.8 J (74 %). All 100 settled by T_p with no contact in each; 0.05 without the delay
#: rule settled 94.
PLAN_WAKE_SHARE = 0.05


def _leader_plan(velocity):
    """t (S,) -> (velocity, acceleration) (S, 3) of a leader's planned velocity signal."""
    def plan(t):
        return velocity(t), velocity.derivative(t)

    return plan


def _plan_against(flown: Flown, scenario: Scenario, accel_max: float | None, inner_bandwidth: float | None,
                  downwash=None) -> None:
    """Give the paced tracker the filter's metric and its planning distance (none without a
    filter), the speeds and acceleration it may plan with (on vehicles: the scenario's
    [mujoco] table; none on the kinematic plant), the leader's planned motion, which those
    bound with the paths', the lead of its feed-forward, 1 / omega_v, and the wake it keeps
    the vehicles out of (PLAN_WAKE_SHARE; none without downwash)."""
    tr = flown.tracker
    tr.lead = 0.0 if inner_bandwidth is None else 1.0 / inner_bandwidth
    vehicles = scenario.mujoco
    if vehicles is not None:
        tr.speed_limit = PACE_SPEED_SHARE * vehicles.speed_max
        tr.vspeed_limit = PACE_SPEED_SHARE * vehicles.vspeed_max
        if accel_max is not None:
            tr.accel_limit = PACE_SPEED_SHARE * accel_max
        tr.leader_plan = _leader_plan(scenario.leader_velocity)
    if downwash is not None:
        tr.wake, tr.wake_share = tuple(float(x) for x in downwash.coefficients), PLAN_WAKE_SHARE
    if flown.safety is not None:
        tr.distance = PLAN_MARGIN * flown.safety.distance
        # vertically the plan keeps PLAN_VERTICAL times the filter's own spacing D / s
        s_plan = flown.safety.vertical_scale * PLAN_MARGIN / PLAN_VERTICAL
        tr.metric = np.array([1.0, 1.0, s_plan ** 2])
    flown.flown["pacing"] = tr.plan  # filled in at the flight's first law period


def safety_anchor(spec: ControllerSpec) -> str:
    """The filter's anchor a spec flies: its own, else "plan" on paced references, else "leader"."""
    if spec.safety_anchor is not None:
        return spec.safety_anchor
    return "plan" if spec.realisation == "paced" else "leader"


def _command_kernel(flown: Flown) -> tuple | None:
    """(kind, law constants, filter constants or None) of the compiled law period, or None.

    The compiled period covers the reference realisation of every law with a reference
    kernel (``reference_kernel.kernel_spec``), with or without the filter: not a user
    law, the direct realisation, a filter anchored elsewhere than at the leader, a missing
    numba or ``PTF_MUJOCO_NO_JIT``.
    """
    if flown.realisation != "reference" or flown.tracker is None or flown.tracker.kernel is None:
        return None
    if flown.safety is not None and flown.safety_anchor != "leader":
        return None
    if flown.safety is not None and getattr(flown.safety, "backend", "numpy") != "numba":
        return None
    from ptf_controllers.reference_kernel import kernel_spec

    spec = kernel_spec(flown.law)
    if spec is None:
        return None
    cfg = None if flown.safety is None else np.ascontiguousarray(flown.safety.kernel_config(), dtype=float)
    return spec[0], np.ascontiguousarray(spec[1], dtype=float), cfg


def _safety_filter(spec: ControllerSpec, scenario: Scenario, inner_bandwidth: float | None):
    """The CBF filter of a spec, sized from the inner loop (ptf_controllers.safety's rules)."""
    from ptf_controllers.safety import (
        SafetyFilter,
        recommended_distance,
        recommended_kappa,
        recommended_plan_kappa,
    )

    if scenario.dimension != 3:
        from ptf_mujoco.base.errors import ScenarioError

        raise ScenarioError(scenario.path, "controllers", "safety = 'cbf' needs dimension = 3")
    bw = inner_bandwidth if inner_bandwidth is not None else 1.0 / scenario.dt
    leader_speed = float(np.max(np.linalg.norm(
        scenario.leader_velocity(np.linspace(0.0, scenario.duration, 2001)), axis=1)))
    dist = spec.safety_distance if spec.safety_distance is not None else recommended_distance(
        bw, leader_speed=leader_speed)
    # a filter anchored at the plan brakes only what the plan does not foresee (safety.py)
    rule = recommended_plan_kappa if safety_anchor(spec) == "plan" else recommended_kappa
    kappa = spec.safety_kappa if spec.safety_kappa is not None else rule(bw)
    kw = {}
    if scenario.mujoco is not None:
        kw = dict(speed_max=scenario.mujoco.speed_max, vspeed_max=scenario.mujoco.vspeed_max)
    filt = SafetyFilter(dist, kappa=kappa, vertical_scale=spec.safety_vertical_scale, **kw)
    info = {"mode": "cbf", "distance": float(dist), "kappa": float(kappa),
            "vertical_scale": filt.vertical_scale, "sensing_range": filt.sensing_range}
    # what the inner loop's rules give, against which the verdict checks a scenario's own values
    filt.recommended = {"distance": float(recommended_distance(bw, leader_speed=leader_speed)),
                        "kappa": float(rule(bw))}
    return filt, info


def _law_and_realisation(spec: ControllerSpec, scenario: Scenario, *, dt: float,
                         inner_bandwidth: float | None, accel_max: float | None) -> Flown:
    if spec.kind in BASELINES:
        return _baseline(spec, scenario, dt=dt, inner_bandwidth=inner_bandwidth, accel_max=accel_max)
    if spec.kind == "python":
        return _python(spec, scenario, dt=dt, inner_bandwidth=inner_bandwidth, accel_max=accel_max)
    if spec.realisation in ("reference", "paced"):
        return _reference(spec, scenario, dt=dt, inner_bandwidth=inner_bandwidth, accel_max=accel_max)
    return _direct(spec, scenario, inner_bandwidth=inner_bandwidth)


#: The paper's comparison laws, by kind.
BASELINES = {"fixed_time": FixedTimeLaw, "tv_prescribed": TVPrescribedLaw, "linear": LinearConsensusLaw}


def _leader_lag_terms(spec: ControllerSpec, scenario: Scenario) -> tuple[float, float, float]:
    """g = max_i (H^-1 1)_i, the leader speed u0 [m/s] (at least 1 mm/s) and the band [m].

    A law linear near consensus with slope s leaves a lag g u0 / s behind the leader;
    the reference layer's slope at consensus, g u0 / band, puts that lag at the band,
    the spec's ``reference_band`` (default settle_tol / 10).
    """
    band = spec.reference_band if spec.reference_band is not None else 0.1 * scenario.settle_tol
    return leader_gain(scenario.topology), max(scenario.u0_max, 1e-3), band


def _baseline(spec: ControllerSpec, scenario: Scenario, *, dt: float, inner_bandwidth: float | None,
              accel_max: float | None) -> Flown:
    """A comparison law (fixed_time, tv_prescribed, linear) through the same realisation as the PTF law.

    ``gains = "published"`` flies the spec's gains (fixed_time smoothed where asked, and
    always on reference states, whose substeps need a bounded slope); ``"matched"``
    designs them from the vehicle: flown directly, the slope bound within the inner
    loop's budget (:func:`ptf_controllers.matched.slope_budget`); on reference states, the
    slope at consensus equal to the PTF reference layer's, g u0_max / band.
    """
    topo = scenario.topology
    params = dict(spec.params)
    flown: dict = {"realisation": spec.realisation, "gains": spec.gains}
    if spec.realisation == "direct":
        if spec.gains == "matched":
            budget = slope_budget(topo, inner_bandwidth=inner_bandwidth, separation=spec.separation)
            params = matched_gains(spec.kind, params, slope_max=budget, speed_max=scenario.mujoco.speed_max)
            flown.update(slope_budget=budget, separation=spec.separation, inner_bandwidth=inner_bandwidth)
            if "share" in params:
                flown["consensus_share"] = params.pop("share")
        elif spec.kind == "fixed_time" and spec.sign == "tanh":
            params.update(sign="tanh", boundary_layer=float(spec.boundary_layer))
    else:
        g, u0, band = _leader_lag_terms(spec, scenario)
        slope0 = g * u0 / band
        if spec.gains == "matched":
            params = matched_at_zero(spec.kind, params, slope0=slope0)
        elif spec.kind == "fixed_time":
            layer = spec.boundary_layer if isinstance(spec.boundary_layer, float) else fixed_time_layer(
                params["a1"], params["g1"], params["a"] / params["b"], slope0)
            params.update(sign="tanh", boundary_layer=float(layer))
        flown["reference_slope"] = float(slope0)
    sampled = {"dt": dt} if spec.kind == "tv_prescribed" else {}  # its gain cap for the law's period
    law = BASELINES[spec.kind](topo, **params, **sampled)
    flown.update(params=params, slope_at_zero=float(law.slope_at_zero()))
    if spec.realisation == "direct":
        flown["feedforward"] = spec.feedforward
        return Flown(spec.kind, law, None, "direct", flown, feedforward=spec.feedforward)
    tracker, flown["tracking"] = _tracker(spec, law, topo, dt=dt, h_max=dt, inner_bandwidth=inner_bandwidth,
                                          accel_max=accel_max, kernel=_kernel_for(law))
    return Flown(spec.kind, law, None, "reference", flown, tracker=tracker)


def _direct(spec: ControllerSpec, scenario: Scenario, *, inner_bandwidth: float | None) -> Flown:
    """The law's output as the command (with the scenario's c, smoothing and feed-forward)."""
    design = design_for(spec, scenario)
    alpha = design.alpha[0] if spec.alpha_root == "low" else design.alpha[-1]
    c = design.c if spec.c is None else spec.c
    rho = spectral_radius(scenario.topology)
    bl = spec.boundary_layer
    matched = {}
    if spec.gains == "matched":  # c and the layer from the slope budget, like the baselines'
        budget = slope_budget(scenario.topology, inner_bandwidth=inner_bandwidth, separation=spec.separation)
        g = matched_gains("ptf", {"alpha": alpha}, slope_max=budget, speed_max=scenario.mujoco.speed_max)
        c, bl = g["c"], g["boundary_layer"]
        matched = {"gains": "matched", "slope_budget": budget, "consensus_share": g["share"]}
    elif bl == "auto":
        bl = c * rho * spec.separation / inner_bandwidth
    slope = math.inf if spec.sign == "sgn" else c / bl
    outer = slope * rho
    ok = None if inner_bandwidth is None else bool(outer <= inner_bandwidth / spec.separation * (1 + 1e-9))
    law = PTFLaw(scenario.topology, c=c, alpha=alpha, sign=spec.sign,
                 boundary_layer=None if spec.sign == "sgn" else bl)
    flown = {
        "realisation": "direct", "c": float(c), "alpha": float(alpha),
        "boundary_layer": None if spec.sign == "sgn" else float(bl),
        "outer_gain": float(outer), "inner_bandwidth": inner_bandwidth,
        "separation_required": spec.separation, "separation_ok": ok,
        "feedforward": spec.feedforward,
        "theorem1": theorem1_conditions(design, c, alpha),
        **matched,
    }
    return Flown("ptf", law, design, "direct", flown, feedforward=spec.feedforward)


def _reference(spec: ControllerSpec, scenario: Scenario, *, dt: float, inner_bandwidth: float | None,
               accel_max: float | None) -> Flown:
    """The two-layer realisation: Algorithm 1 on reference states, braking-limited tracking."""
    topo = scenario.topology
    t_ref = spec.reference_fraction * spec.tp
    design = design_for(spec, scenario, tp=t_ref, d_max=0.0)  # references carry no disturbance
    alpha = design.alpha[0] if spec.alpha_root == "low" else design.alpha[-1]
    c = design.c if spec.c is None else spec.c
    g, u0, band = _leader_lag_terms(spec, scenario)
    # inside the tanh layer the law is linear with gain c / phi: a leader at u0 then
    # leaves a lag (phi / c) (H^-1 1)_i u0 per follower; phi puts it at ``band``
    phi = c * band / (g * u0) if spec.boundary_layer in (None, "auto") else float(spec.boundary_layer)
    law = PTFLaw(topo, c=c, alpha=alpha, sign="tanh", boundary_layer=phi)
    dmax = float(np.diag(topo.H).max())
    h_max = min(dt, phi / (c * dmax))
    paced = None
    if spec.realisation == "paced":
        paced = {"t_arrive": pace_fraction(spec) * spec.tp, "offsets": scenario.offsets,
                 "deconfliction": spec.deconfliction}
    tracker, tracking = _tracker(spec, law, topo, dt=dt, h_max=h_max, inner_bandwidth=inner_bandwidth,
                                 accel_max=accel_max, kernel=_kernel_for(law), paced=paced)
    if t_ref > (paced or {}).get("t_arrive", np.inf):
        raise ValueError(f"the references' T_r = {t_ref:g} s is after the arrival time {paced['t_arrive']:g} s")
    flown = {
        "realisation": spec.realisation, "c": float(c), "alpha": float(alpha),
        "reference": {
            "tp": float(t_ref), "c": float(c), "alpha": float(alpha), "boundary_layer": float(phi),
            "band": float(phi / c * g * u0), "substep_max": float(h_max),
            "theorem1": theorem1_conditions(design, c, alpha),
        },
        "tracking": tracking,
    }
    return Flown("ptf", law, design, spec.realisation, flown, tracker=tracker)


def pace_fraction(spec: ControllerSpec) -> float:
    """T_a / T_p, when the paced references arrive, as a share of the prescribed time."""
    from ptf_mujoco.scenario.controllers import PACE_FRACTION

    return PACE_FRACTION if spec.pace_fraction is None else float(spec.pace_fraction)


def _tracker(spec: ControllerSpec, law, topo, *, dt: float, h_max: float, inner_bandwidth: float | None,
             accel_max: float | None, kernel=None, paced: dict | None = None) -> tuple[ReferenceTracking, dict]:
    """Layer 2 of the reference realisation for a spec, and its summary entry."""
    if inner_bandwidth is None:  # kinematic plant: tracking of a single integrator
        track, brake, leader_bw = 1.0 / dt / 2.0, math.inf, None
    else:
        track = inner_bandwidth / spec.separation if spec.track_gain is None else spec.track_gain
        brake = spec.brake_fraction * accel_max
        # the leader tracker at twice the velocity loop's bandwidth: it adds no lag the
        # vehicles could follow, and keeps position noise out of the feed-forward
        leader_bw = 2.0 * inner_bandwidth
    cls, extra = (ReferenceTracking, {}) if paced is None else (PacedTracking, paced)
    tracker = cls(law, topo, h_max=h_max, track_gain=track, leader_bandwidth=leader_bw,
                  brake_accel=brake if math.isfinite(brake) else 1e12, kernel=kernel, **extra)
    return tracker, {"gain": float(track), "brake_accel": float(brake), "inner_bandwidth": inner_bandwidth,
                     "leader_filter_bandwidth": leader_bw}


def _python(spec: ControllerSpec, scenario: Scenario, *, dt: float, inner_bandwidth: float | None,
            accel_max: float | None) -> Flown:
    """A user law: built from its factory (or a copy of the object given), behind :class:`CheckedLaw`."""
    from pathlib import Path

    topo = scenario.topology
    if spec.law_object is not None:
        try:  # every flight and preview gets its own copy: the caller's object keeps its state
            user = copy.deepcopy(spec.law_object)
        except Exception:
            user = spec.law_object
        source = f"{type(spec.law_object).__module__}.{type(spec.law_object).__qualname__}"
    else:
        user = build_python_law(spec, topo, search=Path(scenario.path).parent)
        source = spec.law
    law = CheckedLaw(user, spec.label, scenario.n_followers, scenario.dimension)
    flown = {"realisation": spec.realisation, "law": source, "params": dict(spec.params)}
    if spec.realisation == "direct":
        return Flown("python", law, None, "direct", flown)
    tracker, flown["tracking"] = _tracker(spec, law, topo, dt=dt, h_max=dt, inner_bandwidth=inner_bandwidth,
                                          accel_max=accel_max, kernel=_kernel_for(law))
    return Flown("python", law, None, "reference", flown, tracker=tracker)

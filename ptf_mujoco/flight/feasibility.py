"""Can a vehicle reach its formation slot by T_p? A kinematic reachability check.

Follower i must be at p_0(t) + h_i by t = T_p. A vehicle that starts at rest, with
horizontal and vertical speed limits and a largest acceleration a_max = g tan(tilt_max)
(what the tilt limit allows horizontally), covers at most
s(t) = v_max (t - v_max / (2 a_max)) along a straight line in time t >= v_max / a_max
(accelerate at a_max, then cruise). The earliest time it can be at its moving slot is
the first t with |p_i(0) - p_0(t) - h_i| <= s(t), per axis group (horizontal, vertical).
This is a necessary condition: the law's own dynamics can only be slower.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np

from ptf_mujoco.scenario.controllers import VERTICAL_SCALE_DEFAULT

from .sensing import formation_error_floor


def reach_distance(t: np.ndarray, v_max: float, a_max: float) -> np.ndarray:
    """Largest straight-line distance [m] reachable from rest in time t [s]."""
    t = np.asarray(t, dtype=float)
    t_acc = v_max / a_max
    return np.where(t < t_acc, 0.5 * a_max * t * t, v_max * (t - 0.5 * t_acc))


@dataclass(frozen=True)
class Feasibility:
    feasible: bool  # every follower can reach its slot by tp
    tp: float  # requested T_p [s]
    min_tp: float  # earliest time by which all followers can be at their slots [s]
    per_follower: tuple[float, ...]  # earliest arrival of each follower [s]
    speed_max: float  # [m/s]
    vspeed_max: float  # [m/s]
    accel_max: float  # [m/s^2]

    def to_dict(self) -> dict:
        d = asdict(self)
        d["per_follower"] = list(self.per_follower)
        return d


def check_feasibility(
    *,
    tp: float,
    follower_positions: np.ndarray,
    offsets: np.ndarray,
    leader_path,
    speed_max: float,
    vspeed_max: float,
    accel_max: float,
    horizon: float,
    dt: float = 1e-3,
) -> Feasibility:
    """Earliest arrival of every follower at its moving slot.

    Parameters
    ----------
    tp : float
        Requested prescribed time [s].
    follower_positions : (N, 3) ndarray
        Initial positions [m] (at rest).
    offsets : (N, 3) ndarray
        Formation offsets h_i [m].
    leader_path : callable
        t (K,) -> (K, 3) leader position p_0(t) [m].
    speed_max, vspeed_max : float
        Horizontal and vertical speed limits [m/s].
    accel_max : float
        Largest horizontal acceleration [m/s^2]; the vertical one is taken equal.
    horizon : float
        Longest time searched [s]; arrival later than this is reported as inf.
    """
    t = np.arange(0.0, horizon + dt / 2, dt)
    slots = leader_path(t)[:, None, :] + offsets[None]  # (K, N, 3)
    gap = slots - follower_positions[None]
    dh = np.linalg.norm(gap[..., :2], axis=-1)
    dv = np.abs(gap[..., 2])
    ok = (dh <= reach_distance(t, speed_max, accel_max)[:, None]) & (
        dv <= reach_distance(t, vspeed_max, accel_max)[:, None]
    )
    # earliest t after which the slot stays reachable (the leader may run away again)
    arrival = []
    for i in range(ok.shape[1]):  # N followers, once per run: not a hot path
        bad = np.flatnonzero(~ok[:, i])
        if bad.size == 0:
            arrival.append(0.0)
        elif bad[-1] + 1 < t.size:
            arrival.append(float(t[bad[-1] + 1]))
        else:
            arrival.append(float("inf"))
    min_tp = max(arrival)
    return Feasibility(
        feasible=bool(min_tp <= tp), tp=float(tp), min_tp=float(min_tp), per_follower=tuple(arrival),
        speed_max=float(speed_max), vspeed_max=float(vspeed_max), accel_max=float(accel_max),
    )


def predict_settling(
    flown,
    *,
    offsets: np.ndarray,
    follower_positions: np.ndarray,
    leader_path,
    leader_velocity,
    speed_max: float,
    vspeed_max: float,
    accel_max: float,
    inner,
    settle_tol: float,
    horizon: float,
    dt: float,
    substeps: int = 1,
    lag_scale: float = 1.0,
    downwash=None,
    gravity: float = 9.81,
    stats: dict | None = None,
) -> float:
    """Settling time of a realised law on an envelope-limited model of the vehicles [s].

    ``flown`` is a fresh :class:`ptf_mujoco.flight.realise.Flown`, the same command object the
    vehicles fly, evaluated every ``dt``. Each follower is a point mass under the
    translational part of the inner loop ``inner`` (an ``InnerLoopDesign``), reduced to
    what sets its large-signal response: the command clipped to the speed limits, the
    velocity PI with setpoint weight 1 and its conditional anti-windup, the desired
    horizontal acceleration clipped to ``accel_max`` (the tilt limit), and the closed
    attitude loop as a first-order lag of its -3 dB bandwidth between desired and
    actual acceleration. With ``downwash`` (a :class:`~ptf_mujoco.vehicle.downwash.DownwashModel`)
    every vehicle above another hovers and its wake pushes the one below down, by ``gravity``
    times its share, held over each law period. The leader flies its plan exactly; no other
    disturbance. The result
    is the first time after which max_i |xi_i| stays <= settle_tol (inf if not within
    ``horizon``), checked against the simulation over the envelope sweep. ``stats``, a dict,
    receives ``speed_limited``: how long some follower's command is at the horizontal speed
    limit (at least SPEED_LIMITED_AT of it) [s], summed over the law periods.
    """
    n_steps = int(round(horizon / dt))
    t = np.arange(n_steps + 1) * dt
    p0 = leader_path(t)
    v0 = leader_velocity(t)
    a0 = leader_velocity.derivative(t) if flown.uses_leader_acceleration else np.zeros_like(v0)
    p = np.array(follower_positions, dtype=float)
    v = np.zeros_like(p)
    acc = np.zeros_like(p)
    integ = np.zeros_like(p)
    kp = np.asarray(inner.vel_kp, dtype=float)
    ki = np.asarray(inner.vel_ki, dtype=float)
    h = dt / substeps
    att = -np.expm1(-inner.attitude_bandwidth * h / lag_scale)
    law = flown.law
    flown.reset(p - offsets)
    sq = np.empty(n_steps + 1)  # max_i |xi_i|^2; the square root is taken once at the end
    limited = 0  # law periods with a command at the speed limit
    for k in range(n_steps + 1):
        pb = p - offsets
        xi = pb - p0[k]
        sq[k] = np.einsum("ij,ij->i", xi, xi).max()
        if k == n_steps:
            break
        u = flown.command(t[k], dt, law, pb, p0[k], v, v0[k])
        wake = 0.0
        if downwash is not None:  # hovering thrusts of like vehicles: the force per unit mass
            wake = -downwash.forces(np.vstack([p0[k], p]), np.full(len(p) + 1, gravity))[1:, 2]
        sh = np.hypot(u[:, 0], u[:, 1])
        limited += sh.max() >= SPEED_LIMITED_AT * speed_max
        u[:, :2] *= (speed_max / np.maximum(sh, speed_max))[:, None]
        np.clip(u[:, 2], -vspeed_max, vspeed_max, out=u[:, 2])
        for _ in range(substeps):
            err = u - v
            want = kp * err + integ + a0[k]
            ah = np.hypot(want[:, 0], want[:, 1])
            hit = ah > accel_max
            want[:, :2] *= (accel_max / np.maximum(ah, accel_max))[:, None]
            np.clip(want[:, 2], -accel_max, accel_max, out=want[:, 2])
            freeze = hit[:, None] & (err * want > 0)
            freeze[:, 2] = False
            integ += np.where(freeze, 0.0, ki * err * h)
            acc += att * (want - acc)
            v += h * acc
            v[:, 2] -= h * wake
            p += h * v
    if stats is not None:
        stats["speed_limited"] = limited * dt
    err = np.sqrt(sq)  # sqrt is monotone and correctly rounded: sqrt of the max = max of the sqrts
    above = np.flatnonzero(err > settle_tol)
    if above.size == 0:
        return 0.0
    return float(t[above[-1] + 1]) if above[-1] + 1 <= n_steps else float("inf")


# --------------------------------------------------------------------------- the verdict
#: The feasibility verdict asks the preview's settling time to beat T_p by this factor:
#: feasible iff (1 + FEASIBILITY_MARGIN) * predicted_settling <= T_p. The preview's
#: error against the simulated settling time is within this margin over the envelope
#: sweep (README, "Prescribed time on the vehicles").
FEASIBILITY_MARGIN = 0.2
#: The margins of the paced realisation (its preview flies the same plan as the vehicles):
#: PACED_MARGIN where the previewed commands stay inside the speed set, PACED_MARGIN_LIMITED
#: where they ride its limit for longer than SPEED_LIMITED_TIME (the vehicles then fly at the
#: edge of their envelope, where the large tilt reversals that the point-mass preview leaves
#: out make them overshoot). Set on 1000 starts of a tuning seed (2) at T_p = 4 s and 300 at
#: 5 s as the smallest margins, rounded up to 0.01, above every start's ratio of flown to
#: previewed (slow bracket) settling time: at most 1.221 where the commands stayed inside the
#: speed set, 1.325 where they rode its limit (297 of the 998 flights at 4 s that made no
#: contact, 29 of 300 at 5 s). The first 300 starts alone gave 1.127 and 1.184: the ratio's
#: tail is long (an overshoot the preview does not see), so the margins come from the larger
#: set; validated on the envelope sweep's seed (README, "Paced references").
PACED_MARGIN = 0.23
PACED_MARGIN_LIMITED = 0.33
#: A command is at the speed limit from this share of it on [-].
SPEED_LIMITED_AT = 0.98
#: ... and a preview rides the limit when its commands are there for longer than this [s]:
#: 5 % of the 7 s tuning previews.
SPEED_LIMITED_TIME = 0.35
#: The slow bracket of the preview: the attitude loop's lag times this factor. A
#: first-order lag at the loop's -3 dB bandwidth leaves out the phase of the rotor lag
#: and the sample hold; the verdict must hold for the slower reduction too.
SLOW_LAG = 2.0
#: The brackets of the preview: the attitude lag's scale in each.
BRACKETS = (1.0, SLOW_LAG)
#: The share of the settling tolerance a sensor's formation-error floor may take
#: (``sensing_floor``, added to the flight's own error): what the ideal flights leave of it
#: over the envelope sweep (p99 of the max error after T_p = 7 s: 0.063 m of 0.10 m, seed 2),
#: rounded down.
SENSING_SHARE = 0.35


@dataclass(frozen=True)
class VehicleEnvelope:
    """What the verdict and the realisation of a law need to know of the vehicles.

    Attributes
    ----------
    dt : float
        The law's period [s].
    speed_max, vspeed_max : float
        Horizontal and vertical speed limits [m/s] (inf on the kinematic plant).
    accel_max : float or None
        Largest horizontal acceleration g tan(tilt_max) [m/s^2] (None: no vehicle).
    design : InnerLoopDesign or None
        The inner loop (None: the command is the velocity itself).
    downwash : DownwashModel or None
        The wake the vehicles fly in (None: no downwash), for the filter's vertical spacing.
    gravity : float
        The model's g [m/s^2].
    """

    dt: float
    speed_max: float
    vspeed_max: float
    accel_max: float | None
    design: object | None
    downwash: object | None = None
    gravity: float = 9.81

    @classmethod
    def of(cls, plant) -> "VehicleEnvelope":
        """The envelope of ``plant``'s vehicles, from its ``vehicle_limits`` (the Plant protocol).

        Without vehicles (``vehicle_limits`` None): no speed limit (inf) and no tilt
        (``accel_max`` None).
        """
        limits = plant.vehicle_limits
        if limits is None:
            return cls(plant.dt, math.inf, math.inf, None, plant.design)
        wake, params = getattr(plant, "downwash", None), getattr(plant, "params", None)
        return cls(plant.dt, limits.speed_max, limits.vspeed_max, limits.accel_max, plant.design, wake,
                   9.81 if params is None else float(params.gravity))

    @property
    def inner_bandwidth(self) -> float | None:
        """The velocity loop's -3 dB bandwidth [rad/s] (None without an inner loop)."""
        return None if self.design is None else float(self.design.loops["vel_xy"].bandwidth)


def flown_for(scenario, spec, envelope: VehicleEnvelope, *, tp: float | None = None):
    """A fresh :class:`~ptf_mujoco.flight.realise.Flown` for this spec on these vehicles (``tp`` replaces the spec's T_p)."""
    from .realise import build_flown

    if tp is not None and spec.kind == "ptf":
        spec = dataclasses.replace(spec, tp=tp)
    spacing = None
    if spec.safety == "cbf" and spec.safety_vertical_from == "downwash":  # derived from the downwash
        spacing = _downwash_spacing(scenario, spec, envelope)
        if spacing is not None:
            spec = dataclasses.replace(spec, safety_vertical_scale=spacing)
    flown = build_flown(spec, scenario, dt=envelope.dt, inner_bandwidth=envelope.inner_bandwidth,
                        accel_max=envelope.accel_max, downwash=envelope.downwash)
    if spec.safety == "cbf":
        info = flown.flown["safety"]
        info["vertical_scale_from"] = "default" if spacing is None and spec.safety_vertical_from == "downwash" \
            else spec.safety_vertical_from
        if spacing is not None:
            info["vertical_spacing"] = spacing.spacing
    return flown


def _downwash_spacing(scenario, spec, envelope: VehicleEnvelope):
    """The filter's vertical spacing from the wake these vehicles fly in (None without one)."""
    if envelope.downwash is None or envelope.design is None:
        return None
    from ptf_controllers.safety import HULL_DISC_RADIUS, HULL_HALF_HEIGHT, VerticalSpacing
    from ptf_mujoco.vehicle.downwash import SCALE_MAX, filter_spacing

    # the tracking law's slope where the law flies on reference states (realise's rule); the
    # velocity loop alone otherwise
    k = 0.0
    if spec.realisation in ("reference", "paced"):
        k = envelope.inner_bandwidth / spec.separation if spec.track_gain is None else spec.track_gain
    tilt = math.atan(envelope.accel_max / envelope.gravity)  # accel_max = g tan(tilt_max)
    dz = filter_spacing(envelope.downwash, envelope.design, gravity=envelope.gravity, track_gain=k, tilt=tilt,
                        disc_radius=HULL_DISC_RADIUS, half_height=HULL_HALF_HEIGHT)
    return VerticalSpacing(dz, scale_max=SCALE_MAX, source="downwash")


#: What the verdict says of a run without the filter.
NO_FILTER = "safety = 'none': nothing keeps the vehicles apart"


def filter_problem(scenario, spec, envelope: VehicleEnvelope) -> str | None:
    """Why the collision filter of ``spec`` cannot vouch for a flight without contacts (None: it can).

    The verdict's preview has no contacts, so only the filter keeps the vehicles apart, and
    the envelope sweep validated it at the inner loop's rules: at most the barrier rate the
    velocity lag tolerates (``ptf_controllers.safety.recommended_kappa``; twice that rate
    collided in 6-7 of 100 envelope starts), at least the recommended distance, and a
    vertical scale no larger than the scenario's own default (derived from the downwash, or
    2 without it). A scenario's values beyond those fly, but the verdict does not vouch for them.
    """
    if spec.safety != "cbf":
        return NO_FILTER
    flown = flown_for(scenario, spec, envelope)
    filt, info = flown.safety, flown.flown["safety"]
    rec = getattr(filt, "recommended", None)
    if rec is None:
        return None
    if info["kappa"] > rec["kappa"] * (1.0 + 1e-12):
        return (f"safety_kappa = {info['kappa']:.4g} 1/s is above the {rec['kappa']:.4g} 1/s that the inner loop's "
                "lag tolerates: the filter may brake too late to keep the vehicles apart")
    if info["distance"] < rec["distance"] * (1.0 - 1e-12):
        return (f"safety_distance = {info['distance']:.4g} m is below the {rec['distance']:.4g} m that the hulls and "
                "the inner loop's lag need")
    if info.get("vertical_scale_from") == "scenario":
        spacing = _downwash_spacing(scenario, spec, envelope)
        default = spacing.scale(info["distance"]) if spacing is not None else VERTICAL_SCALE_DEFAULT
        if info["vertical_scale"] > default * (1.0 + 1e-12):
            return (f"safety_vertical_scale = {info['vertical_scale']:.4g} lets vehicles pass closer vertically "
                    f"({info['distance'] / info['vertical_scale']:.3g} m) than the {info['distance'] / default:.3g} m "
                    "of the scenario's default")
    return None


class Preview:
    """The preview of one spec from one start, for any T_p: the settling time of each bracket.

    With the compiled backend and a law on reference states that the compiled reference
    layer covers, every bracket flies in one call of
    :func:`ptf_mujoco.flight.preview_kernel.preview_brackets`, which stops once all brackets are
    settled and the filter passes the commands through; otherwise each bracket is a
    full-horizon :func:`predict_settling` in numpy (the reference).
    """

    def __init__(self, scenario, spec, envelope: VehicleEnvelope, horizon: float):
        self.scenario, self.spec, self.envelope, self.horizon = scenario, spec, envelope, horizon
        self.accel = envelope.accel_max
        self.dt = envelope.dt
        self.n_steps = int(round(horizon / self.dt))
        self._tables = None
        self.speed_limited = None  # how long the last numpy preview's commands rode the speed limit [s]
        self.backend = "numpy"  # of the last call
        self.periods = self.n_steps + 1  # law periods the last call previewed (per bracket)

    def path(self, t):
        return self.scenario.leader_position + self.scenario.leader_velocity.integral(t)

    def settling(self, tp: float | None) -> tuple[float, ...]:
        """Predicted settling time [s] of each bracket of :data:`BRACKETS` for this T_p."""
        flown = flown_for(self.scenario, self.spec, self.envelope, tp=tp)
        compiled = _compiled_spec(flown)
        if compiled is None:
            self.backend, self.periods = "numpy", self.n_steps + 1
            return tuple(self._numpy(flown if i == 0 else flown_for(self.scenario, self.spec, self.envelope, tp=tp), s)
                         for i, s in enumerate(BRACKETS))
        self.backend = "numba"
        return self._compiled(flown, compiled)

    def _numpy(self, flown, lag_scale: float) -> float:
        sc, env = self.scenario, self.envelope
        stats: dict = {}
        out = predict_settling(
            flown, offsets=sc.offsets, follower_positions=sc.follower_positions, leader_path=self.path,
            leader_velocity=sc.leader_velocity, speed_max=env.speed_max, vspeed_max=env.vspeed_max,
            accel_max=self.accel, inner=self.envelope.design, settle_tol=sc.settle_tol, horizon=self.horizon,
            dt=self.dt, lag_scale=lag_scale, downwash=env.downwash, gravity=env.gravity, stats=stats,
        )
        if lag_scale == BRACKETS[0]:
            self.speed_limited = stats["speed_limited"]
        return out

    def margin(self) -> float:
        """The verdict's margin for the last preview: FEASIBILITY_MARGIN, or on paced references
        PACED_MARGIN (PACED_MARGIN_LIMITED where its commands rode the speed limit)."""
        if self.spec.realisation != "paced" or self.speed_limited is None:
            return FEASIBILITY_MARGIN
        return PACED_MARGIN_LIMITED if self.speed_limited > SPEED_LIMITED_TIME else PACED_MARGIN

    def _compiled(self, flown, compiled) -> tuple[float, ...]:
        from .preview_kernel import QUIET_FRACTION, preview_brackets, quiet_window

        sc, env, inner = self.scenario, self.envelope, self.envelope.design
        if self._tables is None:
            t = np.arange(self.n_steps + 1) * self.dt
            self._tables = (np.ascontiguousarray(self.path(t), dtype=float),
                            np.ascontiguousarray(sc.leader_velocity(t), dtype=float))
        p0, v0 = self._tables
        kind, lp, cfg, rate = compiled
        tracker = flown.tracker
        h = self.dt  # one envelope step per law period, as predict_settling's default
        att = np.array([-np.expm1(-inner.attitude_bandwidth * h / s) for s in BRACKETS])
        window = quiet_window(tracker.track_gain, rate)
        quiet_steps = int(math.ceil(window / self.dt)) if math.isfinite(window) else self.n_steps + 2
        topo = flown.law.topology
        settle = np.empty(len(BRACKETS))
        self.periods = preview_brackets(
            kind, np.ascontiguousarray(topo.H, dtype=float), np.ascontiguousarray(topo.leader_links, dtype=float),
            lp, tracker.h_max, tracker.track_gain, tracker.brake_accel,
            -1.0 if tracker.leader_bandwidth is None else tracker.leader_bandwidth,
            cfg is not None, np.zeros(1) if cfg is None else cfg,
            np.ascontiguousarray(sc.follower_positions, dtype=float), np.ascontiguousarray(sc.offsets, dtype=float),
            p0, v0, self.dt, env.speed_max, env.vspeed_max, self.accel,
            np.asarray(inner.vel_kp, dtype=float), np.asarray(inner.vel_ki, dtype=float), att, 1,
            sc.settle_tol, QUIET_FRACTION * sc.settle_tol, quiet_steps, settle, _wake_coefficients(env),
        )
        return tuple(float(s) for s in settle)


def _wake_coefficients(envelope: VehicleEnvelope) -> np.ndarray:
    """The preview kernel's wake constants: spread, origin [m], span radius [m] (0: none), g [m/s^2]."""
    if envelope.downwash is None:
        return np.zeros(4)
    return np.array([*envelope.downwash.coefficients, envelope.gravity], dtype=float)


def _compiled_spec(flown):
    """(kind, lp, cfg, reference rate) for the compiled preview, or None where only numpy previews ``flown``.

    The compiled preview covers what the flight compiles (``Flown.kernel``: the
    reference realisation of every law with a reference kernel, with or without the
    filter); not a user law, nor the direct realisation.
    """
    if flown.kernel is None:
        return None
    kind, lp, cfg = flown.kernel
    slope0 = float(np.max(flown.law.slope(np.zeros((1, 1)))))
    return kind, lp, cfg, slope0 * flown.law.topology.slowest_mode


def feasibility_report(scenario, spec, envelope: VehicleEnvelope, tp: float | None, *,
                       min_feasible_tp: bool = True) -> dict:
    """Can these vehicles (``envelope``: :meth:`VehicleEnvelope.of` the plant) reach the formation by T_p
    from these initial states?

    Two conditions, both checked before the vehicles fly:

    - ``reach_time``: the earliest time every follower can physically be at its moving
      slot within the speed and tilt envelope (necessary, whatever the law);
    - ``predicted_settling``: the realised law -- the very command object that flies --
      on an envelope-limited model of the vehicles (speed and acceleration limits, the
      inner velocity loop as a first-order lag).

    ``feasible`` is true iff reach_time <= T_p, (1 + ``margin``) times the
    larger of ``predicted_settling`` and ``predicted_settling_slow`` (the preview with
    the attitude lag times SLOW_LAG) is <= T_p, and the collision-avoidance filter is on
    (``collision_avoidance``: the preview cannot foresee contacts). ``margin`` is
    FEASIBILITY_MARGIN, or on paced references PACED_MARGIN, PACED_MARGIN_LIMITED where the
    preview's commands rode the speed limit (``speed_limited``: for how long [s]).
    ``min_feasible_tp``
    is the smallest T_p for which the verdict would say feasible from this start (inf
    when the preview never settles, or without the filter). Where T_p is feasible it
    costs nothing more; where it is not, the ptf gains of the candidate T_p need their
    own preview, flown only with ``min_feasible_tp=True`` (otherwise the entry is None).
    ``preview_backend`` says which preview ran ("numba" or "numpy"). The preview flies
    ideal sensing; with a ``[sensing]`` sensor, ``sensing_floor`` is the formation error
    that estimation alone leaves (:func:`~ptf_mujoco.flight.sensing.formation_error_floor`,
    a 3-sigma bound), and no T_p is feasible where it exceeds ``SENSING_SHARE`` of the
    settling tolerance.
    """
    horizon = max(scenario.duration, tp or 0.0)
    preview = Preview(scenario, spec, envelope, horizon)
    reach = check_feasibility(
        tp=tp if tp is not None else scenario.duration, follower_positions=scenario.follower_positions,
        offsets=scenario.offsets, leader_path=preview.path, speed_max=envelope.speed_max,
        vspeed_max=envelope.vspeed_max, accel_max=envelope.accel_max, horizon=horizon,
    )
    # The preview has no contacts: only the safety filter keeps the flown vehicles apart.
    # Without it two thirds of the envelope's starts end in a collision that the preview
    # cannot foresee, so the verdict does not vouch for such a run at any T_p; nor with a
    # filter set outside what the envelope sweep validated (filter_problem).
    problem = filter_problem(scenario, spec, envelope)
    guarded = problem is None
    brackets = preview.settling(tp)
    periods = preview.periods
    predicted, worst = brackets[0], max(brackets)
    margin, limited = preview.margin(), preview.speed_limited
    factor = 1.0 + margin
    min_tp = max(reach.min_tp, factor * worst) if guarded else math.inf
    if spec.kind == "ptf" and tp is not None and math.isfinite(min_tp) and min_tp > tp:
        # the ptf gains depend on T_p: confirm the candidate with its own preview (a
        # T_p above the requested one only makes the gains smaller, so this is only
        # needed where the requested T_p is infeasible)
        if min_feasible_tp:
            slow = max(preview.settling(min_tp))
            min_tp = max(min_tp, (1.0 + preview.margin()) * slow)
        else:
            min_tp = None
    d = reach.to_dict()
    d["reach_time"] = d.pop("min_tp")
    d["predicted_settling"] = predicted
    d["predicted_settling_slow"] = worst
    d["margin"] = margin
    if spec.realisation == "paced" and limited is not None:
        d["speed_limited"] = limited
    d["min_feasible_tp"] = None if min_tp is None else float(min_tp)
    d["collision_avoidance"] = guarded
    if spec.safety == "cbf" and problem is not None:  # (the entry is there only where the filter is off its rules)
        d["collision_avoidance_problem"] = problem
    # the sensor's floor: what estimation alone leaves of the formation error must leave
    # room within the tolerance for the flight (SENSING_SHARE of it), or no T_p holds
    floor = formation_error_floor(scenario)
    sensed = floor <= SENSING_SHARE * scenario.settle_tol
    if floor > 0.0:  # (the entry is there only with a sensor: ideal runs report what they did)
        d["sensing_floor"] = floor
    if not sensed:
        d["min_feasible_tp"] = math.inf
    d["feasible"] = bool(guarded and sensed and tp is not None and reach.min_tp <= tp and factor * worst <= tp)
    d["preview_backend"] = preview.backend
    d["preview_periods"] = periods  # law periods the preview at the requested T_p flew
    return d

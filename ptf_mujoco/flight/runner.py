"""The run loop: a formation law on a plant, sampled into a :class:`RunResult`, and the run's summary.

The loop asks the plant only what the :class:`~ptf_mujoco.plant.kinematic.Plant`
protocol offers: whether a compiled whole run or compiled law periods may fly it, the
vehicles' limits (a verdict before the flight where there are any) and what the
vehicles did (their entries of the summary). Only :func:`make_plant` knows the plant
classes.
"""

from __future__ import annotations

import copy
import math
import os
from collections import deque

import numpy as np

from ptf_controllers.reference import BridgedLinks
from ptf_mujoco.base.errors import SimulationError
from ptf_mujoco.plant.kinematic import KinematicPlant, Plant, command_not_finite
from ptf_mujoco.scenario import ControllerSpec, Scenario

from .feasibility import VehicleEnvelope, feasibility_report, flown_for
from .metrics import (
    compute_metrics,
    formation_error,
    induced_power,
    min_separation,
    power_summary,
)
from .realise import LawError
from .result import RunResult
from .summary import Collision, ControllerRun, LinkDrop, RotorPower, RunSummary, VehicleSummary


class _Measurement:
    """What the followers' law sees: the state through the ``[sensing]`` table's sensor and
    estimators (:class:`~ptf_mujoco.flight.sensing.Localisation`, where the table is not
    ideal), then the ``[faults]`` model: positions with optional noise, everything with latency.

    The faults' latency delays the positions and the velocities a feed-forward option uses
    alike; their noise (``position_noise``) is on positions only. Where the run's periods
    fly compiled (:func:`~ptf_mujoco.flight.flight_kernel.segments_for`), ``sensed`` is the
    compiled localisation of the run (:class:`~ptf_mujoco.flight.sensing_kernel.CompiledLocalisation`),
    whose state the compiled periods share, reading the same pre-drawn random numbers.
    """

    def __init__(self, scenario: Scenario, dt: float):
        f = scenario.faults
        self.noise = f.position_noise
        self.rng = np.random.default_rng(scenario.seed)
        self.delay = int(round(f.latency / dt))
        self.buffer: deque = deque(maxlen=self.delay + 1)
        self.sensed = None
        if not scenario.sensing.is_ideal(dt):
            from .sensing import Localisation

            self.sensed = Localisation(scenario)
        self.active = bool(self.noise or self.delay or self.sensed is not None)

    def __call__(self, t: float, p: np.ndarray, p0: np.ndarray, v: np.ndarray, v0: np.ndarray):
        if self.sensed is not None:
            est_p, est_v = self.sensed(t, np.vstack([p0, p]), np.vstack([v0, v]))
            p, p0, v, v0 = est_p[1:], est_p[0], est_v[1:], est_v[0]
        if self.noise:
            p = p + self.rng.normal(0.0, self.noise, p.shape)
            p0 = p0 + self.rng.normal(0.0, self.noise, p0.shape)
        if not self.delay:
            return p, p0, v, v0
        self.buffer.append((np.array(p), np.array(p0), np.array(v), np.array(v0)))
        return self.buffer[0]  # the oldest: ``delay`` steps ago (the initial state until filled)


class _LawSchedule:
    """The law on the graph in force at time t, and the lost links bridged by prediction.

    A follower that stops hearing a sender (a ``[faults]`` link drop) and hears no one
    else carries on with what it last heard of the sender, predicted forward at its last
    rate (:class:`ptf_controllers.reference.BridgedLinks`; :meth:`Flown.heard` says what
    is heard). A follower that still hears another vehicle drops the lost link and goes
    on with the live ones, whose news is fresh: a prediction's error grows as the square
    of the time since the last message, with the sender's acceleration. The rule is
    local (each follower knows which of its links are live). Where the flown law cannot
    be bridged (a user law), or with ``bridge=False``, every lost link is dropped.
    """

    def __init__(self, law, scenario: Scenario, *, bridge: bool = True):
        self.law = law
        self.drops = scenario.faults.link_drops
        self.topology = scenario.topology
        self.bridge = bool(bridge) and bool(self.drops)
        self._cache: dict = {(): (law, ())}
        self._key: tuple = ()
        self._bridged = None
        self._heard = None  # (states, rates, time) of the vehicles' last broadcast
        self._lost: dict = {}  # lost link (receiver, sender) -> (state, rate, time) heard last before it

    def hear(self, t: float, states: np.ndarray, rates: np.ndarray) -> None:
        """What the vehicles broadcast at time t [s] (:meth:`Flown.heard`): (N + 1, n) each."""
        self._heard = (states, rates, float(t))

    def _links(self, key: tuple) -> tuple:
        """The links (receiver, sender) the active drops ``key`` take out, each once, in order."""
        return tuple(dict.fromkeys((self.drops[i].receiver, self.drops[i].sender) for i in key))

    def _graph(self, key: tuple):
        """(law on the graph without the dropped links, the links to bridge) for active drops ``key``."""
        if key not in self._cache:
            topo = self.topology
            lost = self._links(key)
            for rcv, snd in lost:
                topo = topo.without_link(rcv, snd)
            heard = topo.adjacency.sum(axis=1) + topo.leader_links  # what each follower still hears
            bridged = tuple(ln for ln in lost if self.bridge and heard[ln[0] - 1] == 0)
            a, b = topo.adjacency.copy(), topo.leader_links.copy()
            for rcv, snd in bridged:  # put the bridged links back: BridgedLinks reroutes them
                if snd == 0:
                    b[rcv - 1] = self.topology.leader_links[rcv - 1]
                else:
                    a[rcv - 1, snd - 1] = self.topology.adjacency[rcv - 1, snd - 1]
            if bridged:
                topo = type(topo)(a, b, require_spanning_tree=False)
            law = copy.copy(self.law)
            law.topology = topo
            self._cache[key] = (law, bridged)
        return self._cache[key]

    def at(self, t: float):
        """(law, bridge) in force at t: the law, and the bridged links' predictions (or None)."""
        if not self.drops:
            return self.law, None
        key = tuple(i for i, d in enumerate(self.drops) if d.start <= t < d.end)
        law, bridged = self._graph(key)
        if key != self._key:
            lost = self._links(key)
            for ln in lost:  # what the receiver heard last of each link, from the period it was lost
                if ln not in self._lost and self._heard is not None:
                    states, rates, t_h = self._heard
                    self._lost[ln] = (states[ln[1]].copy(), rates[ln[1]].copy(), t_h)
            for ln in set(self._lost) - set(lost):
                del self._lost[ln]
            self._key = key
            live = [ln for ln in bridged if ln in self._lost]
            old = self._bridged
            if not live:
                self._bridged = None
            elif (old is None or [tuple(x) for x in old.links] != live
                  or not np.array_equal(old.full.adjacency, law.topology.adjacency)
                  or not np.array_equal(old.full.leader_links, law.topology.leader_links)):
                start = np.array([self._lost[ln][0] + (t - self._lost[ln][2]) * self._lost[ln][1] for ln in live])
                rate = np.array([self._lost[ln][1] for ln in live])
                self._bridged = BridgedLinks(live, law.topology, start, rate, t)
            # (the same links on the same graph: the predictions carry on as they were)
        return law, self._bridged

    def report(self, t: np.ndarray | None = None, error: np.ndarray | None = None) -> tuple[LinkDrop, ...]:
        """Each link drop with the followers cut off from the leader while it lasts (if any):
        those the graph without this drop's link and every other drop's that overlaps it in
        time cannot reach (drops that only together cut a follower off each say so).

        With the run's sample times ``t`` (K,) [s] and per-follower errors ``error``
        (K, N) [m]: each follower's worst error during the drop and after it (until the
        next drop starts, or the run ends).
        """
        starts = sorted(d.start for d in self.drops)
        out = []
        for d in self.drops:
            topo = self.topology
            for e in self.drops:  # this drop and those that overlap it
                if e is d or (e.start < d.end and d.start < e.end):
                    topo = topo.without_link(e.receiver, e.sender)
            cut = topo.unreachable
            during = after = ()
            if t is not None:
                later = [s for s in starts if s >= d.end]
                stop = later[0] if later else math.inf
                during = _worst_in(t, error, d.start, d.end)
                after = _worst_in(t, error, d.end, stop)
            out.append(LinkDrop(receiver=d.receiver, sender=d.sender, start=d.start, end=d.end,
                                breaks_spanning_tree=bool(cut), unreachable=tuple(cut),
                                worst_during=during, worst_after=after))
        return tuple(out)


def _worst_in(t: np.ndarray, error: np.ndarray, lo: float, hi: float) -> tuple[float | None, ...]:
    """Each follower's largest error (N,) [m] over the samples with lo <= t < hi (None: no sample)."""
    sel = (t >= lo) & (t < hi)
    if not sel.any():
        return (None,) * error.shape[1]
    return tuple(float(x) for x in error[sel].max(axis=0))


def _first_not_finite(u: np.ndarray) -> int:
    """The first follower (1-based) whose command row is not finite."""
    return int(np.flatnonzero(~np.isfinite(u).all(axis=1))[0]) + 1


def _collision_of(exc: SimulationError) -> Collision | None:
    """The two vehicles and the time of a collision error (None for another failure)."""
    vehicles = getattr(exc, "vehicles", None)
    return Collision(tuple(vehicles), exc.t) if vehicles else None


def _vehicle_summary(plant: Plant, result: RunResult) -> VehicleSummary | None:
    """The vehicles' entries of the summary (None for a plant without vehicles).

    Stores the rotor induced power (K, N + 1) [W] in ``result.extras["rotor_power"]``
    where the samples hold rotor thrusts, and with a downwash model the downwash force
    on each vehicle (K, N + 1, 3) [N] in ``result.extras["downwash"]``.
    """
    report = plant.vehicle_report()
    if report is None:
        return None
    power = None
    thrust = result.extras.get("rotor_thrust")
    if thrust is not None and len(thrust):
        from ptf_mujoco.vehicle.model import AIR_DENSITY

        result.extras["rotor_power"] = watts = induced_power(thrust, report.disc_areas, AIR_DENSITY)  # (K, N+1) [W]
        power = RotorPower.from_dict(power_summary(result.t, watts, report.names, AIR_DENSITY))
        if report.downwash is not None:  # the force the wakes push each vehicle down with, at the samples [N]
            k = len(thrust)
            pos = np.concatenate([result.leader_pos[:k, None], result.follower_pos[:k]], axis=1)
            result.extras["downwash"] = report.downwash.forces(pos, thrust.sum(axis=-1))
    return VehicleSummary(
        min_separation=min_separation(result),  # between centres, at the samples
        min_hull_separation=report.min_hull_separation,  # between hulls (the plant's geometry), every interval
        min_hull_separation_exact=report.min_hull_separation_exact, min_hull_pair=tuple(report.min_hull_pair),
        min_hull_time=report.min_hull_time, saturation_fraction=report.saturation_fraction,
        mujoco_warnings=report.warnings, rotor_power=power)


def _segment_samples(extras: dict, n_samples: int, plant, t_s, lead_s, lead_v, pos_s, vel_s, u_s) -> dict:
    """The run's sample arrays by name, for :mod:`ptf_mujoco.flight.flight_kernel`; the plant's extras created here.

    The extras get the keys, order, shapes and dtypes that storing the plant's
    ``sample_extras`` and ``interval_extras`` would give them.
    """
    for key, val in (*plant.sample_extras().items(), *plant.interval_extras().items()):
        extras[key] = (np.zeros if key == "wind" else np.empty)((n_samples, *np.shape(val)),
                                                                 dtype=np.asarray(val).dtype)
    return {"t": t_s, "lead": lead_s, "lead_v": lead_v, "pos": pos_s, "vel": vel_s, "u": u_s, **extras}


def make_plant(scenario: Scenario) -> Plant:
    """The plant a scenario names (``plant = "kinematic"`` or ``"mujoco"``), built from it.

    The one place that chooses a plant class by the scenario's ``plant``; everything
    after construction goes through the :class:`~ptf_mujoco.plant.kinematic.Plant` protocol.
    """
    if scenario.plant == "kinematic":
        return KinematicPlant(scenario)
    from ptf_mujoco.plant.mujoco_plant import MujocoPlant  # imports mujoco only when needed

    return MujocoPlant(scenario)


def run_controller(scenario: Scenario, spec: ControllerSpec, plant: Plant | None = None, *,
                   before_flight=None, min_feasible_tp: bool = True) -> ControllerRun:
    """Fly one controller on a (reset) plant for the scenario's duration.

    On a plant with vehicles (:attr:`~ptf_mujoco.plant.kinematic.Plant.vehicle_limits`)
    the feasibility verdict is computed before the flight; ``before_flight``, when given,
    is called with (spec, verdict dict) then, so a caller can report an infeasible T_p
    before anything flies. ``min_feasible_tp=False`` leaves the verdict's smallest
    feasible T_p uncomputed (None) where it would need previews of its own
    (:func:`ptf_mujoco.flight.feasibility.feasibility_report`).

    Returns
    -------
    ControllerRun
        The run, with its summary (:attr:`ControllerRun.summary_record`).
    """
    plant = plant if plant is not None else make_plant(scenario)
    if plant.compiled_run:  # compiled where ptf_mujoco.flight.kinematic_kernel covers the law
        from .kinematic_kernel import run_compiled

        if (compiled := run_compiled(scenario, spec, plant)) is not None:
            return compiled
    envelope = VehicleEnvelope.of(plant)
    flown = flown_for(scenario, spec, envelope)
    tp = spec.tp if spec.tp is not None else scenario.tp
    verdict = None
    if plant.vehicle_limits is not None:
        try:
            verdict = feasibility_report(scenario, spec, envelope, tp, min_feasible_tp=min_feasible_tp)
        except LawError as exc:  # a user law that breaks in the preview: no verdict; the flight decides
            verdict = {"feasible": False, "reach_time": None, "predicted_settling": None,
                       "preview_error": str(exc)}
        if before_flight is not None:
            before_flight(spec, verdict)
    plant.configure(smooth_command=flown.setpoint_weight_one)
    plant.reset()
    dt = plant.dt
    law, design = flown.law, flown.design
    measure = _Measurement(scenario, dt)
    laws = _LawSchedule(law, scenario, bridge=flown.bridges)
    n_steps = int(round(scenario.duration / dt))
    stride = int(round(scenario.sample_dt / dt))
    n_samples = n_steps // stride + 1
    N, n = scenario.n_followers, scenario.dimension
    t_s = np.empty(n_samples)
    lead_s = np.empty((n_samples, n))
    lead_v = np.empty((n_samples, n))
    pos_s = np.empty((n_samples, N, n))
    vel_s = np.empty((n_samples, N, n))
    u_s = np.empty((n_samples, N, n))
    sample_extras = plant.sample_extras
    interval_extras = plant.interval_extras
    extras: dict[str, np.ndarray] = {}
    offsets = scenario.offsets
    energy = 0.0
    failure = None
    collision = None
    j = 0

    def store(index: int, values: dict) -> None:
        for key, val in values.items():
            if key not in extras:
                extras[key] = np.empty((n_samples, *np.shape(val)), dtype=np.asarray(val).dtype)
            extras[key][index] = val

    def take_sample(t: float, u: np.ndarray) -> None:
        nonlocal j
        t_s[j] = t
        lead_s[j] = plant.leader_position
        lead_v[j] = plant.leader_velocity
        pos_s[j] = plant.follower_positions
        vel_s[j] = plant.follower_velocity
        u_s[j] = u
        if sample_extras is not None:
            store(j, sample_extras())
        j += 1

    def keep_failed_state(t: float, u: np.ndarray) -> None:
        """A sample of the state that tripped a check at time t, when it is still a number."""
        if j < n_samples and np.isfinite(plant.follower_positions).all() and np.isfinite(plant.leader_position).all():
            take_sample(t, u)
            if interval_extras is not None:
                store(j - 1, interval_extras())

    leader_acc = flown.uses_leader_acceleration
    measured = measure.active
    segments = None
    if plant.compiled_periods and not os.environ.get("PTF_MUJOCO_NO_JIT"):
        from .flight_kernel import segments_for

        segments = segments_for(scenario, flown, plant, stride=stride, leader_acc=leader_acc, n_steps=n_steps,
                                samples=lambda: _segment_samples(extras, n_samples, plant, t_s, lead_s, lead_v,
                                                                 pos_s, vel_s, u_s))
        if segments is not None and segments.localisation is not None:
            measure.sensed = segments.localisation  # one state for the compiled periods and Python's
    k = 0
    while k <= n_steps:
        if segments is not None:
            from .flight_kernel import BOOK, DONE, NOT_FINITE

            if k == 0:
                pm = (measure(0.0, plant.follower_positions, plant.leader_position, plant.follower_velocity,
                              plant.leader_velocity)[0] if measured else plant.follower_positions)
                flown.reset(pm - offsets)  # period 0 localised once: the compiled periods keep its estimates
            j0 = j
            reason, code, k, j, flown_periods = segments.fly(k, j)
            for i in range(flown_periods):  # the run loop's own sum, in its order
                energy += float(np.vdot(u_s[j0 + i], u_s[j0 + i]))
            if reason == DONE:
                break
            if reason == NOT_FINITE:
                failure = command_not_finite(_first_not_finite(u_s[j - 1]), k * dt)
                break
            if reason == BOOK:  # period k - 1 was flown; Python finishes its book-keeping
                try:
                    plant.book(code)
                except SimulationError as exc:
                    failure, collision = str(exc), _collision_of(exc)
                    keep_failed_state(k * dt, u_s[j - 1])
                    break
                continue
            # TABLE: the plan's table ends within period k, which flies below
        t = k * dt
        law_t, bridge = laws.at(t)
        if measured:
            pm, p0m, vm, v0m = measure(t, plant.follower_positions, plant.leader_position,
                                       plant.follower_velocity, plant.leader_velocity)
        else:  # what the followers see is the state itself
            pm, p0m, vm, v0m = (plant.follower_positions, plant.leader_position,
                                plant.follower_velocity, plant.leader_velocity)
        if k == 0 and segments is None:
            flown.reset(pm - offsets)
        try:
            if laws.bridge:  # what the vehicles broadcast, for the receivers of links that drop later
                r_before = None if flown.tracker is None else flown.tracker.r.copy()
                u = flown.command(t, dt, law_t, pm - offsets, p0m, vm, v0m, bridge)
                laws.hear(t + dt, *flown.heard(dt, pm - offsets, p0m, vm, v0m, r_before))
            else:
                u = flown.command(t, dt, law_t, pm - offsets, p0m, vm, v0m)
        except LawError as exc:  # a user law broke the protocol: the run ends here, as failed
            u, failure = np.full((N, n), np.nan), str(exc)
        acc_ff = plant.leader_reference(t)[2] if leader_acc else None  # (3,): the same for every follower
        sampled = k % stride == 0
        if (sampled or failure is not None) and j < n_samples:
            take_sample(t, u)
        if failure is not None:
            if interval_extras is not None:
                store(j - 1, interval_extras())  # no interval follows: what the last step did
            break
        if k == n_steps:
            break
        uu = float(np.vdot(u, u))  # finite iff every entry is (or finite entries overflow it)
        if not math.isfinite(uu) and not np.isfinite(u).all():
            failure = command_not_finite(_first_not_finite(u), t)
            break
        energy += uu
        try:
            if acc_ff is None:
                plant.step(u)
            else:
                plant.step(u, acc_ff)
        except SimulationError as exc:
            failure, collision = str(exc), _collision_of(exc)
        if interval_extras is not None and (sampled or failure is not None):
            store(j - 1, interval_extras())  # what happened over the interval that starts at sample j - 1
        if failure is not None:
            keep_failed_state((k + 1) * dt, u)
            break
        k += 1
    if interval_extras is not None and j >= 2 and failure is None:
        store(j - 1, {key: extras[key][j - 2] for key in interval_extras()})  # no interval after the last sample
    energy *= dt / N
    if sample_extras is None:
        # kinematic plant: the velocity over a step is u + d, known only after the step
        vel_s[:j] = u_s[:j] + scenario.disturbance(t_s[:j])[:, None, :]
    result = RunResult(controller=spec.kind, t=t_s[:j], leader_pos=lead_s[:j], follower_pos=pos_s[:j],
                       offsets=offsets, u=u_s[:j], follower_vel=vel_s[:j], leader_vel=lead_v[:j],
                       extras={k: v[:j] for k, v in extras.items()})
    metrics = compute_metrics(result, settle_tol=scenario.settle_tol, tp=tp, energy=energy)
    record = RunSummary.build(spec, metrics, flown, t_end=float(t_s[j - 1]), failure=failure,
                              collision=collision if failure is not None else None,
                              faults=laws.report(result.t, formation_error(result)) if scenario.faults.any else None,
                              feasibility=verdict,
                              vehicles=_vehicle_summary(plant, result))
    return ControllerRun(spec, result, metrics, design, flown, record)


def run_scenario(scenario: Scenario, plant=None) -> list[ControllerRun]:
    """Every controller of the scenario, each from the same initial state on one plant."""
    plant = plant if plant is not None else make_plant(scenario)
    return [run_controller(scenario, spec, plant) for spec in scenario.controllers]

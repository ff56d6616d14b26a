"""What one controller's run leaves: what was flown, what came out, how well it did.

:class:`RunSummary` is the run's entry of ``summary.json``, typed: built once, by the run
loop (:meth:`RunSummary.build`, called from :func:`ptf_mujoco.flight.runner.run_controller`),
and written by :meth:`RunSummary.to_dict`. The command line, the Python API and the sweep
read its attributes; what they add after the run (a recording) goes through
:meth:`RunSummary.with_recording`, which returns a new summary.

The entry's keys, in the order written::

    controller, label                          the spec
    settling_time ... final_error, detour      Metrics [s, m, m^2/s]
    design, alpha_flown, c_flown               a "ptf" controller's Algorithm 1 (else absent)
    flown                                      the gains and conditions that fly
    status, t_end, reason, collision           how the run ended
    faults                                     the link drops (scenarios with faults only)
    feasibility, feasible                      the verdict before the flight (vehicles only)
    min_separation ... rotor_power             the vehicles' own entries (vehicles only)
    recording, recording_error                 added after the run, where it is recorded
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ptf_controllers.design import PTFDesign
from ptf_mujoco.base.io import json_safe
from ptf_mujoco.scenario import ControllerSpec

from .metrics import Metrics, followers_rotor_energy
from .realise import Flown
from .result import RunResult

#: The run ended normally, or a detected failure stopped it.
STATUSES = ("ok", "failed")


def _finite_or(value, missing: float) -> float | None:
    """A number of summary.json read back: ``missing`` where the file holds null."""
    return missing if value is None else float(value)


@dataclass(frozen=True)
class Collision:
    """The two vehicles that touched and when.

    Attributes
    ----------
    vehicles : tuple of str
        Their names (swarm order).
    t : float
        Time of the contact [s].
    """

    vehicles: tuple[str, ...]
    t: float

    def to_dict(self) -> dict:
        return {"vehicles": list(self.vehicles), "t": self.t}

    @classmethod
    def from_dict(cls, d: Mapping) -> Collision:
        return cls(tuple(d["vehicles"]), float(d["t"]))


@dataclass(frozen=True)
class LinkDrop:
    """One link drop of a scenario's faults, and whether it cut followers off from the leader.

    Attributes
    ----------
    receiver, sender : int
        The link sender -> receiver (followers 1..N, 0 the leader).
    start, end : float
        The interval it is down [s].
    breaks_spanning_tree : bool
        Whether the graph without it has no spanning tree rooted at the leader.
    unreachable : tuple of int
        The followers it cuts off (1-based), empty where none.
    worst_during, worst_after : tuple of float or None
        Each follower's largest formation error |xi_i| [m] over the samples while the
        link is down, and after it (from its end to the next drop's start or the run's
        end); None where no sample falls in the window. Empty before a run.
    """

    receiver: int
    sender: int
    start: float
    end: float
    breaks_spanning_tree: bool
    unreachable: tuple[int, ...]
    worst_during: tuple[float | None, ...] = ()
    worst_after: tuple[float | None, ...] = ()

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["unreachable"] = list(self.unreachable)
        d["worst_during"] = list(self.worst_during)
        d["worst_after"] = list(self.worst_after)
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> LinkDrop:
        def worst(key):
            return tuple(None if x is None else float(x) for x in d.get(key, ()))

        return cls(int(d["receiver"]), int(d["sender"]), float(d["start"]), float(d["end"]),
                   bool(d["breaks_spanning_tree"]), tuple(int(i) for i in d["unreachable"]),
                   worst("worst_during"), worst("worst_after"))


@dataclass(frozen=True)
class RotorPower:
    """The vehicles' rotor induced power over a run (:func:`ptf_mujoco.flight.metrics.power_summary`).

    Attributes
    ----------
    model : str
        How it is computed (momentum theory).
    air_density : float
        [kg/m^3].
    vehicles : tuple of str
        The vehicles' names, the leader first (N + 1).
    mean_W, peak_W : tuple of float
        Mean and peak induced power per vehicle [W].
    energy_J : tuple of float
        Induced energy per vehicle over the samples (trapezoidal) [J].
    """

    model: str
    air_density: float
    vehicles: tuple[str, ...]
    mean_W: tuple[float, ...]
    peak_W: tuple[float, ...]
    energy_J: tuple[float, ...]

    def to_dict(self) -> dict:
        return {"model": self.model, "air_density": self.air_density, "vehicles": list(self.vehicles),
                "mean_W": list(self.mean_W), "peak_W": list(self.peak_W), "energy_J": list(self.energy_J)}

    @classmethod
    def from_dict(cls, d: Mapping) -> RotorPower:
        """From :func:`~ptf_mujoco.flight.metrics.power_summary` or summary.json (its keys exactly)."""
        if set(d) != {f.name for f in dataclasses.fields(cls)}:
            raise ValueError(f"rotor power entries {sorted(d)} are not {[f.name for f in dataclasses.fields(cls)]}")
        return cls(str(d["model"]), float(d["air_density"]), tuple(d["vehicles"]),
                   *(tuple(float(x) for x in d[k]) for k in ("mean_W", "peak_W", "energy_J")))

    @property
    def followers_energy(self) -> float:
        """The followers' mean rotor energy [J] (vehicle 0 is the leader)."""
        return followers_rotor_energy(self.to_dict())


@dataclass(frozen=True)
class VehicleSummary:
    """The entries of a run on vehicles (a plant with a :meth:`~ptf_mujoco.plant.kinematic.Plant.vehicle_report`).

    Attributes
    ----------
    min_separation : float
        Smallest distance between two vehicles' centres at the samples [m].
    min_hull_separation : float or None
        Smallest distance between two collision hulls over every interval [m]; None
        without a finite sample.
    min_hull_separation_exact : bool
        Whether it is the simulator's exact distance (else a lower bound).
    min_hull_pair : tuple of str
        The two vehicles (empty without a finite sample).
    min_hull_time : float or None
        When [s].
    saturation_fraction : float
        Share of the followers' inner steps with a saturated rotor, in [0, 1].
    mujoco_warnings : Mapping of str to int
        MuJoCo's warning counts by name (only those that occurred).
    rotor_power : RotorPower or None
        Induced power per vehicle; None for a run without a sample of the rotor thrusts.
    """

    min_separation: float
    min_hull_separation: float | None
    min_hull_separation_exact: bool
    min_hull_pair: tuple[str, ...]
    min_hull_time: float | None
    saturation_fraction: float
    mujoco_warnings: Mapping[str, int]
    rotor_power: RotorPower | None = None

    def entries(self) -> dict:
        """The summary's entries, in their order, as Python values."""
        d = {"min_separation": self.min_separation, "min_hull_separation": self.min_hull_separation,
             "min_hull_separation_exact": self.min_hull_separation_exact, "min_hull_pair": list(self.min_hull_pair),
             "min_hull_time": self.min_hull_time, "saturation_fraction": self.saturation_fraction,
             "mujoco_warnings": dict(self.mujoco_warnings)}
        if self.rotor_power is not None:
            d["rotor_power"] = self.rotor_power.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: Mapping) -> VehicleSummary:
        """From a summary.json entry (the keys above; the others are ignored)."""
        hull = d["min_hull_separation"]
        power = d.get("rotor_power")
        return cls(_finite_or(d["min_separation"], math.inf), None if hull is None else float(hull),
                   bool(d["min_hull_separation_exact"]), tuple(d["min_hull_pair"]),
                   None if d["min_hull_time"] is None else float(d["min_hull_time"]),
                   float(d["saturation_fraction"]), dict(d["mujoco_warnings"]),
                   None if power is None else RotorPower.from_dict(power))


@dataclass(frozen=True)
class Recording:
    """The run's recording, as the caller that recorded it reports it.

    Attributes
    ----------
    path : str or None
        The ``.rrd`` written; None where none was (not asked for, or it failed).
    error : str or None
        Why it was not written (``"Type: message"``); None where nothing failed.
    """

    path: str | None = None
    error: str | None = None


@dataclass(frozen=True)
class RunSummary:
    """One controller's entry of summary.json, typed.

    Built by :meth:`build` (the run loop); :meth:`to_dict` gives the entry, JSON-safe
    (inf and nan as None). Mapping fields hold what their own modules produce and are
    written as they are: ``flown`` (:attr:`ptf_mujoco.flight.realise.Flown.flown`),
    ``feasibility`` (:func:`ptf_mujoco.flight.feasibility.feasibility_report`).

    Attributes
    ----------
    controller, label : str
        The spec's kind and label.
    metrics : Metrics
        Settling time [s], settle_tol [m], tp [s], errors after T_p [m], energy [m^2/s],
        final error [m], detour [m].
    design : PTFDesign or None
        Algorithm 1 of a "ptf" controller (None for the other kinds).
    alpha_flown, c_flown : float or None
        The exponent and gain [m/s] flown (written only with ``design``).
    flown : Mapping
        The gains that fly and the conditions that hold for them.
    status : {"ok", "failed"}
        "failed" where a detected failure stopped the run.
    t_end : float
        The last sample's time [s].
    reason : str or None
        Why it failed, one line (None: it did not).
    collision : Collision or None
        The contact that ended it, where one did.
    faults : tuple of LinkDrop or None
        The scenario's link drops, where the scenario has faults (None: it has none).
    feasibility : Mapping or None
        The verdict before the flight (None: the plant has no vehicles).
    vehicles : VehicleSummary or None
        The vehicles' entries (None: the plant has no vehicles).
    recording : Recording or None
        The run's recording, where the caller recorded it or chose not to (None: no
        recording entry at all).
    """

    controller: str
    label: str
    metrics: Metrics
    design: PTFDesign | None
    alpha_flown: float | None
    c_flown: float | None
    flown: Mapping[str, Any]
    status: str
    t_end: float
    reason: str | None = None
    collision: Collision | None = None
    faults: tuple[LinkDrop, ...] | None = None
    feasibility: Mapping[str, Any] | None = None
    vehicles: VehicleSummary | None = None
    recording: Recording | None = None

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status {self.status!r} is not one of {STATUSES}")
        if (self.status == "failed") != (self.reason is not None):
            raise ValueError(f"status {self.status!r} with reason {self.reason!r}: a failed run has a reason, "
                             "an ok run none")

    @classmethod
    def build(cls, spec: ControllerSpec, metrics: Metrics, flown: Flown, *, t_end: float,
              failure: str | None = None, collision: Collision | None = None,
              faults: tuple[LinkDrop, ...] | None = None, feasibility: Mapping | None = None,
              vehicles: VehicleSummary | None = None) -> RunSummary:
        """The summary of a run: the spec and what the run loop found.

        Parameters
        ----------
        spec : ControllerSpec
            The controller flown.
        metrics : Metrics
            Its metrics.
        flown : Flown
            How it flew (its design, gains and conditions).
        t_end : float
            The last sample's time [s].
        failure : str, optional
            Why a detected failure stopped the run (None: it ran to the end).
        collision, faults, feasibility, vehicles : optional
            As the attributes of the same names.
        """
        return cls(controller=spec.kind, label=spec.label, metrics=metrics, design=flown.design,
                   alpha_flown=flown.alpha, c_flown=flown.c, flown=flown.flown,
                   status="ok" if failure is None else "failed", t_end=float(t_end), reason=failure,
                   collision=collision, faults=faults, feasibility=feasibility, vehicles=vehicles)

    # ------------------------------------------------------------------- reading
    @property
    def ok(self) -> bool:
        """Whether the run ended normally."""
        return self.status == "ok"

    @property
    def feasible(self) -> bool | None:
        """The verdict before the flight (None: no verdict, the plant has no vehicles)."""
        return None if self.feasibility is None else bool(self.feasibility["feasible"])

    def with_recording(self, path: str | None, error: str | None = None) -> RunSummary:
        """The same summary with its recording entry.

        Parameters
        ----------
        path : str or None
            The ``.rrd`` written, or None (not written, or not asked for).
        error : str, optional
            Why it could not be written.
        """
        return dataclasses.replace(self, recording=Recording(path, error))

    # ------------------------------------------------------------------- writing
    def outcome(self) -> dict:
        """The entries after ``flown`` and before the recording, in their order, as Python values (inf stays inf)."""
        d: dict = {"status": self.status, "t_end": self.t_end}
        if self.reason is not None:
            d["reason"] = self.reason
            if self.collision is not None:
                d["collision"] = self.collision.to_dict()
        if self.faults is not None:
            d["faults"] = {"link_drops": [f.to_dict() for f in self.faults]}
        if self.feasibility is not None:
            d["feasibility"] = self.feasibility
            d["feasible"] = self.feasibility["feasible"]
        if self.vehicles is not None:
            d.update(self.vehicles.entries())
        return d

    def entries(self) -> dict:
        """The whole entry, in its order, as Python values (inf and nan as they are)."""
        d = {"controller": self.controller, "label": self.label, **self.metrics.to_dict()}
        if self.design is not None:
            d["design"] = self.design.to_dict()  # Algorithm 1: what the paper guarantees for integrators
            d["alpha_flown"] = self.alpha_flown
            d["c_flown"] = self.c_flown
        d["flown"] = self.flown  # the gains that fly and the conditions that hold for them
        d.update(self.outcome())
        if self.recording is not None:
            d["recording"] = self.recording.path
            if self.recording.error is not None:
                d["recording_error"] = self.recording.error
        return d

    def to_dict(self) -> dict:
        """The run's entry of summary.json: JSON-safe (inf and nan as None, numpy as Python; new containers)."""
        return json_safe(self.entries())

    @classmethod
    def from_dict(cls, d: Mapping) -> RunSummary:
        """Read an entry of summary.json back.

        JSON holds null for a number that was not finite: a settling time never reached
        comes back inf, an error after T_p or an energy nan. ``flown`` and
        ``feasibility`` come back as they were written. An entry written before the
        detour was measured (no ``detour`` key) comes back with a nan detour.
        """
        metrics = Metrics(settling_time=_finite_or(d["settling_time"], math.inf), settle_tol=float(d["settle_tol"]),
                          tp=None if d["tp"] is None else float(d["tp"]),
                          max_error_after_tp=_finite_or(d["max_error_after_tp"], math.nan),
                          rms_error_after_tp=_finite_or(d["rms_error_after_tp"], math.nan),
                          energy=_finite_or(d["energy"], math.nan), final_error=_finite_or(d["final_error"], math.nan),
                          detour=_finite_or(d.get("detour"), math.nan))
        design = None
        if d.get("design") is not None:
            fields = {("lambda_" if k == "lambda" else k): v for k, v in d["design"].items()}
            fields["alpha"] = tuple(fields["alpha"])
            design = PTFDesign(**{k: _finite_or(v, math.inf) if k != "alpha" else v for k, v in fields.items()})
        rec = None
        if "recording" in d:
            rec = Recording(d["recording"], d.get("recording_error"))
        faults = d.get("faults")
        return cls(controller=d["controller"], label=d["label"], metrics=metrics, design=design,
                   alpha_flown=d.get("alpha_flown"), c_flown=d.get("c_flown"), flown=d["flown"],
                   status=d["status"], t_end=float(d["t_end"]), reason=d.get("reason"),
                   collision=None if d.get("collision") is None else Collision.from_dict(d["collision"]),
                   faults=None if faults is None else tuple(LinkDrop.from_dict(x) for x in faults["link_drops"]),
                   feasibility=d.get("feasibility"),
                   vehicles=VehicleSummary.from_dict(d) if "min_separation" in d else None, recording=rec)


@dataclass
class ControllerRun:
    """One controller's run: what was flown, what came out, how well it did.

    ``summary_record`` is the run's typed summary (:class:`RunSummary`, built by
    :meth:`RunSummary.build` in the run loop and in the compiled kinematic flight).
    """

    spec: ControllerSpec
    result: RunResult
    metrics: Metrics
    design: PTFDesign | None
    flown: Flown
    summary_record: RunSummary

    def __post_init__(self):
        if not isinstance(self.summary_record, RunSummary):
            raise TypeError(f"summary_record: a RunSummary, got {type(self.summary_record).__name__}")

    @property
    def alpha(self) -> float | None:
        """The exponent flown (ptf)."""
        return self.flown.alpha

    @property
    def c(self) -> float | None:
        """The gain flown (ptf) [m/s]."""
        return self.flown.c

    @property
    def ok(self) -> bool:
        """False when the run was stopped by a detected failure (see ``summary_record.reason``)."""
        return self.summary_record.ok

    @property
    def extra(self) -> dict:
        """The summary's entries after ``flown`` (status, t_end, reason, ..., the vehicles'), as Python values.

        A view for readers of the entry by key; :attr:`summary_record` has them typed.
        """
        return self.summary_record.outcome()

    def summary(self) -> dict:
        """The run's entry of summary.json (:meth:`RunSummary.to_dict`)."""
        return self.summary_record.to_dict()

"""The public Python API: load a scenario, fly a controller (built in or your own), read the result.

Everything here is re-exported from :mod:`ptf_mujoco`::

    import ptf_mujoco as ptf

    scenario = ptf.load_scenario("hexagon_case1", duration=8.0)
    result = ptf.fly(scenario)                 # the scenario's first controller
    result.max_error_after_tp, result.status   # the numbers of summary.json

Units are SI throughout: m, s, m/s, N. Arrays index the leader first where they hold
all vehicles ("N + 1"), and followers 1..N as rows 0..N-1 where they hold followers.

The law protocol
----------------
A formation law is any object ``law`` with a ``topology`` attribute (a
:class:`ptf_controllers.graph.Topology`, the graph a_ij, b_i it runs on) that is called as::

    u = law(t, p_bar, p0)

- ``t`` : float, simulated time [s], at every outer-loop period (``rates.outer_dt`` of a
  MuJoCo scenario, 10 ms in the hexagon scenarios; every step ``dt`` on the kinematic
  plant);
- ``p_bar`` : (N, n) ndarray, the formation-corrected *measured* follower positions
  p_i - h_i [m] (h_i the formation offsets), row i for follower i + 1;
- ``p0`` : (n,) ndarray, the measured leader position [m];
- returns ``u`` : (N, n) array_like, the followers' velocity commands [m/s], held over
  the next period.

n is 3 on vehicles. Positions are all a law receives: no velocities, no time
derivatives, no plant state. They are measured: a scenario's ``[faults]`` add
``position_noise`` (Gaussian, per axis) and ``latency`` (the law sees positions that
old). The law gets copies, so it may keep or change them.

Row i of u may use only the rows j of p_bar with a_ij > 0 (the followers that follower
i + 1 receives) and p0 only where b_i > 0: that is the paper's information structure.
The runner cannot check this; a law that reads more is a centralised law.

During a link-drop fault the runner flies a shallow copy of the law whose ``topology``
is the graph without the dropped links, so a law should read ``self.topology`` at each
call rather than keep matrices derived from it.

A law that breaks the protocol ends its run as failed (``status == "failed"``, with a
``reason`` naming the law's label, the problem and the time), never with a traceback:
when it raises, or returns a value of the wrong shape or with NaN or inf.

On vehicles a law's command goes through the same realisation as the built-in laws:

- ``realisation = "direct"`` (default): u is the velocity command;
- ``realisation = "reference"``: the two-layer realisation of
  :mod:`ptf_controllers.reference`; the law then runs on reference states (single
  integrators) and each vehicle tracks its own. It needs a method ``slope(delta)``
  returning an upper bound on |du_i/ddelta_i| per entry [1/s], the same shape as delta;
- ``safety``: the collision-avoidance filter (``"cbf"``, the default on vehicles, or
  ``"none"``) acts on the realised command.

In a scenario file a user law is a controller of ``kind = "python"``::

    [[controllers]]
    kind = "python"
    label = "my_law"
    law = "package.module:ClassOrFactory"   # imported; else looked for beside the file
    params = { k = 1.0 }                    # keyword arguments of the factory
    # tp = 7.0, realisation = "reference", separation, track_gain, brake_fraction, safety

The factory is called as ``ClassOrFactory(topology=<the scenario's Topology>, **params)``
when it takes a ``topology`` argument (or ``**kwargs``), else as
``ClassOrFactory(**params)``, and must return a law with a ``topology`` attribute.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ptf_controllers.design import PTFDesign
from ptf_mujoco.base.errors import ScenarioError
from ptf_mujoco.flight.summary import ControllerRun, RunSummary
from ptf_mujoco.scenario import ControllerSpec, Scenario
from ptf_mujoco.scenario.controllers import vertical_scales
from ptf_mujoco.scenario.tomltable import Table

__all__ = ["FlightResult", "design", "fly", "fly_spec", "load_scenario", "sweep"]

#: Names :func:`load_scenario` accepts as keyword overrides.
OVERRIDES = ("tp", "gamma", "alpha", "seed", "duration")


# --------------------------------------------------------------------------- scenarios
def load_scenario(path_or_name: str | Path, **overrides: Any) -> Scenario:
    """Read and validate a scenario.

    Parameters
    ----------
    path_or_name : str or Path
        A scenario TOML file, or the bare name of a shipped one: ``"hexagon_case1"`` is
        ``ptf_mujoco.SCENARIOS_DIR / "hexagon_case1.toml"``.
    **overrides
        Values that replace the file's:

        - ``tp`` : float, prescribed time T_p [s] of every "ptf" and "python" controller;
        - ``gamma`` or ``alpha`` : float, Algorithm 1's parameter or exponent of every
          "ptf" controller (either replaces both of the file's);
        - ``seed`` : int >= 0, from which all randomness of a run derives;
        - ``duration`` : float, run length [s], a multiple of ``sample_dt``.

    Returns
    -------
    Scenario
        The frozen, validated scenario (:class:`ptf_mujoco.scenario.Scenario`).

    Raises
    ------
    ScenarioError
        One line ``FILE: FIELD: problem (valid: ...)``: a bad file, a bad override value,
        or an unknown override name (the message names the valid ones).
    """
    from ptf_mujoco import scenario as _sc

    path = _sc.resolve_file(path_or_name)
    # The overrides are read like a table of the file: same checks, same messages, the
    # field marked "(override)" (the ranges of tp, gamma and alpha are checked where
    # they land, in the controllers).
    given = Table(str(path), "", overrides, OVERRIDES, what="override")
    present = {k for k in OVERRIDES if overrides.get(k) is not None}
    try:
        design = {k: given.float(k) for k in ("tp", "gamma", "alpha") if k in present}
        if "gamma" in design and "alpha" in design:
            raise given.err("gamma", "give at most one of the overrides gamma and alpha")
        seed = given.int("seed", lo=0) if "seed" in present else None
        duration = given.float("duration", lo=0.0, lo_open=True) if "duration" in present else None
    except ScenarioError as exc:
        raise ScenarioError(exc.file, f"{exc.field} (override)", exc.problem, exc.valid) from None
    try:
        return _sc.load_scenario(path, overrides=design or None, seed=seed, duration=duration)
    except ScenarioError as exc:
        if exc.field == "duration" and duration is not None:  # its range: checked against sample_dt
            raise ScenarioError(exc.file, f"{exc.field} (override)", exc.problem, exc.valid) from None
        raise


def _as_scenario(scenario: Scenario | str | Path) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else load_scenario(scenario)


# --------------------------------------------------------------------------- results
class FlightResult:
    """One controller's flight: the sampled trajectory, and the metrics of summary.json.

    K samples (every ``sample_dt``; a failed run ends with the sample at which it failed),
    N followers. The metric attributes are read from :attr:`record`, the typed form of
    :attr:`summary`, the very entry that ``ptf-mujoco run`` writes to ``summary.json`` for
    this controller (where that holds null for a non-finite number, the attribute has the
    number: inf for a settling time never reached, nan for an error after T_p of a run
    that ended before T_p).

    The entry ends with ``recording`` (the ``.rrd`` written, or None), and
    ``recording_error`` where a recording could not be written.

    Attributes
    ----------
    scenario : Scenario
        What was flown.
    label : str
        The controller's label.
    run : ControllerRun
        The runner's full record (:class:`ptf_mujoco.flight.summary.ControllerRun`).
    record : RunSummary
        The run's summary, typed (:class:`ptf_mujoco.flight.summary.RunSummary`).
    summary : dict
        The run's entry of summary.json (``record.to_dict()``: JSON-safe, inf and nan are None).
    """

    def __init__(self, run: ControllerRun, scenario: Scenario, recording: str | None = None,
                 recording_error: str | None = None):
        self.run = run
        self.scenario = scenario
        self.label = run.spec.label
        self.record: RunSummary = run.summary_record.with_recording(recording, recording_error)
        self.summary: dict = self.record.to_dict()

    def with_recording(self, path: str | None, error: str | None = None) -> FlightResult:
        """The same flight with its recording entry: ``path`` written, or None with ``error``."""
        return FlightResult(self.run, self.scenario, path, error)

    # arrays -------------------------------------------------------------------
    @property
    def t(self) -> np.ndarray:
        """(K,) sample times [s]."""
        return self.run.result.t

    @property
    def positions(self) -> np.ndarray:
        """(K, N + 1, n) vehicle positions [m], the leader first."""
        r = self.run.result
        return np.concatenate([r.leader_pos[:, None, :], r.follower_pos], axis=1)

    @property
    def xi(self) -> np.ndarray:
        """(K, N, n) formation errors xi_i = p_i - h_i - p_0 [m] (true positions, not measured)."""
        return self.run.result.xi

    @property
    def commands(self) -> np.ndarray:
        """(K, N, n) the followers' velocity commands [m/s], held from each sample.

        The realised command (after the reference layer and the safety filter, before
        the vehicles' speed limits); NaN at the sample where a law broke the protocol.
        """
        return self.run.result.u

    @property
    def rotor_thrust(self) -> np.ndarray | None:
        """(K, N + 1, 4) rotor thrusts [N], the leader first; None on the kinematic plant."""
        return self.run.result.extras.get("rotor_thrust")

    @property
    def rotor_power(self) -> np.ndarray | None:
        """(K, N + 1) rotor induced power [W] per vehicle (momentum theory, the summary's
        ``rotor_power``), the leader first; None on the kinematic plant."""
        return self.run.result.extras.get("rotor_power")

    # metrics ------------------------------------------------------------------
    @property
    def settling_time(self) -> float:
        """First time after which max_i |xi_i| stays <= settle_tol [s]; inf if never."""
        return self.record.metrics.settling_time

    @property
    def max_error_after_tp(self) -> float:
        """max over [T_p, end] of max_i |xi_i| [m]; nan if the run ended before T_p."""
        return self.record.metrics.max_error_after_tp

    @property
    def rms_error_after_tp(self) -> float:
        """RMS over [T_p, end] and followers of |xi_i| [m]; nan if the run ended before T_p."""
        return self.record.metrics.rms_error_after_tp

    @property
    def energy(self) -> float:
        """(1/N) sum_i of the integral of |u_i|^2 dt [m^2/s]."""
        return self.record.metrics.energy

    @property
    def min_separation(self) -> float | None:
        """Smallest centre distance between two vehicles at the samples [m]; None on the kinematic plant."""
        v = self.record.vehicles
        return None if v is None else v.min_separation

    @property
    def min_hull_separation(self) -> float | None:
        """Smallest distance between two vehicles' collision hulls [m] (MuJoCo only, else None)."""
        v = self.record.vehicles
        return None if v is None else v.min_hull_separation

    @property
    def feasible(self) -> bool | None:
        """The feasibility verdict computed before the flight (MuJoCo only, else None)."""
        return self.record.feasible

    @property
    def status(self) -> str:
        """``"ok"``, or ``"failed"`` when a detected failure stopped the run (see :attr:`reason`)."""
        return self.record.status

    @property
    def reason(self) -> str | None:
        """Why the run failed, one line; None when it did not."""
        return self.record.reason

    @property
    def tp(self) -> float | None:
        """The T_p the errors after T_p are judged from [s] (the controller's, else the scenario's)."""
        return self.record.metrics.tp

    @property
    def settle_tol(self) -> float:
        """The settling tolerance on max_i |xi_i| [m] (the scenario's ``settle_tol``)."""
        return self.record.metrics.settle_tol

    # outputs ------------------------------------------------------------------
    def to_rerun(self, path: str | Path) -> Path:
        """Write the flight to a rerun recording (``.rrd``), as ``ptf-mujoco run`` does.

        Parameters
        ----------
        path : str or Path
            Destination file; its folder must exist.

        Returns
        -------
        Path
            The file written.
        """
        from ptf_mujoco.record.rrd import record_run

        sc = self.scenario
        return record_run(self.run.result, Path(path), edges=sc.topology.edges(), slot_offsets=sc.offsets,
                          recording_id=f"{sc.name}/{self.label}", tp=self.tp, settle_tol=self.settle_tol,
                          geometry_stride=max(1, round(0.01 / sc.sample_dt)))

    def plot(self, path: str | Path | None = None) -> Path:
        """Draw the flight to a one-page PNG (:func:`ptf_mujoco.record.plot.plot_run`).

        Needs matplotlib, the ``plot`` extra (``pip install ptf-mujoco[plot]``).

        Parameters
        ----------
        path : str or Path, optional
            Destination ``.png``; default ``<scenario name>_<label>.png`` in the current folder.

        Returns
        -------
        Path
            The file written.
        """
        from ptf_mujoco.record.plot import plot_run

        sc = self.scenario
        dest = Path(path) if path is not None else Path(f"{sc.name}_{self.label}.png")
        status = "" if self.status == "ok" else " - failed"
        return plot_run(self.run.result, dest, title=f"{sc.name} ({self.label}){status}", tp=self.tp,
                        settle_tol=sc.settle_tol)

    def __repr__(self) -> str:
        return (f"FlightResult({self.scenario.name}/{self.label}: status={self.status}, "
                f"settling_time={self.settling_time:.4g} s, max_error_after_tp={self.max_error_after_tp:.4g} m)")


# --------------------------------------------------------------------------- flying
def _label_of(law: Any) -> str:
    import re

    name = getattr(law, "label", None) or getattr(law, "name", None) or type(law).__name__
    label = re.sub(r"[^A-Za-z0-9_.-]", "_", str(name))
    return label or "law"


def _spec_for(scenario: Scenario, controller: Any, realisation: str | None) -> ControllerSpec:
    from ptf_controllers.graph import Topology

    specs = scenario.controllers
    labels = ", ".join(repr(s.label) for s in specs)
    if realisation is not None and not (callable(controller) and not isinstance(controller, (str, ControllerSpec))):
        raise ScenarioError(scenario.path, "realisation", "is an option of a law object; a scenario's controller "
                            "has its own")
    if controller is None:
        return specs[0]
    if isinstance(controller, ControllerSpec):
        return controller
    if isinstance(controller, bool):
        raise ScenarioError(scenario.path, "controller", f"{controller!r} is not a controller",
                            f"a label ({labels}), an index, or a law object")
    if isinstance(controller, int):
        if not -len(specs) <= controller < len(specs):
            raise ScenarioError(scenario.path, "controller", f"index {controller} is out of range",
                                f"0 to {len(specs) - 1}")
        return specs[controller]
    if isinstance(controller, str):
        for s in specs:
            if s.label == controller:
                return s
        raise ScenarioError(scenario.path, "controller", f"no controller labelled {controller!r}", labels)
    if not callable(controller):
        raise ScenarioError(scenario.path, "controller", f"a {type(controller).__name__} is not a controller",
                            f"a label ({labels}), an index, or a law object u = law(t, p_bar, p0)")
    label = _label_of(controller)
    topo = getattr(controller, "topology", None)
    if not isinstance(topo, Topology):
        raise ScenarioError(scenario.path, "controller", f"law {label!r} has no 'topology' attribute (a "
                            "ptf_controllers.graph.Topology)", "a law object with law.topology = scenario.topology")
    if topo.n_followers != scenario.n_followers:
        raise ScenarioError(scenario.path, "controller", f"law {label!r} runs on a graph of {topo.n_followers} "
                            f"followers, the scenario has {scenario.n_followers}")
    real = "direct" if realisation is None else realisation
    if real not in ("direct", "reference"):
        raise ScenarioError(scenario.path, "realisation", f"{real!r} is not allowed", "direct, reference")
    if real == "reference" and not callable(getattr(controller, "slope", None)):
        raise ScenarioError(scenario.path, "realisation", f"'reference' needs law {label!r} to have a method "
                            "slope(delta) (a bound on |du_i/ddelta_i| [1/s])", "direct")
    separation = 3.0
    if real == "reference":  # track as the scenario's own reference realisation does, where it has one
        ref = next((s for s in specs if s.realisation == "reference"), None)
        separation = ref.separation if ref is not None else separation
    spec = ControllerSpec("python", label, law_object=controller, realisation=real, separation=separation,
                          safety="cbf" if scenario.plant == "mujoco" else "none", safety_vertical_scale=None)
    # the filter's vertical scale as the scenario's own controllers get it (derived from the downwash)
    return vertical_scales((spec,), scenario.mujoco is not None and scenario.mujoco.downwash)[0]


def fly(scenario: Scenario | str | Path, controller: str | int | Callable | None = None, *,
        record: str | Path | None = None, seed: int | None = None,
        realisation: str | None = None) -> FlightResult:
    """Fly one controller of a scenario and return its result.

    Parameters
    ----------
    scenario : Scenario, str or Path
        A scenario from :func:`load_scenario`, or what :func:`load_scenario` takes
        (a file, or the name of a shipped scenario).
    controller : str, int, law object or None, optional
        Which controller flies: its ``label``, its index in ``[[controllers]]``, None for
        the first; or a law object following the law protocol (see :mod:`ptf_mujoco.api`):
        ``u = law(t, p_bar, p0)`` with t [s], p_bar (N, 3) measured follower positions
        minus their formation offsets [m], p0 (3,) measured leader position [m],
        returning u (N, 3) [m/s], called every outer-loop period; it must have a
        ``topology`` attribute (the scenario's :class:`ptf_controllers.graph.Topology`). A law
        object flies as a copy (its own state is not changed), with the plant's default
        safety filter (``"cbf"`` on vehicles), and is judged from the scenario's T_p.
    record : str or Path, optional
        Write a rerun recording (``.rrd``) of the flight here (its folder must exist).
        A recording that cannot be written leaves the result standing, with
        ``summary["recording_error"]`` and a warning, as ``ptf-mujoco run`` does.
    seed : int, optional
        Replace the scenario's seed (all randomness of a run derives from it).
    realisation : {"direct", "reference"}, optional
        For a law object only: fly its output as the command (default), or through the
        two-layer realisation (needs ``law.slope``), tracking as the scenario's own
        reference controller does.

    Returns
    -------
    FlightResult
        ``t`` (K,) [s], ``positions`` (K, N+1, 3) [m] leader first, ``xi`` (K, N, 3) [m],
        ``commands`` (K, N, 3) [m/s], ``rotor_thrust`` (K, N+1, 4) [N] (MuJoCo only,
        else None), and the metrics of summary.json: ``settling_time`` [s],
        ``max_error_after_tp`` [m], ``rms_error_after_tp`` [m], ``energy`` [m^2/s],
        ``min_separation`` [m], ``min_hull_separation`` [m], ``feasible``, ``status``
        ("ok" or "failed"), ``reason``, ``tp`` [s], ``settle_tol`` [m], and ``summary``,
        the run's entry of summary.json.

    Raises
    ------
    ScenarioError
        A bad scenario, an unknown controller, or a law object without a matching
        ``topology``. A failure in flight (a crash, a collision, a law breaking the
        protocol) does not raise: the result has ``status == "failed"`` and a ``reason``.
    """
    scenario = _as_scenario(scenario)
    if seed is not None:
        from ptf_mujoco.scenario import parse_scenario

        raw = dict(scenario.raw)
        raw["seed"] = seed
        scenario = parse_scenario(raw, file=scenario.path, overrides=scenario.overrides or None)
    spec = _spec_for(scenario, controller, realisation)
    result = fly_spec(scenario, spec)
    if record is None:
        return result
    try:
        return result.with_recording(str(result.to_rerun(record)))
    except Exception as exc:  # the results stand without their recording
        error = f"{type(exc).__name__}: {exc}"
        warnings.warn(f"{spec.label}: recording not written: {error}", stacklevel=2)
        return result.with_recording(None, error)


def fly_spec(scenario: Scenario, spec: ControllerSpec, plant=None, *,
             before_flight: Callable[[ControllerSpec, dict], None] | None = None) -> FlightResult:
    """Fly one controller spec of a scenario, as ``ptf-mujoco run`` and ``table`` fly each.

    Parameters
    ----------
    scenario : Scenario
        What to fly.
    spec : ControllerSpec
        One of ``scenario.controllers``, or a spec built for it.
    plant : optional
        The plant to fly on, as :func:`ptf_mujoco.flight.runner.make_plant` builds it
        (reset before the flight, so several specs can share one); default a new one.
    before_flight : callable, optional
        On vehicles, called with (spec, verdict dict) once the feasibility verdict is
        known, before anything flies.

    Returns
    -------
    FlightResult
        The flight, without a recording (see :meth:`FlightResult.with_recording`).
    """
    from ptf_mujoco.flight.runner import run_controller

    return FlightResult(run_controller(scenario, spec, plant, before_flight=before_flight), scenario)


def design(scenario: Scenario | str | Path, *, tp: float | None = None, gamma: float | None = None,
           alpha: float | None = None) -> PTFDesign:
    """Algorithm 1 of the paper for the scenario's first "ptf" controller.

    Parameters
    ----------
    scenario : Scenario, str or Path
        A scenario, or what :func:`load_scenario` takes.
    tp : float, optional
        Prescribed time T_p [s]; default the controller's.
    gamma, alpha : float, optional
        Algorithm 1's parameter in (0, gamma_max], or the exponent alpha > 1 (one of
        them); default the controller's.

    Returns
    -------
    ptf_controllers.design.PTFDesign
        c [m/s], both alpha roots of eq. 19, gamma, gamma_max, epsilon [m/s], lambda,
        zeta_max, phi, rho_1, rho_2 and the Corollary 1 bound [s] (``to_dict()`` gives
        the fields of ``ptf-mujoco design --json``).

    Raises
    ------
    ScenarioError
        No "ptf" controller, or a gamma or alpha outside the feasible range.
    """
    from ptf_controllers.design import DesignError
    from ptf_mujoco.flight.realise import design_for

    scenario = _as_scenario(scenario)
    spec = next((s for s in scenario.controllers if s.kind == "ptf"), None)
    if spec is None:
        raise ScenarioError(scenario.path, "controllers", "has no 'ptf' controller to design",
                            "a [[controllers]] table with kind = \"ptf\"")
    if gamma is not None and alpha is not None:
        raise ScenarioError(scenario.path, "gamma", "give at most one of gamma and alpha")
    if gamma is not None or alpha is not None:
        spec = dataclasses.replace(spec, gamma=gamma, alpha=alpha)
    if tp is not None:
        spec = dataclasses.replace(spec, tp=tp)
    try:
        return design_for(spec, scenario)
    except DesignError as exc:
        key = "gamma" if spec.gamma is not None else "alpha" if spec.alpha is not None else "tp"
        raise ScenarioError(scenario.path, key, str(exc)) from None
    except (TypeError, ValueError) as exc:
        raise ScenarioError(scenario.path, "tp" if tp is not None else "gamma", " ".join(str(exc).split())) from None


def sweep(path: str | Path, *, out: str | Path | None = None, workers: int | None = None, backend: str = "local",
          address: str | None = None, samples: int | None = None, resume: bool = False,
          force: bool = False, stream=None) -> int:
    """Run a Monte-Carlo sweep file, as ``ptf-mujoco sweep`` does (see docs/sweep.md).

    Parameters
    ----------
    path : str or Path
        The sweep TOML file.
    out : str or Path, optional
        Output folder; default ``out/sweeps/<sweep name>``. It receives runs.csv,
        sweep.json, plots and the worst run of each group.
    workers : int, optional
        Parallel runs; default the CPUs available.
    backend : {"local", "ray"}
        Local worker processes, or Ray tasks (the ``cluster`` extra).
    address : str, optional
        Ray cluster address HOST:PORT (backend "ray" only).
    samples : int, optional
        Replaces the file's number of starts per group.
    resume : bool
        Fly only the runs missing from ``out/runs.csv``.
    force : bool
        Delete results already in ``out``.
    stream : file-like, optional
        Where the progress lines and the table go; default stdout.

    Returns
    -------
    int
        The exit status of ``ptf-mujoco sweep``: 0 done, 130 interrupted.

    Raises
    ------
    ScenarioError
        A bad sweep file or options.
    """
    from ptf_mujoco.sweep.run import run_sweep

    return run_sweep(path, out=None if out is None else Path(out), workers=workers, backend=backend,
                     address=address, samples=samples, resume=resume, force=force, stream=stream)

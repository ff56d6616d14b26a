"""What a validated scenario is: its signals and frozen dataclasses (no parsing here; see :mod:`ptf_mujoco.scenario.load`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ptf_controllers.graph import Topology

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
    realisation: str = "direct"  # "direct" or "reference" (ptf; see ptf_mujoco.flight.realise)
    reference_fraction: float = 0.5  # T_r / T_p of the reference layer (realisation = "reference")
    pace_fraction: float | None = None  # T_a / T_p, when paced references arrive (realisation = "paced")
    # how paced references plan their via-points: "via_points" (every follower's same distributed
    # rounds) or "centralised" (one joint optimisation, a ground station's); realisation = "paced"
    deconfliction: str = "via_points"
    reference_band: float | None = None  # reference lag behind a leader at u0_max [m]; None: settle_tol / 10
    track_gain: float | None = None  # tracking slope [1/s]; None: inner bandwidth / separation
    brake_fraction: float = 0.5  # share of g tan(tilt_max) the tracking law plans to brake with
    safety: str = "none"  # "cbf": collision-avoidance filter on the commands (ptf_controllers.safety), or "none"
    safety_distance: float | None = None  # CBF centre distance [m]; None: recommended from the inner loop
    safety_kappa: float | None = None  # CBF rate [1/s]; None: recommended from the inner loop
    # what each follower's half of a pair's barrier is taken relative to: "leader" (the leader's
    # velocity), "plan" (the pair's planned velocities; paced only) or "measured" (the pair's
    # measured velocities); None: "plan" on paced references, else "leader"
    safety_anchor: str | None = None
    # s of the CBF metric diag(1, 1, s): vehicles pass D / s apart vertically (a scenario that gives
    # none: 2.0; None only while the loader reads it)
    safety_vertical_scale: float | None = 2.0
    # where s comes from: "scenario" (given), "default" (2.0), "downwash" (2.0 here; the flight on
    # vehicles replaces it by D / the spacing of ptf_mujoco.vehicle.downwash.filter_spacing)
    safety_vertical_from: str = "default"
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
class SensingSpec:
    """How a follower sees the positions it receives over a link of the graph (the ``[sensing]`` table).

    Each receiver gets samples of each sender's position (the leader's or a neighbour's), taken
    ``rate`` times a second, delivered ``latency`` after they were taken, each lost with
    probability ``loss`` and each with independent Gaussian noise of ``position_noise`` per
    axis. ``preset`` names the sensor the other fields came from
    (:data:`ptf_mujoco.scenario.sensing.PRESETS`); fields given in the table replace the preset's.
    The default is the ``ideal`` preset: no noise, no latency, one sample per law period, no
    loss, which is what every run flies today.

    The ``[faults]`` fields ``position_noise`` and ``latency`` (:class:`FaultSpec`) are a
    different, older model and keep their meaning: noise on every position the law reads at
    every law period and a delay of whole law periods, the same for every vehicle, with no
    measurement rate, no loss and no estimator. ``[sensing]`` describes the sensor of each
    link, for :mod:`ptf_mujoco.flight.sensing` and the per-link estimator
    (:mod:`ptf_controllers.estimator`) to turn into what the law sees. The two are read
    independently: this table changes nothing of what ``[faults]`` does.
    """

    preset: str = "ideal"
    position_noise: float = 0.0  # standard deviation per axis, independent per link and sample [m]
    latency: float = 0.0  # from taking a sample to its delivery [s] (need not be a multiple of the law period)
    rate: float | None = None  # samples per second [Hz]; None: one sample per law period
    loss: float = 0.0  # probability that a sample is lost, independently per link and sample, 0 <= loss < 1 [-]
    # each vehicle's accelerometer error, white, one sigma per axis [m/s^2]; None: no inertial
    # aiding (the estimator predicts with a constant-velocity model alone)
    imu_noise: float | None = None

    def sample_period(self, law_dt: float) -> float:
        """Time between two samples [s]: ``1 / rate``, or the law's period ``law_dt`` [s] when ``rate`` is None."""
        return law_dt if self.rate is None else 1.0 / self.rate

    def is_ideal(self, law_dt: float) -> bool:
        """True when the sensor changes nothing: no noise, latency or loss, a sample every law period ``law_dt`` [s]."""
        once_a_period = self.rate is None or abs(self.rate * law_dt - 1.0) <= 1e-9
        return not (self.position_noise or self.latency or self.loss) and once_a_period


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
    sensing: SensingSpec = field(default_factory=SensingSpec)  # the ``[sensing]`` table; default: ideal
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
    downwash: bool = False  # rotor downwash between the vehicles (ptf_mujoco.vehicle.downwash); scenario files: on unless false

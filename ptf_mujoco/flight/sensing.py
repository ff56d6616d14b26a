"""The sensor channel: what each receiver measures of each sender over the links of the graph.

Given the true positions of the vehicles, once per law period, the channel produces the
timestamped samples that arrive at each receiver from each sender it listens to, as the
scenario's ``[sensing]`` table (:class:`~ptf_mujoco.scenario.spec.SensingSpec`) describes:

- **rate**: a sample of every link is taken at the first law period at or after each
  multiple of 1 / ``rate`` from the start (the sensor's clock is quantised to the law's
  period; at ``rate`` = 1 / law period, every period). All links are sampled together, as a
  motion-capture frame or an RTK epoch samples every vehicle at once.
- **noise**: each sample is the sender's true position at its time stamp plus independent
  Gaussian noise of ``position_noise`` per axis, independently per link (each receiver gets
  its own draw, as with ranging radios; a broadcast system would give one sender's receivers
  the same draw).
- **loss**: each sample of each link is lost with probability ``loss``, independently.
- **latency**: a sample taken at t_m is delivered at the first law period at or after
  t_m + ``latency`` (exactly ``latency`` later when it is a multiple of the law's period).

Links are an (L, 2) int array of (receiver, sender) in vehicle indices, 0 the leader and
i >= 1 follower i: :meth:`ptf_controllers.graph.Topology.edges` gives the graph's. One
call per law period with the (N + 1, 3) true positions; no loop over vehicles or links.
The randomness comes from a numpy Generator seeded from the scenario's seed
(:func:`sensing_rng`), on a stream of its own, apart from the one the ``[faults]`` noise
draws from. It is drawn ahead, per run, into tables (:class:`FixDraws`, :class:`ImuDraws`),
in the order it would be drawn fix by fix, so that the compiled twin of
:class:`Localisation` (:mod:`ptf_mujoco.flight.sensing_kernel`) reads the same numbers.

:func:`estimator_for` builds the per-link estimator (:class:`ptf_controllers.estimator.LinkKalman`)
that turns these samples into estimates of the present positions; :class:`Localisation`
is what a run flies (each vehicle's own fix, broadcast, with inertial aiding).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections import deque
from typing import NamedTuple

import numpy as np

from ptf_controllers.estimator import LinkKalman, acceleration_psd
from ptf_mujoco.scenario.spec import Scenario, SensingSpec

#: The spawn key of the sensing stream: its Generator is seeded with
#: ``SeedSequence(scenario.seed, spawn_key=(SENSING_STREAM,))``, independent of
#: ``default_rng(scenario.seed)`` that the ``[faults]`` noise draws from.
SENSING_STREAM = 1
#: The spawn key of the accelerometers' noise (:class:`Localisation` with ``imu_noise``).
IMU_STREAM = 2
#: The step ``imu_noise`` is stated for [s]: the accelerometer's error is white with one
#: sigma of ``imu_noise`` over this step (PX4's EKF2 predicts every 10 ms), so its
#: spectral density is ``imu_noise**2 * IMU_STEP`` [m^2/s^3] whatever the law's period.
IMU_STEP = 0.01


def imu_psd(spec: SensingSpec) -> float:
    """The accelerometer error's spectral density [m^2/s^3] (``imu_noise**2 * IMU_STEP``)."""
    return spec.imu_noise ** 2 * IMU_STEP

#: Standard gravity [m/s^2], for the vehicles' largest acceleration g tan(tilt_max).
GRAVITY = 9.81


class Measurements(NamedTuple):
    """The samples delivered in one law period (M of them, from any links)."""

    link: np.ndarray  # (M,) int: row of the link list
    stamp: np.ndarray  # (M,) time at which each sample was taken [s]
    position: np.ndarray  # (M, dim) the measured positions [m]


def law_period(scenario: Scenario) -> float:
    """The formation law's period [s]: ``rates.outer_dt`` (mujoco) or ``dt`` (kinematic)."""
    return scenario.mujoco.outer_dt if scenario.mujoco is not None else scenario.dt


def sensing_rng(seed: int) -> np.random.Generator:
    """The Generator of the sensor channel for a scenario seed (the stream :data:`SENSING_STREAM`)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(SENSING_STREAM,)))


def imu_rng(seed: int) -> np.random.Generator:
    """The Generator of the accelerometers' noise for a scenario seed (the stream :data:`IMU_STREAM`)."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(IMU_STREAM,)))


class FixDraws:
    """The random numbers of a channel's fixes, drawn ahead into tables: fix i's noise
    ``noise[i]`` (L, dim) [m] and which of its links are kept, ``keep[i]`` (L,) bool.

    They are drawn from ``rng`` in the order the channel would draw them fix by fix (the
    noise of fix i, then its losses, then fix i + 1's): without loss a table of n fixes is
    one ``rng.normal(0, sigma, (n, L, dim))``, the same numbers as n draws of (L, dim);
    with loss, fix by fix. :meth:`upto` draws more on demand, on from where it stopped,
    so a longer run gets the same first fixes.
    """

    def __init__(self, spec: SensingSpec, n_links: int, rng: np.random.Generator, *, dim: int = 3, n_fixes: int = 0):
        self.sigma, self.loss = float(spec.position_noise), float(spec.loss)
        self.shape = (int(n_links), int(dim))
        self.rng = rng
        self.noise = np.zeros((0, *self.shape))
        self.keep = np.ones((0, self.shape[0]), dtype=bool)
        self.upto(n_fixes)

    def upto(self, n: int) -> "FixDraws":
        """Tables of at least n fixes (grown by at least doubling)."""
        have = len(self.noise)
        if n <= have:
            return self
        more = max(n - have, have, 16)
        noise = np.zeros((more, *self.shape))
        keep = np.ones((more, self.shape[0]), dtype=bool)
        if self.loss > 0.0:
            for i in range(more):  # the channel's order: a fix's noise, then its losses
                if self.sigma > 0.0:
                    noise[i] = self.rng.normal(0.0, self.sigma, self.shape)
                keep[i] = self.rng.random(self.shape[0]) >= self.loss
        elif self.sigma > 0.0:
            noise = self.rng.normal(0.0, self.sigma, (more, *self.shape))
        self.noise = np.concatenate([self.noise, noise])
        self.keep = np.concatenate([self.keep, keep])
        return self


class ImuDraws:
    """The accelerometers' noise, drawn ahead: ``dv[c]`` (M, dim) is the error of the
    velocity increments [m/s] over the law period that ends at the (c + 1)-th call after
    the start, white with sigma ``dv_sigma`` per axis; one ``rng.normal`` of (n, M, dim),
    the same numbers as n draws of (M, dim); :meth:`upto` draws more on demand."""

    def __init__(self, dv_sigma: float, n_vehicles: int, rng: np.random.Generator, *, dim: int = 3, n_rows: int = 0):
        self.sigma, self.shape, self.rng = float(dv_sigma), (int(n_vehicles), int(dim)), rng
        self.dv = np.zeros((0, *self.shape))
        self.upto(n_rows)

    def upto(self, n: int) -> "ImuDraws":
        have = len(self.dv)
        if n > have:
            more = max(n - have, have, 16)
            self.dv = np.concatenate([self.dv, self.rng.normal(0.0, self.sigma, (more, *self.shape))])
        return self


def fix_schedule(spec: SensingSpec, law_dt: float, n_periods: int, *, t0: float = 0.0):
    """When a channel takes and delivers its fixes over law periods 0 .. n_periods - 1.

    The channel's own rule (:class:`SensorChannel`), its float comparisons included: a fix
    is taken at the first law period at or after each multiple of the sample period, and
    delivered at the first one at or after its time plus the latency (fixes are delivered
    in the order taken: one latency).

    Returns
    -------
    taken_at : (F,) int array
        The law period at which each fix is taken (its stamp is that period's time).
    delivered : (n_periods,) int array
        How many fixes have been delivered by the end of each period.
    """
    period = spec.sample_period(float(law_dt))
    tol = 1e-9 * float(law_dt)
    taken, due, pending = [], np.zeros(n_periods, dtype=np.int64), deque()
    nxt, done = 0, 0
    for k in range(n_periods):
        t = k * law_dt
        if t + tol >= t0 + nxt * period:
            taken.append(k)
            pending.append(t + spec.latency)
            nxt = math.floor((t + tol - t0) / period) + 1
        while pending and pending[0] <= t + tol:
            pending.popleft()
            done += 1
        due[k] = done
    return np.array(taken, dtype=np.int64), due


def n_fixes(spec: SensingSpec, law_dt: float, n_periods: int) -> int:
    """The fixes a channel takes over n_periods law periods, at most (its rate's count plus one)."""
    return int(math.floor(n_periods * law_dt / spec.sample_period(law_dt))) + 2


def check_links(links, n_vehicles: int | None = None) -> np.ndarray:
    """The link list as an (L, 2) int array of (receiver, sender), checked.

    Raises
    ------
    ValueError
        Not of shape (L, 2), a negative index, a vehicle index >= ``n_vehicles``, or a
        receiver 0 of another vehicle (the leader listens to no one; ``(j, j)`` is vehicle
        j's own fix, the leader's included).
    """
    arr = np.asarray(links)
    if arr.size == 0:
        arr = arr.reshape(0, 2)
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"links must be an (L, 2) int array of (receiver, sender), got {arr.dtype} {arr.shape}")
    if arr.size and (arr.min() < 0 or (n_vehicles is not None and arr.max() >= n_vehicles)):
        raise ValueError(f"link vehicle indices must be in 0..{'n' if n_vehicles is None else n_vehicles - 1}")
    if arr.size and np.any((arr[:, 0] == 0) & (arr[:, 1] != 0)):
        raise ValueError("a link's receiver must be a follower (>= 1): the leader listens to no one")
    return arr.astype(np.intp)


class SensorChannel:
    """The samples each receiver gets of each sender, one call per law period.

    Parameters
    ----------
    spec : SensingSpec
        Noise, latency, rate and loss.
    links : (L, 2) int array_like
        (receiver, sender) per link, vehicle indices (0 = leader).
    law_dt : float
        The law's period [s]; ``spec.rate`` must be at most 1 / law_dt.
    rng : numpy.random.Generator
        Source of the noise and the losses (:func:`sensing_rng`), drawn ahead into
        :class:`FixDraws` tables (the same numbers in the same order as drawn fix by fix).
    t0 : float, optional
        Time of the first sample [s].
    n_fixes : int, optional
        Fixes to draw ahead (more are drawn when a run goes on longer).

    Examples
    --------
    >>> from ptf_mujoco.scenario.sensing import PRESETS
    >>> ch = SensorChannel(PRESETS["rtk"], [[1, 0]], 0.01, sensing_rng(0))
    >>> [len(ch(0.01 * k, np.zeros((2, 3))).link) for k in range(7)]  # 10 Hz, 50 ms late
    [0, 0, 0, 0, 0, 1, 0]
    """

    def __init__(self, spec: SensingSpec, links, law_dt: float, rng: np.random.Generator, *, t0: float = 0.0,
                 n_fixes: int = 0):
        self.spec = spec
        self.links = check_links(links)
        self.receivers, self.senders = self.links[:, 0], self.links[:, 1]
        self.law_dt = float(law_dt)
        self.period = spec.sample_period(self.law_dt)
        if self.period < self.law_dt * (1.0 - 1e-9):
            raise ValueError(f"rate {spec.rate:g} Hz is above the law's {1.0 / self.law_dt:g} Hz")
        self.rng = rng
        self.draws: FixDraws | None = None  # drawn at the first sample, in the positions' dimension
        self._n_fixes = int(n_fixes)
        self._fix = 0  # fixes taken so far (the row of the tables of the next)
        self.t0 = float(t0)
        self._tol = 1e-9 * self.law_dt  # time comparisons [s]
        self._next = 0  # index k of the next sample, taken at t0 + k * period
        self._pending: deque = deque()  # (delivery time, stamp, links kept, positions), oldest first
        self._all = np.arange(len(self.links))

    @property
    def n_links(self) -> int:
        return len(self.links)

    def __call__(self, t: float, positions: np.ndarray) -> Measurements:
        """The samples delivered at time t [s], given the (N + 1, dim) true positions at t [m]."""
        if t + self._tol >= self.t0 + self._next * self.period:
            self._sample(t, positions)
            # the next multiple of the period after t (once per call, as the rate is <= the law's)
            self._next = math.floor((t + self._tol - self.t0) / self.period) + 1
        due = []
        while self._pending and self._pending[0][0] <= t + self._tol:
            due.append(self._pending.popleft())
        if not due:
            return Measurements(np.empty(0, np.intp), np.empty(0), np.empty((0, np.shape(positions)[-1])))
        if len(due) == 1:
            _, stamp, link, z = due[0]
            return Measurements(link, np.full(link.size, stamp), z)
        return Measurements(np.concatenate([d[2] for d in due]),
                            np.concatenate([np.full(d[2].size, d[1]) for d in due]),
                            np.concatenate([d[3] for d in due]))

    def _sample(self, t: float, positions: np.ndarray) -> None:
        spec = self.spec
        z = np.array(positions, dtype=float)[self.senders]  # (L, dim), a copy
        i = self._fix
        self._fix += 1
        if self.draws is None:
            self.draws = FixDraws(spec, self.n_links, self.rng, dim=z.shape[1], n_fixes=max(self._n_fixes, i + 1))
        draws = self.draws.upto(i + 1)
        if spec.position_noise > 0.0:
            z += draws.noise[i]
        link = self._all
        if spec.loss > 0.0:
            link = np.flatnonzero(draws.keep[i])
            z = z[link]
        self._pending.append((t + spec.latency, float(t), link, z))

    @classmethod
    def for_scenario(cls, scenario: Scenario, links=None, *, rng: np.random.Generator | None = None,
                     t0: float = 0.0) -> "SensorChannel":
        """The channel of a scenario: its ``sensing``, its law's period, its graph's links
        (``links`` None: ``scenario.topology.edges()``) and its seed (``rng`` None)."""
        links = scenario.topology.edges() if links is None else links
        check_links(links, scenario.n_followers + 1)
        dt = law_period(scenario)
        return cls(scenario.sensing, links, dt, sensing_rng(scenario.seed) if rng is None else rng, t0=t0,
                   n_fixes=n_fixes(scenario.sensing, dt, int(round(scenario.duration / dt)) + 1))


def accel_envelope(scenario: Scenario) -> float:
    """The vehicles' largest acceleration g tan(tilt_max) [m/s^2] (the vertical one taken
    equal, as the verdict does).

    Raises
    ------
    ValueError
        A kinematic scenario: its single integrators have no acceleration limit.
    """
    if scenario.mujoco is None:
        raise ValueError("a kinematic plant has no acceleration envelope; give accel_max")
    return GRAVITY * math.tan(scenario.mujoco.tilt_max)


def estimator_for(scenario: Scenario, n_links: int, *, accel_max: float | None = None,
                  velocity_sigma: float | None = None) -> LinkKalman:
    """The per-link estimator matched to a scenario's sensor.

    Parameters
    ----------
    scenario : Scenario
        Its ``sensing`` gives the noise and the sampling period.
    n_links : int
        L, the rows of the channel's link list.
    accel_max : float, optional
        The vehicles' largest acceleration [m/s^2]; None: :func:`accel_envelope`.
    velocity_sigma : float, optional
        Velocity uncertainty before a link's first sample [m/s]; None: the vehicles'
        horizontal speed limit (mujoco), else ``u0_max``.

    Returns
    -------
    LinkKalman
        r = position_noise^2 and q = accel_max^2 * sample period
        (:func:`ptf_controllers.estimator.acceleration_psd`).
    """
    a_max = accel_envelope(scenario) if accel_max is None else float(accel_max)
    period = scenario.sensing.sample_period(law_period(scenario))
    if velocity_sigma is None:
        velocity_sigma = scenario.mujoco.speed_max if scenario.mujoco is not None else scenario.u0_max
    return LinkKalman(n_links, measurement_sigma=scenario.sensing.position_noise,
                      accel_psd=acceleration_psd(a_max, period), velocity_sigma=velocity_sigma,
                      dim=scenario.dimension)


def per_receiver(links: np.ndarray, values: np.ndarray, n_vehicles: int) -> np.ndarray:
    """Per-link values laid out as (n_vehicles, n_vehicles, ...): entry [i, j] is what
    receiver i holds of sender j, NaN where i does not listen to j.

    Parameters
    ----------
    links : (L, 2) int array
        (receiver, sender) per link.
    values : (L, ...) array
        One value per link (an estimated position (L, 3), ...).
    n_vehicles : int
        N + 1 (leader and followers).
    """
    links = check_links(links, n_vehicles)
    values = np.asarray(values, dtype=float)
    out = np.full((n_vehicles, n_vehicles) + values.shape[1:], np.nan)
    out[links[:, 0], links[:, 1]] = values
    return out


class Localisation:
    """What the followers' law sees under a ``[sensing]`` table: every vehicle's position as
    its sensor fixes it, estimated to the present.

    Each vehicle's position is fixed by the scenario's sensor (a motion-capture frame, the
    vehicle's own RTK or UWB fix) and broadcast: the channel has one link per vehicle,
    ``(j, j)``, and every follower receives the same estimates, as in a swarm whose
    vehicles share their onboard estimates (Crazyswarm streams motion capture to each
    vehicle's EKF; a PX4 vehicle fuses its GNSS fix in its EKF2). The estimators start at
    the true start, at rest (the vehicles are placed and still when the run begins).

    With ``imu_noise`` (inertial aiding) each vehicle integrates its accelerometer: its
    velocity increments over a law period, the true ones plus white noise of
    ``imu_noise`` [m/s^2] per axis over a 10 ms step (:data:`IMU_STEP`), give a dead-reckoned track d(t); one constant-velocity
    Kalman filter per vehicle (:class:`~ptf_controllers.estimator.LinkKalman`) estimates
    the drift e = p - d from the fixes (each fix z taken at t_m is the sample z - d(t_m)),
    with the accelerometer's noise as its process noise, and the estimate is
    d(t) + e(t): the latency is taken out by the track itself, a lost fix is bridged by
    it, and no fix moves the estimate by more than the drift it corrects. Without it,
    the filter predicts the fixes with a constant-velocity model whose process noise is
    the vehicles' acceleration envelope (:func:`estimator_for`).

    Parameters
    ----------
    scenario : Scenario
        A MuJoCo scenario; its ``sensing`` and seed drive the channel and the accelerometers.
    """

    def __init__(self, scenario: Scenario):
        n = scenario.n_followers + 1
        own = np.repeat(np.arange(n)[:, None], 2, axis=1)  # (j, j): vehicle j's own fix
        spec = scenario.sensing
        self.channel = SensorChannel.for_scenario(scenario, own)
        self.dt = law_period(scenario)
        self.aided = spec.imu_noise is not None
        if self.aided:
            # the accelerometer's white error (its density, imu_psd), integrated over each law period
            self.filter = LinkKalman(n, measurement_sigma=spec.position_noise, accel_psd=imu_psd(spec),
                                     velocity_sigma=0.0, dim=scenario.dimension)
            self._dv_sigma = math.sqrt(imu_psd(spec) * self.dt)  # of a velocity increment [m/s]
            self.imu_rng = imu_rng(scenario.seed)
            # every period's accelerometer noise of the run, drawn ahead (more if it goes on)
            self.imu = ImuDraws(self._dv_sigma, n, self.imu_rng, dim=scenario.dimension,
                                n_rows=int(round(scenario.duration / self.dt)))
            self._calls = 0  # calls after the first (the row of the next increment's noise)
            self._track: dict[int, np.ndarray] = {}  # law period k -> d(k dt), (N + 1, dim)
            self._keep = int(math.ceil((spec.latency + self.channel.period) / self.dt)) + 2
        else:
            self.filter = estimator_for(scenario, n)
        self.samples = 0  # samples delivered so far
        self._started = False

    def __call__(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The estimated present positions [m] and velocities [m/s] (N + 1, dim), leader first.

        ``positions``, ``velocities``: the true state at t (leader first), which the
        channel samples and the accelerometers measure the changes of.
        """
        if not self._started:
            self._start(t, positions, velocities)
        elif self.aided:
            dv = velocities - self._v_true + self.imu.upto(self._calls + 1).dv[self._calls]
            self._calls += 1
            self._v_true = np.array(velocities, dtype=float)
            vd = self._vd + dv
            self._d = self._d + 0.5 * self.dt * (self._vd + vd)  # the track, by the trapezoid rule
            self._vd = vd
        m = self.channel(t, positions)
        self.samples += m.link.size
        if not self.aided:
            est = self.filter.step(t, m.link, m.stamp, m.position)
            return est.position, est.velocity
        k = int(round(t / self.dt))
        self._track[k] = self._d
        self._track.pop(k - self._keep, None)
        ks = np.rint(m.stamp / self.dt).astype(int)
        drift = m.position - np.array([self._track[int(km)][j] for km, j in zip(ks, m.link)]).reshape(m.position.shape)
        est = self.filter.step(t, m.link, m.stamp, drift)
        return self._d + est.position, self._vd + est.velocity

    def _start(self, t: float, positions: np.ndarray, velocities: np.ndarray) -> None:
        self._started = True
        if not self.aided:
            self.filter.start(t, positions)
            return
        self._d = np.array(positions, dtype=float)
        self._vd = np.array(velocities, dtype=float)
        self._v_true = np.array(velocities, dtype=float)
        self.filter.start(t, np.zeros_like(self._d), np.zeros_like(self._d), position_sigma=0.0, velocity_sigma=0.0)


def estimate_sigma(scenario: Scenario, *, loss_quantile: float = 1e-3) -> float:
    """The steady-state error of a vehicle's position estimate, one sigma per axis [m], at its worst.

    The covariance recursion of :class:`Localisation`'s filter alone (no data): fixes at
    the sensor's rate, each delivered ``latency`` after it is taken, fused at its time
    stamp and predicted to every law period, run until the largest predicted variance
    over a sample period stops changing (the steady state, from a known start). Then
    the worst plausible gap: with ``loss`` > 0, the n fixes in a row that are lost with
    probability ``loss**n`` >= ``loss_quantile`` (at most 1e-3 of the gaps are longer),
    and the largest variance until fixes resume. Zero for ideal sensing.
    """
    spec = scenario.sensing
    dt = law_period(scenario)
    if spec.is_ideal(dt):
        return 0.0
    if spec.imu_noise is not None:  # the drift filter: the sensor and the law's period alone
        return _estimate_sigma(spec, dt, None, None, 1, float(loss_quantile))
    v_sigma = scenario.mujoco.speed_max if scenario.mujoco is not None else scenario.u0_max
    return _estimate_sigma(spec, dt, accel_envelope(scenario), float(v_sigma), int(scenario.dimension),
                           float(loss_quantile))


@functools.lru_cache(maxsize=256)
def _estimate_sigma(spec: SensingSpec, dt: float, accel_max: float | None, velocity_sigma: float | None,
                    dim: int, loss_quantile: float) -> float:
    """:func:`estimate_sigma` for what it depends on (hashable, cached: the verdict of every
    run of a sweep asks it for the same few sensors)."""
    if spec.imu_noise is not None:
        kf = LinkKalman(1, measurement_sigma=spec.position_noise, accel_psd=imu_psd(spec),
                        velocity_sigma=0.0, dim=1)
        kf.start(0.0, [[0.0]], [[0.0]], position_sigma=0.0, velocity_sigma=0.0)
    else:
        kf = LinkKalman(1, measurement_sigma=spec.position_noise,
                        accel_psd=acceleration_psd(accel_max, spec.sample_period(dt)),
                        velocity_sigma=velocity_sigma, dim=dim)
        kf.start(0.0, np.zeros((1, kf.dim)))
    period = spec.sample_period(dt)
    lost = 0
    if spec.loss > 0.0:
        lost = int(math.floor(math.log(loss_quantile) / math.log(spec.loss)))
    # the flights' own schedule of fixes (rate and latency); the values do not matter
    # to the covariance, so without noise or loss (the gap is made below)
    channel = SensorChannel(dataclasses.replace(spec, position_noise=0.0, loss=0.0), [[0, 0]], dt,
                            sensing_rng(0))
    here = np.zeros((1, kf.dim))
    clock = {"k": -1}

    def run(seconds: float, drop: int = 0) -> float:
        """Advance ``seconds`` [s], the first ``drop`` fixes delivered lost; the largest variance seen."""
        worst = 0.0
        for _ in range(int(math.ceil(seconds / dt))):
            clock["k"] += 1
            t = clock["k"] * dt
            for stamp in channel(t, here).stamp:
                if drop > 0:
                    drop -= 1
                else:
                    kf.fuse([0], [stamp], here)
            worst = max(worst, float(kf.predict(t).covariance[0, 0, 0]))
        return worst

    window = period + spec.latency + dt  # every phase of a sample period, and the delivery after it
    last = run(max(10.0, 10 * window))
    for _ in range(200):  # to the steady state (a slow filter: a quiet accelerometer, rare fixes)
        worst = run(10 * window)
        if abs(worst - last) <= 1e-9 * worst:
            break
        last = worst
    if lost:
        worst = max(worst, run((lost + 1) * period + spec.latency + dt, drop=lost))
    return math.sqrt(worst)


def formation_error_floor(scenario: Scenario) -> float:
    """The formation error that estimation alone leaves, a 3-sigma bound [m].

    A follower flying exactly at its estimated slot is off its true slot by its own
    estimate's error and the leader's: independent, :func:`estimate_sigma` per axis each,
    so sqrt(2) of it per axis and sqrt(3) of that in norm (root mean square); three
    times that is the floor. Zero for ideal sensing.
    """
    return 3.0 * math.sqrt(6.0) * estimate_sigma(scenario)

"""Collision-avoidance safety filter on the followers' velocity commands, with control
barrier functions (CBF), decentralised in the manner of L. Wang, A. D. Ames and
M. Egerstedt, "Safety Barrier Certificates for Collisions-Free Multirobot Systems",
IEEE Trans. Robotics 33(3), 2017, 661-674.

Each vehicle is a single integrator at the command level, p_i' = v_i. For a pair (i, j)
the barrier is

    h_ij = (p_i - p_j)^T W (p_i - p_j) - D^2,      W = S^2 = diag(1, 1, s^2),

and the safe set h_ij >= 0 is forward invariant under dh_ij/dt >= -kappa h_ij
(Wang et al.'s barrier certificate, with the extended class-K function kappa h).
With r_ij = p_i - p_j this is, per pair,

    2 r_ij^T W (v_i - v_j) >= -kappa h_ij.

Follower i enforces, on its own command v_i only (Wang et al.'s decentralised
certificates, each follower of a pair taking half),

    2 r_ij^T W (v_i - v_0) >= -(kappa / 2) h_ij      (follower j: each takes half)
    2 r_i0^T W (v_i - v_0) >= -kappa h_i0            (leader: it does not cooperate)

with v_0 the leader's measured velocity, and solves min ||v_i - v_nom_i||^2 over those
rows and its speed set. Follower j's half has r_ji = -r_ij, so the v_0 terms cancel
and the two halves add up to the pair's full condition: the pair is safe when both
filter. Taking the halves relative to v_0 rather than to the ground makes a formation
that translates with the leader an equilibrium of the filter (docs/safety.md).

All filters share one call signature::

    v_safe = filt(p, v_nom, v0)    # p (N+1, 3) [m], v_nom (N, 3) [m/s], v0 (3,) [m/s]

and leave their diagnostics in ``filt.report``. See docs/safety.md.

Two backends run the same filter (``filt.backend``): ``"numba"``, the compiled twin in
:mod:`ptf_controllers.safety_kernel` (the default where numba is importable and
``PTF_MUJOCO_NO_JIT`` is not set), and ``"numpy"``, the code below with DAQP solving the
QPs, which is the reference.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import daqp
import numpy as np

#: Radius of the sphere about the centre of mass that holds the whole vehicle in any
#: attitude: the flat cylinder (radius 0.228 + 0.13 m, half-height 0.02 m) around the
#: rotor discs of radius 0.13 m centred at (+-0.14, +-0.18) m (models/README.md) [m].
#: ``HULL_DISC_RADIUS`` is the cylinder's radius [m].
HULL_DISC_RADIUS = math.hypot(0.14, 0.18) + 0.13
#: Half the flat hull's height [m].
HULL_HALF_HEIGHT = 0.02
HULL_RADIUS = math.hypot(HULL_DISC_RADIUS, HULL_HALF_HEIGHT)
#: Centre distance above which two hulls cannot touch, whatever their attitude [m].
HULL_DIAMETER = 2.0 * HULL_RADIUS

#: Solver status codes of DAQP (exitflag): 1 optimal, 2 optimal with soft constraints.
_DAQP_OK = (1, 2)
_INF = math.inf

#: Environment variable that, set to a non-empty value, selects the numpy backend.
NO_JIT_ENV = "PTF_MUJOCO_NO_JIT"

#: Layout of :meth:`SafetyFilter.kernel_config`, the constants of the compiled filter
#: (float64, in this order). The first fourteen are the constructor's arguments as the
#: filter holds them (``deadlock_cos`` is the cosine of ``deadlock_angle_deg``, ``sides``
#: and the flag ``scaled`` are stored as floats); the rest are derived from them with
#: the numpy code's own float operations, so both backends use the same values:
#:
#: * ``w_z``: s^2, the vertical entry of W;
#: * ``scaled``: 1.0 when s != 1 (W is not the identity), else 0.0;
#: * ``distance2``, ``range2``: D^2 and sensing_range^2 [m^2];
#: * ``speed_xy``, ``speed_z``: speed_max^-2 and vspeed_max^-2 over (1 + 1e-12), the
#:   factors of the pass-through speed test with its slack [s^2/m^2];
#: * ``face_rho``: speed_max cos(pi / sides), the polygon's face distance [m/s];
#: * ``escape_stall2``: escape_stall^2;
#: * ``fallback_scale``: 1 / sqrt(fallback_weight), the slack's column in the fallback
#:   QP written as a projection (u = sqrt(rho) t).
KERNEL_CONFIG = (
    "distance", "kappa", "vertical_scale", "sensing_range", "speed_max", "vspeed_max",
    "sides", "deadlock_cos", "deadlock_stall", "deadlock_bias", "escape_stall",
    "escape_bias", "fallback_weight", "tol",
    "w_z", "scaled", "distance2", "range2", "speed_xy", "speed_z", "face_rho",
    "escape_stall2", "fallback_scale",
)  # fmt: skip


def _load_kernel(backend: str | None):
    """The compiled-kernel module for ``backend``, or None for the numpy reference.

    ``None`` picks the kernel where numba is importable and ``NO_JIT_ENV`` is not set;
    ``"numba"`` insists on it (ImportError without numba); ``"numpy"`` never loads it.
    Imported at the first filter construction, not with this module, so that code that
    never builds a filter does not pay numba's import time.
    """
    if backend not in (None, "numba", "numpy"):
        raise ValueError(f"backend = {backend!r} must be None, 'numba' or 'numpy'")
    if backend == "numpy" or (backend is None and os.environ.get(NO_JIT_ENV)):
        return None
    try:
        from . import safety_kernel
    except ImportError:
        if backend == "numba":
            raise
        return None
    return safety_kernel


def recommended_kappa(bandwidth: float) -> float:
    """kappa = 0.4 omega_v, the largest barrier rate that the velocity lag tolerates.

    At the boundary the filtered closing speed is about kappa (d - D). Flown through a
    first-order lag of time constant tau = 1 / omega_v this gives
    tau e'' + e' + kappa e = 0 for e = d - D, with damping 1 / (2 sqrt(kappa tau)):
    kappa tau = 1/4 is critically damped, and kappa tau = 0.4 (damping 0.79) still
    stops a 12 m/s head-on closing within 2 cm of D (docs/safety.md), while it starts
    braking 40 % later than the critically damped choice.

    Parameters
    ----------
    bandwidth : float
        Bandwidth omega_v of the velocity loop [rad/s].
    """
    return _per_bandwidth(bandwidth, 0.4)


def _per_bandwidth(bandwidth: float, ratio: float) -> float:
    """ratio * bandwidth, for a bandwidth omega_v > 0 [rad/s]."""
    if not bandwidth > 0:
        raise ValueError(f"bandwidth = {bandwidth:g} must be > 0 rad/s")
    return ratio * bandwidth


#: kappa / omega_v of a filter anchored at the pair's planned velocities (see
#: :func:`recommended_plan_kappa`).
PLAN_KAPPA_RATIO = 1.0


def recommended_plan_kappa(bandwidth: float) -> float:
    """kappa = omega_v for a filter whose rows are anchored at the pair's planned velocities.

    With planned anchors (``SafetyFilter.__call__``'s ``anchor``, the paced references'
    time law) a pair that flies its plan is braked only where the plan itself closes faster
    than the barrier allows; :func:`recommended_kappa`'s 0.4 omega_v, sized for a 12 m/s
    head-on closing that nobody planned, then brakes most planned crossings. At kappa =
    omega_v the barrier's e-folding time is the velocity loop's time constant: it brakes no
    faster than the vehicle follows. On 60 envelope starts of a tuning seed (2) at T_p = 4 s,
    paced, on the hexagon's X2 (omega_v = 7.4 rad/s at setpoint weight 1), the flights settled
    by T_p 85 % at 0.4 omega_v, 98 % at 0.68 and at 1.08 omega_v, 100 % at 1.62 omega_v, with
    the smallest hull gap 0.12-0.13 m at every rate and no contact. Unplanned flights must keep
    :func:`recommended_kappa`: the two-layer realisation collided in 13 of the same 60 starts
    at 1.08 omega_v.

    ``bandwidth`` is omega_v [rad/s], as for :func:`recommended_kappa`.
    """
    return _per_bandwidth(bandwidth, PLAN_KAPPA_RATIO)


def recommended_distance(
    bandwidth: float,
    *,
    leader_speed: float,
    hull_diameter: float = HULL_DIAMETER,
    penetration: float = 0.03,
) -> float:
    """D = hull diameter + leader_speed / omega_v + penetration, rounded up to 0.1 m.

    * hull_diameter: the centre distance below which hulls can touch;
    * leader_speed / omega_v: the leader does not cooperate, and a follower's velocity
      reaches a new command only after about 1 / omega_v, during which the leader can
      close in by its speed times that lag;
    * penetration: how far the lagged closed loop dips below D at kappa tau = 0.4
      (0.018 m in a 12 m/s head-on closing at kappa = 3 1/s, rounded up).

    Parameters
    ----------
    bandwidth : float
        Bandwidth omega_v of the velocity loop [rad/s].
    leader_speed : float
        The leader's largest speed [m/s].
    hull_diameter : float
        Centre distance at which hulls may touch [m].
    penetration : float
        Allowance for the lag's dip below D [m].
    """
    if not bandwidth > 0:
        raise ValueError(f"bandwidth = {bandwidth:g} must be > 0 rad/s")
    d = hull_diameter + leader_speed / bandwidth + penetration
    return math.ceil(d * 10.0 - 1e-9) / 10.0


def default_sensing_range(distance: float, kappa: float, vertical_scale: float, speed_max: float,
                          vspeed_max: float) -> float:
    """The centre distance beyond which no barrier row at rate ``kappa`` can bind for any command
    in the speed set (and a leader no faster) [m]: kappa (d^2 - D^2) / (4 d) = ||S v||_max in
    the scaled metric, then back from ||S r|| to ||r||."""
    vmax = math.hypot(speed_max, vertical_scale * vspeed_max)
    # root of kappa d^2 - 4 vmax d - kappa D^2 = 0
    kd = kappa * distance
    d_scaled = (2 * vmax + math.sqrt(4 * vmax**2 + kd**2)) / kappa
    return d_scaled / min(1.0, vertical_scale)


def check_polygon_and_deadlock(sides, deadlock_angle_deg: float, deadlock_bias: float) -> None:
    """The speed polygon's and the right-hand rule's arguments of a filter (ValueError if bad)."""
    if not (isinstance(sides, int) and sides >= 4 and sides % 2 == 0):
        raise ValueError(f"sides = {sides!r} must be an even int >= 4")
    if not 0 < deadlock_angle_deg < 90:
        raise ValueError(f"deadlock_angle_deg = {deadlock_angle_deg:g} must be in (0, 90)")
    if not deadlock_bias >= 0:
        raise ValueError(f"deadlock_bias = {deadlock_bias:g} must be >= 0 m/s")


@dataclass
class SafetyReport:
    """Diagnostics of one filter call.

    Attributes
    ----------
    n_active : int
        Barrier rows active at the solutions, summed over the followers that needed a QP.
    modified : (N,) bool ndarray
        Followers whose command went through a QP (the others got v_nom unchanged).
    n_qp : int
        QPs solved: one per modified follower, one more for a fallback, two more for
        a trap test that tries the vertical escape.
    n_infeasible : int
        Followers whose QP was infeasible and got the fallback command.
    deadlock : (N,) bool ndarray
        Followers that got the right-hand lateral bias or the vertical escape this call.
    h : (N, N+1) ndarray
        h_ij of follower i (row) and vehicle j (column 0 the leader) [m^2]; +inf on
        i's own column and beyond the sensing range.
    """

    n_active: int
    modified: np.ndarray
    n_qp: int
    n_infeasible: int
    deadlock: np.ndarray
    h: np.ndarray

    @property
    def h_min(self) -> float:
        """Smallest barrier value over the sensed pairs, leader pairs included [m^2];
        +inf when no pair is within the sensing range."""
        return float(self.h.min()) if self.h.size else _INF


@dataclass(frozen=True)
class VerticalSpacing:
    """A vertical spacing in place of a vertical scale: ``SafetyFilter(D, vertical_scale=VerticalSpacing(dz))``
    keeps vehicles ``dz`` apart vertically, ``s = D / dz`` (at most ``scale_max``; ``dz = 0``: ``scale_max``).

    For a spacing derived without knowing D (the filter's distance is settled when the filter
    is built), e.g. from rotor downwash (``ptf_mujoco.vehicle.downwash.filter_spacing``).

    Attributes
    ----------
    spacing : float
        Vertical distance the filter keeps between two vehicles one above the other [m], >= 0.
    scale_max : float
        The largest scale it gives [-] (a spacing of at most D / scale_max).
    source : str
        Where the spacing comes from, for the run's summary.
    """

    spacing: float
    scale_max: float = 10.0
    source: str = "given"

    def __post_init__(self) -> None:
        if not (self.spacing >= 0 and math.isfinite(self.spacing)):
            raise ValueError(f"spacing = {self.spacing} must be a length >= 0 m")
        if not self.scale_max > 0:
            raise ValueError(f"scale_max = {self.scale_max} must be > 0")

    def scale(self, distance: float) -> float:
        """``s = distance / spacing``, at most :attr:`scale_max`."""
        if self.spacing * self.scale_max <= distance:
            return float(self.scale_max)
        return float(distance) / self.spacing


class SafetyFilter:
    """Decentralised CBF-QP safety filter on velocity commands (Wang, Ames & Egerstedt 2017).

    Parameters
    ----------
    distance : float
        Safety distance D between vehicle centres, in the scaled metric ||S r|| [m].
        The default 1.0 m follows :func:`recommended_distance` for omega_v = 7.4 rad/s
        and a 1.8 m/s leader: 0.717 m hull + 0.243 m leader lag + 0.03 m, rounded up.
    kappa : float
        Barrier rate [1/s] in dh/dt >= -kappa h. The default 3.0 is
        :func:`recommended_kappa` (0.4 omega_v = 2.96) for omega_v = 7.4 rad/s, rounded.
    vertical_scale : float or VerticalSpacing
        s in S = diag(1, 1, s). The default 1 keeps a sphere; see docs/safety.md for why
        the flat hull is not a reason to flatten it. s > 1 lets vehicles pass at a vertical
        distance D / s; s < 1 keeps them further apart vertically (downwash). A
        :class:`VerticalSpacing` gives the vertical distance instead: s = D / spacing
        (``self.vertical_spacing`` keeps it; None when a scale was given).
    sensing_range : float or None
        Euclidean centre distance beyond which a vehicle is ignored [m]. None takes the
        distance beyond which no row can bind for any command in the speed set (and a
        leader no faster than that): kappa (d^2 - D^2) / (4 d) = ||S v||_max.
    speed_max : float
        Largest horizontal speed command [m/s]. Every output has |v_xy| <= speed_max.
    vspeed_max : float
        Largest vertical speed command [m/s]; |v_z| <= vspeed_max.
    sides : int
        The horizontal speed disc is replaced in the QP by the regular polygon with this
        many sides inscribed in it, turned so that a vertex points along the (biased)
        nominal command: outputs stay inside the disc, and a nominal command inside the
        disc is always inside the polygon, so the skip test below is exact.
    deadlock_angle_deg : float
        A binding pair is head-on when the follower's nominal velocity relative to the
        leader's, v_nom - v0, points within this angle of the other vehicle [deg].
    deadlock_stall : float
        ... and nearly stalled when the barrier allows at most this fraction of the
        nominal approach speed.
    deadlock_bias : float
        Lateral speed added to the nominal command of a head-on, stalled follower,
        to its right (the right-hand rule) [m/s].
    escape_stall : float
        A follower with two or more active rows is trapped when its solution's velocity
        relative to v0 is below this fraction of its nominal one's (docs/safety.md).
    escape_bias : float
        Vertical speed added to a trapped follower's nominal command, away from the
        active rows' vehicles, before one more QP [m/s]. 0 turns the rule off.
    fallback_weight : float
        Weight rho of the squared worst barrier violation in the fallback QP, used when
        a follower's QP is infeasible (e.g. squeezed between two vehicles closer than D,
        or a leader closing faster than the speed set can flee): the speed set is kept
        and all barrier rows are softened by one common slack t >= 0.
    tol : float
        Primal feasibility tolerance of the QP solver on rows normalised to unit
        normal, i.e. in m/s.
    backend : {None, "numba", "numpy"}
        Which code runs a call (``self.backend`` says which was chosen): the compiled
        kernel :func:`ptf_controllers.safety_kernel.safety_filter_into` or the numpy code
        with DAQP, the reference. None (default) takes numba where it is importable and
        ``PTF_MUJOCO_NO_JIT`` is not set; the choice is made once, here.

    Notes
    -----
    A follower whose nominal command satisfies all its rows and the speed set is passed
    through unchanged, without a QP: the QP's minimiser is then v_nom itself. That check
    is vectorised over all followers and vehicles at once.
    """

    def __init__(
        self,
        distance: float = 1.0,
        *,
        kappa: float = 3.0,
        vertical_scale: float | VerticalSpacing = 1.0,
        sensing_range: float | None = None,
        speed_max: float = 6.0,
        vspeed_max: float = 3.0,
        sides: int = 8,
        deadlock_angle_deg: float = 10.0,
        deadlock_stall: float = 0.5,
        deadlock_bias: float = 0.5,
        escape_stall: float = 0.1,
        escape_bias: float = 0.5,
        fallback_weight: float = 1e4,
        tol: float = 1e-9,
        backend: str | None = None,
    ):
        if not distance > 0:
            raise ValueError(f"distance = {distance:g} must be > 0 m")
        if not kappa > 0:
            raise ValueError(f"kappa = {kappa:g} must be > 0 1/s")
        self.vertical_spacing = vertical_scale if isinstance(vertical_scale, VerticalSpacing) else None
        if self.vertical_spacing is not None:
            vertical_scale = self.vertical_spacing.scale(distance)
        if not vertical_scale > 0:
            raise ValueError(f"vertical_scale = {vertical_scale:g} must be > 0")
        if not (speed_max > 0 and vspeed_max > 0):
            raise ValueError(f"speed_max = {speed_max:g}, vspeed_max = {vspeed_max:g} must be > 0 m/s")
        check_polygon_and_deadlock(sides, deadlock_angle_deg, deadlock_bias)
        if not 0 <= deadlock_stall <= 1:
            raise ValueError(f"deadlock_stall = {deadlock_stall:g} must be in [0, 1]")
        if not (0 <= escape_stall <= 1 and escape_bias >= 0):
            raise ValueError(
                f"escape_stall = {escape_stall:g} must be in [0, 1], escape_bias = {escape_bias:g} >= 0 m/s"
            )
        if not fallback_weight > 0:
            raise ValueError(f"fallback_weight = {fallback_weight:g} must be > 0")
        self.distance = float(distance)
        self.kappa = float(kappa)
        self.vertical_scale = float(vertical_scale)
        self.speed_max = float(speed_max)
        self.vspeed_max = float(vspeed_max)
        self.sides = sides
        self.deadlock_cos = math.cos(math.radians(deadlock_angle_deg))
        self.deadlock_stall = float(deadlock_stall)
        self.deadlock_bias = float(deadlock_bias)
        self.escape_stall = float(escape_stall)
        self.escape_bias = float(escape_bias)
        self.fallback_weight = float(fallback_weight)
        self.tol = float(tol)
        self._w = np.array([1.0, 1.0, self.vertical_scale**2])
        self._scaled = self.vertical_scale != 1.0
        if sensing_range is None:
            sensing_range = default_sensing_range(self.distance, self.kappa, self.vertical_scale,
                                                  self.speed_max, self.vspeed_max)
        if not sensing_range > self.distance:
            raise ValueError(f"sensing_range = {sensing_range:g} must be > distance = {self.distance:g} m")
        self.sensing_range = float(sensing_range)
        self._n = -1
        self.report: SafetyReport | None = None
        self._kernel = _load_kernel(backend)
        self.backend = "numpy" if self._kernel is None else "numba"
        """``"numba"`` (compiled kernel) or ``"numpy"`` (reference code) runs a call."""
        self._cfg = self.kernel_config()
        self._counts = np.zeros(3, dtype=np.int64)

    def kernel_config(self) -> np.ndarray:
        """The constants of the compiled filter, laid out as :data:`KERNEL_CONFIG`.

        Returns
        -------
        (K,) float64 ndarray
            K = len(KERNEL_CONFIG); lengths in m, speeds in m/s, kappa in 1/s.
        """
        vals = {
            "distance": self.distance,
            "kappa": self.kappa,
            "vertical_scale": self.vertical_scale,
            "sensing_range": self.sensing_range,
            "speed_max": self.speed_max,
            "vspeed_max": self.vspeed_max,
            "sides": float(self.sides),
            "deadlock_cos": self.deadlock_cos,
            "deadlock_stall": self.deadlock_stall,
            "deadlock_bias": self.deadlock_bias,
            "escape_stall": self.escape_stall,
            "escape_bias": self.escape_bias,
            "fallback_weight": self.fallback_weight,
            "tol": self.tol,
            "w_z": self.vertical_scale**2,
            "scaled": float(self._scaled),
            "distance2": self.distance**2,
            "range2": self.sensing_range**2,
            "speed_xy": self.speed_max**-2 / (1.0 + 1e-12),
            "speed_z": self.vspeed_max**-2 / (1.0 + 1e-12),
            "face_rho": self.speed_max * math.cos(math.pi / self.sides),
            "escape_stall2": self.escape_stall**2,
            "fallback_scale": 1.0 / math.sqrt(self.fallback_weight),
        }
        return np.array([vals[k] for k in KERNEL_CONFIG], dtype=np.float64)

    # ------------------------------------------------------------------ set-up per N
    def _setup(self, n: int) -> None:
        self._n = n
        # rate coefficient per column: the leader (column 0) gets kappa, followers kappa / 2
        self._c = np.full(n + 1, 0.5 * self.kappa)
        self._c[0] = self.kappa
        # offset added to h: -D^2, and +inf on follower i's own column i + 1
        off = np.full((n, n + 1), -self.distance**2)
        off[np.arange(n), np.arange(n) + 1] = _INF
        self._hoff = off
        self._c_half = 0.5 * self._c
        self._range2 = self.sensing_range**2
        # (|v_xy| / speed_max)^2 and (v_z / vspeed_max)^2, with 1e-12 of slack so that a
        # command saturated by the law itself (rounding up by an ulp) passes unchanged
        sm = np.array([[self.speed_max**-2, 0.0], [self.speed_max**-2, 0.0], [0.0, self.vspeed_max**-2]])
        self._speed_m = sm / (1.0 + 1e-12)
        half = self.sides // 2
        ang = np.pi / self.sides + 2.0 * np.pi * np.arange(half) / self.sides  # face normals
        self._face_ang = ang
        self._face_rho = self.speed_max * math.cos(math.pi / self.sides)
        self._H3 = np.eye(3)
        self._none = np.zeros(n, dtype=bool)  # shared by the reports of calls without QPs
        self._none.flags.writeable = False
        self._H4 = np.diag([1.0, 1.0, 1.0, self.fallback_weight])
        # bounds of the QP: [v_x, v_y, v_z] simple bounds, N + 1 barrier rows (one per
        # column; i's own column has a = 0, b = +inf), polygon rows
        k = half
        self._k = k
        bl = np.empty((n, 3 + n + 1 + k))
        bl[:, :2] = -_INF
        bl[:, 2] = -self.vspeed_max
        bl[:, 3 : 4 + n] = -_INF
        bl[:, 4 + n :] = -self._face_rho
        self._bl = bl
        self._bu3 = np.tile([_INF, _INF, self.vspeed_max], (n, 1))
        self._bu_poly = np.full((n, k), self._face_rho)
        self._poly = np.zeros((n, k, 3))

    # ------------------------------------------------------------------ the filter
    def __call__(self, p: np.ndarray, v_nom: np.ndarray, v0: np.ndarray,
                 anchor: np.ndarray | None = None) -> np.ndarray:
        """Filtered commands.

        Parameters
        ----------
        p : (N+1, 3) ndarray
            Measured positions [m], row 0 the leader.
        v_nom : (N, 3) ndarray
            Followers' nominal velocity commands [m/s].
        v0 : (3,) ndarray
            Leader's measured velocity [m/s].
        anchor : (N, 3) ndarray, optional
            The followers' anchor velocities [m/s]. Follower i takes its half of the pair
            (i, j) relative to (a_i + a_j) / 2 instead of v0:
            r_ij^T W (v_i - (a_i + a_j) / 2) >= -(kappa / 4) h_ij. Both followers of a
            pair that use the same two anchors still add up to the pair's full condition,
            and a pair that flies at its anchors is left alone whenever the anchors
            themselves keep the pair's condition (docs/safety.md). None: every anchor is
            v0 (the leader rows always are).

        Returns
        -------
        (N, 3) ndarray
            Filtered commands [m/s]; a new array, equal to v_nom row by row where the
            nominal command already satisfied every constraint. Diagnostics are in
            ``self.report`` (:class:`SafetyReport`).
        """
        n = v_nom.shape[0]
        if n != self._n:
            self._setup(n)
        if n == 0:
            self.report = SafetyReport(0, self._none, 0, 0, self._none, np.empty((0, 1)))
            return v_nom.copy()
        if self._kernel is not None:
            return self._call_kernel(p, v_nom, v0, anchor)
        r = p[1:, None] - p  # r_ij = p_i - p_j, (N, N+1, 3)
        rw = r * self._w if self._scaled else r  # W r_ij
        d2 = np.einsum("ijk,ijk->ij", r, rw)  # ||S r_ij||^2
        h = d2 + self._hoff  # h_ij, +inf on i's own column
        e2 = np.einsum("ijk,ijk->ij", r, r) if self._scaled else d2  # ||r_ij||^2
        if e2.max() > self._range2:
            np.putmask(h, e2 > self._range2, _INF)
        # half the margin of row (i, j): r_ij^T W (v_i - v0) + (c_j / 2) h_ij >= 0
        if anchor is None:
            pair = None
            q = np.matmul(rw, (v_nom - v0)[:, :, None])[..., 0]
        else:  # ... with v0 replaced by the row's anchor
            pair = self.pair_anchors(np.asarray(anchor, dtype=float), v0)
            q = np.einsum("ijk,ijk->ij", rw, v_nom[:, None] - pair)
        q += self._c_half * h
        sq = (v_nom * v_nom) @ self._speed_m
        if q.min() >= 0.0 and sq.max() <= 1.0:
            self.report = SafetyReport(0, self._none, 0, 0, self._none, h)
            return v_nom.copy()
        todo = (q.min(axis=1) < 0.0) | (sq.max(axis=1) > 1.0)
        return self._solve(r, rw, h, q, v_nom, v0, todo, pair)

    @staticmethod
    def pair_anchors(anchor: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """The anchor of every row: (N, N+1, 3), column 0 v0, column j + 1 (a_i + a_j) / 2 [m/s]."""
        n = anchor.shape[0]
        out = np.empty((n, n + 1, 3))
        out[:, 0] = v0
        out[:, 1:] = 0.5 * (anchor[:, None] + anchor[None])
        return out

    def _call_kernel(self, p: np.ndarray, v_nom: np.ndarray, v0: np.ndarray,
                     anchor: np.ndarray | None = None) -> np.ndarray:
        """:meth:`__call__` on the compiled kernel (numba backend), N >= 1."""
        n = self._n
        p = np.ascontiguousarray(p, dtype=np.float64)
        v_nom = np.ascontiguousarray(v_nom, dtype=np.float64)
        v0 = np.ascontiguousarray(v0, dtype=np.float64)
        out = np.empty((n, 3))
        h = np.empty((n, n + 1))
        modified = np.empty(n, dtype=bool)
        deadlock = np.empty(n, dtype=bool)
        counts = self._counts
        if anchor is None:
            passed = self._kernel.safety_filter_into(p, v_nom, v0, self._cfg, out, h, modified, deadlock, counts)
        else:
            anchor = np.ascontiguousarray(anchor, dtype=np.float64)
            passed = self._kernel.safety_filter_anchored_into(p, v_nom, v0, anchor, self._cfg, out, h, modified,
                                                              deadlock, counts)
        if passed:
            self.report = SafetyReport(0, self._none, 0, 0, self._none, h)
        else:
            self.report = SafetyReport(int(counts[0]), modified, int(counts[1]), int(counts[2]), deadlock, h)
        return out

    # ------------------------------------------------------------------ the QPs
    def _solve(self, r, rw, h, q, v_nom, v0, todo, pair=None):
        """QP of each follower in todo, rows a^T v <= b with unit normals a = -W r / ||W r||.

        Every follower gets N + 1 barrier rows, one per column of h: its own column, a
        vehicle beyond the sensing range and a coincident one (no direction to enforce)
        give b = +inf, which the solver ignores. So all followers' QPs are built at once,
        in (N, ...) arrays.
        """
        n = self._n
        nrm = np.einsum("ijk,ijk->ij", rw, rw)
        zero = nrm == 0.0
        np.putmask(nrm, zero, 0.25)
        inv = 0.5 / np.sqrt(nrm)  # 1 / ||2 W r||
        a = rw * (-2.0 * inv)[..., None]
        allow = self._c * h * inv  # approach speed relative to v0 that the row allows
        np.putmask(allow, zero, _INF)
        vn = v_nom.copy()
        deadlock = self._deadlock_bias(vn, a, allow, q, h, v0, todo)
        # speed polygon, a vertex along each (biased) nominal's horizontal direction
        ang = self._face_ang + np.arctan2(vn[:, 1], vn[:, 0])[:, None]
        poly = self._poly
        poly[..., 0] = np.cos(ang)
        poly[..., 1] = np.sin(ang)
        A = np.concatenate((a, poly), axis=1)
        lift = a @ v0 if pair is None else np.einsum("ijk,ijk->ij", a, pair)  # a^T (row's anchor)
        bu = np.concatenate((self._bu3, allow + lift, self._bu_poly), axis=1)
        bl = self._bl
        out = v_nom.copy()
        n_active = n_qp = n_inf = 0
        H3, tol, lo, hi = self._H3, self.tol, 3, 4 + n
        escape = self.escape_bias > 0.0
        for i in np.flatnonzero(todo):
            x, _, flag, info = daqp.solve(H3, -vn[i], A[i], bu[i], bl[i], primal_tol=tol)
            n_qp += 1
            if flag not in _DAQP_OK:
                x, lam = self._fallback(vn[i], A[i], bu[i], bl[i])
                n_qp += 1
                n_inf += 1
            else:
                lam = info["lam"][lo:hi]
                if escape and np.count_nonzero(lam) >= 2:
                    x, lam, extra, used = self._escape(vn[i], v0, x, lam, A[i], bu[i], bl[i])
                    n_qp += extra
                    deadlock[i] |= used
            out[i] = x
            n_active += int(np.count_nonzero(lam))
        self.report = SafetyReport(n_active, todo, n_qp, n_inf, deadlock, h)
        return out

    def _escape(self, vn, v0, x, lam, A, bu, bl):
        """Vertical escape from a trap of two or more active rows (the second deadlock rule).

        When the solution's velocity relative to v0 is below escape_stall of the nominal
        one's (and that is above 0.5 m/s), the nominal command, which drives the follower
        into the trap, is dropped: the QP is solved on v0 + (0, 0, +escape_bias) and on
        v0 + (0, 0, -escape_bias), and the answer that moves faster relative to v0 is
        taken (up on a tie), if it moves faster than the first solution.
        Returns the command, its active rows' multipliers, the extra QPs (0 or 2) and
        whether the escape was taken.
        """
        w = vn - v0
        ww = w @ w
        dx = x - v0
        if not (ww > 0.25 and dx @ dx < self.escape_stall**2 * ww):
            return x, lam, 0, False
        best = None
        for sign in (1.0, -1.0):
            v2 = v0.copy()
            v2[2] += sign * self.escape_bias
            x2, _, flag, info = daqp.solve(self._H3, -v2, A, bu, bl, primal_tol=self.tol)
            if flag in _DAQP_OK:
                d2 = x2 - v0
                if best is None or d2 @ d2 > best[0] * (1.0 + 1e-9):
                    best = (d2 @ d2, x2, info["lam"][3 : 3 + lam.size])
        if best is None or best[0] <= dx @ dx:
            return x, lam, 2, False
        return best[1], best[2], 2, True

    def _fallback(self, vn, A, bu, bl):
        """Infeasible QP: keep the speed set, soften the barrier rows by one common slack
        t >= 0 weighted by rho: min ||v - v_nom||^2 + rho t^2 s.t. a^T v - t <= b."""
        n = self._n + 1
        m = A.shape[0]
        A4 = np.zeros((m, 4))
        A4[:, :3] = A
        A4[:n, 3] = -1.0
        bu4 = np.concatenate((bu[:3], [_INF], bu[3:]))
        bl4 = np.concatenate((bl[:3], [0.0], bl[3:]))
        f4 = np.concatenate((-vn, [0.0]))
        x4, _, flag, info = daqp.solve(self._H4, f4, A4, bu4, bl4, primal_tol=self.tol)
        if flag in _DAQP_OK:
            return x4[:3], info["lam"][4 : 4 + n]
        return np.zeros(3), np.zeros(0)  # not reached: the softened QP is always feasible

    def _deadlock_bias(self, vn, a, allow, q, h, v0, todo) -> np.ndarray:
        """Right-hand rule: add deadlock_bias to the right of the nearest head-on, stalled pair.

        Among follower i's rows that v_nom violates (q < 0), take those where the nominal
        velocity relative to the leader's, w = v_nom - v0, points within deadlock_angle
        of the row's normal a (the direction to the other vehicle, in the metric of S),
        and the row allows at most deadlock_stall of w's approach speed a^T w. For the one
        with the smallest h, the bias is along a x z (to the right of the approach, seen
        from above), or a x x when a is nearly vertical. The right of a_ij is minus the
        right of a_ji, so the two followers of a head-on pair turn apart, and pass each
        other left to left. vn is biased in place.
        """
        n = self._n
        if self.deadlock_bias == 0.0:
            return np.zeros(n, dtype=bool)
        w = vn - v0
        approach = np.einsum("ijk,ik->ij", a, w)
        speed = np.sqrt(np.einsum("ij,ij->i", w, w))[:, None]
        head = (q < 0.0) & (approach > 0.0) & (approach >= self.deadlock_cos * speed)
        head &= allow <= self.deadlock_stall * approach
        head &= todo[:, None]
        biased = head.any(axis=1)
        for i in np.flatnonzero(biased):
            ex, ey, ez = a[i, np.argmin(np.where(head[i], h[i], _INF))]
            right = np.array([ey, -ex, 0.0])  # a x z
            nr = math.hypot(ex, ey)
            if nr < 0.3:  # nearly vertical: a x x instead
                right = np.array([0.0, ez, -ey])
                nr = math.hypot(ez, ey)
            vn[i] += (self.deadlock_bias / nr) * right
        return biased



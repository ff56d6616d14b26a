"""Rotor downwash between vehicles: the force on a vehicle in the wake of another.

The model
---------
By momentum theory the wake of a hovering rotor carries the momentum flux of its thrust:
the air pushed down through the discs leaves with ``J = T`` newtons of momentum per
second (W. Johnson, "Helicopter Theory", 1980, sec. 2.2; J. G. Leishman, "Principles of
Helicopter Aerodynamics", 2nd ed., 2006, sec. 2.2). Below the vehicle the four rotor
jets merge into one round jet that entrains still air: it widens linearly with distance
and its centreline velocity decays as the inverse of the distance while its momentum
flux stays ``T``, the self-similar round jet (S. B. Pope, "Turbulent Flows", 2000,
sec. 5.1). With a Gaussian velocity profile of width ``sigma``::

    u(r, dz) = u_c(dz) exp(-r^2 / (2 sigma^2)),    sigma(dz) = S (dz + z0)
    rho u_c^2 pi sigma^2 = T                       (the momentum flux is the thrust)

A vehicle below takes the momentum flux that crosses its own rotor span (a disc of the
span radius ``R`` about its axis, the jet's momentum density being Gaussian of width
``sigma / sqrt(2)``), as a downward force::

    F = T_upper (1 - exp(-R^2 / sigma^2)) exp(-r^2 / sigma^2)

(``r``: the horizontal distance between the two vehicles' axes; the product form is the
exact disc integral for a coaxial pair and its small-disc limit off axis). Only a vehicle
below another feels it (``dz > 0``), and the wake is taken vertical (near hover; the
upper vehicle's tilt is not followed).

Its two constants
-----------------
The spreading rate ``S`` and the virtual origin ``z0`` are dimensionless in the span
radius (``S``, ``z0 = Z0 R``), so that one fit carries over between vehicles of similar
layout. They are fitted to the forces G. Shi, W. Hönig, Y. Yue and S.-J. Chung measured
between Crazyflie 2.0 quadrotors ("Neural-Swarm: Decentralized Close-Proximity Multirotor
Control Using Learned Interactions", ICRA 2020): about 10 g of downward force on a 34 g
vehicle 0.2 m below another, and 4 g at 0.5 m. With the Crazyflie's span radius of
69 mm (motors 46 mm from the centre, 45 mm propellers), the two figures give
``1 - exp(-R^2/sigma^2)`` = 10/34 and 4/34, hence ``sigma/R`` = 1.695 and 2.822 at
``dz/R`` = 2.90 and 7.25: ``S = 0.259`` and ``Z0 = 3.64``. The fitted jet widens about
three times as fast as a free round jet (Pope's half-width spreading rate 0.094): the
merged wake of four rotors mixes faster than one nozzle's.

For the X2 of this testbed (span radius 0.358 m, 13.0 N hover thrust) the model gives
about 7.4 N directly 0.2 m below another vehicle, 5.8 N at 0.5 m, 3.9 N at 1 m and 2.1 N
at 2 m (tests/test_downwash.py holds these against the formula and the Crazyflie figures
against the fit).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

#: Spreading rate of the wake's width per unit distance below the vehicle [-] (fitted).
SPREAD = 0.259
#: Virtual origin of the wake above the vehicle, in span radii [-] (fitted).
ORIGIN = 3.64
#: Sea-level air density [kg/m^3] (ISA), for the jet velocity.
AIR_DENSITY = 1.225


@dataclass(frozen=True)
class DownwashModel:
    """The wake model above for vehicles of span radius ``span_radius`` [m].

    Attributes
    ----------
    span_radius : float
        Radius of the disc that holds a vehicle's rotors, about its axis [m].
    spread : float
        Width of the wake per metre below the vehicle [-].
    origin : float
        Virtual origin of the wake above the vehicle [m] (``ORIGIN`` span radii).
    """

    span_radius: float
    spread: float = SPREAD
    origin: float | None = None

    def __post_init__(self) -> None:
        if not (self.span_radius > 0 and math.isfinite(self.span_radius)):
            raise ValueError(f"span_radius must be a positive length [m], got {self.span_radius}")
        if not self.spread > 0:
            raise ValueError(f"spread must be > 0, got {self.spread}")
        if self.origin is None:
            object.__setattr__(self, "origin", ORIGIN * self.span_radius)
        if not self.origin > 0:
            raise ValueError(f"origin must be > 0 m, got {self.origin}")

    @classmethod
    def of_model(cls, model, index) -> DownwashModel:
        """The model for a compiled swarm: the span radius of its first vehicle's rotors.

        The span radius is the largest horizontal distance of a rotor geom's centre from
        the body origin plus that rotor disc's radius (geoms ``{vehicle}_rotor{1..4}``).
        """
        import mujoco

        name = index.names[0]
        span = 0.0
        for k in range(1, 5):
            g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{name}_rotor{k}")
            if g < 0:
                raise ValueError(f"geom {name}_rotor{k} is missing (needed for the downwash)")
            span = max(span, math.hypot(*model.geom_pos[g][:2]) + float(max(model.geom_size[g][:2])))
        return cls(span_radius=span)

    @property
    def coefficients(self) -> np.ndarray:
        """(3,) ``spread, origin [m], span_radius [m]``: what the compiled twin takes."""
        return np.array([self.spread, self.origin, self.span_radius])

    def width(self, dz) -> np.ndarray:
        """Width ``sigma`` of the wake ``dz`` [m] below a vehicle [m]."""
        return self.spread * (np.asarray(dz, dtype=float) + self.origin)

    def fraction(self, dz, r) -> np.ndarray:
        """Share of the upper vehicle's thrust pushing down on a vehicle ``dz`` below and ``r`` aside [-].

        Zero where ``dz <= 0`` (not below).
        """
        dz, r = np.broadcast_arrays(np.asarray(dz, dtype=float), np.asarray(r, dtype=float))
        s2 = self.width(np.maximum(dz, 0.0)) ** 2
        share = -np.expm1(-self.span_radius ** 2 / s2) * np.exp(-(r * r) / s2)
        return np.where(dz > 0.0, share, 0.0)

    def jet_velocity(self, dz, thrust) -> np.ndarray:
        """Centreline velocity of the wake ``dz`` [m] below a vehicle of thrust ``thrust`` [N], [m/s].

        From ``rho u_c^2 pi sigma^2 = T``.
        """
        s = self.width(dz)
        return np.sqrt(np.asarray(thrust, dtype=float) / (AIR_DENSITY * np.pi * s * s))

    def forces(self, positions: np.ndarray, thrusts: np.ndarray) -> np.ndarray:
        """(..., M, 3) downwash force on each vehicle [N], world frame.

        Parameters
        ----------
        positions : (..., M, 3) ndarray
            Vehicle positions [m] (leading axes: e.g. the samples of a run).
        thrusts : (..., M) ndarray
            Each vehicle's total rotor thrust [N].
        """
        p = np.asarray(positions, dtype=float)
        dz = p[..., None, :, 2] - p[..., :, None, 2]  # [lower, upper]: how far the upper one is above
        dxy = p[..., None, :, :2] - p[..., :, None, :2]
        r = np.sqrt(np.einsum("...lui,...lui->...lu", dxy, dxy))
        share = self.fraction(dz, r)
        out = np.zeros_like(p)
        out[..., 2] = -np.einsum("...lu,...u->...l", share, np.asarray(thrusts, dtype=float))
        return out


# --- the collision filter's vertical spacing -----------------------------------------------

#: The largest vertical scale the spacing gives (a wake too weak to matter at any distance):
#: the scenario's upper limit of ``safety_vertical_scale`` (the hull's aspect ratio is larger).
SCALE_MAX = 10.0


@functools.lru_cache(maxsize=64)  # (one per inner loop and tracking slope: every flight of a sweep asks alike)
def force_step_peak(kp: float, ki: float, *, setpoint_weight: float, track_gain: float,
                    motor_tau: float = 0.0) -> float:
    """Largest displacement [m] of a tracking vehicle per unit acceleration [m/s^2] stepped onto it.

    The vertical axis of the cascade about hover (``ptf_controllers.inner_design``: a PI
    velocity loop ``a = kp (b v_c - v) + ki int(v_c - v)`` whose thrust reaches the vehicle
    through the rotors' first-order lag ``motor_tau``), under the proportional tracking
    law ``v_c = -k x`` of the reference realisation (``k = track_gain``; 0: the velocity
    loop alone, no position feedback), with a constant acceleration ``f`` added at
    ``t = 0``::

        x' = v,   v' = a_r + f,   a_r' = (a - a_r) / motor_tau,   I' = v_c - v

    Closed-loop transfer from ``f`` to ``x`` (``motor_tau = 0``)::

        X / F = s / (s^3 + kp s^2 + (b kp k + ki) s + ki k)

    The integral action takes the step out (no offset once settled), so the peak of the
    response is what the force costs the tracking. With ``track_gain = 0`` the peak is
    that of ``1 / (s^2 + kp s + ki)``: ``(1 + overshoot) / ki``.

    Returns
    -------
    float
        ``max_t x(t)`` for ``f = 1`` [s^2], from the exact discretisation of the linear
        system (matrix exponential) on 20000 steps over ten times its slowest time constant.
    """
    from scipy.linalg import expm

    kp, ki, b, k, tau = (float(x) for x in (kp, ki, setpoint_weight, track_gain, motor_tau))
    if not (kp > 0 and ki > 0 and 0 <= b <= 1 and k >= 0 and tau >= 0):
        raise ValueError(f"need kp, ki > 0, 0 <= setpoint_weight <= 1, track_gain >= 0, motor_tau >= 0; got "
                         f"{kp}, {ki}, {b}, {k}, {tau}")
    # states (x, v, I, a_r); with motor_tau = 0 the rotor state follows the command at once
    a_cmd = np.array([-kp * b * k, -kp, ki, 0.0])  # kp (b v_c - v) + ki I, v_c = -k x
    di = np.array([-k, -1.0, 0.0, 0.0])  # I' = v_c - v
    if tau > 0:
        a = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], di, (a_cmd - [0.0, 0.0, 0.0, 1.0]) / tau])
        bf = np.array([0.0, 1.0, 0.0, 0.0])
    else:
        a = np.array([[0.0, 1.0, 0.0], [*a_cmd[:3]], di[:3]])
        bf = np.array([0.0, 1.0, 0.0])
    rates = np.abs(np.linalg.eigvals(a).real)
    slowest = float(np.min(rates[rates > 1e-9 * rates.max()]))  # (track_gain = 0: x integrates v, a pole at 0)
    n = 20000
    h = 10.0 / slowest / n
    m = a.shape[0]
    aug = np.zeros((m + 1, m + 1))
    aug[:m, :m], aug[:m, m] = a * h, bf * h
    e = expm(aug)
    phi, gam = e[:m, :m], e[:m, m]
    z = np.zeros(m)
    peak = 0.0
    for _ in range(n):
        z = phi @ z + gam
        peak = max(peak, z[0])
    return peak


def hull_reach(disc_radius: float, half_height: float, tilt: float) -> float:
    """How far a flat hull reaches above (or below) its centre at tilt ``tilt`` [rad] [m]:
    ``disc_radius sin(tilt) + half_height cos(tilt)``."""
    return disc_radius * math.sin(tilt) + half_height * math.cos(tilt)


def vertical_spacing(model: DownwashModel, *, peak: float, gravity: float, reach: float) -> float:
    """The vertical distance [m] at which a vehicle can pass under another and stay clear of it.

    Two like vehicles one above the other, both at the tilt limit: their hulls reach
    ``reach`` towards each other (two :func:`hull_reach`). The upper one's wake (its
    thrust taken as its weight, ``m g``: the model's wake is that of a vehicle near hover,
    vertical) puts ``F = m g q(dz)`` on the lower one (:meth:`DownwashModel.fraction` on
    the axis), a step when it comes under. The push itself takes the lower vehicle away;
    its inner loop's integral action brings it back to its reference. When the wake comes
    off (the upper vehicle moves on, or the lower one leaves the wake sideways), the same
    integral action, no longer opposed, overshoots it upwards, towards the upper vehicle, by
    the response to the opposite step: at most ``F / m * peak`` (:func:`force_step_peak`,
    a linear loop). The spacing leaves the hulls' reach between them after that overshoot,
    the fixed point of::

        dz = reach + g peak q(dz)

    (``q`` falls with ``dz``: one root, between ``reach`` and ``reach + g peak``). The mass
    cancels: the wake's force and the thrust that holds it both scale with the weight. A
    vehicle accelerating at the tilt limit has 1 / cos(tilt_max) of that thrust (1.22 at
    35 deg), but its wake then leans with it and leaves the one below the sooner.

    Off the axis the wake is narrow (``exp(-r^2 / sigma^2)``: 2 % of it beyond two widths,
    1.7 m at 2.5 m below an X2), so a spacing kept at every horizontal offset, as the
    filter's ellipsoid does within its distance D, covers the wake with room.
    """
    from scipy.optimize import brentq

    if not (peak > 0 and gravity > 0 and reach > 0):
        raise ValueError(f"need peak, gravity, reach > 0; got {peak}, {gravity}, {reach}")
    push = gravity * peak

    def gap(dz: float) -> float:
        return dz - reach - push * float(model.fraction(dz, 0.0))

    return float(brentq(gap, reach, reach + push, xtol=1e-12))


def filter_spacing(model: DownwashModel, design, *, gravity: float, track_gain: float, tilt: float,
                   disc_radius: float, half_height: float) -> float:
    """:func:`vertical_spacing` for vehicles flown by the inner loop ``design`` (an
    :class:`~ptf_controllers.inner_design.InnerLoopDesign`: its vertical PI gains, setpoint
    weight and rotor lag) under a tracking law of slope ``track_gain`` [1/s], with flat hulls
    of radius ``disc_radius`` and half-height ``half_height`` [m] tilted to ``tilt`` [rad] [m]."""
    peak = force_step_peak(float(design.vel_kp[2]), float(design.vel_ki[2]),
                           setpoint_weight=float(design.vel_setpoint_weight), track_gain=track_gain,
                           motor_tau=float(design.motor_tau))
    reach = 2.0 * hull_reach(disc_radius, half_height, tilt)
    return vertical_spacing(model, peak=peak, gravity=gravity, reach=reach)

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

from dataclasses import asdict, dataclass

import numpy as np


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
) -> float:
    """Settling time of a realised law on an envelope-limited model of the vehicles [s].

    ``flown`` is a fresh :class:`ptf_mujoco.realise.Flown`, the same command object the
    vehicles fly, evaluated every ``dt``. Each follower is a point mass under the
    translational part of the inner loop ``inner`` (an ``InnerLoopDesign``), reduced to
    what sets its large-signal response: the command clipped to the speed limits, the
    velocity PI with setpoint weight 1 and its conditional anti-windup, the desired
    horizontal acceleration clipped to ``accel_max`` (the tilt limit), and the closed
    attitude loop as a first-order lag of its -3 dB bandwidth between desired and
    actual acceleration. The leader flies its plan exactly; no disturbance. The result
    is the first time after which max_i |xi_i| stays <= settle_tol (inf if not within
    ``horizon``), checked against the simulation over the envelope sweep.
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
    att = -np.expm1(-min(inner.loops["roll"].bandwidth, inner.loops["pitch"].bandwidth) * h / lag_scale)
    law = flown.law
    flown.reset(p - offsets)
    sq = np.empty(n_steps + 1)  # max_i |xi_i|^2; the square root is taken once at the end
    for k in range(n_steps + 1):
        pb = p - offsets
        xi = pb - p0[k]
        sq[k] = np.einsum("ij,ij->i", xi, xi).max()
        if k == n_steps:
            break
        u = flown.command(t[k], dt, law, pb, p0[k], v, v0[k])
        sh = np.hypot(u[:, 0], u[:, 1])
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
            p += h * v
    err = np.sqrt(sq)  # sqrt is monotone and correctly rounded: sqrt of the max = max of the sqrts
    above = np.flatnonzero(err > settle_tol)
    if above.size == 0:
        return 0.0
    return float(t[above[-1] + 1]) if above[-1] + 1 <= n_steps else float("inf")

"""Formation metrics of a run.

Conventions: |xi_i| is the Euclidean norm of follower i's formation error
xi_i = p_i - h_i - p_0 [m]; e(t) = max_i |xi_i(t)| is the formation error of the swarm;
r_i = p_i - p_0 is follower i's position relative to the leader.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .result import RunResult


def formation_error(result: RunResult) -> np.ndarray:
    """(K, N) per-follower error |xi_i(t)| [m]."""
    return np.linalg.norm(result.xi, axis=-1)


def max_error(result: RunResult) -> np.ndarray:
    """(K,) swarm error e(t) = max_i |xi_i(t)| [m]."""
    return formation_error(result).max(axis=1)


def settling_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """First sample time after which ``err`` stays at or below ``tol`` [s].

    0 if it never exceeds tol; inf if it is above tol at the last sample.
    """
    above = np.flatnonzero(err > tol)
    if above.size == 0:
        return float(t[0])
    last = above[-1]
    if last + 1 >= t.size:
        return float("inf")
    return float(t[last + 1])


def detours(result: RunResult, until: float) -> np.ndarray:
    """(N,) each follower's detour [m]: the path it flew relative to the leader beyond the
    distance it made good towards its slot, from t = 0 to the sample at time ``until``.

    detour_i = integral_0^until |d r_i / dt| dt - (|xi_i(0)| - |xi_i(until)|), with r_i
    relative to the leader (the leader's own motion is not a detour) and |xi_i(0)| =
    |r_i(0) - h_i| the straight-line distance from the start to the slot. The path is the
    polyline through the samples. By the triangle inequality it is at least 0, and 0 for a
    flight along the straight line towards the slot at any speed profile; a semicircle
    to the slot gives (pi/2 - 1) times the chord. The made-good term |xi_i(until)| is
    where the flight stops short of its slot: at most settle_tol for a run cut at its
    settling time, so a straight flight is 0 and not -settle_tol.

    Sampling: a polyline through samples ds apart along a path of curvature kappa is
    shorter than the path by about (kappa ds)^2 / 24 of its length (chord against arc,
    per segment kappa^2 ds^3 / 24), which is the metric's only error on exact samples.

    ``until``: a sample time (the settling time), or inf (or nan) for the whole run;
    the path runs to the last sample at or before it.
    """
    r = result.follower_pos - result.leader_pos[:, None, :]  # (K, N, n)
    if r.shape[0] == 0:
        return np.full(r.shape[1], np.nan)
    end = r.shape[0] - 1
    if math.isfinite(until):
        end = max(0, int(np.searchsorted(result.t, until, side="right")) - 1)
    flown = np.linalg.norm(np.diff(r[: end + 1], axis=0), axis=-1).sum(axis=0)
    gap0 = np.linalg.norm(r[0] - result.offsets, axis=-1)
    gap = np.linalg.norm(r[end] - result.offsets, axis=-1)
    return flown - (gap0 - gap)


@dataclass(frozen=True)
class Metrics:
    settling_time: float  # [s]
    settle_tol: float  # [m]
    tp: float | None  # [s]
    max_error_after_tp: float  # max over [tp, end] of e(t) [m]; nan if the run ends before tp
    rms_error_after_tp: float  # sqrt(mean over [tp, end] and followers of |xi_i|^2) [m]; nan likewise
    energy: float  # (1/N) sum_i integral |u_i|^2 dt [m^2/s]
    final_error: float  # e(t_end) [m]
    # max over followers of the detour from t = 0 to the settling time (the whole run
    # where it never settles), :func:`detours` [m]; nan for a summary written without it
    detour: float = math.nan

    def to_dict(self) -> dict:
        return asdict(self)


def compute_metrics(result: RunResult, *, settle_tol: float, tp: float | None, energy: float) -> Metrics:
    """Metrics of one run. ``energy`` comes from the runner, which integrates every step."""
    per = formation_error(result)
    e = per.max(axis=1)
    t_from = tp if tp is not None else 0.0
    mask = result.t >= t_from - 1e-12
    empty = not mask.any()  # the run ended (or failed) before T_p: nothing to judge
    settle = settling_time(result.t, e, settle_tol)
    per_detour = detours(result, settle)
    return Metrics(
        settling_time=settle,
        settle_tol=float(settle_tol),
        tp=None if tp is None else float(tp),
        max_error_after_tp=float("nan") if empty else float(e[mask].max()),
        rms_error_after_tp=float("nan") if empty else float(np.sqrt(np.mean(per[mask] ** 2))),
        energy=float(energy),
        final_error=float(e[-1]),
        detour=float(per_detour.max()) if per_detour.size else math.nan,
    )


def sampling_band(topology, *, c: float, dt: float, d_max: float, u0_max: float, dimension: int) -> float:
    """Width of the error band that a sampled sgn law keeps after settling [m].

    Under zero-order hold with step dt, one step changes delta = H xi by at most
    dt (||H||_inf (c + d_max) + max_i b_i u0_max) per axis, once |delta| is small
    enough that the sig^alpha term is negligible; the sampled law keeps
    |delta_i|_inf within that step, so |xi_i| <= sqrt(n) ||H^{-1}||_inf times it.
    This is the tolerance the kinematic regression tests use: a continuous-time
    result cannot be checked more tightly than the sampling allows.
    """
    H = topology.H
    step = dt * (np.abs(H).sum(axis=1).max() * (c + d_max) + topology.leader_links.max() * u0_max)
    return float(np.sqrt(dimension) * np.abs(np.linalg.inv(H)).sum(axis=1).max() * step)


def min_separation(result: RunResult) -> float:
    """Smallest distance between any two vehicles (leader included) over the run [m]."""
    pos = np.concatenate([result.leader_pos[:, None, :], result.follower_pos], axis=1)  # (K, N+1, n)
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    iu = np.triu_indices(pos.shape[1], k=1)
    return float(d[:, iu[0], iu[1]].min())


def ring_order(offsets: np.ndarray) -> np.ndarray:
    """Order formation slots by angle around their centroid in their best-fit plane.

    Parameters
    ----------
    offsets : (N, 3) ndarray
        Formation offsets h_i.

    Returns
    -------
    (N,) ndarray of int
        Follower indices (0-based) in ring order.
    """
    n = offsets.shape[0]
    centred = offsets - offsets.mean(axis=0)
    if n < 3 or not np.any(centred):
        return np.arange(n)
    # The two leading principal axes span the plane the slots lie closest to.
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    a = centred @ vt[0]
    b = centred @ vt[1] if vt.shape[0] > 1 else np.zeros(n)
    return np.argsort(np.arctan2(b, a), kind="stable")


def induced_power(thrust: np.ndarray, disc_area: np.ndarray, air_density: float) -> np.ndarray:
    """Rotor induced power by momentum theory, summed per vehicle [W].

    P = T^1.5 / sqrt(2 rho A) per rotor, the ideal power to make thrust T with a disc of
    area A in air of density rho (hover momentum theory, e.g. J. G. Leishman, *Principles
    of Helicopter Aerodynamics*, 2nd ed., Cambridge University Press 2006, ch. 2). It
    leaves out profile power and the induced-velocity change of climb or forward flight.

    ``thrust`` (K, V, R) [N], ``disc_area`` (V, R) [m^2], ``air_density`` [kg/m^3];
    returns (K, V). A negative thrust counts as zero.
    """
    t = np.maximum(np.asarray(thrust, dtype=float), 0.0)
    return (t * np.sqrt(t) / np.sqrt(2.0 * air_density * np.asarray(disc_area, dtype=float))).sum(axis=-1)


def power_summary(t: np.ndarray, power: np.ndarray, names, air_density: float) -> dict:
    """Mean and peak induced power per vehicle [W] and its energy [J] over the samples
    (trapezoidal), for the summary."""
    if power.shape[0] < 2:
        energy = np.zeros(power.shape[1])
    else:
        energy = (0.5 * (power[1:] + power[:-1]) * np.diff(t)[:, None]).sum(axis=0)
    span = float(t[-1] - t[0]) if t.size > 1 else 0.0
    mean = energy / span if span > 0 else power.mean(axis=0)
    return {
        "model": "momentum theory, induced power T^1.5 / sqrt(2 rho A) per rotor",
        "air_density": air_density,
        "vehicles": list(names),
        "mean_W": [float(x) for x in mean],
        "peak_W": [float(x) for x in power.max(axis=0)],
        "energy_J": [float(x) for x in energy],
    }


def followers_rotor_energy(power: dict) -> float:
    """The followers' mean rotor energy [J] from a :func:`power_summary` (vehicle 0 is the leader)."""
    energy = power["energy_J"][1:]
    return float(sum(energy) / len(energy))

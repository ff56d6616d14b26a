"""Two-layer realisation of a formation law on vehicles: reference states, then tracking.

Layer 1 runs the formation law exactly on the model it was proved for. Every follower
keeps a *reference state* r_i (formation-corrected, like p_bar_i = p_i - h_i), a single
integrator driven by the law over the same graph:

    dr_i/dt = u_i,   u = law(t, r, p_0)

so follower i uses the references of the followers it receives from and, where
b_i > 0, the leader's measured position. There is no disturbance on r (it is computed),
so Theorem 1 of Ren et al. (Drones 2025, 9(7), 452) applies as stated: with Algorithm
1's gains for a prescribed time T_r, max_i |r_i - p_0| reaches zero by T_r whatever the
start, on any graph with a spanning tree, for a leader with |dp_0/dt|_inf <= u0_max.

Layer 2 is local: each vehicle tracks its own reference with a velocity command

    v_i = w_i + f(r_i - p_bar_i)

where w_i is the reference's mean velocity over the law's interval (its feed-forward)
and f is a braking-limited proportional law: f(e) = k e for |e| <= a / k^2 and
|f(e)| = sqrt(2 a (|e| - a / (2 k^2))) beyond, the speed from which a vehicle with
deceleration a stops at the reference (continuous, with slope k at the joint). A
plain k e would command full speed until |e| = v_max / k and then overshoot: a
vehicle that brakes at a needs v^2 / (2 a) to stop, more than v_max / k for the gains
a quadrotor's inner loop allows.

The reference integrators are advanced over each interval [t, t + dt] with p_0 held,
by explicit Euler substeps no longer than ``h_max`` and, where the law is steep, no
longer than 1 / (s max_i h_ii), s the law's largest slope d u / d delta there. For an
M-matrix H that step keeps I - h S H a non-expansion in the infinity norm (S the
diagonal of slopes), so the discrete reference inherits the law's monotone approach
instead of oscillating about the slot.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from .graph import Topology


@dataclass
class BridgedLinks:
    """Links that receivers no longer hear, bridged by the senders' states predicted forward.

    Receiver i that lost sender j carries on with what it last heard of j, a state s_j
    and its rate w_j at time t0, predicted at constant rate: s_j + (t - t0) w_j. The
    law runs on :meth:`Topology.bridged`, where each lost link's stand-in follower holds
    that prediction (the leader's position, for a lost link from the leader).

    Parameters
    ----------
    links : (K, 2) int array_like
        (receiver, sender) per lost link, vehicle indices (0 = leader).
    full : Topology
        The full graph (N followers); :attr:`topology` is its bridged form (N + K).
    start : (K, n) array_like
        Each sender's last heard state at ``t0`` [m].
    rate : (K, n) array_like
        Its rate [m/s].
    t0 : float
        Time of ``start`` [s].
    """

    links: np.ndarray
    full: Topology
    start: np.ndarray
    rate: np.ndarray
    t0: float
    topology: Topology = field(init=False)
    _laws: dict = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.links = np.asarray(self.links, dtype=int).reshape(-1, 2)
        self.start = np.asarray(self.start, dtype=float)
        self.rate = np.asarray(self.rate, dtype=float)
        if self.start.shape != self.rate.shape or len(self.start) != len(self.links):
            raise ValueError(f"start {self.start.shape} and rate {self.rate.shape} need one row per link "
                             f"({len(self.links)})")
        self.topology = self.full.bridged(self.links)

    def states(self, t: float) -> np.ndarray:
        """(K, n) the predicted states of the lost senders at time t [m]."""
        return self.start + (float(t) - self.t0) * self.rate

    def law(self, law):
        """``law`` on the bridged graph (a shallow copy with :attr:`topology`, kept per law)."""
        key = id(law)
        if key not in self._laws:
            bridged = copy.copy(law)
            bridged.topology = self.topology
            self._laws[key] = (law, bridged)
        return self._laws[key][1]


def braking_gain(e: np.ndarray, k: float, a: float) -> np.ndarray:
    """f(e): the braking-limited proportional tracking law, per row of e.

    Parameters
    ----------
    e : (N, n) ndarray
        Tracking errors r_i - p_bar_i [m].
    k : float
        Slope at zero [1/s].
    a : float
        Deceleration the vehicle is allowed to plan with [m/s^2].

    Returns
    -------
    (N, n) ndarray
        Velocity correction [m/s], parallel to e.
    """
    norm = np.sqrt(np.einsum("ij,ij->i", e, e))
    e_lin = a / (k * k)
    mag = np.where(norm <= e_lin, k * norm, np.sqrt(2.0 * a * np.maximum(norm - 0.5 * e_lin, 0.0)))
    scale = np.divide(mag, norm, out=np.full_like(norm, k), where=norm > 0)
    return e * scale[:, None]


class ReferenceTracking:
    """The two-layer realisation of ``law`` (see the module docstring).

    Parameters
    ----------
    law : callable
        ``law(t, p_bar, p0) -> u`` with a method ``slope(delta)`` giving an upper bound
        on |d u_i / d delta_i| per entry [1/s] (the PTF law with tanh, linear consensus).
    topology : Topology
        The graph the law runs on (the same as the vehicles').
    h_max : float
        Longest Euler substep of the reference integrators [s].
    track_gain : float
        k of the tracking law [1/s].
    brake_accel : float
        a of the tracking law [m/s^2].
    leader_bandwidth : float or None
        Bandwidth omega_f of the alpha-beta tracker that smooths the measured leader
        position before it drives the references [rad/s]; None: the raw measurement.
        The references follow p_0 at the stiffness of the tanh layer, so without it
        position noise reaches their velocity, the feed-forward, divided by dt.
    kernel : callable, optional
        A compiled twin of :meth:`advance` for every law it has a code for
        (``reference_kernel.advance_law``, called with ``reference_kernel.kernel_spec``
        of the law of each interval); a law without one (exact sgn, a user law) runs in
        numpy, the reference. With a kernel, the leader tracker and the tracking law run
        compiled too.
    """

    def __init__(self, law, topology: Topology, *, h_max: float, track_gain: float,
                 brake_accel: float, leader_bandwidth: float | None = None, kernel=None):
        if not h_max > 0:
            raise ValueError(f"h_max = {h_max:g} s must be > 0")
        if not track_gain > 0 or not brake_accel > 0:
            raise ValueError("track_gain [1/s] and brake_accel [m/s^2] must be > 0")
        self.law = law
        self.topology = topology
        self.h_max = float(h_max)
        self.track_gain = float(track_gain)
        self.brake_accel = float(brake_accel)
        self.leader_bandwidth = None if leader_bandwidth is None else float(leader_bandwidth)
        self._p0_est = None
        self._v0_est = None
        self._leader_state = None  # the compiled tracker's (2 n + 1,) state
        self.kernel = kernel
        if kernel is not None:
            from .reference_kernel import braking_gain_into, kernel_spec, leader_estimate_into

            self._braking = braking_gain_into
            self._kernel_spec = kernel_spec
            self._leader_into = leader_estimate_into
        self.r = None
        self.substeps = 0

    def reset(self, p_bar: np.ndarray) -> None:
        """Start the references at the vehicles' (measured) formation-corrected positions."""
        self.r = np.array(p_bar, dtype=float)
        self.substeps = 0
        self._p0_est = None
        self._leader_state = None

    def leader_estimate(self, dt: float, p0: np.ndarray) -> np.ndarray:
        """The measured leader position through the alpha-beta tracker (or as it is).

        A critically damped second-order observer with both poles at -omega_f,
        discretised with alpha = 2 omega_f dt and beta = (omega_f dt)^2: it follows a
        leader at constant velocity without lag, and one accelerating at a with a lag
        of a / omega_f^2. It starts at the first measurement, at rest.
        """
        if self.leader_bandwidth is None:
            return p0
        if self.kernel is not None:
            p0 = np.asarray(p0, dtype=float)
            if self._leader_state is None:
                self._leader_state = np.zeros(2 * p0.shape[0] + 1)
            out = np.empty(p0.shape[0])
            self._leader_into(self._leader_state, p0, self.leader_bandwidth, float(dt), out)
            return out
        if self._p0_est is None:
            self._p0_est = np.array(p0, dtype=float)
            self._v0_est = np.zeros_like(self._p0_est)
            return self._p0_est.copy()
        wdt = self.leader_bandwidth * dt
        predicted = self._p0_est + dt * self._v0_est
        residual = p0 - predicted
        self._p0_est = predicted + 2.0 * wdt * residual
        self._v0_est = self._v0_est + (wdt * wdt / dt) * residual
        return self._p0_est.copy()

    def advance(self, t: float, dt: float, p0: np.ndarray, law=None, bridge: BridgedLinks | None = None) -> np.ndarray:
        """Integrate the references over [t, t + dt] with p0 held; their mean velocity (N, n) [m/s].

        ``law`` replaces the constructor's for this interval (a graph with links dropped).
        With ``bridge``, the law runs on the bridged graph, the lost senders' stand-ins
        held at their predicted states at t (as p0 is held).
        """
        law = self.law if law is None else law
        start = self.r.copy()
        if bridge is None:
            self.r = self._integrate(law, self.r, t, dt, p0, 0)
        else:
            held = bridge.states(t)
            r = np.concatenate([self.r, held])
            self.r = self._integrate(bridge.law(law), r, t, dt, p0, len(held))[: len(start)]
        return (self.r - start) / dt

    def _integrate(self, law, r: np.ndarray, t: float, dt: float, p0: np.ndarray, n_held: int) -> np.ndarray:
        """r advanced over [t, t + dt] under ``law`` (its last ``n_held`` rows held where they are)."""
        topo = law.topology
        spec = None if self.kernel is None else self._kernel_spec(law)
        if spec is not None:
            kind, lp = spec
            r = np.ascontiguousarray(r)
            # the stand-ins' rows of H are zero, and every compiled law is zero at zero error
            self.substeps += self.kernel(kind, topo.H, topo.leader_links, r, np.asarray(p0, dtype=float),
                                         float(t), lp, self.h_max, float(dt))
            return r
        H, b = topo.H, topo.leader_links[:, None]
        dmax = float(np.diag(H).max())
        s = 0.0
        held = r[len(r) - n_held:].copy() if n_held else None
        while s < dt * (1.0 - 1e-12):
            delta = H @ r - b * p0
            steep = float(law.slope(delta).max()) * dmax
            if steep == np.inf:
                raise ValueError("the law's slope bound is infinite: the reference layer needs a bounded slope")
            h = min(dt - s, self.h_max, 1.0 / steep if steep > 0 else np.inf)
            r = r + h * law(t + s, r, p0)
            if held is not None:
                r[len(r) - n_held:] = held
            s += h
            self.substeps += 1
        return r

    def __call__(self, t: float, dt: float, p_bar: np.ndarray, p0: np.ndarray, law=None,
                 bridge: BridgedLinks | None = None) -> np.ndarray:
        """Velocity commands (N, n) [m/s] for the interval [t, t + dt] from measured p_bar and p0
        (``law`` and ``bridge`` as in :meth:`advance`)."""
        p0 = self.leader_estimate(dt, p0)
        if self.kernel is not None:
            correction = np.empty_like(p_bar)
            self._braking(self.r - p_bar, self.track_gain, self.brake_accel, correction)
        else:
            correction = braking_gain(self.r - p_bar, self.track_gain, self.brake_accel)
        return self.advance(t, dt, p0, law, bridge) + correction

    def reference_error(self, p0: np.ndarray) -> np.ndarray:
        """(N,) |r_i - p_0| [m]: how far layer 1 is from the formation."""
        d = self.r - p0
        return np.sqrt(np.einsum("ij,ij->i", d, d))

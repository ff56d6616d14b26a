"""Paced references: the formation reached at a time the user chooses, from any start, along
paths cleared of conflicts between the vehicles before they fly.

The two-layer realisation (:mod:`ptf_controllers.reference`) runs the formation law on
reference states r_i, which reach the formation (r_i = p_0, formation-corrected) by T_r
whatever the start (Theorem 1 of Ren et al., Drones 2025, 9(7), 452), and much sooner in
practice. The vehicles then fly at the pace of their tracking layer and its limits: the
flight is the same at any T_p, and its settling depends on the start.

Pacing puts a time law between the two layers. Each follower tracks

    q_i(t) = r_i(t) + (1 - s) d_i + 4 s (1 - s) c_i,    s = s(t / T_a),

with s the minimum-jerk law s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (zero speed and
acceleration at both ends; N. Hogan, "An organizing principle for a class of voluntary
movements", J. Neuroscience 4(11), 1984), T_a the arrival time, d_i = p_bar_i(0) - p_0(0)
the follower's start relative to the leader (measured once, at the start), and c_i a
via-point (below). The law's references start at the leader (r_i(0) = p_0(0)) and run
eq. 13 as before, so q_i(0) = p_bar_i(0), and from T_a on q_i = r_i: the law decides where
the formation is, the time law when the vehicles arrive. What holds for what flies: the
references stay within the law's band of the leader (they start there; Theorem 1 with
Algorithm 1's gains for T_r <= T_a), so the planned references reach the formation by T_a
from any start; the vehicles track q_i with the tracking layer's lag, which the verdict
previews. The feed-forward is q_i's mean velocity over each law period: the references' and
the time law's, the latter taken ``lead`` ahead (1 / omega_v, the velocity loop's lag at
its bandwidth; the vehicles' velocities follow their commands 0.15-0.24 s late in the
flights, though the linear b = 1 loop's first moment is zero), never the derivative of a
measured state. T_a grows where the paths would ask for more than a share of the vehicles'
speed, climb rate or tilt acceleration relative to the leader (:func:`path_peaks`).

The collision filter takes each follower's half of a pair's barrier relative to the pair's
planned velocities (``SafetyFilter``'s ``anchor``: v_0 plus each one's time-law velocity,
which every follower knows), not the leader's: the halves still add up to the pair's
condition, and pairs whose plans keep it are left alone.

Deconfliction (:func:`plan_via_points`). With the references at the leader, every
vehicle's planned position relative to the leader is (1 - s) a_k + s h_k + 4 s (1 - s) c_k
(a_k its start, h_k its slot, the leader's own row zero), whatever the leader does, so
every pair's relative path is known before the flight. Where a pair closes in to within
the planning distance (in the collision filter's metric) away from its starts and slots,
both push their paths apart at the worst sample, along the direction that opens the pair's
distance fastest, each by half (a follower takes it all against the leader, which does not
cooperate); rounds repeat until no pair closes in within the distance. The rule is the
same for every pair and uses only starts and slots: every follower that measures the
others' starts (the envelope's 12 m lie within a motion-capture volume) runs the same
rounds and gets the same via-points, without messages. The collision filter stays on as
the backstop.
"""

from __future__ import annotations

import numpy as np

from .reference import ReferenceTracking, braking_gain

#: Samples of the time law at which the planner checks each pair's distance.
PLAN_SAMPLES = 201
#: Smallest 4 s (1 - s) at which the planner looks for conflicts (s in [0.08, 0.92]): a
#: closest approach nearer the ends is the starts' or the slots' own spacing, which a
#: via-point cannot change and the filter keeps.
MIN_LEVER = 0.3


def min_jerk(tau) -> tuple[np.ndarray, np.ndarray]:
    """s(tau) and ds/dtau of the minimum-jerk time law, tau clipped to [0, 1]."""
    x = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    s = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    ds = 30.0 * x * x * (1.0 - x) * (1.0 - x)
    return s, ds


def min_jerk_accel(tau) -> np.ndarray:
    """d^2 s / dtau^2 of the minimum-jerk time law, tau clipped to [0, 1]."""
    x = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return 60.0 * x * (1.0 + x * (-3.0 + 2.0 * x))


def path_peaks(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, bumps: np.ndarray,
               samples: int = PLAN_SAMPLES) -> tuple[float, float, float]:
    """The paced paths' largest horizontal speed, vertical speed and horizontal acceleration
    relative to the leader, ([m/s], [m/s], [m/s^2]): they scale as 1 / T_a, 1 / T_a and 1 / T_a^2.

    The acceleration of (1 - s) a + s h + 4 s (1 - s) c is
    s'' (h - a + 4 (1 - 2 s) c) - 8 s'^2 c (time derivatives).
    """
    s, pos, vel = relative_paths(t_arrive, rel_starts, slots, bumps, samples)
    tau = np.linspace(0.0, 1.0, samples)
    sdd = (min_jerk_accel(tau) / t_arrive**2)[:, None, None]
    sd = (min_jerk(tau)[1] / t_arrive)[:, None, None]
    s3 = s[:, None, None]
    acc = sdd * (slots - rel_starts + 4.0 * (1.0 - 2.0 * s3) * bumps) - 8.0 * sd * sd * bumps
    return (float(np.hypot(vel[..., 0], vel[..., 1]).max()), float(np.abs(vel[..., 2]).max()),
            float(np.hypot(acc[..., 0], acc[..., 1]).max()))


def relative_paths(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, bumps: np.ndarray,
                   samples: int = PLAN_SAMPLES) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paced paths relative to the leader, and their velocities, on a time grid.

    Vehicle k (row 0 the leader: start, slot and via-point zero) is at
    (1 - s) a_k + s h_k + 4 s (1 - s) c_k relative to the leader.

    Returns
    -------
    s : (S,) the time law on the grid; pos, vel : (S, K, 3) [m], [m/s].
    """
    t = np.linspace(0.0, t_arrive, samples)
    s, ds = min_jerk(t / t_arrive)
    sd = ds / t_arrive  # ds/dt [1/s]
    s3, sd3 = s[:, None, None], sd[:, None, None]
    lever = 4.0 * s3 * (1.0 - s3)
    pos = (1.0 - s3) * rel_starts + s3 * slots + lever * bumps
    vel = sd3 * (slots - rel_starts + 4.0 * (1.0 - 2.0 * s3) * bumps)
    return s, pos, vel


def closing_clearance(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, bumps: np.ndarray,
                      distance: float, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How far each pair's planned paths keep outside the planning distance while they close in.

    For the pair (j, k), with r = p_j - p_k in the metric diag(w): min over the time grid of
    |r|_W - distance where the pair closes in (d|r|_W/dt < 0), over the stretch where a
    via-point can move the pair (4 s (1 - s) >= MIN_LEVER: away from the starts and the
    slots, whose spacing the scenario sets); negative where the plan would bring the pair
    within the distance. A pair that opens asks nothing, however close.

    Returns
    -------
    margin : (K, K) [m] (inf on the diagonal and for pairs that never close in within reach);
    worst : (K, K) int, the grid index of the worst sample; direction : (S, K, K, 3),
    W r / |W r| at every sample (the way that opens the pair's distance fastest).
    """
    s, pos, vel = relative_paths(t_arrive, rel_starts, slots, bumps)
    live = 4.0 * s * (1.0 - s) >= MIN_LEVER
    r = pos[:, :, None] - pos[:, None]  # (S, K, K, 3)
    rv = vel[:, :, None] - vel[:, None]
    wr = r * w
    norm = np.sqrt(np.einsum("...k,...k->...", r, wr))
    closing = np.einsum("...k,...k->...", wr, rv) < 0.0
    m = norm - distance
    m[~(live[:, None, None] & closing)] = np.inf
    k = len(rel_starts)
    m[:, np.arange(k), np.arange(k)] = np.inf
    worst = m.argmin(axis=0)
    wn = np.sqrt(np.einsum("...k,...k->...", wr, wr))
    return np.take_along_axis(m, worst[None], axis=0)[0], worst, wr / np.maximum(wn, 1e-12)[..., None]


def plan_via_points(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, distance: float,
                    w: np.ndarray, *, step: float = 0.05, rounds: int = 200, max_via: float = 3.0
                    ) -> tuple[np.ndarray, list[tuple[int, int]], int]:
    """Via-points that keep every pair of paced paths outside ``distance`` while it closes in.

    Each round, every pair whose :func:`closing_clearance` is negative pushes its two paths
    apart at its worst sample, along W r / |W r| there: each follower by ``step`` / 2 over
    the lever 4 s (1 - s) (the via-point's share of the path at that sample), the leader
    not at all (a follower yields to it in full). The rounds repeat until no pair is left or
    ``rounds`` are spent; a follower whose via-point has reached ``max_via`` moves no more
    (the filter takes what is left).

    Parameters
    ----------
    t_arrive : float
        T_a [s].
    rel_starts, slots : (K, 3) ndarray
        Starts and slots relative to the leader, row 0 the leader itself (zeros) [m].
    distance : float
        The planning distance [m], in the metric diag(w).
    w : (3,) ndarray
        The metric's diagonal (the filter's diag(1, 1, s^2)).

    Returns
    -------
    bumps : (K, 3) ndarray
        c_k [m] (row 0 zero).
    conflicts : list of (j, k)
        The pairs that closed in within the distance without via-points (0 = the leader).
    left : int
        Pairs that still do.
    """
    k = len(rel_starts)
    bumps = np.zeros((k, 3))
    iu = np.triu_indices(k, 1)
    margin, worst, grad = closing_clearance(t_arrive, rel_starts, slots, bumps, distance, w)
    conflicts = [(int(a), int(b)) for a, b in zip(*iu) if margin[a, b] < 0]
    s_grid = min_jerk(np.linspace(0.0, 1.0, PLAN_SAMPLES))[0]
    for _ in range(rounds):
        big = np.linalg.norm(bumps, axis=1) >= max_via
        bad = (margin[iu] < 0) & ~big[iu[0]] & ~big[iu[1]]
        if not bad.any():
            break
        a, b = iu[0][bad], iu[1][bad]
        idx = worst[a, b]
        g = grad[idx, a, b]  # (P, 3): opens the pair's distance
        sv = s_grid[idx]
        lever = np.maximum(4.0 * sv * (1.0 - sv), MIN_LEVER)
        share = np.where(a == 0, 0.0, 0.5)[:, None]  # the leader keeps its path
        push = (step / lever)[:, None] * g
        np.add.at(bumps, a, share * push)
        np.add.at(bumps, b, -(1.0 - share) * push)
        bumps[0] = 0.0
        margin, worst, grad = closing_clearance(t_arrive, rel_starts, slots, bumps, distance, w)
    left = int(np.sum(margin[iu] < 0))
    return bumps, conflicts, left


class PacedTracking(ReferenceTracking):
    """The reference realisation with paced references (see the module docstring).

    Takes :class:`ReferenceTracking`'s parameters and

    Parameters
    ----------
    t_arrive : float
        T_a, when the planned references reach the law's [s].
    offsets : (N, n) ndarray
        The formation offsets h_i [m] (for the planner).
    distance : float or None
        The planning distance [m] in the metric diag(``metric``); None: no deconfliction.
    metric : (3,) array_like
        The metric's diagonal (the collision filter's).
    """

    def __init__(self, law, topology, *, t_arrive: float, offsets: np.ndarray, distance: float | None = None,
                 metric=(1.0, 1.0, 1.0), **kw):
        super().__init__(law, topology, **kw)
        if not t_arrive > 0:
            raise ValueError(f"t_arrive = {t_arrive:g} s must be > 0")
        self.t_pace = self.t_arrive = float(t_arrive)
        #: The planned paths' largest horizontal speed relative to the leader [m/s]; T_a grows
        #: where they would exceed it (None: no limit). The leader's own speed is not taken off:
        #: the vehicles start at rest whatever its plan says, so the flight and the verdict's
        #: preview (whose leader flies its plan from the start) would plan differently.
        self.speed_limit = None
        #: ... the largest vertical speed [m/s] and horizontal acceleration [m/s^2] likewise.
        self.vspeed_limit = None
        self.accel_limit = None
        #: How far ahead the time law's velocity is fed forward [s]: the velocity loop's lag
        #: (the first moment of its step response, ``VehicleEnvelope.velocity_lag``); 0: none.
        self.lead = 0.0
        self.offsets = np.asarray(offsets, dtype=float)
        self.distance = None if distance is None else float(distance)
        self.metric = np.asarray(metric, dtype=float)
        #: The time law's velocity over the last period, relative to the leader (N, n) [m/s]:
        #: what every follower knows of every other's plan (the collision filter's anchors).
        self.pace_velocity = None
        self.start = None
        self.bumps = None
        #: What the planner found at the start (updated in place at the first call).
        self.plan: dict = {}

    def reset(self, p_bar: np.ndarray) -> None:
        super().reset(p_bar)
        self.start = np.array(p_bar, dtype=float)
        self.bumps = None
        self.plan.clear()

    def _plan(self, p0: np.ndarray) -> None:
        """The plan, at the first law period: the start relative to the leader, the via-points
        and the arrival time; the law's references start at the leader."""
        n, dim = self.start.shape
        self.lead_offset = self.start - p0  # d_i = p_bar_i(0) - p_0(0)
        self.r = np.repeat(np.asarray(p0, dtype=float)[None], n, axis=0)
        self.bumps = np.zeros((n, dim))
        conflicts: list = []
        left = 0
        self.t_arrive = self.t_pace
        plan3 = self.distance is not None and dim == 3
        rel = np.vstack([np.zeros(dim), self.lead_offset + self.offsets])  # row 0: the leader
        slots = np.vstack([np.zeros(dim), self.offsets])
        limits = (self.speed_limit, self.vspeed_limit, self.accel_limit)
        for _ in range(4):
            if plan3:
                bumps, conflicts, left = plan_via_points(self.t_arrive, rel, slots, self.distance, self.metric)
                self.bumps = bumps[1:]
            if dim != 3 or all(x is None for x in limits):
                break
            peaks = path_peaks(self.t_arrive, rel, slots, np.vstack([np.zeros(dim), self.bumps]))
            # speeds scale as 1 / T_a, the acceleration as 1 / T_a^2
            stretch = max([1.0] + [(p / lim) ** (1.0 / e) for p, lim, e in zip(peaks, limits, (1, 1, 2))
                                   if lim is not None])
            if stretch <= 1.0 + 1e-12:
                break
            self.t_arrive *= stretch
        self.plan.update(t_arrive=self.t_arrive, t_pace=self.t_pace, lead=self.lead,
                         deconfliction="via_points" if plan3 else "none",
                         planning_distance=self.distance, conflicts=[list(c) for c in conflicts],
                         conflicts_left=left, max_via_point=float(np.linalg.norm(self.bumps, axis=1).max()))

    def time_law(self, t: float) -> np.ndarray:
        """(1 - s) d_i + 4 s (1 - s) c_i: what the time law adds to the references at t (N, n) [m]."""
        s, _ = min_jerk(t / self.t_arrive)
        return (1.0 - s) * self.lead_offset + (4.0 * s * (1.0 - s)) * self.bumps

    def planned(self, t: float, r: np.ndarray | None = None) -> np.ndarray:
        """q_i(t) = r_i + (1 - s) d_i + 4 s (1 - s) c_i, the planned references (N, n) [m]."""
        return (self.r if r is None else r) + self.time_law(t)

    def __call__(self, t: float, dt: float, p_bar: np.ndarray, p0: np.ndarray, law=None, bridge=None,
                 v0: np.ndarray | None = None) -> np.ndarray:
        """:meth:`ReferenceTracking.__call__` on the planned references. The first call plans,
        from ``p_bar``'s starts and the measured leader ``p0`` (``v0``, the leader's measured
        velocity, is accepted for the realisation's call and not used)."""
        if self.bumps is None:
            self._plan(np.asarray(p0, dtype=float))
        p0 = self.leader_estimate(dt, p0)
        correction = braking_gain(self.planned(t) - p_bar, self.track_gain, self.brake_accel)
        r = self.r.copy()  # advance() moves the references in place
        self.advance(t, dt, p0, law, bridge)
        # the time law's velocity ``lead`` ahead: the velocity loop answers a smooth command
        # that much late (the first moment of its step response), so the vehicles are on
        # q_i, not behind it, when the time law ends
        lead = self.lead
        self.pace_velocity = (self.time_law(t + dt + lead) - self.time_law(t + lead)) / dt
        return (self.r - r) / dt + self.pace_velocity + correction

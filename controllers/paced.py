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
speed, climb rate or tilt acceleration, their own: the path's plus the leader's planned
motion, which every follower is told (:func:`path_peaks`, :func:`arrival_time`).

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

Rotor wash (:func:`wake_exposure`). Where the vehicles fly in each other's wakes, the same
rounds also move apart, sideways across their relative motion, every pair whose paths put
the lower vehicle in more than a share of the upper one's wake: a vehicle under another
needs that much more thrust for as long as it stays there, which grows with T_a.
"""

from __future__ import annotations

import time

import numpy as np

from .reference import ReferenceTracking, braking_gain

#: Samples of the time law at which the planner checks each pair's distance.
PLAN_SAMPLES = 201
#: The wake rounds' via-points are kept only where they delay the arrival by at most this
#: share of T_a (the bisection's tolerance), and leave no more pairs within the planning
#: distance than the plan without them: a vehicle's time in another's wake costs thrust in
#: proportion to T_a, so it is worth a detour on a long arrival, not a later one on a short,
#: and never a pair brought closer. Their pushes stop at via-points as large as the planning
#: distance (``plan_via_points``'s ``wake_via``).
WAKE_DELAY = 1e-3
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
               samples: int = PLAN_SAMPLES, leader=None) -> tuple[float, float, float]:
    """The paced paths' largest horizontal speed, vertical speed and horizontal acceleration
    ([m/s], [m/s], [m/s^2]).

    Without ``leader`` they are relative to the leader and scale as 1 / T_a, 1 / T_a and
    1 / T_a^2. With ``leader``, a callable t (S,) -> (velocity (S, 3), acceleration (S, 3))
    of the leader's planned motion, they are the followers' own (the relative path's plus the
    leader's), what the vehicles' limits bound.

    The acceleration of (1 - s) a + s h + 4 s (1 - s) c is
    s'' (h - a + 4 (1 - 2 s) c) - 8 s'^2 c (time derivatives).
    """
    s, pos, vel = relative_paths(t_arrive, rel_starts, slots, bumps, samples)
    tau = np.linspace(0.0, 1.0, samples)
    sdd = (min_jerk_accel(tau) / t_arrive**2)[:, None, None]
    sd = (min_jerk(tau)[1] / t_arrive)[:, None, None]
    s3 = s[:, None, None]
    acc = sdd * (slots - rel_starts + 4.0 * (1.0 - 2.0 * s3) * bumps) - 8.0 * sd * sd * bumps
    if leader is not None:
        v0, a0 = leader(tau * t_arrive)
        vel = vel[:, 1:] + np.asarray(v0, dtype=float)[:, None]  # the followers' rows
        acc = acc[:, 1:] + np.asarray(a0, dtype=float)[:, None]
    return (float(np.hypot(vel[..., 0], vel[..., 1]).max()), float(np.abs(vel[..., 2]).max()),
            float(np.hypot(acc[..., 0], acc[..., 1]).max()))


def arrival_time(t_pace: float, rel_starts: np.ndarray, slots: np.ndarray, bumps: np.ndarray, limits,
                 leader=None, *, rtol: float = 1e-4) -> float:
    """The earliest T_a >= ``t_pace`` [s] at which the paced paths keep within ``limits``.

    ``limits`` = (horizontal speed [m/s], vertical speed [m/s], horizontal acceleration
    [m/s^2]), each None for no limit; ``leader`` as in :func:`path_peaks`. Relative to the
    leader the peaks scale as 1 / T_a and 1 / T_a^2, so the stretch is exact in one step;
    with the leader's motion added it is found by bisection to ``rtol``, on the rule that a
    later arrival asks for no more. Where the leader alone asks for more than a limit no T_a
    keeps within it, and the latest searched, 4 x ``t_pace``, is returned.
    """
    def over(t):
        peaks = path_peaks(t, rel_starts, slots, bumps, leader=leader)
        return max([1.0] + [(p / lim) ** (1.0 / e) for p, lim, e in zip(peaks, limits, (1, 1, 2))
                            if lim is not None])

    stretch = over(t_pace)
    if stretch <= 1.0 + 1e-12:
        return float(t_pace)
    if leader is None:  # speeds scale as 1 / T_a, the acceleration as 1 / T_a^2
        return float(t_pace * stretch)
    lo, hi = t_pace, t_pace * stretch
    while over(hi) > 1.0 + 1e-12 and hi < 4.0 * t_pace:
        lo, hi = hi, min(2.0 * hi, 4.0 * t_pace)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if over(mid) > 1.0 + 1e-12 else (lo, mid)
    return float(hi)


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


def wake_exposure(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, bumps: np.ndarray,
                  wake, share_max: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """How much of each vehicle's wake the planned paths put on the vehicles below it.

    ``wake`` = (spread, origin [m], span radius [m]): the rotor-wash model every vehicle
    flies in (``ptf_mujoco.vehicle.downwash.DownwashModel.coefficients``): vehicle u at
    height dz > 0 above vehicle l and r beside it pushes l down with the share
    (1 - exp(-R^2 / sigma^2)) exp(-r^2 / sigma^2) of its thrust, sigma = spread (dz + origin).
    Over the stretch a via-point can move (4 s (1 - s) >= MIN_LEVER), as
    :func:`closing_clearance`.

    Returns
    -------
    share : (K, K) the largest share of u's thrust on l, indexed [u, l] (0 where u is never
    above l); worst : (K, K) int, its grid index; direction : (K, K, 3), there, the horizontal
    unit vector across the pair's relative horizontal motion on u's side (pushing u along it
    and l against it takes l out of the wake sideways; along the motion would only move the
    crossing in time): the part of p_u - p_l across the motion, or where that is nil
    (straight through) the motion turned left, or p_u - p_l itself where the pair does not
    move sideways; need : (K, K) [m], how much farther apart along ``direction`` the pair
    must be there for the share to be ``share_max`` (0 where it is already; all 0 without
    ``share_max``).
    """
    spread, origin, span = (float(x) for x in wake)
    s, pos, vel = relative_paths(t_arrive, rel_starts, slots, bumps)
    live = 4.0 * s * (1.0 - s) >= MIN_LEVER
    r = pos[:, :, None] - pos[:, None]  # (S, K, K, 3): [u, l] -> p_u - p_l
    dz = r[..., 2]
    rh2 = r[..., 0] ** 2 + r[..., 1] ** 2
    sig2 = (spread * (np.maximum(dz, 0.0) + origin)) ** 2
    share = np.where(dz > 0.0, -np.expm1(-span * span / sig2) * np.exp(-rh2 / sig2), 0.0)
    share[~live] = 0.0
    worst = share.argmax(axis=0)
    # the direction, only where it is asked for: at each pair's worst sample
    k = len(rel_starts)
    u, lo = np.meshgrid(np.arange(k), np.arange(k), indexing="ij")
    rw = pos[worst, u] - pos[worst, lo]  # (K, K, 3)
    vw = vel[worst, u] - vel[worst, lo]
    rh = rw.copy()
    rh[..., 2] = 0.0
    vw[..., 2] = 0.0
    vn = np.linalg.norm(vw, axis=-1)[..., None]
    vhat = vw / np.maximum(vn, 1e-12)
    along = np.einsum("...k,...k->...", rh, vhat)
    across = rh - along[..., None] * vhat
    an = np.linalg.norm(across, axis=-1)[..., None]
    left = np.stack([-vhat[..., 1], vhat[..., 0], np.zeros((k, k))], axis=-1)
    moving = vn > 1e-9
    rn = np.linalg.norm(rh, axis=-1)[..., None]
    still = np.where(rn > 1e-6, rh / np.maximum(rn, 1e-12), [1.0, 0.0, 0.0])
    direction = np.where(moving, np.where(an > 1e-6, across / np.maximum(an, 1e-12), left), still)
    top = np.take_along_axis(share, worst[None], axis=0)[0]
    need = np.zeros((k, k))
    if share_max is not None:
        # the distance beside at which the share is share_max, at this height: r^2 = sigma^2 ln(A / share_max)
        sw = np.take_along_axis(sig2, worst[None], axis=0)[0]
        amp = -np.expm1(-span * span / sw)
        r_need2 = sw * np.log(np.maximum(amp / share_max, 1.0))
        a2 = np.where(moving[..., 0], along * along, 0.0)  # what the push does not change
        gone = np.where(moving[..., 0], an[..., 0], rn[..., 0])
        need = np.where(top > share_max, np.sqrt(np.maximum(r_need2 - a2, 0.0)) - gone, 0.0)
        need = np.maximum(need, 0.0)
    return top, worst, direction, need


def plan_via_points(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, distance: float,
                    w: np.ndarray, *, step: float = 0.05, rounds: int = 200, max_via: float = 3.0,
                    wake=None, wake_share: float | None = None, wake_via: float | None = None
                    ) -> tuple[np.ndarray, list[tuple[int, int]], int]:
    """Via-points that keep every pair of paced paths outside ``distance`` while it closes in,
    and, with ``wake``, every vehicle out of the strongest part of the others' wakes.

    Each round, every pair whose :func:`closing_clearance` is negative pushes its two paths
    apart at its worst sample, along W r / |W r| there: each follower by ``step`` / 2 over
    the lever 4 s (1 - s) (the via-point's share of the path at that sample), the leader
    not at all (a follower yields to it in full). With ``wake`` (as :func:`wake_exposure`
    takes it) and ``wake_share``, every pair whose :func:`wake_exposure` is above
    ``wake_share`` of the upper one's thrust pushes apart the same way, sideways (the wake is
    narrow and long: a vehicle leaves it sideways), by what :func:`wake_exposure` says it
    takes at the worst sample plus ``step``. The rounds repeat until no pair
    is left or ``rounds`` are spent; a follower whose via-point has reached ``max_via``
    moves no more (the filter takes what is left), and none moves for a wake once its
    via-point has reached ``wake_via`` (default ``max_via``): a wake that will not let go
    (a vehicle coming down onto another) must not use up the room the distance needs.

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
        The pairs that closed in within the distance without via-points (0 = the leader),
        then (with ``wake``) the ordered pairs (upper, lower) whose wake was above the share.
    left : int
        Pairs that still do (either way).
    """
    k = len(rel_starts)
    bumps = np.zeros((k, 3))
    iu = np.triu_indices(k, 1)
    off = ~np.eye(k, dtype=bool)
    washing = wake is not None and wake_share is not None

    def assess(bumps):
        out = closing_clearance(t_arrive, rel_starts, slots, bumps, distance, w)
        return out + (wake_exposure(t_arrive, rel_starts, slots, bumps, wake, wake_share) if washing
                      else (None,) * 4)

    margin, worst, grad, wash, wworst, wdir, wneed = assess(bumps)
    conflicts = [(int(a), int(b)) for a, b in zip(*iu) if margin[a, b] < 0]
    if washing:
        conflicts += [(int(a), int(b)) for a, b in zip(*np.nonzero(off & (wash > wake_share)))]
    s_grid = min_jerk(np.linspace(0.0, 1.0, PLAN_SAMPLES))[0]
    for _ in range(rounds):
        sizes = np.linalg.norm(bumps, axis=1)
        big = sizes >= max_via
        bad = (margin[iu] < 0) & ~big[iu[0]] & ~big[iu[1]]
        a, b = iu[0][bad], iu[1][bad]
        idx = worst[a, b]
        g = grad[idx, a, b]  # (P, 3): opens the pair's distance
        size = np.full(a.size, step)
        if washing:  # (upper, lower) pairs in each other's wake: apart sideways, by what it takes
            far = sizes >= (max_via if wake_via is None else wake_via)
            ua, lb = np.nonzero(off & (wash > wake_share) & ~far[:, None] & ~far[None, :])
            a, b = np.concatenate([a, ua]), np.concatenate([b, lb])
            idx = np.concatenate([idx, wworst[ua, lb]])
            g = np.concatenate([g, wdir[ua, lb]])
            size = np.concatenate([size, wneed[ua, lb] + step])  # (need >= 0)
        if a.size == 0:
            break
        sv = s_grid[idx]
        lever = np.maximum(4.0 * sv * (1.0 - sv), MIN_LEVER)
        # the leader keeps its path: a follower yields in full, on either side of the pair
        share = np.where(a == 0, 0.0, np.where(b == 0, 1.0, 0.5))[:, None]
        push = (size / lever)[:, None] * g
        np.add.at(bumps, a, share * push)
        np.add.at(bumps, b, -(1.0 - share) * push)
        bumps[0] = 0.0
        margin, worst, grad, wash, wworst, wdir, wneed = assess(bumps)
    left = int(np.sum(margin[iu] < 0)) + (int(np.sum(off & (wash > wake_share))) if washing else 0)
    return bumps, conflicts, left



#: The ways a paced tracker plans its via-points: the distributed rounds every follower runs
#: (:func:`plan_via_points`) or one joint optimisation (:func:`plan_via_points_centralised`).
DECONFLICTIONS = ("via_points", "centralised")


def plan_via_points_centralised(t_arrive: float, rel_starts: np.ndarray, slots: np.ndarray, distance: float,
                                w: np.ndarray, *, max_via: float = 3.0, rounds: int = 12, maxiter: int = 100,
                                add_margin: float = 0.02, info: dict | None = None
                                ) -> tuple[np.ndarray, list[tuple[int, int]], int]:
    """Via-points from one joint optimisation over every follower's: the least total squared
    via-point size that keeps every closing pair outside ``distance``.

    What it optimises: the via-points c_1 ... c_N (the leader's zero) minimising
    sum_k |c_k|^2, which is 15 / 8 of the planned paths' total squared deviation from their
    straight lines, integrated over s (the deviation is 4 s (1 - s) c_k, and the integral of
    (4 s (1 - s))^2 over [0, 1] is 8 / 15), subject to |c_k| <= ``max_via`` and to the
    constraint set :func:`closing_clearance` evaluates: at every grid sample where a pair
    closes in and 4 s (1 - s) >= MIN_LEVER, |p_j - p_k|_W >= ``distance``.

    How: SLSQP (scipy.optimize) from the distributed plan (:func:`plan_via_points`), on an
    active set of samples: each round adds, for every pair that comes within ``add_margin``
    of the distance (or inside it), its worst sample, solves (at most ``maxiter`` SLSQP
    iterations), and checks the answer on the whole grid; it stops when no pair is inside,
    or after ``rounds`` rounds. The time it takes is bounded by ``rounds`` x ``maxiter``
    iterations, not by a clock, so the same starts give the same plan on any machine. A
    sample in the active set is kept at the distance even where the solution turns the pair
    there to opening (a little stricter than the constraint set). The problem is not convex
    (each constraint keeps a pair outside a ball), so the answer is a local optimum.

    What it assumes: one planner that knows every start, a ground station that measures them,
    plans and sends each follower its via-point before the flight (the distributed planner
    needs no messages). It falls back to the distributed plan, and says so in ``info``, where
    the optimisation leaves a pair inside the distance or a via-point beyond ``max_via``, and
    keeps the distributed plan where that is clear and no larger.

    Parameters and returns as :func:`plan_via_points`; ``info`` (a dict, filled in when
    given): ``status`` ("optimised", "kept the distributed plan: ..." or "fell back to the
    distributed plan: ..."), ``rounds``, ``iterations`` (SLSQP's, over all rounds),
    ``active`` (samples in the active set), ``objective`` and ``distributed_objective``
    (sum |c_k|^2 [m^2] of the two plans).
    """
    from scipy.optimize import minimize

    k = len(rel_starts)
    iu = np.triu_indices(k, 1)
    dist_bumps, conflicts, dist_left = plan_via_points(t_arrive, rel_starts, slots, distance, w, max_via=max_via)
    out = {} if info is None else info
    out.clear()
    dist_obj = float(np.sum(dist_bumps**2))
    out.update(rounds=0, iterations=0, active=0, objective=dist_obj, distributed_objective=dist_obj)
    if not conflicts:  # nothing to deconflict: no via-points, as the distributed plan
        out["status"] = "optimised"
        return dist_bumps, conflicts, dist_left
    s = min_jerk(np.linspace(0.0, 1.0, PLAN_SAMPLES))[0]
    lever = 4.0 * s * (1.0 - s)
    base = (1.0 - s)[:, None, None] * rel_starts + s[:, None, None] * slots  # (S, K, 3), no via-points
    target = distance + 1e-6  # a hair outside, so that the grid check reads it clear
    nv = 3 * (k - 1)

    def full(x):
        return np.vstack([np.zeros(3), x.reshape(k - 1, 3)])

    active: set[tuple[int, int, int]] = set()

    def add_worst(bumps):
        margin, worst, _ = closing_clearance(t_arrive, rel_starts, slots, bumps, distance, w)
        m = margin[iu]
        for a, b in zip(iu[0][m < add_margin], iu[1][m < add_margin]):
            active.add((int(worst[a, b]), int(a), int(b)))
        return int(np.sum(m < 0.0))

    add_worst(np.zeros((k, 3)))
    add_worst(dist_bumps)
    x = dist_bumps[1:].ravel().copy()
    left = dist_left
    for rnd in range(rounds):
        idx, a, b = (np.array(v) for v in zip(*sorted(active)))
        lev = lever[idx][:, None]
        r0 = base[idx, a] - base[idx, b]  # (P, 3)

        def cons(x, idx=idx, a=a, b=b, lev=lev, r0=r0):
            c = full(x)
            r = r0 + lev * (c[a] - c[b])
            pair = np.sqrt(np.einsum("pk,k,pk->p", r, w, r)) - target
            return np.concatenate([pair, max_via**2 - np.sum(c[1:] ** 2, axis=1)])

        def jac(x, a=a, b=b, lev=lev, r0=r0):
            c = full(x)
            r = r0 + lev * (c[a] - c[b])
            g = lev * (r * w) / np.maximum(np.sqrt(np.einsum("pk,k,pk->p", r, w, r)), 1e-9)[:, None]
            jp = np.zeros((len(a), k, 3))
            np.add.at(jp, (np.arange(len(a)), a), g)
            np.add.at(jp, (np.arange(len(a)), b), -g)
            jv = np.zeros((k - 1, k - 1, 3))
            jv[np.arange(k - 1), np.arange(k - 1)] = -2.0 * c[1:]
            return np.vstack([jp[:, 1:].reshape(len(a), nv), jv.reshape(k - 1, nv)])

        res = minimize(lambda x: float(x @ x), x, jac=lambda x: 2.0 * x, method="SLSQP",
                       constraints=[{"type": "ineq", "fun": cons, "jac": jac}],
                       options={"maxiter": maxiter, "ftol": 1e-10})
        x = res.x
        out["rounds"] = rnd + 1
        out["iterations"] += int(res.nit)
        before = len(active)
        left = add_worst(full(x))
        if left == 0 or len(active) == before:
            break
    bumps = full(x)
    out["active"] = len(active)
    out["objective"] = float(np.sum(bumps**2))
    too_big = bool(np.any(np.linalg.norm(bumps, axis=1) > max_via + 1e-6))
    if left or too_big:
        why = f"{left} pair(s) inside the distance" if left else "a via-point beyond max_via"
        out["status"] = f"fell back to the distributed plan: {why} after {out['rounds']} rounds"
        out["objective"] = dist_obj
        return dist_bumps, conflicts, dist_left
    if dist_left == 0 and dist_obj <= out["objective"]:
        out["status"] = "kept the distributed plan: the optimisation found none smaller"
        out["objective"] = dist_obj
        return dist_bumps, conflicts, dist_left
    out["status"] = "optimised"
    return bumps, conflicts, 0


def extra_length(rel_starts: np.ndarray, slots: np.ndarray, bumps: np.ndarray, samples: int = 2001) -> np.ndarray:
    """How much longer each planned path relative to the leader is than the straight line from
    its start to its slot (K,) [m]: the polyline through ``samples`` points of
    (1 - s) a_k + s h_k + 4 s (1 - s) c_k over s in [0, 1], less |h_k - a_k|."""
    s = np.linspace(0.0, 1.0, samples)[:, None, None]
    pos = (1.0 - s) * rel_starts + s * slots + 4.0 * s * (1.0 - s) * bumps
    length = np.linalg.norm(np.diff(pos, axis=0), axis=2).sum(axis=0)
    return length - np.linalg.norm(slots - rel_starts, axis=1)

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
    deconfliction : str
        "via_points" (:func:`plan_via_points`, the distributed rounds) or "centralised"
        (:func:`plan_via_points_centralised`, a ground station's joint optimisation).
    """

    def __init__(self, law, topology, *, t_arrive: float, offsets: np.ndarray, distance: float | None = None,
                 metric=(1.0, 1.0, 1.0), deconfliction: str = "via_points", **kw):
        super().__init__(law, topology, **kw)
        if not t_arrive > 0:
            raise ValueError(f"t_arrive = {t_arrive:g} s must be > 0")
        if deconfliction not in DECONFLICTIONS:
            raise ValueError(f"deconfliction = {deconfliction!r} is not one of {', '.join(DECONFLICTIONS)}")
        self.deconfliction = deconfliction
        self.t_pace = self.t_arrive = float(t_arrive)
        #: The planned paths' largest horizontal speed [m/s] (the followers' own with
        #: ``leader_plan``, else relative to the leader); T_a grows where they would exceed it
        #: (None: no limit).
        self.speed_limit = None
        #: ... the largest vertical speed [m/s] and horizontal acceleration [m/s^2] likewise.
        self.vspeed_limit = None
        self.accel_limit = None
        #: The leader's planned motion, t (S,) -> (velocity (S, 3), acceleration (S, 3)): with it the
        #: limits bound the followers' own speeds and acceleration (path plus leader), without it
        #: the paths relative to the leader.
        self.leader_plan = None
        #: How far ahead the time law's velocity is fed forward [s]: the velocity loop's lag at
        #: its bandwidth, 1 / omega_v (set by the realisation); 0: none.
        self.lead = 0.0
        #: The rotor wash the vehicles fly in, (spread, origin [m], span radius [m]) as
        #: :func:`wake_exposure` takes it, and the largest share of a vehicle's thrust its wake
        #: may put on another below it along the planned paths (:func:`plan_via_points`);
        #: None: the plan does not look at the wakes.
        self.wake = None
        self.wake_share = None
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
        central = self.deconfliction == "centralised"
        info: dict = {}
        clock = time.perf_counter()
        # the plan's geometry does not depend on T_a (its grid is uniform in t / T_a): plan once,
        # at the pace's arrival time, then stretch T_a to the vehicles' limits
        if plan3 and central:
            bumps, conflicts, left = plan_via_points_centralised(self.t_arrive, rel, slots, self.distance,
                                                                 self.metric, info=info)
            self.bumps = bumps[1:]
        washing = plan3 and not central and self.wake is not None and self.wake_share is not None

        def arrive(bumps):
            if dim == 3 and any(x is not None for x in limits):
                return arrival_time(self.t_pace, rel, slots, bumps, limits, self.leader_plan)
            return self.t_pace

        def inside(bumps):  # pairs the plan leaves within the distance (plan_via_points' ``left`` without wakes)
            margin = closing_clearance(self.t_pace, rel, slots, bumps, self.distance, self.metric)[0]
            return int(np.sum(margin[np.triu_indices(len(rel), 1)] < 0))

        kept = False
        if washing:  # the wakes too, where that neither delays the arrival nor leaves a pair inside
            wash_bumps, wash_conflicts, wash_left = plan_via_points(
                self.t_arrive, rel, slots, self.distance, self.metric, wake=self.wake, wake_share=self.wake_share,
                wake_via=self.distance)
            t_wash, wash_inside = arrive(wash_bumps), inside(wash_bumps)
            # (no plan arrives before the pace's, nor leaves fewer than none inside)
            kept = t_wash <= self.t_pace * (1.0 + WAKE_DELAY) and wash_inside == 0
        if plan3 and not central and not kept:
            bumps, conflicts, left = plan_via_points(self.t_arrive, rel, slots, self.distance, self.metric)
            self.bumps, self.t_arrive = bumps[1:], arrive(bumps)
            kept = washing and t_wash <= self.t_arrive * (1.0 + WAKE_DELAY) and wash_inside <= left
        elif not kept:
            self.t_arrive = arrive(np.vstack([np.zeros(dim), self.bumps]))
        if kept:
            self.bumps, conflicts, left, self.t_arrive = wash_bumps[1:], wash_conflicts, wash_left, t_wash
        elapsed = time.perf_counter() - clock  # (the planner and the arrival)
        every = np.vstack([np.zeros(dim), self.bumps])  # the via-points with the leader's row (zero)
        self.plan.update(t_arrive=self.t_arrive, t_pace=self.t_pace, lead=self.lead,
                         # the bounds T_a kept to, on the vehicles' own motion or relative to the leader
                         path_limits=[None if x is None else float(x) for x in limits],
                         limits_frame="own" if self.leader_plan is not None else "leader",
                         deconfliction=self.deconfliction if plan3 else "none",
                         # the wake's share the plan kept to (None: not looked at, or dropped
                         # because keeping to it would have delayed the arrival: wake_kept False)
                         wake_share=self.wake_share if kept else None, wake_kept=kept if washing else None,
                         planning_distance=self.distance, conflicts=[list(c) for c in conflicts],
                         conflicts_left=left, max_via_point=float(np.linalg.norm(self.bumps, axis=1).max()))
        if plan3:
            # the plan's size: sum |c_k| [m], and how much longer the planned paths relative to
            # the leader are than straight lines, summed over the followers [m]; the planner's
            # wall-clock time [s], a record, not a result
            self.plan.update(via_point_total=float(np.linalg.norm(self.bumps, axis=1).sum()),
                             extra_length=float(extra_length(rel, slots, every).sum()),
                             planner_time=float(elapsed))
        if plan3 and central:
            self.plan.update(planner_status=info.get("status", ""), planner_rounds=info.get("rounds", 0),
                             planner_iterations=info.get("iterations", 0))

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
        # about that much late (1 / omega_v), so the vehicles are on q_i, not behind it, when
        # the time law ends
        lead = self.lead
        self.pace_velocity = (self.time_law(t + dt + lead) - self.time_law(t + lead)) / dt
        return (self.r - r) / dt + self.pace_velocity + correction

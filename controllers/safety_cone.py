"""Collision-cone safety filter on the followers' velocity commands: a decentralised
CBF-QP whose barrier acts only when a pair's relative velocity points into the cone of
directions that lead to a collision.

The idea of a barrier on the collision cone is that of M. Tayal, R. Singh, J. Keshavan and
S. Kolathaya, "Control barrier functions in dynamic UAVs for kinematic obstacle avoidance:
a collision cone approach" (American Control Conference 2024; arXiv:2303.15871, 2023), flown
there on Crazyflies; the reciprocal split of a pair's condition between its two vehicles is
that of velocity obstacles, J. van den Berg, S. J. Guy, M. Lin and D. Manocha, "Reciprocal
n-body collision avoidance", ISRR 2011 (each takes half of the avoidance), and of the
distance filter this module sits beside (:mod:`ptf_controllers.safety`, Wang, Ames and
Egerstedt 2017). The derivation below is written for these vehicles.

Model
-----
The followers are velocity-commanded. Their velocity loop is taken as a first-order lag of
time constant tau = 1 / omega_v (omega_v = 7.4 rad/s on the X2 at setpoint weight 1)::

    p_i' = v_i,      v_i' = (u_i - v_i) / tau,

u_i the command, v_i the measured velocity. The leader does not run the filter; its
acceleration is unknown to the followers and is taken as zero (assumption A2 below), which
is the same as saying its "command" is its measured velocity, u_0 = v_0.

Metric: as in the distance filter, S = diag(1, 1, s) scales the vertical axis (W = S^2),
and the safe distance is ||S r|| >= D. Write, for a pair (i, j),

    rho = S (p_i - p_j),   omega = S (v_i - v_j),   sigma = sqrt(|rho|^2 - D^2).

The barrier (collision cone)
----------------------------
With the relative velocity held, the pair collides (in the metric of S) iff -omega points
within the half-angle phi_c of the cone from i round j's ball, cos phi_c = sigma / |rho|.
With phi the angle between -omega and rho, rho . omega = -|rho| |omega| cos phi, so

    h = rho . omega + |omega| sigma = |omega| (sigma - |rho| cos phi)

is >= 0 exactly when -omega lies outside the cone (cos phi <= cos phi_c): Tayal et al.'s
C3BF. It is defined where |rho| > D and omega != 0. Where h >= 0 and |rho| reaches D,
sigma = 0 and h = rho . omega >= 0: the pair is not closing, so keeping h >= 0 keeps
|rho| >= D.

Its rate: dh/dt = (dh/drho) . rho' + (dh/domega) . omega', with rho' = omega and

    dh/drho   = omega + |omega| rho / sigma,
    dh/domega = rho + sigma omega / |omega| =: g.

Through the lag, omega' = S (u_i - u_j - (v_i - v_j)) / tau. With c = S g,

    dh/dt = |omega|^2 + |omega| (rho . omega) / sigma + c . (u_i - u_j - w) / tau,

w = v_i - v_j. The condition dh/dt >= -kappa_c h is then one row, linear in the commands:

    c . (u_i - u_j) >= beta,      beta = c . w - tau (|omega|^2 + |omega| (rho . omega) / sigma + kappa_c h).

For the pair (j, i) rho, omega and g change sign and h, sigma and beta do not, so c_ji = -c_ij,
beta_ji = beta_ij: one condition per pair.

Split between two followers. With a common anchor velocity a (the same for both), follower
i enforces c_ij . (u_i - a) >= beta / 2 and follower j enforces c_ji . (u_j - a) >= beta / 2;
with c_ji = -c_ij their sum is c_ij . (u_i - u_j) >= beta, the pair's row, for any a. As in the
distance filter, a is the leader's measured velocity v_0 (``anchor=None``) or, given the
followers' anchors a_k, the pair's mean (a_i + a_j) / 2. Against the leader, follower i takes
all of it: c_i0 . (u_i - v_0) >= beta_i0 (u_0 = v_0, A2).

Fallback to the distance barrier. Where |rho| <= (1 + 1e-9) D the cone is undefined (a pair
already at or inside D), and where |omega| < ``min_speed`` its gradient g is not (it turns
with omega's direction, and at omega = 0 h = 0 for every command). There the row is the
distance filter's, on the command-level integrator: 2 (W r) . (u_i - a) >= -kappa_j h_d,
h_d = |rho|^2 - D^2, kappa_j = kappa against the leader and kappa / 2 against a follower.

The QP. Follower i solves min ||u - v_nom_i||^2 over its rows (unit normals, as in the
distance filter) and its speed set: |u_z| <= vspeed_max and the regular polygon inscribed in
the disc |u_xy| <= speed_max, a vertex along the (biased) nominal's horizontal direction, so
that a nominal command that keeps every row passes through bit for bit. An infeasible QP
keeps the speed set and softens every barrier row by one common slack t >= 0, weight
``fallback_weight`` (the distance filter's fallback). A right-hand bias (the distance
filter's first deadlock rule) resolves the exactly symmetric head-on pair, where c is
radial and the projection only brakes: on a violated row whose nominal relative velocity
v_nom_i - a points within ``deadlock_angle_deg`` of the other vehicle, ``deadlock_bias``
is added to the right of the approach.

Assumptions
-----------
A1. The velocity loop is a first-order lag of tau; the real loop (a cascade with rotor lag
    and a tilt limit) is only about that, and the command is held for a law period, so the
    row holds at the samples, not between them.
A2. The leader's acceleration is zero in the leader rows (it is not measured); a leader that
    accelerates by a_0 adds -g . S a_0 to dh/dt (omega' = S ((u_i - v_i) / tau - a_0)), which
    the rows do not see. The hexagon leader's acceleration is about 2 m/s^2 at most.
A3. The followers know each other's measured positions and velocities (the filter's ``p``
    and ``v``), as the distance filter knows positions.
A4. The vehicles beyond ``sensing_range`` are ignored. A pair that enters the range deep
    inside its cone at high speed needs a large correction at once; the QP's fallback then
    softens the rows rather than fail.
A5. No vertical escape (the distance filter's second deadlock rule) is implemented here.
A6. (mode "either" only) The followers know each other's nominal commands.

Call::

    v_safe = filt(p, v_nom, v0, anchor=None, v=v)   # v (N, 3): the followers' measured velocities

``filt.report`` is a :class:`ptf_controllers.safety.SafetyReport` (h the distance barrier
h_d); ``filt.cone`` is the (N, N+1) bool mask of the rows that were cone rows, ``filt.cone_h``
the cone barrier h there (+inf elsewhere) [m^2/s].
"""

from __future__ import annotations

import math

import daqp
import numpy as np

from .safety import _DAQP_OK, SafetyReport, check_polygon_and_deadlock, default_sensing_range

_INF = math.inf


class ConeFilter:
    """Decentralised collision-cone CBF-QP filter on velocity commands (module docstring).

    Parameters
    ----------
    distance : float
        Safety distance D in the metric of S [m].
    tau : float
        Time constant of the velocity loop, 1 / omega_v [s].
    kappa_cone : float
        Rate kappa_c of the cone barrier, dh/dt >= -kappa_c h [1/s].
    kappa : float
        Rate of the distance barrier rows of the fallback region [1/s].
    vertical_scale : float
        s in S = diag(1, 1, s).
    sensing_range : float or None
        Euclidean distance beyond which a vehicle is ignored [m]. None: the distance filter's
        rule at rate min(kappa, kappa_cone) (the distance beyond which no distance row binds).
    speed_max, vspeed_max : float
        The speed set: |u_xy| <= speed_max, |u_z| <= vspeed_max [m/s].
    sides : int
        Sides of the polygon inscribed in the horizontal speed disc (even, >= 4).
    min_speed : float
        Relative speed |S (v_i - v_j)| below which a pair takes the distance row [m/s]. The
        default 0.3 m/s is about tau |a_0|max (0.135 s x 2.2 m/s^2 for the hexagon leader), the
        relative velocity the lag alone leaves behind an accelerating leader (A2): below it the
        direction of the relative velocity, which the cone row acts on, is lag and noise.
    mode : {"cone", "either"}
        "cone": the rows above. "either": a pair is left alone when the pair's cone condition
        holds at both nominal commands (it will pass clear) or its distance condition does;
        otherwise the distance row is enforced (A6: the followers know each other's nominal
        commands; the leader's is its measured velocity).
    deadlock_angle_deg, deadlock_bias : float
        The right-hand rule: head-on within this angle [deg], bias [m/s] (0 turns it off).
    fallback_weight : float
        Weight of the squared common slack of an infeasible QP.
    tol : float
        Primal tolerance of DAQP on the unit-normal rows [m/s].
    """

    backend = "numpy"

    def __init__(self, distance: float = 1.0, *, tau: float = 1.0 / 7.4, kappa_cone: float = 7.4,
                 kappa: float = 3.0, vertical_scale: float = 1.0, sensing_range: float | None = None,
                 speed_max: float = 6.0, vspeed_max: float = 3.0, sides: int = 8, min_speed: float = 0.3,
                 deadlock_angle_deg: float = 10.0, deadlock_bias: float = 0.5, fallback_weight: float = 1e4,
                 tol: float = 1e-9, mode: str = "cone"):
        if mode not in ("cone", "either"):
            raise ValueError(f"mode = {mode!r} must be 'cone' or 'either'")
        self.mode = mode
        for name, val in (("distance", distance), ("tau", tau), ("kappa_cone", kappa_cone), ("kappa", kappa),
                          ("vertical_scale", vertical_scale), ("speed_max", speed_max),
                          ("vspeed_max", vspeed_max), ("min_speed", min_speed), ("fallback_weight", fallback_weight)):
            if not (val > 0 and math.isfinite(val)):
                raise ValueError(f"{name} = {val!r} must be finite and > 0")
        check_polygon_and_deadlock(sides, deadlock_angle_deg, deadlock_bias)
        self.distance = float(distance)
        self.tau = float(tau)
        self.kappa_cone = float(kappa_cone)
        self.kappa = float(kappa)
        self.vertical_scale = float(vertical_scale)
        self.speed_max = float(speed_max)
        self.vspeed_max = float(vspeed_max)
        self.sides = sides
        self.min_speed = float(min_speed)
        self.deadlock_cos = math.cos(math.radians(deadlock_angle_deg))
        self.deadlock_bias = float(deadlock_bias)
        self.fallback_weight = float(fallback_weight)
        self.tol = float(tol)
        self._s = np.array([1.0, 1.0, self.vertical_scale])
        if sensing_range is None:  # the distance filter's rule, at the smaller rate
            sensing_range = default_sensing_range(self.distance, min(self.kappa, self.kappa_cone),
                                                  self.vertical_scale, self.speed_max, self.vspeed_max)
        if not sensing_range > self.distance:
            raise ValueError(f"sensing_range = {sensing_range:g} must be > distance = {self.distance:g} m")
        self.sensing_range = float(sensing_range)
        self._n = -1
        self.report: SafetyReport | None = None
        self.cone: np.ndarray | None = None
        self.cone_h: np.ndarray | None = None

    # ------------------------------------------------------------------ set-up per N
    def _setup(self, n: int) -> None:
        self._n = n
        self._share = np.full(n + 1, 0.5)  # a follower takes half of a pair's row, all of the leader's
        self._share[0] = 1.0
        own = np.zeros((n, n + 1), dtype=bool)
        own[np.arange(n), np.arange(n) + 1] = True
        self._own = own
        self._none = np.zeros(n, dtype=bool)
        self._none.flags.writeable = False
        half = self.sides // 2
        self._face_ang = np.pi / self.sides + 2.0 * np.pi * np.arange(half) / self.sides
        self._face_rho = self.speed_max * math.cos(math.pi / self.sides)
        self._speed_m = np.array([[self.speed_max**-2, 0.0], [self.speed_max**-2, 0.0],
                                  [0.0, self.vspeed_max**-2]]) / (1.0 + 1e-12)
        bl = np.empty(3 + n + 1 + half)
        bl[:2] = -_INF
        bl[2] = -self.vspeed_max
        bl[3 : 4 + n] = -_INF
        bl[4 + n :] = -self._face_rho
        self._bl = bl
        self._H3 = np.eye(3)
        self._H4 = np.diag([1.0, 1.0, 1.0, self.fallback_weight])

    # ------------------------------------------------------------------ rows
    def rows(self, p: np.ndarray, v0: np.ndarray, v: np.ndarray, anchor: np.ndarray | None = None):
        """Every follower's barrier rows, n . u_i >= lb, before normalisation.

        Returns
        -------
        normal : (N, N+1, 3) ndarray
            n_ij: the cone row's c_ij = S g_ij, or the distance row's 2 W r_ij [m or m^2/s].
        lb : (N, N+1) ndarray
            The row's bound on n . u_i (the anchor's term and the follower's share included);
            +inf-free: rows to ignore (own column, beyond range, coincident) have normal 0, lb -inf.
        cone : (N, N+1) bool ndarray
            Which rows are cone rows.
        h_d : (N, N+1) ndarray
            The distance barrier |S r|^2 - D^2 [m^2]; +inf on the own column and beyond range.
        h_c : (N, N+1) ndarray
            The cone barrier where ``cone``, else +inf [m^2/s].
        """
        n = v.shape[0]
        if n != self._n:
            self._setup(n)
        s = self._s
        r = p[1:, None] - p  # r_ij = p_i - p_j, (N, N+1, 3)
        rho = r * s
        V = np.vstack([v0, v])
        w = v[:, None] - V  # v_i - v_j, measured
        om = w * s
        d2 = np.einsum("ijk,ijk->ij", rho, rho)
        e2 = np.einsum("ijk,ijk->ij", r, r)
        D2 = self.distance**2
        h_d = d2 - D2
        ignore = self._own | (e2 > self.sensing_range**2) | (d2 == 0.0)
        h_d[ignore] = _INF
        on = np.sqrt(np.einsum("ijk,ijk->ij", om, om))
        cone = (d2 > D2 * (1.0 + 1e-9)) & (on >= self.min_speed) & ~ignore
        sig = np.sqrt(np.where(cone, d2 - D2, 1.0))
        onz = np.where(cone, on, 1.0)
        ro = np.einsum("ijk,ijk->ij", rho, om)
        h_c = np.where(cone, ro + on * sig, _INF)
        g = rho + (sig / onz)[..., None] * om  # dh/domega
        c = g * s  # row normal in command space
        term1 = on * on + on * ro / sig
        beta = np.einsum("ijk,ijk->ij", c, w) - self.tau * (term1 + self.kappa_cone * np.where(cone, h_c, 0.0))
        pair = self._pair(r, v0, anchor)
        # distance rows: 2 W r . (u_i - a) >= -kappa_j h_d, kappa_j = kappa share-weighted
        dn = 2.0 * rho * s
        normal = np.where(cone[..., None], c, dn)
        share = self._share
        lb_cone = share * beta
        lb_dist = -self.kappa * share * np.where(ignore, 0.0, h_d)
        lb = np.where(cone, lb_cone, lb_dist) + np.einsum("ijk,ijk->ij", normal, pair)
        normal[ignore] = 0.0
        lb[ignore] = -_INF
        return normal, lb, cone, h_d, h_c

    # ------------------------------------------------------------------ the filter
    def __call__(self, p: np.ndarray, v_nom: np.ndarray, v0: np.ndarray, anchor: np.ndarray | None = None,
                 v: np.ndarray | None = None) -> np.ndarray:
        """Filtered commands (N, 3) [m/s]: ``p`` (N+1, 3) positions (row 0 the leader), ``v_nom``
        (N, 3) nominal commands, ``v0`` (3,) the leader's measured velocity, ``anchor`` (N, 3) or
        None (see the module docstring), ``v`` (N, 3) the followers' measured velocities (required)."""
        if v is None:
            raise ValueError("ConeFilter needs the followers' measured velocities v (N, 3)")
        p = np.asarray(p, dtype=float)
        v_nom = np.asarray(v_nom, dtype=float)
        v0 = np.asarray(v0, dtype=float)
        v = np.asarray(v, dtype=float)
        n = v_nom.shape[0]
        if n == 0:
            self.report = SafetyReport(0, np.zeros(0, bool), 0, 0, np.zeros(0, bool), np.empty((0, 1)))
            return v_nom.copy()
        normal, lb, cone, h_d, h_c = self.rows(p, v0, v, anchor)
        self.cone, self.cone_h = cone, h_c
        q = np.einsum("ijk,ik->ij", normal, v_nom) - lb  # margin of each row at the nominal, >= 0 holds
        if self.mode == "either" and cone.any():
            normal, lb, q = self._either(p, v_nom, v0, anchor, normal, lb, q, cone)
        sq = (v_nom * v_nom) @ self._speed_m
        if q.min() >= 0.0 and sq.max() <= 1.0:
            self.report = SafetyReport(0, self._none, 0, 0, self._none, h_d)
            return v_nom.copy()
        todo = (q.min(axis=1) < 0.0) | (sq.max(axis=1) > 1.0)
        nrm = np.sqrt(np.einsum("ijk,ijk->ij", normal, normal))
        zero = nrm == 0.0
        inv = 1.0 / np.where(zero, 1.0, nrm)
        a = -normal * inv[..., None]  # a . u <= b, unit normals
        b = np.where(zero, _INF, -lb * inv)
        vn = v_nom.copy()
        deadlock = self._deadlock_bias(vn, a, b, q, h_d, cone & (self.mode == "cone"), p, v0, anchor, todo)
        ang = self._face_ang + np.arctan2(vn[:, 1], vn[:, 0])[:, None]
        poly = np.zeros((n, ang.shape[1], 3))
        poly[..., 0] = np.cos(ang)
        poly[..., 1] = np.sin(ang)
        A = np.concatenate((a, poly), axis=1)
        bu = np.concatenate((np.tile([_INF, _INF, self.vspeed_max], (n, 1)), b,
                             np.full((n, ang.shape[1]), self._face_rho)), axis=1)
        out = v_nom.copy()
        n_active = n_qp = n_inf = 0
        for i in np.flatnonzero(todo):
            x, _, flag, info = daqp.solve(self._H3, -vn[i], A[i], bu[i], self._bl, primal_tol=self.tol)
            n_qp += 1
            if flag not in _DAQP_OK:
                x, lam = self._fallback(vn[i], A[i], bu[i])
                n_qp += 1
                n_inf += 1
            else:
                lam = info["lam"][3 : 4 + n]
            out[i] = x
            n_active += int(np.count_nonzero(lam))
        self.report = SafetyReport(n_active, todo, n_qp, n_inf, deadlock, h_d)
        return out

    def _either(self, p, v_nom, v0, anchor, normal, lb, q, cone):
        """Mode "either": the distance rows, less those of pairs whose cone condition holds at the
        pair's nominal commands (the pair's margin: follower i's half plus follower j's half at
        v_nom_j, or the whole row against the leader at u_0 = v_0)."""
        n = v_nom.shape[0]
        U = np.vstack([v0, v_nom])
        # pair margin: q_ij (i's half at v_nom_i) + q_ji (j's half at v_nom_j); the leader's row is whole
        pair_q = q.copy()
        pair_q[:, 1:] += q[:, 1:].T
        clear = cone & (pair_q >= 0.0)
        normal_d, lb_d = self._distance_rows(p, v0, anchor, n)
        normal = np.where(clear[..., None], 0.0, normal_d)
        lb = np.where(clear, -_INF, lb_d)
        q = np.einsum("ijk,ik->ij", normal, U[1:]) - lb
        return normal, lb, q

    def _distance_rows(self, p, v0, anchor, n):
        """The distance rows of every pair (the fallback rows of :meth:`rows`), ignored pairs zeroed."""
        s = self._s
        r = p[1:, None] - p
        rho = r * s
        d2 = np.einsum("ijk,ijk->ij", rho, rho)
        e2 = np.einsum("ijk,ijk->ij", r, r)
        ignore = self._own | (e2 > self.sensing_range**2) | (d2 == 0.0)
        pair = self._pair(r, v0, anchor)
        dn = 2.0 * rho * s
        lb = -self.kappa * self._share * np.where(ignore, 0.0, d2 - self.distance**2) \
            + np.einsum("ijk,ijk->ij", dn, pair)
        dn[ignore] = 0.0
        lb[ignore] = -_INF
        return dn, lb

    @staticmethod
    def _pair(r, v0, anchor):
        """Every row's anchor (N, N+1, 3): v0 against the leader, (a_i + a_j) / 2 (or v0) against a follower."""
        if anchor is None:
            return np.broadcast_to(v0, r.shape)
        anchor = np.asarray(anchor, dtype=float)
        pair = np.empty_like(r)
        pair[:, 0] = v0
        pair[:, 1:] = 0.5 * (anchor[:, None] + anchor[None])
        return pair

    def _fallback(self, vn, A, bu):
        """Infeasible QP: the speed set kept, the barrier rows softened by one common slack t >= 0."""
        n = self._n + 1
        m = A.shape[0]
        A4 = np.zeros((m, 4))
        A4[:, :3] = A
        A4[:n, 3] = -1.0
        bu4 = np.concatenate((bu[:3], [_INF], bu[3:]))
        bl4 = np.concatenate((self._bl[:3], [0.0], self._bl[3:]))
        x4, _, flag, info = daqp.solve(self._H4, np.concatenate((-vn, [0.0])), A4, bu4, bl4, primal_tol=self.tol)
        if flag in _DAQP_OK:
            return x4[:3], info["lam"][4 : 4 + n]
        return np.zeros(3), np.zeros(0)  # not reached: the softened QP is always feasible

    def _deadlock_bias(self, vn, a, b, q, h_d, cone, p, v0, anchor, todo) -> np.ndarray:
        """The right-hand rule on violated rows whose nominal relative velocity is head-on.

        The direction to the other vehicle is e = -W r / |W r| (as in the distance filter);
        a row is head-on when w = v_nom_i - a_ij points within ``deadlock_angle_deg`` of e.
        Distance rows must also be nearly stalled (the row allows at most half of e . w), as
        in the distance filter; cone rows need not, since on a head-on cone row the QP only
        brakes. The bias goes along e x z (e x x where e is nearly vertical).
        """
        n = self._n
        if self.deadlock_bias == 0.0:
            return np.zeros(n, dtype=bool)
        r = p[1:, None] - p
        e = -(r * self._s * self._s)
        en = np.sqrt(np.einsum("ijk,ijk->ij", e, e))
        e = e / np.where(en == 0.0, 1.0, en)[..., None]
        w = vn[:, None] - self._pair(r, v0, anchor)
        w = np.broadcast_to(w, e.shape)
        approach = np.einsum("ijk,ijk->ij", e, w)
        speed = np.sqrt(np.einsum("ijk,ijk->ij", w, w))
        head = (q < 0.0) & (approach > 0.0) & (approach >= self.deadlock_cos * speed) & todo[:, None]
        allow = b - np.einsum("ijk,ijk->ij", a, vn[:, None] - w)  # approach speed the row allows, relative to a_ij
        head &= cone | (allow <= 0.5 * approach)
        biased = head.any(axis=1)
        for i in np.flatnonzero(biased):
            ex, ey, ez = e[i, np.argmin(np.where(head[i], h_d[i], _INF))]
            right = np.array([ey, -ex, 0.0])
            nr = math.hypot(ex, ey)
            if nr < 0.3:
                right = np.array([0.0, ez, -ey])
                nr = math.hypot(ez, ey)
            vn[i] += (self.deadlock_bias / nr) * right
        return biased

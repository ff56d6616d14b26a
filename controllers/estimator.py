"""Constant-velocity Kalman filters, one per link of the graph, vectorised over the links.

A receiver sees a sender (the leader or a neighbour) through timestamped position samples
that arrive late, at a rate below the law's, and sometimes not at all. One filter per link
(receiver, sender) turns them into an estimate of the sender's position *now*, once per law
period. All L links are filtered together: arrays over links, no loop over them.

The model (per link, per axis; state s = [p, v], position [m] and velocity [m/s]) is the
continuous white-noise acceleration model (Bar-Shalom, Li and Kirubarajan, *Estimation with
Applications to Tracking and Navigation*, Wiley 2001, Sec. 6.2.2), exact over any interval tau::

    s(t + tau) = F(tau) s(t) + w,   F(tau) = [[1, tau], [0, 1]],
    E[w w^T] = Q(tau) = q [[tau^3 / 3, tau^2 / 2], [tau^2 / 2, tau]],

with q the power spectral density of the acceleration [m^2/s^3]; a sample is z = p + n with
E[n^2] = r = sigma^2 [m^2]. Update with a sample (H = [1, 0])::

    S = P00 + r,  K = [P00, P01] / S,  s <- s + K (z - p),
    P00 <- P00 r / S,  P01 <- P01 r / S,  P11 <- P11 - P01^2 / S.

**One covariance for three axes.** F, Q, H and r are the same on every axis and the axes are
uncoupled (noise independent per axis, acceleration white and independent per axis), and a
sample brings all three axes at once (a lost sample loses all three). The covariance
recursion does not depend on the measured values, so from the same start the three axes
have the same 2 x 2 covariance at all times: the state is (L, 2, dim), the covariance
(L, 2, 2).

**Late samples.** Each link's filter lives at the time stamp of the newest sample it has
fused (``stamp``), not at the present. A sample taken at t_m that arrives at t >= t_m is
predicted to and fused at t_m; the estimate of the present is then a prediction from t_m to
t, computed on demand and never stored, so latency is compensated without any history. This
is exact as long as each link's samples arrive in the order they were taken, which is the
case for a channel with one latency (:mod:`ptf_mujoco.flight.sensing`). A sample older than
one already fused is dropped and counted in :attr:`LinkKalman.stale` (fusing it would need
the history this design avoids); a lost sample is bridged by the prediction, whose
covariance grows as P00 + 2 tau P01 + tau^2 P11 + q tau^3 / 3.

**Process noise.** :func:`acceleration_psd` takes q = (a_max)^2 T from the vehicles' largest
acceleration a_max and the sampling period T: over one period the velocity then changes by
sqrt(q T) = a_max T, as much as the vehicle can change it, the upper end of the range that
Bar-Shalom et al. (Sec. 6.2.2 and 6.3.2) recommend for the white-noise acceleration models.

**No filtering library.** filterpy (2.0) was considered: its ``predict`` and ``update`` (and
its ``KalmanFilter`` class) work on one state vector and one covariance with ``numpy.dot``,
which does not broadcast over a stack of (2, 2) covariances, so L links would take a Python
loop over links every law period; and this package depends on numpy, scipy,
python-control and daqp only. The closed-form 2 x 2 algebra above is short, so it is
written out here.

**Cubes as products.** tau^3 is written ``tau * tau * tau``, not ``tau ** 3``: numpy's power
and the C library's ``pow`` round differently in the last bit, and the compiled twin of
the fuse (:mod:`ptf_controllers.estimator_kernel`) gives the same numbers bit for bit
only with the same operations.

numpy only: no mujoco, rerun or ptf_mujoco.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def acceleration_psd(accel_max: float, sample_period: float) -> float:
    """The white-noise acceleration density q = accel_max^2 * sample_period [m^2/s^3].

    Parameters
    ----------
    accel_max : float
        The vehicles' largest acceleration [m/s^2] (for the quadrotors g tan(tilt_max)).
    sample_period : float
        Time between two samples of a link [s].

    Returns
    -------
    float
        q such that the velocity changes by sqrt(q T) = accel_max T over one period T
        (the module docstring gives the source).
    """
    if not (accel_max > 0 and sample_period > 0):
        raise ValueError(f"accel_max and sample_period must be > 0, got {accel_max}, {sample_period}")
    return float(accel_max) ** 2 * float(sample_period)


def predicted_covariance(P: np.ndarray, tau, q: float) -> np.ndarray:
    """F(tau) P F(tau)^T + Q(tau) of the constant-velocity model.

    Parameters
    ----------
    P : (..., 2, 2) array
        Covariance of [position, velocity] [m^2, m^2/s; m^2/s, m^2/s^2].
    tau : float or (...) array
        Prediction horizon [s] (>= 0).
    q : float
        Acceleration power spectral density [m^2/s^3].

    Returns
    -------
    (..., 2, 2) array
        The predicted covariance.
    """
    P = np.asarray(P, dtype=float)
    tau = np.asarray(tau, dtype=float)
    p00, p01, p11 = P[..., 0, 0], P[..., 0, 1], P[..., 1, 1]
    out = np.empty(np.broadcast_shapes(P.shape, tau.shape + (2, 2)))
    out[..., 0, 0] = p00 + tau * (2.0 * p01 + tau * p11) + q * (tau * tau * tau) / 3.0
    out[..., 0, 1] = out[..., 1, 0] = p01 + tau * p11 + q * tau ** 2 / 2.0
    out[..., 1, 1] = p11 + q * tau
    return out


class Estimate(NamedTuple):
    """Every link's estimate at one time t. Links that have heard nothing yet hold NaN."""

    position: np.ndarray  # (L, dim) the sender's position at t [m]
    velocity: np.ndarray  # (L, dim) its velocity [m/s]
    covariance: np.ndarray  # (L, 2, 2) covariance of [position, velocity] per axis [m^2, m^2/s, m^2/s^2]
    age: np.ndarray  # (L,) t minus the stamp of the newest fused sample [s]


class LinkKalman:
    """Constant-velocity Kalman filters for L links, fused from timestamped samples.

    Parameters
    ----------
    n_links : int
        L, the number of links (rows of the (L, 2) link list of the channel).
    measurement_sigma : float
        Standard deviation of a sample per axis [m] (0: exact samples).
    accel_psd : float
        Acceleration power spectral density q [m^2/s^3] (:func:`acceleration_psd`).
    velocity_sigma : float
        Standard deviation of the velocity before the first sample of a link [m/s]
        (e.g. the vehicles' speed limit); its first sample sets the position.
    dim : int, optional
        Axes per position (3).

    Attributes
    ----------
    state : (L, 2, dim) array
        [position, velocity] of each link at its ``stamp`` [m, m/s].
    stamp : (L,) array
        Time of each link's newest fused sample [s] (-inf: none yet).
    known : (L,) bool array
        The link has a prior or a sample.
    stale : int
        Samples dropped for being older than one already fused on their link.

    Notes
    -----
    One call per law period: :meth:`step` (``fuse`` the samples that arrived, then
    ``predict`` to the present). The module docstring gives the equations.

    Examples
    --------
    >>> kf = LinkKalman(1, measurement_sigma=0.0, accel_psd=1.0, velocity_sigma=1.0)
    >>> est = kf.step(0.1, [0], [0.05], [[1.0, 2.0, 3.0]])
    >>> est.position.tolist(), round(float(est.age[0]), 12)
    ([[1.0, 2.0, 3.0]], 0.05)
    """

    def __init__(self, n_links: int, *, measurement_sigma: float, accel_psd: float, velocity_sigma: float,
                 dim: int = 3):
        if n_links < 0 or dim < 1:
            raise ValueError(f"n_links must be >= 0 and dim >= 1, got {n_links}, {dim}")
        if not (measurement_sigma >= 0 and accel_psd >= 0 and velocity_sigma >= 0):
            raise ValueError("measurement_sigma, accel_psd and velocity_sigma must be >= 0")
        self.n_links, self.dim = int(n_links), int(dim)
        self.r = float(measurement_sigma) ** 2  # [m^2]
        self.q = float(accel_psd)  # [m^2/s^3]
        self.velocity_var = float(velocity_sigma) ** 2  # [m^2/s^2]
        self.state = np.full((self.n_links, 2, self.dim), np.nan)
        self._cov = np.full((self.n_links, 3), np.nan)  # P00, P01, P11 of each link at its stamp
        self.stamp = np.full(self.n_links, -np.inf)
        self.known = np.zeros(self.n_links, dtype=bool)
        self.stale = 0

    @property
    def covariance(self) -> np.ndarray:
        """(L, 2, 2) covariance of [position, velocity] per axis at each link's ``stamp``."""
        return _as_matrix(self._cov[:, 0], self._cov[:, 1], self._cov[:, 2])

    def start(self, t: float, position, velocity=None, *, position_sigma: float = 0.0,
              velocity_sigma: float | None = None) -> None:
        """Give every link a prior at time t: what the receiver knows before any sample.

        Parameters
        ----------
        t : float
            Time of the prior [s].
        position, velocity : (L, dim) array_like
            The senders' positions [m] and velocities [m/s] (velocity None: at rest).
        position_sigma : float
            Standard deviation of ``position`` per axis [m].
        velocity_sigma : float, optional
            Standard deviation of ``velocity`` [m/s]; None: ``velocity_sigma`` of the filter.
        """
        shape = (self.n_links, self.dim)
        self.state[:, 0] = np.broadcast_to(np.asarray(position, dtype=float), shape)
        self.state[:, 1] = 0.0 if velocity is None else np.broadcast_to(np.asarray(velocity, dtype=float), shape)
        vvar = self.velocity_var if velocity_sigma is None else float(velocity_sigma) ** 2
        self._cov[:] = [float(position_sigma) ** 2, 0.0, vvar]
        self.stamp[:] = t
        self.known[:] = True

    def fuse(self, link, stamp, position) -> None:
        """Fuse samples, each at its own time stamp.

        Parameters
        ----------
        link : (M,) int array_like
            Row of the link list of each sample.
        stamp : (M,) array_like
            Time at which each sample was taken [s].
        position : (M, dim) array_like
            The samples [m].

        Samples of one link are fused in the order of their stamps; one older than a sample
        already fused on its link is dropped (counted in :attr:`stale`).
        """
        link = np.asarray(link, dtype=np.intp).reshape(-1)
        if link.size == 0:
            return
        stamp = np.asarray(stamp, dtype=float).reshape(-1)
        z = np.asarray(position, dtype=float).reshape(link.size, self.dim)
        if link.size > 1 and np.any(link[1:] <= link[:-1]):  # a link twice, or out of order: by link, then stamp
            order = np.lexsort((stamp, link))
            link, stamp, z = link[order], stamp[order], z[order]
            first = np.ones(link.size, dtype=bool)
            first[1:] = link[1:] != link[:-1]
            idx = np.arange(link.size)
            rank = idx - np.maximum.accumulate(np.where(first, idx, 0))  # position within its link's run
            for r in range(int(rank.max()) + 1):
                sel = rank == r
                self._fuse_distinct(link[sel], stamp[sel], z[sel])
        else:
            self._fuse_distinct(link, stamp, z)

    def _fuse_distinct(self, link: np.ndarray, stamp: np.ndarray, z: np.ndarray) -> None:
        """Fuse one sample per link; ``link`` strictly increasing."""
        known = self.known[link]
        if not known.all():  # a link's first sample: its position, the velocity prior
            new = link[~known]
            self.state[new, 0] = z[~known]
            self.state[new, 1] = 0.0
            self._cov[new] = [self.r, 0.0, self.velocity_var]
            self.stamp[new] = stamp[~known]
            self.known[new] = True
            link, stamp, z = link[known], stamp[known], z[known]
            if link.size == 0:
                return
        tau = stamp - self.stamp[link]
        if tau.min() < 0.0:  # older than the newest fused sample of its link
            fresh = tau >= 0.0
            self.stale += int(link.size - fresh.sum())
            link, stamp, z, tau = link[fresh], stamp[fresh], z[fresh], tau[fresh]
            if link.size == 0:
                return
        rows = slice(None) if link.size == self.n_links else link  # every link: views, no gathers
        x = self.state[rows]
        c = self._cov[rows]
        q, r = self.q, self.r
        # predict to the stamps (the module docstring's F and Q)
        p00 = c[:, 0] + tau * (2.0 * c[:, 1] + tau * c[:, 2]) + q * (tau * tau * tau) / 3.0
        p01 = c[:, 1] + tau * c[:, 2] + 0.5 * q * tau * tau
        p11 = c[:, 2] + q * tau
        pos = x[:, 0] + tau[:, None] * x[:, 1]
        # update with the samples
        S = p00 + r
        ok = S > 0.0  # S = 0: an exact prior and an exact sample; nothing to fuse
        inv = np.divide(1.0, S, out=np.zeros_like(S), where=ok)
        k1 = p01 * inv
        innovation = z - pos
        if r == 0.0:  # exact samples: the position is the sample, to the bit
            self.state[rows, 0] = np.where(ok[:, None], z, pos)
            self._cov[rows, 0] = np.where(ok, 0.0, p00)
            self._cov[rows, 1] = np.where(ok, 0.0, p01)
        else:
            self.state[rows, 0] = pos + (p00 * inv)[:, None] * innovation
            self._cov[rows, 0] = p00 * r * inv
            self._cov[rows, 1] = p01 * r * inv
        self.state[rows, 1] += k1[:, None] * innovation
        self._cov[rows, 2] = p11 - p01 * k1
        self.stamp[rows] = stamp

    def predict(self, t: float) -> Estimate:
        """Every link's estimate at time t [s] (>= the stamps fused), without changing the filters.

        Returns
        -------
        Estimate
            Positions and velocities (L, dim), covariance (L, 2, 2), age (L,) [s]; NaN for a
            link that has neither a prior nor a sample.
        """
        age = t - self.stamp
        tau = age if self.known.all() else np.where(self.known, age, np.nan)
        x, c = self.state, self._cov
        position = x[:, 0] + tau[:, None] * x[:, 1]  # tau = 0: the fused position, to the bit
        q = self.q
        cov = _as_matrix(c[:, 0] + tau * (2.0 * c[:, 1] + tau * c[:, 2]) + q * (tau * tau * tau) / 3.0,
                         c[:, 1] + tau * c[:, 2] + 0.5 * q * tau * tau,
                         c[:, 2] + q * tau)
        return Estimate(position, x[:, 1].copy(), cov, age)

    def step(self, t: float, link, stamp, position) -> Estimate:
        """One law period: :meth:`fuse` the samples that arrived by t, then :meth:`predict` to t."""
        self.fuse(link, stamp, position)
        return self.predict(t)


def _as_matrix(p00: np.ndarray, p01: np.ndarray, p11: np.ndarray) -> np.ndarray:
    """(L, 2, 2) symmetric matrices from their three entries (L,)."""
    out = np.empty(p00.shape + (2, 2))
    out[:, 0, 0] = p00
    out[:, 0, 1] = out[:, 1, 0] = p01
    out[:, 1, 1] = p11
    return out

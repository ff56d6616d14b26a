"""A user formation law for ptf-mujoco: saturated linear consensus.

    u_i = -sat(k delta_i),   delta_i = sum_j a_ij (p_bar_i - p_bar_j) + b_i (p_bar_i - p_0)

where sat(v) = v min(1, v_max / |v|) limits the command's speed to v_max, keeping its
direction. It is written only against the law protocol of :func:`ptf_mujoco.fly`: it is
called as ``u = law(t, p_bar, p0)`` with the formation-corrected measured follower
positions p_bar (N, 3) [m] and the measured leader position p0 (3,) [m], and returns the
velocity commands u (N, 3) [m/s]. Row i uses only the rows j with a_ij > 0 and p0 where
b_i > 0. ``slope`` lets it fly through the two-layer realisation (``realisation =
"reference"``) as well as directly.

Use it from a scenario file::

    [[controllers]]
    kind = "python"
    law = "saturated_linear:SaturatedLinear"   # found beside the scenario file
    params = { k = 1.0, speed = 3.0 }

or from Python: ``ptf_mujoco.fly(scenario, SaturatedLinear(scenario.topology, k=1.0))``.
"""

from __future__ import annotations

import numpy as np


class SaturatedLinear:
    """u_i = -sat(k delta_i), the speed of each command limited to ``speed``.

    Parameters
    ----------
    topology : ptf_controllers.graph.Topology
        The communication graph (a_ij, b_i); the runner passes the scenario's.
    k : float
        Gain [1/s], > 0.
    speed : float
        Saturation speed v_max [m/s], > 0.
    """

    def __init__(self, topology, *, k: float = 1.0, speed: float = 3.0):
        if not k > 0 or not speed > 0:
            raise ValueError(f"k = {k!r} [1/s] and speed = {speed!r} [m/s] must be > 0")
        self.topology = topology
        self.k = float(k)
        self.speed = float(speed)
        self.label = "saturated_linear"

    def local_error(self, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        """delta (N, 3) [m]: each row from the neighbours follower i receives, and p0 where b_i > 0."""
        a = self.topology.adjacency  # read at every call: a link-drop fault replaces the topology
        b = self.topology.leader_links
        return a.sum(axis=1)[:, None] * p_bar - a @ p_bar + b[:, None] * (p_bar - p0)

    def __call__(self, t: float, p_bar: np.ndarray, p0: np.ndarray) -> np.ndarray:
        v = -self.k * self.local_error(p_bar, p0)
        norm = np.linalg.norm(v, axis=1, keepdims=True)
        return v * np.minimum(1.0, self.speed / np.maximum(norm, 1e-300))

    def slope(self, delta: np.ndarray) -> np.ndarray:
        """Bound on |d u_i / d delta_i| per entry [1/s]: k (saturation only lowers it)."""
        return np.full_like(delta, self.k)

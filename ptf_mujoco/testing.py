"""Assertions for tests of formation laws, with messages that say who missed, by how much and when.

::

    import ptf_mujoco as ptf
    from ptf_mujoco.testing import assert_no_collision, assert_settles_by_tp

    result = ptf.fly(ptf.load_scenario("hexagon_case1", duration=8.0))
    assert_settles_by_tp(result)      # max_i |xi_i| <= settle_tol from T_p to the end
    assert_no_collision(result)

Both take a :class:`ptf_mujoco.api.FlightResult` and raise ``AssertionError``, so pytest
reports their message as the failure.
"""

from __future__ import annotations

import numpy as np

__all__ = ["assert_no_collision", "assert_settles_by_tp"]


def _tol_text(tol: float) -> str:
    return f"{tol:.2f}" if tol >= 0.01 else f"{tol:.3g}"


def assert_settles_by_tp(result, tol: float | None = None) -> float:
    """Assert that every follower is within ``tol`` of its slot from T_p to the end of the run.

    The check is on |xi_i| = |p_i - h_i - p_0| (true positions) at every sample with
    t >= T_p, the same error that ``max_error_after_tp`` of summary.json takes the
    maximum of.

    Parameters
    ----------
    result : FlightResult
        A flight from :func:`ptf_mujoco.fly`.
    tol : float, optional
        Tolerance [m]; default the scenario's ``settle_tol``.

    Returns
    -------
    float
        The largest error after T_p [m] (``result.max_error_after_tp``).

    Raises
    ------
    AssertionError
        A follower is farther than ``tol`` from its slot after T_p. The message names the
        worst follower, its error, the time, T_p and the tolerance, e.g. ``follower 3 is
        0.214 m from its slot at t = 5.61 s, after T_p = 5 s (tol 0.10 m)``, and how many
        followers missed. Also when the run failed, ended before T_p or has no T_p.
    """
    tol = float(result.settle_tol if tol is None else tol)
    tp = result.tp
    label = f"{result.scenario.name}/{result.label}"
    if result.status != "ok":
        raise AssertionError(f"{label}: the run failed: {result.reason}")
    if tp is None:
        raise AssertionError(f"{label}: no T_p to judge from (the scenario has no controller with a tp)")
    t = np.asarray(result.t)
    after = t >= tp - 1e-12
    if not after.any():
        raise AssertionError(f"{label}: the run ended at t = {t[-1]:.2f} s, before T_p = {tp:g} s")
    err = np.linalg.norm(result.xi[after], axis=-1)  # (K', N)
    if err.max() <= tol:
        return float(err.max())
    k, i = np.unravel_index(int(np.argmax(err)), err.shape)
    missed = np.flatnonzero((err > tol).any(axis=0))
    last = t[after][np.flatnonzero((err > tol).any(axis=1))[-1]]
    names = ", ".join(str(j + 1) for j in missed)
    raise AssertionError(
        f"follower {i + 1} is {err[k, i]:.3f} m from its slot at t = {t[after][k]:.2f} s, after T_p = {tp:g} s "
        f"(tol {_tol_text(tol)} m); {len(missed)} of {err.shape[1]} followers miss ({names}), "
        f"the last time at t = {last:.2f} s [{label}]")


def assert_no_collision(result, clearance: float = 0.0) -> float | None:
    """Assert that no two vehicles touched (and, optionally, that their hulls kept a clearance).

    Parameters
    ----------
    result : FlightResult
        A flight from :func:`ptf_mujoco.fly`.
    clearance : float, default 0
        Smallest allowed distance between two vehicles' collision hulls [m].

    Returns
    -------
    float or None
        The smallest hull distance of the run [m] (``result.min_hull_separation``); None
        on the kinematic plant, whose vehicles are points that cannot collide.

    Raises
    ------
    AssertionError
        MuJoCo saw a contact (the message names the pair and the time), or the closest
        hull distance is below ``clearance`` (its value, the pair and the time).
    """
    s = result.summary
    label = f"{result.scenario.name}/{result.label}"
    hit = s.get("collision")
    if hit:
        a, b = hit["vehicles"]
        raise AssertionError(f"{a} and {b} collided at t = {hit['t']:.3f} s [{label}]")
    dist = s.get("min_hull_separation")
    if dist is None:
        return None
    if dist <= 0.0 or dist < clearance:
        pair = " and ".join(s.get("min_hull_pair") or ["?", "?"])
        when = s.get("min_hull_time")
        at = f" at t = {when:.3f} s" if when is not None else ""
        bound = "" if s.get("min_hull_separation_exact", True) else " (a lower bound)"
        raise AssertionError(f"the hulls of {pair} came within {dist:.3f} m{bound}{at}, "
                             f"below the clearance {clearance:g} m [{label}]")
    return float(dist)

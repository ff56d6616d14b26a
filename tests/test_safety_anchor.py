"""The collision filter's anchors (SafetyFilter.__call__'s ``anchor``): what each follower's half
of a pair's barrier is taken relative to. The references are the barrier's own algebra: the two
halves of a pair add up to the pair's condition whatever the common anchor, and a pair that
flies at its anchors is left alone exactly when the anchors keep the pair's condition."""

from __future__ import annotations

import numpy as np
import pytest
from test_safety import ROW_TOL, random_positions

from ptf_controllers.safety import SafetyFilter

KAPPA = 8.0  # [1/s]
SCALE = 1.9  # vertical scale of the metric, as the downwash spacing gives on the X2


def random_case(rng, *, min_sep):
    """Six followers and the leader at random, at least ``min_sep`` apart [m]: positions,
    commands within 5 m/s per axis, a level leader velocity within 1.8 m/s per axis and
    anchors within 3 m/s of it per axis."""
    p = random_positions(rng, 6, min_sep=min_sep)
    v_nom = rng.uniform(-5, 5, (6, 3))
    v0 = np.array([*rng.uniform(-1.8, 1.8, 2), 0.0])
    anchor = v0 + rng.uniform(-3, 3, (6, 3))
    return p, v_nom, v0, anchor


def pair_rows(filt, p, v, v0, anchor):
    """Each follower's row margin r_ij^T W (v_i - A_ij) + (c_j / 2) h_ij [m^2/s], A_i0 = v0,
    A_ij = (a_i + a_j) / 2, written out pair by pair (the filter's docstring)."""
    w = np.array([1.0, 1.0, filt.vertical_scale**2])
    n = v.shape[0]
    out = np.full((n, n + 1), np.inf)
    for i in range(n):
        for j in range(n + 1):
            if j == i + 1 or np.linalg.norm(p[i + 1] - p[j]) > filt.sensing_range:
                continue
            r = p[i + 1] - p[j]
            h = r @ (w * r) - filt.distance**2
            a = v0 if j == 0 else 0.5 * (anchor[i] + anchor[j - 1])
            c = filt.kappa if j == 0 else filt.kappa / 2
            out[i, j] = r @ (w * (v[i] - a)) + 0.5 * c * h
    return out


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_filtered_commands_keep_every_anchored_row(backend):
    filt = SafetyFilter(1.1, kappa=KAPPA, vertical_scale=SCALE, backend=backend)
    rng = np.random.default_rng(11)
    n_mod = 0
    for _ in range(300):
        p, v_nom, v0, anchor = random_case(rng, min_sep=1.0)
        out = filt(p, v_nom, v0, anchor)
        rep = filt.report
        n_mod += rep.modified.sum()
        assert np.array_equal(out[~rep.modified], v_nom[~rep.modified])
        if rep.n_infeasible == 0:
            w = np.array([1.0, 1.0, SCALE**2])
            norm = np.linalg.norm((p[1:, None] - p[None]) * w, axis=-1)  # the rows' unit normals
            m = pair_rows(filt, p, out, v0, anchor) / np.where(np.isfinite(norm), norm, 1.0)
            assert m.min() >= -ROW_TOL
    assert n_mod > 50


def test_the_two_halves_of_a_pair_add_up_to_its_condition_whatever_the_anchor():
    # row (i, j) + row (j, i) = r^T W (v_i - v_j) + (kappa / 2) h, the pair's barrier condition
    # (Wang, Ames and Egerstedt 2017), for any common anchor: the anchor only moves the split
    filt = SafetyFilter(1.1, kappa=KAPPA, vertical_scale=SCALE)
    rng = np.random.default_rng(3)
    w = np.array([1.0, 1.0, SCALE**2])
    for _ in range(50):
        p = random_positions(rng, 6, min_sep=0.5)
        v, anchor = rng.uniform(-4, 4, (2, 6, 3))
        v0 = rng.uniform(-1.8, 1.8, 3)
        rows = pair_rows(filt, p, v, v0, anchor)
        for i in range(6):
            for j in range(6):
                if i == j or not np.isfinite(rows[i, j + 1]):
                    continue
                r = p[i + 1] - p[j + 1]
                pair = r @ (w * (v[i] - v[j])) + 0.5 * KAPPA * (r @ (w * r) - 1.1**2)
                assert rows[i, j + 1] + rows[j, i + 1] == pytest.approx(pair, rel=1e-12, abs=1e-12)


def test_a_pair_flying_at_anchors_that_keep_its_condition_passes_unchanged():
    # two followers one behind the other, 1.6 m apart, both flying 4 m/s along their line:
    # anchored at the leader (at rest), the one behind sees its own 4 m/s towards the other
    # and is braked; at their own velocities the pair's condition holds (r^T W (v_1 - v_2) = 0,
    # h > 0), so both commands pass through unchanged
    filt = SafetyFilter(1.1, kappa=2.96, vertical_scale=SCALE)
    p = np.array([[0.0, -8.0, 3.0], [0.0, 0.0, 3.0], [1.6, 0.0, 3.0]])
    v = np.array([[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])
    v0 = np.zeros(3)
    out = filt(p, v.copy(), v0)
    assert filt.report.modified[0] and out[0, 0] < 4.0
    out_anchored = filt(p, v.copy(), v0, v)
    assert np.array_equal(out_anchored, v) and not filt.report.modified.any()
    # and where the anchors themselves close the pair too fast, the rows still bind
    closing = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    out_closing = filt(p, closing.copy(), v0, closing)
    assert filt.report.modified.all()
    r = p[1] - p[2]
    w = np.array([1.0, 1.0, SCALE**2])
    pair = r @ (w * (out_closing[0] - out_closing[1])) + 0.5 * 2.96 * (r @ (w * r) - 1.1**2)
    assert pair >= -ROW_TOL * np.linalg.norm(w * r)


def test_anchors_at_the_leader_are_the_filter_without_anchors():
    # anchor = v0 for every follower is the default filter bit for bit in the compiled kernel
    # ((v0 + v0) / 2 = v0 exactly), and to DAQP's tolerance in numpy (another summation order)
    rng = np.random.default_rng(8)
    for backend, tol in (("numba", 0.0), ("numpy", 1e-12)):
        filt = SafetyFilter(1.1, kappa=2.96, vertical_scale=SCALE, backend=backend)
        for _ in range(100):
            p = random_positions(rng, 6, min_sep=0.8)
            v_nom = rng.uniform(-6, 6, (6, 3))
            v0 = np.array([*rng.uniform(-1.8, 1.8, 2), 0.3])
            a = filt(p, v_nom, v0)
            b = filt(p, v_nom, v0, np.tile(v0, (6, 1)))
            assert np.abs(a - b).max() <= tol


def test_compiled_and_numpy_filters_agree_with_anchors():
    # the kernel projects exactly; DAQP solves to its primal tolerance 1e-9 on unit rows, so
    # the commands agree to ~1e-9 m/s (1e-8 leaves room for the rows' rescaling)
    rng = np.random.default_rng(21)
    fa = SafetyFilter(1.1, kappa=KAPPA, vertical_scale=SCALE, backend="numpy")
    fb = SafetyFilter(1.1, kappa=KAPPA, vertical_scale=SCALE, backend="numba")
    n_mod = 0
    for _ in range(300):
        p, v_nom, v0, anchor = random_case(rng, min_sep=0.8)
        a, b = fa(p, v_nom, v0, anchor), fb(p, v_nom, v0, anchor)
        np.testing.assert_allclose(a, b, atol=1e-8)
        assert np.array_equal(fa.report.modified, fb.report.modified)
        n_mod += fa.report.modified.sum()
    assert n_mod > 50

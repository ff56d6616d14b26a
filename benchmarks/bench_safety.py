"""Cost of the CBF safety filter (controllers/safety.py) per call, for 6 followers.

Run by hand (not a test)::

    python benchmarks/bench_safety.py [--number 20000] [--repeats 7] [--solvers]

Times, each the best of ``--repeats`` loops of ``--number`` calls, run interleaved so
that a noisy machine's drifts hit all alike:

* **copy**: ``v_nom.copy()``, the least any filter returns;
* **matmul**: one ``np.matmul`` of the filter's own size, (6, 7, 3) @ (6, 3, 1);
* **no active**: the hexagon flying with its leader, nothing near: no QP;
* **k active**: the same, with k = 1..6 followers heading for the leader at 3 m/s
  relative to it, which their leader row forbids: k QPs.

Each filter case runs on both backends of the filter, the numpy reference (DAQP for
the QPs) and the compiled kernel (numba), in the same loops. It prints microseconds per
call of each, numpy / numba, the ratios to copy and to matmul, and the cost per QP,
(k active - no active) / k. ``--solvers`` also times the QP of one follower
(3 variables, 6 barrier rows, 4 two-sided polygon rows, a z bound) on each installed
solver among daqp, quadprog, osqp, clarabel, proxsuite, against daqp's answer (only
daqp is a dependency; ``pip install quadprog osqp clarabel proxsuite`` for the rest).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_loop import cpu_model  # noqa: E402  (benchmarks/ is on sys.path: the script's folder)

from ptf_controllers.safety import SafetyFilter  # noqa: E402


def formation(k_active: int):
    """Positions, nominal commands and leader velocity with k_active followers binding."""
    ang = np.arange(6) * np.pi / 3
    slots = np.stack([1.5 * np.cos(ang), 1.5 * np.sin(ang), 0.25 * (-1.0) ** np.arange(6)], axis=1)
    p0 = np.array([2.0, -1.0, 3.0])
    p = np.vstack((p0, p0 + slots))
    v0 = np.array([1.2, 0.8, 0.0])
    v_nom = np.tile(v0, (6, 1))
    inward = -slots / np.linalg.norm(slots, axis=1, keepdims=True)
    v_nom[:k_active] += 3.0 * inward[:k_active]
    return p, v_nom, v0


def best_time(fn, number: int) -> float:
    t0 = time.perf_counter()
    for _ in range(number):
        fn()
    return (time.perf_counter() - t0) / number


def one_qp():
    """Follower 0's QP of the 6-active case, in the form the filter passes to DAQP."""
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 3))
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = rng.uniform(0.1, 1.0, 6)
    ang = np.pi / 8 + np.arange(4) * np.pi / 4
    poly = np.stack([np.cos(ang), np.sin(ang), np.zeros(4)], axis=1)
    rho = 6.0 * np.cos(np.pi / 8)
    v_nom = np.array([5.0, 1.0, 0.5])
    return a, b, poly, rho, v_nom


def solver_table(number: int) -> None:
    import daqp

    a, b, poly, rho, v_nom = one_qp()
    A = np.vstack((a, poly))
    inf = np.inf
    bu = np.concatenate(([inf, inf, 3.0], b, np.full(4, rho)))
    bl = np.concatenate(([-inf, -inf, -3.0], np.full(6, -inf), np.full(4, -rho)))
    H = np.eye(3)
    ref = daqp.solve(H, -v_nom, A, bu, bl, primal_tol=1e-9)[0]
    # the same QP as G x <= h, for the solvers that take one-sided rows
    G = np.vstack((a, poly, -poly, [[0, 0, 1.0], [0, 0, -1.0]]))
    hh = np.concatenate((b, np.full(8, rho), [3.0, 3.0]))
    solvers = {"daqp": lambda: daqp.solve(H, -v_nom, A, bu, bl, primal_tol=1e-9)[0]}
    try:
        import quadprog

        solvers["quadprog"] = lambda: quadprog.solve_qp(H, v_nom, -G.T, -hh, 0)[0]
    except ImportError:
        pass
    try:
        import osqp
        from scipy import sparse

        Gs, Hs = sparse.csc_matrix(G), sparse.csc_matrix(H)

        def run_osqp():
            s = osqp.OSQP()
            s.setup(Hs, -v_nom, Gs, np.full(len(hh), -inf), hh, verbose=False, eps_abs=1e-9, eps_rel=1e-9)
            return s.solve().x

        solvers["osqp"] = run_osqp
    except ImportError:
        pass
    try:
        import clarabel
        from scipy import sparse

        Gs, Hs = sparse.csc_matrix(G), sparse.csc_matrix(H)

        def run_clarabel():
            st = clarabel.DefaultSettings()
            st.verbose = False
            cones = [clarabel.NonnegativeConeT(len(hh))]
            return np.array(clarabel.DefaultSolver(Hs, -v_nom, Gs, hh, cones, st).solve().x)

        solvers["clarabel"] = run_clarabel
    except ImportError:
        pass
    try:
        import proxsuite

        def run_prox():
            qp = proxsuite.proxqp.dense.QP(3, 0, len(hh))
            qp.settings.eps_abs = 1e-9
            qp.init(H, -v_nom, None, None, G, np.full(len(hh), -1e20), hh)
            qp.solve()
            return qp.results.x.copy()

        solvers["proxsuite"] = run_prox
    except ImportError:
        pass
    print(f"\none follower's QP (3 variables, {len(hh)} one-sided rows), best of 3 x {number // 10} solves")
    print(f"{'solver':<10} {'us/solve':>9} {'max |x - daqp|':>15}")
    for name, fn in solvers.items():
        err = float(np.max(np.abs(fn() - ref)))
        t = min(best_time(fn, max(number // 10, 1)) for _ in range(3))
        print(f"{name:<10} {t * 1e6:9.2f} {err:15.1e}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--number", type=int, default=20000, help="calls per timing loop")
    ap.add_argument("--repeats", type=int, default=7, help="timing loops; the best is kept")
    ap.add_argument("--solvers", action="store_true", help="also compare QP solvers on one follower's QP")
    args = ap.parse_args(argv)

    filters = {"numpy": SafetyFilter(backend="numpy")}
    try:
        filters["numba"] = SafetyFilter(backend="numba")
    except ImportError:
        print("numba is not importable: the numpy backend only")
    cases = {}
    p, v_nom, v0 = formation(0)
    r = p[1:, None, :] - p[None, :, :]
    u = (v_nom - v0)[:, :, None]
    cases["copy"] = lambda: v_nom.copy()
    cases["matmul"] = lambda: np.matmul(r, u)
    for k in range(7):
        pk, vk, v0k = formation(k)
        outs = {}
        for backend, filt in filters.items():
            outs[backend] = filt(pk, vk, v0k)  # the first call also compiles (or loads) the kernel
            assert int(filt.report.modified.sum()) == k, (k, filt.report)
            name = f"{k} active" if k else "no active"
            cases[f"{name} {backend}"] = (lambda f=filt, pk=pk, vk=vk, v0k=v0k: f(pk, vk, v0k))
        if "numba" in outs:
            err = float(np.abs(outs["numba"] - outs["numpy"]).max())
            assert err <= 1e-9, (k, err)  # tests/test_safety_kernel.py's tolerance
    best = {name: np.inf for name in cases}
    for _ in range(args.repeats):  # interleaved
        for name, fn in cases.items():
            slow = name[0].isdigit() and name.endswith("numpy")  # numpy QP cases are slower
            number = args.number // 10 if slow else args.number
            best[name] = min(best[name], best_time(fn, number))

    print(f"numpy {np.__version__}, {cpu_model()}, best of {args.repeats} loops")
    for name in ("copy", "matmul"):
        print(f"{name:<10} {best[name] * 1e6:9.2f} us")
    print(f"{'case':<10} {'backend':<7} {'us/call':>9} {'/ copy':>8} {'/ matmul':>9} {'us per QP':>10}"
          f" {'numpy / numba':>14}")
    for k in range(7):
        name = f"{k} active" if k else "no active"
        for backend in filters:
            t = best[f"{name} {backend}"]
            per_qp = f"{(t - best[f'no active {backend}']) / k * 1e6:10.2f}" if k else " " * 10
            ratio = ""
            if backend == "numba":
                ratio = f"{best[f'{name} numpy'] / t:14.1f}"
            print(f"{name:<10} {backend:<7} {t * 1e6:9.2f} {t / best['copy']:8.1f} {t / best['matmul']:9.2f}"
                  f" {per_qp} {ratio}")
    if args.solvers:
        solver_table(args.number)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

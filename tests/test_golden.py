"""Golden trajectories: the MuJoCo plant must keep computing exactly what it computed.

``tests/data/golden_mujoco.npz`` holds the sampled trajectories of a few short runs
(the hexagon scenarios cut to a few seconds) as the code produced them when the file
was written. Optimisations of the plant, the inner loop or the run loop must reproduce
them to ``atol = 1e-9`` with ``rtol = 0``. The compiled backend reproduces the file bit
for bit; the numpy reference, written plainly rather than in the kernel's operation
order, within about 3e-12 (rotor thrust). The small absolute tolerance leaves room for
such reordered floating-point sums. One more is known: the
file was written when the leader had an inner-loop controller of its own (one row),
and the small matrix products of the attitude loop (quaternion to rotation matrix,
rotor-lag torque) take another BLAS kernel for a single row than for the whole
swarm's rows, with FMA rounding in another order. That moves the leader by a few ulp
per step, and the followers that measure it; the closed loop keeps it near 1e-14
(measured: at most 8e-14 in any stored array), far below 1e-9.

The file was last regenerated when the flown law changed on purpose: the two-layer
realisation with its safety filter, drag in still air, and contacts between vehicles.
Both backends reproduce it: the test runs each case with the compiled backend and with
the numpy reference (``PTF_MUJOCO_NO_JIT=1``).

Regenerate the file -- only when a change is *meant* to alter the trajectories -- with::

    python tests/test_golden.py --regenerate

Stored per case ``<case>``: ``<case>/follower_pos`` (K, N, 3) [m],
``<case>/leader_pos`` (K, 3) [m], ``<case>/u`` (K, N, 3) [m/s] and
``<case>/rotor_thrust`` (K, N+1, 4) [N].
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SCENARIOS  # noqa: E402

#: The golden file.
GOLDEN = Path(__file__).resolve().parent / "data" / "golden_mujoco.npz"
#: Case name -> scenario file (relative to ``scenarios/``), duration [s], extra changes.
CASES: dict[str, tuple[str, float, dict]] = {
    "hexagon_case1": ("hexagon_case1.toml", 3.0, {}),
    "hexagon_wind": ("hexagon_wind.toml", 3.0, {}),
    "rotor_loss": ("faults/rotor_loss.toml", 1.0, {"rotor_loss_start": 0.5}),
}
#: Arrays stored per case: a RunResult attribute or an ``extras`` key.
FIELDS = ("follower_pos", "leader_pos", "u", "rotor_thrust")
#: Absolute tolerance of the comparison (see the module docstring).
ATOL = 1e-9


def golden_scenario(name: str):
    """The scenario of golden case ``name`` (shortened, see :data:`CASES`), without downwash, with ideal sensing.

    The file holds trajectories flown without rotor downwash (written before it was
    modelled, and before it was on by default). They stay flown without it, with the filter's
    vertical scale that goes with that (2): the file pins the plant, the inner loop and the
    run loop, and the downwash has its own tests (tests/test_downwash.py). Likewise they were
    flown with the true positions, before the hexagon scenarios flew motion capture (whose
    noise and estimators tests/test_sensing.py and test_sensing_flight.py test). So the case
    is the shipped scenario extended by ``downwash = false`` and ``[sensing] preset = "ideal"``.
    """
    import tempfile

    from ptf_mujoco.scenario import load_scenario

    file, duration, extra = CASES[name]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / Path(file).name
        path.write_text(f'extends = "{SCENARIOS / file}"\ndownwash = false\n[sensing]\npreset = "ideal"\n')
        scenario = load_scenario(path)
    changes: dict = {"duration": duration}
    if "rotor_loss_start" in extra:
        loss = dataclasses.replace(scenario.faults.rotor_loss, start=extra["rotor_loss_start"])
        changes["faults"] = dataclasses.replace(scenario.faults, rotor_loss=loss)
    return dataclasses.replace(scenario, **changes)


def golden_arrays(name: str) -> dict[str, np.ndarray]:
    """Fly golden case ``name`` with the current code.

    Returns
    -------
    dict of str to ndarray
        ``"<name>/<field>"`` for every field of :data:`FIELDS`, from the scenario's
        first controller.
    """
    from ptf_mujoco.flight.runner import run_scenario

    res = run_scenario(golden_scenario(name))[0].result
    return {f"{name}/{f}": np.asarray(res.extras[f] if f in res.extras else getattr(res, f))
            for f in FIELDS}


@pytest.fixture(scope="module")
def golden() -> dict[str, np.ndarray]:
    with np.load(GOLDEN) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("name", list(CASES))
def test_reproduces_golden_trajectories(golden, name, backend, monkeypatch):
    """Both inner-loop backends, the compiled twin that flies by default and the numpy
    reference (``PTF_MUJOCO_NO_JIT=1``), reproduce the golden file."""
    from ptf_controllers.cascade import NO_JIT_ENV

    from ptf_mujoco.flight.runner import make_plant

    if backend == "numba":
        pytest.importorskip("numba")
        monkeypatch.delenv(NO_JIT_ENV, raising=False)
    else:
        monkeypatch.setenv(NO_JIT_ENV, "1")
    assert make_plant(golden_scenario(name)).ctrl.backend == backend  # the backend that flies
    got = golden_arrays(name)
    for key, value in got.items():
        assert key in golden, f"{key} missing from {GOLDEN.name}; regenerate it"
        ref = golden[key]
        assert value.shape == ref.shape, key
        np.testing.assert_allclose(value, ref, rtol=0, atol=ATOL, err_msg=key)


def main(argv: list[str] | None = None) -> int:
    """``--regenerate``: write :data:`GOLDEN` from the current code."""
    ap = argparse.ArgumentParser(description="golden trajectories of the MuJoCo plant")
    ap.add_argument("--regenerate", action="store_true", help=f"write {GOLDEN.name}")
    args = ap.parse_args(argv)
    if not args.regenerate:
        ap.print_help()
        return 2
    arrays: dict[str, np.ndarray] = {}
    for name in CASES:
        arrays.update(golden_arrays(name))
    GOLDEN.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(GOLDEN, **arrays)
    print(f"wrote {GOLDEN} ({GOLDEN.stat().st_size / 1024:.0f} KiB, {len(arrays)} arrays)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

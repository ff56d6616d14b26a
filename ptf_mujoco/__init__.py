"""ptf-mujoco: a testbed that flies distributed prescribed-time formation control on
simulated quadrotors in MuJoCo.

The control law is R. Ren, K. Qin, Z. Luo, B. Lin, M. Li, M. Shi, "Distributed
Prescribed-Time Formation Tracking Control for Multi-UAV Systems with External
Disturbances", Drones 2025, 9(7), 452, doi:10.3390/drones9070452.

The Python API (see :mod:`ptf_mujoco.api` and docs/api.md)::

    import ptf_mujoco as ptf

    scenario = ptf.load_scenario("hexagon_case1", duration=8.0)
    result = ptf.fly(scenario)            # or ptf.fly(scenario, my_law)
    print(result.max_error_after_tp, result.status)

``load_scenario``, ``fly``, ``design``, ``run_sweep`` and ``FlightResult`` are imported on
first use, so ``import ptf_mujoco`` stays cheap (no MuJoCo, rerun or numba).
``ptf_mujoco.sweep`` is the sweep module; its API wrapper is ``ptf_mujoco.run_sweep``
(``ptf_mujoco.api.sweep``).
"""

from importlib.resources import files
from pathlib import Path

__version__ = "0.1.0"


def _data_dir(name: str) -> Path:
    """A folder of package data (installed inside the package; in a source checkout, its top-level folder)."""
    return Path(str(files(f"{__name__}.{name}")))


#: The vehicle models (models/ of the source tree) and the shipped scenarios (scenarios/).
MODELS_DIR = _data_dir("models")
SCENARIOS_DIR = _data_dir("scenarios")
#: The folder above the package: the source checkout's root in a checkout or editable install.
ROOT = Path(__file__).resolve().parent.parent
#: Example user laws and the scenarios that fly them (source checkout only).
EXAMPLES_DIR = ROOT / "examples"

#: Public names -> their name in ptf_mujoco.api. ``sweep`` stays the submodule
#: ptf_mujoco.sweep (``from ptf_mujoco import sweep`` imports it), so its wrapper is run_sweep.
_API = {"FlightResult": "FlightResult", "design": "design", "fly": "fly", "load_scenario": "load_scenario",
        "run_sweep": "sweep"}
__all__ = ["EXAMPLES_DIR", "MODELS_DIR", "ROOT", "SCENARIOS_DIR", "__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        from . import api

        value = getattr(api, _API[name])
        globals()[name] = value
        return value
    raise AttributeError(f"module 'ptf_mujoco' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_API))

"""Where numba keeps the compiled kernels: a user cache folder, not the installed package.

An installed package folder may be read-only or shared between users. ``NUMBA_CACHE_DIR``,
when set, wins; otherwise the cache goes to ``$XDG_CACHE_HOME/ptf-mujoco/numba``
(``~/.cache/ptf-mujoco/numba`` without it).
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The folder numba's cache goes to."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ptf-mujoco" / "numba"


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` (before any ``@njit(cache=True)`` is decorated).

    Sets ``NUMBA_CACHE_DIR`` too, so worker processes inherit the choice.
    """
    path = str(cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = path
    from numba.core import config

    config.CACHE_DIR = path

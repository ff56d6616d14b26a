"""Where numba keeps the compiled kernels: a user cache folder, not the installed package.

An installed package folder may be read-only or shared between users. ``NUMBA_CACHE_DIR``,
when set, wins; otherwise the cache goes to
``$XDG_CACHE_HOME/ptf-mujoco/numba/<digest>`` (``~/.cache/...`` without it), where the
digest is that of the kernels' source files (the ``*_kernel.py`` modules of this package
and of ``ptf_mujoco`` beside it, the only modules with compiled code). numba checks a cached function
against its own file only: a kernel that calls a kernel of another module would keep
running that module's old code after an edit of it. A folder per version of the sources
rules that out (older folders are left behind, as numba leaves old entries).
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=4)
def sources_digest(here: Path | None = None) -> str:
    """16 hex digits of SHA-256 over the names and bytes of the kernels' source files.

    ``here`` is the folder of this package (default: where this file is); the
    ``ptf_mujoco`` folder is its sibling, in a source tree as in an installed one.
    """
    here = Path(__file__).resolve().parent if here is None else Path(here)
    files = sorted(here.glob("*_kernel.py")) + sorted((here.parent / "ptf_mujoco").glob("*_kernel.py"))
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cache_dir() -> Path:
    """The folder numba's cache goes to."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return Path(os.environ["NUMBA_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ptf-mujoco" / "numba" / sources_digest()


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` (before any ``@njit(cache=True)`` is decorated).

    Sets ``NUMBA_CACHE_DIR`` too, so worker processes inherit the choice.
    """
    path = str(cache_dir())
    os.environ["NUMBA_CACHE_DIR"] = path
    from numba.core import config

    config.CACHE_DIR = path

"""The numba decorators every kernel uses, with an on-disk cache that is safe to edit against.

numba's cache checks only the time stamp of the file that defines the outer function, not of the inlined helpers it
calls from other files, so editing ``vec3.py`` would silently keep running stale ``sim.py`` machine code. We key the
cache directory by a hash of the kernel sources (the modules importing this one): any edit gives a fresh cache.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

_HERE = Path(__file__).resolve().parent


def _source_hash() -> str:
    """Hash of this file, of the packed-row offsets (frozen into the kernels as constants) and of every core module
    that compiles kernels with it."""
    h = hashlib.sha256()
    for path in sorted(_HERE.glob("*.py")):
        text = path.read_bytes()
        if path.name in ("_jit.py", "layout.py") or b"flycam_sitl.core._jit import" in text:
            h.update(path.name.encode())
            h.update(text)
    return h.hexdigest()[:16]


if "NUMBA_CACHE_DIR" not in os.environ:
    _base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "flycam_sitl" / "numba"
    numba.config.CACHE_DIR = str(_base / _source_hash())  # type: ignore[attr-defined]

#: small helpers, inlined into the kernels that call them
inline_jit = numba.njit(cache=True, inline="always", nogil=True)
#: whole kernels called from Python
kernel_jit = numba.njit(cache=True, nogil=True)
#: multi-threaded kernels (prange)
parallel_jit = numba.njit(cache=True, nogil=True, parallel=True)

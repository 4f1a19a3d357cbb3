"""A place for numba's compiled-kernel cache when the package's folder is read-only.

Every kernel is compiled with ``cache=True``: numba writes the machine code
beside the source (``__pycache__``) or, failing that, in the user's cache
folder, and raises at import time when it can write neither (a read-only
install with no writable home). :func:`ensure_cache_location` runs before any
kernel is defined: when numba would find no place, it points numba at a fresh
temporary folder and warns (the kernels then compile once per process).
"""

from __future__ import annotations

import tempfile
import warnings


def _probe() -> None:
    """A function of this package's folder, for asking numba where it would cache."""


def ensure_cache_location() -> None:
    import numba
    from numba.core.caching import FunctionCache

    if numba.config.CACHE_DIR:
        return
    try:
        FunctionCache(_probe)
    except RuntimeError:
        numba.config.CACHE_DIR = tempfile.mkdtemp(prefix="drubble-gym-numba-")
        warnings.warn(
            "drubble_gym: neither the package folder nor the user cache folder is writable, so "
            f"compiled kernels are cached in {numba.config.CACHE_DIR} for this process only; "
            "set NUMBA_CACHE_DIR to a writable folder to keep them",
            RuntimeWarning, stacklevel=3,
        )

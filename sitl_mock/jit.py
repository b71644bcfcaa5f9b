"""Optional compilation of the simulator's numeric kernels with numba (the ``fast`` extra).

``jit(fn)`` is numba's ``njit`` of ``fn`` when numba is installed and ``OFLOW_JIT`` is not ``0``, else ``fn``
itself: a kernel is written once, in the subset of Python numba compiles, and runs either way with the same
numbers. That holds because the kernels use only IEEE-754 +, −, ×, ÷, sqrt (exact in both) and the C
library's sin, cos, log (numba calls the same ones CPython's math module does): no fast-math, and no Intel
SVML (``NUMBA_DISABLE_INTEL_SVML``), whose vectorized sin/log would round differently.
tests/scale/test_speed.py checks each compiled kernel against its Python self.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any, TypeVar

log = logging.getLogger(__name__)

F = TypeVar("F", bound=Callable[..., Any])


def _numba() -> Any:
    if os.environ.get("OFLOW_JIT", "1") == "0":
        return None
    os.environ.setdefault("NUMBA_DISABLE_INTEL_SVML", "1")
    try:
        import numba
    except ImportError:
        return None
    return numba


_NUMBA = _numba()
ENABLED = _NUMBA is not None


def jit(fn: F, *example: Any, same: Callable[[Any, Any], bool] | None = None) -> tuple[F, bool]:
    """(the compiled ``fn``, True) with numba, else (``fn``, False).

    ``example``: arguments to call it with once now, so that it is compiled (or loaded from numba's cache)
    at import and checked against ``fn`` there (``same(compiled_call, python_call)``, each a function of no
    argument returning the result to compare; by default the two results must be equal); a numba that
    cannot compile it, or that computes anything else, leaves ``fn`` (with a warning) instead of failing or
    differing in the middle of a flight.
    """
    if _NUMBA is None:
        return fn, False
    failure: Exception | None = None
    # cache=True: compiled once per machine into __pycache__, later processes load it (~0.1 s); where that
    # cannot be written (a read-only install), compiled in every process instead.
    for cache in (True, False):
        try:
            compiled = _NUMBA.njit(cache=cache, nogil=True, fastmath=False)(fn)
            if same is not None:
                agrees = same(lambda c=compiled: c(*example), lambda: fn(*example))
            else:
                agrees = not example or compiled(*example) == fn(*example)
            if not agrees:
                log.warning("numba's %s computes other numbers than Python's; using the Python one", fn.__name__)
                return fn, False
            return compiled, True
        except Exception as exc:  # any failure to compile leaves the Python kernel
            failure = exc
    log.warning("numba could not compile %s (%s); using the Python one", fn.__name__, failure)
    return fn, False

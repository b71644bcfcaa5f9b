"""Optional compilation of the simulator's numeric kernels with numba (the ``fast`` extra).

``jit(fn)`` is numba's ``njit`` of ``fn`` when numba is installed and ``OFLOW_JIT`` is not ``0``, else ``fn``
itself: a kernel is written once, in the subset of Python numba compiles, and runs either way with the same
numbers. That holds because the kernels use only IEEE-754 +, −, ×, ÷, sqrt (exact in both) and the C
library's sin, cos, log (numba calls the same ones CPython's math module does): no fast-math, and no Intel
SVML (``NUMBA_DISABLE_INTEL_SVML``), whose vectorized sin/log would round differently.
tests/scale/test_speed.py checks each compiled kernel against its Python self.

``jit(fn, *example, direct=True)`` gives the compiled function's entry point for the example's argument
types instead of numba's dispatcher: a call then costs what unboxing the arguments costs (~0.2 µs for a few
arrays) instead of ~0.5–1 µs more for typing them and choosing the compiled version, which was more than
the arithmetic of a lockstep tick's kernels (or, for the renderer's ~20 kernel calls a frame with up to 18
arguments, ~1 µs a call). The price: little is checked at the call (an array's dtype and dimensions are, its
strides are not). The callers must pass exactly the example's types — C-contiguous arrays of the example's dtypes
and dimensions (the arrays the kernel modules build themselves; a strided view would be read as if contiguous),
ints where the example has an int (a float there would be truncated).

``jit(fn, ..., noalias=True)`` compiles ``fn`` with numba's ``noalias`` flag: every array argument is declared to
LLVM as not overlapping any other (``noalias`` pointers). Without that, a loop that stores into one array while
it reads another at computed indices (the renderer's texture samples: ``acc[j] += tile[iy, ix]``) is left scalar,
because LLVM cannot rule out that the store changes what a later gather reads; with it, LLVM vectorizes the loop
(AVX2/AVX-512 gathers), with the same arithmetic per pixel, so the same numbers (no fast-math either way). The
price: such a kernel must never be called with overlapping arrays of which it writes one (read-only ones may be
the same array). numba's decorator has no such option; the flag is set by a compiler pipeline of our own
(``_noalias_pipeline``), and where this numba's pipeline does not accept that, the kernel is compiled without it.

The kernels hold the GIL (``nogil=False``): they last a microsecond, and releasing the GIL for one lets any
other thread of the process take it for up to a switch interval (5 ms) before the caller gets it back — with
the setpoint kernel compiled, the live client's control loop (which shares its process with MAVSDK's threads
and the watchdog) landed 11–46 cm off under load, measured, and 0.3 mm off with the GIL held.
"""

from __future__ import annotations

import importlib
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


def jit(fn: F, *example: Any, same: Callable[[Any, Any], bool] | None = None, direct: bool = False,
        numpy_errors: bool = False, nogil: bool = False, noalias: bool = False, inline: bool = False
        ) -> tuple[F, bool]:
    """(the compiled ``fn``, True) with numba, else (``fn``, False).

    ``example``: arguments to call it with once now, so that it is compiled (or loaded from numba's cache)
    at import and checked against ``fn`` there (``same(compiled_call, python_call)``, each a function of no
    argument returning the result to compare; by default the two results must be equal); a numba that
    cannot compile it, or that computes anything else, leaves ``fn`` (with a warning) instead of failing or
    differing in the middle of a flight. ``direct``: the entry point compiled for the example's types, without
    the dispatcher (see the module's docstring; checked on the example too), or the dispatcher where this numba
    has no such entry point. ``numpy_errors``: numba's ``error_model="numpy"`` — a float division by zero gives
    ±inf or nan as numpy's float32 scalars do (a kernel on numpy scalars, as the renderer's), instead of raising
    as Python's floats do; without the check per division numba can vectorize the loop. ``nogil``: the call
    releases the GIL, for kernels that last milliseconds (the renderer's per-pixel loops: the live mock's event
    loop keeps running while its streamer thread renders, as it did while numpy and OpenCV rendered) — not for the
    microsecond ones (the module's docstring). ``noalias``: the array arguments never overlap where the kernel
    writes one (the module's docstring), so that LLVM may vectorize its gathers. ``inline``: numba's
    ``inline="always"`` — a helper called from other compiled kernels is inlined into them at numba's level
    (compiled on its own it is a call into another LLVM module, which LLVM inlines only where it is small; the same
    arithmetic).
    """
    if _NUMBA is None:
        return fn, False
    failure: Exception | None = None
    # cache=True: compiled once per machine into __pycache__, later processes load it (~0.1 s); where that
    # cannot be written (a read-only install), compiled in every process instead.
    pipeline = _noalias_pipeline() if noalias else None
    attempts = [(True, pipeline), (False, pipeline)] + ([(True, None), (False, None)] if pipeline is not None else [])
    for cache, pipeline_class in attempts:
        try:
            options: dict[str, Any] = {} if pipeline_class is None else {"pipeline_class": pipeline_class}
            if inline:
                options["inline"] = "always"
            compiled = _NUMBA.njit(cache=cache, nogil=nogil, fastmath=False,
                                   error_model="numpy" if numpy_errors else "python", **options)(fn)
            if same is not None:
                agrees = same(lambda c=compiled: c(*example), lambda: fn(*example))
            else:
                agrees = not example or compiled(*example) == fn(*example)
            if not agrees:
                log.warning("numba's %s computes other numbers than Python's; using the Python one", fn.__name__)
                return fn, False
            if direct:
                entry = _entry_point(compiled, fn, example, same)
                if entry is not None:
                    return entry, True
            return compiled, True
        except Exception as exc:  # any failure to compile leaves the Python kernel
            failure = exc
    log.warning("numba could not compile %s (%s); using the Python one", fn.__name__, failure)
    return fn, False


_NOALIAS_PIPELINE: list[Any] = []  # the pipeline class, built once (numba's compiler is imported only with numba)


def _noalias_pipeline() -> Any:
    """numba's default compiler pipeline with the ``noalias`` flag set (see the module's docstring), or None where
    this numba has no such flag."""
    if not _NOALIAS_PIPELINE:
        try:
            compiler: Any = importlib.import_module("numba.core.compiler")
            if not hasattr(compiler.Flags(), "noalias"):
                raise AttributeError("numba's compiler flags have no noalias")

            class NoAliasCompiler(compiler.Compiler):  # type: ignore[misc]
                def __init__(self, typingctx: Any, targetctx: Any, library: Any, args: Any, return_type: Any,
                             flags: Any, locals: Any) -> None:
                    flags.noalias = True
                    super().__init__(typingctx, targetctx, library, args, return_type, flags, locals)

            _NOALIAS_PIPELINE.append(NoAliasCompiler)
        except Exception as exc:  # another numba's internals: compile without the flag
            log.info("numba's noalias flag is not available (%s); kernels compile without it", exc)
            _NOALIAS_PIPELINE.append(None)
    return _NOALIAS_PIPELINE[0]


def _entry_point(compiled: Any, fn: Any, example: tuple[Any, ...], same: Callable[[Any, Any], bool] | None
                 ) -> Any:
    """The compiled ``fn``'s entry point for the example's types (the only ones it was compiled for), checked on
    the example like the dispatcher; None where numba's internals do not offer it (the dispatcher then)."""
    try:
        (signature,) = compiled.signatures
        entry = compiled.overloads[signature].entry_point
        if same is not None:
            agrees = same(lambda: entry(*example), lambda: fn(*example))
        else:
            agrees = entry(*example) == fn(*example)
    except Exception as exc:  # another numba's internals: the dispatcher still works
        log.info("no direct entry point for %s (%s); calling through numba's dispatcher", fn.__name__, exc)
        return None
    return entry if agrees else None

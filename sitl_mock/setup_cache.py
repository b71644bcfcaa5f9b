"""A disk cache for the renderer's set-up tables (camera rays, texture tiles, marker prints), so that a new
process does not recompute what an earlier one on this machine already did — as numba caches its compiled
kernels. A camera-mode flight's set-up is ≈ 0.1 s of which these tables are most; a 7 s landing renders in
≈ 0.6 s, so the set-up is a sixth of a single flight's cost.

``disk_cached(name)`` wraps a pure function of hashable, ``repr``-stable arguments (numbers, strings, frozen
dataclasses) whose result is built of numpy arrays, tuples, lists, dicts and plain objects. An entry's key is
the SHA-256 of the function's name, ``repr`` of its arguments, the numpy and OpenCV versions and the source
text of every module of the ``sitl_mock`` package, so an edit anywhere in the renderer (or a changed
calibration, seed or ink) is a new entry, never a stale one. Arrays are stored in numpy's own format beside a
pickle of the rest, and come back with the writeable flag they had (numba compiles read-only and writeable
arrays as different types: a flipped flag would cost a compile).

Where: ``$OFLOW_SETUP_CACHE`` (a directory), else ``$XDG_CACHE_HOME/oflow-landing/setup``, else
``~/.cache/oflow-landing/setup``; ``OFLOW_SETUP_CACHE=0`` turns it off. Safe behaviour: any failure to read an
entry (missing, truncated, corrupt, from another Python) or to write one (read-only disk, full disk) is
logged at debug level and the function simply computes; entries are written to a temporary file and renamed
into place, so concurrent processes (a campaign's workers) never see half an entry. The cache holds what
this user's own processes wrote; it is not meant to be shared with untrusted users (pickle).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import hashlib
import io
import logging
import mmap
import os
import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import cv2
import numpy as np

LOG = logging.getLogger(__name__)

ENV = "OFLOW_SETUP_CACHE"
_FORMAT = 2  # bump when the entry layout below changes
_MAGIC = b"OFSC"
MAX_BYTES = 512 * 2**20
"""The cache directory's size bound (one pad layout's marker prints take ≈ 54 MB)."""
_ALIGN = 64  # arrays start at multiples of this (bytes) in an entry

P = ParamSpec("P")
R = TypeVar("R")


def cache_dir() -> Path | None:
    """The cache directory, or None when the cache is off (``OFLOW_SETUP_CACHE=0``)."""
    env = os.environ.get(ENV)
    if env is not None:
        return None if env.strip() in ("", "0") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "oflow-landing" / "setup"


@functools.lru_cache(maxsize=1)
def _code_hash() -> str:
    """The SHA-256 of every sitl_mock module's source (read once per process, ≈ 1 ms)."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    h.update(f"numpy {np.__version__} cv2 {cv2.__version__} format {_FORMAT}".encode())
    return h.hexdigest()


def entry_key(name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> str:
    """The entry's file name for ``name`` called with these arguments (TypeError for an argument
    ``_key_parts`` cannot key exactly)."""
    h = hashlib.sha256(_code_hash().encode())
    h.update(name.encode())
    _key_parts((args, sorted(kwargs.items())), h)
    return f"{name}-{h.hexdigest()[:32]}.bin"


def _key_parts(obj: Any, h: Any) -> None:
    """Feed an exact description of ``obj`` to the hash: scalars by their exact ``repr`` (a float's repr
    round-trips), containers item by item, dataclasses by their compared fields (what equality and so
    functools.lru_cache go by), arrays by dtype, shape and bytes. Anything else is a TypeError: a key that
    could collide must not be made."""
    if obj is None or isinstance(obj, (bool, int, float, str, bytes, enum.Enum)):
        h.update(f"{type(obj).__qualname__}:{obj!r};".encode())
    elif isinstance(obj, (tuple, list)):
        h.update(f"{type(obj).__qualname__}[{len(obj)}](".encode())
        for item in obj:
            _key_parts(item, h)
        h.update(b")")
    elif isinstance(obj, np.ndarray):
        if obj.dtype == object:
            raise TypeError("object arrays cannot be keyed")
        h.update(f"ndarray {obj.dtype.str} {obj.shape}:".encode())
        h.update(np.ascontiguousarray(obj).tobytes())
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        h.update(f"{type(obj).__module__}.{type(obj).__qualname__}(".encode())
        for f in dataclasses.fields(obj):
            if f.compare:
                h.update(f"{f.name}=".encode())
                _key_parts(getattr(obj, f.name), h)
        h.update(b")")
    else:
        raise TypeError(f"cannot key a {type(obj).__qualname__} exactly")


class _ArrayPickler(pickle.Pickler):
    """Pickles everything but numpy arrays, which it collects to be written in numpy's format."""

    def __init__(self, file: io.BytesIO) -> None:
        super().__init__(file, protocol=pickle.HIGHEST_PROTOCOL)
        self.arrays: list[np.ndarray[Any, Any]] = []

    def persistent_id(self, obj: Any) -> int | None:
        if type(obj) is np.ndarray and obj.dtype != object:
            self.arrays.append(obj)
            return len(self.arrays) - 1
        return None


class _ArrayUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BytesIO, arrays: list[np.ndarray[Any, Any]]) -> None:
        super().__init__(file)
        self._arrays = arrays

    def persistent_load(self, pid: Any) -> Any:
        return self._arrays[int(pid)]


def dumps(value: Any) -> bytes:
    """An entry: magic, the header's length, the header (a pickle of the value with its arrays replaced by
    indices, and each array's dtype, shape, byte offset and writeable flag), then the arrays' bytes, each at
    an offset that is a multiple of 64."""
    buf = io.BytesIO()
    pickler = _ArrayPickler(buf)
    pickler.dump(value)
    offset = 0
    layout: list[tuple[str, tuple[int, ...], int, bool]] = []
    for a in pickler.arrays:
        layout.append((a.dtype.str, a.shape, offset, bool(a.flags.writeable)))
        offset += -(-a.nbytes // _ALIGN) * _ALIGN
    header = pickle.dumps((buf.getvalue(), layout), protocol=pickle.HIGHEST_PROTOCOL)
    start = -(-(12 + len(header)) // _ALIGN) * _ALIGN
    out = bytearray(start + offset)
    out[:4] = _MAGIC
    out[4:12] = len(header).to_bytes(8, "little")
    out[12:12 + len(header)] = header
    for a, (_, _, off, _) in zip(pickler.arrays, layout, strict=True):
        out[start + off:start + off + a.nbytes] = np.ascontiguousarray(a).tobytes()
    return bytes(out)


def loads(data: Any) -> Any:
    """The value ``dumps`` stored in ``data`` (bytes, or an mmap: read-only arrays are then views of it, read
    from disk only where used; writeable ones are copies); ValueError (or pickle's errors) for anything else."""
    if bytes(data[:4]) != _MAGIC:
        raise ValueError("not a set-up cache entry")
    n = int.from_bytes(data[4:12], "little")
    pickled, layout = pickle.loads(data[12:12 + n])
    start = -(-(12 + n) // _ALIGN) * _ALIGN
    arrays = []
    for dtype_str, shape, off, writeable in layout:
        dtype = np.dtype(dtype_str)
        count = int(np.prod(shape, dtype=np.int64))
        if start + off + count * dtype.itemsize > len(data):
            raise ValueError("truncated entry")
        a = np.frombuffer(data, dtype, count, start + off).reshape(shape)
        arrays.append(a.copy() if writeable else a)
    return _ArrayUnpickler(io.BytesIO(pickled), arrays).load()


def _read(path: Path) -> Any:
    """The entry at ``path``, its arrays mapped from the file (FileNotFoundError when there is none)."""
    with open(path, "rb") as f:
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)  # the map outlives the file object
    value = loads(mm)
    with contextlib.suppress(OSError):
        os.utime(path)  # used now: _trim deletes the least recently used first
    return value


def disk_cached(name: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Decorate a pure set-up function (see the module docstring); ``name`` names its entries."""

    def wrap(fn: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(fn)
        def cached(*args: P.args, **kwargs: P.kwargs) -> R:
            root = cache_dir()
            if root is None:
                return fn(*args, **kwargs)
            try:
                path = root / entry_key(name, args, kwargs)
            except TypeError as exc:
                LOG.debug("set-up cache: %s not cached (%s)", name, exc)
                return fn(*args, **kwargs)
            try:
                value: R = _read(path)
                return value
            except FileNotFoundError:
                pass
            except Exception as exc:  # a corrupt or foreign entry: recompute and replace it
                LOG.debug("set-up cache: %s unreadable (%s); recomputing", path, exc)
            value = fn(*args, **kwargs)
            _store(path, value)
            return value

        return cached

    return wrap


def _store(path: Path, value: Any) -> None:
    try:
        data = dumps(value)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
        _trim(path.parent, keep=path)
    except Exception as exc:  # read-only or full disk, an unpicklable value: the cache is only an optimization
        LOG.debug("set-up cache: cannot write %s (%s)", path, exc)


def _trim(root: Path, keep: Path) -> None:
    """Delete the oldest entries (by modification time) until the directory holds at most MAX_BYTES: every
    edit of the renderer's code starts new entries, and the old ones would otherwise pile up."""
    entries = []
    for p in root.glob("*.bin"):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(size for _, size, _ in entries)
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= MAX_BYTES:
            break
        if p == keep:
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            total -= size

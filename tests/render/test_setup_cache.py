"""The renderer's disk cache of set-up tables (sitl_mock/setup_cache.py): values come back as stored (arrays,
flags, nesting), keys are exact, a bad entry or an unwritable directory only costs a recomputation, and the
frames a renderer draws from cached tables are the frames it draws from computed ones, to the bit."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pytest

from sitl_mock import render, render_kernels, render_pad, setup_cache
from sitl_mock.camera_model import load_camera
from sitl_mock.pad_layout import load_pad_layout
from sitl_mock.render import Renderer, RenderSettings, Scene, ScenePad
from sitl_mock.world import Sphere
from tests.render.helpers import state_at


class _Pair(NamedTuple):
    a: np.ndarray
    items: list[object]


@dataclasses.dataclass(frozen=True)
class _Key:
    x: float
    name: str
    scratch: dict[str, int] = dataclasses.field(default_factory=dict, compare=False)


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    root = tmp_path / "setup"
    monkeypatch.setenv(setup_cache.ENV, str(root))
    return root


def _counted():
    calls: list[tuple[object, ...]] = []

    @setup_cache.disk_cached("test-value")
    def make(*args: object) -> _Pair:
        calls.append(args)
        ro = np.arange(12, dtype=np.float32).reshape(3, 4)
        ro.setflags(write=False)
        return _Pair(ro, [np.ones(5, np.int64), {"k": (1.5, "s")}, np.zeros((0, 3)), None])

    return make, calls


def test_that_a_stored_value_comes_back_equal_with_its_flags(cache):
    make, calls = _counted()
    first = make(1)
    second = make(1)
    assert len(calls) == 1, "the second call must be read from disk"
    assert np.array_equal(first.a, second.a) and second.a.dtype == np.float32 and not second.a.flags.writeable
    assert np.array_equal(first.items[0], second.items[0]) and second.items[0].flags.writeable
    second.items[0][0] = 7  # a writeable array is the caller's own copy
    assert make(1).items[0][0] == 1
    assert second.items[1] == {"k": (1.5, "s")} and second.items[2].shape == (0, 3) and second.items[3] is None


def test_that_keys_are_exact(cache):
    make, calls = _counted()
    x = 0.1
    make(_Key(x, "a"))
    make(_Key(math.nextafter(x, 1.0), "a"))  # one ulp apart: another entry
    make(_Key(x, "b"))
    make(_Key(x, "a", {"ignored": 1}))  # a field equality ignores does not change the key
    make(np.array([1.0, 2.0]))
    make(np.array([1.0, 2.0 + 1e-12]))
    assert len(calls) == 5


def test_that_an_argument_it_cannot_key_is_computed_every_time(cache):
    make, calls = _counted()
    make(object())
    make(object())
    assert len(calls) == 2 and not cache.exists()


@pytest.mark.parametrize("damage", ["garbage", "truncate", "empty"])
def test_that_a_damaged_entry_is_recomputed_and_replaced(cache, damage):
    make, calls = _counted()
    make(2)
    (entry,) = cache.glob("*.bin")
    data = entry.read_bytes()
    entry.write_bytes({"garbage": b"x" * len(data), "truncate": data[: len(data) - 8], "empty": b""}[damage])
    value = make(2)
    assert len(calls) == 2 and np.array_equal(value.a, np.arange(12, dtype=np.float32).reshape(3, 4))
    make(2)
    assert len(calls) == 2, "the replaced entry must be good"


def test_that_off_means_no_files(tmp_path, monkeypatch):
    monkeypatch.setenv(setup_cache.ENV, "0")
    assert setup_cache.cache_dir() is None
    make, calls = _counted()
    make(3)
    make(3)
    assert len(calls) == 2


def test_that_an_unwritable_directory_only_costs_the_computation(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    monkeypatch.setenv(setup_cache.ENV, str(blocker / "setup"))  # cannot be created, even by root
    make, calls = _counted()
    assert np.array_equal(make(4).a, np.arange(12, dtype=np.float32).reshape(3, 4))
    make(4)
    assert len(calls) == 2


def test_that_the_directory_is_kept_below_its_bound(cache, monkeypatch):
    monkeypatch.setattr(setup_cache, "MAX_BYTES", 3000)
    make, _ = _counted()
    for i in range(20):
        make(i)
    total = sum(p.stat().st_size for p in cache.glob("*.bin"))
    assert total <= 3000 and len(list(cache.glob("*.bin"))) >= 1


def _clear_renderer_caches() -> None:
    render._camera_tables.cache_clear()
    render._textures.cache_clear()
    render_pad.cached_marker_print.cache_clear()
    render_pad.cached_packed_levels.cache_clear()


def test_that_frames_from_cached_tables_are_the_computed_ones_to_the_bit(cache):
    scene = Scene((0.0, 0.0, 0.0), (Sphere((2.0, 1.0, -2.0), 0.6),),
                  (ScenePad((0.0, 0.0, 0.0), load_pad_layout("board-4m")),))
    states = [state_at((-0.4 * h, 0.2 * h, -h), 10.0, -5.0, 30.0, time_s=i / 30.0)
              for i, h in enumerate((12.0, 4.0, 1.2, 0.3))]
    frames = []
    for _ in range(2):  # computed (and stored), then read back from disk
        _clear_renderer_caches()
        r = Renderer(load_camera("fisheye-320"), scene, RenderSettings())
        frames.append([r.render(s) for s in states])
    _clear_renderer_caches()
    names = {p.name.split("-")[0] for p in cache.glob("*.bin")}
    assert {"camera_tables", "textures", "marker_print"} <= names
    assert ("packed_levels" in names) == render_kernels.ENABLED
    for a, b in zip(*frames, strict=True):
        assert np.array_equal(a, b)

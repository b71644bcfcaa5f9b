"""Landing-pad layout files (configs/pads/NAME.yaml), the renderer's side: which ArUco markers a pad is printed
with, their sizes and where they sit relative to the pad's centre, the landing point.

The client reads the same files with its own loader (offboard/vision/pad_layout.py); tests/test_pad_contract.py
pins both to the same semantics. Format (docs/camera.md, "Pad layouts"):

    name: board-4m
    dictionary: DICT_4X4_50
    markers:                    # printed in this order: a later marker is printed over the earlier ones
      - id: 45
        size_m: 4.0             # side of the black square (ArUco's convention), m
        center_ne_m: [0.0, 0.0] # the marker's centre from the pad's centre: north, east (m)

A marker is axis-aligned (its image right = east, image down = south) and has a white quiet zone one cell
wide. Two markers are either side by side (their quiet zones may share paper, but neither's quiet zone
reaches the other's black square) or nested: the later one's patch (square + quiet zone) wholly inside the
earlier one's black square (printed over its cells). The loader is strict: any other overlap, repeated or
out-of-range ids, a size <= 0, an unknown dictionary or key raise one ConfigError naming the file and key.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2

from sitl_mock.config import STRICT, ConfigError, config_dir, parse_as, read_yaml

_EPS_M = 1e-9


@dataclass(frozen=True)
class PadMarker:
    """One marker of a layout: id, side of its black square (m), centre from the pad centre (north, east; m)."""

    __pydantic_config__ = STRICT
    id: int
    size_m: float
    center_ne_m: tuple[float, float] = (0.0, 0.0)


@dataclass(frozen=True)
class PadLayout:
    """A pad's markers (drawn in order) from one cv2.aruco predefined dictionary."""

    __pydantic_config__ = STRICT
    name: str
    dictionary: str
    markers: tuple[PadMarker, ...]

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(m.id for m in self.markers)

    def with_ids(self, ids: tuple[int, ...]) -> PadLayout:
        """The same layout printed with other ids (one per marker, in order)."""
        if len(ids) != len(self.markers):
            raise ValueError(f"layout {self.name} has {len(self.markers)} markers, got {len(ids)} ids")
        return replace(self, markers=tuple(replace(m, id=int(i)) for m, i in zip(self.markers, ids, strict=True)))

    def patch_half_m(self, marker: PadMarker) -> float:
        """Half the side of a marker's patch: its black square plus the one-cell quiet zone (m)."""
        cells = dictionary_bits(self.dictionary) + 2
        return 0.5 * marker.size_m * (cells + 2) / cells

    def extent_m(self) -> float:
        """Half the side of the smallest pad-centred square holding every patch (m)."""
        return max(max(abs(m.center_ne_m[0]), abs(m.center_ne_m[1])) + self.patch_half_m(m) for m in self.markers)


def single_marker_layout(dictionary: str, marker_id: int, size_m: float, name: str = "single") -> PadLayout:
    """A pad of one marker centred on the landing point (what a scenario without ``pads:`` is drawn with)."""
    return PadLayout(name, dictionary, (PadMarker(marker_id, size_m, (0.0, 0.0)),))


def dictionary_bits(dictionary: str) -> int:
    """Bits per side of a cv2.aruco predefined dictionary's markers (ValueError for an unknown name)."""
    return int(_dictionary(dictionary).markerSize)


def dictionary_size(dictionary: str) -> int:
    """How many markers a cv2.aruco predefined dictionary holds."""
    return int(_dictionary(dictionary).bytesList.shape[0])


def _dictionary(name: str) -> Any:
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise ValueError(f"not a cv2.aruco dictionary: {name}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def layout_path(name_or_path: str) -> Path:
    """configs/pads/NAME.yaml for a bare name, else the path itself."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    return config_dir() / "pads" / f"{name_or_path}.yaml"


def load_pad_layout(name_or_path: str) -> PadLayout:
    """A layout file by name (configs/pads/NAME.yaml) or path; ConfigError naming the file and key."""
    path = layout_path(name_or_path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such pad layout file")
    return parse_pad_layout(read_yaml(path), str(path))


def parse_pad_layout(data: Any, source: str) -> PadLayout:
    """Validate a layout document (see the module docstring)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping of pad layout keys")
    layout = parse_as(PadLayout, data, source)
    try:
        n_ids = dictionary_size(layout.dictionary)
    except ValueError:
        raise ConfigError(f"{source}: dictionary: not a cv2.aruco dictionary: {layout.dictionary}") from None
    if not layout.markers:
        raise ConfigError(f"{source}: markers: a layout needs at least one marker")
    for i, m in enumerate(layout.markers):
        if not 0 <= m.id < n_ids:
            raise ConfigError(f"{source}: markers.{i}.id: must be in 0..{n_ids - 1}")
        if m.id in layout.ids[:i]:
            raise ConfigError(f"{source}: markers.{i}.id: id {m.id} is used twice")
        if not m.size_m > 0.0:
            raise ConfigError(f"{source}: markers.{i}.size_m: must be > 0")
        for k, first in enumerate(layout.markers[:i]):
            if not _disjoint_or_nested(layout, first, m):
                raise ConfigError(
                    f"{source}: markers.{i}.center_ne_m: marker {m.id} overlaps marker {first.id} (markers {k} and "
                    f"{i} must be side by side, or the later one wholly inside the earlier one's black square)")
    return layout


def _disjoint_or_nested(layout: PadLayout, first: PadMarker, later: PadMarker) -> bool:
    """Whether ``later`` (printed over ``first``) leaves it whole or lies inside its black square."""
    dn = abs(first.center_ne_m[0] - later.center_ne_m[0])
    de = abs(first.center_ne_m[1] - later.center_ne_m[1])
    h1, h2 = layout.patch_half_m(first), layout.patch_half_m(later)
    # Side by side: quiet zones may share paper, but neither's quiet zone may cover the other's black square.
    apart = max(0.5 * first.size_m + h2, 0.5 * later.size_m + h1)
    if dn >= apart - _EPS_M or de >= apart - _EPS_M:
        return True
    inner = 0.5 * first.size_m - h2  # the later patch's centre must be this close to the first's centre
    return dn <= inner + _EPS_M and de <= inner + _EPS_M

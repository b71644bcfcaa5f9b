"""Landing-pad layout files (configs/pads/NAME.yaml), the client's side: the markers the target detector looks
for and where each sits relative to the pad's centre, the landing point whose bearing it measures.

The mock's renderer reads the same files with its own loader (sitl_mock/pad_layout.py); the two share no code
and tests/test_pad_contract.py pins them to the same semantics. Format (docs/camera.md, "Pad layouts"):

    name: board-4m
    dictionary: DICT_4X4_250          # a cv2.aruco predefined dictionary
    markers:                          # printed in this order (a later marker over the earlier ones)
      - id: 45
        size_m: 4.0                   # side of the black square (ArUco's convention), m
        center_ne_m: [0.0, 0.0]       # the marker's centre from the pad's centre: north, east (m)

Markers are axis-aligned: the marker image's right is east, its down is south, so cv2.aruco's corner order
(top-left, top-right, bottom-right, bottom-left) is north-west, north-east, south-east, south-west. Each has a
white quiet zone one cell wide; two markers are side by side (neither's quiet zone on the other's black
square) or nested (the later one's square and quiet zone inside the earlier one's black square). Strict: an
unknown or missing key, a wrong type, an unknown dictionary, an id out of range or used twice, a size <= 0,
or overlapping markers raise one ConfigError naming the file and the key.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import ConfigDict

from offboard.config import ConfigError, config_dir, read_yaml, validate_as

_STRICT = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
_EPS_M = 1e-9


@dataclass(frozen=True)
class LayoutMarker:
    """One marker: id, side of its black square (m), centre from the pad centre (north, east; m)."""

    __pydantic_config__ = _STRICT
    id: int
    size_m: float
    center_ne_m: tuple[float, float] = (0.0, 0.0)

    def corners_ne_m(self) -> NDArray[np.float64]:
        """The black square's corners (4×2, north and east from the pad centre, m) in cv2.aruco's order."""
        a = 0.5 * self.size_m
        n, e = self.center_ne_m
        return np.array([(n + a, e - a), (n + a, e + a), (n - a, e + a), (n - a, e - a)], np.float64)


@dataclass(frozen=True)
class PadLayout:
    """A pad's markers, from one cv2.aruco predefined dictionary."""

    __pydantic_config__ = _STRICT
    name: str
    dictionary: str
    markers: tuple[LayoutMarker, ...]

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(m.id for m in self.markers)

    def marker(self, marker_id: int) -> LayoutMarker:
        """The marker with this id (KeyError if the layout has none)."""
        for m in self.markers:
            if m.id == marker_id:
                return m
        raise KeyError(marker_id)

    def with_ids(self, ids: Sequence[int]) -> PadLayout:
        """The same pad printed with other ids, one per marker in order (ValueError: wrong count, repeated or
        out of the dictionary's range)."""
        ids = tuple(int(i) for i in ids)
        if len(ids) != len(self.markers):
            raise ValueError(f"layout {self.name} has {len(self.markers)} markers, got {len(ids)} ids")
        n = _dictionary_size(self.dictionary)
        if len(set(ids)) != len(ids) or not all(0 <= i < n for i in ids):
            raise ValueError(f"marker ids must be distinct and in 0..{n - 1}: {list(ids)}")
        return replace(self, markers=tuple(replace(m, id=i) for m, i in zip(self.markers, ids, strict=True)))

    @property
    def is_single_centred(self) -> bool:
        """One marker, centred on the landing point (its centre is where its diagonals cross)."""
        return len(self.markers) == 1 and self.markers[0].center_ne_m == (0.0, 0.0)


def _dictionary_size(name: str) -> int:
    if not name.startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise ValueError(f"not a cv2.aruco dictionary: {name}")
    return int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0])


def _bits(name: str) -> int:
    return int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).markerSize)


def pad_layout_path(name_or_path: str) -> Path:
    """configs/pads/NAME.yaml for a bare name, else the path itself."""
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    return config_dir() / "pads" / f"{name_or_path}.yaml"


def load_pad_layout(name_or_path: str) -> PadLayout:
    """A layout file by name (configs/pads/NAME.yaml) or path."""
    path = pad_layout_path(name_or_path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such pad layout file")
    return parse_pad_layout(read_yaml(path), str(path))


def parse_pad_layout(data: Any, source: str) -> PadLayout:
    """Validate a layout document (see the module docstring)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping of pad layout keys")
    layout: PadLayout = validate_as(PadLayout, data, source)
    try:
        n_ids = _dictionary_size(layout.dictionary)
    except ValueError:
        raise ConfigError(f"{source}: dictionary: not a cv2.aruco dictionary: {layout.dictionary}") from None
    if not layout.markers:
        raise ConfigError(f"{source}: markers: a layout needs at least one marker")
    cells = _bits(layout.dictionary) + 2
    quiet = (cells + 2) / cells  # patch side (square + one-cell quiet zone) over the square's side
    for i, m in enumerate(layout.markers):
        if not 0 <= m.id < n_ids:
            raise ConfigError(f"{source}: markers.{i}.id: must be in 0..{n_ids - 1}")
        if m.id in layout.ids[:i]:
            raise ConfigError(f"{source}: markers.{i}.id: id {m.id} is used twice")
        if not m.size_m > 0.0:
            raise ConfigError(f"{source}: markers.{i}.size_m: must be > 0")
        for k, first in enumerate(layout.markers[:i]):
            dn = abs(first.center_ne_m[0] - m.center_ne_m[0])
            de = abs(first.center_ne_m[1] - m.center_ne_m[1])
            half1, half2 = 0.5 * first.size_m, 0.5 * m.size_m
            apart = max(half1 + quiet * half2, half2 + quiet * half1)
            side_by_side = dn >= apart - _EPS_M or de >= apart - _EPS_M
            inner = half1 - quiet * half2
            nested = dn <= inner + _EPS_M and de <= inner + _EPS_M
            if not (side_by_side or nested):
                raise ConfigError(
                    f"{source}: markers.{i}.center_ne_m: marker {m.id} overlaps marker {first.id} (markers {k}"
                    f" and {i} must be side by side, or the later one wholly inside the earlier one's black square)")
    return layout


def single_marker(dictionary: str, marker_id: int, size_m: float = 1.0) -> PadLayout:
    """A pad of one marker centred on the landing point (its size does not matter to the bearing)."""
    return PadLayout("single", dictionary, (LayoutMarker(marker_id, size_m, (0.0, 0.0)),))

"""Random scenario sets: a generator spec + a seed → scenario documents with their tags (pure).

A generator spec (YAML; docs/campaigns.md) says how each scenario's start, pad, spheres, wind and vehicle,
noise and camera overrides are drawn. A value is a constant or a distribution::

    {uniform: [LO, HI]}                 # real, LO <= x <= HI
    {randint: [LO, HI]}                 # integer, both ends included
    {normal: [MEAN, SD], min: A, max: B}  # min/max optional: the draw is clipped to them
    {choice: [A, B, ...], weights: [..]}  # weights optional (equal)

The spheres of a scenario belong to one *obstacle class* drawn by weight: ``none``, ``near_pad`` (spheres
beside the pad: their nearest point, seen from above, within a distance of the pad centre), ``line_of_sight``
(spheres across the straight line from the start to the pad centre) or ``both``. Every sphere keeps clear of
the landing zone (a vertical cylinder around the pad centre), of the start, of the ground and of the other
spheres; a sphere that breaks a rule is drawn again, and a scenario whose spheres cannot be placed within
``max_tries`` draws is redrawn whole (start and pad included) up to ``max_tries`` times, then GenerateError
names the spec and what could not be placed.

Each scenario's random streams are independent per part (``pad``, ``start``, ``obstacles``, ``wind``, …),
seeded from (spec seed, scenario index, part): two specs that differ only in their wind draw the same pads,
starts and spheres, so a wind variant of a campaign flies the same geometry.

Frames: NED (north, east, down), metres; the ground is z = 0 and heights are -z. Bearings and headings are
degrees clockwise from north.
"""

from __future__ import annotations

import hashlib
import json
import math
import random
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sitl_mock.config import ConfigError

DISTRIBUTION_KINDS = ("uniform", "randint", "normal", "choice")
OBSTACLE_CLASSES = ("none", "near_pad", "line_of_sight", "both")
PASS_THROUGH = ("vehicle_params", "noise", "camera", "gains")  # scenario sections drawn key by key
ROUND_DIGITS = 4  # written values (0.1 mm, 1e-4 deg): constraints are checked on the rounded values


class GenerateError(ConfigError):
    """A generator spec that is malformed or whose constraints cannot be met; names the file and the key."""


# ---- distributions ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Dist:
    """A constant (``kind`` "const", ``args`` its value) or a distribution of DISTRIBUTION_KINDS."""

    kind: str
    args: tuple[Any, ...]
    lo: float | None = None  # normal's clip bounds
    hi: float | None = None
    weights: tuple[float, ...] | None = None

    def draw(self, rng: random.Random) -> Any:
        """One value."""
        if self.kind == "const":
            return self.args[0]
        if self.kind == "uniform":
            return rng.uniform(self.args[0], self.args[1])
        if self.kind == "randint":
            return rng.randint(self.args[0], self.args[1])
        if self.kind == "normal":
            x = rng.gauss(self.args[0], self.args[1])
            if self.lo is not None:
                x = max(self.lo, x)
            if self.hi is not None:
                x = min(self.hi, x)
            return x
        return rng.choices(self.args, weights=self.weights)[0]

    def bounds(self) -> tuple[float, float] | None:
        """The smallest and largest value it can draw, for numeric kinds (None otherwise)."""
        if self.kind in ("uniform", "randint"):
            return float(self.args[0]), float(self.args[1])
        if self.kind == "normal":
            return (self.lo if self.lo is not None else -math.inf, self.hi if self.hi is not None else math.inf)
        values = self.args if self.kind == "choice" else (self.args[0],)
        if all(_is_number(v) for v in values):
            return float(min(values)), float(max(values))
        return None


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def is_distribution(value: Any) -> bool:
    """A mapping with one of the distribution keys."""
    return isinstance(value, Mapping) and any(k in value for k in DISTRIBUTION_KINDS)


def parse_dist(value: Any, where: str) -> Dist:
    """A constant or a distribution mapping; GenerateError naming ``where`` (``file: key``)."""
    if not is_distribution(value):
        if isinstance(value, Mapping):
            raise GenerateError(f"{where}: expected a value or one of {{{', '.join(DISTRIBUTION_KINDS)}: ...}}")
        _check_plain(value, where)
        return Dist("const", (value,))
    kinds = [k for k in DISTRIBUTION_KINDS if k in value]
    if len(kinds) != 1:
        raise GenerateError(f"{where}: give one distribution, not {' and '.join(kinds)}")
    kind = kinds[0]
    allowed = {kind} | ({"min", "max"} if kind == "normal" else set()) | ({"weights"} if kind == "choice" else set())
    extra = sorted(set(value) - allowed)
    if extra:
        raise GenerateError(f"{where}.{extra[0]}: unknown key of a {kind} distribution")
    args = value[kind]
    key = f"{where}.{kind}"
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise GenerateError(f"{key}: expected a non-empty list of values")
        for i, a in enumerate(args):
            _check_plain(a, f"{key}.{i}")
        weights = value.get("weights")
        if weights is not None:
            if (not isinstance(weights, list) or len(weights) != len(args)
                    or not all(_is_number(w) and w >= 0 for w in weights) or not sum(weights) > 0):
                raise GenerateError(f"{where}.weights: expected {len(args)} numbers >= 0, not all 0")
            return Dist(kind, tuple(args), weights=tuple(float(w) for w in weights))
        return Dist(kind, tuple(args))
    if not isinstance(args, list) or len(args) != 2 or not all(_is_number(a) for a in args):
        raise GenerateError(f"{key}: expected [{'MEAN, SD' if kind == 'normal' else 'LO, HI'}] (two finite numbers)")
    a, b = args
    if kind == "randint":
        if not all(isinstance(x, int) for x in args):
            raise GenerateError(f"{key}: expected two integers")
        if a > b:
            raise GenerateError(f"{key}: LO must be <= HI")
        return Dist(kind, (a, b))
    if kind == "uniform":
        if a > b:
            raise GenerateError(f"{key}: LO must be <= HI")
        return Dist(kind, (float(a), float(b)))
    if b < 0:
        raise GenerateError(f"{key}: SD must be >= 0")
    lo, hi = value.get("min"), value.get("max")
    for name, bound in (("min", lo), ("max", hi)):
        if bound is not None and not _is_number(bound):
            raise GenerateError(f"{where}.{name}: expected a finite number")
    if lo is not None and hi is not None and lo > hi:
        raise GenerateError(f"{where}.min: must be <= max")
    return Dist(kind, (float(a), float(b)), None if lo is None else float(lo), None if hi is None else float(hi))


def _check_plain(value: Any, where: str) -> None:
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        raise GenerateError(f"{where}: expected plain finite data") from None


# ---- the spec ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NearPad:
    """Spheres beside the pad: ``distance_m`` is the horizontal distance from the pad centre to the sphere's
    silhouette seen from above (centre distance − radius); ``bottom_height_m`` the gap under the sphere."""

    count: Dist
    radius_m: Dist
    distance_m: Dist
    azimuth_deg: Dist
    bottom_height_m: Dist


@dataclass(frozen=True)
class LineOfSight:
    """Spheres across the start → pad-centre line: centre at ``fraction`` along it (0 at the start), moved
    off the line by ``offset`` radii (< 1: the line passes through the sphere) in a random direction."""

    count: Dist
    radius_m: Dist
    fraction: Dist
    offset: Dist


@dataclass(frozen=True)
class GeneratorSpec:
    """A parsed generator spec (module docstring; docs/campaigns.md)."""

    name: str
    count: int
    seed: int
    source: str
    pad: dict[str, Dist]
    start: dict[str, Dist]
    classes: tuple[tuple[str, float], ...]
    near_pad: NearPad
    line_of_sight: LineOfSight
    landing_zone_radius_m: float
    start_clearance_m: float
    sphere_gap_m: float
    ground_clearance_m: float
    max_tries: int
    wind: dict[str, Dist]
    sections: tuple[tuple[str, Any], ...]  # PASS_THROUGH sections: nested mappings of Dist
    time_limit_s: Dist
    fingerprint: str  # of the spec's content, count and seed: a set is regenerated identically from it


PAD_KEYS = {"layout": "board-4m", "north_m": 0.0, "east_m": 0.0}
START_KEYS = {"distance_m": {"uniform": [0.0, 12.0]}, "bearing_deg": {"uniform": [0.0, 360.0]},
              "height_m": {"uniform": [2.0, 20.0]}, "speed_m_s": 0.0, "heading_deg": {"uniform": [0.0, 360.0]},
              "vertical_speed_m_s": 0.0, "yaw_deg": {"uniform": [-180.0, 180.0]}}
NEAR_PAD_KEYS = {"count": 1, "radius_m": {"uniform": [0.3, 1.0]}, "distance_m": {"uniform": [1.0, 2.0]},
                 "azimuth_deg": {"uniform": [0.0, 360.0]}, "bottom_height_m": {"uniform": [0.1, 1.5]}}
LOS_KEYS = {"count": 1, "radius_m": {"uniform": [0.4, 1.2]}, "fraction": {"uniform": [0.25, 0.75]},
            "offset": {"uniform": [0.0, 0.7]}}
OBSTACLE_KEYS = {"classes", "near_pad", "line_of_sight", "landing_zone_radius_m", "start_clearance_m",
                 "sphere_gap_m", "ground_clearance_m", "max_tries"}
WIND_KEYS = {"speed_m_s": 0.0, "direction_deg": {"uniform": [0.0, 360.0]}, "vertical_m_s": 0.0,
             "gust_amplitude_m_s": 0.0, "gust_period_s": 4.0}
TOP_KEYS = {"name", "count", "seed", "pad", "start", "obstacles", "wind", "time_limit_s", *PASS_THROUGH}


def _section(data: Any, key: str, defaults: Mapping[str, Any], where: str) -> dict[str, Dist]:
    raw = data.get(key, {})
    if raw is None:
        raw = {}
    if not isinstance(raw, Mapping):
        raise GenerateError(f"{where}{key}: expected a mapping")
    unknown = sorted(set(raw) - set(defaults))
    if unknown:
        raise GenerateError(f"{where}{key}.{unknown[0]}: unknown key (expected {', '.join(defaults)})")
    return {k: parse_dist(raw.get(k, d), f"{where}{key}.{k}") for k, d in defaults.items()}


def _numeric(d: Dist, where: str, lo: float | None = None, hi: float | None = None, integer: bool = False,
             strict_lo: bool = False) -> None:
    """Every value ``d`` can draw is a number within [lo, hi] (or (lo, hi] with strict_lo)."""
    b = d.bounds()
    if b is None:
        raise GenerateError(f"{where}: expected numbers")
    if integer and not (d.kind == "randint" or (d.kind in ("const", "choice") and all(
            isinstance(v, int) and not isinstance(v, bool) for v in d.args))):
        raise GenerateError(f"{where}: expected integers (a constant, a choice of integers or randint)")
    if lo is not None and (b[0] < lo or (strict_lo and b[0] <= lo)):
        raise GenerateError(f"{where}: every value must be {'>' if strict_lo else '>='} {lo:g}")
    if hi is not None and b[1] > hi:
        raise GenerateError(f"{where}: every value must be <= {hi:g}")


def _sections(data: Mapping[str, Any], key: str, where: str) -> Any:
    """A pass-through section as nested mappings whose leaves are Dist."""
    def walk(node: Any, path: str) -> Any:
        if isinstance(node, Mapping) and not is_distribution(node):
            out = {}
            for k, v in node.items():
                if not isinstance(k, str):
                    raise GenerateError(f"{path}: keys must be strings")
                out[k] = walk(v, f"{path}.{k}")
            return out
        return parse_dist(node, path)

    raw = data.get(key, {}) or {}
    if not isinstance(raw, Mapping):
        raise GenerateError(f"{where}{key}: expected a mapping")
    return walk(raw, f"{where}{key}")


def _positive_number(data: Mapping[str, Any], key: str, default: float, where: str, allow_zero: bool = True) -> float:
    v = data.get(key, default)
    if not _is_number(v) or v < 0 or (not allow_zero and v == 0):
        raise GenerateError(f"{where}{key}: expected a number {'>=' if allow_zero else '>'} 0")
    return float(v)


def parse_generator(data: Any, source: str, prefix: str = "", count: int | None = None,
                    seed: int | None = None) -> GeneratorSpec:
    """Validate a generator spec; ``prefix`` is its key path in the file (``generate.`` inside a campaign).
    ``count`` and ``seed`` replace the spec's own. Raises GenerateError naming ``source`` and the key."""
    where = f"{source}: {prefix}"
    if not isinstance(data, Mapping):
        raise GenerateError(f"{source}: {prefix.rstrip('.') or '(top level)'}: expected a mapping of generator keys")
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise GenerateError(f"{where}{unknown[0]}: unknown key")
    name = data.get("name")
    if not isinstance(name, str) or not name or not all(c.isalnum() or c in "-_." for c in name):
        raise GenerateError(f"{where}name: expected a non-empty name (letters, digits, - _ .)")
    n = data.get("count") if count is None else count
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise GenerateError(f"{where}count: expected an integer >= 1")
    s = data.get("seed", 0) if seed is None else seed
    if not isinstance(s, int) or isinstance(s, bool):
        raise GenerateError(f"{where}seed: expected an integer")

    pad = _section(data, "pad", PAD_KEYS, where)
    layout = pad["layout"]
    if not all(isinstance(v, str) and v for v in (layout.args if layout.kind in ("const", "choice") else (0,))):
        raise GenerateError(f"{where}pad.layout: expected a pad layout name (configs/pads/) or a choice of them")
    for k in ("north_m", "east_m"):
        _numeric(pad[k], f"{where}pad.{k}")
    start = _section(data, "start", START_KEYS, where)
    _numeric(start["distance_m"], f"{where}start.distance_m", lo=0.0)
    _numeric(start["height_m"], f"{where}start.height_m", lo=0.0, strict_lo=True)
    _numeric(start["speed_m_s"], f"{where}start.speed_m_s", lo=0.0)
    for k in ("bearing_deg", "heading_deg", "vertical_speed_m_s", "yaw_deg"):
        _numeric(start[k], f"{where}start.{k}")

    obs = data.get("obstacles", {}) or {}
    ow = f"{where}obstacles."
    if not isinstance(obs, Mapping):
        raise GenerateError(f"{where}obstacles: expected a mapping")
    unknown = sorted(set(obs) - OBSTACLE_KEYS)
    if unknown:
        raise GenerateError(f"{ow}{unknown[0]}: unknown key (expected {', '.join(sorted(OBSTACLE_KEYS))})")
    classes_raw = obs.get("classes", {"none": 1.0})
    if not isinstance(classes_raw, Mapping) or not classes_raw:
        raise GenerateError(f"{ow}classes: expected a mapping of obstacle class → weight")
    classes = []
    for c, w in classes_raw.items():
        if c not in OBSTACLE_CLASSES:
            raise GenerateError(f"{ow}classes.{c}: unknown class (expected {', '.join(OBSTACLE_CLASSES)})")
        if not _is_number(w) or w < 0:
            raise GenerateError(f"{ow}classes.{c}: expected a weight >= 0")
        classes.append((str(c), float(w)))
    if not sum(w for _, w in classes) > 0:
        raise GenerateError(f"{ow}classes: the weights are all 0")
    near = _section(obs, "near_pad", NEAR_PAD_KEYS, ow)
    los = _section(obs, "line_of_sight", LOS_KEYS, ow)
    for sec, d in (("near_pad", near), ("line_of_sight", los)):
        _numeric(d["count"], f"{ow}{sec}.count", lo=1, integer=True)
        _numeric(d["radius_m"], f"{ow}{sec}.radius_m", lo=0.0, strict_lo=True)
    _numeric(near["distance_m"], f"{ow}near_pad.distance_m", lo=0.0)
    _numeric(near["azimuth_deg"], f"{ow}near_pad.azimuth_deg")
    _numeric(near["bottom_height_m"], f"{ow}near_pad.bottom_height_m", lo=0.0)
    _numeric(los["fraction"], f"{ow}line_of_sight.fraction", lo=0.0, hi=1.0)
    _numeric(los["offset"], f"{ow}line_of_sight.offset", lo=0.0)
    max_tries = obs.get("max_tries", 200)
    if not isinstance(max_tries, int) or isinstance(max_tries, bool) or max_tries < 1:
        raise GenerateError(f"{ow}max_tries: expected an integer >= 1")

    wind = _section(data, "wind", WIND_KEYS, where)
    _numeric(wind["speed_m_s"], f"{where}wind.speed_m_s", lo=0.0)
    _numeric(wind["gust_amplitude_m_s"], f"{where}wind.gust_amplitude_m_s", lo=0.0)
    _numeric(wind["gust_period_s"], f"{where}wind.gust_period_s", lo=0.0, strict_lo=True)
    for k in ("direction_deg", "vertical_m_s"):
        _numeric(wind[k], f"{where}wind.{k}")
    sections = tuple((k, _sections(data, k, where)) for k in PASS_THROUGH if data.get(k))
    tl = parse_dist(data.get("time_limit_s", 120.0), f"{where}time_limit_s")
    _numeric(tl, f"{where}time_limit_s", lo=0.0, strict_lo=True)

    canonical = json.dumps({"spec": data, "count": n, "seed": s}, sort_keys=True, default=str)
    return GeneratorSpec(
        name=name, count=n, seed=s, source=source, pad=pad, start=start, classes=tuple(classes),
        near_pad=NearPad(**near), line_of_sight=LineOfSight(**los),
        landing_zone_radius_m=_positive_number(obs, "landing_zone_radius_m", 1.0, ow),
        start_clearance_m=_positive_number(obs, "start_clearance_m", 1.0, ow),
        sphere_gap_m=_positive_number(obs, "sphere_gap_m", 0.3, ow),
        ground_clearance_m=_positive_number(obs, "ground_clearance_m", 0.05, ow, allow_zero=False),
        max_tries=max_tries, wind=wind, sections=sections, time_limit_s=tl,
        fingerprint=hashlib.sha256(canonical.encode()).hexdigest()[:16])


# ---- drawing ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Generated:
    """One generated scenario: its index in the set, file name, scenario document and tags (the drawn
    parameters a summary breaks results down by)."""

    index: int
    name: str
    document: dict[str, Any]
    tags: dict[str, Any]


def _rng(seed: int, index: int, part: str, attempt: int) -> random.Random:
    digest = hashlib.sha256(f"{seed}/{index}/{part}/{attempt}".encode()).digest()
    return random.Random(int.from_bytes(digest[:8], "little"))


def _r(x: float) -> float:
    return round(float(x), ROUND_DIGITS) + 0.0  # + 0.0: no "-0.0" in the files


def _draw_tree(node: Any, rng: random.Random) -> Any:
    if isinstance(node, Dist):
        v = node.draw(rng)
        return _r(v) if isinstance(v, float) else v
    return {k: _draw_tree(v, rng) for k, v in node.items()}


@dataclass(frozen=True)
class SphereDraw:
    """A sphere (NED centre, radius) and the class that placed it."""

    center_ned_m: tuple[float, float, float]
    radius_m: float
    kind: str


def sphere_violations(spec: GeneratorSpec, sphere: SphereDraw, pad_ne: tuple[float, float],
                      start_ned: tuple[float, float, float], others: Sequence[SphereDraw]) -> list[str]:
    """The placement rules ``sphere`` breaks (empty: it may be placed): clear of the landing zone, the start,
    the ground and the other spheres by the spec's margins."""
    c, r = sphere.center_ned_m, sphere.radius_m
    out = []
    if math.hypot(c[0] - pad_ne[0], c[1] - pad_ne[1]) - r < spec.landing_zone_radius_m:
        out.append("landing zone")
    if -c[2] - r < spec.ground_clearance_m:
        out.append("ground")
    if math.dist(c, start_ned) - r < spec.start_clearance_m:
        out.append("start")
    for o in others:
        if math.dist(c, o.center_ned_m) - r - o.radius_m < spec.sphere_gap_m:
            out.append("another sphere")
            break
    return out


def _near_pad_sphere(spec: GeneratorSpec, rng: random.Random, pad_ne: tuple[float, float]) -> SphereDraw:
    p = spec.near_pad
    r = float(p.radius_m.draw(rng))
    d = float(p.distance_m.draw(rng)) + r
    az = math.radians(float(p.azimuth_deg.draw(rng)))
    h = float(p.bottom_height_m.draw(rng)) + r
    return SphereDraw((_r(pad_ne[0] + d * math.cos(az)), _r(pad_ne[1] + d * math.sin(az)), _r(-h)), _r(r),
                      "near_pad")


def _los_sphere(spec: GeneratorSpec, rng: random.Random, pad_ne: tuple[float, float],
                start: tuple[float, float, float]) -> SphereDraw:
    p = spec.line_of_sight
    r = float(p.radius_m.draw(rng))
    t = float(p.fraction.draw(rng))
    off = float(p.offset.draw(rng)) * r
    phi = rng.uniform(0.0, 2.0 * math.pi)
    target = (pad_ne[0], pad_ne[1], 0.0)
    line = tuple(target[i] - start[i] for i in range(3))
    length = math.sqrt(sum(x * x for x in line))
    u = tuple(x / length for x in line)
    # Two unit vectors perpendicular to the line: e1 horizontal (or north when the line is vertical), e2 = u × e1.
    e1 = (-u[1], u[0], 0.0)
    n1 = math.hypot(e1[0], e1[1])
    e1 = (e1[0] / n1, e1[1] / n1, 0.0) if n1 > 1e-9 else (1.0, 0.0, 0.0)
    e2 = (u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2], u[0] * e1[1] - u[1] * e1[0])
    c = tuple(start[i] + t * line[i] + off * (math.cos(phi) * e1[i] + math.sin(phi) * e2[i]) for i in range(3))
    return SphereDraw((_r(c[0]), _r(c[1]), _r(c[2])), _r(r), "line_of_sight")


def segment_hits_sphere(a: Sequence[float], b: Sequence[float], center: Sequence[float], radius: float) -> bool:
    """Whether the segment a → b passes within ``radius`` of ``center`` (the sphere hides b from a)."""
    ab = [b[i] - a[i] for i in range(3)]
    ac = [center[i] - a[i] for i in range(3)]
    n2 = sum(x * x for x in ab)
    t = 0.0 if n2 == 0 else max(0.0, min(1.0, sum(ab[i] * ac[i] for i in range(3)) / n2))
    return math.dist([a[i] + t * ab[i] for i in range(3)], center) < radius


def _place_spheres(spec: GeneratorSpec, cls: str, rng: random.Random, pad_ne: tuple[float, float],
                   start: tuple[float, float, float]) -> tuple[list[SphereDraw], str | None]:
    """The class's spheres, each drawn until it breaks no rule (``max_tries`` draws each); (spheres, None) or
    ([], what could not be placed)."""
    kinds = {"none": (), "near_pad": ("near_pad",), "line_of_sight": ("line_of_sight",),
             "both": ("near_pad", "line_of_sight")}[cls]
    placed: list[SphereDraw] = []
    for kind in kinds:
        count = int((spec.near_pad if kind == "near_pad" else spec.line_of_sight).count.draw(rng))
        for k in range(count):
            broken: list[str] = []
            for _ in range(spec.max_tries):
                s = (_near_pad_sphere(spec, rng, pad_ne) if kind == "near_pad"
                     else _los_sphere(spec, rng, pad_ne, start))
                broken = sphere_violations(spec, s, pad_ne, start, placed)
                if not broken:
                    placed.append(s)
                    break
            else:
                return [], f"{kind} sphere {k + 1} (it kept overlapping: {', '.join(broken)})"
    return placed, None


def generate_one(spec: GeneratorSpec, index: int) -> Generated:
    """Scenario ``index`` of the set (deterministic from the spec, its seed and the index)."""
    failure = ""
    for attempt in range(spec.max_tries):
        def rng(part: str, attempt: int = attempt) -> random.Random:
            return _rng(spec.seed, index, part, attempt)

        g = _try_one(spec, index, rng)
        if isinstance(g, Generated):
            return g
        failure = g
    raise GenerateError(f"{spec.source}: obstacles: scenario {index}: could not place the {failure} in "
                        f"{spec.max_tries} redraws of the scenario; loosen the sphere ranges or the margins "
                        "(landing_zone_radius_m, start_clearance_m, sphere_gap_m, ground_clearance_m)")


def _try_one(spec: GeneratorSpec, index: int, rng: Callable[[str], random.Random]) -> Generated | str:
    pr = rng("pad")
    layout = spec.pad["layout"].draw(pr)
    pad_ne = (_r(spec.pad["north_m"].draw(pr)), _r(spec.pad["east_m"].draw(pr)))
    sr = rng("start")
    st = {k: float(d.draw(sr)) for k, d in spec.start.items()}
    bearing = math.radians(st["bearing_deg"])
    start = (_r(pad_ne[0] + st["distance_m"] * math.cos(bearing)),
             _r(pad_ne[1] + st["distance_m"] * math.sin(bearing)), _r(-st["height_m"]))
    heading = math.radians(st["heading_deg"])
    velocity = [_r(st["speed_m_s"] * math.cos(heading)), _r(st["speed_m_s"] * math.sin(heading)),
                _r(st["vertical_speed_m_s"])]
    yaw = _r((st["yaw_deg"] + 180.0) % 360.0 - 180.0)

    orng = rng("obstacles")
    total = sum(w for _, w in spec.classes)
    cls = orng.choices([c for c, _ in spec.classes], weights=[w / total for _, w in spec.classes])[0]
    spheres, failure = _place_spheres(spec, cls, orng, pad_ne, start)
    if failure is not None:
        return failure

    wr = rng("wind")
    w = {k: float(d.draw(wr)) for k, d in spec.wind.items()}
    wdir = math.radians(w["direction_deg"])
    wind = {"velocity_ned_m_s": [_r(w["speed_m_s"] * math.cos(wdir)), _r(w["speed_m_s"] * math.sin(wdir)),
                                 _r(w["vertical_m_s"])],
            "gust_amplitude_m_s": _r(w["gust_amplitude_m_s"]), "gust_period_s": _r(w["gust_period_s"])}

    name = f"{spec.name}-{index:04d}"
    doc: dict[str, Any] = {
        "name": name,
        "vehicle": {"position_ned_m": list(start), "velocity_ned_m_s": velocity, "yaw_deg": yaw},
        "pads": [{"position_ned_m": [pad_ne[0], pad_ne[1], 0.0], "layout": layout}],
        "obstacles": [{"center_ned_m": list(s.center_ned_m), "radius_m": s.radius_m} for s in spheres],
        "wind": wind,
    }
    for key, tree in spec.sections:
        doc[key] = _draw_tree(tree, rng(key))
    tl = spec.time_limit_s.draw(rng("time_limit_s"))
    doc["time_limit_s"] = _r(tl)

    target = (pad_ne[0], pad_ne[1], 0.0)
    tags: dict[str, Any] = {
        "obstacle_class": cls,
        "n_near_pad": sum(s.kind == "near_pad" for s in spheres),
        "n_line_of_sight": sum(s.kind == "line_of_sight" for s in spheres),
        "pad_hidden_at_start": any(segment_hits_sphere(start, target, s.center_ned_m, s.radius_m) for s in spheres),
        "pad_layout": layout,
        "pad_north_m": pad_ne[0], "pad_east_m": pad_ne[1],
        "start_distance_m": _r(st["distance_m"]), "start_height_m": _r(st["height_m"]),
        "start_bearing_deg": _r(st["bearing_deg"] % 360.0), "start_speed_m_s": _r(st["speed_m_s"]),
        "yaw_deg": yaw,
        "wind_speed_m_s": _r(w["speed_m_s"]), "wind_direction_deg": _r(w["direction_deg"] % 360.0),
        "gust_amplitude_m_s": _r(w["gust_amplitude_m_s"]),
    }
    vp = doc.get("vehicle_params", {})
    if isinstance(vp, dict) and _is_number(vp.get("hover_thrust")):
        tags["hover_thrust"] = vp["hover_thrust"]
    return Generated(index, name, doc, tags)


def generate(spec: GeneratorSpec) -> list[Generated]:
    """The whole set: scenarios 0 .. count − 1."""
    return [generate_one(spec, i) for i in range(spec.count)]

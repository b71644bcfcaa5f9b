"""The scenario file: one landing, as every tool that flies one reads it (format in docs/architecture).

A scenario gives the start, the target (or a list of landing pads) and the obstacles, and may override the
defaults of configs/: ``vehicle_params`` (keys of configs/vehicle.yaml), ``noise`` (keys of
configs/measurements/ideal.yaml, the simulated measurement noise; keys not given keep their defaults), ``wind``,
and two sections this package carries without interpreting: ``gains`` (the controller's, validated by the
client side) and ``camera`` (the camera model's). A scenario that cannot be flown — a missing, unknown or
mistyped key, a start below the ground or inside an obstacle, an obstacle touching the ground, a target
off the ground plane, a pad whose layout does not exist, ids repeated between pads, overlapping pads —
raises one ConfigError naming the file and the key.

``pads:`` (optional, instead of ``target:``) lists the landing pads in mission order, each
``{position_ned_m: [x, y, 0], layout: NAME, marker_ids: [...]}``: ``layout`` names a file of configs/pads/
(or is a path), ``marker_ids`` (optional; one per marker of the layout, in its order) prints the pad with
other ids than the layout file's, so that several pads of one layout can be told apart. Pad 1 is the
scenario's target. Without ``pads:``, ``target:`` is pad 1, drawn as the camera section's render settings
say (one marker).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from sitl_mock.config import STRICT, ConfigError, config_dir, merged, parse_as, read_yaml
from sitl_mock.geometry import Vec3
from sitl_mock.pad_layout import PadLayout, dictionary_size, layout_path, load_pad_layout
from sitl_mock.vehicle import VehicleParams
from sitl_mock.world import Sphere, Wind, surface_distance_m

# The file-facing schema: same fields as the model types, with pydantic's strict config attached.


@dataclass(frozen=True)
class _Sphere:
    __pydantic_config__ = STRICT
    center_ned_m: tuple[float, float, float]
    radius_m: float


@dataclass(frozen=True)
class _Wind:
    __pydantic_config__ = STRICT
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_amplitude_m_s: float = 0.0
    gust_period_s: float = 4.0


@dataclass(frozen=True)
class VehicleStart:
    """Where the camera starts (NED m), how fast (NED m/s) and where it points (yaw, degrees from north)."""

    __pydantic_config__ = STRICT
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_deg: float = 0.0


@dataclass(frozen=True)
class Target:
    """The landing point, on the ground plane (z = 0)."""

    __pydantic_config__ = STRICT
    position_ned_m: tuple[float, float, float]


@dataclass(frozen=True)
class _PadFile:
    __pydantic_config__ = STRICT
    position_ned_m: tuple[float, float, float]
    layout: str
    marker_ids: tuple[int, ...] | None = None


@dataclass(frozen=True)
class Pad:
    """A landing pad: its number (1-based, the ``pads:`` list's order), centre (the landing point, on z = 0,
    NED m) and layout, printed with this pad's marker ids; ``layout_name`` is the file's ``layout`` value (a
    name under configs/pads/ or a path: what a client loads with its own loader). Both are None for a
    scenario's ``target:`` (the renderer draws it from its settings, the client looks for its own pad)."""

    number: int
    position_ned_m: Vec3
    layout: PadLayout | None
    layout_name: str | None = None


@dataclass(frozen=True)
class MeasurementNoise:
    """Noise and visibility of the simulated (``ideal``) measurements, as the paper's section 5 uses them.

    ``bearing_deg``: σ of the angular error of the target bearing; ``w_relative``: σ of the error of w = v/h
    relative to |w| (plus ``w_floor_1_s`` absolute); ``divergence_relative``: σ of the relative error of ḋ/d;
    ``obstacle_bearing_deg``: σ of the obstacle bearings; ``field_of_view_deg``: full cone angle around the
    camera axis (body down) inside which the target and obstacles are seen, None for a spherical camera.
    """

    __pydantic_config__ = STRICT
    bearing_deg: float = 0.0
    w_relative: float = 0.0
    w_floor_1_s: float = 0.0
    divergence_relative: float = 0.0
    obstacle_bearing_deg: float = 0.0
    field_of_view_deg: float | None = None
    seed: int = 0


@dataclass(frozen=True)
class _ScenarioFile:
    __pydantic_config__ = STRICT
    name: str
    vehicle: VehicleStart
    target: Target | None = None
    pads: tuple[_PadFile, ...] | None = None
    obstacles: tuple[_Sphere, ...] = ()
    wind: _Wind = field(default_factory=_Wind)
    noise: dict[str, Any] = field(default_factory=dict)
    vehicle_params: dict[str, Any] = field(default_factory=dict)
    gains: dict[str, Any] = field(default_factory=dict)
    camera: dict[str, Any] = field(default_factory=dict)
    time_limit_s: float = 120.0


@dataclass(frozen=True)
class Scenario:
    """One landing to fly. ``source`` is the file it came from (for messages). ``target_ned_m`` is pad 1's
    centre; ``pads`` every pad (at least the target's)."""

    name: str
    start: VehicleStart
    target_ned_m: Vec3
    obstacles: tuple[Sphere, ...]
    wind: Wind
    noise: MeasurementNoise
    vehicle: VehicleParams
    gains: dict[str, Any]
    camera: dict[str, Any]
    time_limit_s: float
    source: str
    pads: tuple[Pad, ...] = ()


@dataclass(frozen=True)
class _VehicleParamsFile:
    """configs/vehicle.yaml's schema: exactly VehicleParams' fields."""

    __pydantic_config__ = STRICT
    mass_kg: float
    gravity_m_s2: float
    hover_thrust: float
    thrust_time_constant_s: float
    attitude_time_constant_s: float
    yaw_weight: float
    rate_time_constant_s: float
    max_rate_roll_pitch_rad_s: float
    max_rate_yaw_rad_s: float
    drag_n_s_m: float
    gear_height_m: float
    radius_m: float
    gyro_noise_rad_s: float
    gyro_bias_rad_s: tuple[float, float, float]
    accel_noise_m_s2: float
    accel_bias_m_s2: tuple[float, float, float]


def vehicle_params_from(data: dict[str, Any], source: str, prefix: str = "") -> VehicleParams:
    """Validate a complete vehicle parameter mapping into VehicleParams."""
    raw = parse_as(_VehicleParamsFile, data, source, prefix)
    params = VehicleParams(**{f.name: getattr(raw, f.name) for f in fields(VehicleParams)})
    try:
        params.validate()
    except ValueError as exc:
        raise ConfigError(f"{source}: {prefix + '.' if prefix else ''}{exc}") from None
    return params


def default_vehicle_data() -> dict[str, Any]:
    """configs/vehicle.yaml as a mapping (the defaults a scenario's vehicle_params override)."""
    path = config_dir() / "vehicle.yaml"
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: (top level): expected a mapping")
    vehicle_params_from(data, str(path))  # the defaults themselves must be complete and valid
    return data


def load_vehicle_params() -> VehicleParams:
    """The default vehicle of configs/vehicle.yaml."""
    return vehicle_params_from(default_vehicle_data(), str(config_dir() / "vehicle.yaml"))


_noise_cache: dict[tuple[str, int, int], dict[str, Any]] = {}


def default_noise_data() -> dict[str, Any]:
    """configs/measurements/ideal.yaml: the noise a scenario's ``noise`` section is merged over.

    Every scenario parse merges it, so the file is read and validated once per (path, mtime, size), not once
    per flight (that YAML parse was most of a campaign flight's parse); a copy is returned."""
    path = config_dir() / "measurements" / "ideal.yaml"
    try:
        st = path.stat()
        key: tuple[str, int, int] | None = (str(path), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None  # read_yaml says why
    cached = _noise_cache.get(key) if key is not None else None
    if cached is not None:
        return copy.deepcopy(cached)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: (top level): expected a mapping")
    parse_as(MeasurementNoise, data, str(path))
    if key is not None:
        _noise_cache.clear()
        _noise_cache[key] = copy.deepcopy(data)
    return data


def parse_scenario(data: Any, source: str, vehicle_defaults: dict[str, Any] | None = None) -> Scenario:
    """Validate a scenario document; raise ConfigError naming ``source`` and the offending key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping of scenario keys")
    raw = parse_as(_ScenarioFile, data, source)
    base = default_vehicle_data() if vehicle_defaults is None else vehicle_defaults
    unknown = sorted(set(raw.vehicle_params) - set(base))
    if unknown:
        raise ConfigError(f"{source}: vehicle_params.{unknown[0]}: unknown key")
    vehicle = vehicle_params_from(merged(base, raw.vehicle_params), source, "vehicle_params")
    noise = parse_as(MeasurementNoise, merged(default_noise_data(), raw.noise), source, "noise")
    obstacles = tuple(Sphere(o.center_ned_m, o.radius_m) for o in raw.obstacles)
    pads = _pads(raw, source)
    scenario = Scenario(
        name=raw.name,
        start=raw.vehicle,
        target_ned_m=pads[0].position_ned_m,
        obstacles=obstacles,
        wind=Wind(raw.wind.velocity_ned_m_s, raw.wind.gust_amplitude_m_s, raw.wind.gust_period_s),
        noise=noise,
        vehicle=vehicle,
        gains=raw.gains,
        camera=raw.camera,
        time_limit_s=raw.time_limit_s,
        source=source,
        pads=pads,
    )
    _check_geometry(scenario)
    return scenario


def _pads(raw: _ScenarioFile, source: str) -> tuple[Pad, ...]:
    """The pads of ``pads:`` (layouts loaded, ids applied), or the ``target:`` as pad 1; ConfigError naming
    the key for a missing layout, wrong ids, ids shared between pads, overlapping pads."""
    if raw.pads is not None and raw.target is not None:
        raise ConfigError(f"{source}: pads: give either target or pads, not both (pad 1 is the target)")
    if raw.pads is None:
        if raw.target is None:
            raise ConfigError(f"{source}: target: missing key")
        return (Pad(1, raw.target.position_ned_m, None),)
    if not raw.pads:
        raise ConfigError(f"{source}: pads: needs at least one pad")
    pads: list[Pad] = []
    used: dict[tuple[str, int], int] = {}
    for i, p in enumerate(raw.pads):
        key = f"pads.{i}"
        if abs(p.position_ned_m[2]) > 1e-6:
            raise ConfigError(f"{source}: {key}.position_ned_m: a pad must lie on the ground plane (z = 0)")
        if not layout_path(p.layout).is_file():
            raise ConfigError(f"{source}: {key}.layout: no pad layout {p.layout!r} ({layout_path(p.layout)})")
        try:
            layout = load_pad_layout(p.layout)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {key}.layout: {exc}") from None
        if p.marker_ids is not None:
            if len(p.marker_ids) != len(layout.markers):
                raise ConfigError(f"{source}: {key}.marker_ids: layout {layout.name} has {len(layout.markers)} "
                                  f"markers, got {len(p.marker_ids)} ids")
            n_ids = dictionary_size(layout.dictionary)
            for k, mid in enumerate(p.marker_ids):
                if not 0 <= mid < n_ids:
                    raise ConfigError(f"{source}: {key}.marker_ids.{k}: must be in 0..{n_ids - 1}")
                if mid in p.marker_ids[:k]:
                    raise ConfigError(f"{source}: {key}.marker_ids.{k}: id {mid} is used twice")
            layout = layout.with_ids(p.marker_ids)
        for mid in layout.ids:
            other = used.get((layout.dictionary, mid))
            if other is not None:
                raise ConfigError(f"{source}: {key}.marker_ids: marker id {mid} is also on pad {other} "
                                  "(pads need distinct ids)")
            used[(layout.dictionary, mid)] = i + 1
        pad = Pad(i + 1, p.position_ned_m, layout, p.layout)
        for q in pads:
            assert q.layout is not None
            reach = layout.extent_m() + q.layout.extent_m()
            if (abs(pad.position_ned_m[0] - q.position_ned_m[0]) < reach
                    and abs(pad.position_ned_m[1] - q.position_ned_m[1]) < reach):
                raise ConfigError(f"{source}: {key}.position_ned_m: pad {pad.number} overlaps pad {q.number}")
        pads.append(pad)
    return tuple(pads)


def _check_geometry(s: Scenario) -> None:
    src = s.source
    if abs(s.target_ned_m[2]) > 1e-6:
        raise ConfigError(f"{src}: target.position_ned_m: the target must lie on the ground plane (z = 0)")
    height = -s.start.position_ned_m[2]
    if height <= s.vehicle.gear_height_m:
        raise ConfigError(
            f"{src}: vehicle.position_ned_m: start height {height:.3f} m is at or below the ground "
            f"(the camera rests {s.vehicle.gear_height_m} m up on its gear)"
        )
    if not s.time_limit_s > 0.0:
        raise ConfigError(f"{src}: time_limit_s: must be > 0")
    if s.wind.gust_period_s <= 0.0:
        raise ConfigError(f"{src}: wind.gust_period_s: must be > 0")
    n = s.noise
    for key in ("bearing_deg", "w_relative", "w_floor_1_s", "divergence_relative", "obstacle_bearing_deg"):
        if getattr(n, key) < 0.0:
            raise ConfigError(f"{src}: noise.{key}: must be >= 0")
    if n.field_of_view_deg is not None and not 0.0 < n.field_of_view_deg <= 360.0:
        raise ConfigError(f"{src}: noise.field_of_view_deg: must be in (0, 360]")
    for i, o in enumerate(s.obstacles):
        if not o.radius_m > 0.0:
            raise ConfigError(f"{src}: obstacles.{i}.radius_m: must be > 0")
        if -o.center_ned_m[2] - o.radius_m <= 0.0:
            raise ConfigError(f"{src}: obstacles.{i}.center_ned_m: the sphere touches the ground")
        if surface_distance_m(s.start.position_ned_m, o) <= s.vehicle.radius_m:
            raise ConfigError(f"{src}: vehicle.position_ned_m: the start is inside obstacle {i}")
        for p in s.pads:
            if surface_distance_m(p.position_ned_m, o) <= s.vehicle.radius_m:
                if p.layout is None:
                    raise ConfigError(f"{src}: target.position_ned_m: the target is under obstacle {i}")
                raise ConfigError(f"{src}: pads.{p.number - 1}.position_ned_m: pad {p.number} is under obstacle {i}")


def load_scenario(path: Path, vehicle_defaults: dict[str, Any] | None = None) -> Scenario:
    """Read and validate one scenario file."""
    return parse_scenario(read_yaml(path), str(path), vehicle_defaults)


def scenario_files(paths: list[Path]) -> list[Path]:
    """Expand files and directories (recursively, *.yaml and *.yml, sorted) into scenario files."""
    out: list[Path] = []
    for p in paths:
        if p.is_dir():
            out.extend(sorted(q for q in p.rglob("*") if q.suffix in (".yaml", ".yml") and q.is_file()))
        else:
            out.append(p)
    return out


"""Monte-Carlo campaigns: a grid of conditions × sites × seeds, flown on any executor, resumable.

A campaign spec (YAML) names base scenarios (the *sites*), law presets, the measurement source, a number of
noise seeds, and a *grid*: axes whose keys are dotted paths into the scenario document
(``vehicle_params.hover_thrust``, ``wind.velocity_ned_m_s``, ``gains.k_m_s``, ``noise.w_relative``, …) or
``assumed_hover_thrust`` (the hover thrust the controller believes; null = the vehicle's true one), each with
a list of values. Every combination of law × grid point × site × seed is one flight::

    name: hover-error
    scenarios: [configs/scenarios/fig1]   # files or directories, relative to the spec file
    laws: [product, paper]
    measurements: ideal                   # or camera
    seeds: 4                              # noise.seed 0..3 (or a list of seeds)
    grid:
      vehicle_params.hover_thrust: [0.45, 0.5, 0.6]
      assumed_hover_thrust: [0.5]
      wind.velocity_ned_m_s: [[0, 0, 0], [3, 0, 0]]

What travels to a worker is plain data: each flight's complete scenario document (the grid's values already
written in), the resolved law preset and the vehicle defaults, so a worker needs the code and configs/ of
the same checkout but none of the campaign's files. A flight's *key* names it (source, law, grid point,
seed); a results file that already holds a key is not flown again (resume). A flight is deterministic from
its document, so the results do not depend on the executor, the batching or the order.
"""

from __future__ import annotations

import copy
import itertools
import json
import logging
import math
import os
import socket
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

from offboard.config import ConfigError as ClientConfigError
from offboard.config import LawConfig, load_law
from offboard.sim.executors import Executor, WorkerLost
from offboard.sim.generate import GeneratorSpec, parse_generator
from offboard.sim.lockstep import Flight, SimConfig, fly
from offboard.sim.scenario_set import read_spec, tags_by_file, write_set
from sitl_mock.config import ConfigError, read_yaml
from sitl_mock.result import EndReason, LandingResult, refused
from sitl_mock.scenario import Scenario, default_noise_data, default_vehicle_data, parse_scenario, scenario_files

log = logging.getLogger(__name__)

MEASUREMENT_SOURCES = ("ideal", "camera")
SIM_AXES = ("assumed_hover_thrust", "estimate_hover")  # grid axes that are SimConfig fields, not scenario keys
IMU_RATE_HZ = 250.0  # accelerometer samples for the in-flight hover-thrust estimate (the physics rate)
SCENARIO_CACHE_SIZE = 512  # parsed scenarios kept per worker process (a parse costs ~4 ms)


def source_factory(kind: str) -> tuple[Callable[[Scenario], Any], float]:
    """The measurement source factory for a kind, and the rate (Hz) it measures at."""
    if kind == "ideal":
        from offboard.sim.ideal import IdealSource

        return (lambda s: IdealSource(s, s.noise)), SimConfig.measurement_rate_hz
    if kind == "camera":
        from offboard.sim.camera_source import CAMERA_RATE_HZ, make_camera_source

        return make_camera_source, CAMERA_RATE_HZ
    raise ValueError(f"unknown measurement source {kind!r} (choose from {', '.join(MEASUREMENT_SOURCES)})")


@dataclass(frozen=True)
class FlightSpec:
    """One flight, as plain data: what a worker needs to fly it, and the labels of its results row.

    ``document`` is the complete scenario document (None when the file could not be read: ``error`` says
    why and the flight is refused without flying). ``params`` are the grid's values for this flight.
    """

    key: str
    index: int
    source: str
    document: Any
    law: LawConfig
    measurements: str
    seed: int | None = None
    assumed_hover_thrust: float | None = None
    record: bool = False
    params: tuple[tuple[str, Any], ...] = ()
    error: str | None = None
    estimate_hover: bool = False  # learn the hover thrust in flight from the IMU (offboard/hover.py)
    tags: tuple[tuple[str, Any], ...] = ()  # a generated scenario's tags (offboard/sim/scenario_set.py)

    @property
    def condition(self) -> str:
        """The flight's condition: law and grid point (sites and seeds are its samples)."""
        return condition_label(self.law.name, self.params)


def condition_label(law: str, params: Sequence[tuple[str, Any]]) -> str:
    """``law`` or ``law k=v k=v`` (values in compact JSON)."""
    parts = [law] + [f"{k}={json.dumps(v, separators=(',', ':'))}" for k, v in params]
    return " ".join(parts)


@dataclass(frozen=True)
class Batch:
    """Several flights for one worker (amortizes the round trip) and the defaults they share."""

    flights: tuple[FlightSpec, ...]
    vehicle_defaults: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Outcome:
    """A flown flight: its spec's key and index, the flight, the wall and CPU time it took, where it ran."""

    key: str
    index: int
    flight: Flight
    wall_s: float
    worker: str
    scenario_columns: dict[str, Any] = field(default_factory=dict)
    cpu_s: float = 0.0  # CPU time of the worker process for this flight (the cost, whatever the load)
    lost: bool = False  # never flown: its worker died on every attempt


# ---- the worker side --------------------------------------------------------------------------------------

_scenario_cache: dict[str, Scenario] = {}


def _parse(spec: FlightSpec, vehicle_defaults: dict[str, Any] | None) -> Scenario:
    """Parse a flight's document, reusing the parse of a document that differs only in its noise seed."""
    doc = spec.document
    seed: Any = None
    stripped = doc
    if isinstance(doc, dict) and isinstance(doc.get("noise"), dict):
        seed = doc["noise"].get("seed")
        if isinstance(seed, int) and not isinstance(seed, bool):
            stripped = dict(doc)
            stripped["noise"] = {k: v for k, v in doc["noise"].items() if k != "seed"}
        else:
            seed = None
    try:
        cache_key = spec.source + "\0" + json.dumps(stripped, sort_keys=True, allow_nan=True)
    except (TypeError, ValueError):
        return parse_scenario(doc, spec.source, vehicle_defaults)
    base = _scenario_cache.get(cache_key)
    if base is None:
        base = parse_scenario(stripped, spec.source, vehicle_defaults)
        if len(_scenario_cache) >= SCENARIO_CACHE_SIZE:
            _scenario_cache.clear()
        _scenario_cache[cache_key] = base
    if seed is None:
        return base
    return replace(base, noise=replace(base.noise, seed=seed))


def scenario_columns(s: Scenario) -> dict[str, Any]:
    """The scenario's parameters as results-row columns (start relative to the target, wind, vehicle)."""
    p, v, w = s.start.position_ned_m, s.start.velocity_ned_m_s, s.wind.velocity_ned_m_s
    return {"start_north_m": p[0] - s.target_ned_m[0], "start_east_m": p[1] - s.target_ned_m[1],
            "start_height_m": -p[2], "start_speed_m_s": math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]),
            "wind_north_m_s": w[0], "wind_east_m_s": w[1], "wind_down_m_s": w[2],
            "gust_amplitude_m_s": s.wind.gust_amplitude_m_s, "hover_thrust": s.vehicle.hover_thrust,
            "n_obstacles": len(s.obstacles)}


def fly_spec(spec: FlightSpec, vehicle_defaults: dict[str, Any] | None = None) -> tuple[Flight, Scenario | None]:
    """Fly one flight (and return the scenario flown); a scenario that cannot be flown becomes a refused
    result, never an exception."""
    if spec.error is not None:
        return Flight(replace(refused(Path(spec.source).stem, spec.source, spec.error), law=spec.law.name,
                              measurements=spec.measurements)), None
    scenario: Scenario | None = None
    try:
        scenario = _parse(spec, vehicle_defaults)
        make_source, rate_hz = source_factory(spec.measurements)
        cfg = SimConfig(measurement_rate_hz=rate_hz, record_every_s=0.1 if spec.record else None,
                        assumed_hover_thrust=spec.assumed_hover_thrust,
                        imu_rate_hz=IMU_RATE_HZ if spec.estimate_hover else None,
                        estimate_hover=spec.estimate_hover)
        return fly(scenario, spec.law, make_source, cfg), scenario
    except (ConfigError, ClientConfigError, ValueError) as exc:
        # ValueError: a combination the loaders cannot see alone (e.g. a vehicle whose hover thrust does not
        # fit the law's thrust limits); refused like a bad file, never a crash of the whole campaign.
        name = spec.document.get("name") if isinstance(spec.document, dict) else None
        return Flight(replace(refused(str(name or Path(spec.source).stem), spec.source, str(exc)),
                              law=spec.law.name, measurements=spec.measurements)), scenario


def fly_batch(batch: Batch) -> list[Outcome]:
    """Fly a batch's flights in order (the function every executor runs)."""
    worker = f"{socket.gethostname()}:{os.getpid()}"
    vd = batch.vehicle_defaults or None
    out = []
    for spec in batch.flights:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            flight, scenario = fly_spec(spec, vd)
        except Exception as exc:  # a bug in one flight must not end the campaign: that flight says what it was
            log.exception("flight %s failed", spec.key)
            name = spec.document.get("name") if isinstance(spec.document, dict) else None
            flight = Flight(LandingResult(str(name or Path(spec.source).stem), False, False, None, None, None, 0.0,
                                          None, EndReason.ABORTED, f"error: {type(exc).__name__}: {exc}",
                                          law=spec.law.name, measurements=spec.measurements, source=spec.source))
            scenario = None
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        cols = scenario_columns(scenario) if scenario is not None else {}
        out.append(Outcome(spec.key, spec.index, flight, wall, worker, cols, cpu))
    return out


def executor_retries(executor: Executor) -> int:
    """The retries an executor gives a work item whose worker died."""
    return int(getattr(executor, "max_retries", 3))


def lost_outcome(spec: FlightSpec, lost: WorkerLost) -> Outcome:
    """The outcome of a flight whose worker died on every attempt: aborted, with the reason."""
    name = spec.document.get("name") if isinstance(spec.document, dict) else None
    result = LandingResult(str(name or Path(spec.source).stem), False, False, None, None, None, 0.0, None,
                           EndReason.ABORTED, f"not flown: {lost.detail}", law=spec.law.name,
                           measurements=spec.measurements, source=spec.source)
    return Outcome(spec.key, spec.index, Flight(result), 0.0, "", lost=True)


# ---- the driver side --------------------------------------------------------------------------------------


class Progress:
    """A progress bar with rate and ETA on a terminal; a line every 10 % otherwise."""

    def __init__(self, total: int, stream: TextIO = sys.stderr, enabled: bool = True, done: int = 0) -> None:
        self.total, self.stream, self.enabled = total, stream, enabled and total > 1
        self.start = time.monotonic()
        self.skipped = done
        self.done = done
        self._tty = stream.isatty()
        self._next_report = 0.1

    def tick(self, n: int = 1) -> None:
        """``n`` more flights done."""
        self.done += n
        if not self.enabled:
            return
        frac = self.done / self.total if self.total else 1.0
        elapsed = time.monotonic() - self.start
        flown = self.done - self.skipped
        rate = flown / elapsed if elapsed > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else math.inf
        eta_txt = f"{eta:5.0f} s" if math.isfinite(eta) else "    ?"
        if self._tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r[{bar:<30}] {self.done}/{self.total} {elapsed:6.1f} s {rate:7.1f} flights/s "
                              f"ETA {eta_txt}")
            if self.done >= self.total:
                self.stream.write("\n")
            self.stream.flush()
        elif frac >= self._next_report or self.done >= self.total:
            self.stream.write(f"{self.done}/{self.total} flights, {elapsed:.1f} s, {rate:.1f} flights/s, "
                              f"ETA {eta_txt.strip()}\n")
            self.stream.flush()
            while self._next_report <= frac:
                self._next_report += 0.1


def default_batch_size(n_flights: int, workers: int, measurements: str) -> int:
    """Flights per work item: a camera flight (seconds) alone, ideal ones (tens of ms) in batches small
    enough that every worker gets several (load balance, little lost on a retry)."""
    if measurements == "camera":
        return 1
    return max(1, min(32, n_flights // max(1, 8 * workers)))


def run_flights(
    specs: Sequence[FlightSpec],
    executor: Executor,
    on_outcomes: Callable[[list[Outcome]], None] | None = None,
    batch_size: int | None = None,
    progress: Progress | None = None,
    vehicle_defaults: dict[str, Any] | None = None,
) -> Iterator[Outcome]:
    """Fly specs on an executor; yield outcomes as they arrive (completion order, not index order)."""
    if not specs:
        return
    kinds = {s.measurements for s in specs}
    size = batch_size or default_batch_size(len(specs), executor.workers,
                                            "camera" if "camera" in kinds else "ideal")
    vd = vehicle_defaults if vehicle_defaults is not None else default_vehicle_data()
    batches = [Batch(tuple(specs[i:i + size]), vd) for i in range(0, len(specs), size)]
    for idx, out in executor.run(fly_batch, batches):
        outcomes = ([lost_outcome(s, out) for s in batches[idx].flights] if isinstance(out, WorkerLost)
                    else list(out))
        if on_outcomes is not None:
            on_outcomes(outcomes)
        if progress is not None:
            progress.tick(len(outcomes))
        yield from outcomes


# ---- campaign specs ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign file (see the module docstring)."""

    name: str
    scenarios: tuple[Path, ...]
    laws: tuple[str, ...]
    measurements: str
    seeds: tuple[int, ...]
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    time_limit_s: float | None
    source: str
    generate: GeneratorSpec | None = None  # fly a generated set (written by materialize) instead of files


CAMPAIGN_KEYS = {"name", "scenarios", "generate", "laws", "measurements", "seeds", "grid", "time_limit_s"}


def parse_campaign(data: Any, source: str, base_dir: Path | None = None) -> CampaignSpec:
    """Validate a campaign document; raise ConfigError naming the file and the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: (top level): expected a mapping of campaign keys")
    unknown = sorted(set(data) - CAMPAIGN_KEYS)
    if unknown:
        raise ConfigError(f"{source}: {unknown[0]}: unknown key")
    if "name" not in data:
        raise ConfigError(f"{source}: name: missing key")
    if ("scenarios" in data) == ("generate" in data):
        raise ConfigError(f"{source}: scenarios: give either scenarios (files or directories) or generate "
                          "(a generator spec), not both" if "scenarios" in data else
                          f"{source}: scenarios: missing key (or generate)")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: name: expected a non-empty string")
    generator: GeneratorSpec | None = None
    paths: tuple[Path, ...] = ()
    if "generate" in data:
        generator = parse_generator(data["generate"], source, "generate.")
    else:
        scen = data["scenarios"]
        if isinstance(scen, str):
            scen = [scen]
        if not isinstance(scen, list) or not scen or not all(isinstance(s, str) for s in scen):
            raise ConfigError(f"{source}: scenarios: expected a list of files or directories")
        base = base_dir or Path(".")
        paths = tuple((base / s) if not Path(s).is_absolute() else Path(s) for s in scen)
        for s, p in zip(scen, paths, strict=True):
            if not p.exists():
                raise ConfigError(f"{source}: scenarios: no such file or directory: {s}")
    laws = data.get("laws", ["product"])
    if isinstance(laws, str):
        laws = [laws]
    if not isinstance(laws, list) or not laws or not all(isinstance(x, str) for x in laws):
        raise ConfigError(f"{source}: laws: expected a list of law preset names")
    meas = data.get("measurements", "ideal")
    if meas not in MEASUREMENT_SOURCES:
        raise ConfigError(f"{source}: measurements: expected one of {', '.join(MEASUREMENT_SOURCES)}")
    seeds_raw = data.get("seeds", 1)
    if isinstance(seeds_raw, int) and not isinstance(seeds_raw, bool):
        if seeds_raw < 1:
            raise ConfigError(f"{source}: seeds: must be >= 1")
        seeds = tuple(range(seeds_raw))
    elif (isinstance(seeds_raw, list) and seeds_raw
          and all(isinstance(x, int) and not isinstance(x, bool) for x in seeds_raw)):
        seeds = tuple(seeds_raw)
        if len(set(seeds)) != len(seeds):
            raise ConfigError(f"{source}: seeds: repeated seed")
    else:
        raise ConfigError(f"{source}: seeds: expected a count or a list of integers")
    grid_raw = data.get("grid") or {}
    if not isinstance(grid_raw, dict):
        raise ConfigError(f"{source}: grid: expected a mapping of axis → list of values")
    grid = []
    for axis, values in grid_raw.items():
        if not isinstance(axis, str) or not axis:
            raise ConfigError(f"{source}: grid: axis names must be strings")
        if axis not in SIM_AXES and ("." not in axis or axis.split(".")[0] not in
                                     {"vehicle", "target", "wind", "noise", "vehicle_params", "gains",
                                      "camera", "time_limit_s"}):
            raise ConfigError(f"{source}: grid.{axis}: expected a scenario key path (vehicle_params.X, "
                              f"wind.X, noise.X, gains.X, …) or one of {', '.join(SIM_AXES)}")
        if axis.startswith("noise.seed"):
            raise ConfigError(f"{source}: grid.{axis}: use the campaign's seeds key")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: grid.{axis}: expected a non-empty list of values")
        if axis == "estimate_hover" and not all(isinstance(v, bool) for v in values):
            raise ConfigError(f"{source}: grid.{axis}: expected a list of true/false")
        try:
            json.dumps(values, allow_nan=False)
        except (TypeError, ValueError):
            raise ConfigError(f"{source}: grid.{axis}: values must be plain finite data") from None
        grid.append((axis, tuple(values)))
    tl = data.get("time_limit_s")
    if tl is not None and not (isinstance(tl, int | float) and not isinstance(tl, bool) and tl > 0):
        raise ConfigError(f"{source}: time_limit_s: must be a number > 0")
    return CampaignSpec(name, paths, tuple(laws), meas, seeds, tuple(grid),
                        float(tl) if tl is not None else None, source, generator)


def load_campaign(path: Path) -> CampaignSpec:
    """Read a campaign file (its scenario paths are relative to the file's directory; ``extends:`` resolved,
    offboard/sim/scenario_set.py)."""
    return parse_campaign(read_spec(path), str(path), path.parent)


def materialize(spec: CampaignSpec, directory: Path, replace_set: bool = False) -> CampaignSpec:
    """A campaign with a ``generate:`` section: its set written into ``directory`` (regenerated identically
    on a rerun; a directory holding another spec's set is refused, or with ``replace_set`` replaced), and the
    campaign flying it."""
    if spec.generate is None:
        return spec
    write_set(spec.generate, directory, replace=replace_set)
    return replace(spec, scenarios=(directory,))


def _set_path(doc: dict[str, Any], dotted: str, value: Any) -> None:
    keys = dotted.split(".")
    node = doc
    for k in keys[:-1]:
        child = node.get(k)
        if not isinstance(child, dict):
            child = {}
            node[k] = child
        node = child
    node[keys[-1]] = copy.deepcopy(value)


def read_documents(paths: Sequence[Path]) -> list[tuple[str, Any, str | None]]:
    """(source, document, error) for every scenario file under paths (read on the driver: what travels).

    The measurement-noise defaults (configs/measurements/ideal.yaml) are written into each document's
    ``noise`` section here, so a worker's own copy of that file cannot change a result.
    """
    noise_defaults = default_noise_data()
    out: list[tuple[str, Any, str | None]] = []
    for p in scenario_files(list(paths)):
        try:
            doc = read_yaml(p)
        except ConfigError as exc:
            out.append((str(p), None, str(exc)))
            continue
        if isinstance(doc, dict) and isinstance(doc.get("noise", {}), dict):
            doc = {**doc, "noise": {**noise_defaults, **(doc.get("noise") or {})}}
        out.append((str(p), doc, None))
    return out


def expand(spec: CampaignSpec, laws: Sequence[LawConfig]) -> list[FlightSpec]:
    """Every flight of a campaign, in a fixed order (law, grid point, site, seed)."""
    docs = read_documents(spec.scenarios)
    tags = tags_by_file(list(spec.scenarios))
    axes = [a for a, _ in spec.grid]
    points = list(itertools.product(*(v for _, v in spec.grid))) if spec.grid else [()]
    flights: list[FlightSpec] = []
    for law in laws:
        for point in points:
            params = tuple(zip(axes, point, strict=True))
            assumed, estimate = None, False
            for a, v in params:
                if a == "assumed_hover_thrust":
                    assumed = None if v is None else float(v)
                if a == "estimate_hover":
                    estimate = bool(v)
            for source, doc, error in docs:
                for seed in spec.seeds:
                    d: Any = doc
                    if error is None and isinstance(doc, dict):
                        d = copy.deepcopy(doc)
                        for a, v in params:
                            if a not in SIM_AXES:
                                _set_path(d, a, v)
                        if spec.time_limit_s is not None:
                            d["time_limit_s"] = spec.time_limit_s
                        noise = d.get("noise")
                        if noise is None:
                            d["noise"] = noise = {}
                        if isinstance(noise, dict):
                            noise["seed"] = seed
                    key = f"{source}|{condition_label(law.name, params)}|seed={seed}"
                    flights.append(FlightSpec(key, len(flights), source, d, law, spec.measurements, seed,
                                              assumed, False, params, error, estimate,
                                              tuple(tags.get(source, {}).items())))
    return flights


def resolve_laws(names: Sequence[str]) -> list[LawConfig]:
    """Load every law preset once, on the driver (so the preset travels, not its name)."""
    return [load_law(n) for n in names]


def run_campaign(
    specs: Sequence[FlightSpec],
    executor: Executor,
    out_path: Path,
    resume: bool = True,
    batch_size: int | None = None,
    progress: bool = True,
    on_start: Callable[[int, int], None] | None = None,
) -> tuple[int, int]:
    """Fly the flights not yet in ``out_path`` and append their rows as they arrive.

    Returns (flights already there, flights flown now). Interrupting (KeyboardInterrupt) keeps every row
    already written; the next run with the same path flies only the rest.
    """
    from offboard.sim.results_store import ResultsStore, make_row, param_kinds

    params = param_kinds(specs)
    store = ResultsStore(out_path, params, resume=resume)
    done = store.done_keys
    todo = [s for s in specs if s.key not in done]
    skipped = len(specs) - len(todo)
    if on_start is not None:
        on_start(skipped, len(todo))
    by_key = {s.key: s for s in todo}
    bar = Progress(len(specs), enabled=progress, done=skipped)

    lost: list[str] = []

    def write(outcomes: list[Outcome]) -> None:
        # A flight whose worker died on every attempt is not written: a rerun flies it again.
        kept = [o for o in outcomes if not o.lost]
        lost.extend(o.key for o in outcomes if o.lost)
        store.append(make_row(by_key[o.key], o, o.scenario_columns, params) for o in kept)

    flown = 0
    try:
        for o in run_flights(todo, executor, on_outcomes=write, batch_size=batch_size, progress=bar):
            flown += not o.lost
    finally:
        store.close()
    if lost:
        log.warning("%d flights were not flown (their workers died %d times); run again to retry them: %s",
                    len(lost), executor_retries(executor) + 1, ", ".join(lost[:5]))
    return skipped, flown

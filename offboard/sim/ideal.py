"""The ``ideal`` measurement source: the paper's section 5 measurement model.

The quantities the law uses — target bearing b, w = v/h and each visible obstacle's (p_i, ḋ_i/d_i) — are
computed from the true state and corrupted with Gaussian noise (MeasurementNoise), optionally restricted to a
camera's cone of view around the body's down axis. It stands in for the camera where a sweep wants the
paper's abstraction; it is never used by the flying client.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from offboard.measurements import Measurements, ObstacleMeasurement
from offboard.vec import Vec3, dot, length, scale
from sitl_mock import vehicle_kernel
from sitl_mock.jit import jit
from sitl_mock.scenario import MeasurementNoise, Scenario
from sitl_mock.vehicle import VehicleState

NO_NOISE = MeasurementNoise()


TWO_PI = 2.0 * math.pi
NORMAL_BLOCK = 64  # standard normals drawn at a time (plain Python)
COMPILED_BLOCK = 1024  # ... with the compiled Box–Muller (its numpy draw has a fixed cost per call)


def box_muller_py(u: Any, out: Any) -> None:
    """CPython's gauss arithmetic on uniform pairs: out[2i], out[2i+1] = cos, sin branch of (u[2i], u[2i+1])."""
    for i in range(len(u) // 2):
        x2pi = u[2 * i] * TWO_PI
        g2rad = math.sqrt(-2.0 * math.log(1.0 - u[2 * i + 1]))
        out[2 * i] = math.cos(x2pi) * g2rad
        out[2 * i + 1] = math.sin(x2pi) * g2rad


def _same_normals(compiled: Callable[[], Any], python: Callable[[], Any]) -> bool:
    """jit's check for box_muller, which writes into its second argument."""
    out = _EXAMPLE_OUT
    compiled()
    a = out.tolist()
    python()
    return a == out.tolist()


_EXAMPLE_OUT = np.empty(4)
box_muller, BOX_MULLER_COMPILED = jit(box_muller_py, np.array([0.25, 0.5, 0.75, 0.125]), _EXAMPLE_OUT,
                                      same=_same_normals)
_SPARE_GENERATORS: list[Any] = []  # numpy RandomStates of streams that are gone, for the next ones


class NormalStream(random.Random):
    """A ``random.Random`` whose ``gauss`` draws its standard normals in blocks: the same numbers in the same
    order as ``random.Random(seed).gauss``, without a Python call's worth of work per sample.

    CPython's gauss is Box–Muller on two ``random()`` draws, returning the cosine branch and keeping the sine
    branch for the next call; ``_refill`` is that arithmetic, a block at a time (the ideal source draws a
    dozen normals per measurement, the gyro three). With numba (sitl_mock/jit.py) the uniforms come from
    numpy's Mersenne Twister started in this generator's state (the same 53-bit doubles as ``random()``)
    and the arithmetic is compiled. Only ``gauss``, ``take``, ``peek``, ``ahead`` and ``skip`` may be used on
    it: the other methods would consume the underlying stream out of order. tests/scale/test_speed.py checks it
    against gauss.

    The block is a float64 numpy array where ``target_and_flow`` is compiled (the ideal source's kernel reads
    its normals there, ``ahead``), else a list; ``take``, ``peek`` and ``gauss`` read a list copy of it, made
    when first needed (a flight of the ideal source never needs one).
    """

    def __init__(self, seed: int) -> None:
        super().__init__(seed)
        self._arrays = TARGET_AND_FLOW_COMPILED
        self._arr: Any = np.empty(0) if self._arrays else []  # the block
        self._list: Any = None if self._arrays else self._arr  # ... as a list (list[float]), once needed
        self._n = 0  # its length
        self._i = 0  # the next normal's index in it
        self._np: Any = None  # numpy's generator, started at the first refill (a stream may never be drawn)

    def _new_block(self) -> Any:
        if BOX_MULLER_COMPILED:
            if self._np is None:
                keys = self.getstate()[1]  # untouched so far: only the blocks draw
                self._np = _SPARE_GENERATORS.pop() if _SPARE_GENERATORS else np.random.RandomState(0)
                self._np.set_state(("MT19937", np.array(keys[:624], dtype=np.uint32), keys[624]))
            out = np.empty(COMPILED_BLOCK)
            box_muller(self._np.random_sample(COMPILED_BLOCK), out)
            return out if self._arrays else out.tolist()
        r, cos, sin, sqrt, log = self.random, math.cos, math.sin, math.sqrt, math.log
        block: list[float] = []
        for _ in range(NORMAL_BLOCK // 2):
            x2pi = r() * TWO_PI
            g2rad = sqrt(-2.0 * log(1.0 - r()))
            block.append(cos(x2pi) * g2rad)
            block.append(sin(x2pi) * g2rad)
        return np.array(block) if self._arrays else block

    def _refill(self) -> None:
        """The next block, from its start."""
        self._arr = self._new_block()
        self._list = None if self._arrays else self._arr
        self._n, self._i = len(self._arr), 0

    def _as_list(self) -> list[float]:
        if self._list is None:
            self._list = self._arr.tolist()
        block: list[float] = self._list
        return block

    def __del__(self) -> None:
        # A numpy generator costs ~0.2 ms to make (its seeding), a flight's worth of arithmetic: the next
        # stream reuses it (set_state replaces its whole state).
        if self._np is not None and len(_SPARE_GENERATORS) < 8:
            _SPARE_GENERATORS.append(self._np)

    def take(self, k: int) -> list[float]:
        """The next k standard normals (what k calls of ``gauss()`` return), as a list."""
        i = self._i
        j = i + k
        if j <= self._n:
            self._i = j
            return self._as_list()[i:j]
        out = self._as_list()[i:]
        while len(out) < k:
            self._refill()
            need = min(k - len(out), self._n)
            out += self._as_list()[:need]
            self._i = need
        return out

    def peek(self, k: int) -> list[float]:
        """The next k standard normals without consuming them (``skip`` consumes)."""
        if self._i + k > self._n:
            self._gather(k)
        return self._as_list()[self._i:self._i + k]

    def ahead(self, k: int) -> tuple[Any, int]:
        """(block, i): the next k standard normals are block[i], …, block[i + k − 1], not consumed (``skip``
        consumes); the block as the class's docstring says, valid until the next draw."""
        if self._i + k > self._n:
            self._gather(k)
        return self._arr, self._i

    def _gather(self, k: int) -> None:
        """Make the next k normals one block from index 0 (the rest of this one, then new ones)."""
        parts = [self._arr[self._i:]]  # a view of the old block where it is an array: a refill makes a new one
        have = len(parts[0])
        while have < k:
            self._refill()
            parts.append(self._arr)
            have += self._n
        if self._arrays:
            self._arr, self._list = np.concatenate(parts), None
        else:
            self._arr = self._list = [z for part in parts for z in part]
        self._n, self._i = len(self._arr), 0

    def skip(self, k: int) -> None:
        """Consume k normals (at most as many as the last ``peek`` or ``ahead`` showed)."""
        self._i += k

    def gauss(self, mu: float = 0.0, sigma: float = 1.0) -> float:
        """One sample of N(mu, sigma²), as ``random.Random.gauss(mu, sigma)`` computes it."""
        if self._i >= self._n:
            self._refill()
        block = self._list if self._list is not None else self._as_list()
        z = block[self._i]
        self._i += 1
        return mu + z * sigma


def _perturb_direction(u: Vec3, sigma_rad: float, rng: NormalStream) -> Vec3:
    """Tilt a unit vector by a random tangent-plane error of σ radians per axis."""
    if sigma_rad <= 0.0:
        return u
    z0, z1, z2 = rng.take(3)
    ok, a0, a1, a2 = perturbed(u[0], u[1], u[2], sigma_rad, z0, z1, z2)
    if not ok:
        raise ValueError("cannot normalize a zero or non-finite vector")
    return (a0, a1, a2)


def perturbed_py(u0: float, u1: float, u2: float, sigma_rad: float, z0: float, z1: float, z2: float
                 ) -> tuple[bool, float, float, float]:
    """unit(u + (n − (n·u) u)) with n = σ z (gauss(0, σ)'s arithmetic: 0.0 + z σ), spelled out with the vec
    helpers' operation order; (False, …) when the sum cannot be normalized."""
    n0, n1, n2 = 0.0 + z0 * sigma_rad, 0.0 + z1 * sigma_rad, 0.0 + z2 * sigma_rad
    s = -(n0 * u0 + n1 * u1 + n2 * u2)
    a0, a1, a2 = u0 + (n0 + s * u0), u1 + (n1 + s * u1), u2 + (n2 + s * u2)
    norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if not norm > 0.0:
        return False, a0, a1, a2
    return True, a0 / norm, a1 / norm, a2 / norm


perturbed, _ = jit(perturbed_py, 0.0, 0.6, 0.8, 0.01, 0.5, -1.0, 2.0)


def target_and_flow_py(s: Any, c: Any, z: Any, zi: int
                       ) -> tuple[int, int, float, float, float, float, float, float, float]:
    """The bearing and flow part of ``IdealSource.measure``: (status, normals used, time_s, bearing, w).

    ``s``: the vehicle's state as the vehicle kernel's work array lays it out (sitl_mock/vehicle_kernel.py:
    position, velocity and attitude are read); ``c``: (target NED ×3, cos of the half field of view, bearing
    σ rad, w's relative σ, w's floor σ 1/s); the normals are z[zi], z[zi + 1], … (at least 9 of them).
    Status: 1 bearing seen, 0 out of view, −1 the camera at the target, −2 a perturbed bearing that cannot be
    normalized (``measure`` raises ValueError for both)."""
    t, p0, p1, p2, v0, v1, v2 = s[0], s[1], s[2], s[3], s[4], s[5], s[6]
    qw, qx, qy, qz = s[7], s[8], s[9], s[10]
    cos_half_fov, bearing_sigma_rad, w_relative, w_floor_1_s = c[3], c[4], c[5], c[6]
    a0, a1, a2 = 2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy)
    d0, d1, d2 = c[0] - p0, c[1] - p1, c[2] - p2
    dn = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    if not dn > 0.0:
        return -1, 0, t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    b0, b1, b2 = d0 / dn, d1 / dn, d2 / dn
    status, used = 0, 0
    if b0 * a0 + b1 * a1 + b2 * a2 >= cos_half_fov:
        status = 1
        if bearing_sigma_rad > 0.0:
            ok, b0, b1, b2 = perturbed(b0, b1, b2, bearing_sigma_rad, z[zi], z[zi + 1], z[zi + 2])
            used = 3
            if not ok:
                return -2, used, t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    inv_h = 1.0 / -p2
    w0, w1, w2 = inv_h * v0, inv_h * v1, inv_h * v2
    wn = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2) * w_relative
    wf = w_floor_1_s
    j = zi + used
    z0, z1, z2, z3, z4, z5 = z[j], z[j + 1], z[j + 2], z[j + 3], z[j + 4], z[j + 5]
    return (status, used + 6, t, b0, b1, b2, w0 + (0.0 + z0 * wn) + (0.0 + z1 * wf),
            w1 + (0.0 + z2 * wn) + (0.0 + z3 * wf), w2 + (0.0 + z4 * wn) + (0.0 + z5 * wf))


# Compiled with the direct entry point (sitl_mock/jit.py): its callers pass float64 arrays only — the
# vehicle kernel's work array (or IdealSource.measure's copy of a state), IdealSource's constants, the
# NormalStream's block — and an int.
target_and_flow, TARGET_AND_FLOW_COMPILED = jit(
    target_and_flow_py, np.array([0.0, 1.0, 2.0, -5.0, 0.1, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
    np.array([0.0, 0.0, 0.0, -2.0, 0.01, 0.05, 0.01]),
    np.array([9.0, 0.1, -0.2, 0.3, 1.0, -1.0, 0.5, 0.2, 0.0, 2.0]), 1, direct=True)


# The physics to the next tick and that tick's bearing and flow in one compiled call (the lockstep's short way
# without obstacles): two calls' argument unboxing and result boxing cost more than their arithmetic. Compiled
# only: it calls the two kernels' numba dispatchers (vehicle_kernel.advance_py's and target_and_flow_py's, the
# same compiled code as their entry points), so the numbers are theirs; without numba the lockstep calls the
# two kernels in turn. tests/scale/test_speed.py checks it against them.
_ADVANCE: Any = vehicle_kernel.advance_py
_TARGET_AND_FLOW: Any = target_and_flow_py


def advance_and_measure_py(n: int, s: Any, thrust_sp_n: float, q_sp: tuple[float, float, float, float], c: Any,
                           obstacles: Any, mc: Any, z: Any, zi: int
                           ) -> tuple[int, int, float, int, int, float, float, float, float, float, float, float]:
    """``vehicle_kernel.advance(n, s, thrust_sp_n, q_sp, c, obstacles)``, then, where it ran all n steps,
    ``target_and_flow(s, mc, z, zi)`` on the state it left: (advance's status, steps, clearance, then the
    measurement's nine values, zeros where advance stopped short)."""
    status, taken, nearest = _ADVANCE(n, s, thrust_sp_n, q_sp, c, obstacles)
    if status != vehicle_kernel.RAN:
        return status, taken, nearest, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    ms, used, t, b0, b1, b2, w0, w1, w2 = _TARGET_AND_FLOW(s, mc, z, zi)
    return status, taken, nearest, ms, used, t, b0, b1, b2, w0, w1, w2


def _same_fused(compiled: Callable[[], Any], python: Callable[[], Any]) -> bool:
    """jit's check for advance_and_measure, which writes the state into its work array: both from one start."""
    _FUSED_STATE[:] = _FUSED_START
    a = compiled(), _FUSED_STATE.tolist()
    _FUSED_STATE[:] = _FUSED_START
    b = python(), _FUSED_STATE.tolist()
    return bool(a == b)


_FUSED_START = vehicle_kernel._EXAMPLE_START
_FUSED_STATE = np.array(_FUSED_START)
advance_and_measure: Any = None  # the compiled entry point, or None
if vehicle_kernel.COMPILED and TARGET_AND_FLOW_COMPILED:
    _ADVANCE, _advance_ok = jit(vehicle_kernel.advance_py)  # numba's dispatchers: callable from compiled code
    _TARGET_AND_FLOW, _measure_ok = jit(target_and_flow_py)
    if _advance_ok and _measure_ok:
        _fused, _fused_ok = jit(advance_and_measure_py, vehicle_kernel._EXAMPLE[0], _FUSED_STATE,
                                *vehicle_kernel._EXAMPLE[2:], np.array([0.0, 0.0, 0.0, -2.0, 0.01, 0.05, 0.01]),
                                np.array([9.0, 0.1, -0.2, 0.3, 1.0, -1.0, 0.5, 0.2, 0.0, 2.0]), 1,
                                same=_same_fused, direct=True)
        advance_and_measure = _fused if _fused_ok else None


# IdealSource.kernel_advance_measure's function: (n, work, thrust N, q, measure after) → (status, steps,
# clearance, the next measurement or None)
AdvanceMeasure = Callable[[int, Any, float, Any, bool], tuple[int, int, float, Measurements | None]]
_new = object.__new__
_SET_M = tuple(Measurements.__dict__[f].__set__ for f in ("time_s", "target_bearing_ned", "w_ned_1_s", "obstacles"))


@dataclass
class IdealSource:
    """Measurements from the truth, with noise. ``measure`` is deterministic given the seed."""

    scenario: Scenario
    noise: MeasurementNoise
    name: str = "ideal"
    uses_gyro: bool = False  # derotated: the lockstep need not draw the gyro's noise for it

    def __post_init__(self) -> None:
        self._rng = NormalStream(self.noise.seed)
        fov = self.noise.field_of_view_deg
        self._cos_half_fov = math.cos(math.radians(fov / 2.0)) if fov is not None and fov < 360.0 else -2.0
        self._bearing_sigma_rad = math.radians(self.noise.bearing_deg)
        self._obstacle_sigma_rad = math.radians(self.noise.obstacle_bearing_deg)
        c = (*self.scenario.target_ned_m, self._cos_half_fov, self._bearing_sigma_rad, self.noise.w_relative,
             self.noise.w_floor_1_s)
        self._c = np.array(c, dtype=np.float64) if TARGET_AND_FLOW_COMPILED else tuple(float(x) for x in c)

    def _visible(self, direction: Vec3, axis: Vec3) -> bool:
        return dot(direction, axis) >= self._cos_half_fov

    def measure(self, state: VehicleState, gyro_body_rad_s: Vec3) -> Measurements:
        """The measurements at the state's instant (the gyro is not needed: this model is derotated)."""
        p, v, q = state.position_ned_m, state.velocity_ned_m_s, state.attitude_q
        s = (state.time_s, *p, *v, *q)
        return self._measure(np.array(s, dtype=np.float64) if TARGET_AND_FLOW_COMPILED else s)

    def kernel_measure(self) -> Callable[[Any], Measurements] | None:
        """``measure`` on the lockstep's vehicle-kernel work array instead of a VehicleState (the same
        measurements: the same arithmetic on the same floats; sitl_mock/vehicle_kernel.py's layout), or None
        where the work array is not the kind of array this source's kernel takes.

        Without obstacles (a campaign's usual flight) it is ``_measure`` with every name bound once and the
        normal stream's ``ahead`` and ``skip`` written out: this runs every tick of every flight.
        tests/scale/test_speed.py checks it against ``measure``.
        """
        if vehicle_kernel.COMPILED != TARGET_AND_FLOW_COMPILED:
            return None  # (one of the two kernels did not compile) their arrays would not be the same kind
        if self.scenario.obstacles:
            return self._measure
        rng, c, kernel, new, measurements = self._rng, self._c, target_and_flow, _new, Measurements
        set_time, set_bearing, set_w, set_obstacles = _SET_M

        def measure_work(s: Any) -> Measurements:
            zi = rng._i
            if zi + 9 > rng._n:
                rng._gather(9)
                zi = 0
            status, used, time_s, b0, b1, b2, w0, w1, w2 = kernel(s, c, rng._arr, zi)
            rng._i = zi + used
            if status < 0:
                raise ValueError("cannot normalize a zero or non-finite vector")
            m = new(measurements)
            set_time(m, time_s)
            set_bearing(m, (b0, b1, b2) if status == 1 else None)
            set_w(m, (w0, w1, w2))
            set_obstacles(m, ())
            return m

        return measure_work

    def kernel_advance_measure(self, consts: Any, obstacles: Any) -> AdvanceMeasure | None:
        """The lockstep's physics to the next tick and that tick's measurement in one compiled call
        (``advance_and_measure``), or None (no compiled fused kernel, obstacles in the scenario, or a work
        array this source cannot measure).

        The function takes (n, work array, thrust setpoint N, attitude setpoint, whether to measure after) and
        returns ``vehicle_kernel.advance``'s (status, steps, clearance) and, where it ran all n steps and the
        caller asked, the measurement ``kernel_measure``'s function would give on the state it left (its
        normals consumed then only; the same ValueError where that one raises), else None.
        """
        if advance_and_measure is None or self.scenario.obstacles or self.kernel_measure() is None:
            return None
        rng, c, kernel, new, measurements = self._rng, self._c, advance_and_measure, _new, Measurements
        set_time, set_bearing, set_w, set_obstacles = _SET_M
        ran = vehicle_kernel.RAN

        def advance_measure(n: int, s: Any, thrust_sp_n: float, q_sp: Any, measure_after: bool
                            ) -> tuple[int, int, float, Measurements | None]:
            zi = rng._i
            if zi + 9 > rng._n:
                rng._gather(9)  # the same normals in the same order, one block from index 0
                zi = 0
            status, taken, nearest, ms, used, time_s, b0, b1, b2, w0, w1, w2 = kernel(
                n, s, thrust_sp_n, q_sp, consts, obstacles, c, rng._arr, zi)
            if status != ran or not measure_after:
                return status, taken, nearest, None
            rng._i = zi + used
            if ms < 0:
                raise ValueError("cannot normalize a zero or non-finite vector")
            m = new(measurements)
            set_time(m, time_s)
            set_bearing(m, (b0, b1, b2) if ms == 1 else None)
            set_w(m, (w0, w1, w2))
            set_obstacles(m, ())
            return status, taken, nearest, m

        return advance_measure

    def _measure(self, s: Any) -> Measurements:
        """Runs every measurement instant of every flight of a sweep: the bearing and flow in one kernel, the
        vector helpers written out for the obstacles, with the same operations in the same order as the
        helper version (the bundled ideal sweep's JSON is byte-identical to it)."""
        rng = self._rng
        z, zi = rng.ahead(9)
        status, used, time_s, b0, b1, b2, w0, w1, w2 = target_and_flow(s, self._c, z, zi)
        rng.skip(used)
        if status < 0:
            raise ValueError("cannot normalize a zero or non-finite vector")
        if not self.scenario.obstacles:
            # Measurements(time_s, bearing, w) without the frozen dataclass's __init__: the same object.
            m = _new(Measurements)
            s0, s1, s2, s3 = _SET_M
            s0(m, time_s)
            s1(m, (b0, b1, b2) if status == 1 else None)
            s2(m, (w0, w1, w2))
            s3(m, ())
            return m
        bearing: Vec3 | None = (b0, b1, b2) if status == 1 else None
        return Measurements(time_s, bearing, (w0, w1, w2), self._obstacles(s, rng))

    def _obstacles(self, s: Any, rng: NormalStream) -> tuple[ObstacleMeasurement, ...]:
        n, gauss = self.noise, rng.gauss
        p0, p1, p2, v0, v1, v2, qw, qx, qy, qz = (s.tolist() if isinstance(s, np.ndarray) else s)[1:11]
        v = (v0, v1, v2)
        axis = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
        obstacles: list[ObstacleMeasurement] = []
        for i, sph in enumerate(self.scenario.obstacles):
            c = sph.center_ned_m
            to_c = (c[0] - p0, c[1] - p1, c[2] - p2)
            dist_c = length(to_c)
            p_i = scale(1.0 / dist_c, to_c)
            if not self._visible(p_i, axis):
                continue
            d_i = dist_c - sph.radius_m
            rate = -dot(v, p_i) / d_i  # ḋ_i/d_i, with ḋ_i = −v·p_i
            rate *= 1.0 + gauss(0.0, n.divergence_relative)
            obstacles.append(ObstacleMeasurement(i, _perturb_direction(p_i, self._obstacle_sigma_rad, rng), rate))
        return tuple(obstacles)

"""Optional compiled kernels (numba) for the estimator's per-point arithmetic, with the numpy code as fallback.

Each kernel fuses a chain of numpy calls on ~100 points (the camera model's bilinear unprojection and fisheye
projection, the ground fit's closed-form rows, residuals and biweights, the obstacle candidates' mask, the
tracker's bounds check and box membership, the fisheye's scalar Newton inversion) into one loop: at this size
numpy's per-call overhead (~1 µs a call), not the arithmetic, is the cost. The kernels give the numpy code's
numbers to the bit: they use only IEEE-754 +, −, ×, ÷, sqrt and comparisons, each element's operations in
numpy's order, no fast-math (so no reassociation or fused multiply-add), no Intel SVML, and the C library's sin
and cos where CPython's math module calls them; functions numpy or CPython compute with their own routines
(hypot, arctan2) and sums whose order is numpy's own (einsum's, BLAS products) stay numpy/CPython calls around
them. tests/vision/test_fast_paths.py holds each against the code it stands in for.

Off unless a composition root calls ``enable(compiler)`` with sitl_mock.jit.jit (the simulator's camera source
does, as the lockstep loop hands it to the setpoint kernel): the live client runs the numpy code, and nothing
compiles in a control loop. ``enable`` compiles every kernel (or loads it from numba's cache beside this file)
and runs it once on an example of the argument types the callers build (float64, bool, int64, uint8 and float32
arrays), so the cost is paid there; it returns False, leaving the numpy code, without numba, with
``OFLOW_JIT=0``, or when a kernel fails to compile or to give its plain Python self's result on the example.
Until then each kernel here is that plain Python self (the same arithmetic, slow; the callers do not call it
while ``ENABLED`` is False).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

ENABLED = False  # the callers use the kernels only when True (after enable(compiler))


def bilinear_bearings(pts: Any, flat: Any, w: int, h: int, out: Any) -> bool:
    """CameraModel.unproject_interpolated's blend, before the renormalization: ``out`` (N×3) from pixels
    ``pts`` (N×2) and the row-major bearing table ``flat`` (H·W×3). False (``out`` unspecified) when a pixel
    is NaN: the caller then runs the numpy code. (The norm stays numpy's einsum, whose order of summation
    over the three components is its own.)"""
    xmax, ymax = w - 1.000001, h - 1.000001
    for j in range(pts.shape[0]):
        x, y = pts[j, 0], pts[j, 1]
        if x != x or y != y:
            return False
        if x <= 0.0:  # np.maximum(x, 0.0), which gives +0.0 for −0.0, then np.minimum
            x = 0.0
        if x > xmax:
            x = xmax
        if y <= 0.0:
            y = 0.0
        if y > ymax:
            y = ymax
        x0, y0 = int(x), int(y)
        fx, fy = x - x0, y - y0
        gx, gy = 1 - fx, 1 - fy
        i = y0 * w + x0
        for k in range(3):
            out[j, k] = ((flat[i, k] * gx + flat[i + 1, k] * fx) * gy
                         + (flat[i + w, k] * gx + flat[i + w + 1, k] * fx) * fy)
    return True


def fisheye_pixels(b: Any, r: Any, theta: Any, dist: Any, kf: Any, bounds: Any, pix: Any, inside: Any
                   ) -> None:
    """CameraModel.project's fisheye arithmetic after r = hypot(x, y) and θ = arctan2(r, z): pixels ``pix``
    (N×2) and ``inside`` (N). ``dist`` = k1..k4, ``kf`` = (fx, skew, cx, fy, cy), ``bounds`` = (max θ,
    width − 0.5, height − 0.5)."""
    k1, k2, k3, k4 = dist[0], dist[1], dist[2], dist[3]
    k00, k01, k02, k11, k12 = kf[0], kf[1], kf[2], kf[3], kf[4]
    for j in range(b.shape[0]):
        t = theta[j]
        t2 = t * t
        td = ((((t2 * k4 + k3) * t2 + k2) * t2 + k1) * t2 + 1.0) * t
        rj = r[j]
        sc = td / rj if rj > 1e-12 else 1.0
        xd, yd = b[j, 0] * sc, b[j, 1] * sc
        u = (k00 * xd + k01 * yd) + k02
        v = k11 * yd + k12
        pix[j, 0] = u
        pix[j, 1] = v
        inside[j] = t < bounds[0] and u >= -0.5 and v >= -0.5 and u <= bounds[1] and v <= bounds[2]


def ground_rows(p1: Any, p2: Any, c12: Any, rows: Any, lin: Any, aa: Any, pz2: Any) -> None:
    """ground._Problem's closed-form rows (N×12), residual terms ``lin`` (2N×3), |p2 × p1|² and (p1·η)²."""
    n = p1.shape[0]
    for j in range(n):
        pz = p1[j, 2]
        c = c12[j]
        z2 = pz * pz
        q0, q1, q2 = p2[j, 0] * pz, p2[j, 1] * pz, p2[j, 2] * pz
        g0, g1, g2 = p1[j, 0] - c * p2[j, 0], p1[j, 1] - c * p2[j, 1], p1[j, 2] - c * p2[j, 2]
        rows[j, 0] = (-q0) * q0 + z2
        rows[j, 1] = (-q0) * q1
        rows[j, 2] = (-q0) * q2
        rows[j, 3] = (-q1) * q0
        rows[j, 4] = (-q1) * q1 + z2
        rows[j, 5] = (-q1) * q2
        rows[j, 6] = (-q2) * q0
        rows[j, 7] = (-q2) * q1
        rows[j, 8] = (-q2) * q2 + z2
        rows[j, 9] = g0 * pz
        rows[j, 10] = g1 * pz
        rows[j, 11] = g2 * pz
        aa[j] = 1.0 - c * c
        pz2[j] = z2
        tz = 2.0 * pz
        lin[j, 0] = g0 * tz
        lin[j, 1] = g1 * tz
        lin[j, 2] = g2 * tz
        lin[n + j, 0] = q0
        lin[n + j, 1] = q1
        lin[n + j, 2] = q2


def ground_residuals(v: Any, pz2: Any, aa: Any, uu: float, out: Any) -> None:
    """ground._Problem.residuals after v = lin @ u: out = sqrt(max(pz2·|u|² + aa − v₁ − v₂², 0))."""
    n = pz2.shape[0]
    for j in range(n):
        q = v[n + j]
        r2 = ((pz2[j] * uu + aa[j]) - v[j]) - q * q
        if r2 <= 0.0:  # np.maximum(r2, 0.0): NaN stays, −0.0 becomes +0.0
            r2 = 0.0
        out[j] = math.sqrt(r2)


def tukey_weights(e: Any, inv_c: float, free: Any, use_free: bool) -> int:
    """The ground fit's biweight in place in ``e``: ((1 − (e/c)²)⁺)², times ``free`` when ``use_free``; the
    number of non-zero weights (NaN counts, as np.count_nonzero counts it)."""
    count = 0
    for j in range(e.shape[0]):
        t = e[j] * inv_c
        w = 1.0 - t * t
        if w <= 0.0:  # np.maximum(w, 0.0)
            w = 0.0
        w = w * w
        if use_free:
            w = w * free[j]
        e[j] = w
        if w != 0.0:
            count += 1
    return count


def obstacle_candidates(p1: Any, p2: Any, c12: Any, p1u: Any, p2u: Any, used: Any, inliers: Any,
                        max_depth_scale: float, min_motion2: float, out: Any) -> None:
    """Estimator._find_obstacles' candidate mask after c12 = p1·p2, p1·u, p2·u: a moving track that is
    used but not a ground inlier and whose depth scale (ground.depth_scale) is below ``max_depth_scale``,
    or that is clearly above the horizon."""
    for j in range(p1.shape[0]):
        c = c12[j]
        sin2 = 1.0 - c * c
        pz = p1[j, 2]
        closer = False
        if pz > 0.0 and sin2 > 0.0:
            closer = (pz * (p1u[j] - p2u[j] * c)) / sin2 < max_depth_scale
        out[j] = ((closer and used[j] and not inliers[j]) or p2[j, 2] < -0.05) and sin2 >= min_motion2


def in_bounds_f32(p: Any, status: Any, bounds: Any, out: Any) -> None:
    """Tracker._track's survivors of the forward pass: status 1 and bounds[0] <= x <= bounds[2],
    bounds[1] <= y <= bounds[3], compared in float32 (``p`` and ``bounds`` float32: numpy compares a float32
    array with a Python float in float32)."""
    x_lo, y_lo, x_hi, y_hi = bounds[0], bounds[1], bounds[2], bounds[3]
    for j in range(p.shape[0]):
        x, y = p[j, 0], p[j, 1]
        out[j] = status[j] == 1 and x >= x_lo and y >= y_lo and x <= x_hi and y <= y_hi


def points_in_box(ip: Any, x_lo: int, y_lo: int, x_hi: int, y_hi: int) -> Any:
    """Indices of the integer points (N×2) with x_lo <= x < x_hi and y_lo <= y < y_hi, in order."""
    out = np.empty(ip.shape[0], np.int64)
    m = 0
    for j in range(ip.shape[0]):
        x, y = ip[j, 0], ip[j, 1]
        if x >= x_lo and x < x_hi and y >= y_lo and y < y_hi:
            out[m] = j
            m += 1
    return out[:m]


def fisheye_newton(xyt: Any, dist: Any, iterations: int, out: Any) -> None:
    """CameraModel._unproject_fisheye_scalar's Newton inversion of θ_d = θ (1 + k1 θ² + … + k4 θ⁸) and its
    bearing, per point of ``xyt`` (N×3: normalized x, y and θ_d = math.hypot(x, y), which stays CPython's):
    the same float operations in the same order, Python's min/max on NaN, and the C library's sin and cos
    (which CPython's math module calls too)."""
    k1, k2, k3, k4 = dist[0], dist[1], dist[2], dist[3]
    d1, d2, d3 = 3 * k1, 5 * k2, 7 * k3
    for j in range(xyt.shape[0]):
        x, y, theta_d = xyt[j, 0], xyt[j, 1], xyt[j, 2]
        theta = theta_d
        for _ in range(iterations):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (d1 + t2 * (d2 + t2 * (d3 + t2 * 9 * k4)))
            theta = theta - f / df
            if abs(f) < 1e-13:
                break
        if theta < 0.0:  # min(max(theta, 0.0), math.pi) as Python's builtins pick (NaN stays)
            theta = 0.0
        if math.pi < theta:
            theta = math.pi
        sc = math.sin(theta) / theta_d if theta_d > 1e-12 else 1.0
        out[j, 0] = x * sc
        out[j, 1] = y * sc
        out[j, 2] = math.cos(theta)


def _examples() -> dict[str, tuple[Any, ...]]:
    """One call per kernel, with the argument types its caller passes."""
    rng = np.random.default_rng(0)
    n = 5
    p1 = rng.normal(size=(n, 3))
    p1 /= np.sqrt((p1 * p1).sum(axis=1))[:, None]
    p2 = p1 + 0.01
    c12 = (p1 * p2).sum(axis=1)
    flat = rng.normal(size=(12, 3))
    pts = rng.uniform(0.0, 2.5, (n, 2))
    return {
        "bilinear_bearings": (pts, flat, 4, 3, np.empty((n, 3))),
        "fisheye_pixels": (p1, np.hypot(p1[:, 0], p1[:, 1]), np.arctan2(np.hypot(p1[:, 0], p1[:, 1]), p1[:, 2]),
                           np.array([0.01, -0.01, 0.001, 0.0]), np.array([160.0, 0.0, 160.0, 160.0, 120.0]),
                           np.array([math.pi - 1e-6, 319.5, 239.5]), np.empty((n, 2)), np.empty(n, np.bool_)),
        "ground_rows": (p1, p2, c12, np.empty((n, 12)), np.empty((2 * n, 3)), np.empty(n), np.empty(n)),
        "ground_residuals": (rng.normal(size=2 * n), rng.random(n), rng.random(n), 0.5, np.empty(n)),
        "tukey_weights": (rng.random(n), 1.5, rng.random(n), True),
        "obstacle_candidates": (p1, p2, c12, rng.normal(size=n), rng.normal(size=n), rng.random(n) < 0.5,
                                rng.random(n) < 0.5, 0.85, 2.25e-6, np.empty(n, np.bool_)),
        "in_bounds_f32": (rng.uniform(0.0, 10.0, (n, 2)).astype(np.float32), np.ones(n, np.uint8),
                          np.array([1.0, 1.0, 8.0, 8.0], np.float32), np.empty(n, np.bool_)),
        "points_in_box": (rng.integers(0, 10, (n, 2)).astype(np.int64), 2, 2, 8, 8),
        "fisheye_newton": (np.column_stack([pts, np.hypot(pts[:, 0], pts[:, 1])]), np.array([0.01, -0.01, 0.001, 0.0]),
                           12, np.empty((n, 3))),
    }


def _same_effects(example: tuple[Any, ...]) -> Callable[[Callable[[], Any], Callable[[], Any]], bool]:
    """The compiler's ``same`` check for a kernel that writes into its array arguments: each call starts from the
    example's arrays as they were, and the two calls must return the same and leave the same arrays, to the bit."""
    arrays = [a for a in example if isinstance(a, np.ndarray)]
    start = [a.copy() for a in arrays]

    def run(call: Callable[[], Any]) -> tuple[Any, list[npt.NDArray[Any]]]:
        for a, a0 in zip(arrays, start, strict=True):
            np.copyto(a, a0)
        result = call()
        return result, [a.copy() for a in arrays]

    def same(compiled: Callable[[], Any], python: Callable[[], Any]) -> bool:
        (r1, after1), (r2, after2) = run(compiled), run(python)
        return _same(r1, r2) and all(_same(a, b) for a, b in zip(after1, after2, strict=True))

    return same


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.tobytes() == b.tobytes()
    return bool(a == b)


def enable(compiler: Callable[..., tuple[Callable[..., Any], bool]]) -> bool:
    """Compile the kernels with ``compiler(fn, *example, same=..., numpy_errors=True)`` and have the callers use
    them (module docstring); True if they now do. A simulator's composition root passes sitl_mock.jit.jit
    (offboard does not import sitl_mock), as for the setpoint kernel (offboard/setpoint.py: compile_kernel): it
    compiles into numba's cache, checks the kernel against its Python self on the example (``same``: the same
    result and the same arrays written, to the bit) and gives the Python function back, with False, without
    numba, with ``OFLOW_JIT=0`` or where either fails; then no kernel is used. ``numpy_errors``: a division by
    zero gives inf/nan as numpy's does, instead of raising."""
    global ENABLED
    if ENABLED:
        return True
    compiled: dict[str, Any] = {}
    for name, args in _examples().items():
        fn, ok = compiler(globals()[name], *args, same=_same_effects(args), numpy_errors=True)
        if not ok:
            log.warning("vision kernel %s not compiled: the numpy code runs", name)
            return False
        compiled[name] = fn
    globals().update(compiled)
    ENABLED = True
    return True

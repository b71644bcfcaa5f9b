"""w = v/h from the flow of ground points, on the sphere (any field of view).

The model. For a static ground point seen from the camera at P (NED, camera → point), the paper's eq. (3)
gives ṗ = −π_p v/|P| for the de-rotated bearing p = P/|P|. On the flat ground z = 0 with the normal
η = e3 (down, NED) the range along p is |P| = h/(p·η) (h > 0 the camera height), so

    φ(p) = ṗ = −(p·η) π_p (v/h) = −(p·η) π_p w,

linear in w. This module fits its exact finite-motion form between two frames, so that large flows near the
ground (several degrees per frame) carry no discretization error: with bearings p1, p2 (NED, rotation already
removed by expressing both in NED) and u = Δ/h1 (Δ the camera displacement, h1 the height at frame 1),
P2 = P1 − Δ and P1 = h1 p1/(p1·η) give p2 ∥ p1/(p1·η) − u, i.e. the residual

    r(u) = p2 × (p1 − (p1·η) u)      (a tangent vector at p2, its length ≈ the angular misfit in radians)

vanishes for a ground point; to first order in the motion it is −dt · p × (φ + (p·η) w), the model above.
The fit starts from the previous frame's solution or, without one, from least trimmed squares (the half of
the tracks that fits best: it needs no start, only that the ground be the larger half, where an M-estimator
from least squares was measured to settle between the ground and a sphere under the camera), then runs
Tukey's biweight (redescending, so a large obstacle gets no weight; stopped once u settles) with a robust
scale (MAD, concentrated on the inliers), then a plain least-squares refit on the inliers. Tracks the caller
knows not to be ground (on or next to an obstacle seen in the last frame) are held out of all of it. From u,
w at the second frame is w = Δ/(dt h2) = u / (dt (1 − u·η)), since h2 = h1 − Δ·η.

Validity: enough inliers, a large enough inlier fraction, and a well-conditioned normal matrix; otherwise the
fit is invalid and w is None (nothing is invented on texture-less ground).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from offboard.vision import kernels

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class GroundFitConfig:
    """Thresholds of the ground-flow fit (angles in radians)."""

    min_ground_cos: float = 0.12  # p·η below this (within ~83° of the horizon) is not used as ground
    min_inliers: int = 15
    min_inlier_fraction: float = 0.5
    noise_floor_rad: float = 3e-4  # ≈ 0.05 px at 160 px/rad: the scale never goes below tracking noise
    inlier_sigmas: float = 3.0
    trimmed_fraction: float = 0.5  # the cold start's least trimmed squares keep this share of the tracks
    trimmed_steps: int = 10  # at most (it stops when the kept set repeats: 3–7 steps measured)
    tukey_sigmas: float = 4.685
    iterations: int = 5  # Tukey iterations from the cold start
    prior_iterations: int = 3  # Tukey iterations when started from the previous frame's solution
    tukey_tolerance: float = 1e-3  # stop once an iteration moves u by less than this fraction of it
    min_condition: float = 1e-3  # smallest/largest eigenvalue of the normal matrix


@dataclass(frozen=True)
class GroundFit:
    """Result of one fit. ``w_ned_1_s`` is None unless ``valid``; ``u`` = Δ/h1 (dimensionless, NED).

    ``used`` marks the points considered (below the horizon), ``inliers`` those that fit the ground,
    ``residual_rad`` each point's misfit (NaN where unused), ``scale_rad`` the robust residual scale and
    ``reason`` why the fit is invalid ("" when valid).
    """

    valid: bool
    w_ned_1_s: FloatArray | None
    u: FloatArray | None
    used: BoolArray
    inliers: BoolArray
    residual_rad: FloatArray
    scale_rad: float
    n_inliers: int
    reason: str


def cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b for N×3 arrays (np.cross's axis handling costs more than the arithmetic here)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def cross_const(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b for N×3 ``a`` and one 3-vector ``b``: a @ [b]×ᵀ, one matrix product."""
    x, y, z = b.tolist()
    out: FloatArray = a @ np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return out


class _Problem:
    """The linear model r_j(u) = p2_j × (p1_j − (p1_j·η) u), in closed form, for unit bearings.

    With A_j = (p1·η)[p2]× the normal matrix is Σ w (p1·η)² (I − p2 p2ᵀ) and the right-hand side
    Σ w (p1·η)(p1 − (p2·p1) p2). Both are laid out per track as one row of 12 numbers (the 3×3 matrix and
    the 3-vector), so a weighted solve is one matrix–vector product: the fit runs a handful of solves and
    residual evaluations on ~100 tracks, where numpy's per-call overhead, not the arithmetic, is the cost."""

    def __init__(self, p1: FloatArray, p2: FloatArray) -> None:
        n = len(p1)
        self.n = n
        c12 = np.einsum("ni,ni->n", p2, p1)
        if kernels.ENABLED:  # the rows below in one compiled loop, the same arithmetic (kernels.py)
            self.rows, self.lin = np.empty((n, 12)), np.empty((2 * n, 3))
            self.aa, self.pz2 = np.empty(n), np.empty(n)
            kernels.ground_rows(p1, p2, c12, self.rows, self.lin, self.aa, self.pz2)
            return
        pz = p1[:, 2]
        pz_col = pz[:, None]
        # For the residuals: with a = p2 × p1, r = a − (p1·η) p2 × u, and
        # |r|² = a·a − 2 (p1·η) u·(a × p2) + (p1·η)² (|u|² − (p2·u)²): one product of a 2N×3 array with u
        # per evaluation instead of an N×3 cross product. Its rows are written in place (no copies).
        lin = np.empty((2 * n, 3))
        q = np.multiply(p2, pz_col, out=lin[n:])  # (p1·η) p2
        g = p1 - c12[:, None] * p2  # (p2 × p1) × p2
        pz2 = pz * pz
        rows = np.empty((n, 12))
        outer = rows[:, :9].reshape(n, 3, 3)
        np.multiply(np.negative(q)[:, :, None], q[:, None, :], out=outer)  # −q qᵀ ((−a)·b is −(a·b) exactly)
        rows[:, 0:9:4] += pz2[:, None]  # the diagonal
        np.multiply(g, pz_col, out=rows[:, 9:])
        self.rows = rows
        self.aa = 1.0 - c12 * c12  # |p2 × p1|²
        self.pz2 = pz2
        np.multiply(g, (2.0 * pz)[:, None], out=lin[:n])
        self.lin = lin

    def residuals(self, u: FloatArray) -> FloatArray:
        """Each track's misfit |r_j(u)| (rad)."""
        v = self.lin @ u
        if kernels.ENABLED:  # one compiled loop, the same arithmetic (kernels.py)
            res = np.empty(self.n)
            kernels.ground_residuals(v, self.pz2, self.aa, float(u @ u), res)
            return res
        n = self.n
        q = v[n:]
        np.multiply(q, q, out=q)  # v is this call's own: squared in place
        r2 = self.pz2 * float(u @ u)
        r2 += self.aa
        r2 -= v[:n]
        r2 -= q
        np.maximum(r2, 0.0, out=r2)
        out: FloatArray = np.sqrt(r2, out=r2)
        return out

    def solve(self, wts: FloatArray, condition: bool = False) -> tuple[FloatArray, float] | None:
        """Weighted least squares; with ``condition`` also the normal matrix's eigenvalue ratio (else 1)."""
        m = (wts @ self.rows).tolist()
        cond = _eigenvalue_ratio(m) if condition else 1.0
        if not cond > 0.0:
            return None
        x = _solve3(m)
        return None if x is None else (x, cond)


def _eigenvalue_ratio(m: list[float]) -> float:
    """Smallest over largest eigenvalue of the symmetric 3×3 matrix m[0:9] (row-major), by the
    trigonometric closed form (np.linalg.eigvalsh costs ~10 µs of overhead at this size); NaN (or ≤ 0)
    when it is not positive definite."""
    a00, a01, a02, _, a11, a12, _, _, a22 = m[:9]
    q = (a00 + a11 + a22) / 3.0
    off = a01 * a01 + a02 * a02 + a12 * a12
    d0, d1, d2 = a00 - q, a11 - q, a22 - q
    p = math.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * off) / 6.0)
    if not p > 1e-300 * max(1.0, abs(q)):
        return 1.0 if q > 0.0 else math.nan  # a multiple of the identity
    det = (d0 * (d1 * d2 - a12 * a12) - a01 * (a01 * d2 - a12 * a02) + a02 * (a01 * a12 - d1 * a02)) / (p * p * p)
    phi = math.acos(min(1.0, max(-1.0, det / 2.0))) / 3.0
    largest = q + 2.0 * p * math.cos(phi)
    smallest = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return smallest / largest if largest > 0.0 else math.nan


def _solve3(m: list[float]) -> FloatArray | None:
    """x with A x = b for A = m[0:9] (row-major) and b = m[9:12], by cofactors in float arithmetic."""
    a00, a01, a02, a10, a11, a12, a20, a21, a22, b0, b1, b2 = m
    c00, c01, c02 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not math.isfinite(det) or det == 0.0:
        return None
    x0 = (b0 * c00 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) / det
    x1 = (a00 * (b1 * a22 - a12 * b2) + b0 * c01 + a02 * (a10 * b2 - b1 * a20)) / det
    x2 = (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c02) / det
    return np.array([x0, x1, x2])


def _max_abs_diff(a: FloatArray, b: FloatArray | None) -> float:
    """max |a − b| over two 3-vectors (max |a| without b) in float arithmetic, NaN when any term is NaN (as
    np.abs(a − b).max() gives, without numpy's per-call cost on a 3-vector)."""
    x: list[float] = a.tolist()
    a0, a1, a2 = x
    if b is not None:
        y: list[float] = b.tolist()
        a0, a1, a2 = a0 - y[0], a1 - y[1], a2 - y[2]
    d0, d1, d2 = abs(a0), abs(a1), abs(a2)
    if d0 != d0 or d1 != d1 or d2 != d2:
        return math.nan
    return max(d0, d1, d2)


def fast_median(x: FloatArray) -> float:
    """Median (upper one for even sizes) by partition; np.median's generality costs ~10× more here."""
    k = len(x) // 2
    return float(np.partition(x, k)[k])


def _scale(e: FloatArray, floor: float, cut_sigmas: float) -> float:
    """Robust residual scale: MAD, then re-estimated from the residuals below ``cut_sigmas`` of it a few
    times, so that a large minority of outliers (an obstacle filling a quarter of the view) does not inflate
    it until the outliers pass as inliers."""
    # One sort for all three medians: the residuals below a cut are a prefix of the sorted ones, and each
    # median is an order statistic (the same value fast_median's partition picks).
    # (The array methods searchsorted and item, not np.searchsorted and float(srt[k]): the same values, without
    # the dispatch, on ~100 residuals.)
    srt = e.copy()
    srt.sort()
    med: float = srt.item(len(srt) // 2)
    s = max(floor, 1.4826 * med)
    for _ in range(2):
        m = int(srt.searchsorted(cut_sigmas * s, side="right"))  # how many are <= the cut
        if m < 5:
            break
        # The median of |N(0, σ)| truncated at 2.5σ is 0.6405σ (vs 0.6745σ untruncated).
        med = srt.item(m // 2)
        s = max(floor, med / 0.6405)
    return s


def _trimmed_start(prob: _Problem, fraction: float, max_steps: int, free: FloatArray | None = None
                   ) -> FloatArray | None:
    """u from least trimmed squares: from the plain least-squares solution, refit on the ``fraction`` of the
    tracks with the smallest residuals until that set stops changing (each step lowers the trimmed sum).
    ``free`` (1/0 per track) leaves tracks out. None when a system is singular.

    Why not an M-estimator: with a sphere under the camera (a sixth of the tracks, its flow twice the
    ground's), Huber from least squares was measured to settle on a compromise 20–70 % off, its residual
    scale widened 3–10× to cover both, so the redescending steps kept it; the trimmed fit only needs the
    ground to be the larger half, and took 3–7 steps."""
    m = prob.n if free is None else int(np.count_nonzero(free))
    k = min(m, max(3, math.ceil(fraction * m)))
    sol = prob.solve(np.ones(prob.n) if free is None else free)
    if sol is None:
        return None
    u = sol[0]
    chosen: BoolArray | None = None
    for _ in range(max_steps):
        e = prob.residuals(u)
        if free is not None:
            e[free == 0.0] = np.inf
        sel = np.zeros(prob.n, bool)
        sel[np.argpartition(e, k - 1)[:k]] = True
        if chosen is not None and np.array_equal(sel, chosen):
            break
        chosen = sel
        sol = prob.solve(sel.astype(np.float64))
        if sol is None:
            return None
        u = sol[0]
    return u


def fit_ground_flow(p1_ned: FloatArray, p2_ned: FloatArray, dt_s: float,
                    config: GroundFitConfig | None = None, not_ground: BoolArray | None = None,
                    u_prior: FloatArray | None = None) -> GroundFit:
    """Fit w from matched unit bearings (N×3 each, NED) of the same features at two frames dt_s apart.

    ``not_ground`` marks tracks known not to be ground (on or next to an obstacle seen in the last frame):
    they get no weight, take no part in the scale and are never inliers (their residuals are still given,
    for the obstacle step); ignored when fewer than ``min_inliers`` tracks would remain. ``u_prior`` (the
    previous frame's u, rescaled to this interval) starts the redescending iterations instead of the
    trimmed least-squares solution.
    """
    cfg = config or GroundFitConfig()
    n = len(p1_ned)
    residual = np.empty(n)
    residual.fill(np.nan)  # np.full's arithmetic, without its dispatch
    used = (p1_ned[:, 2] > cfg.min_ground_cos) & (p2_ned[:, 2] > cfg.min_ground_cos) if n else np.zeros(0, bool)
    none = np.zeros(n, bool)

    def invalid(reason: str, inl: BoolArray = none, scale: float = math.nan, u: FloatArray | None = None) -> GroundFit:
        return GroundFit(False, None, u, used, inl, residual, scale, int(inl.sum()), reason)

    if not dt_s > 0.0:
        return invalid("no time between frames")
    idx = used.nonzero()[0]
    if len(idx) < cfg.min_inliers:
        return invalid(f"{len(idx)} ground tracks (< {cfg.min_inliers})")
    # The known obstacle tracks are held out of everything, the scale included: let in, a sphere at half the
    # ground's range (its flow twice the ground's) was measured to pull a warm-started fit by 30–50 % and
    # to widen the scale until the sphere passed as ground, after which it was no longer seen as an obstacle.
    # ``free`` (when some are held out): the tracks the fit may use, as 1.0/0.0 weights.
    free: FloatArray | None = None
    if not_ground is not None:
        held = not_ground[idx]
        n_held = int(np.count_nonzero(held))
        if n_held and len(idx) - n_held >= cfg.min_inliers:
            free = (~held).astype(np.float64)
    free_at = None if free is None else free.nonzero()[0]
    n_free = len(idx) if free_at is None else len(free_at)
    every = len(idx) == n  # every track below the horizon (the usual case): no copies by index
    prob = _Problem(p1_ned, p2_ned) if every else _Problem(p1_ned[idx], p2_ned[idx])
    scale = cfg.noise_floor_rad
    if u_prior is None:
        start = _trimmed_start(prob, cfg.trimmed_fraction, cfg.trimmed_steps, free)
        if start is None:
            return invalid("degenerate geometry")
        u = start
    else:
        u = np.asarray(u_prior, dtype=np.float64)
    n_tukey = cfg.iterations if u_prior is None else cfg.prior_iterations
    # Tukey's biweight from there (or from the previous frame's u): it gives far outliers no weight at all,
    # and brings back the ground tracks the trimmed set left out. From the previous frame's u one iteration
    # was measured to land within 0.2–0.4 % (median) of where five do, hence the tolerance.
    for it in range(n_tukey):
        e = prob.residuals(u)
        if it < 2:  # settles in two; later iterations only reweight
            scale = _scale(e if free_at is None else e[free_at], cfg.noise_floor_rad, 2.5)
        # The weights in place in e (this iteration's own; the next recomputes it).
        inv_c = 1.0 / (cfg.tukey_sigmas * scale)
        wts = e
        if kernels.ENABLED:  # one compiled loop, the same arithmetic (kernels.py)
            n_weighted = kernels.tukey_weights(wts, inv_c, wts if free is None else free, free is not None)
        else:
            np.multiply(wts, inv_c, out=wts)
            wts *= wts
            np.subtract(1.0, wts, out=wts)
            np.maximum(wts, 0.0, out=wts)
            wts *= wts  # (1 − (e/c)²)² inside c, 0 beyond
            if free is not None:
                wts *= free
            n_weighted = int(np.count_nonzero(wts))
        if n_weighted < cfg.min_inliers:
            break
        sol = prob.solve(wts)
        if sol is None:
            return invalid("degenerate geometry")
        u_before = u
        u = sol[0]
        if it >= 1 and _max_abs_diff(u, u_before) <= cfg.tukey_tolerance * _max_abs_diff(u, None):
            break
    cut = cfg.inlier_sigmas * scale

    def inliers_of(e: FloatArray) -> BoolArray:
        inl = e <= cut
        if free is not None:
            inl &= free > 0.0
        return inl

    e = prob.residuals(u)
    inl = inliers_of(e)
    cond = math.nan  # of the normal matrix of the inliers that define u
    if np.count_nonzero(inl) >= 3:
        sol = prob.solve(inl.astype(np.float64), condition=True)
        if sol is not None:
            u, cond = sol
            e = prob.residuals(u)
            refit = inliers_of(e)
            if refit.tobytes() != inl.tobytes():  # np.array_equal of two masks of one shape, without its checks
                inl, cond = refit, math.nan
    if every:
        residual, inliers = e, inl
    else:
        residual[idx] = e
        inliers = np.zeros(n, bool)
        inliers[idx] = inl
    n_in = int(np.count_nonzero(inl))
    if n_in < cfg.min_inliers:
        return invalid(f"{n_in} ground inliers (< {cfg.min_inliers})", inliers, scale, u)
    if n_in < cfg.min_inlier_fraction * n_free:
        return invalid(f"inlier fraction {n_in / n_free:.2f} (< {cfg.min_inlier_fraction})", inliers, scale, u)
    if math.isnan(cond):
        sol = prob.solve(inl.astype(np.float64), condition=True)
        cond = math.nan if sol is None else sol[1]
    if not cond >= cfg.min_condition:
        return invalid("ill-conditioned ground flow", inliers, scale, u)
    denom = 1.0 - float(u[2])
    if not denom > 0.05:
        return invalid("implausible vertical motion between frames", inliers, scale, u)
    w = u / (dt_s * denom)
    return GroundFit(True, w, u, used, inliers, residual, scale, n_in, "")


def depth_scale(p1_ned: FloatArray, p2_ned: FloatArray, u: FloatArray, c12: FloatArray | None = None
                ) -> FloatArray:
    """For each point (unit bearings), the k that best explains its motion as p2 ∥ k·p1/(p1·η) − u: its
    range relative to the ground's along the same bearing (1 on the ground, < 1 for something closer; NaN
    above the horizon or without motion). Used to tell obstacles from mistracked ground. ``c12``: p1·p2 per
    point, when the caller has it already (as einsum gives it)."""
    # p2 × (k p1/pz − u) = 0 ⇔ k a = c with a = p2 × p1/pz, c = p2 × u: least squares k = a·c/a·a, where
    # for unit vectors a·a = (1 − (p1·p2)²)/pz² and a·c = (p1·u − (p2·u)(p1·p2))/pz.
    pz = p1_ned[:, 2]
    if c12 is None:
        c12 = np.einsum("ni,ni->n", p1_ned, p2_ned)
    sin2 = 1.0 - c12 * c12
    num = pz * (p1_ned @ u - (p2_ned @ u) * c12)
    ok = pz > 0.0
    ok &= sin2 > 0.0
    out = np.empty(len(pz))
    out.fill(np.nan)
    np.divide(num, sin2, out=out, where=ok)  # the quotient where ok, NaN elsewhere
    return out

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
The fit is iteratively reweighted least squares — Huber weights (convex, no start needed) or the previous
frame's solution as the start, then Tukey's biweight (redescending, so a large obstacle gets no weight) — with
a robust scale (MAD, concentrated on the inliers), then a plain least-squares refit on the inliers. From u,
w at the second frame is w = Δ/(dt h2) = u / (dt (1 − u·η)), since h2 = h1 − Δ·η.

Validity: enough inliers, a large enough inlier fraction, and a well-conditioned normal matrix; otherwise the
fit is invalid and w is None (nothing is invented on texture-less ground).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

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
    huber_sigmas: float = 1.5
    tukey_sigmas: float = 4.685
    iterations: int = 5
    prior_iterations: int = 3  # Tukey iterations when started from the previous frame's solution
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


_EYE3 = np.eye(3)


def cross_const(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise a × b for N×3 ``a`` and one 3-vector ``b``: a @ [b]×ᵀ, one matrix product."""
    x, y, z = b.tolist()
    out: FloatArray = a @ np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return out


class _Problem:
    """The linear model r_j(u) = p2_j × (p1_j − (p1_j·η) u), in closed form.

    With A_j = (p1·η)[p2]× the normal matrix is Σ w (p1·η)² (I − p2 p2ᵀ) (p2 is a unit vector) and the
    right-hand side Σ w (p1·η)(p1 − (p2·p1) p2), so no N×3×3 array is formed."""

    def __init__(self, p1: FloatArray, p2: FloatArray) -> None:
        self.p1, self.p2 = p1, p2
        self.pz = p1[:, 2]
        c12 = np.einsum("ni,ni->n", p2, p1)[:, None]
        self.g = p1 - c12 * p2  # p1 − (p2·p1) p2
        # For the residuals: with a = p2 × p1, r = a − (p1·η) p2 × u, and
        # |r|² = a·a − 2 (p1·η) u·(a × p2) + (p1·η)² (|p2|² |u|² − (p2·u)²): two mat-vec products per
        # evaluation instead of an N×3 cross product (the fit evaluates them ~10 times a frame).
        a = cross(p2, p1)
        self.aa = np.einsum("ni,ni->n", a, a)
        self.pp2 = np.einsum("ni,ni->n", p2, p2)
        self.b = p1 * self.pp2[:, None] - c12 * p2  # a × p2 = (p2 × p1) × p2
        self.two_pz = 2.0 * self.pz
        self.pz2 = self.pz * self.pz

    def residuals(self, u: FloatArray) -> FloatArray:
        p2u = self.p2 @ u
        r2 = self.aa - self.two_pz * (self.b @ u) + self.pz2 * (self.pp2 * float(u @ u) - p2u * p2u)
        out: FloatArray = np.sqrt(np.maximum(r2, 0.0))
        return out

    def solve(self, wts: FloatArray, condition: bool = False) -> tuple[FloatArray, float] | None:
        """Weighted least squares; with ``condition`` also the normal matrix's eigenvalue ratio (else 1)."""
        wz = wts * self.pz2
        N = np.sum(wz) * _EYE3 - (self.p2 * wz[:, None]).T @ self.p2
        rhs = (wts * self.pz) @ self.g
        cond = 1.0
        if condition:
            ev = np.linalg.eigvalsh(N)
            if not ev[-1] > 0.0 or not ev[0] > 0.0:
                return None
            cond = float(ev[0] / ev[-1])
        x = solve3(N, rhs)
        return None if x is None else (x, cond)


def solve3(a: FloatArray, b: FloatArray) -> FloatArray | None:
    """x with a x = b for one 3×3 system, by cofactors in float arithmetic (np.linalg.solve's overhead is
    ~10× the arithmetic at this size); None when a is singular (or not finite)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a.tolist()
    b0, b1, b2 = b.tolist()
    c00, c01, c02 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not math.isfinite(det) or det == 0.0:
        return None
    x0 = (b0 * c00 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) / det
    x1 = (a00 * (b1 * a22 - a12 * b2) + b0 * c01 + a02 * (a10 * b2 - b1 * a20)) / det
    x2 = (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c02) / det
    return np.array([x0, x1, x2])


def fast_median(x: FloatArray) -> float:
    """Median (upper one for even sizes) by partition; np.median's generality costs ~10× more here."""
    k = len(x) // 2
    return float(np.partition(x, k)[k])


def _scale(e: FloatArray, floor: float, cut_sigmas: float) -> float:
    """Robust residual scale: MAD, then re-estimated from the residuals below ``cut_sigmas`` of it a few
    times, so that a large minority of outliers (an obstacle filling a quarter of the view) does not inflate
    it until the outliers pass as inliers."""
    s = max(floor, 1.4826 * fast_median(e))
    for _ in range(2):
        inside = e[e <= cut_sigmas * s]
        if len(inside) < 5:
            break
        # The median of |N(0, σ)| truncated at 2.5σ is 0.6405σ (vs 0.6745σ untruncated).
        s = max(floor, fast_median(inside) / 0.6405)
    return s


def fit_ground_flow(p1_ned: FloatArray, p2_ned: FloatArray, dt_s: float,
                    config: GroundFitConfig | None = None, prior_outlier: BoolArray | None = None,
                    u_prior: FloatArray | None = None) -> GroundFit:
    """Fit w from matched unit bearings (N×3 each, NED) of the same features at two frames dt_s apart.

    ``prior_outlier`` marks tracks believed not to be ground (last frame's obstacles): they start the
    iterations with zero weight and rejoin only if they fit. ``u_prior`` (the previous frame's u, rescaled to
    this interval) starts the redescending iterations instead of the Huber solution.
    """
    cfg = config or GroundFitConfig()
    n = len(p1_ned)
    residual = np.full(n, np.nan)
    used = (p1_ned[:, 2] > cfg.min_ground_cos) & (p2_ned[:, 2] > cfg.min_ground_cos) if n else np.zeros(0, bool)
    none = np.zeros(n, bool)

    def invalid(reason: str, inl: BoolArray = none, scale: float = math.nan, u: FloatArray | None = None) -> GroundFit:
        return GroundFit(False, None, u, used, inl, residual, scale, int(inl.sum()), reason)

    if not dt_s > 0.0:
        return invalid("no time between frames")
    idx = np.flatnonzero(used)
    if len(idx) < cfg.min_inliers:
        return invalid(f"{len(idx)} ground tracks (< {cfg.min_inliers})")
    prob = _Problem(p1_ned[idx], p2_ned[idx])
    wts = np.ones(len(idx))
    if prior_outlier is not None and int((~prior_outlier[idx]).sum()) >= cfg.min_inliers:
        wts[prior_outlier[idx]] = 0.0
    u = np.zeros(3)
    scale = cfg.noise_floor_rad
    if u_prior is None:
        # Huber: convex, so it needs no start; it brings u near the ground solution when most tracks are ground.
        for _ in range(cfg.iterations):
            sol = prob.solve(wts)
            if sol is None:
                return invalid("degenerate geometry")
            u = sol[0]
            e = prob.residuals(u)
            scale = max(cfg.noise_floor_rad, 1.4826 * fast_median(e))
            k = cfg.huber_sigmas * scale
            wts = np.where(e <= k, 1.0, k / np.maximum(e, 1e-15))
    else:
        u = np.asarray(u_prior, dtype=np.float64)
    n_tukey = cfg.iterations if u_prior is None else cfg.prior_iterations
    # Tukey's biweight from there (or from the previous frame's u): it gives far outliers no weight at all,
    # so an obstacle that covers a large part of the view cannot pull the fit, as long as the start is on the
    # ground's side.
    for it in range(n_tukey):
        e = prob.residuals(u)
        if it < 2:
            scale = _scale(e, cfg.noise_floor_rad, 2.5)  # settles in two; later iterations only reweight
        c = cfg.tukey_sigmas * scale
        wts = np.where(e < c, (1.0 - (e / c) ** 2) ** 2, 0.0)
        if int((wts > 0).sum()) < cfg.min_inliers:
            break
        sol = prob.solve(wts)
        if sol is None:
            return invalid("degenerate geometry")
        u = sol[0]
    e = prob.residuals(u)
    inl = e <= cfg.inlier_sigmas * scale
    if int(inl.sum()) >= 3:
        sol = prob.solve(inl.astype(np.float64))
        if sol is not None:
            u = sol[0]
            e = prob.residuals(u)
            inl = e <= cfg.inlier_sigmas * scale
    residual[idx] = e
    inliers = np.zeros(n, bool)
    inliers[idx] = inl
    n_in = int(inl.sum())
    if n_in < cfg.min_inliers:
        return invalid(f"{n_in} ground inliers (< {cfg.min_inliers})", inliers, scale, u)
    if n_in < cfg.min_inlier_fraction * len(idx):
        return invalid(f"inlier fraction {n_in / len(idx):.2f} (< {cfg.min_inlier_fraction})", inliers, scale, u)
    sol = prob.solve(inl.astype(np.float64), condition=True)
    if sol is None or sol[1] < cfg.min_condition:
        return invalid("ill-conditioned ground flow", inliers, scale, u)
    denom = 1.0 - float(u[2])
    if not denom > 0.05:
        return invalid("implausible vertical motion between frames", inliers, scale, u)
    w = u / (dt_s * denom)
    return GroundFit(True, w, u, used, inliers, residual, scale, n_in, "")


def depth_scale(p1_ned: FloatArray, p2_ned: FloatArray, u: FloatArray) -> FloatArray:
    """For each point, the k that best explains its motion as p2 ∥ k·p1/(p1·η) − u: its range relative to
    the ground's along the same bearing (1 on the ground, < 1 for something closer; NaN above the horizon or
    without motion). Used to tell obstacles from mistracked ground."""
    pz = p1_ned[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = cross(p2_ned, p1_ned) / pz[:, None]
        c = cross_const(p2_ned, u)
        # p2 × (k p1/pz − u) = 0  ⇔  k a = c  →  least squares k.
        k = np.einsum("ni,ni->n", a, c) / np.einsum("ni,ni->n", a, a)
    out: FloatArray = np.where(pz > 0.0, k, np.nan)
    return out

"""Obstacles: tracks that do not fit the ground, clustered by bearing, with ḋ/d from their flow.

Candidates are the tracks the ground fit rejects that move as something closer than the ground would
(``depth_scale`` < ``max_depth_scale``), and moving tracks above the horizon (no ground there). They are
grouped into clusters of bearings closer than ``link_angle_rad`` to one another (single linkage).

Each cluster is taken as a sphere seen from outside, the paper's obstacle model, and fitted in the ground's
units: the ground fit gives u = Δ/h1 (the displacement over the height), so a track's range λ at the first
frame obeys p2 ∥ (λ/h1) p1 − u. For a sphere of centre C and radius R (both over h1) the range along p1 is
the ray's first intersection X(p1; C, R). The angular radius β (sin β = R/|C|) is taken from the cluster's
angular diameter; the centre's direction (2 numbers, kept within β/2 of the cluster's mean direction) and the
closest range d = |C| − R (1 number) are fitted by robust (Huber) Levenberg–Marquardt to the tracks' angular
misfits p2 × normalize(X − u), started from the mean direction and a low percentile of the per-track
ranges. Then p_i is the direction of C (also the closest surface point's, since the sphere's normal there
points at the camera) and, over the frame interval, ḋ/d = (|C − u| − |C|) / (dt (|C − u| − R)) at the second
frame — the quantity of the paper's eq. (6), div Φ(p_i) = −2 ḋ_i/d_i, obtained from the whole patch's flow
rather than from a finite-difference divergence. Only ratios to h enter, so nothing metric is needed. After a
first fit, tracks on the sphere's disc that it explains better than the ground join the cluster (near the
focus of expansion an obstacle's flow is too small to fail the ground fit) and it is refitted.

Measured on rendered sequences (tests/vision/test_rendered.py): ḋ/d within 2–9 % (median; a bias towards
smaller |ḋ/d| from tracks on the limb, which the tracker no longer seeds there: 3–12 % before), centre
direction within a few degrees.

Prospecting (``Prospector``): the tracks have to be on the obstacle first. The tracker allots its corners
by absolute strength over a coarse grid, and over the landing pad the printed markers' corners win every
cell, so a sphere standing beside the pad got none (regression-0061, -0155, -0160 flew into one with no
obstacle ever reported). The estimator therefore also asks for corners in small track-free tiles around
the direction of travel, ranked within each tile.

Identity: each track remembers the obstacle it was last assigned to; a cluster takes the id most of its
members had (a new id otherwise), so ``obstacle_id`` is stable while the obstacle stays tracked.
"""

from __future__ import annotations

import itertools
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from offboard.vision.ground import cross, cross_const, fast_median

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ObstacleConfig:
    """Clustering and fit thresholds (angles in radians)."""

    max_depth_scale: float = 0.85  # a candidate moves like something at < 85 % of the ground's range
    min_motion_rad: float = 1.5e-3  # candidates must move at least this much between frames (≈ 0.25 px)
    link_angle_rad: float = math.radians(12.0)
    min_cluster_tracks: int = 6
    wanted_tracks: int = 30  # the tracker is asked for more corners on an obstacle with fewer tracks
    noise_floor_rad: float = 3e-4
    iterations: int = 2
    warm_iterations: int = 1  # refits started from a first fit
    huber_sigmas: float = 1.5
    # Prospecting (see Prospector): tiles of this size without a live track, whose centre lies within
    # ``prospect_cone_deg`` of the direction of travel, get up to ``prospect_per_tile`` new corners ranked
    # within the tile; at most ``prospect_tiles`` tiles a frame, in turn. 0 tiles: off.
    prospect_tile_px: int = 24
    prospect_per_tile: int = 2
    prospect_tiles: int = 12
    prospect_cone_deg: float = 45.0


@dataclass(frozen=True)
class ObstacleEstimate:
    """One obstacle in one frame: its id, p_i (NED unit), ḋ/d (1/s), the tracks behind it and their misfit."""

    obstacle_id: int
    bearing_ned: tuple[float, float, float]
    ddot_over_d_1_s: float
    angular_radius_rad: float
    member_ids: IntArray
    residual_rms_rad: float
    valid: bool
    member_index: IntArray = field(default_factory=lambda: np.zeros(0, np.int64))  # indices into this frame's tracks


Box = tuple[int, int, int, int, int]  # x0, y0, x1, y1 (px, end exclusive), corners wanted


class Prospector:
    """Where the tracker should look for corners that no obstacle has asked for yet: small image tiles with
    no live track, around the direction of travel, each ranked on its own.

    Why: the tracker shares its corners among a coarse grid by absolute Shi–Tomasi strength and tops them up
    only when many are lost. Over the pad, the printed markers' black-and-white corners are 30–300× stronger
    than a sphere's texture (min-eigenvalue ~0.1 against 1e-3–1e-2, measured on regression-0160's frames) and
    are tracked for the whole approach, so they hold every cell the pad covers: a sphere standing beside or
    over the pad got no corner at all (0–1 tracks on its disc from 10 m to 0.3 m; even a fresh detection put
    none there), hence no candidate cluster, hence no obstacle and no focus box for it. A tile small enough to
    lie on the sphere alone, with its corners ranked within the tile (the tracker's focus boxes), gives the
    sphere its tracks; once they form a cluster the obstacle's own focus box takes over.

    Only tiles within ``prospect_cone_deg`` of the direction of travel (the ground flow's u, the focus of
    expansion): what the vehicle can run into lies there, and it bounds the added tracks. Tiles take turns
    (``prospect_tiles`` a frame), so the cost per frame is bounded whatever the view.
    Pure apart from the turn counter; the same inputs in the same order give the same boxes."""

    def __init__(self, bearing_table_cam: FloatArray, config: ObstacleConfig) -> None:
        """``bearing_table_cam``: H×W×3 unit bearings (camera frame) of every pixel."""
        self._cfg = config
        tile = max(8, config.prospect_tile_px)  # the tracker ignores boxes under 8 px
        h, w = bearing_table_cam.shape[:2]
        self._tile, self._gx, self._gy = tile, w // tile, h // tile
        ys, xs = np.mgrid[0:self._gy, 0:self._gx]
        self._origin = np.stack([xs.ravel() * tile, ys.ravel() * tile], axis=1)
        self._centres: FloatArray = bearing_table_cam[ys.ravel() * tile + tile // 2, xs.ravel() * tile + tile // 2]
        self._grid_size = np.array([self._gx, self._gy], np.uint64)
        self._cos_cone = math.cos(math.radians(config.prospect_cone_deg))
        self._turn = 0

    def reset(self) -> None:
        """Start the tiles' turns afresh."""
        self._turn = 0

    def boxes(self, live_px: FloatArray, travel_cam: FloatArray | None) -> tuple[Box, ...]:
        """Focus boxes for this frame given every live track's pixel position and the direction of travel
        in the camera frame (None: unknown, no prospecting)."""
        cfg = self._cfg
        if cfg.prospect_tiles <= 0 or travel_cam is None:
            return ()
        norm = math.sqrt(float(travel_cam.dot(travel_cam)))  # np.linalg.norm's arithmetic, without its checks
        if not norm > 0.0:
            return ()
        tile, gx, gy = self._tile, self._gx, self._gy
        counts = np.zeros(gx * gy, np.int64)
        if len(live_px):
            ixy = (live_px // tile).astype(np.int64)  # each track's tile (column, row)
            # 0 <= ix < gx and 0 <= iy < gy as one comparison: seen unsigned, a negative index is beyond any bound.
            inside2 = ixy.view(np.uint64) < self._grid_size
            inside = inside2[:, 0] & inside2[:, 1]
            counts = np.bincount((ixy[:, 1] * gx + ixy[:, 0])[inside], minlength=gx * gy)
        open_ = ((counts == 0) & (self._centres @ (travel_cam / norm) >= self._cos_cone)).nonzero()[0]
        if len(open_) == 0:
            return ()
        m = len(open_)
        k = min(cfg.prospect_tiles, m)
        first = self._turn % m
        self._turn += k
        chosen = open_[first:first + k] if first + k <= m else np.concatenate((open_[first:], open_[:first + k - m]))
        n = cfg.prospect_per_tile
        return tuple((int(x), int(y), int(x) + tile, int(y) + tile, n) for x, y in self._origin[chosen].tolist())


def _clusters(p: FloatArray, link_cos: float) -> list[IntArray]:
    """Single-linkage groups of unit vectors closer than the link angle, each sorted, in the order of their
    first member.

    Connected components by squaring the reachability matrix (each product doubles the path length that it
    covers, so a chain of n links takes ⌈log2 n⌉ products): a few BLAS calls instead of a Python
    breadth-first search over every candidate."""
    n = len(p)
    if n == 0:
        return []
    reach = ((p @ p.T) >= link_cos).astype(np.float32)  # reflexive: the diagonal is 1
    links = int(np.count_nonzero(reach))
    while links < n * n:
        grown = reach @ reach
        now = int(np.count_nonzero(grown))
        if now == links:
            break
        reach = (grown > 0.0).astype(np.float32)
        links = now
    first = np.argmax(reach, axis=1)  # the lowest index of each one's component names it
    order = np.argsort(first, kind="stable")
    bounds = [0, *(np.flatnonzero(first[order[1:]] != first[order[:-1]]) + 1).tolist(), n]
    return [order[a:b] for a, b in itertools.pairwise(bounds)]


@dataclass(frozen=True)
class _Terms:
    """Per-track scalars of the sphere-flow misfit, computed once per frame.

    With a = p2 × p1 and c = p2 × u, a track whose range (over h1) along p1 is ρ has the misfit vector
    p2 × (ρ p1 − u)/|ρ p1 − u| = (ρ a − c)/|ρ p1 − u| = s a − t c with t = 1/|ρ p1 − u|, s = ρ t, and
    |ρ p1 − u|² = ρ² (p1·p1) − 2ρ (p1·u) + u·u; so the misfit's square, s² a·a − 2 s t a·c + t² c·c, and
    its Gauss–Newton normal equations need only these scalars per track and no N×3 array per trial."""

    p1: FloatArray
    aa: FloatArray
    ac: FloatArray
    cc: FloatArray
    pp: FloatArray
    pu: FloatArray
    uu: float

    @staticmethod
    def of(p1: FloatArray, p2: FloatArray, u: FloatArray) -> _Terms:
        a = cross(p2, p1)
        c = cross_const(p2, u)
        return _Terms(p1, np.einsum("ni,ni->n", a, a), np.einsum("ni,ni->n", a, c), np.einsum("ni,ni->n", c, c),
                      np.einsum("ni,ni->n", p1, p1), p1 @ u, float(u @ u))

    def take(self, index: IntArray) -> _Terms:
        return _Terms(self.p1[index], self.aa[index], self.ac[index], self.cc[index], self.pp[index],
                      self.pu[index], self.uu)

    def st(self, rng: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(s, t) of the misfit s a − t c for ranges ``rng`` (…×N, over h1) along p1."""
        t = 1.0 / np.sqrt(rng * (rng * self.pp - 2.0 * self.pu) + self.uu)
        return rng * t, t

    def squared(self, s: FloatArray, t: FloatArray) -> FloatArray:
        """|s a − t c|² (rad²), never negative."""
        out: FloatArray = np.maximum(s * (s * self.aa - 2.0 * t * self.ac) + t * t * self.cc, 0.0)
        return out


def _ranges(p1: FloatArray, centre: FloatArray, radius: float) -> FloatArray:
    """Range along each unit ray to its first hit on the sphere (rays that miss: their closest approach)."""
    pc = p1 @ centre
    disc = pc * pc - float(centre @ centre) + radius * radius
    out: FloatArray = pc - np.sqrt(np.maximum(disc, 0.0))
    return out


@dataclass(frozen=True)
class SphereFit:
    """A cluster's sphere at the first frame in units of h1 (centre, radius), its centre bearing at the
    second frame, ḋ/d (1/s), angular radius (rad) and the residual rms (rad)."""

    centre: FloatArray
    radius: float
    bearing: FloatArray
    rate_1_s: float
    angular_radius_rad: float
    rms_rad: float

    def misfit(self, p1: FloatArray, p2: FloatArray, u: FloatArray) -> FloatArray:
        """Each track's angular misfit (rad) to this sphere."""
        return self._misfit(_Terms.of(p1, p2, u))

    def _misfit(self, terms: _Terms) -> FloatArray:
        s, t = terms.st(_ranges(terms.p1, self.centre, self.radius))
        out: FloatArray = np.sqrt(terms.squared(s, t))
        return out

    def covers(self, p1: FloatArray, margin: float = 1.05) -> BoolArray:
        """Tracks whose first-frame bearing falls on the sphere's disc (grown by ``margin``)."""
        dist = float(np.linalg.norm(self.centre))
        cos_edge = math.cos(min(math.pi / 2, margin * math.asin(min(1.0, self.radius / dist))))
        out: BoolArray = (p1 @ (self.centre / dist)) >= cos_edge
        return out


def _unit3(x: float, y: float, z: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    return x / n, y / n, z / n


def fit_sphere_flow(p1: FloatArray, p2: FloatArray, u: FloatArray, dt_s: float, cfg: ObstacleConfig,
                    free_direction: bool = True, start: tuple[FloatArray, float] | None = None
                    ) -> SphereFit | None:
    """The sphere of one cluster's tracks, given the ground's u = Δ/h1; None when the tracks do not support
    a fit.

    β is taken from the cluster's angular diameter (half the widest pair of tracks); the centre's direction
    (2) and the closest range d (1) are fitted, Levenberg–Marquardt on the angular misfits, the direction
    kept within β/2 of the cluster's mean (beyond that the tracks do not constrain it). ``start`` (centre
    direction, closest range over h1), e.g. a first fit on fewer tracks, starts the iterations there, and
    then ``warm_iterations`` suffice; ``free_direction`` False holds the direction at the start/mean."""
    return _fit_sphere(_Terms.of(p1, p2, u), u, dt_s, cfg, free_direction, start)


def _fit_sphere(terms: _Terms, u: FloatArray, dt_s: float, cfg: ObstacleConfig, free_direction: bool = True,
                start: tuple[FloatArray, float] | None = None) -> SphereFit | None:
    """``fit_sphere_flow`` on precomputed per-track terms (see _Terms).

    Cost: every parameter set to evaluate (the point, its finite-difference neighbours, the damped trials
    and their neighbours) is one row of a K×N array of scalars, so an iteration is one batched evaluation
    and one 3×3 solve stack, whatever the number of tracks."""
    p1 = terms.p1
    ok = terms.aa > 1e-14
    if np.count_nonzero(ok) < 4:
        return None
    z = terms.ac[ok] / terms.aa[ok]  # per-track range / h1 (noisy near the focus of expansion)
    z = z[z > 0.0]
    if len(z) < 4:
        return None
    if start is not None:
        bx, by, bz = _unit3(*start[0].tolist())
    else:
        bx, by, bz = _unit3(*p1.sum(axis=0).tolist())
    # t1 = base × (e1, or e2 when base is near e1), t2 = base × t1: the tangent plane at base.
    if abs(bx) < 0.9:
        t1x, t1y, t1z = _unit3(0.0, bz, -by)
    else:
        t1x, t1y, t1z = _unit3(-bz, 0.0, bx)
    t2x, t2y, t2z = by * t1z - bz * t1y, bz * t1x - bx * t1z, bx * t1y - by * t1x
    base = np.array([bx, by, bz])
    tangent = np.array([[t1x, t1y, t1z], [t2x, t2y, t2z]])
    cos_min = min(1.0, max(-1.0, float((p1 @ p1.T).min())))
    beta = 0.5 * math.acos(cos_min) * (1.0 + 1.0 / len(p1))
    sin_b = min(math.sin(max(beta, math.radians(1.0))), 0.95)
    d0 = start[1] if start is not None and start[1] > 0.0 else float(np.partition(z, len(z) // 5)[len(z) // 5])
    params = [0.0, 0.0, d0]
    lam = 1e-3
    cols = (0, 1, 2) if free_direction else (2,)
    free = len(cols)
    max_offset = math.tan(0.5 * beta)
    cos2_b = 1.0 - sin_b * sin_b
    per_dist = 1.0 / (1.0 - sin_b)  # centre distance per closest range
    p1_t = np.ascontiguousarray(p1.T)

    def evaluate(points: list[list[float]]) -> tuple[FloatArray, FloatArray]:
        """(s, t), K×N, for K parameter sets (a, b, d): one numpy pass for all of them."""
        batch = np.array(points)
        direction = batch[:, :2] @ tangent + base
        dist = batch[:, 2] * per_dist
        centre = direction * (dist / np.sqrt(np.einsum("ki,ki->k", direction, direction)))[:, None]
        pc = centre @ p1_t  # K×N
        rng = pc - np.sqrt(np.maximum(pc * pc - (dist * dist * cos2_b)[:, None], 0.0))
        return terms.st(rng)

    def steps_of(point: list[float]) -> list[float]:
        return [1e-6 * max(1.0, abs(point[j])) for j in cols]

    def with_neighbours(point: list[float]) -> list[list[float]]:
        """The point followed by its ``free`` finite-difference neighbours."""
        out = [point]
        for j, h in zip(cols, steps_of(point), strict=True):
            q = list(point)
            q[j] += h
            out.append(q)
        return out

    def split(s: FloatArray, t: FloatArray, point: list[float], i: int
              ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The point's (s, t) and their finite-difference derivatives (free×N) from block i of an evaluation."""
        k = i * (1 + free)
        steps = np.array(steps_of(point))[:, None]
        return s[k], t[k], (s[k + 1:k + 1 + free] - s[k]) / steps, (t[k + 1:k + 1 + free] - t[k]) / steps

    s_all, t_all = evaluate(with_neighbours(params))
    s0, t0, ds, dt = split(s_all, t_all, params, 0)
    for _ in range(cfg.iterations if start is None else cfg.warm_iterations):
        e2 = terms.squared(s0, t0)
        e = np.sqrt(e2)
        k = cfg.huber_sigmas * max(cfg.noise_floor_rad, 1.4826 * fast_median(e))
        wts = np.minimum(1.0, k / np.maximum(e, 1e-15))  # Huber: 1 inside k, k/e beyond
        # Gauss–Newton on the misfit vectors s a − t c (see _Terms), with J = ds a − dt c:
        # JᵀWJ = P dsᵀ + Q dtᵀ and JᵀWr = P s + Q t, P = w (a·a ds − a·c dt), Q = w (c·c dt − a·c ds).
        wa, wac, wc = wts * terms.aa, wts * terms.ac, wts * terms.cc
        pm, qm = ds * wa - dt * wac, dt * wc - ds * wac
        jtj_free = (pm @ ds.T + qm @ dt.T).tolist()
        jtr_free = (pm @ s0 + qm @ t0).tolist()
        if free_direction:
            jtj, jtr = jtj_free, jtr_free
        else:  # only d is fitted: the direction's rows are zero, identity keeps the system regular
            jtj = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, jtj_free[0][0]]]
            jtr = [0.0, 0.0, jtr_free[0]]
        cost = float(wts @ e2)
        # Levenberg–Marquardt: try three damping levels in one pass, keep the best that lowers the cost.
        lams = [lam, 10.0 * lam, 100.0 * lam]
        trials: list[list[float]] = []
        for lv in lams:
            damped = [row[:] for row in jtj]
            for j in range(3):
                damped[j][j] += lv * (jtj[j][j] + 1e-12)
            x = _solve3(damped, jtr)
            if x is None:
                x = [0.0, 0.0, 0.0]  # a singular system: this trial stays at the current point
            a_, b_, d_ = params[0] - x[0], params[1] - x[1], max(params[2] - x[2], 1e-6)
            # The centre stays within β/2 of the cluster's mean direction: beyond, the tracks do not
            # constrain it.
            shrink = min(1.0, max_offset / max(math.hypot(a_, b_), 1e-12))
            trials.append([a_ * shrink, b_ * shrink, d_])
        s_all, t_all = evaluate([q for tr in trials for q in with_neighbours(tr)])
        costs = terms.squared(s_all[::1 + free], t_all[::1 + free]) @ wts
        best = int(np.argmin(costs))
        if costs[best] < cost:
            params = trials[best]
            s0, t0, ds, dt = split(s_all, t_all, params, best)
            lam = lams[best] * 0.3
        else:
            lam *= 1000.0
    e2 = terms.squared(s0, t0)
    a_, b_, d_ = params
    dx, dy, dz = bx + a_ * t1x + b_ * t2x, by + a_ * t1y + b_ * t2y, bz + a_ * t1z + b_ * t2z
    dist = d_ * per_dist
    f = dist / math.sqrt(dx * dx + dy * dy + dz * dz)
    cx, cy, cz = dx * f, dy * f, dz * f
    radius = dist * sin_b
    ux, uy, uz = u.tolist()
    mx, my, mz = cx - ux, cy - uy, cz - uz
    c1 = math.sqrt(cx * cx + cy * cy + cz * cz)
    c2 = math.sqrt(mx * mx + my * my + mz * mz)
    d2 = c2 - radius
    if not d2 > 0.0:
        return None
    rate = (c2 - c1) / (dt_s * d2)
    return SphereFit(np.array([cx, cy, cz]), radius, np.array([mx / c2, my / c2, mz / c2]), rate,
                     math.asin(min(1.0, radius / c2)), math.sqrt(float(e2.mean())))


def _solve3(a: list[list[float]], b: list[float]) -> list[float] | None:
    """x with a x = b for one 3×3 system, by cofactors (numpy's solve costs ~10× more at this size); None
    when a is singular."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    b0, b1, b2 = b
    c00, c01, c02 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not math.isfinite(det) or det == 0.0:
        return None
    return [(b0 * c00 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) / det,
            (a00 * (b1 * a22 - a12 * b2) + b0 * c01 + a02 * (a10 * b2 - b1 * a20)) / det,
            (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c02) / det]


@dataclass
class ObstacleTracker:
    """Turns each frame's non-ground tracks into obstacles with ids that persist across frames."""

    config: ObstacleConfig = field(default_factory=ObstacleConfig)

    def __post_init__(self) -> None:
        self._owner: dict[int, int] = {}  # track id → obstacle id
        self._next_id = 0

    def reset(self) -> None:
        """Forget every assignment."""
        self._owner.clear()

    def update(self, track_ids: IntArray, p1: FloatArray, p2: FloatArray, candidates: BoolArray,
               u: FloatArray, dt_s: float, ground_residual_rad: FloatArray | None = None) -> list[ObstacleEstimate]:
        """Obstacles of this frame from the tracks flagged as ``candidates`` (bearings NED at both frames,
        u = Δ/h1 from the ground fit).

        After a first fit on a cluster's candidates, every other track on the sphere's disc that the sphere
        explains better than the ground (``ground_residual_rad``, NaN = not a ground track) joins it and the
        sphere is refitted: near the focus of expansion an obstacle's flow is too small to fail the ground
        fit, yet those tracks carry most of its divergence."""
        cfg = self.config
        idx = candidates.nonzero()[0]  # np.flatnonzero without its ravel and dispatch (candidates is 1-D)
        if len(idx) < cfg.min_cluster_tracks:  # no cluster could be large enough
            if self._owner:
                alive = set(track_ids.tolist())
                self._owner = {t: o for t, o in self._owner.items() if t in alive}
            return []
        g_res = np.full(len(p1), np.inf) if ground_residual_rad is None else np.where(
            np.isnan(ground_residual_rad), np.inf, ground_residual_rad)
        claimed = np.zeros(len(p1), bool)
        out: list[ObstacleEstimate] = []
        owner: dict[int, int] = {}
        taken: set[int] = set()
        groups = _clusters(p2[idx], math.cos(cfg.link_angle_rad))
        terms: _Terms | None = None  # per-track misfit terms, computed once for every cluster's fits
        for g in sorted(groups, key=len, reverse=True):
            if len(g) < cfg.min_cluster_tracks:
                continue
            members = idx[g]
            last = self._owner
            votes = Counter(last[t] for t in track_ids[members].tolist() if t in last)
            oid = next((o for o, _ in votes.most_common() if o not in taken), None)
            if terms is None:
                terms = _Terms.of(p1, p2, u)
            # A cold start each frame: starting from the previous frame's sphere was measured to bias ḋ/d
            # (fisheye, head-on: −12 % against −6 %), so the previous fit only seeds the refit below.
            fit = _fit_sphere(terms.take(members), u, dt_s, cfg)
            if fit is None:
                continue
            on_disc = np.flatnonzero(fit.covers(p1) & ~claimed)
            join = np.zeros(len(p1), bool)
            join[on_disc[fit._misfit(terms.take(on_disc)) < g_res[on_disc]]] = True
            join[members] = True
            if int(join.sum()) > len(members) + 2:  # refit only for a real gain
                members = np.flatnonzero(join)
                again = (fit.centre, float(np.linalg.norm(fit.centre)) - fit.radius)
                fit = _fit_sphere(terms.take(members), u, dt_s, cfg, start=again) or fit
            claimed[members] = True
            ids = track_ids[members]
            if oid is None:
                oid = self._next_id
                self._next_id += 1
            taken.add(oid)
            owner.update(dict.fromkeys(ids.tolist(), oid))
            cx, cy, cz = fit.bearing.tolist()
            out.append(ObstacleEstimate(oid, (cx, cy, cz), fit.rate_1_s,
                                        fit.angular_radius_rad, ids, fit.rms_rad, math.isfinite(fit.rate_1_s),
                                        members))
        if self._owner:
            alive = set(track_ids.tolist())
            self._owner = {t: o for t, o in self._owner.items() if t in alive}
        self._owner.update(owner)
        return out

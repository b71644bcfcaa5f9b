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

Measured on rendered sequences (tests/vision/test_rendered.py): ḋ/d within 3–9 % (median; a bias towards
smaller |ḋ/d| from tracks on the limb), centre direction within a few degrees.

Identity: each track remembers the obstacle it was last assigned to; a cluster takes the id most of its
members had (a new id otherwise), so ``obstacle_id`` is stable while the obstacle stays tracked.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from offboard.vision.ground import cross, fast_median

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


def _clusters(p: FloatArray, link_cos: float) -> list[IntArray]:
    """Single-linkage groups of unit vectors closer than the link angle."""
    n = len(p)
    if n == 0:
        return []
    adj = (p @ p.T) >= link_cos
    label = np.full(n, -1)
    groups: list[IntArray] = []
    for s in range(n):
        if label[s] >= 0:
            continue
        label[s] = len(groups)
        frontier = [s]
        members = [s]
        while frontier:
            i = frontier.pop()
            for j in np.flatnonzero(adj[i] & (label < 0)):
                label[j] = len(groups)
                frontier.append(int(j))
                members.append(int(j))
        groups.append(np.array(sorted(members), dtype=np.int64))
    return groups


def _ranges(p1: FloatArray, centre: FloatArray, radius: float) -> FloatArray:
    """Range along each unit ray to its first hit on the sphere (rays that miss: their closest approach)."""
    pc = p1 @ centre
    disc = pc * pc - float(centre @ centre) + radius * radius
    out: FloatArray = pc - np.sqrt(np.maximum(disc, 0.0))
    return out


def _misfit(params: FloatArray, p1: FloatArray, p2: FloatArray, u: FloatArray) -> FloatArray:
    """Angular misfit vectors (N×3) of the tracks for a sphere (cx, cy, cz, R), in units of h1."""
    x = _ranges(p1, params[:3], float(params[3]))[:, None] * p1 - u
    out: FloatArray = cross(p2, x / np.sqrt(np.einsum("ni,ni->n", x, x))[:, None])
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
        out: FloatArray = np.linalg.norm(_misfit(np.concatenate([self.centre, [self.radius]]), p1, p2, u), axis=1)
        return out

    def covers(self, p1: FloatArray, margin: float = 1.05) -> BoolArray:
        """Tracks whose first-frame bearing falls on the sphere's disc (grown by ``margin``)."""
        dist = float(np.linalg.norm(self.centre))
        cos_edge = math.cos(min(math.pi / 2, margin * math.asin(min(1.0, self.radius / dist))))
        out: BoolArray = (p1 @ (self.centre / dist)) >= cos_edge
        return out


def _sphere(params: FloatArray, base: FloatArray, t1: FloatArray, t2: FloatArray, sin_b: float
            ) -> tuple[FloatArray, float]:
    """Centre (over h1) and radius of the sphere (a, b, d): direction base + a t1 + b t2, closest range d."""
    direction = base + params[0] * t1 + params[1] * t2
    direction = direction / np.linalg.norm(direction)
    dist = float(params[2]) / (1.0 - sin_b)
    return direction * dist, dist * sin_b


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
    a = cross(p2, p1)
    c = cross(p2, np.broadcast_to(u, p2.shape))
    aa = np.einsum("ni,ni->n", a, a)
    ok = aa > 1e-14
    if int(ok.sum()) < 4:
        return None
    z = np.einsum("ni,ni->n", a, c)[ok] / aa[ok]  # per-track range / h1 (noisy near the focus of expansion)
    z = z[z > 0.0]
    if len(z) < 4:
        return None
    if start is not None:
        base = start[0] / np.linalg.norm(start[0])
    else:
        base = p1.mean(axis=0)
        base /= np.linalg.norm(base)
    t1 = np.cross(base, [1.0, 0.0, 0.0] if abs(base[0]) < 0.9 else [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(base, t1)
    cos_pairs = np.clip(p1 @ p1.T, -1.0, 1.0)
    beta = 0.5 * float(np.arccos(cos_pairs.min())) * (1.0 + 1.0 / len(p1))
    sin_b = min(math.sin(max(beta, math.radians(1.0))), 0.95)
    d0 = start[1] if start is not None and start[1] > 0.0 else float(np.sort(z)[len(z) // 5])  # 20th pct.
    params = np.array([0.0, 0.0, d0])
    lam = 1e-3
    wts = np.ones(len(p1))
    free = 3 if free_direction else 1
    max_offset = math.tan(0.5 * beta)

    def misfits(batch: FloatArray) -> FloatArray:
        """Misfit vectors (K×N×3) for K parameter sets (a, b, d) at once (one numpy pass, not K)."""
        direction = base + batch[:, :1] * t1 + batch[:, 1:2] * t2
        direction /= np.sqrt(np.einsum("ki,ki->k", direction, direction))[:, None]
        dist = batch[:, 2] / (1.0 - sin_b)
        centre = direction * dist[:, None]
        pc = centre @ p1.T  # K×N
        disc = pc * pc - (dist * dist * (1.0 - sin_b * sin_b))[:, None]
        rng = pc - np.sqrt(np.maximum(disc, 0.0))
        x = rng[:, :, None] * p1[None] - u
        x /= np.sqrt(np.einsum("kni,kni->kn", x, x))[:, :, None]
        return cross(np.broadcast_to(p2, x.shape), x)

    r = misfits(params[None])[0]
    for _ in range(cfg.iterations if start is None else cfg.warm_iterations):
        e = np.sqrt(np.einsum("nk,nk->n", r, r))
        k = cfg.huber_sigmas * max(cfg.noise_floor_rad, 1.4826 * fast_median(e))
        wts = np.where(e <= k, 1.0, k / np.maximum(e, 1e-15))
        steps = 1e-6 * np.maximum(1.0, np.abs(params))
        batch = np.repeat(params[None], free, axis=0)
        cols = np.arange(3)[3 - free:]
        batch[np.arange(free), cols] += steps[cols]
        J = np.zeros((len(p1), 3, 3))
        J[:, :, cols] = np.moveaxis((misfits(batch) - r[None]) / steps[cols][:, None, None], 0, 2)
        JtJ = np.einsum("n,nki,nkj->ij", wts, J, J)
        if not free_direction:
            JtJ[0, 0] = JtJ[1, 1] = 1.0  # the direction's rows are zero: keep the system regular
        Jtr = np.einsum("n,nki,nk->i", wts, J, r)
        cost = float(wts @ np.einsum("nk,nk->n", r, r))
        # Levenberg–Marquardt: try three damping levels in one pass, keep the best that lowers the cost.
        lams = lam * np.array([1.0, 10.0, 100.0])
        trials = np.stack([params - np.linalg.solve(JtJ + lm * np.diag(np.diag(JtJ) + 1e-12), Jtr) for lm in lams])
        trials[:, 2] = np.maximum(trials[:, 2], 1e-6)
        # The centre stays within β/2 of the cluster's mean direction: beyond, the tracks do not constrain it.
        off = np.hypot(trials[:, 0], trials[:, 1])
        shrink = np.minimum(1.0, max_offset / np.maximum(off, 1e-12))
        trials[:, :2] *= shrink[:, None]
        rt = misfits(trials)
        costs = np.einsum("n,kn->k", wts, np.einsum("knj,knj->kn", rt, rt))
        best = int(np.argmin(costs))
        if costs[best] < cost:
            params, r = trials[best], rt[best]
            lam = lams[best] * 0.3
        else:
            lam *= 1000.0
    e = np.linalg.norm(r, axis=1)
    centre, radius = _sphere(params, base, t1, t2, sin_b)
    c1 = float(np.linalg.norm(centre))
    moved = centre - u
    c2 = float(np.linalg.norm(moved))
    d2 = c2 - radius
    if not d2 > 0.0:
        return None
    rate = (c2 - c1) / (dt_s * d2)
    return SphereFit(centre, radius, moved / c2, rate, math.asin(min(1.0, radius / c2)), float(np.sqrt(np.mean(e * e))))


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
        idx = np.flatnonzero(candidates)
        g_res = np.full(len(p1), np.inf) if ground_residual_rad is None else np.where(
            np.isnan(ground_residual_rad), np.inf, ground_residual_rad)
        claimed = np.zeros(len(p1), bool)
        out: list[ObstacleEstimate] = []
        owner: dict[int, int] = {}
        taken: set[int] = set()
        groups = _clusters(p2[idx], math.cos(cfg.link_angle_rad))
        for g in sorted(groups, key=len, reverse=True):
            if len(g) < cfg.min_cluster_tracks:
                continue
            members = idx[g]
            votes = Counter(self._owner[int(t)] for t in track_ids[members] if int(t) in self._owner)
            oid = next((o for o, _ in votes.most_common() if o not in taken), None)
            # A cold start each frame: starting from the previous frame's sphere was measured to bias ḋ/d
            # (fisheye, head-on: −12 % against −6 %), so the previous fit only seeds the refit below.
            fit = fit_sphere_flow(p1[members], p2[members], u, dt_s, cfg)
            if fit is None:
                continue
            join = fit.covers(p1) & ~claimed & (fit.misfit(p1, p2, u) < g_res)
            join[members] = True
            if int(join.sum()) > len(members) + 2:  # refit only for a real gain (a fit costs ~0.5 ms)
                members = np.flatnonzero(join)
                again = (fit.centre, float(np.linalg.norm(fit.centre)) - fit.radius)
                fit = fit_sphere_flow(p1[members], p2[members], u, dt_s, cfg, start=again) or fit
            claimed[members] = True
            ids = track_ids[members]
            if oid is None:
                oid = self._next_id
                self._next_id += 1
            taken.add(oid)
            for t in ids:
                owner[int(t)] = oid
            c = fit.bearing
            out.append(ObstacleEstimate(oid, (float(c[0]), float(c[1]), float(c[2])), fit.rate_1_s,
                                        fit.angular_radius_rad, ids, fit.rms_rad, math.isfinite(fit.rate_1_s)))
        alive = set(track_ids.tolist())
        self._owner = {t: o for t, o in self._owner.items() if t in alive}
        self._owner.update(owner)
        return out

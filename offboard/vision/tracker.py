"""Feature tracks: pyramidal Lucas–Kanade on Shi–Tomasi corners, with a forward–backward check.

Each track has an integer id that stays with it while it is followed. A frame's tracking gives, for every
surviving track, its pixel position in the previous and the current frame. A track is dropped when LK fails,
when tracking the new position back into the previous frame misses the start by more than
``fb_threshold_px`` (occlusions, the limb of an obstacle, texture-less patches), or when it leaves the image.
New corners are detected (away from live tracks) when fewer than ``redetect_below`` tracks remain, so the cost
of detection is paid only on some frames.

``predicted_px`` (optional) is where each track is expected in the new frame — the estimator passes the
rotation-predicted positions from the gyro/attitude, moved by the last ground flow, so LK only has to find
what changed since the last frame and fast rotations do not lose the tracks; with a prediction LK searches
``predicted_pyramid_levels`` levels instead of ``pyramid_levels``. (OpenCV's Python binding cannot take
prebuilt pyramids — OpenCV 5.1's refuses a list of levels for prevImg/nextImg, "not a numerical tuple" — so
each of the two LK calls builds its own; the backward call is made for the forward pass's survivors only.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from offboard.vision import kernels

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True)
class TrackerConfig:
    """Tuning of the tracker (pixels unless named otherwise)."""

    max_tracks: int = 120
    redetect_below: int = 80
    quality_level: float = 0.01  # Shi–Tomasi: fraction of the best corner's min-eigenvalue
    min_distance_px: float = 8.0
    block_size_px: int = 3
    window_px: int = 11
    pyramid_levels: int = 3
    # When every track has a predicted position (rotation and last ground flow), the rest of the motion was
    # measured at 0.1 px median, 1–1.4 px p90, 4–9 px p99 (rendered landings and the benchmark path): one
    # level (±~10 px) finds it, at 0.55 instead of 0.9 ms a frame for ~100 tracks, w and ḋ/d unchanged.
    predicted_pyramid_levels: int = 1
    lk_iterations: int = 10
    lk_epsilon_px: float = 0.03
    fb_threshold_px: float = 0.5
    # Pyramid levels of the backward pass (None: as the forward pass). It starts at the forward pass's origin,
    # so 0 halves its cost (0.46 → 0.23 ms for 120 tracks), but was measured to accept more tracks that slide
    # along edges (w's median error up ~0.05 points in 6 of 8 rendered landings): off by default.
    fb_pyramid_levels: int | None = None
    border_px: float = 4.0  # tracks closer than this to the image edge are dropped
    min_eigen_threshold: float = 1e-3  # LK's own rejection of flat windows
    grid: tuple[int, int] = (4, 3)  # detection cells across × down, each with an equal share of max_tracks
    min_corner_eigen: float = 1e-4  # absolute Shi–Tomasi strength (OpenCV's normalized units) for a new corner


@dataclass(frozen=True)
class TrackStep:
    """The tracks that survived from the previous frame to this one.

    ``ids`` (N), ``prev_px`` (N×2) and ``curr_px`` (N×2); ``fb_error_px`` (N) the forward–backward distance;
    ``prev_index`` (N) each survivor's index in the previous frame's live list (``Tracker.live``).
    ``lost`` counts tracks dropped in this step; ``detected`` the new tracks started in this frame (they have
    no previous position yet and appear from the next step).
    """

    ids: IntArray
    prev_px: FloatArray
    curr_px: FloatArray
    fb_error_px: FloatArray
    prev_index: IntArray
    lost: int
    detected: int


def _empty_step(lost: int = 0, detected: int = 0) -> TrackStep:
    return TrackStep(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64),
                     lost, detected)


class Tracker:
    """Keeps the live tracks between frames. Not thread-safe; one per camera."""

    def __init__(self, config: TrackerConfig | None = None, mask: NDArray[np.uint8] | None = None) -> None:
        self.config = config or TrackerConfig()
        self._mask = mask  # where corners may be detected (e.g. inside a fisheye's image circle)
        self._prev: NDArray[np.uint8] | None = None
        self._ids = np.zeros(0, np.int64)
        self._px = np.zeros((0, 2), np.float32)
        self._next_id = 0
        self._step_mask: NDArray[np.uint8] | None = None
        self._rounded: IntArray | None = None  # np.rint(_px) while this step's boxes are searched, else None
        self._avoid: tuple[tuple[NDArray[np.int32], int], ...] = ()

    def reset(self) -> None:
        """Forget every track (after a frame gap: the old positions no longer predict the new ones)."""
        self._prev = None
        self._ids = np.zeros(0, np.int64)
        self._px = np.zeros((0, 2), np.float32)
        self._rounded = None

    @property
    def live(self) -> tuple[IntArray, FloatArray]:
        """The ids and current pixel positions of every live track."""
        return self._ids.copy(), self._px.astype(np.float64)

    @property
    def live_px(self) -> FloatArray:
        """``live``'s pixel positions alone (N×2)."""
        return self._px.astype(np.float64)

    def step(self, frame: NDArray[np.uint8], predicted_px: FloatArray | None = None,
             focus: tuple[tuple[int, int, int, int, int], ...] = (),
             avoid: tuple[tuple[NDArray[np.int32], int], ...] = ()) -> TrackStep:
        """Track the live features into ``frame`` (grayscale uint8), then top up with new corners.

        ``focus`` boxes (x0, y0, x1, y1, n pixels/count) get up to n more corners each, with Shi–Tomasi's
        quality taken relative to the box: the estimator asks for them on obstacles, whose texture may be
        weaker than the ground's and whose tracks carry the divergence. ``avoid`` (closed pixel contour K×2,
        half width px) bands get no new corner: the estimator passes obstacles' limbs, where an LK window
        follows the silhouette and its track is neither ground nor obstacle.
        Afterwards ``live`` lists the survivors first (in the order of the result) and the new corners last."""
        cfg = self.config
        if frame.ndim != 2 or frame.dtype != np.uint8:
            raise ValueError(f"expected a grayscale uint8 image, got {frame.dtype} {frame.shape}")
        if self._prev is not None and self._prev.shape != frame.shape:
            self.reset()
        self._step_mask = None  # the detection mask of this step, built on first use
        self._rounded = None
        self._avoid = avoid
        tracking = self._prev is not None and len(self._ids) > 0
        result = self._track(frame, predicted_px) if tracking else _empty_step()
        detected = 0
        if len(self._ids) < cfg.redetect_below:
            detected = self._detect(frame)
        for x0, y0, x1, y1, n in focus:
            detected += self._detect_in_box(frame, x0, y0, x1, y1, n)
        self._prev = frame
        return TrackStep(result.ids, result.prev_px, result.curr_px, result.fb_error_px, result.prev_index,
                         result.lost, detected)

    def _track(self, frame: NDArray[np.uint8], predicted_px: FloatArray | None) -> TrackStep:
        cfg = self.config
        assert self._prev is not None
        win = (cfg.window_px, cfg.window_px)
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.lk_iterations, cfg.lk_epsilon_px)
        p0 = self._px.reshape(-1, 1, 2)
        flags = 0
        guess = None
        if (predicted_px is not None and predicted_px.shape == (len(self._ids), 2)
                and bool(np.isfinite(predicted_px).all())):
            guess = predicted_px.astype(np.float32).reshape(-1, 1, 2)
            flags = cv2.OPTFLOW_USE_INITIAL_FLOW
        levels = cfg.pyramid_levels if guess is None else cfg.predicted_pyramid_levels
        p1, st1, _ = cv2.calcOpticalFlowPyrLK(self._prev, frame, p0, guess, winSize=win, maxLevel=levels,
                                              criteria=crit, flags=flags, minEigThreshold=cfg.min_eigen_threshold)
        p1 = p1.reshape(-1, 2)
        h, w = frame.shape
        b = cfg.border_px
        x1, y1 = p1[:, 0], p1[:, 1]
        if kernels.ENABLED:  # one compiled loop, the same float32 comparisons (kernels.py)
            ok = np.empty(len(p1), np.bool_)
            kernels.in_bounds_f32(p1, st1.ravel(), np.array([b, b, w - 1 - b, h - 1 - b], np.float32), ok)
        else:
            ok = (st1.ravel() == 1) & (x1 >= b) & (y1 >= b) & (x1 <= w - 1 - b) & (y1 <= h - 1 - b)
        if self._mask is not None:
            ix = np.clip(np.rint(x1).astype(int), 0, w - 1)
            iy = np.clip(np.rint(y1).astype(int), 0, h - 1)
            ok &= np.where(ok, self._mask[iy, ix] > 0, False)
        # The backward pass only for the tracks the forward pass kept (LK tracks each point on its own, so the
        # survivors' results are the same as from one call with every track; ~1 % of the tracks are spared on the
        # benchmark landing, more where many are lost).
        cand = ok.nonzero()[0]
        fb = np.full(len(ok), np.inf, np.float32)
        if len(cand):
            start = self._px[cand]
            pb, st2, _ = cv2.calcOpticalFlowPyrLK(frame, self._prev, p1[cand].reshape(-1, 1, 2),
                                                  start.reshape(-1, 1, 2).copy(), winSize=win,
                                                  maxLevel=levels if cfg.fb_pyramid_levels is None
                                                  else cfg.fb_pyramid_levels, criteria=crit,
                                                  flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                                  minEigThreshold=cfg.min_eigen_threshold)
            d = pb.reshape(-1, 2) - start
            back = np.sqrt(np.add.reduce(d * d, axis=1))  # np.linalg.norm's arithmetic, without its checks
            fb[cand] = back
            ok[cand] = (st2.ravel() == 1) & (back < cfg.fb_threshold_px)
        keep = ok.nonzero()[0]
        prev = self._px[keep].astype(np.float64)
        ids = self._ids[keep]
        curr32 = p1[keep].astype(np.float32, copy=False)
        lost = len(ok) - len(keep)
        self._ids, self._px = ids, curr32
        return TrackStep(ids, prev, curr32.astype(np.float64), fb[keep].astype(np.float64),
                         keep.astype(np.int64, copy=False), lost, 0)

    def _detect(self, frame: NDArray[np.uint8]) -> int:
        """Top up each cell of a grid to its share of ``max_tracks``: the strongest corners of a frame can all
        sit on one high-contrast object (an obstacle), and the ground fit needs the ground to be the majority."""
        cfg = self.config
        if len(self._ids) >= cfg.max_tracks:
            return 0
        h, w = frame.shape
        mask = self._exclusion_mask(h, w)
        gx, gy = cfg.grid
        per_cell = max(1, cfg.max_tracks // (gx * gy))
        cell_of = (np.minimum(gy - 1, (self._px[:, 1] * gy / h).astype(int)) * gx
                   + np.minimum(gx - 1, (self._px[:, 0] * gx / w).astype(int)))
        counts = np.bincount(cell_of, minlength=gx * gy) if len(self._px) else np.zeros(gx * gy, int)
        found: list[NDArray[np.float32]] = []
        for cy in range(gy):
            y0, y1 = cy * h // gy, (cy + 1) * h // gy
            for cx in range(gx):
                want = per_cell - int(counts[cy * gx + cx])
                if want <= 0:
                    continue
                x0, x1 = cx * w // gx, (cx + 1) * w // gx
                sub_mask = mask[y0:y1, x0:x1]
                if not sub_mask.any():
                    continue
                sub = frame[y0:y1, x0:x1]
                corners, strength = cv2.goodFeaturesToTrackWithQuality(sub, want, cfg.quality_level,
                                                                       cfg.min_distance_px, sub_mask,
                                                                       blockSize=cfg.block_size_px)
                if corners is None:
                    continue
                pts = corners.reshape(-1, 2)
                # Shi–Tomasi's quality level is relative to the cell's strongest corner, so on a flat patch it
                # still returns noise; keep only corners whose absolute strength LK can track. (The strength
                # returned is the min-eigenvalue image's value at the corner, the one cornerMinEigenVal gives.)
                keep = strength.ravel() >= cfg.min_corner_eigen
                if keep.any():
                    found.append((pts[keep] + np.array([x0, y0], np.float32)).astype(np.float32))
        return self._add(found)

    def _exclusion_mask(self, h: int, w: int) -> NDArray[np.uint8]:
        """Where new corners may go: inside the border, off every live track. Built once per step and kept
        up to date by ``_add`` (the grid and each focus box share it; drawing ~100 discs costs ~0.1 ms)."""
        if self._step_mask is not None and self._step_mask.shape == (h, w):
            return self._step_mask
        cfg = self.config
        mask = np.zeros((h, w), np.uint8)
        b = int(np.ceil(cfg.border_px)) + cfg.window_px // 2
        mask[b:h - b, b:w - b] = 255
        if self._mask is not None:
            mask &= self._mask
        self._step_mask = mask
        for contour, half_width in self._avoid:
            cv2.polylines(mask, [contour], True, 0, 2 * half_width + 1)
        self._exclude(np.rint(self._px).astype(np.int64))  # rint rounds half to even, as round() does
        return mask

    def _box_mask(self, h: int, w: int, x0: int, y0: int, x1: int, y1: int) -> NDArray[np.uint8]:
        """The exclusion mask's window [y0:y1, x0:x1]: sliced from this step's mask when there is one, else
        drawn for the window alone (only the tracks near it), ~4× cheaper than the whole mask for a box."""
        if self._step_mask is not None and self._step_mask.shape == (h, w):
            return self._step_mask[y0:y1, x0:x1]
        cfg = self.config
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        b = math.ceil(cfg.border_px) + cfg.window_px // 2
        ya, yb, xa, xb = max(b, y0) - y0, min(h - b, y1) - y0, max(b, x0) - x0, min(w - b, x1) - x0
        if ya < yb and xa < xb:
            mask[ya:yb, xa:xb] = 255
        if self._mask is not None:
            mask &= self._mask[y0:y1, x0:x1]
        for contour, half_width in self._avoid:
            cv2.polylines(mask, [contour - np.array([x0, y0], np.int32)], True, 0, 2 * half_width + 1)
        r = max(1, round(cfg.min_distance_px))
        if self._rounded is None:  # the live tracks' pixels, rounded once per step (and extended by _add)
            self._rounded = np.rint(self._px).astype(np.int64)
        ip = self._rounded
        if kernels.ENABLED:  # one compiled loop (kernels.py)
            near = kernels.points_in_box(ip, x0 - r, y0 - r, x1 + r, y1 + r)
        else:
            # x0 − r <= x < x1 + r and the same for y in one comparison: seen unsigned, a negative offset is
            # beyond any bound.
            rel = (ip - (x0 - r, y0 - r)).view(np.uint64) < np.array((x1 - x0 + 2 * r, y1 - y0 + 2 * r), np.uint64)
            near = (rel[:, 0] & rel[:, 1]).nonzero()[0]
        for x, y in ip[near].tolist():
            cv2.circle(mask, (x - x0, y - y0), r, 0, -1)
        return mask

    def _exclude(self, rounded: IntArray) -> None:
        """Mark tracks at these (rounded) pixels on this step's detection mask, if it has one."""
        if self._step_mask is None:
            return
        r = max(1, round(self.config.min_distance_px))
        for x, y in rounded.tolist():
            cv2.circle(self._step_mask, (x, y), r, 0, -1)

    def _detect_in_box(self, frame: NDArray[np.uint8], x0: int, y0: int, x1: int, y1: int, n: int) -> int:
        cfg = self.config
        h, w = frame.shape
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if n <= 0 or x1 - x0 < 8 or y1 - y0 < 8:
            return 0
        mask = self._box_mask(h, w, x0, y0, x1, y1)
        sub = frame[y0:y1, x0:x1]
        corners, strength = cv2.goodFeaturesToTrackWithQuality(sub, n, cfg.quality_level, 0.75 * cfg.min_distance_px,
                                                               mask, blockSize=cfg.block_size_px)
        if corners is None:
            return 0
        pts = corners.reshape(-1, 2)
        keep = strength.ravel() >= cfg.min_corner_eigen  # as in _detect
        if not keep.any():
            return 0
        return self._add([(pts[keep] + np.array([x0, y0], np.float32)).astype(np.float32, copy=False)])

    def _add(self, found: list[NDArray[np.float32]]) -> int:
        new = (found[0] if len(found) == 1 else np.concatenate(found)) if found else np.zeros((0, 2), np.float32)
        n = len(new)
        if n == 0:
            return 0
        self._ids = np.concatenate([self._ids, np.arange(self._next_id, self._next_id + n, dtype=np.int64)])
        self._px = np.concatenate([self._px, new])
        self._next_id += n
        rounded = np.rint(new).astype(np.int64)
        if self._rounded is not None:
            self._rounded = np.concatenate([self._rounded, rounded])
        self._exclude(rounded)
        return n

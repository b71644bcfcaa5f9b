"""The estimator's shortcuts give what the plain computations they replace give, to the bit: the tracker's
backward pass run on the forward survivors only, corner strengths taken from goodFeaturesToTrackWithQuality,
the ground fit's scale from one sort, the rectified view through one two-channel map, the interpolated
unprojection by flat index; and the marker detector's whole-frame searches skipped after a vain window search
that held the whole board."""

from __future__ import annotations

import math

import cv2
import numpy as np

from offboard.camera_model import load_camera
from offboard.vision.ground import _scale, fast_median
from offboard.vision.target import MarkerDetector, target_config_for
from offboard.vision.tracker import Tracker, TrackerConfig


def _texture(seed: int = 0, shape: tuple[int, int] = (240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.normal(128.0, 40.0, shape).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 1.5), 0, 255).astype(np.uint8)


def _reference_track(prev: np.ndarray, frame: np.ndarray, px: np.ndarray, cfg: TrackerConfig
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The forward–backward check as two LK calls over every track: (kept indices, positions, fb errors)."""
    win = (cfg.window_px, cfg.window_px)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, cfg.lk_iterations, cfg.lk_epsilon_px)
    p0 = px.reshape(-1, 1, 2)
    p1, st1, _ = cv2.calcOpticalFlowPyrLK(prev, frame, p0, None, winSize=win, maxLevel=cfg.pyramid_levels,
                                          criteria=crit, minEigThreshold=cfg.min_eigen_threshold)
    pb, st2, _ = cv2.calcOpticalFlowPyrLK(frame, prev, p1, p0.copy(), winSize=win, maxLevel=cfg.pyramid_levels,
                                          criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                          minEigThreshold=cfg.min_eigen_threshold)
    p1 = p1.reshape(-1, 2)
    fb = np.linalg.norm(pb.reshape(-1, 2) - px, axis=1)
    h, w = frame.shape
    b = cfg.border_px
    ok = ((st1.ravel() == 1) & (st2.ravel() == 1) & (fb < cfg.fb_threshold_px) & (p1[:, 0] >= b) & (p1[:, 1] >= b)
          & (p1[:, 0] <= w - 1 - b) & (p1[:, 1] <= h - 1 - b))
    return np.flatnonzero(ok), p1[ok], fb[ok]


def test_that_the_backward_pass_on_the_survivors_keeps_what_two_full_passes_keep():
    img = _texture(3)
    # A shift, a patch blanked out (tracks there fail forward) and a border crossing (tracks leave the image).
    moved = cv2.warpAffine(img, np.float32([[1, 0, 7.3], [0, 1, -2.1]]), (320, 240), flags=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_CONSTANT)
    moved[60:140, 100:180] = 128
    tracker = Tracker(TrackerConfig())
    tracker.step(img)
    _, px = tracker.live
    keep, curr, fb = _reference_track(img, moved, px.astype(np.float32), tracker.config)
    assert 0 < len(keep) < len(px)  # some are lost, so the shortcut is exercised
    step = tracker.step(moved)
    assert np.array_equal(step.prev_index, keep)
    assert np.array_equal(step.curr_px, curr.astype(np.float64))
    assert np.array_equal(step.fb_error_px, fb.astype(np.float64))
    assert step.lost == len(px) - len(keep)


def test_that_goodfeatures_with_quality_gives_the_corners_and_their_min_eigenvalues():
    img = _texture(4)
    rng = np.random.default_rng(0)
    for _ in range(200):
        s = int(rng.integers(12, 60))
        x0, y0 = int(rng.integers(0, 320 - s)), int(rng.integers(0, 240 - s))
        sub = img[y0:y0 + s, x0:x0 + s]
        mask = (rng.random(sub.shape) > 0.2).astype(np.uint8) * 255
        n = int(rng.integers(1, 8))
        plain = cv2.goodFeaturesToTrack(sub, n, 0.01, 6.0, mask=mask, blockSize=3)
        corners, strength = cv2.goodFeaturesToTrackWithQuality(sub, n, 0.01, 6.0, mask, blockSize=3)
        eig = cv2.cornerMinEigenVal(sub, 3)
        assert np.array_equal(plain, corners)
        at = [eig[round(y), round(x)] for x, y in corners.reshape(-1, 2).tolist()]
        assert np.array_equal(np.array(at, np.float32), strength.ravel())


def _scale_by_partitions(e: np.ndarray, floor: float, cut_sigmas: float) -> float:
    s = max(floor, 1.4826 * fast_median(e))
    for _ in range(2):
        inside = e[e <= cut_sigmas * s]
        if len(inside) < 5:
            break
        s = max(floor, fast_median(inside) / 0.6405)
    return s


def test_that_the_scale_from_one_sort_is_the_scale_from_three_partitions():
    rng = np.random.default_rng(1)
    for n in (5, 6, 17, 40, 101, 120):
        for _ in range(200):
            e = np.abs(rng.normal(0.0, 1e-3, n))
            e[: n // 4] *= rng.uniform(1.0, 30.0)  # a minority of outliers
            if rng.random() < 0.2:
                e[rng.integers(0, n)] = e[rng.integers(0, n)]  # ties
            assert _scale(e, 3e-4, 2.5) == _scale_by_partitions(e, 3e-4, 2.5)


def test_that_one_two_channel_map_remaps_as_two_one_channel_maps():
    img = _texture(5)
    rng = np.random.default_rng(2)
    for _ in range(50):
        g = np.linspace(-80.0, 80.0, 17)
        gu, gv = np.meshgrid(g, g)
        a, sc, c = rng.uniform(0.0, 2 * math.pi), rng.uniform(0.2, 1.5), rng.uniform(40.0, 280.0, 2)
        maps = np.stack([c[0] + sc * (math.cos(a) * gu - math.sin(a) * gv),
                         c[1] + sc * (math.sin(a) * gu + math.cos(a) * gv)], axis=-1).astype(np.float32)
        full = cv2.resize(maps, (160, 160), interpolation=cv2.INTER_LINEAR)
        two = cv2.remap(img, full[..., 0], full[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        one = cv2.remap(img, full, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        assert np.array_equal(one, two)


def test_that_the_interpolated_unprojection_is_the_bilinear_blend_of_the_table():
    camera = load_camera("fisheye-320")
    table = camera.bearing_table()
    rng = np.random.default_rng(3)
    px = np.column_stack([rng.uniform(-2.0, 322.0, 500), rng.uniform(-2.0, 242.0, 500)])
    x = np.clip(px[:, 0], 0.0, camera.width_px - 1.000001)
    y = np.clip(px[:, 1], 0.0, camera.height_px - 1.000001)
    x0, y0 = x.astype(np.intp), y.astype(np.intp)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    b = ((table[y0, x0] * (1 - fx) + table[y0, x0 + 1] * fx) * (1 - fy)
         + (table[y0 + 1, x0] * (1 - fx) + table[y0 + 1, x0 + 1] * fx) * fy)
    expected = b / np.sqrt(np.einsum("ni,ni->n", b, b))[:, None]
    assert np.array_equal(camera.unproject_interpolated(px), expected)


def _searches(detector: MarkerDetector, frame: np.ndarray) -> list[tuple[bool, float]]:
    """(whole frame?, scale) of each search one detect() call makes."""
    calls: list[tuple[bool, float]] = []
    inner = detector._detect_in

    def spy(img, box, scale, window=False):  # type: ignore[no-untyped-def]
        calls.append((box == (0, 0, img.shape[1], img.shape[0]), scale))
        return inner(img, box, scale, window)

    detector._detect_in = spy  # type: ignore[method-assign]
    assert detector.detect(frame) is None
    return calls


def test_that_a_vain_window_search_around_the_whole_board_is_not_repeated_on_the_whole_frame():
    frame = _texture(6)  # no marker in it
    detector = MarkerDetector(target_config_for("board-4m"), load_camera("fisheye-320"))
    detector._last_box, detector._last_holds_pad, detector._last_side = (100, 60, 220, 180), True, 40.0
    # The window at full resolution, then twice it (the upsampled search is due): the whole frame at neither.
    assert _searches(detector, frame) == [(False, 1.0), (False, 2.0)]
    # The window held only a small marker of the board: the whole frame is still searched.
    detector._last_box, detector._last_holds_pad, detector._missed = (100, 60, 220, 180), False, 0
    assert _searches(detector, frame) == [(False, 1.0), (True, 1.0), (True, 2.0)]

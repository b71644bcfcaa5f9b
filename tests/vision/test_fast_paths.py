"""The estimator's shortcuts give what the plain computations they replace give, to the bit: the tracker's
backward pass run on the forward survivors only, corner strengths taken from goodFeaturesToTrackWithQuality,
the ground fit's scale from one sort, the rectified view through one two-channel map, the interpolated
unprojection by flat index; the marker detector's whole-frame searches skipped after a vain window search
that held the whole board; the compiled kernels (offboard/vision/kernels.py) against the numpy code they stand
in for, and the numpy code's in-place and fused steps against the expressions they were written as."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from offboard.camera_model import load_camera
from offboard.vision import kernels
from offboard.vision.ground import (
    GroundFit,
    GroundFitConfig,
    _max_abs_diff,
    _scale,
    depth_scale,
    fast_median,
    fit_ground_flow,
)
from offboard.vision.obstacles import ObstacleConfig, Prospector
from offboard.vision.target import MarkerDetector, target_config_for
from offboard.vision.tracker import Tracker, TrackerConfig
from sitl_mock.jit import jit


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


# -- the estimator's trimmed arithmetic and its compiled kernels (offboard/vision/kernels.py) --------------------

def _ground_scene(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Bearings (NED) of n tracks at two frames: most on the ground, some on a nearer object, a few near or
    above the horizon, with tracking noise."""
    p1 = rng.normal(size=(n, 3))
    p1[:, 2] = np.abs(p1[:, 2]) + rng.uniform(-0.3, 0.6, n)
    p1 /= np.linalg.norm(p1, axis=1, keepdims=True)
    depth = np.where(rng.random(n) < 0.2, rng.uniform(0.3, 0.8, n), 1.0)  # a fifth on something nearer
    pts = 5.0 * depth[:, None] * p1 / np.maximum(p1[:, 2], 0.05)[:, None]
    p2 = pts - rng.normal(0.0, 0.15, 3)
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    p2 += rng.normal(0.0, 3e-4, p2.shape)
    p2 /= np.linalg.norm(p2, axis=1, keepdims=True)
    return p1, p2


def _same_fit(a: GroundFit, b: GroundFit) -> bool:
    def same(x: np.ndarray | None, y: np.ndarray | None) -> bool:
        return (x is None and y is None) or (x is not None and y is not None and x.dtype == y.dtype
                                             and x.tobytes() == y.tobytes())
    return (a.valid == b.valid and a.reason == b.reason and a.n_inliers == b.n_inliers
            and np.array_equal(np.float64(a.scale_rad), np.float64(b.scale_rad), equal_nan=True)
            and all(same(x, y) for x, y in ((a.w_ned_1_s, b.w_ned_1_s), (a.u, b.u), (a.used, b.used),
                                            (a.inliers, b.inliers), (a.residual_rad, b.residual_rad))))


def _compiled() -> None:
    if not kernels.enable(jit):
        pytest.skip("numba not installed or OFLOW_JIT=0: only the numpy code runs")


def test_that_the_compiled_ground_fit_is_the_numpy_fit(monkeypatch: pytest.MonkeyPatch) -> None:
    _compiled()
    rng = np.random.default_rng(7)
    cfg = GroundFitConfig()
    fits = []
    for k in range(300):
        n = int(rng.integers(10, 160))
        p1, p2 = _ground_scene(rng, n)
        not_ground = rng.random(n) < 0.1 if k % 3 == 0 else None
        prior = rng.normal(0.0, 0.03, 3) if k % 2 else None
        fits.append((p1, p2, 0.033, cfg, not_ground, prior))
    compiled = [fit_ground_flow(*a) for a in fits]
    monkeypatch.setattr(kernels, "ENABLED", False)
    plain = [fit_ground_flow(*a) for a in fits]
    assert sum(f.valid for f in plain) > 100 and sum(not f.valid for f in plain) > 5  # both outcomes exercised
    assert all(_same_fit(a, b) for a, b in zip(compiled, plain, strict=True))


def test_that_the_compiled_camera_arithmetic_is_numpys(monkeypatch: pytest.MonkeyPatch) -> None:
    _compiled()
    camera = load_camera("fisheye-320")
    rng = np.random.default_rng(8)
    px = np.column_stack([rng.uniform(-3.0, 323.0, 600), rng.uniform(-3.0, 243.0, 600)])
    px[:4] = [[-0.0, 0.0], [0.0, -0.0], [319.0, 239.0], [-5.0, 300.0]]
    nan_px = px.copy()
    nan_px[5, 1] = np.nan
    dirs = rng.normal(size=(600, 3))
    dirs[:5] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1e-14, 0.0, 1.0], [1.0, 0.0, 0.0], [np.nan, 0.0, 1.0]]
    def outputs() -> tuple[np.ndarray, ...]:
        with np.errstate(invalid="ignore"):  # a NaN pixel (the numpy code's path either way)
            return (camera.unproject_interpolated(px), camera.unproject_interpolated(nan_px), *camera.project(dirs))

    got = outputs()
    monkeypatch.setattr(kernels, "ENABLED", False)
    want = outputs()
    for a, b in zip(got, want, strict=True):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()


def test_that_the_compiled_obstacle_candidates_are_the_numpy_mask() -> None:
    _compiled()
    rng = np.random.default_rng(9)
    for _ in range(100):
        n = int(rng.integers(1, 150))
        p1, p2 = _ground_scene(rng, n)
        p2[: n // 10] = p1[: n // 10]  # some do not move
        u = rng.normal(0.0, 0.05, 3)
        used, inliers = rng.random(n) < 0.9, rng.random(n) < 0.6
        c12 = np.einsum("ni,ni->n", p1, p2)
        want = (((depth_scale(p1, p2, u) < 0.85) & used & ~inliers) | (p2[:, 2] < -0.05)) & (
            1.0 - c12 * c12 >= 1.5e-3 ** 2)
        got = np.empty(n, bool)
        kernels.obstacle_candidates(p1, p2, c12, p1 @ u, p2 @ u, used, inliers, 0.85, 1.5e-3 ** 2, got)
        assert np.array_equal(got, want)


def _depth_scale_by_masks(p1: np.ndarray, p2: np.ndarray, u: np.ndarray) -> np.ndarray:
    pz = p1[:, 2]
    c12 = np.einsum("ni,ni->n", p1, p2)
    sin2 = 1.0 - c12 * c12
    num = pz * (p1 @ u - (p2 @ u) * c12)
    ok = (pz > 0.0) & (sin2 > 0.0)
    out = np.full(len(pz), np.nan)
    out[ok] = num[ok] / sin2[ok]
    return out


def test_that_the_trimmed_numpy_helpers_compute_what_they_replace() -> None:
    rng = np.random.default_rng(10)
    for _ in range(200):
        p1, p2 = _ground_scene(rng, int(rng.integers(1, 120)))
        u = rng.normal(0.0, 0.05, 3)
        want = _depth_scale_by_masks(p1, p2, u)
        assert depth_scale(p1, p2, u).tobytes() == want.tobytes()
        assert depth_scale(p1, p2, u, np.einsum("ni,ni->n", p1, p2)).tobytes() == want.tobytes()
    for a, b in ((rng.normal(size=3), rng.normal(size=3)), (np.array([np.nan, 1.0, 2.0]), np.zeros(3)),
                 (np.array([np.inf, 1.0, 2.0]), np.array([np.inf, 0.0, 0.0])), (np.zeros(3), -np.zeros(3))):
        with np.errstate(invalid="ignore"):  # inf − inf
            assert np.array_equal(_max_abs_diff(a, b), np.abs(a - b).max(), equal_nan=True)
        assert np.array_equal(_max_abs_diff(a, None), np.abs(a).max(), equal_nan=True)


def _project_fisheye_reference(camera, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """CameraModel.project (fisheye) as it was written before its in-place steps."""
    K = camera.K
    bx, by = b[:, 0], b[:, 1]
    r = np.hypot(bx, by)
    theta = np.arctan2(r, b[:, 2])
    ok = theta < math.pi - 1e-6
    k1, k2, k3, k4 = camera.distortion
    t2 = theta * theta
    theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    off_axis = r > 1e-12
    scale = np.where(off_axis, theta_d / np.where(off_axis, r, 1.0), 1.0)
    xd, yd = bx * scale, by * scale
    u = float(K[0, 0]) * xd + float(K[0, 1]) * yd + float(K[0, 2])
    v = float(K[1, 1]) * yd + float(K[1, 2])
    inside = ok & (u >= -0.5) & (v >= -0.5) & (u <= camera.width_px - 0.5) & (v <= camera.height_px - 0.5)
    return np.column_stack([u, v]), inside


def _unproject_scalar_reference(camera, pts: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The fisheye's per-point Newton inversion as it was written before its coefficients were hoisted."""
    fx, skew, cx, _, fy, cy = camera.camera_matrix[:6]
    k1, k2, k3, k4 = camera.distortion
    out = np.empty((len(pts), 3))
    for i, (u, v) in enumerate(pts.tolist()):
        y = (v - cy) / fy
        x = (u - cx - skew * y) / fx
        theta_d = math.hypot(x, y)
        theta = theta_d
        for _ in range(12):
            t2 = theta * theta
            f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
            df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
            theta = theta - f / df
            if abs(f) < 1e-13:
                break
        theta = min(max(theta, 0.0), math.pi)
        sc = math.sin(theta) / theta_d if theta_d > 1e-12 else 1.0
        out[i] = (x * sc, y * sc, math.cos(theta))
    return out


def test_that_the_fisheye_projection_and_scalar_unprojection_compute_what_they_replace(
        monkeypatch: pytest.MonkeyPatch) -> None:
    camera = load_camera("fisheye-320")
    rng = np.random.default_rng(11)
    dirs = rng.normal(size=(500, 3))
    dirs[:3] = [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1e-14, 0.0, 1.0]]
    want_px, want_in = _project_fisheye_reference(camera, dirs)
    for enabled in (True, False):
        monkeypatch.setattr(kernels, "ENABLED", enabled and kernels.enable(jit))
        px, inside = camera.project(dirs)
        assert px.tobytes() == want_px.tobytes() and np.array_equal(inside, want_in)
        for _ in range(100):
            pts = np.column_stack([rng.uniform(-20.0, 340.0, 8), rng.uniform(-20.0, 260.0, 8)])
            pts[0] = (camera.camera_matrix[2], camera.camera_matrix[5])  # the principal point
            pts[1, 1] = np.nan
            assert camera.unproject(pts).tobytes() == _unproject_scalar_reference(camera, pts).tobytes()


def _prospector_reference(pr: Prospector, live_px: np.ndarray, travel_cam: np.ndarray) -> list[int]:
    """The open tiles Prospector.boxes chooses from, by four comparisons per track as it was written."""
    tile, gx, gy = pr._tile, pr._gx, pr._gy
    ix = (live_px[:, 0] // tile).astype(np.int64)
    iy = (live_px[:, 1] // tile).astype(np.int64)
    inside = (ix >= 0) & (ix < gx) & (iy >= 0) & (iy < gy)
    counts = np.bincount(iy[inside] * gx + ix[inside], minlength=gx * gy)
    unit = travel_cam / math.sqrt(float(travel_cam.dot(travel_cam)))
    return np.flatnonzero((counts == 0) & (pr._centres @ unit >= pr._cos_cone)).tolist()


@pytest.mark.parametrize("compiled", [True, False])
def test_that_the_tile_and_box_membership_by_one_comparison_is_the_four_comparisons(
        compiled: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(kernels, "ENABLED", compiled and kernels.enable(jit))
    camera = load_camera("fisheye-320")
    rng = np.random.default_rng(12)
    cfg = ObstacleConfig(prospect_tiles=1000)  # every open tile in one call
    for _ in range(100):
        pr = Prospector(camera.bearing_table(), cfg)
        live = np.column_stack([rng.uniform(-40.0, 360.0, 80), rng.uniform(-40.0, 280.0, 80)])
        travel = np.array([rng.normal(0.0, 0.3), rng.normal(0.0, 0.3), 1.0])
        want = _prospector_reference(pr, live, travel)
        got = [(y // pr._tile) * pr._gx + x // pr._tile for x, y, *_ in pr.boxes(live, travel)]
        assert sorted(got) == want
    # The tracker's box mask: every live track within the disc radius of the box is drawn, no other.
    tracker = Tracker(TrackerConfig())
    img = _texture(13)
    tracker.step(img)
    _, px = tracker.live
    r = max(1, round(tracker.config.min_distance_px))
    for _ in range(50):
        x0, y0 = int(rng.integers(0, 300)), int(rng.integers(0, 220))
        x1, y1 = x0 + int(rng.integers(8, 60)), y0 + int(rng.integers(8, 60))
        tracker._step_mask, tracker._rounded = None, None
        got_mask = tracker._box_mask(240, 320, x0, y0, x1, y1).copy()
        ip = np.rint(px).astype(np.int64)
        near = (ip[:, 0] >= x0 - r) & (ip[:, 0] < x1 + r) & (ip[:, 1] >= y0 - r) & (ip[:, 1] < y1 + r)
        want_mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        b = math.ceil(tracker.config.border_px) + tracker.config.window_px // 2
        want_mask[max(b, y0) - y0:min(240 - b, y1) - y0, max(b, x0) - x0:min(320 - b, x1) - x0] = 255
        for x, y in ip[near].tolist():
            cv2.circle(want_mask, (x - x0, y - y0), r, 0, -1)
        assert np.array_equal(got_mask, want_mask)


def test_that_the_compiled_track_bounds_compare_in_float32_as_numpy_does() -> None:
    _compiled()
    rng = np.random.default_rng(14)
    for b, w, h in ((4.0, 320, 240), (0.7, 320, 240), (3.3, 64, 48)):
        p = np.column_stack([rng.uniform(-2.0, w + 2.0, 400), rng.uniform(-2.0, h + 2.0, 400)]).astype(np.float32)
        p[:4] = np.array([[b, b], [w - 1 - b, h - 1 - b], [0.7, 0.7], [np.nan, 5.0]], np.float32)
        st = (rng.random(400) < 0.9).astype(np.uint8)
        x, y = p[:, 0], p[:, 1]
        want = (st == 1) & (x >= b) & (y >= b) & (x <= w - 1 - b) & (y <= h - 1 - b)
        got = np.empty(400, bool)
        kernels.in_bounds_f32(p, st, np.array([b, b, w - 1 - b, h - 1 - b], np.float32), got)
        assert np.array_equal(got, want)

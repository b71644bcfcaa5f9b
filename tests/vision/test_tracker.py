"""The tracker's own contract on synthetic images: pyramidal LK follows a shifted texture, and detection keeps
out of the bands it is told to avoid (an obstacle's limb)."""

from __future__ import annotations

import cv2
import numpy as np

from offboard.vision.tracker import Tracker, TrackerConfig


def _texture(seed: int = 0, shape: tuple[int, int] = (240, 320)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    noise = rng.normal(128.0, 40.0, shape).astype(np.float32)
    return np.clip(cv2.GaussianBlur(noise, (0, 0), 1.5), 0, 255).astype(np.uint8)


def test_that_a_shifted_texture_is_followed_with_and_without_a_prediction():
    img = _texture()
    shift = np.float32([[1, 0, 2.4], [0, 1, -1.3]])  # x right 2.4 px, y up 1.3 px
    moved = cv2.warpAffine(img, shift, (320, 240), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    for predicted in (False, True):  # one pyramid level when predicted: the guess must then be near
        tracker = Tracker(TrackerConfig())
        tracker.step(img)
        _, px = tracker.live
        guess = px + np.array([2.0, -1.0]) if predicted else None
        step = tracker.step(moved, guess)
        assert len(step.ids) > 0.8 * len(px)
        assert np.median(np.linalg.norm(step.curr_px - step.prev_px - [2.4, -1.3], axis=1)) < 0.05


def test_that_no_corner_is_started_in_an_avoided_band():
    img = _texture(1)
    contour = np.array([[160 + 50 * np.cos(a), 120 + 50 * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 24,
                                                                                          endpoint=False)])
    tracker = Tracker(TrackerConfig(max_tracks=400, redetect_below=400, min_distance_px=4.0))
    tracker.step(img, avoid=((np.rint(contour).astype(np.int32), 8),))
    _, px = tracker.live
    r = np.linalg.norm(px - [160.0, 120.0], axis=1)
    assert len(px) > 100
    assert not np.any(np.abs(r - 50.0) < 7.0)  # the band (half width 8 px; the 24-gon's chords cut 1 px in)
    assert np.any(r < 40.0) and np.any(r > 60.0)  # inside and outside still get corners

"""The client's camera input: loss-tolerant reassembly, UDP over loopback, VideoCapture files, URLs."""

from __future__ import annotations

import asyncio
import socket

import cv2
import numpy as np
import pytest

from offboard import camera_io
from offboard.camera_io import CameraSourceError, FrameAssembler, open_frame_source
from tests.test_camera_contract import _frame, _hand_datagrams


def test_that_a_lost_chunk_skips_that_frame_and_the_next_one_arrives():
    asm = FrameAssembler()
    a, b = _hand_datagrams(_frame(), 1, 10), _hand_datagrams(_frame(), 2, 20)
    for g in a[:4] + a[5:]:
        assert asm.feed_datagram(g, 0.0) is None
    got = [asm.feed_datagram(g, 0.01) for g in b]
    assert got[-1] is not None and got[-1].frame_id == 2
    assert asm.stats.frames_completed == 1 and asm.stats.frames_dropped == 1  # frame 1 dropped when 2 completed


def test_that_a_late_chunk_of_an_older_frame_is_ignored():
    asm = FrameAssembler()
    a, b = _hand_datagrams(_frame(), 1, 10), _hand_datagrams(_frame(), 2, 20)
    for g in b:
        asm.feed_datagram(g, 0.0)
    assert all(asm.feed_datagram(g, 0.0) is None for g in a)  # arrives after a newer frame: never delivered


def test_that_duplicated_datagrams_deliver_a_frame_once():
    asm = FrameAssembler()
    grams = _hand_datagrams(_frame(), 3, 0)
    out = [asm.feed_datagram(g, 0.0) for g in grams + grams]
    assert sum(f is not None for f in out) == 1


def test_that_an_incomplete_frame_times_out():
    asm = FrameAssembler(timeout_s=0.1)
    grams = _hand_datagrams(_frame(), 1, 0)
    for g in grams[:-1]:
        asm.feed_datagram(g, 0.0)
    asm.expire(0.2)
    assert asm.stats.frames_dropped == 1
    assert asm.feed_datagram(grams[-1], 0.25) is None  # its last chunk alone no longer makes a frame


def test_that_frame_ids_wrap():
    asm = FrameAssembler()
    for fid in (2**32 - 1, 0, 1):
        out = [asm.feed_datagram(g, 0.0) for g in _hand_datagrams(_frame(64, 48), fid, fid)]
        assert out[-1] is not None and out[-1].frame_id == fid


def test_that_chunks_disagreeing_with_their_frame_are_rejected():
    asm = FrameAssembler()
    grams = _hand_datagrams(_frame(), 1, 10)
    other = _hand_datagrams(_frame(), 1, 11)  # same id, another timestamp
    asm.feed_datagram(grams[0], 0.0)
    assert asm.feed_datagram(other[1], 0.0) is None
    assert asm.stats.bad_datagrams == 1


@pytest.mark.integration
def test_that_the_udp_source_receives_frames_over_loopback():
    async def run() -> None:
        src = open_frame_source("udp://127.0.0.1:0")
        await src.start()
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            assert isinstance(src, camera_io.UdpFrameSource)
            img = _frame()
            tx.sendto(b"garbage", ("127.0.0.1", src.local_port))
            for g in _hand_datagrams(img, 5, 777):
                tx.sendto(g, ("127.0.0.1", src.local_port))
            f = await src.read(timeout_s=2.0)
            assert f is not None and f.frame_id == 5 and f.timestamp_us == 777 and np.array_equal(f.pixels, img)
            assert src.stats.bad_datagrams == 1
            assert await src.read(timeout_s=0.05) is None  # nothing more: a bounded wait, not a hang
        finally:
            tx.close()
            src.close()

    asyncio.run(asyncio.wait_for(run(), 10.0))


def test_that_a_video_file_is_read_through_video_capture(tmp_path):
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (64, 48))
    if not writer.isOpened():
        pytest.skip("no MJPG writer in this OpenCV build")
    for k in range(3):
        writer.write(np.full((48, 64, 3), 40 * k + 20, np.uint8))
    writer.release()

    async def run() -> list[camera_io.Frame]:
        src = open_frame_source(f"cv:{path}")
        await src.start()
        try:
            frames = []
            while (f := await src.read(timeout_s=5.0)) is not None:
                frames.append(f)
            return frames
        finally:
            src.close()

    frames = asyncio.run(asyncio.wait_for(run(), 20.0))
    assert [f.frame_id for f in frames] == [0, 1, 2]
    assert frames[0].pixels.shape == (48, 64) and frames[0].pixels.dtype == np.uint8
    assert abs(int(frames[2].pixels.mean()) - 100) <= 3


def test_that_bad_urls_and_unopenable_sources_raise_camera_source_error(tmp_path):
    for url in ("http://x", "udp://nohost", "udp://1.2.3.4:99999", "cv:"):
        with pytest.raises(CameraSourceError):
            open_frame_source(url)
    src = open_frame_source(f"cv:{tmp_path / 'missing.avi'}")
    with pytest.raises(CameraSourceError, match="cannot open"):
        asyncio.run(src.start())

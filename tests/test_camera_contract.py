"""The camera datagram format (version 1) pinned on both sides: bytes built by hand from the contract's table
are decoded by the client's receiver, and the mock's encoder produces exactly those bytes. Neither package
imports the other; only this test sees both."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from offboard import camera_io

# The contract's table, written out field by field (offset, little-endian type) — not taken from either side.
_TABLE = [(0, "4s"), (4, "H"), (6, "H"), (8, "I"), (12, "Q"), (20, "H"), (22, "H"), (24, "H"), (26, "H"), (28, "B"),
          (29, "3x"), (32, "I")]


def _header(frame_id: int, ts_us: int, w: int, h: int, index: int, count: int, offset: int,
            magic: bytes = b"OFCM", version: int = 1, header_size: int = 36, fmt: int = 1) -> bytes:
    buf = bytearray(36)
    values = [magic, version, header_size, frame_id, ts_us, w, h, index, count, fmt, None, offset]
    for (off, kind), v in zip(_TABLE, values, strict=True):
        if v is not None:
            struct.pack_into("<" + kind, buf, off, v)
    return bytes(buf)


def _frame(w: int = 320, h: int = 240) -> np.ndarray:
    return (np.arange(w * h, dtype=np.uint32) * 2654435761 % 251).astype(np.uint8).reshape(h, w)


def _hand_datagrams(img: np.ndarray, frame_id: int, ts_us: int) -> list[bytes]:
    h, w = img.shape
    buf = img.tobytes()
    count = -(-len(buf) // 8192)
    return [_header(frame_id, ts_us, w, h, i, count, i * 8192) + buf[i * 8192:(i + 1) * 8192] for i in range(count)]


def test_that_the_receiver_decodes_hand_built_datagrams():
    img = _frame()
    grams = _hand_datagrams(img, 7, 123_456_789_012)
    assert len(grams) == 10 and len(grams[0]) == 36 + 8192 and len(grams[-1]) == 36 + 76800 - 9 * 8192
    asm = camera_io.FrameAssembler()
    frames = [asm.feed_datagram(g, 0.0) for g in grams]
    assert frames[:-1] == [None] * 9
    f = frames[-1]
    assert f is not None and f.frame_id == 7 and f.timestamp_us == 123_456_789_012
    assert np.array_equal(f.pixels, img)
    c = camera_io.parse_datagram(grams[3])
    assert (c.chunk_index, c.chunk_count, c.payload_offset, c.width, c.height) == (3, 10, 3 * 8192, 320, 240)


def test_that_the_client_header_struct_is_the_table():
    assert camera_io.HEADER.format == "<4sHHIQHHHHB3xI" and camera_io.HEADER.size == 36


def test_that_the_mock_encoder_writes_the_hand_built_bytes():
    stream = pytest.importorskip("sitl_mock.camera_stream")
    img = _frame()
    assert stream.encode_frame(img, 7, 123_456_789_012) == _hand_datagrams(img, 7, 123_456_789_012)
    # Frame ids wrap at 2^32 on the wire.
    assert stream.encode_frame(img, 2**32 + 5, 1)[0][8:12] == struct.pack("<I", 5)


def test_that_the_mock_encoder_output_reassembles_in_the_client_in_any_order():
    stream = pytest.importorskip("sitl_mock.camera_stream")
    img = _frame(160, 120)
    grams = stream.encode_frame(img, 41, 99)
    asm = camera_io.FrameAssembler()
    out = [asm.feed_datagram(g, 0.0) for g in reversed(grams)]
    assert out[-1] is not None and np.array_equal(out[-1].pixels, img) and out[-1].timestamp_us == 99


@pytest.mark.parametrize(
    ("patch", "reason"),
    [
        ({"magic": b"OFCX"}, "magic"),
        ({"version": 2}, "version"),
        ({"header_size": 40}, "header_size"),
        ({"fmt": 3}, "pixel_format"),
        ({"w": 0}, "frame size"),
        ({"index": 10, "count": 10}, "chunk_index"),
        ({"offset": 76800 - 100}, "payload_offset"),
    ],
)
def test_that_a_malformed_datagram_is_counted_never_raised(patch, reason):
    args = dict(frame_id=1, ts_us=5, w=320, h=240, index=0, count=10, offset=0)
    args.update(patch)
    gram = _header(**args) + bytes(8192)
    with pytest.raises(camera_io.DatagramError, match=reason):
        camera_io.parse_datagram(gram)
    asm = camera_io.FrameAssembler()
    assert asm.feed_datagram(gram, 0.0) is None
    assert asm.stats.bad_datagrams == 1


def test_that_truncated_and_empty_datagrams_are_counted():
    asm = camera_io.FrameAssembler()
    for g in (b"", b"OFCM", _header(1, 0, 320, 240, 0, 10, 0), _header(1, 0, 320, 240, 0, 10, 0) + bytes(9000)):
        assert asm.feed_datagram(g, 0.0) is None
    assert asm.stats.bad_datagrams == 4

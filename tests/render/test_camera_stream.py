"""The camera frame datagrams (version 1) and the streamer, against a decoder written here from the table."""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest

from sitl_mock.camera_model import load_camera
from sitl_mock.camera_stream import (
    MAX_PAYLOAD_BYTES,
    CameraStreamer,
    FrameSchedule,
    encode_frame,
    parse_host_port,
    streamer_for_scenario,
)
from sitl_mock.render import Renderer, Scene
from sitl_mock.scenario import load_scenario
from tests.render.helpers import state_at

RECV_TIMEOUT_S = 2.0


def decode(datagram: bytes) -> dict:
    """The contract's table, field by field (offsets, not the encoder's struct)."""
    assert datagram[0:4] == b"OFCM"
    (version,) = struct.unpack_from("<H", datagram, 4)
    (header_size,) = struct.unpack_from("<H", datagram, 6)
    (frame_id,) = struct.unpack_from("<I", datagram, 8)
    (timestamp_us,) = struct.unpack_from("<Q", datagram, 12)
    width, height, chunk_index, chunk_count = struct.unpack_from("<HHHH", datagram, 20)
    pixel_format = datagram[28]
    assert datagram[29:32] == b"\x00\x00\x00"
    (payload_offset,) = struct.unpack_from("<I", datagram, 32)
    return dict(
        version=version,
        header_size=header_size,
        frame_id=frame_id,
        timestamp_us=timestamp_us,
        width=width,
        height=height,
        chunk_index=chunk_index,
        chunk_count=chunk_count,
        pixel_format=pixel_format,
        payload_offset=payload_offset,
        payload=datagram[header_size:],
    )


def assemble(datagrams):
    heads = [decode(d) for d in datagrams]
    w, h = heads[0]["width"], heads[0]["height"]
    buf = bytearray(w * h)
    for d in heads:
        buf[d["payload_offset"] : d["payload_offset"] + len(d["payload"])] = d["payload"]
    return np.frombuffer(bytes(buf), np.uint8).reshape(h, w), heads


def test_that_a_frame_round_trips_through_its_datagrams():
    frame = np.random.default_rng(0).integers(0, 256, (240, 320), dtype=np.uint8)
    datagrams = encode_frame(frame, 41, 123_456_789_012)
    assert len(datagrams) == 10  # 76800 bytes in chunks of 8192
    assert all(len(d) <= 36 + MAX_PAYLOAD_BYTES for d in datagrams)
    out, heads = assemble(datagrams)
    np.testing.assert_array_equal(out, frame)
    for i, d in enumerate(heads):
        assert (d["version"], d["header_size"], d["pixel_format"]) == (1, 36, 1)
        assert (d["frame_id"], d["timestamp_us"], d["width"], d["height"]) == (41, 123_456_789_012, 320, 240)
        assert (d["chunk_index"], d["chunk_count"], d["payload_offset"]) == (i, 10, i * 8192)
    assert len(heads[-1]["payload"]) == 76800 - 9 * 8192


def test_that_the_first_bytes_are_pinned():
    dg = encode_frame(np.full((2, 3), 7, np.uint8), 1, 2)
    assert dg == [
        b"OFCM\x01\x00\x24\x00\x01\x00\x00\x00\x02" + b"\x00" * 7 + b"\x03\x00\x02\x00\x00\x00\x01\x00"
        b"\x01\x00\x00\x00\x00\x00\x00\x00" + b"\x07" * 6
    ]


def test_that_frame_ids_wrap_and_small_chunks_split_odd_sizes():
    frame = np.arange(7 * 5, dtype=np.uint8).reshape(5, 7)
    datagrams = encode_frame(frame, 2**32 + 5, 0, max_payload_bytes=4)
    out, heads = assemble(datagrams)
    np.testing.assert_array_equal(out, frame)
    assert {d["frame_id"] for d in heads} == {5} and heads[-1]["chunk_count"] == 9


@pytest.mark.parametrize(
    ("frame", "kwargs"),
    [
        (np.zeros((4, 4), np.float32), {}),
        (np.zeros((4, 4, 3), np.uint8), {}),
        (np.zeros((0, 4), np.uint8), {}),
        (np.zeros((4, 4), np.uint8), {"timestamp_us": -1}),
        (np.zeros((4, 4), np.uint8), {"max_payload_bytes": 9000}),
    ],
)
def test_that_unencodable_frames_are_refused(frame, kwargs):
    args = {"frame_id": 0, "timestamp_us": 0, **kwargs}
    with pytest.raises(ValueError):
        encode_frame(frame, **args)


def test_that_the_schedule_keeps_the_rate_on_the_mock_clock_without_drift():
    sched = FrameSchedule(30.0)
    ticks_us = range(0, 10_000_000, 4000)  # 250 Hz physics ticks for 10 s
    due = [t for t in ticks_us if sched.due(t)]
    assert len(due) == 300
    assert max(np.diff(due)) <= 36_000 and min(np.diff(due)) >= 32_000
    # Sparse ticks (a stalled loop): one frame per tick, missed slots skipped, no burst afterwards.
    sched = FrameSchedule(30.0)
    assert sched.due(0) and sched.due(500_000) and not sched.due(510_000) and sched.due(534_000)
    with pytest.raises(ValueError):
        FrameSchedule(0.0)


def test_that_the_streamer_sends_rendered_frames_over_loopback():
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(RECV_TIMEOUT_S)
    renderer = Renderer(load_camera("pinhole-320"), Scene((0.0, 0.0, 0.0)))
    streamer = CameraStreamer(renderer.render, receiver.getsockname(), frame_rate_hz=30.0)
    try:
        state = state_at((0.0, 0.0, -3.0))
        got = []
        for t_us in range(0, 100_000, 4000):  # 0.1 s of ticks: frames at 0, 33.3 and 66.7 ms
            before = streamer.stats.datagrams_sent
            streamer(state, 1_000_000 + t_us)
            # Read each frame as it goes out: a socket's default receive buffer holds only a few frames.
            got += [receiver.recv(65536) for _ in range(streamer.stats.datagrams_sent - before)]
        assert streamer.stats.frames_sent == 3 and streamer.stats.datagrams_sent == 30
        frames = {}
        for d in got:
            frames.setdefault(decode(d)["frame_id"], []).append(d)
        assert sorted(frames) == [0, 1, 2]
        image, _ = assemble(frames[0])
        np.testing.assert_array_equal(image, renderer.render(state))
        assert [decode(frames[k][0])["timestamp_us"] for k in (0, 1, 2)] == [1_000_000, 1_036_000, 1_068_000]
    finally:
        streamer.close()
        receiver.close()


def test_that_a_failing_socket_drops_the_frame_and_never_raises():
    class Refusing:
        def setblocking(self, flag):
            pass

        def sendto(self, data, addr):
            raise ConnectionRefusedError(111, "Connection refused")

        def close(self):
            pass

    streamer = CameraStreamer(lambda s: np.zeros((240, 320), np.uint8), ("127.0.0.1", 9), sock=Refusing())
    streamer(state_at((0.0, 0.0, -3.0)), 0)
    assert streamer.stats.frames_dropped == 1 and streamer.stats.frames_sent == 0


def test_that_host_port_is_parsed_strictly():
    assert parse_host_port("127.0.0.1:5600") == ("127.0.0.1", 5600)
    for bad in ("5600", ":5600", "host:", "host:0", "host:x", "host:70000"):
        with pytest.raises(ValueError):
            parse_host_port(bad)


def wait_for(predicate, timeout_s=RECV_TIMEOUT_S):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.002)


def test_that_the_threaded_streamer_renders_off_the_tick_and_stops_on_close(tmp_path):
    scenario_file = tmp_path / "s.yaml"
    scenario_file.write_text(
        "name: cam\nvehicle: {position_ned_m: [0.0, 0.0, -4.0]}\ntarget: {position_ned_m: [0.0, 0.0, 0.0]}\n"
        "camera: {file: fisheye-320, frame_rate_hz: 10, render: {noise_sigma_dn: 1.0}}\n"
    )
    scenario = load_scenario(scenario_file)
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.settimeout(RECV_TIMEOUT_S)
    streamer = streamer_for_scenario(scenario, receiver.getsockname(), threaded=True)
    try:
        assert streamer.schedule.frame_rate_hz == 10.0
        state = state_at((0.0, 0.0, -4.0))
        streamer(state, 0)  # due: handed to the worker
        streamer(state, 50_000)  # not due at 10 Hz
        datagrams = [receiver.recv(65536) for _ in range(10)]
        wait_for(lambda: streamer.stats.frames_sent == 1)
        image, heads = assemble(datagrams)
        assert heads[0]["frame_id"] == 0 and heads[0]["timestamp_us"] == 0
        assert image.shape == (240, 320) and image.std() > 5.0
    finally:
        streamer.close()
        receiver.close()
    assert threading.active_count() == 1 or all(t.name != "camera-stream" for t in threading.enumerate())


@pytest.mark.integration
def test_that_the_mock_runtime_streams_stamped_frames_at_the_camera_rate(tmp_path):
    """The streamer as the runtime's tick observer: frames on the boot clock, at the rate, over loopback."""
    import asyncio

    from sitl_mock.runtime import MockRuntime

    scenario_file = tmp_path / "s.yaml"
    scenario_file.write_text(
        "name: cam\nvehicle: {position_ned_m: [0.0, 0.0, -6.0]}\ntarget: {position_ned_m: [0.0, 0.0, 0.0]}\n"
        "camera: {file: pinhole-320, frame_rate_hz: 20}\n"
    )
    scenario = load_scenario(scenario_file)
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.setblocking(False)
    got: list[bytes] = []

    def drain() -> None:
        while True:
            try:
                got.append(receiver.recv(65536))
            except BlockingIOError:
                return

    async def run() -> None:
        streamer = streamer_for_scenario(scenario, receiver.getsockname(), threaded=True)
        try:
            async with MockRuntime(scenario, links=["udpin://127.0.0.1:0"], spawn="air", speed=1.0) as mock:
                mock.add_tick_observer(streamer)
                deadline = time.monotonic() + 5.0
                while streamer.stats.frames_sent < 8 and time.monotonic() < deadline:
                    await asyncio.sleep(0.005)
                    drain()
                # The last frames' datagrams may still be in the socket when the eighth is counted as sent (a
                # loaded machine got 4 complete frames of 8 here): read what arrives in a bounded moment more.
                end = time.monotonic() + 0.3
                while time.monotonic() < end:
                    await asyncio.sleep(0.01)
                    drain()
        finally:
            streamer.close()

    try:
        asyncio.run(asyncio.wait_for(run(), timeout=20.0))
    finally:
        receiver.close()
    frames: dict[int, list[bytes]] = {}
    for d in got:
        frames.setdefault(decode(d)["frame_id"], []).append(d)
    complete = sorted(k for k, v in frames.items() if len(v) == decode(v[0])["chunk_count"])
    assert len(complete) >= 5
    stamps = [decode(frames[k][0])["timestamp_us"] for k in complete]
    gaps = np.diff(stamps) / np.diff(complete)  # per frame id step, so skipped frames do not count twice
    assert np.all(np.abs(gaps - 50_000) <= 4_000)  # 20 Hz on the boot clock, to one 4 ms physics tick
    image, _ = assemble(frames[complete[-1]])
    assert image.shape == (240, 320) and image.std() > 5.0

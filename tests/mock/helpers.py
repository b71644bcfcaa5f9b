"""Shared helpers for the mock's tests: a pure-core flight harness and a pymavlink-codec UDP client."""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2

from sitl_mock.autopilot import Autopilot
from sitl_mock.autopilot_types import AutopilotConfig, CommandRequest
from sitl_mock.cli import default_scenario
from sitl_mock.geodesy import GeoOrigin
from sitl_mock.px4_enums import MavResult
from sitl_mock.px4_params import ParamStore
from sitl_mock.scenario import load_vehicle_params
from sitl_mock.vehicle import VehicleState, initial_state, step

NAN = math.nan
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
TICK_US = 4000
RCVBUF_BYTES = 4 << 20


def cmd(command: int, *params: float, frame: int | None = None) -> CommandRequest:
    """A CommandRequest with params padded by NaN to seven."""
    p = tuple(float(x) for x in params) + (NAN,) * (7 - len(params))
    return CommandRequest(command, p, frame)  # type: ignore[arg-type]


@dataclass
class Flight:
    """The pure autopilot flying the pure vehicle model in lockstep (no sockets, no clocks)."""

    ap: Autopilot
    state: VehicleState
    time_us: int = 0
    events: list[Any] = field(default_factory=list)
    touchdowns: int = 0

    def run(self, seconds: float, each: Callable[[Flight], None] | None = None) -> None:
        vp = self.ap.config.vehicle
        for _ in range(round(seconds * 1e6 / TICK_US)):
            self.time_us += TICK_US
            if each is not None:
                each(self)
            command = self.ap.update(self.state, self.time_us, TICK_US * 1e-6)
            self.state, ev = step(vp, self.state, command, TICK_US * 1e-6)
            self.touchdowns += ev is not None
            self.events.extend(self.ap.take_events())

    def run_until(self, predicate: Callable[[Flight], bool], max_s: float,
                  each: Callable[[Flight], None] | None = None) -> float:
        """Run until predicate; return the mock time (s) it took; AssertionError after max_s."""
        start = self.time_us
        while not predicate(self):
            assert self.time_us - start < max_s * 1e6, f"not reached within {max_s} s"
            self.run(TICK_US * 1e-6, each)
        return (self.time_us - start) / 1e6

    def command(self, c: CommandRequest) -> MavResult:
        r = self.ap.handle_command(c, self.time_us)
        self.events.extend(self.ap.take_events())
        return r


def make_flight(air: bool = False, height_m: float = 10.0, **params: float) -> Flight:
    vp = load_vehicle_params()
    pos = (0.0, 0.0, -height_m) if air else (0.0, 0.0, -vp.gear_height_m)
    st = initial_state(vp, pos)
    home = (0.0, 0.0, -vp.gear_height_m)  # the camera's resting point, as MockRuntime takes it
    ap = Autopilot(AutopilotConfig(vp, ORIGIN, home), ParamStore(params), st, armed=air)
    return Flight(ap, st)


class PymavlinkClient(asyncio.DatagramProtocol):
    """A plain MAVLink client over UDP: pymavlink's codec as a ground station (255/190), no MAVSDK."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.mav = mavlink2.MAVLink(None, sysid, compid)
        self.received: list[Any] = []
        # The same messages by type: PX4's stream set is ~400 messages/s, and scanning all of them on every
        # poll of wait_for would stall the event loop the mock runs in.
        self.by_type: dict[str, list[tuple[float, Any]]] = {}
        self.transport: asyncio.DatagramTransport | None = None
        self.addr: tuple[str, int] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        parser = mavlink2.MAVLink(None, 0, 0)
        parser.robust_parsing = True
        for m in parser.parse_buffer(data) or []:
            if not isinstance(m, mavlink2.MAVLink_bad_data):
                item = (time.monotonic(), m)
                self.received.append(item)
                self.by_type.setdefault(m.get_type(), []).append(item)

    def send(self, msg: Any) -> None:
        assert self.transport is not None and self.addr is not None
        self.transport.sendto(msg.pack(self.mav), self.addr)
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        assert self.transport is not None and self.addr is not None
        self.transport.sendto(data, self.addr)

    def of_type(self, name: str) -> list[Any]:
        return [m for _, m in self.by_type.get(name, [])]

    async def wait_for(self, name: str, predicate: Callable[[Any], bool] = lambda m: True,
                       timeout_s: float = 3.0, after: float = 0.0) -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, m in self.by_type.get(name, []):
                if t >= after and predicate(m):
                    return m
            await asyncio.sleep(0.01)
        raise TimeoutError(f"no {name} matching within {timeout_s} s")

    async def command_long(self, command: int, *params: float, target: tuple[int, int] = (1, 1),
                           timeout_s: float = 5.0) -> Any:
        p = list(params) + [NAN] * (7 - len(params))
        t0 = time.monotonic()
        self.send(self.mav.command_long_encode(target[0], target[1], command, 0, *p))
        return await self.wait_for("COMMAND_ACK", lambda m: m.command == command, timeout_s, after=t0)


async def open_client(port: int) -> PymavlinkClient:
    loop = asyncio.get_running_loop()
    transport, proto = await loop.create_datagram_endpoint(PymavlinkClient, local_addr=("127.0.0.1", 0))
    # A large receive buffer: the mock shares this event loop and, catching up after a stall on a loaded
    # machine, sends hundreds of datagrams before the client reads one; the default buffer would drop some.
    sock = transport.get_extra_info("socket")
    with contextlib.suppress(OSError):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
    proto.addr = ("127.0.0.1", port)
    return proto


__all__ = ["NAN", "ORIGIN", "Flight", "PymavlinkClient", "cmd", "default_scenario", "make_flight", "open_client"]

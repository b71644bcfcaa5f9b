"""The mock's MAVLink edge: pymavlink's generated codec (the only module that imports it) and UDP links.

``Codec`` turns datagrams into the project's own message types (``Inbound``) and ``OutMsg`` values into
MAVLink 2 frames from system 1, component 1. Like PX4's mavlink_receiver it applies COMMAND_INT's wire
conventions here, so the autopilot sees one form for COMMAND_LONG and COMMAND_INT: x/y become degrees
(global frames) or metres (others), x = y = INT32_MAX becomes NaN ("not set"), and x = y = 0x7ff80000 (a
NaN sent as an integer) or a COMMAND_LONG with INT32_MAX in params 5 and 6 is flagged in
``InCommand.wire_error`` for the shell to answer DENIED. It never raises on input: bad CRCs, truncated frames, junk
bytes, unknown message ids and messages whose fields pymavlink cannot unpack are counted in
``DecodeStats`` and dropped. Mission-protocol messages arrive as ``InMission`` (MISSION_ITEM(_INT) already
turned into a ``mission.MissionItem``), FILE_TRANSFER_PROTOCOL as ``InFtp``; STATUSTEXT goes out in PX4's
50-byte chunks (``statustext_frames``). Each datagram is parsed with a fresh parser state, so a truncated frame
cannot swallow the start of the next datagram. ``decode_telemetry`` is the other direction's decoder, for the
camera side-car that listens to an autopilot (PX4 SITL or the mock): it returns ``sitl_mock.truth``'s types.

``UdpLink`` is an asyncio ``DatagramProtocol``: no ``mavutil``, no polling, no threads. A link either sends
to a fixed address (``udpout://host:port``, like PX4 SITL towards 14540/14550) and hears the replies on the
same socket, or binds (``udpin://host:port``, port 0 = chosen by the OS) and answers every peer that has
spoken to it within ``PEER_TIMEOUT_S``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink loads: MAVLink 2 framing and field set

from pymavlink.dialects.v20 import common as mavlink2

from sitl_mock.autopilot_types import CommandRequest
from sitl_mock.mission import MissionItem, as_item
from sitl_mock.setpoints import AttitudeTarget, PositionTarget
from sitl_mock.telemetry import OutMsg
from sitl_mock.truth import (
    AttitudeQuaternion,
    AutopilotHeartbeat,
    BootTime,
    CommandAck,
    HilStateQuaternion,
    HomePosition,
    LocalPositionNed,
    OtherTelemetry,
    ParamValue,
    Telemetry,
)

log = logging.getLogger(__name__)

PEER_TIMEOUT_S = 10.0  # wall seconds after which a silent udpin peer stops getting telemetry
SYSTEM_ID = 1
COMPONENT_ID = 1
_STATUSTEXT_MAX = 50  # bytes of text in one STATUSTEXT
STATUSTEXT_TEXT_MAX = 126  # PX4's mavlink_log text is char[127]: longer texts are cut there

# COMMAND_INT x/y conventions PX4's mavlink_receiver applies before anything else:
INT32_MAX = 2**31 - 1  # x = y = INT32_MAX: "no position given" (PX4 turns both into NaN)
NAN_BITS_AS_INT = 0x7FF80000  # x = y = this: a NaN that a sender wrote as an integer; PX4 answers DENIED
# MAV_FRAMEs whose x/y are degE7 (global); other frames carry metres × 1e4 (local, body).
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
_INT32_MAX_AS_FLOAT32_ULP = 256.0  # float32 spacing at 2^31: COMMAND_LONG params 5/6 this close are INT32_MAX


@dataclass(frozen=True)
class Source:
    """Who sent a message: MAVLink system and component id."""

    sysid: int
    compid: int


@dataclass(frozen=True)
class InHeartbeat:
    """A HEARTBEAT from a ground station or API."""

    src: Source


@dataclass(frozen=True)
class InCommand:
    """COMMAND_LONG (``is_int`` False) or COMMAND_INT, with params 5/6 in degrees (see ``Codec``).

    ``wire_error`` says why the frame is malformed by PX4's rules (the shell answers DENIED), else None.
    """

    src: Source
    target_system: int
    target_component: int
    request: CommandRequest
    is_int: bool
    wire_error: str | None = None


@dataclass(frozen=True)
class InAttitudeTarget:
    """SET_ATTITUDE_TARGET."""

    src: Source
    target_system: int
    target_component: int
    target: AttitudeTarget


@dataclass(frozen=True)
class InPositionTarget:
    """SET_POSITION_TARGET_LOCAL_NED."""

    src: Source
    target_system: int
    target_component: int
    target: PositionTarget


@dataclass(frozen=True)
class InParamRequestList:
    """PARAM_REQUEST_LIST."""

    src: Source
    target_system: int
    target_component: int


@dataclass(frozen=True)
class InParamRequestRead:
    """PARAM_REQUEST_READ: by ``name`` when ``index`` is −1."""

    src: Source
    target_system: int
    target_component: int
    name: str
    index: int


@dataclass(frozen=True)
class InParamSet:
    """PARAM_SET with the raw float from the wire and its MAV_PARAM_TYPE."""

    src: Source
    target_system: int
    target_component: int
    name: str
    wire_value: float
    param_type: int


@dataclass(frozen=True)
class InTimesync:
    """TIMESYNC (ns)."""

    src: Source
    tc1: int
    ts1: int


@dataclass(frozen=True)
class InPing:
    """PING."""

    src: Source
    time_usec: int
    seq: int
    target_system: int
    target_component: int


@dataclass(frozen=True)
class InMission:
    """One of the mission-protocol messages, by ``name`` (MISSION_COUNT, MISSION_ITEM(_INT),
    MISSION_REQUEST(_INT), MISSION_REQUEST_LIST, MISSION_CLEAR_ALL, MISSION_SET_CURRENT, MISSION_ACK).

    ``item`` is set for MISSION_ITEM(_INT); ``value`` is the count, seq or ack type the message carries.
    """

    src: Source
    target_system: int
    target_component: int
    name: str
    mission_type: int
    value: int
    item: MissionItem | None = None


@dataclass(frozen=True)
class InFtp:
    """FILE_TRANSFER_PROTOCOL: the 251-byte payload."""

    src: Source
    target_system: int
    target_component: int
    payload: bytes


@dataclass(frozen=True)
class InOther:
    """A valid message the mock does not act on (counted by name)."""

    src: Source
    name: str


Inbound = (InHeartbeat | InCommand | InAttitudeTarget | InPositionTarget | InParamRequestList
           | InParamRequestRead | InParamSet | InTimesync | InPing | InMission | InFtp | InOther)


@dataclass
class DecodeStats:
    """Input the codec dropped, by kind."""

    frames: int = 0
    bad_frames: int = 0  # bad CRC, junk bytes
    truncated: int = 0  # datagrams that ended inside a frame
    unknown_ids: int = 0
    undecodable: int = 0  # pymavlink raised while unpacking
    ignored_by_name: dict[str, int] = field(default_factory=dict)

    @property
    def total_bad(self) -> int:
        """Everything dropped as malformed."""
        return self.bad_frames + self.truncated + self.unknown_ids + self.undecodable


def _text(value: Any) -> str:
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return str(value).split("\x00", 1)[0]


class Codec:
    """Decoder (datagram → ``Inbound``) and encoder (``OutMsg`` → MAVLink 2 frame) for system 1/1."""

    def __init__(self, sysid: int = SYSTEM_ID, compid: int = COMPONENT_ID) -> None:
        self._enc = mavlink2.MAVLink(None, sysid, compid)
        self.stats = DecodeStats()
        self._statustext_id = 0

    def encode(self, msg: OutMsg) -> bytes:
        """One frame; strings become bytes (16 for ids; STATUSTEXT's 50, see ``statustext_frames``)."""
        fields: dict[str, Any] = {}
        for k, v in msg.fields.items():
            if isinstance(v, str):
                v = v.encode("utf-8")[: _STATUSTEXT_MAX if msg.name == "STATUSTEXT" else 16]
            fields[k] = v
        encoder = getattr(self._enc, msg.name.lower() + "_encode")
        frame: bytes = encoder(**fields).pack(self._enc)
        self._enc.seq = (self._enc.seq + 1) % 256
        return frame

    def statustext_frames(self, severity: int, text: str) -> list[bytes]:
        """STATUSTEXT frames for one text, as PX4's STATUSTEXT stream sends it: cut to 126 bytes, split into
        50-byte chunks that share an ``id`` (a counter per text, from 0, wrapping at 65536) with ``chunk_seq``
        0, 1, …; a text of 50 bytes or fewer is one frame. A client that knows MAVLink 2 chunking joins them.
        """
        raw = text.encode("utf-8")[:STATUSTEXT_TEXT_MAX]
        ident = self._statustext_id
        self._statustext_id = (self._statustext_id + 1) % 65536
        chunks = [raw[i:i + _STATUSTEXT_MAX] for i in range(0, len(raw), _STATUSTEXT_MAX)] or [b""]
        return [self.encode(OutMsg("STATUSTEXT", {"severity": severity, "text": chunk, "id": ident,
                                                  "chunk_seq": seq}))
                for seq, chunk in enumerate(chunks)]

    def _parse(self, data: bytes) -> list[Any]:
        """The valid pymavlink messages of one datagram; everything malformed is counted in ``stats``."""
        parser = mavlink2.MAVLink(None, 0, 0)
        parser.robust_parsing = True
        try:
            msgs = parser.parse_buffer(data) or []
            leftover = parser.buf_len()
        except Exception:  # pymavlink raises many types on junk; none may escape the endpoint
            self.stats.undecodable += 1
            return []
        if leftover:
            # The datagram ended inside a frame: truncated (a UDP datagram never continues in the next).
            self.stats.truncated += 1
        out = []
        for m in msgs:
            if isinstance(m, mavlink2.MAVLink_bad_data):
                self.stats.bad_frames += 1
            elif isinstance(m, mavlink2.MAVLink_unknown):
                self.stats.unknown_ids += 1
            else:
                self.stats.frames += 1
                out.append(m)
        return out

    def decode(self, data: bytes) -> list[Inbound]:
        """Every message in one datagram, as project types; malformed input is counted, never raised."""
        out: list[Inbound] = []
        for m in self._parse(data):
            try:
                inbound = self._translate(m)
            except Exception:  # a field of the wrong shape: count it, drop it
                self.stats.undecodable += 1
                continue
            if isinstance(inbound, InOther):
                self.stats.ignored_by_name[inbound.name] = self.stats.ignored_by_name.get(inbound.name, 0) + 1
            out.append(inbound)
        return out

    def decode_telemetry(self, data: bytes) -> list[Telemetry]:
        """An autopilot's messages in one datagram, as ``sitl_mock.truth`` types (the camera side-car's view of
        the link); malformed input is counted, never raised."""
        out: list[Telemetry] = []
        for m in self._parse(data):
            try:
                out.append(_telemetry(m))
            except Exception:  # a field of the wrong shape: count it, drop it
                self.stats.undecodable += 1
        return out

    @staticmethod
    def _translate(m: Any) -> Inbound:
        src = Source(m.get_srcSystem(), m.get_srcComponent())
        name = m.get_type()
        if name == "HEARTBEAT":
            return InHeartbeat(src)
        if name == "COMMAND_LONG":
            p5, p6 = float(m.param5), float(m.param6)
            req = CommandRequest(m.command, (float(m.param1), float(m.param2), float(m.param3), float(m.param4),
                                             p5, p6, float(m.param7)))
            error = None
            if all(abs(p - 2.0**31) <= _INT32_MAX_AS_FLOAT32_ULP for p in (p5, p6)):
                error = "params 5/6 are INT32_MAX: a COMMAND_INT marker sent in a COMMAND_LONG"
            return InCommand(src, m.target_system, m.target_component, req, False, error)
        if name == "COMMAND_INT":
            x, y, error = _command_int_xy(m.x, m.y, m.frame)
            req = CommandRequest(m.command, (float(m.param1), float(m.param2), float(m.param3), float(m.param4),
                                             x, y, float(m.z)), m.frame)
            return InCommand(src, m.target_system, m.target_component, req, True, error)
        if name == "SET_ATTITUDE_TARGET":
            if len(m.q) != 4:
                raise ValueError("quaternion of the wrong length")
            q = (float(m.q[0]), float(m.q[1]), float(m.q[2]), float(m.q[3]))
            rates = (float(m.body_roll_rate), float(m.body_pitch_rate), float(m.body_yaw_rate))
            return InAttitudeTarget(src, m.target_system, m.target_component,
                                    AttitudeTarget(m.type_mask, q, rates, float(m.thrust)))
        if name == "SET_POSITION_TARGET_LOCAL_NED":
            return InPositionTarget(src, m.target_system, m.target_component, PositionTarget(
                m.coordinate_frame, m.type_mask, (m.x, m.y, m.z), (m.vx, m.vy, m.vz), (m.afx, m.afy, m.afz),
                m.yaw, m.yaw_rate))
        if name == "PARAM_REQUEST_LIST":
            return InParamRequestList(src, m.target_system, m.target_component)
        if name == "PARAM_REQUEST_READ":
            return InParamRequestRead(src, m.target_system, m.target_component, _text(m.param_id),
                                      m.param_index)
        if name == "PARAM_SET":
            return InParamSet(src, m.target_system, m.target_component, _text(m.param_id),
                              float(m.param_value), m.param_type)
        if name == "TIMESYNC":
            return InTimesync(src, m.tc1, m.ts1)
        if name == "PING":
            return InPing(src, m.time_usec, m.seq, m.target_system, m.target_component)
        if name in _MISSION_VALUE_FIELD:
            value_field = _MISSION_VALUE_FIELD[name]
            mission_type = int(getattr(m, "mission_type", 0))
            item = None
            if name in ("MISSION_ITEM", "MISSION_ITEM_INT"):
                item = as_item(m.seq, m.frame, m.command, (float(m.param1), float(m.param2), float(m.param3),
                                                            float(m.param4)),
                               float(m.x), float(m.y), float(m.z), bool(m.autocontinue), mission_type,
                               name == "MISSION_ITEM_INT")
            value = int(getattr(m, value_field)) if value_field else 0
            return InMission(src, m.target_system, m.target_component, name, mission_type, value, item)
        if name == "FILE_TRANSFER_PROTOCOL":
            return InFtp(src, m.target_system, m.target_component, bytes(bytearray(m.payload)))
        return InOther(src, name)


_MISSION_VALUE_FIELD = {
    "MISSION_COUNT": "count", "MISSION_ITEM": "seq", "MISSION_ITEM_INT": "seq", "MISSION_REQUEST": "seq",
    "MISSION_REQUEST_INT": "seq", "MISSION_REQUEST_LIST": "", "MISSION_CLEAR_ALL": "", "MISSION_SET_CURRENT": "seq",
    "MISSION_ACK": "type",
}


def _command_int_xy(x: int, y: int, frame: int) -> tuple[float, float, str | None]:
    """COMMAND_INT x/y as the autopilot reads them, with PX4's markers (mavlink_receiver's rules).

    x = y = INT32_MAX means "not set" (NaN, NaN); x = y = 0x7ff80000 is a NaN written as an integer and is
    refused (the error text); otherwise degrees (x/1e7) in global frames and metres (x/1e4) in the others.
    """
    if x == NAN_BITS_AS_INT and y == NAN_BITS_AS_INT:
        return math.nan, math.nan, "x/y are 0x7ff80000: a NaN sent as an integer"
    if x == INT32_MAX and y == INT32_MAX:
        return math.nan, math.nan, None
    scale = 1e-7 if frame in GLOBAL_FRAMES else 1e-4
    return x * scale, y * scale, None


def _telemetry(m: Any) -> Telemetry:
    """One pymavlink message as the side-car's telemetry type (MAVLink units kept; see ``sitl_mock.truth``)."""
    sysid, compid, name = m.get_srcSystem(), m.get_srcComponent(), m.get_type()
    if name == "HEARTBEAT":
        return AutopilotHeartbeat(sysid, compid, int(m.autopilot), int(m.type))
    if name == "HIL_STATE_QUATERNION":
        q = m.attitude_quaternion
        if len(q) != 4:
            raise ValueError("quaternion of the wrong length")
        return HilStateQuaternion(
            sysid, compid, int(m.time_usec), (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            (float(m.rollspeed), float(m.pitchspeed), float(m.yawspeed)), int(m.lat), int(m.lon), int(m.alt),
            (float(m.vx), float(m.vy), float(m.vz)))
    if name == "ATTITUDE_QUATERNION":
        return AttitudeQuaternion(sysid, compid, int(m.time_boot_ms),
                                  (float(m.q1), float(m.q2), float(m.q3), float(m.q4)),
                                  (float(m.rollspeed), float(m.pitchspeed), float(m.yawspeed)))
    if name == "LOCAL_POSITION_NED":
        return LocalPositionNed(sysid, compid, int(m.time_boot_ms), (float(m.x), float(m.y), float(m.z)),
                                (float(m.vx), float(m.vy), float(m.vz)))
    if name in ("ATTITUDE", "SYSTEM_TIME"):
        return BootTime(sysid, compid, name, int(m.time_boot_ms))
    if name == "HOME_POSITION":
        return HomePosition(sysid, compid, int(m.latitude), int(m.longitude), int(m.altitude),
                            (float(m.x), float(m.y), float(m.z)))
    if name == "PARAM_VALUE":
        return ParamValue(sysid, compid, _text(m.param_id), float(m.param_value))
    if name == "COMMAND_ACK":
        return CommandAck(sysid, compid, int(m.command), int(m.result), int(m.target_system),
                          int(m.target_component))
    return OtherTelemetry(sysid, compid, name)


@dataclass(frozen=True)
class LinkSpec:
    """A parsed ``udpin://host:port`` (bind and answer) or ``udpout://host:port`` (send to)."""

    kind: str
    host: str
    port: int

    @property
    def url(self) -> str:
        """The URL form."""
        return f"{self.kind}://{self.host}:{self.port}"


def parse_link_url(url: str) -> LinkSpec:
    """Parse a link URL; ValueError says what is wrong and what is accepted."""
    kind, sep, rest = url.partition("://")
    if not sep or kind not in ("udpin", "udpout"):
        raise ValueError(f"{url!r}: expected udpin://HOST:PORT or udpout://HOST:PORT")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host:
        raise ValueError(f"{url!r}: a host and a port are required (e.g. udpin://127.0.0.1:0)")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{url!r}: port {port_text!r} is not a number") from None
    if not 0 <= port <= 65535 or (kind == "udpout" and port == 0):
        raise ValueError(f"{url!r}: port out of range (udpout needs 1..65535, udpin 0..65535)")
    return LinkSpec(kind, host, port)


Address = tuple[str, int]


class UdpLink(asyncio.DatagramProtocol):
    """One UDP socket; hands every datagram to ``on_datagram(link, data, addr)``."""

    def __init__(self, spec: LinkSpec, on_datagram: Callable[[UdpLink, bytes, Address], None]) -> None:
        self.spec = spec
        self._on_datagram = on_datagram
        self._transport: asyncio.DatagramTransport | None = None
        self._peers: dict[Address, float] = {}
        self.remote: Address | None = (spec.host, spec.port) if spec.kind == "udpout" else None
        self.send_errors = 0
        self._closed: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_lost(self, exc: Exception | None) -> None:
        if not self._closed.done():
            self._closed.set_result(None)

    async def wait_closed(self, timeout_s: float = 1.0) -> None:
        """Wait until the socket is really closed (the transport closes on a later loop iteration)."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(asyncio.shield(self._closed), timeout_s)

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        # The loop hands a datagram transport to a datagram protocol (not a subclass check: uvloop's differs).
        self._transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        self._peers[(addr[0], addr[1])] = time.monotonic()
        try:
            self._on_datagram(self, data, (addr[0], addr[1]))
        except Exception:  # a bug in a handler must not kill the socket
            log.exception("handling a datagram from %s failed", addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port-unreachable when a peer went away: normal on loopback, count and carry on.
        self.send_errors += 1
        log.debug("UDP error on %s: %s", self.spec.url, exc)

    @property
    def local_port(self) -> int:
        """The bound port (the OS's choice for port 0)."""
        assert self._transport is not None
        port: int = self._transport.get_extra_info("sockname")[1]
        return port

    def peers(self) -> list[Address]:
        """Where telemetry goes: the fixed remote plus peers heard within PEER_TIMEOUT_S."""
        now = time.monotonic()
        for addr in [a for a, t in self._peers.items() if now - t > PEER_TIMEOUT_S]:
            del self._peers[addr]
        out = [a for a in self._peers if a != self.remote]
        if self.remote is not None:
            out.insert(0, self.remote)
        return out

    def send(self, frame: bytes) -> None:
        """Send to every peer."""
        for addr in self.peers():
            self.send_to(frame, addr)

    def send_to(self, frame: bytes, addr: Address) -> None:
        """Send to one address."""
        if self._transport is None or self._transport.is_closing():
            return
        try:
            self._transport.sendto(frame, addr)
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        """Close the socket."""
        if self._transport is not None:
            self._transport.close()


async def open_link(spec: LinkSpec, on_datagram: Callable[[UdpLink, bytes, Address], None]) -> UdpLink:
    """Create the socket for a link: bind for udpin, an ephemeral local port for udpout."""
    loop = asyncio.get_running_loop()
    if spec.kind == "udpin":
        local: Address = (spec.host, spec.port)
    else:
        local = ("127.0.0.1" if spec.host in ("127.0.0.1", "localhost") else "0.0.0.0", 0)
    _, protocol = await loop.create_datagram_endpoint(lambda: UdpLink(spec, on_datagram), local_addr=local)
    return protocol

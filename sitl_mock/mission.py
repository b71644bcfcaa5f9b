"""PX4's MAVLink mission protocol (upload, download, clear, set current) as a pure state machine.

Behaviour read from PX4's ``mavlink_mission.cpp`` (re-implemented, not copied):
- upload: MISSION_COUNT → the autopilot asks for every item in turn (MISSION_REQUEST_INT, or MISSION_REQUEST
  after the client sent a float MISSION_ITEM) → MISSION_ITEM(_INT) → after the last one MISSION_ACK ACCEPTED
  and the new mission replaces the old (current item 0). A count of 0 clears and is ACKed at once; more than
  ``MAX_ITEMS`` is NO_SPACE; an item out of sequence is asked for again; an item the mock cannot fly is
  refused with MISSION_ACK UNSUPPORTED (PX4: MAV_MISSION_UNSUPPORTED for an unknown NAV command) and ends the
  transfer, the old mission kept; so does a positioned item in a non-global frame (UNSUPPORTED_FRAME) or
  with a latitude/longitude off the globe (INVALID_PARAM5_X / INVALID_PARAM6_Y). A second MISSION_COUNT
  from the same partner restarts the transfer.
- download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST (seq) →
  MISSION_ITEM_INT / MISSION_ITEM; the client's MISSION_ACK ends it. A sequence number out of range is
  answered with MISSION_ACK INVALID_SEQUENCE.
- MISSION_CLEAR_ALL → MISSION_ACK ACCEPTED; MISSION_SET_CURRENT → MISSION_CURRENT (out of range: refused
  with MISSION_ACK INVALID_SEQUENCE, as the mock has no PARAM_ERROR-like reply for it).
Fence and rally items (mission_type 1, 2) are stored and returned, not acted on. Transfers do not time out
here (the mock answers within the same datagram, so only a client that stops half-way leaves one open; the
next MISSION_COUNT or REQUEST_LIST starts afresh).
Positions: MISSION_ITEM_INT x/y are degE7 in global frames; the float MISSION_ITEM carries degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

MAX_ITEMS = 500  # PX4's dataman holds far more; a landing mission needs a handful

MISSION_TYPE_MISSION = 0
MISSION_TYPE_FENCE = 1
MISSION_TYPE_RALLY = 2
_TYPES = (MISSION_TYPE_MISSION, MISSION_TYPE_FENCE, MISSION_TYPE_RALLY)

# MAV_MISSION_RESULT
ACCEPTED = 0
ERROR = 1
UNSUPPORTED_FRAME = 2
UNSUPPORTED = 3
NO_SPACE = 4
INVALID_SEQUENCE = 13
INVALID_PARAM5_X = 15
INVALID_PARAM6_Y = 16

# MAV_CMD values the mission flight knows.
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
DO_CHANGE_SPEED = 178
NAV_COMMANDS = frozenset({NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, NAV_LAND,
                          NAV_TAKEOFF, NAV_DELAY})
# Non-navigation items PX4 accepts in a mission and a multicopter passes through (camera, gimbal, speed, ROI,
# landing marker, jump is not supported here); the mock flies past them.
_PASS_THROUGH = frozenset({DO_CHANGE_SPEED, 112, 177, 179, 189, 195, 197, 201, 203, 205, 206, 214, 530, 531, 532,
                           1000, 2000, 2001, 2003, 2004, 2500, 2501})
SUPPORTED_COMMANDS = NAV_COMMANDS | _PASS_THROUGH
GLOBAL_FRAMES = frozenset({0, 3, 5, 6})  # GLOBAL, GLOBAL_RELATIVE_ALT and their _INT forms
RELATIVE_FRAMES = frozenset({3, 6})
MAV_FRAME_MISSION = 2  # items without a position (DO_*) use this frame


@dataclass(frozen=True)
class MissionItem:
    """One mission item in the autopilot's form: latitude/longitude in degrees, altitude in metres.

    ``frame`` is the MAV_FRAME as uploaded (altitude AMSL in 0/5, above home in 3/6); ``params`` are
    param1..param4 (NaN where unused).
    """

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: bool = True
    mission_type: int = MISSION_TYPE_MISSION


@dataclass(frozen=True)
class Reply:
    """A message for the shell to send to ``to`` (sysid, compid): ``name`` and its fields (no target ids)."""

    name: str
    fields: dict[str, object]
    to: tuple[int, int]


@dataclass
class _Upload:
    partner: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    use_int: bool = True


class MissionProtocol:
    """The mission manager: stores the three lists and runs transfers; ``on_*`` return the replies."""

    def __init__(self) -> None:
        self.lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in _TYPES}
        self.current_seq = 0
        self._upload: _Upload | None = None
        self._use_int = True  # PX4's _int_mode: the last item message the client sent was _INT
        self.changed = False  # set when the mission list changed (the autopilot picks it up)

    @property
    def mission(self) -> tuple[MissionItem, ...]:
        """The mission items (mission_type 0)."""
        return self.lists[MISSION_TYPE_MISSION]

    def _ack(self, to: tuple[int, int], result: int, mission_type: int) -> Reply:
        return Reply("MISSION_ACK", {"type": result, "mission_type": mission_type}, to)

    def _request(self, up: _Upload, seq: int) -> Reply:
        name = "MISSION_REQUEST_INT" if up.use_int else "MISSION_REQUEST"
        return Reply(name, {"seq": seq, "mission_type": up.mission_type}, up.partner)

    # ----------------------------------------------------------------- upload
    def on_count(self, src: tuple[int, int], count: int, mission_type: int) -> list[Reply]:
        """MISSION_COUNT: start an upload (or clear the list when count is 0)."""
        if mission_type not in _TYPES:
            return [self._ack(src, ERROR, mission_type)]
        if self._upload is not None and self._upload.partner != src:
            return [self._ack(src, ERROR, mission_type)]  # PX4: one transfer at a time
        self._upload = None
        if count > MAX_ITEMS:
            return [self._ack(src, NO_SPACE, mission_type)]
        if count == 0:
            self._store(mission_type, ())
            return [self._ack(src, ACCEPTED, mission_type)]
        self._upload = _Upload(src, mission_type, count, use_int=self._use_int)
        return [self._request(self._upload, 0)]

    def on_item(self, src: tuple[int, int], item: MissionItem, is_int: bool) -> list[Reply]:
        """MISSION_ITEM_INT (``is_int``) or MISSION_ITEM during an upload."""
        self._use_int = is_int
        up = self._upload
        if up is None or up.partner != src or item.mission_type != up.mission_type:
            return [self._ack(src, ERROR, item.mission_type)]
        up.use_int = is_int
        expected = len(up.items)
        if item.seq != expected:
            # A repeat of the previous item (our request crossed it) or a skip: ask again for the one we need.
            return [self._request(up, expected)]
        if up.mission_type == MISSION_TYPE_MISSION and item.command not in SUPPORTED_COMMANDS:
            self._upload = None
            return [self._ack(src, UNSUPPORTED, up.mission_type)]
        if item.frame not in GLOBAL_FRAMES | {MAV_FRAME_MISSION} and item.command in NAV_COMMANDS:
            self._upload = None
            return [self._ack(src, UNSUPPORTED_FRAME, up.mission_type)]
        if item.frame in GLOBAL_FRAMES and (abs(item.lat_deg) > 90.0 or abs(item.lon_deg) > 180.0):
            self._upload = None  # PX4: INVALID_PARAM5_X / PARAM6_Y for a position off the globe
            return [self._ack(src, INVALID_PARAM5_X if abs(item.lat_deg) > 90.0 else INVALID_PARAM6_Y,
                              up.mission_type)]
        up.items.append(item)
        if len(up.items) < up.count:
            return [self._request(up, len(up.items))]
        self._upload = None
        self._store(up.mission_type, tuple(up.items))
        return [self._ack(src, ACCEPTED, up.mission_type)]

    def _store(self, mission_type: int, items: tuple[MissionItem, ...]) -> None:
        self.lists[mission_type] = items
        if mission_type == MISSION_TYPE_MISSION:
            self.current_seq = 0
            self.changed = True

    # ----------------------------------------------------------------- download and the rest
    def on_request_list(self, src: tuple[int, int], mission_type: int) -> list[Reply]:
        """MISSION_REQUEST_LIST → MISSION_COUNT."""
        if mission_type not in _TYPES:
            return [self._ack(src, ERROR, mission_type)]
        return [Reply("MISSION_COUNT", {"count": len(self.lists[mission_type]), "mission_type": mission_type}, src)]

    def on_request(self, src: tuple[int, int], seq: int, mission_type: int, is_int: bool) -> list[Reply]:
        """MISSION_REQUEST_INT / MISSION_REQUEST → the item, in the form asked for."""
        items = self.lists.get(mission_type)
        if items is None:
            return [self._ack(src, ERROR, mission_type)]
        if not 0 <= seq < len(items):
            return [self._ack(src, INVALID_SEQUENCE, mission_type)]
        it = items[seq]
        p1, p2, p3, p4 = it.params
        fields: dict[str, object] = {
            "seq": seq, "frame": it.frame, "command": it.command,
            "current": 1 if (mission_type == MISSION_TYPE_MISSION and seq == self.current_seq) else 0,
            "autocontinue": 1 if it.autocontinue else 0, "param1": p1, "param2": p2, "param3": p3, "param4": p4,
            "z": it.alt_m, "mission_type": mission_type,
        }
        if is_int:
            fields["x"] = round(it.lat_deg * 1e7) if it.frame in GLOBAL_FRAMES else round(it.lat_deg)
            fields["y"] = round(it.lon_deg * 1e7) if it.frame in GLOBAL_FRAMES else round(it.lon_deg)
            return [Reply("MISSION_ITEM_INT", fields, src)]
        fields["x"], fields["y"] = it.lat_deg, it.lon_deg
        return [Reply("MISSION_ITEM", fields, src)]

    def on_clear_all(self, src: tuple[int, int], mission_type: int) -> list[Reply]:
        """MISSION_CLEAR_ALL (mission_type 255 = all lists)."""
        if mission_type == 255:
            for t in _TYPES:
                self._store(t, ())
            return [self._ack(src, ACCEPTED, mission_type)]
        if mission_type not in _TYPES:
            return [self._ack(src, ERROR, mission_type)]
        self._store(mission_type, ())
        return [self._ack(src, ACCEPTED, mission_type)]

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item; False when out of range."""
        if not 0 <= seq < len(self.mission):
            return False
        self.current_seq = seq
        self.changed = True
        return True


def as_item(seq: int, frame: int, command: int, params: tuple[float, float, float, float], x: float, y: float,
            z: float, autocontinue: bool, mission_type: int, is_int: bool) -> MissionItem:
    """A MISSION_ITEM(_INT)'s fields as a MissionItem (x/y degE7 in _INT global frames, degrees otherwise)."""
    scale = 1e-7 if is_int and frame in GLOBAL_FRAMES else 1.0
    return MissionItem(seq, frame, command, params, x * scale, y * scale, z, autocontinue, mission_type)


"""MAVLink FTP (FILE_TRANSFER_PROTOCOL) as PX4's mavlink_ftp answers it, for an autopilot with no files.

Pure: ``reply(payload)`` takes a request's 251-byte payload and returns the response payload, or None for
no answer. PX4 serves its file system over FTP; the mock has none to serve, so every request gets the answer
PX4 gives for a file or directory that does not exist, at once: ground stations (MAVProxy asks for
``@PARAM/param.pck`` at connect, QGroundControl for component metadata) then fall back to the plain
protocols instead of waiting for a timeout.

Payload layout (MAVLink FTP): seq_number u16, session u8, opcode u8, size u8, req_opcode u8,
burst_complete u8, padding u8, offset u32, data[239]. Replies carry seq_number + 1, opcode ACK (128) or
NAK (129), req_opcode = the request's opcode, and on a NAK size 1 (2 for FailErrno) with the error code in
data[0] (errno in data[1]).

Answers (PX4's for the same situation): ResetSessions → ACK; TerminateSession, ReadFile, BurstReadFile,
WriteFile → NAK InvalidSession (no session is ever open); OpenFileRO, ListDirectory, CalcFileCRC32,
RemoveFile, RemoveDirectory, Rename, TruncateFile → NAK FileNotFound; CreateFile, OpenFileWO,
CreateDirectory → NAK FailErrno with EROFS (nothing can be written); None and unknown opcodes → NAK
UnknownCommand; a size beyond the data field → NAK InvalidDataSize. A repeated request (same seq_number as
the one just answered) gets the same answer again, as PX4 re-sends its last reply.
"""

from __future__ import annotations

import struct

PAYLOAD_LEN = 251
HEADER_LEN = 12
DATA_LEN = PAYLOAD_LEN - HEADER_LEN

# Opcodes.
CMD_NONE = 0
CMD_TERMINATE_SESSION = 1
CMD_RESET_SESSIONS = 2
CMD_LIST_DIRECTORY = 3
CMD_OPEN_FILE_RO = 4
CMD_READ_FILE = 5
CMD_CREATE_FILE = 6
CMD_WRITE_FILE = 7
CMD_REMOVE_FILE = 8
CMD_CREATE_DIRECTORY = 9
CMD_REMOVE_DIRECTORY = 10
CMD_OPEN_FILE_WO = 11
CMD_TRUNCATE_FILE = 12
CMD_RENAME = 13
CMD_CALC_FILE_CRC32 = 14
CMD_BURST_READ_FILE = 15
RSP_ACK = 128
RSP_NAK = 129

# Error codes (data[0] of a NAK).
ERR_FAIL_ERRNO = 2
ERR_INVALID_DATA_SIZE = 3
ERR_INVALID_SESSION = 4
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_NOT_FOUND = 10
EROFS = 30

_NOT_FOUND = frozenset({CMD_OPEN_FILE_RO, CMD_LIST_DIRECTORY, CMD_CALC_FILE_CRC32, CMD_REMOVE_FILE,
                        CMD_REMOVE_DIRECTORY, CMD_RENAME, CMD_TRUNCATE_FILE})
_NO_SESSION = frozenset({CMD_TERMINATE_SESSION, CMD_READ_FILE, CMD_BURST_READ_FILE, CMD_WRITE_FILE})
_READ_ONLY = frozenset({CMD_CREATE_FILE, CMD_OPEN_FILE_WO, CMD_CREATE_DIRECTORY})


class FtpServer:
    """Answers FTP requests as PX4 does for files it does not have; remembers its last reply for repeats."""

    def __init__(self) -> None:
        self._last: tuple[int, bytes] | None = None  # (request seq_number, reply payload)
        self.requests = 0

    def reply(self, payload: bytes) -> bytes:
        """The response payload (251 bytes) to a request payload (shorter input is zero-padded)."""
        self.requests += 1
        req = payload[:PAYLOAD_LEN].ljust(PAYLOAD_LEN, b"\x00")
        seq, session, opcode, size, _req_op, _burst, _pad, offset = struct.unpack_from("<HBBBBBBI", req)
        if self._last is not None and self._last[0] == seq:
            return self._last[1]
        error: int | None
        errno_value = 0
        if size > DATA_LEN:
            error = ERR_INVALID_DATA_SIZE
        elif opcode == CMD_RESET_SESSIONS:
            error = None
        elif opcode in _NO_SESSION:
            error = ERR_INVALID_SESSION
        elif opcode in _NOT_FOUND:
            error = ERR_FILE_NOT_FOUND
        elif opcode in _READ_ONLY:
            error, errno_value = ERR_FAIL_ERRNO, EROFS
        else:
            error = ERR_UNKNOWN_COMMAND
        if error is None:
            data = b""
            out = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, RSP_ACK, 0, opcode, 0, 0, offset)
        else:
            data = bytes([error, errno_value]) if error == ERR_FAIL_ERRNO else bytes([error])
            out = struct.pack("<HBBBBBBI", (seq + 1) % 65536, session, RSP_NAK, len(data), opcode, 0, 0, offset)
        result = (out + data).ljust(PAYLOAD_LEN, b"\x00")
        self._last = (seq, result)
        return result


def parse_reply(payload: bytes) -> tuple[int, int, int, bytes]:
    """(seq_number, opcode, req_opcode, data) of a reply payload (for tests and tools)."""
    seq, _session, opcode, size, req_op, _b, _p, _off = struct.unpack_from("<HBBBBBBI", payload)
    return seq, opcode, req_op, payload[HEADER_LEN:HEADER_LEN + size]

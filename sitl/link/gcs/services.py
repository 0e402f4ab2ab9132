"""Small micro-services: PING, TIMESYNC, MAVLink FTP (refused properly), STATUSTEXT.

- PING: a request has target_system = target_component = 0; the reply echoes time_usec and seq,
  addressed to the sender (MAVSDK pings every 5 s and measures latency from it).
- TIMESYNC: a request has tc1 = 0; the reply carries tc1 = our time in ns and the request's ts1.
- FTP: we have no file system. Every request gets a NAK at once so clients fall back quickly
  (MAVProxy's parameter download via @PARAM/param.pck: 1 s instead of 11 s). Payload layout
  from the MAVLink FTP spec and pymavlink mavftp.py (`struct '<HBBBBBBI'`, 12-byte header):
  seq_number u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, padding u8,
  offset u32, data[239]. The reply has seq = request seq + 1, the same session, opcode 129 (NAK),
  req_opcode = the request's opcode, size 1, data[0] = the error (pymavlink's matcher checks seq
  and req_opcode, and the reply's target system/component against its own ids).
- STATUSTEXT: ≤ 50 bytes per message; longer texts are split into chunks with a common id and
  chunk_seq (the last chunk shorter than 50, or an empty one after, so it is null-terminated).
"""

from __future__ import annotations

import struct

from .common import Context, Message, ascii_text, mavlink

FTP_HEADER = struct.Struct("<HBBBBBBI")
FTP_PAYLOAD = 251
FTP_ACK = 128
FTP_NAK = 129
FTP_TERMINATE_SESSION = 1
FTP_RESET_SESSIONS = 2
FTP_READ_FILE = 5
FTP_WRITE_FILE = 7
FTP_BURST_READ_FILE = 16
FTP_PATH_OPS = {3, 4, 6, 9, 10, 11, 12, 13, 14, 15}  # list, open RO, create, remove, mkdir, … CRC32
FTP_ERR_INVALID_SESSION = 4
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_ERR_FILE_NOT_FOUND = 10
STATUSTEXT_LEN = 50


def ping_reply(msg: Message, ctx: Context) -> Message | None:
    """The reply to a PING request; None when it is a reply to someone else's ping."""
    if msg.target_system != 0 or msg.target_component != 0:
        return None
    return mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, ctx.system, ctx.component)


def timesync_reply(msg: Message, time_us: int) -> Message | None:
    """The reply to a TIMESYNC request (tc1 == 0); None for replies."""
    if msg.tc1 != 0:
        return None
    return mavlink.MAVLink_timesync_message(time_us * 1000, msg.ts1)


def ftp_reply(msg: Message, ctx: Context) -> Message | None:
    """ACK for session resets/terminations (nothing to release), NAK for everything else."""
    payload = bytes(bytearray(msg.payload))
    if len(payload) < FTP_HEADER.size:
        return None
    seq, session, opcode, _size, _req, _burst, _pad, _offset = FTP_HEADER.unpack_from(payload)
    if opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
        reply, data = FTP_ACK, b""
    elif opcode in FTP_PATH_OPS:
        reply, data = FTP_NAK, bytes([FTP_ERR_FILE_NOT_FOUND])
    elif opcode in (FTP_READ_FILE, FTP_WRITE_FILE, FTP_BURST_READ_FILE):
        reply, data = FTP_NAK, bytes([FTP_ERR_INVALID_SESSION])
    elif opcode in (FTP_ACK, FTP_NAK):
        return None  # a reply: not ours to answer
    else:
        reply, data = FTP_NAK, bytes([FTP_ERR_UNKNOWN_COMMAND])
    header = FTP_HEADER.pack((seq + 1) & 0xFFFF, session, reply, len(data), opcode, 0, 0, 0)
    body = (header + data).ljust(FTP_PAYLOAD, b"\x00")
    return mavlink.MAVLink_file_transfer_protocol_message(0, ctx.system, ctx.component, list(body))


class StatusText:
    """STATUSTEXT builder with the chunk id counter (1…65535) for long texts."""

    def __init__(self) -> None:
        self._id = 0

    def messages(self, text: str, severity: int) -> list[Message]:
        raw = ascii_text(text).encode("ascii")
        if len(raw) <= STATUSTEXT_LEN:
            return [mavlink.MAVLink_statustext_message(int(severity), raw, 0, 0)]
        self._id = self._id % 65535 + 1
        chunks = [raw[i : i + STATUSTEXT_LEN] for i in range(0, len(raw), STATUSTEXT_LEN)]
        if len(chunks[-1]) == STATUSTEXT_LEN:
            chunks.append(b"")
        return [mavlink.MAVLink_statustext_message(int(severity), c, self._id, n) for n, c in enumerate(chunks)]

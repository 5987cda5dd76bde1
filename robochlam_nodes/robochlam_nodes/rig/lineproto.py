"""Framing shared by the rig's ASCII serial protocols (docs/serial_protocols.md).

A frame is ``<payload>*<HH>`` and a newline: printable ASCII, then ``*`` and the XOR of every
payload byte as two upper-case hex digits (the NMEA 0183 checksum), then a newline. A receiver
that sees a frame without ``*HH`` accepts it unchecked (so a person can type commands in a
terminal).
"""

from __future__ import annotations

from functools import reduce
from operator import xor

MAX_LINE_BYTES = 128
#: The bytes a frame may hold (printable ASCII).
_PRINTABLE = bytes(range(0x20, 0x7F))


def checksum(payload: bytes) -> int:
    """XOR of all bytes of ``payload`` (0..255)."""
    return reduce(xor, payload, 0)


def frame(payload: str) -> bytes:
    """Encode one frame ``payload*HH`` + newline (printable ASCII payload without ``*``)."""
    raw = payload.encode("ascii")
    if b"*" in raw or b"\n" in raw:
        raise ValueError(f"payload must not contain '*' or a newline, got {payload!r}")
    return raw + b"*%02X\n" % checksum(raw)


class FrameError(ValueError):
    """A line that is not a valid frame (bad characters, bad or mismatching checksum)."""


def unframe(line: bytes, *, require_checksum: bool = False) -> str:
    """Decode one line (with or without its trailing newline) into its payload.

    Args:
        line: The received bytes.
        require_checksum: Reject a line without ``*HH`` when True.

    Raises:
        FrameError: When the line is not printable ASCII, too long, or its checksum is
            missing (if required), malformed or wrong.
    """
    line = line.rstrip(b"\r\n")
    if len(line) > MAX_LINE_BYTES:
        raise FrameError(f"line longer than {MAX_LINE_BYTES} bytes")
    if line.translate(None, _PRINTABLE):  # what is left once the printable bytes are deleted
        raise FrameError("line holds non-printable bytes")
    payload, star, tail = line.rpartition(b"*")
    if not star:
        if require_checksum:
            raise FrameError("line has no *HH checksum")
        return line.decode("ascii")
    if len(tail) != 2:
        raise FrameError(f"checksum must be two hex digits, got {tail!r}")
    try:
        expected = int(tail, 16)
    except ValueError:
        raise FrameError(f"checksum must be two hex digits, got {tail!r}") from None
    actual = checksum(payload)
    if actual != expected:
        raise FrameError(f"checksum mismatch: line says {expected:02X}, payload gives "
                         f"{actual:02X}")
    return payload.decode("ascii")

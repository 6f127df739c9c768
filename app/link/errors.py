"""The link's own errors, and the reason codes dropped datagrams are counted by.

Every datagram a receiver drops is refused with a :class:`DatagramError` carrying one
:class:`Reason` (docs/protocol.md section 4): the rules count drops by that code, so the
counters say *why* a link is losing traffic, not only that it is.
"""

from __future__ import annotations

from enum import StrEnum


class LinkError(ValueError):
    """Any error of the upper/lower computer link."""


class LinkConfigError(LinkError):
    """A link, transport or proxy parameter is invalid (given by a caller, not received)."""


class Reason(StrEnum):
    """Why a datagram was dropped: the first check of docs/protocol.md 3.1 / 3.6 it failed."""

    SOURCE = "source"
    SIZE = "size"
    MAGIC = "magic"
    VERSION = "version"
    KIND = "kind"
    CRC = "crc"
    RESERVED = "reserved"
    ENUM = "enum"
    NONFINITE = "nonfinite"
    SESSION = "session"
    STALE = "stale"
    ECHO = "echo"
    DUPLICATE = "duplicate"
    REORDERED = "reordered"
    EXTRA = "extra"
    RANGE = "range"
    REFUSED = "refused"


class DatagramError(LinkError):
    """A received datagram is malformed or not applicable; ``reason`` says which check failed."""

    def __init__(self, reason: Reason, detail: str):
        super().__init__(f"{reason.value}: {detail}")
        self.reason = reason
        self.detail = detail

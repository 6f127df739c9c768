"""Encoding and decoding of the link's two datagrams, protocol version 1 (docs/protocol.md).

:class:`State` goes up (lower -> upper) every period, :class:`Command` comes down and answers
one State by echoing its sequence number. Both are frozen, validated on construction (the
same checks for a message we build and one we decode), and map one to one onto a fixed-size,
little-endian datagram that ends with a CRC-32 (``zlib.crc32``: CRC-32/ISO-HDLC, polynomial
0x04C11DB7 reflected, init and final XOR 0xFFFFFFFF) over every byte before it.

Decoding checks, in the order the protocol states (size, magic, version, kind, CRC,
reserved bytes, enum ranges, finite values, session ids) and refuses with a
:class:`~app.link.errors.DatagramError` naming the first failed check.
"""

from __future__ import annotations

import math
import secrets
import struct
import zlib
from dataclasses import dataclass
from enum import IntEnum, IntFlag

from app.link.errors import DatagramError, LinkError, Reason

MAGIC = b"SDLK"
VERSION = 1
U32_MAX = 0xFFFFFFFF
U64_MAX = 0xFFFFFFFFFFFFFFFF

Vec6 = tuple[float, float, float, float, float, float]

# header: magic, version, kind, session, sequence
_STATE = struct.Struct("<4sHHIIQ6d6d6dIIIIIIIB3sI")
_COMMAND = struct.Struct("<4sHHIIIIQ6d6d6dBBHII")
STATE_SIZE = _STATE.size  # 204
COMMAND_SIZE = _COMMAND.size  # 188
COMMAND_MODE_OFFSET = 176


class Kind(IntEnum):
    STATE = 1
    COMMAND = 2


class Mode(IntEnum):
    """What a command asks of the lower computer."""

    HOLD = 0
    RUN = 1
    ESTOP = 2


class DriveState(IntEnum):
    """The lower computer's state (docs/protocol.md 2.4)."""

    INIT = 0
    RUN = 1
    HOLD = 2
    ESTOP = 3


class Flag(IntFlag):
    """Command flags: ARM leaves INIT/HOLD, CLEAR_ESTOP releases a latched E-stop into HOLD."""

    ARM = 1
    CLEAR_ESTOP = 2


class Fault(IntFlag):
    """The link's fault bits in a State (bits 16..31 belong to the drive)."""

    LINK_TIMEOUT = 1
    PEER_RESTART = 2
    ESTOP_LATCHED = 4
    COMMAND_REFUSED = 8
    UPPER_HOLD = 16


NO_FLAGS = Flag(0)
_FLAG_MASK = int(Flag.ARM | Flag.CLEAR_ESTOP)
_LINK_FAULT_RESERVED = 0xFFE0  # bits 5..15


def new_session_id() -> int:
    """A random non-zero 32-bit session id, drawn once when a peer starts."""
    while True:
        session = secrets.randbits(32)
        if session:
            return session


def as_vec6(name: str, value) -> Vec6:
    try:
        vec = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise DatagramError(Reason.NONFINITE, f"{name} must be six numbers") from exc
    if len(vec) != 6:
        raise DatagramError(Reason.SIZE, f"{name} must have 6 entries, got {len(vec)}")
    if not all(math.isfinite(v) for v in vec):
        raise DatagramError(Reason.NONFINITE, f"{name} has a non-finite entry: {vec}")
    return vec  # type: ignore[return-value]


def _uint(name: str, value, top: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
        raise LinkError(f"{name} must be an integer in [0, {top}], got {value!r}")
    return value


def _enum(cls, name: str, value):
    try:
        return cls(value)
    except ValueError as exc:
        raise DatagramError(Reason.ENUM, f"{name} {value!r} is not a {cls.__name__}") from exc


def _session(name: str, value) -> int:
    value = _uint(name, value, U32_MAX)
    if value == 0:
        raise DatagramError(Reason.SESSION, f"{name} must be non-zero")
    return value


@dataclass(frozen=True)
class State:
    """Lower -> upper, once per period: the measured legs and the raw sensor wrench.

    Lengths [m], rates [m/s], wrench [N, N, N, N*m, N*m, N*m] in the sensor's frame,
    ``timestamp_ns`` [ns] on the lower computer's monotonic clock, ``rtt_us`` [us].
    """

    session: int
    sequence: int
    timestamp_ns: int
    leg_length: Vec6
    leg_rate: Vec6
    wrench: Vec6
    wrench_sample: int = 0
    applied_echo: int = 0
    rtt_us: int = 0
    missed: int = 0
    rejected: int = 0
    fault_bits: int = 0
    peer_session: int = 0
    drive_state: DriveState = DriveState.INIT

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "drive_state", _enum(DriveState, "drive_state", self.drive_state))
        for name in ("leg_length", "leg_rate", "wrench"):
            set_(self, name, as_vec6(name, getattr(self, name)))
        _session("session", self.session)
        _uint("timestamp_ns", self.timestamp_ns, U64_MAX)
        for name in ("sequence", "wrench_sample", "applied_echo", "rtt_us", "missed"):
            _uint(name, getattr(self, name), U32_MAX)
        for name in ("rejected", "fault_bits", "peer_session"):
            _uint(name, getattr(self, name), U32_MAX)
        if self.fault_bits & _LINK_FAULT_RESERVED:
            bits = f"{self.fault_bits:#x}"
            raise DatagramError(Reason.RESERVED, f"fault bits 5..15 are reserved: {bits}")


@dataclass(frozen=True)
class Command:
    """Upper -> lower: answers State ``echo`` of lower session ``lower_session``.

    References for the coming period: ``length_ref`` [m], ``rate_ref`` [m/s], ``accel_ref``
    [m/s^2]; ``timestamp_ns`` [ns] on the upper computer's clock; ``heartbeat`` its period
    counter.
    """

    session: int
    sequence: int
    echo: int
    lower_session: int
    timestamp_ns: int
    length_ref: Vec6
    rate_ref: Vec6
    accel_ref: Vec6
    mode: Mode = Mode.HOLD
    flags: Flag = NO_FLAGS
    heartbeat: int = 0

    def __post_init__(self):
        set_ = object.__setattr__
        if isinstance(self.flags, bool) or not isinstance(self.flags, int):
            raise LinkError(f"flags must be an integer, got {self.flags!r}")
        if self.flags & ~_FLAG_MASK & 0xFF or not 0 <= self.flags <= 0xFF:
            raise DatagramError(Reason.RESERVED, f"undefined flag bits set: {self.flags:#x}")
        set_(self, "flags", Flag(self.flags))
        set_(self, "mode", _enum(Mode, "mode", self.mode))
        for name in ("length_ref", "rate_ref", "accel_ref"):
            set_(self, name, as_vec6(name, getattr(self, name)))
        _session("session", self.session)
        _session("lower_session", self.lower_session)
        _uint("timestamp_ns", self.timestamp_ns, U64_MAX)
        for name in ("sequence", "echo", "heartbeat"):
            _uint(name, getattr(self, name), U32_MAX)


def _crc(body: bytes) -> int:
    return zlib.crc32(body) & U32_MAX


def encode_state(state: State) -> bytes:
    """The State's 204-byte datagram."""
    body = _STATE.pack(
        MAGIC,
        VERSION,
        Kind.STATE,
        state.session,
        state.sequence,
        state.timestamp_ns,
        *state.leg_length,
        *state.leg_rate,
        *state.wrench,
        state.wrench_sample,
        state.applied_echo,
        state.rtt_us,
        state.missed,
        state.rejected,
        state.fault_bits,
        state.peer_session,
        state.drive_state,
        b"\0\0\0",
        0,
    )[:-4]
    return body + struct.pack("<I", _crc(body))


def encode_command(command: Command) -> bytes:
    """The Command's 188-byte datagram."""
    body = _COMMAND.pack(
        MAGIC,
        VERSION,
        Kind.COMMAND,
        command.session,
        command.sequence,
        command.echo,
        command.lower_session,
        command.timestamp_ns,
        *command.length_ref,
        *command.rate_ref,
        *command.accel_ref,
        command.mode,
        command.flags,
        0,
        command.heartbeat,
        0,
    )[:-4]
    return body + struct.pack("<I", _crc(body))


def check_frame(data: bytes, kind: Kind) -> None:
    """Size, magic, version, kind and CRC of a datagram expected to be ``kind``.

    What is checked before anything inside the datagram may be read: a frame that passes can
    be trusted to be what its sender wrote (the E-stop rule reads its mode byte from here).
    """
    size = STATE_SIZE if kind is Kind.STATE else COMMAND_SIZE
    if len(data) != size:
        raise DatagramError(Reason.SIZE, f"{kind.name} is {size} bytes, got {len(data)}")
    if data[:4] != MAGIC:
        raise DatagramError(Reason.MAGIC, f"magic {bytes(data[:4])!r} is not {MAGIC!r}")
    version, got_kind = struct.unpack_from("<HH", data, 4)
    if version != VERSION:
        raise DatagramError(Reason.VERSION, f"version {version}, this end speaks {VERSION}")
    if got_kind != kind:
        raise DatagramError(Reason.KIND, f"kind {got_kind}, expected {int(kind)} ({kind.name})")
    (crc,) = struct.unpack_from("<I", data, size - 4)
    if crc != _crc(data[:-4]):
        raise DatagramError(Reason.CRC, f"CRC-32 {crc:#010x} does not match the bytes")


def is_estop_frame(data: bytes) -> bool:
    """True for a Command frame that passes :func:`check_frame` and carries mode ESTOP."""
    try:
        check_frame(data, Kind.COMMAND)
    except DatagramError:
        return False
    return data[COMMAND_MODE_OFFSET] == Mode.ESTOP


def decode_state(data: bytes) -> State:
    """The State in a datagram, or :class:`DatagramError` with the first failed check."""
    check_frame(data, Kind.STATE)
    f = _STATE.unpack(data)
    if f[32] != b"\0\0\0":
        raise DatagramError(Reason.RESERVED, "reserved bytes 197..199 are not zero")
    return State(
        session=f[3],
        sequence=f[4],
        timestamp_ns=f[5],
        leg_length=f[6:12],
        leg_rate=f[12:18],
        wrench=f[18:24],
        wrench_sample=f[24],
        applied_echo=f[25],
        rtt_us=f[26],
        missed=f[27],
        rejected=f[28],
        fault_bits=f[29],
        peer_session=f[30],
        drive_state=f[31],
    )


def decode_command(data: bytes) -> Command:
    """The Command in a datagram, or :class:`DatagramError` with the first failed check."""
    check_frame(data, Kind.COMMAND)
    f = _COMMAND.unpack(data)
    if f[28] != 0:
        raise DatagramError(Reason.RESERVED, "reserved bytes 178..179 are not zero")
    return Command(
        session=f[3],
        sequence=f[4],
        echo=f[5],
        lower_session=f[6],
        timestamp_ns=f[7],
        length_ref=f[8:14],
        rate_ref=f[14:20],
        accel_ref=f[20:26],
        mode=f[26],
        flags=f[27],
        heartbeat=f[29],
    )

"""The link's datagrams: exact layout, round trips, and every malformed datagram refused."""

import math
import struct
import zlib

import numpy as np
import pytest

from app.link.errors import DatagramError, LinkError, Reason
from app.link.protocol import (
    COMMAND_SIZE,
    STATE_SIZE,
    Command,
    DriveState,
    Flag,
    Mode,
    State,
    decode_command,
    decode_state,
    encode_command,
    encode_state,
    is_estop_frame,
)


def _random_state(rng) -> State:
    return State(
        session=int(rng.integers(1, 2**32)),
        sequence=int(rng.integers(0, 2**32)),
        timestamp_ns=int(rng.integers(0, 2**63)),
        leg_length=rng.uniform(0.5, 1.5, 6),
        leg_rate=rng.normal(0.0, 0.05, 6),
        wrench=rng.normal(0.0, 50.0, 6),
        wrench_sample=int(rng.integers(0, 2**32)),
        applied_echo=int(rng.integers(0, 2**32)),
        rtt_us=int(rng.integers(0, 2**32)),
        missed=int(rng.integers(0, 2**32)),
        rejected=int(rng.integers(0, 2**32)),
        fault_bits=int(rng.integers(0, 32)) | (int(rng.integers(0, 2**16)) << 16),
        peer_session=int(rng.integers(0, 2**32)),
        drive_state=DriveState(int(rng.integers(0, 4))),
    )


def _random_command(rng) -> Command:
    return Command(
        session=int(rng.integers(1, 2**32)),
        sequence=int(rng.integers(0, 2**32)),
        echo=int(rng.integers(0, 2**32)),
        lower_session=int(rng.integers(1, 2**32)),
        timestamp_ns=int(rng.integers(0, 2**63)),
        length_ref=rng.uniform(0.5, 1.5, 6),
        rate_ref=rng.normal(0.0, 0.05, 6),
        accel_ref=rng.normal(0.0, 0.5, 6),
        mode=Mode(int(rng.integers(0, 3))),
        flags=Flag(int(rng.integers(0, 4))),
        heartbeat=int(rng.integers(0, 2**32)),
    )


def _recrc(data: bytearray) -> bytes:
    data[-4:] = struct.pack("<I", zlib.crc32(bytes(data[:-4])))
    return bytes(data)


def test_the_layout_is_the_documented_one():
    state = _random_state(np.random.default_rng(1))
    b = encode_state(state)
    assert len(b) == STATE_SIZE == 204
    assert b[:4] == b"SDLK" and struct.unpack_from("<HH", b, 4) == (1, 1)
    assert struct.unpack_from("<II", b, 8) == (state.session, state.sequence)
    assert struct.unpack_from("<Q", b, 16)[0] == state.timestamp_ns
    assert struct.unpack_from("<6d", b, 24) == state.leg_length
    assert struct.unpack_from("<6d", b, 72) == state.leg_rate
    assert struct.unpack_from("<6d", b, 120) == state.wrench
    assert struct.unpack_from("<7I", b, 168) == (
        state.wrench_sample,
        state.applied_echo,
        state.rtt_us,
        state.missed,
        state.rejected,
        state.fault_bits,
        state.peer_session,
    )
    assert b[196] == state.drive_state and b[197:200] == b"\0\0\0"
    assert struct.unpack_from("<I", b, 200)[0] == zlib.crc32(b[:200])

    cmd = _random_command(np.random.default_rng(2))
    c = encode_command(cmd)
    assert len(c) == COMMAND_SIZE == 188
    assert struct.unpack_from("<HH", c, 4) == (1, 2)
    assert struct.unpack_from("<IIII", c, 8) == (
        cmd.session,
        cmd.sequence,
        cmd.echo,
        cmd.lower_session,
    )
    assert struct.unpack_from("<Q", c, 24)[0] == cmd.timestamp_ns
    assert struct.unpack_from("<18d", c, 32) == cmd.length_ref + cmd.rate_ref + cmd.accel_ref
    assert (c[176], c[177], c[178:180]) == (cmd.mode, cmd.flags, b"\0\0")
    assert struct.unpack_from("<II", c, 180) == (cmd.heartbeat, zlib.crc32(c[:184]))


def test_round_trip_is_exact_for_random_messages():
    rng = np.random.default_rng(7)
    for _ in range(200):
        state, cmd = _random_state(rng), _random_command(rng)
        assert decode_state(encode_state(state)) == state
        assert decode_command(encode_command(cmd)) == cmd


@pytest.mark.parametrize("kind", ["state", "command"])
def test_every_single_bit_flip_is_refused(kind):
    rng = np.random.default_rng(3)
    if kind == "state":
        data, decode = encode_state(_random_state(rng)), decode_state
    else:
        data, decode = encode_command(_random_command(rng)), decode_command
    reasons = set()
    for bit in range(len(data) * 8):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(DatagramError) as err:
            decode(bytes(flipped))
        reasons.add(err.value.reason)
    # a flip in magic/version/kind is named as such; anywhere else the CRC catches it
    assert reasons == {Reason.MAGIC, Reason.VERSION, Reason.KIND, Reason.CRC}


@pytest.mark.parametrize("cut", [0, 1, 16, 187, 203, 205, 300])
def test_truncated_or_extended_datagrams_are_refused_by_size(cut):
    state = encode_state(_random_state(np.random.default_rng(4)))
    cmd = encode_command(_random_command(np.random.default_rng(4)))
    for data, decode in ((state, decode_state), (cmd, decode_command)):
        wrong = (data + b"\0" * 200)[:cut]
        if len(wrong) == len(data):
            continue
        with pytest.raises(DatagramError) as err:
            decode(wrong)
        assert err.value.reason is Reason.SIZE


def test_a_state_is_not_a_command_and_the_reverse():
    with pytest.raises(DatagramError) as err:
        decode_command(encode_state(_random_state(np.random.default_rng(5))))
    assert err.value.reason is Reason.SIZE
    # same size, wrong kind, valid CRC
    cmd = bytearray(encode_command(_random_command(np.random.default_rng(5))))
    cmd[6] = 1
    with pytest.raises(DatagramError) as err:
        decode_command(_recrc(cmd))
    assert err.value.reason is Reason.KIND


@pytest.mark.parametrize(
    ("offset", "value", "reason"),
    [
        (4, b"\x02\x00", Reason.VERSION),
        (4, b"\x00\x00", Reason.VERSION),
        (0, b"SDLX", Reason.MAGIC),
        (196, b"\x04", Reason.ENUM),
        (198, b"\x01", Reason.RESERVED),
        (8, b"\0\0\0\0", Reason.SESSION),
        (24, struct.pack("<d", math.nan), Reason.NONFINITE),
        (128, struct.pack("<d", math.inf), Reason.NONFINITE),
        (188, struct.pack("<I", 1 << 7), Reason.RESERVED),
    ],
)
def test_a_state_with_a_valid_crc_but_a_bad_field_is_refused(offset, value, reason):
    data = bytearray(encode_state(_random_state(np.random.default_rng(6))))
    data[offset : offset + len(value)] = value
    with pytest.raises(DatagramError) as err:
        decode_state(_recrc(data))
    assert err.value.reason is reason


@pytest.mark.parametrize(
    ("offset", "value", "reason"),
    [
        (4, b"\x07\x00", Reason.VERSION),
        (176, b"\x03", Reason.ENUM),
        (177, b"\x04", Reason.RESERVED),
        (178, b"\x00\x01", Reason.RESERVED),
        (20, b"\0\0\0\0", Reason.SESSION),
        (8, b"\0\0\0\0", Reason.SESSION),
        (32, struct.pack("<d", math.nan), Reason.NONFINITE),
        (96, struct.pack("<d", -math.inf), Reason.NONFINITE),
        (168, struct.pack("<d", math.nan), Reason.NONFINITE),
    ],
)
def test_a_command_with_a_valid_crc_but_a_bad_field_is_refused(offset, value, reason):
    data = bytearray(encode_command(_random_command(np.random.default_rng(8))))
    data[offset : offset + len(value)] = value
    with pytest.raises(DatagramError) as err:
        decode_command(_recrc(data))
    assert err.value.reason is reason


def test_messages_refuse_bad_fields_when_built():
    base = _random_command(np.random.default_rng(9)).__dict__
    with pytest.raises(DatagramError, match="nonfinite"):
        Command(**{**base, "rate_ref": (0, 0, math.nan, 0, 0, 0)})
    with pytest.raises(DatagramError, match="size"):
        Command(**{**base, "length_ref": (1.0,) * 5})
    with pytest.raises(DatagramError, match="enum"):
        Command(**{**base, "mode": 9})
    with pytest.raises(LinkError):
        Command(**{**base, "sequence": 2**32})
    with pytest.raises(LinkError):
        Command(**{**base, "heartbeat": -1})
    with pytest.raises(LinkError):
        Command(**{**base, "echo": 1.5})


def test_estop_frame_needs_a_valid_crc():
    cmd = Command(**{**_random_command(np.random.default_rng(10)).__dict__, "mode": Mode.ESTOP})
    data = encode_command(cmd)
    assert is_estop_frame(data)
    corrupted = bytearray(data)
    corrupted[40] ^= 0x10
    assert not is_estop_frame(bytes(corrupted))
    run = Command(**{**cmd.__dict__, "mode": Mode.RUN})
    assert not is_estop_frame(encode_command(run))

"""Both ends' rules connected by the seeded in-process impaired channel, on a simulated clock:
15 s of 200 Hz exchange with loss, delay, jitter, duplication, reordering and corruption in
both directions, deterministic and fast. The lower side's legs are a stand-in (they follow the
set-point exactly), for this test only."""

import itertools
import random

from app.link.impaired import ImpairedChannel, Impairer, Impairment
from app.link.lower_rules import LegLimits, LowerConfig, LowerRules
from app.link.protocol import DriveState, Mode, decode_command, encode_command
from app.link.upper_rules import UpperConfig, UpperRules

UP, LOW = ("127.0.0.1", 7001), ("127.0.0.1", 7000)
LIMITS = LegLimits((0.4,) * 6, (0.8,) * 6, rate_max=0.1, accel_max=2.0)
T_NS, STEP_NS = 5_000_000, 250_000
ZERO = (0.0,) * 6
IMPAIRED = Impairment(
    loss=0.05, delay_ms=0.5, jitter_ms=1.5, duplicate=0.05, reorder=0.05, corrupt=0.05
)


def _simulate(seed, periods=3000):
    lower = LowerRules(LowerConfig(peer=UP, limits=LIMITS), session=11)
    upper = UpperRules(UpperConfig(lower=LOW), session=22, start_ns=0)
    rng = random.Random(seed)
    down = ImpairedChannel(Impairer(IMPAIRED, random.Random(rng.getrandbits(64))))
    up = ImpairedChannel(Impairer(IMPAIRED, random.Random(rng.getrandbits(64))))
    length, rate = (0.6,) * 6, ZERO
    sent, log, violations = {}, [], []
    last_applied = 0
    fault_since = None
    for step in range(periods * T_NS // STEP_NS):
        now = step * STEP_NS
        if now % T_NS == 0:  # the lower computer's period boundary
            newest = lower.newest_state
            sp = lower.period(length, rate)
            cmd = sp.command
            if cmd is not None and sp.drive_state is DriveState.RUN:
                if cmd.echo != newest or cmd.sequence <= last_applied:
                    violations.append(("order", cmd.sequence))
                if sent.get(cmd.sequence) != encode_command(cmd):
                    violations.append(("bytes", cmd.sequence))
                last_applied = cmd.sequence
            end = sp.at(T_NS * 1e-9)
            log.append((sp, end[0]))
            up.send(lower.state(now, length, rate, ZERO), LOW, now * 1e-9)
            length, rate = end
        for data, source in down.deliver(now * 1e-9):
            lower.receive(data, source, now)
        for data, source in up.deliver(now * 1e-9):
            upper.receive(data, source, now)
        if upper.poll(now) is not None or not upper.armed:  # the operator re-arms
            fault_since = now if fault_since is None else fault_since
            if now - fault_since >= 50_000_000:
                try:
                    upper.arm(now)
                    fault_since = None
                except ValueError:
                    pass
        state = upper.newest
        if state is not None:
            data = upper.command(now, state.leg_length, ZERO, ZERO)
            if data is not None:
                sent[decode_command(data).sequence] = data
                down.send(data, UP, now * 1e-9)
    return lower, upper, log, violations, (down.impairer.counts, up.impairer.counts)


def test_impaired_exchange_never_applies_a_bad_command_and_holds_only_by_the_rules():
    lower, upper, log, violations, (down, _up) = _simulate(seed=1)
    assert violations == []
    counts = lower.counts()
    assert counts.applied > 0.6 * len(log)
    # every drop reason the impairments can cause was met and counted
    frame = sum(counts.dropped_by(r) for r in ("crc", "magic", "version", "kind"))
    assert 0 < frame <= down["corrupted"]
    assert counts.dropped_by("stale") > 0 and counts.dropped_by("duplicate") > 0
    assert upper.counts().lost > 0 and upper.counts().dropped_by("crc") > 0
    # each hold begins at the pose the legs were at, and after a timeout only after 20 misses
    row = 0
    for (prev, prev_end), (sp, _) in itertools.pairwise(log):
        row = 0 if prev.command is not None else row + 1
        if prev.drive_state is DriveState.RUN and sp.drive_state is DriveState.HOLD:
            assert sp.length == prev_end
            upper_hold = sp.command is not None and sp.command.mode is Mode.HOLD
            assert upper_hold or row + 1 >= 20
        if sp.drive_state is DriveState.RUN and prev.drive_state is not DriveState.RUN:
            assert max(abs(a - b) for a, b in zip(sp.length, prev_end, strict=True)) <= 1e-3


def test_the_impaired_exchange_is_repeatable_from_its_seed():
    a, b, c = _simulate(seed=3, periods=600), _simulate(seed=3, periods=600), _simulate(4, 600)
    assert [sp for sp, _ in a[2]] == [sp for sp, _ in b[2]]
    assert a[0].counts() == b[0].counts() and a[0].counts() != c[0].counts()

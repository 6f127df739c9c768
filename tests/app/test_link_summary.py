"""summary.json's ``link`` block (app/experiments/link_summary.py): every LinkStatus field as
plain JSON, and several runs combined by sums and the worst RTT."""

from __future__ import annotations

import json

import pytest

from app.experiments.link_summary import combined_block, link_block
from app.lower.interface import LinkStatus

A = LinkStatus(
    kind="udp",
    peer="127.0.0.1:47001",
    rtt_p50_ms=0.5,
    rtt_p99_ms=0.9,
    sent=100,
    received=98,
    lost=2,
    late=3,
    holds=1,
    dropped=(("crc", 2), ("stale", 1)),
)
B = LinkStatus(
    kind="udp",
    peer="127.0.0.1:47001",
    rtt_p50_ms=0.7,
    rtt_p99_ms=0.8,
    sent=50,
    received=50,
    dropped=(("stale", 4),),
    fault="link_timeout",
)


def test_the_block_is_every_field_as_plain_json():
    block = link_block(A)
    assert block == {
        "kind": "udp",
        "peer": "127.0.0.1:47001",
        "rtt_p50_ms": 0.5,
        "rtt_p99_ms": 0.9,
        "sent": 100,
        "received": 98,
        "late": 3,
        "lost": 2,
        "holds": 1,
        "dropped": {"crc": 2, "stale": 1},
        "fault": None,
    }
    assert json.loads(json.dumps(block)) == block  # JSON and back, unchanged
    assert set(block) == set(LinkStatus.__dataclass_fields__)


def test_a_block_is_made_only_from_a_link_status():
    with pytest.raises(TypeError, match="LinkStatus"):
        link_block({"kind": "udp"})


def test_runs_combine_by_sums_the_worst_rtt_and_the_first_fault():
    both = combined_block([link_block(A), link_block(B)])
    assert both == {
        "kind": "udp",
        "peer": "127.0.0.1:47001",
        "runs": 2,
        "rtt_p50_ms": 0.7,
        "rtt_p99_ms": 0.9,
        "sent": 150,
        "received": 148,
        "lost": 2,
        "late": 3,
        "holds": 1,
        "dropped": {"crc": 2, "stale": 5},
        "fault": "link_timeout",
    }
    mixed = combined_block([link_block(LinkStatus()), link_block(A)])
    assert mixed["kind"] == "embedded, udp" and mixed["peer"] == "127.0.0.1:47001"
    with pytest.raises(ValueError, match="no link blocks"):
        combined_block([])

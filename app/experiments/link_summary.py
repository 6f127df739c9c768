"""The ``link`` block of an experiment's summary.json: the loop's lower computer and its link.

Every experiment that runs the loop writes, at the end of its run, the
:class:`~app.lower.interface.LinkStatus` of the loop's lower computer as plain JSON::

    "link": {"kind": "udp", "peer": "127.0.0.1:47001", "rtt_p50_ms": 0.53,
             "rtt_p99_ms": 0.94, "sent": 2401, "received": 2401, "lost": 0, "late": 3,
             "holds": 0, "dropped": {"stale": 2}, "fault": null}

(``kind`` "embedded" with zero counts for the in-process simulation). An experiment of several
runs keeps each run's block beside its results and a top-level block of them all
(:func:`combined_block`: counts and drops summed, the RTT percentiles the largest of the
runs', the first fault, ``runs`` their number). An experiment that drives no lower computer
(admittance-step: the control law alone) writes ``"link": null``.
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Iterable

from app.lower.interface import LinkStatus

COUNTS = ("sent", "received", "lost", "late", "holds")


def link_block(status: LinkStatus) -> dict:
    """``status`` as plain JSON: every field, ``dropped`` as {reason: count}."""
    if not isinstance(status, LinkStatus):
        raise TypeError(f"expected a LinkStatus, got {type(status).__name__}")
    block = dataclasses.asdict(status)
    block["dropped"] = {str(reason): int(n) for reason, n in status.dropped}
    return block


def loop_link_block(loop) -> dict:
    """The link block of ``loop``'s lower computer, as it stands now (a run's end)."""
    from app.upper.runtime import link_status

    return link_block(link_status(loop))


def combined_block(blocks: Iterable[dict]) -> dict:
    """One block for several runs' ``blocks``: kinds and peers as one string each (the distinct
    non-empty values joined by ", "), counts and drops summed, RTT p50 and p99 the largest of the
    runs' [ms], the first fault, and ``runs``."""
    blocks = list(blocks)
    if not blocks:
        raise ValueError("no link blocks to combine")

    def distinct(key: str) -> str:
        return ", ".join(dict.fromkeys(str(b[key]) for b in blocks if b[key]))

    dropped: Counter[str] = Counter()
    for b in blocks:
        dropped.update(b["dropped"])
    out = {"kind": distinct("kind"), "peer": distinct("peer"), "runs": len(blocks)}
    out["rtt_p50_ms"] = max(float(b["rtt_p50_ms"]) for b in blocks)
    out["rtt_p99_ms"] = max(float(b["rtt_p99_ms"]) for b in blocks)
    for key in COUNTS:
        out[key] = sum(int(b[key]) for b in blocks)
    out["dropped"] = dict(sorted(dropped.items()))
    out["fault"] = next((b["fault"] for b in blocks if b["fault"]), None)
    return out

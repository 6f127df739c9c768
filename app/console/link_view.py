"""The link line: which lower computer the loop drives and how its link is doing.

One compact markdown line under the status line, refreshed with it (at the console's sync
rate, and at once when the faults change), from the snapshot's
:class:`~app.lower.interface.LinkStatus`:

- the embedded simulation: "link: **embedded simulation** (lower computer in process)";
- a UDP lower computer: its address, the round-trip time p50/p99 [ms], the loss (States
  lost / (datagrams received + States lost): what the lower computer sent, as far as this
  side can count it), the late periods, the holds the link's rules entered, the datagrams
  dropped by reason; a latched link fault in bold capitals. The loop latches that fault as
  ``link_<fault>`` among its own faults, so the status line shows it as every other fault and
  Clear E-stop / Reset (lease holder only) clears it.
"""

from __future__ import annotations

import math

from app.lower.interface import LinkStatus

EMBEDDED_TEXT = "link: **embedded simulation** (lower computer in process)"
REPLAY_TEXT = "link: none (replay of a recording)"


def loss_fraction(link: LinkStatus) -> float:
    """States lost / (datagrams received + States lost) [-]; 0 before any."""
    sent_by_lower = link.received + link.lost
    return link.lost / sent_by_lower if sent_by_lower else 0.0


def _ms(x: float) -> str:
    return f"{x:.3f}" if isinstance(x, int | float) and math.isfinite(x) else "-"


def link_markdown(link: LinkStatus | None) -> str:
    """One markdown line for ``link`` (None: no live link, a replay)."""
    if link is None:
        return REPLAY_TEXT
    if link.kind == "embedded":
        text = EMBEDDED_TEXT
    else:
        dropped = ", ".join(f"{reason} {n}" for reason, n in link.dropped if n) or "none"
        text = (
            f"link: **udp** to {link.peer or '?'} | RTT p50 {_ms(link.rtt_p50_ms)} / p99 "
            f"{_ms(link.rtt_p99_ms)} ms | loss {100.0 * loss_fraction(link):.2f} % "
            f"({link.lost} of {link.received + link.lost}) | late {link.late} | "
            f"holds {link.holds} | sent {link.sent}, received {link.received} | "
            f"dropped: {dropped}"
        )
    if link.fault:
        text += f" | **LINK FAULT: {link.fault}**"
    return text


class LinkLine:
    """A markdown element showing the newest snapshot's link (sent only when it changes)."""

    def __init__(self, gui) -> None:
        self.handle = gui.add_markdown(EMBEDDED_TEXT)

    def update(self, link: LinkStatus | None) -> None:
        text = link_markdown(link)
        if self.handle.content != text:
            self.handle.content = text

"""Reading recordings: linearly (an unfinished file, no footer needed), and repairing one into a
finished, indexed copy.

A recording killed mid-write ends in the middle of a record (DESIGN.md section 6:
``make_reader`` wants the footer and refuses such a file). :func:`read_linear` walks the
records from the start with mcap's ``StreamReader`` and stops at the first record it cannot
read whole: a chunk is only handed out once read and checked (CRC) entirely, so a torn chunk
at the end contributes nothing and everything before it is intact.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from app.sessions import channels as C


class RecordingReadError(ValueError):
    """A file is not a stewart-dock recording (no MCAP magic, unreadable, missing)."""


@dataclass
class LinearRead:
    """What a linear read found. ``messages``: (topic, log_time [ns], publish_time [ns],
    data) in file order; ``finished``: the footer was reached; ``torn``: why reading stopped
    early (empty when the file was whole)."""

    path: Path
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[tuple[str, int, int, bytes]] = field(default_factory=list)
    finished: bool = False
    torn: str = ""

    def payloads(self, topic: str) -> list[dict]:
        return [json.loads(d) for t, _, _, d in self.messages if t == topic]


def read_linear(path) -> LinearRead:
    """Every whole record of ``path`` in order (works on an unfinished file)."""
    path = Path(path)
    try:
        stream = open(path, "rb")
    except OSError as exc:
        raise RecordingReadError(f"cannot read {path}: {exc.strerror or exc}") from None
    out = LinearRead(path)
    try:
        records = StreamReader(stream, validate_crcs=True).records
        try:
            for record in records:
                if isinstance(record, Schema):
                    out.schemas[record.id] = record
                elif isinstance(record, Channel):
                    out.channels[record.id] = record
                elif isinstance(record, Message):
                    topic = out.channels[record.channel_id].topic
                    out.messages.append(
                        (topic, record.log_time, record.publish_time, bytes(record.data))
                    )
                elif isinstance(record, Metadata):
                    out.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    out.finished = True
        except McapError as exc:  # EndOfFile, bad magic, CRC mismatch (torn chunk)
            if not out.schemas and not out.channels and not out.metadata:
                raise RecordingReadError(f"{path} is not an MCAP recording: {exc}") from None
            out.torn = f"{type(exc).__name__}: {exc}"
        except (struct.error, ValueError, KeyError, EOFError) as exc:  # a record cut short
            out.torn = f"{type(exc).__name__}: {exc}"
        except Exception as exc:  # the decompressor's error on a torn chunk (zstd, lz4)
            out.torn = f"{type(exc).__name__}: {exc}"
    finally:
        stream.close()
    return out


def info(path) -> dict:
    """Duration, channels, message counts, whether finished, and the run's metadata."""
    read = read_linear(path)
    counts: dict[str, int] = {}
    for topic, _, _, _ in read.messages:
        counts[topic] = counts.get(topic, 0) + 1
    ticks = [m for m in read.messages if m[0] == C.TICK_TOPIC]
    duration = (ticks[-1][1] - ticks[0][1]) * 1e-9 if len(ticks) >= 2 else 0.0
    schema_of = {c.topic: read.schemas[c.schema_id].name for c in read.channels.values()}
    return {
        "path": str(read.path),
        "finished": read.finished,
        "torn": read.torn,
        "duration_s": duration,
        "channels": {
            topic: {"schema": schema_of.get(topic, ""), "messages": counts.get(topic, 0)}
            for topic in schema_of
        },
        "metadata": read.metadata,
    }


def format_info(data: dict) -> str:
    lines = [
        f"recording  {data['path']}",
        "state      "
        + ("finished (indexed)" if data["finished"] else "unfinished (read linearly)")
        + (f"; stopped at a torn record: {data['torn']}" if data["torn"] else ""),
        f"duration   {data['duration_s']:.3f} s of sim time",
        "channels",
    ]
    for topic, c in data["channels"].items():
        lines.append(f"  {topic:<24} {c['schema']:<20} {c['messages']} messages")
    run = data["metadata"].get("run", {})
    for key in ("label", "scenario", "seed", "started_at"):
        if key in run:
            lines.append(f"{key:<10} {run[key]}")
    return "\n".join(lines)


def repair(src, dst) -> Path:
    """A finished, indexed copy of ``src`` (unfinished or not) at ``dst`` (a new file)."""
    from app.sessions.recorder import check_path

    read = read_linear(src)
    dst = check_path(dst)
    with open(dst, "xb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile=C.PROFILE, library="stewart-dock repair")
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in read.schemas.items()
        }
        channel_ids = {}
        by_topic = {}
        for cid, c in read.channels.items():
            new = writer.register_channel(
                c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), dict(c.metadata)
            )
            channel_ids[cid] = new
            by_topic[c.topic] = new
        for name, data in read.metadata.items():
            writer.add_metadata(name, data)
        for seq, (topic, log_time, publish_time, data) in enumerate(read.messages):
            writer.add_message(by_topic[topic], log_time, data, publish_time, sequence=seq)
        writer.finish()
    return dst

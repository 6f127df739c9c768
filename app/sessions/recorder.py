"""The MCAP recorder: the control thread only enqueues, a writer thread beside it writes.

Control-thread side (:meth:`Recorder.tick`, :meth:`Recorder.event`): one bounded ``deque``
append of references to what the loop already built (its TickRecord is new every tick), no
encoding, no lock, no I/O. A full queue drops the item and counts it; the writer then writes a
``drop`` event and the count shows in the status.

Writer side: every ``poll_period`` it drains the queue, encodes JSON (app/sessions/channels.py)
and hands messages to ``mcap.writer.Writer`` (zstd chunks). Crash safety comes from time, not
size: every ``flush_period`` (0.25 s) the writer closes the open chunk and writes it out
(``Writer.flush``: the chunk, its message index, a flush of the file object). We chose small
time-bounded chunks over unchunked writes: a chunk compresses (zstd, ~8x on these messages) and
carries a CRC, and a reader that meets a torn chunk at the end of a killed file drops exactly
that chunk. A ``kill -9`` of the process then loses what was queued or in the open chunk: at
most ``flush_period`` + ``poll_period`` of ticks (data written to the OS survives the process;
a power cut would also need fsync, which we do not pay for every quarter second).
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from app.sessions import channels as C


class RecordingError(ValueError):
    """A recording cannot be started (bad path, file exists, not writable)."""


@dataclass(frozen=True)
class RecorderParams:
    """queue_limit: items the control thread may queue [-]; flush_period: most time between
    two flushes to the file [s]; poll_period: writer wake-up period [s]; chunk_size: a chunk
    is closed earlier when it outgrows this [bytes]."""

    queue_limit: int = 8192
    flush_period: float = 0.25
    poll_period: float = 0.02
    chunk_size: int = 1 << 20

    def __post_init__(self) -> None:
        if isinstance(self.queue_limit, bool) or not isinstance(self.queue_limit, int):
            raise RecordingError(f"queue_limit must be an integer, got {self.queue_limit!r}")
        if self.queue_limit < 1:
            raise RecordingError(f"queue_limit must be >= 1, got {self.queue_limit}")
        for name in ("flush_period", "poll_period"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v <= 1.0):
                raise RecordingError(f"{name} must be in (0, 1] s, got {v!r}")
        if not (isinstance(self.chunk_size, int) and self.chunk_size >= 1024):
            raise RecordingError(f"chunk_size must be an integer >= 1024, got {self.chunk_size!r}")


def check_path(path) -> Path:
    """A new ``.mcap`` file in an existing directory, else RecordingError."""
    if not isinstance(path, str | os.PathLike) or not str(path).strip():
        raise RecordingError(f"a recording path is a file name ending in .mcap, got {path!r}")
    path = Path(path)
    if path.suffix != ".mcap":
        raise RecordingError(f"a recording file ends in .mcap, got {str(path)!r}")
    if path.exists():
        raise RecordingError(f"{path} exists: a recording never overwrites one")
    if not path.parent.is_dir():
        raise RecordingError(f"folder {path.parent} does not exist")
    return path


_TICK, _EVENT = 0, 1


class Recorder:
    """One MCAP file being written. ``metadata``: name -> {key: text} records."""

    def __init__(
        self,
        path,
        metadata: dict[str, dict[str, str]],
        params: RecorderParams | None = None,
        start_ns: int | None = None,
    ) -> None:
        self.params = params or RecorderParams()
        self.path = check_path(path)
        try:
            self._file = open(self.path, "xb")  # the writer thread closes it
        except OSError as exc:
            raise RecordingError(f"cannot create {self.path}: {exc.strerror or exc}") from None
        self.start_ns = time.time_ns() if start_ns is None else int(start_ns)
        self._writer = Writer(
            self._file, chunk_size=self.params.chunk_size, compression=CompressionType.ZSTD
        )
        self._writer.start(profile=C.PROFILE, library="stewart-dock")
        enc = "jsonschema"
        tick_schema = self._writer.register_schema(
            C.TICK_SCHEMA_NAME, enc, json.dumps(C.TICK_SCHEMA).encode()
        )
        event_schema = self._writer.register_schema(
            C.EVENT_SCHEMA_NAME, enc, json.dumps(C.EVENT_SCHEMA).encode()
        )
        self._tick_channel = self._writer.register_channel(C.TICK_TOPIC, "json", tick_schema)
        self._event_channel = self._writer.register_channel(C.EVENT_TOPIC, "json", event_schema)
        for name, data in metadata.items():
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
        self._writer.flush()
        self._items: deque = deque()
        self.dropped = 0  # items refused by a full queue (control thread)
        self._dropped_written = 0
        self.ticks_written = 0
        self.events_written = 0
        self.write_errors = 0
        self.first_t: float | None = None
        self.last_t: float | None = None
        self.bytes = self._file.tell()
        self.writer_cpu_s = 0.0  # CPU time of the writer thread [s]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # -- the control thread -------------------------------------------------------------
    def tick(self, tick: int, run_state: str, lateness_ms: float, record) -> None:
        """Queue one tick (references only; the writer encodes it)."""
        if len(self._items) >= self.params.queue_limit:
            self.dropped += 1
            return
        self._items.append((_TICK, tick, run_state, lateness_ms, record, time.time_ns()))

    def event(self, t: float, event: dict) -> None:
        """Queue one audit event at sim time ``t`` [s]."""
        if len(self._items) >= self.params.queue_limit:
            self.dropped += 1
            return
        self._items.append((_EVENT, t, event, time.time_ns()))

    @property
    def duration(self) -> float:
        """Sim time between the first and the last tick written [s]."""
        if self.first_t is None:
            return 0.0
        return self.last_t - self.first_t

    def status(self) -> tuple[tuple[str, object], ...]:
        return (
            ("path", str(self.path)),
            ("duration_s", float(self.duration)),
            ("bytes", int(self.bytes)),
            ("dropped", int(self.dropped)),
            ("ticks", int(self.ticks_written)),
        )

    def close(self, timeout: float = 10.0) -> None:
        """Write what is queued, finish the file (summary, index, footer), close it."""
        self._stop.set()
        self._thread.join(timeout)

    @property
    def closed(self) -> bool:
        return not self._thread.is_alive()

    # -- the writer thread --------------------------------------------------------------
    def _log_ns(self, t: float) -> int:
        return self.start_ns + round(t * 1e9)

    def _write(self, item) -> None:
        if item[0] == _TICK:
            _, tick, run_state, lateness, record, wall = item
            t = float(record.t)
            data = C.tick_message(self._log_ns(t), tick, run_state, lateness, record)
            self._writer.add_message(self._tick_channel, self._log_ns(t), data, wall)
            self.ticks_written += 1
            if self.first_t is None:
                self.first_t = t
            self.last_t = t
        else:
            _, t, event, wall = item
            data = C.event_message(self._log_ns(t), event)
            self._writer.add_message(self._event_channel, self._log_ns(t), data, wall)
            self.events_written += 1

    def _drain(self) -> None:
        items = self._items
        while items:
            try:
                self._write(items.popleft())
            except (TypeError, ValueError, AttributeError):
                self.write_errors += 1
        if self.dropped != self._dropped_written:  # never expected: say so in the file
            n = self.dropped - self._dropped_written
            self._dropped_written = self.dropped
            t = self.last_t or 0.0
            event = {"t": t, "kind": "drop", "detail": f"{n} item(s) dropped: queue full"}
            self._write((_EVENT, t, event, time.time_ns()))

    def _run(self) -> None:
        cpu0 = time.thread_time()
        last_flush = time.monotonic()
        try:
            while not self._stop.wait(self.params.poll_period):
                self._drain()
                now = time.monotonic()
                if now - last_flush >= self.params.flush_period:
                    self._writer.flush()
                    self.bytes = self._file.tell()
                    last_flush = now
                self.writer_cpu_s = time.thread_time() - cpu0
            self._drain()
            self._writer.finish()
        finally:
            self.bytes = self._file.tell()
            self._file.close()
            self.writer_cpu_s = time.thread_time() - cpu0

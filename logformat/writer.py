"""The session log's writer, `Recorder`: every log a session records or `footprobe import` makes is written here
(`footprobe recover` copies what a damaged log holds with `mcap`'s own writer, `logformat.recover`).

Three ways to write, one queue: inline (`write` writes at once: simulated time); in the control loop's slack
(`write_in_idle`: a session on the wall clock, `Recorder.idle` writes between ticks); or from a writer thread
(`threaded`: many producers). Either way the open chunk is closed at least every ``flush_interval_s``, so that a
crash (SIGKILL, power loss) loses at most that much; ``footprobe recover`` reads the rest back.

The MCAP framing, chunking, compression and index are Foxglove's own writer (foxglove-sdk, MIT, Rust): it writes
a message for ~1 us where the pure-Python ``mcap`` writer took ~10 us, all of it holding the GIL the control loop
needs (so a writer thread's work contends with the loop: p99 lateness 0.48-3.5 ms at 1 kHz, against the slack's
0.08-0.25 ms, bench/bench_rig.py). ``mcap`` stays the reader.
"""
from __future__ import annotations

import json
import logging
import os
import sys
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType
from typing import IO

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from google.protobuf.message import Message
from pydantic import BaseModel

from contract.errors import RecorderError
from contract.output import check_recording, hold_writing_lock, partial_path, publish
from contract.signals import SigtermExit
from logformat.channels import Channels
from logformat.checksum import with_crc
from logformat.header import PROFILE, RecorderConfig, session_message, software_metadata
from logformat.messages.session_pb2 import SessionInfo
from logformat.rows import RowLayout, Rows

log = logging.getLogger(__name__)

_COMPRESSION = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}


# queue items besides (topic, message, t_ns)
_METADATA, _ATTACHMENT, _DEFERRED, _ROWS = object(), object(), object(), object()
_IDLE_S = 0.002  # writer poll period when the queue is empty; latency here costs nothing
SWITCH_INTERVAL_S = 0.0002


class Recorder:
    """Writes protobuf messages to an indexed, chunked MCAP file (inline, or from a writer thread: ``threaded``).

    >>> with Recorder("logs/session.mcap", rig_config=cfg) as rec:
    ...     rec.write("/ft/wrench", wrench, t_ns)

    ``write`` hands the message over: do not mutate it afterwards. Timestamps: ``t_ns`` (acquisition
    time, ns since the Unix epoch) becomes the MCAP log_time and, when the message's ``timestamp``
    is unset, its timestamp; without ``t_ns`` the message's timestamp is used, and without either
    the time of the call. publish_time equals log_time (Foxglove's writer sets it so).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        config: RecorderConfig | None = None,
        *,
        rig_config: BaseModel | None = None,
        session: SessionInfo | None = None,
        handle_sigterm: bool = True,
        force: bool = False,
        await_connect: bool = False,
    ) -> None:
        self.path = Path(path)
        self.partial = partial_path(self.path)  # where the log is until it is closed
        self.force = force
        self._publish = True
        # await_connect: a session's log, kept on failure only once open_rig found the devices answering
        # (a rig that never connected leaves no log, and an existing one in place under --force)
        self.session_started = not await_connect
        self.config = config or RecorderConfig()
        self._rig_config = rig_config
        self._session = session
        self._handle_sigterm = handle_sigterm
        # deque append/popleft are atomic and lock-free under the GIL: the cheapest hand-over there is.
        self._queue: deque[tuple] = deque()
        self._thread: threading.Thread | None = None
        self._open = False
        self._inline = not self.config.threaded
        self._idle = False  # write_in_idle(): the queue is written in the control loop's slack (idle())
        self._flush_wanted = False
        self.next_flush = 0.0
        self._error: BaseException | None = None
        self._closed = False
        self.accepting = False
        self._stopping = False
        self._channels = Channels()
        self._rows: dict[str, Rows] = {}
        self.dropped: Counter[str] = Counter()
        self.max_queue_depth = 0
        self._lock: IO[bytes] | None = None
        self._sigterm: SigtermExit | None = None
        self._metadata_names = {"footprobe.recorder", "footprobe.software", "footprobe.config"}

    # -- lifecycle ---------------------------------------------------------------------------
    def open(self) -> Recorder:
        if self._open or self._closed:
            raise RecorderError("recorder already open")
        check_recording(self.path, self.force)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._context = foxglove.Context()  # this log's own channels: recorders (and live views) never mix
        self._channels.open(self._context)
        options = MCAPWriteOptions(compression=_COMPRESSION[self.config.compression], chunk_size=self.config.chunk_size,
                                   profile=PROFILE, compression_threads=0,
                                   compression_level=self.config.zstd_level if self.config.compression == "zstd" else 0)
        try:
            self._writer = foxglove.open_mcap(str(self.partial), allow_overwrite=False, context=self._context,
                                              writer_options=options)
        except RuntimeError as exc:
            raise RecorderError(f"cannot write {self.path}: {exc}") from None
        self._lock = hold_writing_lock(self.partial)  # another session refuses this log as live, not as left over
        logging.getLogger("foxglove.log_sink_set").addFilter(self._sink_failed)
        self._write_header_records()
        self._open = True
        self.accepting = True  # what Rows.append checks: between open() and close()
        self.next_flush = time.monotonic() + self.config.flush_interval_s
        self._old_switch = sys.getswitchinterval()
        if self._inline:
            while self._queue:  # metadata or attachments added before open(): the thread would drain them
                self._handle(self._queue.popleft())
        else:
            # The writer thread is CPU-bound Python between compressions; with the default 5 ms GIL switch
            # interval it would hold a sleeping 1 kHz control loop off the interpreter for up to 5 ms.
            sys.setswitchinterval(min(self._old_switch, SWITCH_INTERVAL_S))
            self._thread = threading.Thread(target=self._run, name=f"recorder:{self.path.name}", daemon=True)
            self._thread.start()
        if self._handle_sigterm:
            self._sigterm = SigtermExit.install()
        return self

    def close(self) -> None:
        """Drain the queue, write the summary metadata and the index, close the file."""
        if self._closed or not self._open:
            return
        for rows in self._rows.values():  # what the topics gathered, before the writer stops
            self.hand_over(rows)
        self._closed = True
        self.accepting = False
        self._stopping = True
        if self._thread is not None:
            self._thread.join()
        self._drain_queue()
        try:
            if self.dropped and self._error is None:
                log.warning("recorder dropped %d messages (queue full): %s", self.dropped.total(),
                            dict(self.dropped))
            if self._error is None:  # after a failed write the writer takes nothing more
                self._write_metadata("footprobe.recorder", self.summary())
            self._writer.close()
        except RuntimeError as exc:  # the Rust writer reports a failed write here (disk full, file gone)
            self._error = self._error or exc
        finally:
            if self._sigterm is not None:
                self._sigterm.restore()
            sys.setswitchinterval(self._old_switch)
            logging.getLogger("foxglove.log_sink_set").removeFilter(self._sink_failed)
            # the Rust objects go now, while Python runs: a failed writer dropped at interpreter exit panics
            # (typed as always set: every use is between open and here)
            self._writer = self._context = None  # type: ignore[assignment]  # closed: see above
            self._channels.close()
            if self._lock is not None:
                self._lock.close()
                self._lock = None
        if self._error is not None:
            raise RecorderError(f"writing {self.path} failed: {self._error}; what was written is in {self.partial}: "
                                f"`footprobe recover {self.partial} -o FIXED.mcap`") from self._error
        if self._publish:
            publish(self.partial, self.path, self.force)

    def __enter__(self) -> Recorder:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc_type is not None and self._open and not self._closed and not self.session_started:
            self.discard()  # the rig never connected: nothing to keep, and the target stays as it was
            return
        self.close()

    def discard(self) -> None:
        """Close without publishing: the partial file goes, the target stays as it was."""
        self._publish = False
        try:
            self.close()
        finally:
            self.partial.unlink(missing_ok=True)

    # -- producer side -----------------------------------------------------------------------
    def write(self, topic: str, message: Message, t_ns: int | None = None) -> bool:
        """Queue one message. Returns False (and counts it) when the queue is full."""
        if self._closed or not self._open:
            raise RecorderError(f"recorder for {self.path} is not open")
        if self._error is not None:  # the writer failed: keep the loop running, the session stops at check()
            self.dropped[topic] += 1
            return False
        expected = self._channels.types.get(topic)
        if expected is not type(message):
            self._channels.check_type(topic, message)
        if topic in self._rows:  # what its rows gathered goes first: a topic's messages stay in order
            self.hand_over(self._rows[topic])
        if self._inline:
            self._write_inline(topic, message, t_ns)
            return True
        depth = len(self._queue)
        if depth >= self.config.queue_size:
            self._drop(topic)
            return False
        if depth > self.max_queue_depth:
            self.max_queue_depth = depth
        self._queue.append((topic, message, t_ns))
        self._overdue()
        return True

    def check(self) -> None:
        """RecorderError once the writer has failed (a full disk, the file gone). Sessions call it between
        probes: a failed write never raises inside the control loop, where it could skip the retract."""
        if self._error is not None:
            raise RecorderError(f"writing {self.path} failed: {self._error}; what was written is in {self.partial}: "
                                f"`footprobe recover {self.partial} -o FIXED.mcap`")

    def _sink_failed(self, record: logging.LogRecord) -> bool:
        """Foxglove's writer reports a failed write only as a log record per message: the first is the error."""
        if "McapError" in record.getMessage():
            if self._error is None:
                self._error = OSError(record.getMessage().removeprefix("error logging message: "))
            return False
        return True

    def write_deferred(self, topic: str, build: Callable[[], Sequence[Message]], t_ns: int, count: int = 1) -> bool:
        """Queue a function that builds the messages on the writer thread.

        For a real-time control loop: building protobuf messages costs the loop ~5 us each; deferred, it
        runs while the loop sleeps. `build` must only read values captured when it was made."""
        if self._closed or not self._open:
            raise RecorderError(f"recorder for {self.path} is not open")
        if self._error is not None:
            self.dropped[topic] += count
            return False
        if topic in self._rows:
            self.hand_over(self._rows[topic])
        if self._inline:
            expected = self._channels.types.get(topic)
            for message in build():
                if type(message) is not expected:
                    self._channels.check_type(topic, message)
                    expected = self._channels.types[topic]
                self._write_inline(topic, message, t_ns)
            return True
        if len(self._queue) >= self.config.queue_size:
            self._drop(topic, count)
            return False
        self._queue.append((_DEFERRED, topic, (build, t_ns)))
        self._overdue()
        return True

    def rows(self, topic: str, cls: type[Message], constant: dict[str, object] | None = None,
             repeat: dict[str, int] | int | None = None) -> Rows:
        """The topic's rows (`Rows.append`), made at the first call: the per-tick messages of the control loop,
        a fifth of a protobuf object's cost each. `constant`, `repeat`: see `logformat.rows.RowLayout`."""
        rows = self._rows.get(topic)
        if rows is not None:
            if rows.layout.cls is not cls:
                raise TypeError(f"topic {topic!r} has rows of {rows.layout.cls.DESCRIPTOR.full_name}")
            return rows
        if self._channels.types.get(topic) is not cls:
            self._channels.check_type(topic, cls())
        rows = self._rows[topic] = Rows(self, topic, RowLayout(cls, constant, repeat))
        return rows

    def write_in_idle(self) -> bool:
        """Real time on one thread: from now on every write waits in the queue until `idle(deadline)`, which the
        control loop calls in each period's slack (`rig.clock.WallClock`): no tick waits for a batch of rows
        being encoded, a message being built, a chunk being compressed or the file being flushed. The crash bound
        holds: a flush that the slack has not reached by the next interval is made at the next write. False
        (and nothing changes) for a threaded recorder: its thread writes the queue."""
        if self.config.threaded:
            return False
        self._inline, self._idle = False, True
        return True

    def idle(self, deadline: float) -> None:
        """Write what waits while `time.monotonic()` is before `deadline` (an item started just before it may
        end after), then flush if one is due. Nothing unless `write_in_idle` is on."""
        if not self._idle:
            return
        queue, clock = self._queue, time.monotonic
        if (now := clock()) >= self.next_flush:
            self.flush_due(now)
        while queue and clock() < deadline:
            self._handle_safely(queue.popleft())
        if self._flush_wanted and not queue and clock() < deadline:
            self._flush_now()

    def _overdue(self) -> None:
        """Idle mode, the loop without slack for a whole flush interval: the crash bound comes first."""
        if self._idle and time.monotonic() > self.next_flush + self.config.flush_interval_s:
            self._drain_queue()
            self._flush_now()
            self.next_flush = time.monotonic() + self.config.flush_interval_s

    def _drain_queue(self) -> None:
        if self._idle:
            while self._queue:
                self._handle_safely(self._queue.popleft())

    def _flush_now(self) -> None:
        self._flush_wanted = False
        if self._error is None:
            self._flush()

    def _handle_safely(self, item: tuple) -> None:
        if self._error is not None:
            return
        try:
            self._handle(item)
        except Exception as exc:  # as the writer thread: keep the loop running, reported at check() and close
            log.exception("recorder writer failed")
            self._error = exc

    def hand_over_rows(self) -> None:
        """Every topic's gathered rows to the writer now (so `written` counts them; idle mode: written too)."""
        for rows in self._rows.values():
            self.hand_over(rows)
        if self._idle:
            self._drain_queue()

    def flush_due(self, now: float) -> None:
        """The crash bound, at least every flush_interval_s: every topic's gathered rows handed over, and inline
        the file flushed (the writer thread flushes on its own clock)."""
        self.next_flush = now + self.config.flush_interval_s
        for rows in self._rows.values():
            self.hand_over(rows)
        if self._inline and self._error is None:
            self._flush()
        self._flush_wanted = self._idle

    def hand_over(self, rows: Rows) -> None:
        """A topic's gathered rows to the writer (inline: written now)."""
        if not rows.count:
            return
        batch = rows.take()
        if self._inline:
            self._write_rows(rows, *batch)
        elif len(self._queue) >= self.config.queue_size:
            self._drop(rows.topic, len(batch[0]))
        else:
            self._queue.append((_ROWS, rows, batch))
            self._overdue()

    def _write_rows(self, rows: Rows, stamps: np.ndarray, logs: np.ndarray, floats: np.ndarray,
                    ints: np.ndarray) -> None:
        if self._error is not None:
            self.dropped[rows.topic] += len(stamps)
            return
        try:
            self._channels.write_rows(rows, stamps, logs, floats, ints)
        except ValueError as exc:  # a value its field cannot carry: a bug upstream; the session stops at check()
            self._error = exc
            self.dropped[rows.topic] += len(stamps)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """One metadata record. Names are unique in a log (readers key records by name): a second record of a
        name is refused."""
        if name in self._metadata_names:
            raise RecorderError(f"{self.path} already has a metadata record {name!r}")
        self._metadata_names.add(name)
        self._submit((_METADATA, name, {k: str(v) for k, v in data.items()}))

    def unique_metadata_name(self, name: str) -> str:
        """`name`, or `name.2`, `name.3`, ... when it is taken (e.g. one terrain record per incline angle)."""
        k = 1
        candidate = name
        while candidate in self._metadata_names:
            k += 1
            candidate = f"{name}.{k}"
        return candidate

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.write_metadata(name, with_crc(name, data))

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream",
               t_ns: int | None = None) -> None:
        self._submit((_ATTACHMENT, name, (bytes(data), media_type, t_ns or time.time_ns())))

    def _submit(self, item: tuple) -> None:
        if self._inline and self._open:
            self._handle(item)
        else:
            self._queue.append(item)

    def _write_inline(self, topic: str, message: Message, t_ns: int | None) -> None:
        if self._error is not None:
            return
        self._channels.write_message(topic, message, t_ns)
        now = time.monotonic()
        if now >= self.next_flush:  # the crash guarantee holds inline too: at least every flush_interval_s
            self.flush_due(now)

    def _flush(self) -> None:
        try:
            self._writer.flush()
        except RuntimeError as exc:  # the Rust writer reports failed writes on flush
            log.error("recorder: writing %s failed: %s", self.path, exc)
            self._error = exc

    @property
    def context(self) -> foxglove.Context:
        """The log's foxglove context: a Foxglove WebSocket server started on it streams every channel live."""
        if not self._open:
            raise RecorderError(f"recorder for {self.path} is not open")
        return self._context

    def add_tap(self, tap: Callable[[str, Message, int], None]) -> None:
        """Call `tap(topic, message, log_time_ns)` with every message as it is written (a live view). It runs
        on the writing thread: it must only hand the message on, never block."""
        self._channels.taps.append(tap)

    @property
    def written(self) -> Counter[str]:
        """Messages written so far, per topic."""
        return self._channels.written()

    def summary(self) -> dict[str, str]:
        return {
            "messages_written": str(self.written.total()),
            "messages_dropped": str(self.dropped.total()),
            "dropped_by_topic": json.dumps(dict(self.dropped)),
            "max_queue_depth": str(self.max_queue_depth),
            "queue_size": str(self.config.queue_size),
        }

    def _drop(self, topic: str, count: int = 1) -> None:
        if count:
            self.dropped[topic] += count
        n = self.dropped.total()
        if n == 1 or n % 1000 == 0:
            log.warning("recorder queue full (%d): %d messages dropped so far", self.config.queue_size, n)

    # -- writer thread -----------------------------------------------------------------------
    def _run(self) -> None:
        interval = self.config.flush_interval_s
        next_flush = time.monotonic() + interval
        pending = False
        popleft = self._queue.popleft
        while True:
            try:
                item = popleft()
            except IndexError:
                if self._stopping:
                    return
                time.sleep(_IDLE_S)
                item = None
            if item is not None and self._error is None:
                self._handle_safely(item)  # keeps draining so producers never block; reported at close
                pending = True
            now = time.monotonic()
            if now >= next_flush:
                if pending and self._error is None:
                    self._flush()
                    pending = False
                next_flush = now + interval

    def _handle(self, item: tuple) -> None:
        kind = item[0]
        if kind is _DEFERRED:
            build, t_ns = item[2]
            for message in build():
                self._channels.check_type(item[1], message)
                self._channels.write_message(item[1], message, t_ns)
        elif kind is _ROWS:
            self._write_rows(item[1], *item[2])
        elif kind is _METADATA:
            self._write_metadata(item[1], item[2])
        elif kind is _ATTACHMENT:
            data, media_type, t_ns = item[2]
            self._writer.attach(log_time=t_ns, create_time=t_ns, name=item[1], media_type=media_type, data=data)
        else:
            self._channels.write_message(*item)

    def _write_header_records(self) -> None:
        now = time.time_ns()
        self._write_metadata("footprobe.software", software_metadata())
        if self._rig_config is not None:
            text = self._rig_config.model_dump_json(indent=2)
            self._write_metadata("footprobe.config", {"model": type(self._rig_config).__name__, "json": text})
            self._writer.attach(log_time=now, create_time=now, name="rig_config.json", media_type="application/json",
                                data=text.encode())
        self._channels.write_message("/session", session_message(self._session, now), None)

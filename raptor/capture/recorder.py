"""The recorder: a :class:`drivers.transport.Tap` that writes every serial byte to MCAP files.

Contract for the control loop: every entry point (``on_rx``, ``on_tx``, ``on_event``,
``log_json``, ``set_device_info``) only appends a tuple to an in-memory queue, never touches the
disk and never raises. One writer thread drains the queue every ``flush_period_s`` (wall clock),
encodes, writes a compressed, CRC'd MCAP chunk and flushes it to the OS, so a ``kill -9`` loses at
most that period; ``fsync`` every ``fsync_period_s`` bounds the loss on power failure. A thread is
the one exception to the single-loop rule here because regular files have no non-blocking I/O:
an SD card that stalls for a second must stall the writer, not the control loop.

A disk error (full card, card gone) is counted, recording stops, and the robot carries on; the
queue is bounded too (``max_pending_records``), so a stalled card costs dropped records, counted,
never unbounded memory. Files rotate by size and by loop-time span, and the oldest captures with
the same prefix are deleted to respect ``max_total_bytes`` and ``max_files``.
"""

from __future__ import annotations

import asyncio
import atexit
import base64
import collections
import dataclasses
import json
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import CompressionType, Writer

from drivers.transport import TapEvent
from raptor import __version__
from raptor.capture import format as fmt

_RX, _TX, _EVENT, _JSON, _META = range(5)
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE}


@dataclass(frozen=True)
class RecorderConfig:
    """Where and how much to record. Sizes in bytes, periods in seconds."""

    directory: Path
    prefix: str = "raptor"
    max_file_bytes: int = 64 << 20
    max_file_s: float = 900.0
    max_total_bytes: int = 2 << 30
    max_files: int = 200
    flush_period_s: float = 0.25
    fsync_period_s: float = 2.0
    max_pending_records: int = 500_000
    compression: str = "zstd"

    def __post_init__(self) -> None:
        if self.compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}")
        if not 0.0 < self.flush_period_s <= 1.0:
            raise ValueError("flush_period_s must be in (0, 1] so a crash loses at most 1 s")
        for name in ("max_file_bytes", "max_total_bytes", "max_files", "max_pending_records"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")
        if self.max_file_s <= 0 or self.fsync_period_s < 0:
            raise ValueError("max_file_s must be > 0 and fsync_period_s >= 0")


@dataclass(frozen=True)
class RecorderStats:
    records_written: int
    bytes_written: int
    files_written: int
    dropped_records: int
    disk_errors: int
    encode_errors: int
    error: str | None
    recording: bool
    current_path: str | None


class _File:
    """One open MCAP file: the writer and the ids of the channels registered in it."""

    def __init__(self, path: Path, compression: CompressionType) -> None:
        self.path = path
        self.stream: BinaryIO = open(path, "wb")  # noqa: SIM115 - closed in finish()
        self.writer = Writer(self.stream, compression=compression, chunk_size=1 << 22)
        self.writer.start(profile=fmt.PROFILE, library=f"raptor/{__version__}")
        self.channels: dict[str, int] = {}
        self.schemas: dict[str, int] = {}
        self.first_t_ns: int | None = None
        self.last_t_ns = 0
        self.messages = 0

    def channel(self, topic: str, schema: dict[str, Any], metadata: dict[str, str]) -> int:
        cid = self.channels.get(topic)
        if cid is None:
            title = str(schema.get("title", topic))
            sid = self.schemas.get(title)
            if sid is None:
                sid = self.writer.register_schema(title, "jsonschema", fmt.schema_bytes(schema))
                self.schemas[title] = sid
            cid = self.writer.register_channel(topic, "json", sid, metadata)
            self.channels[topic] = cid
        return cid

    def flush_chunk(self) -> None:
        # The mcap writer closes a chunk only when it is full; a timed flush needs it now.
        self.writer._Writer__finalize_chunk()  # type: ignore[attr-defined]
        self.stream.flush()

    def finish(self) -> None:
        try:
            self.writer.finish()
        finally:
            self.stream.close()


class Recorder:
    """Records serial traffic, events and decoded channels; see the module docstring.

    Use as ``with Recorder(cfg, runtime_config=...) as rec:`` inside the running loop (the start
    time is the loop's time), or call :meth:`start` and :meth:`close` yourself.
    """

    def __init__(
        self,
        config: RecorderConfig,
        *,
        runtime_config: Mapping[str, Any] | None = None,
        software_version: str = __version__,
        header_extra: Mapping[str, str] | None = None,
        config_text: str | None = None,
    ) -> None:
        self.config = config
        self._runtime_config = json.dumps(runtime_config or {}, sort_keys=True, default=str)
        self._config_text = config_text
        self._software_version = software_version
        self._header_extra = dict(header_extra or {})
        self._queue: collections.deque[tuple[int, str, float, Any]] = collections.deque()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._stopped = True
        self._closing = False
        self._opened_ports: set[str] = set()
        self._loop_start_ns: int | None = None
        self._wall_start_ns = 0
        self._run_stamp = ""
        # Written only by the writer thread; read by stats().
        self._file: _File | None = None
        self._file_index = 0
        self._seq: dict[str, int] = {}
        self._devices: dict[str, dict[str, str]] = {}
        self._records_written = 0
        self._bytes_closed = 0
        self._files_written = 0
        self._dropped = 0
        self._disk_errors = 0
        self._encode_errors = 0
        self._error: str | None = None

    # -- lifecycle -------------------------------------------------------------------------

    def start(self, t_s: float | None = None) -> None:
        """Start the writer. The capture's start is ``t_s``, else the running loop's time, else
        (started before the loop exists) the time of the first record."""
        if t_s is None:
            try:
                t_s = asyncio.get_running_loop().time()
            except RuntimeError:
                t_s = None
        if t_s is not None:
            self._anchor(t_s)
        try:
            self.config.directory.mkdir(parents=True, exist_ok=True)
            self._apply_retention(reserve_files=1)
        except OSError as exc:
            self._fail(exc)
            return
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="raptor-recorder", daemon=True)
        self._thread.start()
        atexit.register(self.close)

    def _anchor(self, t_s: float) -> None:
        self._wall_start_ns = time.time_ns()
        self._run_stamp = datetime.fromtimestamp(self._wall_start_ns / 1e9, UTC).strftime(
            "%Y%m%dT%H%M%S.%fZ")
        self._loop_start_ns = round(t_s * 1e9)

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, finish the file (its index and summary) and stop the writer."""
        atexit.unregister(self.close)
        self._closing = True
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        self._stopped = True

    def __enter__(self) -> Recorder:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the control loop's side (never blocks, never raises) --------------------------------

    def _put(self, item: tuple[int, str, float, Any]) -> None:
        if self._stopped:
            return
        if len(self._queue) >= self.config.max_pending_records:
            self._dropped += 1
            return
        if self._loop_start_ns is None and item[0] != _META:
            self._anchor(item[2])
        self._queue.append(item)

    def on_rx(self, port: str, data: bytes, t_s: float) -> None:
        self._put((_RX, port, t_s, data))

    def on_tx(self, port: str, data: bytes, t_s: float) -> None:
        self._put((_TX, port, t_s, data))

    def on_event(self, port: str, event: TapEvent, detail: str, t_s: float) -> None:
        kind = fmt.Kind(event.value)
        if kind is fmt.Kind.OPEN:
            if port in self._opened_ports:
                kind = fmt.Kind.RECONNECT
            self._opened_ports.add(port)
        self._put((_EVENT, port, t_s, (kind, detail)))

    def log_json(self, topic: str, obj: Any, t_s: float) -> None:
        """Record a decoded value (``/tick``, ``/mission``, ...) at loop time t_s; JSON-able."""
        try:
            data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
        except (TypeError, ValueError):
            self._encode_errors += 1
            return
        self._put((_JSON, topic, t_s, data))

    def set_device_info(self, port: str, **info: object) -> None:
        """Add facts learnt after connecting (``firmware=...``); repeated in rotated files."""
        self._put((_META, port, 0.0, {k: str(v) for k, v in info.items()}))

    def request_flush(self) -> None:
        """Write what is queued now rather than at the next period (e.g. on a mission event)."""
        self._wake.set()

    def stats(self) -> RecorderStats:
        f = self._file
        return RecorderStats(
            records_written=self._records_written,
            bytes_written=self._bytes_closed + (_tell(f) if f else 0),
            files_written=self._files_written,
            dropped_records=self._dropped,
            disk_errors=self._disk_errors,
            encode_errors=self._encode_errors,
            error=self._error,
            recording=not self._stopped,
            current_path=str(f.path) if f else None,
        )

    # -- the writer thread -----------------------------------------------------------------

    def _run(self) -> None:
        next_fsync = time.monotonic() + self.config.fsync_period_s
        while True:
            self._wake.wait(self.config.flush_period_s)
            self._wake.clear()
            closing = self._closing
            try:
                if self._file is None:
                    if self._loop_start_ns is None:
                        if closing:
                            self._stopped = True
                            return
                        continue
                    self._open_file()
                self._write_batch()
                f = self._file
                assert f is not None
                f.flush_chunk()
                if self.config.fsync_period_s and time.monotonic() >= next_fsync:
                    os.fsync(f.stream.fileno())
                    next_fsync = time.monotonic() + self.config.fsync_period_s
                if closing:
                    self._finish_file()
                    self._stopped = True
                    return
                if self._should_rotate(f):
                    self._finish_file()
                    self._file_index += 1
                    self._apply_retention(reserve_files=1)
                    self._open_file()
            except Exception as exc:  # the robot must outlive any recorder fault
                self._fail(exc)
                return

    def _write_batch(self) -> None:
        q = self._queue
        f = self._file
        assert f is not None
        serial_schema = fmt.SERIAL_SCHEMA
        wall0, loop0 = self._wall_start_ns, self._loop_start_ns or 0
        for _ in range(len(q)):
            code, name, t_s, payload = q.popleft()
            if code == _META:
                self._add_device_info(f, name, payload)
                continue
            t_ns = round(t_s * 1e9)
            if code == _JSON:
                topic = name
                cid = f.channel(topic, fmt.KNOWN_SCHEMAS.get(topic, fmt.GENERIC_SCHEMA), {})
                data = payload
            else:
                topic = fmt.SERIAL_PREFIX + name
                cid = f.channels.get(topic) or f.channel(
                    topic, serial_schema, {"port": name, **self._devices.get(name, {})})
                if code == _RX:
                    data = b'{"kind":"rx","data":"' + base64.b64encode(payload) + b'"}'
                elif code == _TX:
                    data = b'{"kind":"tx","data":"' + base64.b64encode(payload) + b'"}'
                else:
                    kind, detail = payload
                    data = json.dumps({"kind": kind.value, "detail": detail}).encode()
            seq = self._seq.get(topic, 0)
            self._seq[topic] = seq + 1
            log_ns = max(0, wall0 + t_ns - loop0)
            f.writer.add_message(cid, log_ns, data, t_ns, seq & 0xFFFFFFFF)
            if f.first_t_ns is None:
                f.first_t_ns = t_ns
            f.last_t_ns = t_ns
            f.messages += 1
            self._records_written += 1

    def _add_device_info(self, f: _File, port: str, info: dict[str, str]) -> None:
        merged = self._devices.setdefault(port, {})
        merged.update(info)
        f.writer.add_metadata(fmt.DEVICE_PREFIX + port, dict(merged))

    def _should_rotate(self, f: _File) -> bool:
        if _tell(f) >= self.config.max_file_bytes:
            return True
        span_ns = f.last_t_ns - (f.first_t_ns if f.first_t_ns is not None else f.last_t_ns)
        return span_ns >= self.config.max_file_s * 1e9

    def _open_file(self) -> None:
        name = f"{self.config.prefix}-{self._run_stamp}-{self._file_index:04d}{fmt.FILE_SUFFIX}"
        f = _File(self.config.directory / name, _COMPRESSION[self.config.compression])
        assert self._loop_start_ns is not None
        header = fmt.Header(
            wall_start_ns=self._wall_start_ns,
            wall_start_iso=datetime.fromtimestamp(self._wall_start_ns / 1e9, UTC).isoformat(),
            loop_start_ns=self._loop_start_ns,
            software_version=self._software_version,
            format_version=fmt.FORMAT_VERSION,
            file_index=self._file_index,
            extra=self._header_extra,
        )
        f.writer.add_metadata(fmt.HEADER_NAME, header.to_metadata())
        config = {"json": self._runtime_config}
        if self._config_text is not None:
            config["text"] = self._config_text
        f.writer.add_metadata(fmt.CONFIG_NAME, config)
        for port, info in self._devices.items():
            f.writer.add_metadata(fmt.DEVICE_PREFIX + port, dict(info))
        f.stream.flush()
        self._file = f

    def _finish_file(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        f.finish()
        self._bytes_closed += f.path.stat().st_size
        self._files_written += 1

    def _apply_retention(self, reserve_files: int) -> None:
        """Delete the oldest captures of this prefix until the limits leave room for a new one."""
        current = self._file.path if self._file else None
        files = sorted(p for p in self.config.directory.glob(
            f"{self.config.prefix}-*{fmt.FILE_SUFFIX}") if p != current)
        sizes = {p: p.stat().st_size for p in files}
        total = sum(sizes.values())
        budget_bytes = self.config.max_total_bytes - self.config.max_file_bytes
        while files and (len(files) + reserve_files > self.config.max_files
                         or total > budget_bytes):
            oldest = files.pop(0)
            oldest.unlink(missing_ok=True)
            total -= sizes[oldest]

    def _fail(self, exc: BaseException) -> None:
        self._disk_errors += 1
        self._error = f"{type(exc).__name__}: {exc}"
        self._stopped = True
        self._queue.clear()
        f, self._file = self._file, None
        if f is not None:
            try:
                f.stream.close()
            except OSError:
                pass


def _tell(f: _File) -> int:
    try:
        return f.stream.tell()
    except (OSError, ValueError):
        return 0


def open_recorder(cfg: Any) -> Recorder:
    """A started recorder for a runtime config (:class:`raptor.config.Config`).

    Its ``[capture]`` section gives the directory and limits; the header keeps the parsed config
    and the config file's text, so a replay can run with exactly the recorded configuration.
    Started before the event loop exists, the capture starts at the first record's loop time.
    """
    cc = cfg.capture
    rc = RecorderConfig(
        Path(cc.directory),
        max_file_bytes=max(1, int(cc.max_file_mb * 1e6)),
        max_file_s=float(cc.max_file_s),
        max_total_bytes=max(1, int(cc.retention_mb * 1e6)),
    )
    path = getattr(cfg, "path", None)
    try:
        text = Path(path).read_text() if path else None
    except OSError:
        text = None
    values = (dataclasses.asdict(cfg) if dataclasses.is_dataclass(cfg)
              and not isinstance(cfg, type) else dict(cfg))
    rec = Recorder(rc, runtime_config=values, config_text=text,
                   header_extra={"config_path": str(path)} if path else None)
    rec.start()
    return rec

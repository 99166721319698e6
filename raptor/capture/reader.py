"""Reading captures back, including files a crash left without an end.

The reader walks the MCAP records itself instead of trusting the summary at the end of the file,
because a recorder killed with ``kill -9`` or a power cut leaves no summary. What it cannot read is
reported as a :class:`Problem` (file, byte offset, what was wrong) and everything before it — and,
for a chunk whose CRC fails while the framing around it is intact, everything after it — is read.
"""

from __future__ import annotations

import base64
import binascii
import io
import json
import struct
import zlib
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata
from mcap.stream_reader import get_chunk_data_stream

from raptor.capture import format as fmt
from raptor.errors import RaptorError

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
_KNOWN_OPCODES = {int(op) for op in Opcode}
_FAST_KINDS = {b"rx": fmt.Kind.RX, b"tx": fmt.Kind.TX}
_RECORD_HEADER = struct.Struct("<BQ")
_MESSAGE_HEADER = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


class CaptureError(RaptorError):
    """A file is not a capture at all (missing, unreadable, not MCAP)."""


@dataclass(frozen=True)
class Problem:
    """Something in a capture file that could not be read; the rest of the file was."""

    path: str
    offset: int
    message: str

    def __str__(self) -> str:
        return f"{self.path}: byte {self.offset}: {self.message}"


@dataclass(frozen=True)
class MetadataItem:
    name: str
    data: dict[str, str]


Item = fmt.SerialRecord | fmt.JsonRecord | MetadataItem


def iter_file(path: str | Path, problems: list[Problem]) -> Iterator[Item]:
    """Yield the records of one file in the order they were written; append problems found."""
    path = Path(path)
    try:
        buf = path.read_bytes()
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read: {exc.strerror}") from exc
    if buf[: len(MAGIC)] != MAGIC:
        raise CaptureError(f"{path}: not an MCAP capture (bad magic)")
    walker = _Walker(str(path), problems)
    yield from walker.walk(buf)


class _Walker:
    def __init__(self, path: str, problems: list[Problem]) -> None:
        self.path = path
        self.problems = problems
        self.channels: dict[int, Channel] = {}
        #: each channel's port (None: not a serial channel), looked up once per channel
        self.ports: dict[int, str | None] = {}
        self.unknown_channel_messages = 0

    def add_channel(self, ch: Channel) -> None:
        self.channels[ch.id] = ch
        self.ports[ch.id] = fmt.port_of_topic(ch.topic)

    def problem(self, offset: int, message: str) -> None:
        self.problems.append(Problem(self.path, offset, message))

    def walk(self, buf: bytes) -> Iterator[Item]:
        pos, size = len(MAGIC), len(buf)
        while True:
            if pos == size:
                self.problem(pos, "file ends without a footer (the writer did not finish: "
                                  "crash or power loss); everything before was read")
                break
            if size - pos < 9:
                self.problem(pos, f"truncated record header ({size - pos} of 9 bytes)")
                break
            opcode = buf[pos]
            (length,) = struct.unpack_from("<Q", buf, pos + 1)
            if opcode not in _KNOWN_OPCODES:
                self.problem(pos, f"corrupt data (unknown record opcode 0x{opcode:02x}); "
                                  f"{size - pos} bytes from here not read")
                break
            end = pos + 9 + length
            if end > size:
                self.problem(pos, f"truncated {Opcode(opcode).name} record: needs {length} "
                                  f"bytes, the file has {size - pos - 9}")
                break
            body = buf[pos + 9 : end]
            try:
                yield from self.record(opcode, body, pos)
            except (ValueError, KeyError, struct.error, UnicodeDecodeError,
                    binascii.Error, zlib.error, McapError, OverflowError) as exc:
                self.problem(pos, f"corrupt {Opcode(opcode).name} record skipped: {exc}")
            pos = end
            if opcode == Opcode.FOOTER:
                break
        if self.unknown_channel_messages:
            self.problem(pos, f"{self.unknown_channel_messages} messages on channels whose "
                              "definition was lost were skipped")

    def record(self, opcode: int, body: bytes, offset: int) -> Iterator[Item]:
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.CHUNK:
            yield from self.chunk(Chunk.read(stream), offset)
        elif opcode == Opcode.METADATA:
            md = Metadata.read(stream)
            yield MetadataItem(md.name, dict(md.metadata))
        elif opcode == Opcode.CHANNEL:
            self.add_channel(Channel.read(stream))
        elif opcode == Opcode.MESSAGE:
            msg = Message.read(stream, len(body))
            item = self.message(msg.channel_id, msg.sequence, msg.publish_time, msg.data)
            if item is not None:
                yield item

    def chunk(self, chunk: Chunk, offset: int) -> Iterator[Item]:
        try:
            stream, length = get_chunk_data_stream(chunk, validate_crc=True)
        except Exception as exc:  # CRC and every decompressor's own error type
            self.problem(offset, f"corrupt chunk skipped ({type(exc).__name__}: {exc})")
            return
        # The records are unpacked straight from the chunk's bytes: through the mcap
        # library's stream, reading a capture took as long as replaying it.
        data = stream.read(length)
        pos = 0
        while pos < length:
            opcode, rec_len = _RECORD_HEADER.unpack_from(data, pos)
            pos += 9
            end = pos + rec_len
            if end > length:
                raise ValueError(f"record of {rec_len} bytes overruns its chunk")
            if opcode == Opcode.MESSAGE:
                channel_id, sequence, _, publish_time = _MESSAGE_HEADER.unpack_from(data, pos)
                item = self.message(channel_id, sequence, publish_time, data[pos + 22 : end])
                if item is not None:
                    yield item
            elif opcode == Opcode.CHANNEL:
                self.add_channel(Channel.read(ReadDataStream(io.BytesIO(data[pos:end]))))
            pos = end

    def message(self, channel_id: int, sequence: int, publish_time: int,
                d: bytes) -> Item | None:
        if channel_id not in self.ports:
            self.unknown_channel_messages += 1
            return None
        port = self.ports[channel_id]
        if port is not None and d[9:11] in _FAST_KINDS and d[:9] == b'{"kind":"' and \
                d[11:21] == b'","data":"' and d[-2:] == b'"}':
            # The recorder's own rx/tx layout: skip the JSON parser, 3× faster to read
            # (a2b_base64 strict is what b64decode(validate=True) calls, without its wrapper)
            return fmt.SerialRecord(port, _FAST_KINDS[d[9:11]], publish_time, sequence,
                                    binascii.a2b_base64(d[21:-2], strict_mode=True))
        obj = json.loads(d)
        if port is None:
            return fmt.JsonRecord(self.channels[channel_id].topic, publish_time, sequence, obj)
        kind = fmt.Kind(obj["kind"])
        data = base64.b64decode(obj["data"], validate=True) if "data" in obj else b""
        return fmt.SerialRecord(port, kind, publish_time, sequence, data,
                                obj.get("detail", ""))


@dataclass
class Capture:
    """A whole capture (one file or the files of a rotated run), in memory, in write order."""

    files: list[Path]
    header: fmt.Header | None = None
    config: dict[str, Any] = field(default_factory=dict)
    config_text: str | None = None
    devices: dict[str, dict[str, str]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    serial: list[fmt.SerialRecord] = field(default_factory=list)
    json: list[fmt.JsonRecord] = field(default_factory=list)
    problems: list[Problem] = field(default_factory=list)

    @property
    def ports(self) -> list[str]:
        return sorted({r.port for r in self.serial})

    def port_records(self, port: str) -> list[fmt.SerialRecord]:
        return [r for r in self.serial if r.port == port]

    @property
    def start_ns(self) -> int:
        """The loop time the recording started at (the first record's if there is no header)."""
        if self.header is not None:
            return self.header.loop_start_ns
        times = [r.t_ns for r in self.serial] + [r.t_ns for r in self.json]
        return min(times, default=0)

    @property
    def end_ns(self) -> int:
        """The loop time of the last record."""
        return max(max((r.t_ns for r in self.serial), default=self.start_ns),
                   max((r.t_ns for r in self.json), default=self.start_ns))


def capture_files(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """The files of a capture: given files in order; a directory means its ``*.mcap`` by name."""
    if isinstance(paths, str | Path):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        out += sorted(p.glob(f"*{fmt.FILE_SUFFIX}")) if p.is_dir() else [p]
    if not out:
        raise CaptureError(f"no capture files in {', '.join(map(str, paths)) or '(nothing)'}")
    return out


def read_capture(paths: str | Path | Sequence[str | Path]) -> Capture:
    """Read one capture file, the files of a rotated run, or a directory of them."""
    files = capture_files(paths)
    cap = Capture(files=files)
    for path in files:
        for item in iter_file(path, cap.problems):
            if isinstance(item, fmt.SerialRecord):
                cap.serial.append(item)
            elif isinstance(item, fmt.JsonRecord):
                cap.json.append(item)
            else:
                _apply_metadata(cap, item)
    return cap


def _apply_metadata(cap: Capture, item: MetadataItem) -> None:
    cap.metadata[item.name] = item.data
    if item.name == fmt.HEADER_NAME:
        if cap.header is None:
            try:
                cap.header = fmt.Header.from_metadata(item.data)
            except (ValueError, KeyError) as exc:
                cap.problems.append(Problem(str(cap.files[0]), 0, f"corrupt header: {exc!r:.99}"))
    elif item.name == fmt.CONFIG_NAME:
        cap.config_text = item.data.get("text")
        try:
            cap.config = json.loads(item.data.get("json", "{}"))
        except json.JSONDecodeError as exc:
            cap.problems.append(Problem(str(cap.files[0]), 0, f"config is not JSON: {exc}"))
    elif item.name.startswith(fmt.DEVICE_PREFIX):
        cap.devices.setdefault(item.name[len(fmt.DEVICE_PREFIX):], {}).update(item.data)

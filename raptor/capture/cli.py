"""``raptor capture info|dump|extract|import``: look into serial captures without the runtime.

* ``info FILE...``: ports, duration, bytes and chunks per direction, events and errors, frames
  (via the device codecs when present), decoded topics, and any damage found.
* ``dump FILE... [--port P] [--topic T] [--from S] [--to S] [--decode] [--csv]``: one line per
  record, time in seconds since the capture's start, hex bytes, and decoded frames with
  ``--decode`` (hedgehog frames; RoboClaw requests and, paired with them, their replies);
  ``--topic /pose`` (``/tick``, ``/cmd``, ``/mission/state``, …) prints a decoded channel as
  ``key=value`` lines, or with ``--csv`` as a table with one column per (flattened) field.
* ``extract FILE... --port P [--direction rx|tx] -o OUT``: one port's raw byte stream.
* ``import --marvelmind FILE.bin -o OUT.mcap [--rate-hz R]``: a raw hedgehog dump as a capture.
* ``plot FILE... -o DIR``: PNG figures of the run (``raptor.capture.plot``).

FILE may be several files of a rotated run or a directory of them. Port names are the capture's
(``roboclaw_front``); the device-file spelling ``roboclaw-front`` is accepted for them.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

from raptor.errors import RaptorError, UsageError

MAX_RATE_HZ = 10_000.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="capture_command", metavar="ACTION", required=True)
    p = sub.add_parser("info", help="summary: ports, duration, bytes, frames, errors")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")

    p = sub.add_parser("dump", help="hex (and decoded) records, filtered by port and time")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--port", action="append", help="only this port (repeatable)")
    p.add_argument("--topic", action="append",
                   help="only this decoded channel, e.g. /pose, /tick, /cmd (repeatable)")
    p.add_argument("--csv", action="store_true",
                   help="with one --topic: CSV, one column per field, time first")
    p.add_argument("--from", dest="from_s", type=float, default=None, metavar="S",
                   help="from S seconds after the start")
    p.add_argument("--to", dest="to_s", type=float, default=None, metavar="S",
                   help="up to S seconds after the start")
    p.add_argument("--decode", action="store_true", help="also print decoded frames")

    p = sub.add_parser("extract", help="write one port's raw rx or tx byte stream")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("--port", required=True)
    p.add_argument("--direction", choices=("rx", "tx"), default="rx")
    p.add_argument("-o", "--output", required=True, type=Path)

    p = sub.add_parser("import", help="turn a raw device dump into a capture")
    p.add_argument("--marvelmind", required=True, type=Path, metavar="FILE.bin",
                   help="raw bytes from a Marvelmind hedgehog")
    p.add_argument("-o", "--output", required=True, type=Path, metavar="OUT.mcap")
    p.add_argument("--rate-hz", type=float, default=16.0,
                   help="synthetic frame rate: frame k is stamped k/rate s (default 16)")
    p.add_argument("--port", default="hedgehog", help="port name in the capture")

    p = sub.add_parser("plot", help="PNG figures: trajectory, speeds, estimator health")
    p.add_argument("files", nargs="+", metavar="FILE")
    p.add_argument("-o", "--output", required=True, type=Path, metavar="DIR",
                   help="folder for the PNG files (created if missing, its parent must exist)")


def run(args: argparse.Namespace) -> int:
    command = {"info": _info, "dump": _dump, "extract": _extract, "import": _import,
               "plot": _plot}[args.capture_command]
    return command(args)


def _load(files: list[str]):
    from raptor.capture.reader import read_capture

    cap = read_capture(files)
    for p in cap.problems:
        print(f"warning: {p}", file=sys.stderr)
    return cap


def resolve_port(ports: list[str], port: str) -> str:
    """The capture's name for ``port``: as given, or with ``-`` and ``_`` swapped (the
    simulator and the device files spell ``roboclaw-front``, the capture ``roboclaw_front``)."""
    if port in ports:
        return port
    for alias in (port.replace("-", "_"), port.replace("_", "-")):
        if alias in ports:
            return alias
    raise UsageError("--port", f"no port {port!r} in the capture; it has "
                               f"{', '.join(ports) or 'none'}")


def _output_file(path: Path) -> None:
    """Refuse, before any work, an output path that cannot be written as a file."""
    if path.is_dir():
        raise UsageError("-o", f"{path} is a folder; give a file name")
    parent = path.parent
    if not parent.is_dir():
        raise UsageError("-o", f"folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise UsageError("-o", f"folder {parent} is not writable")


def summarise(cap) -> dict:
    """The figures ``info`` prints, as a JSON-able dict."""
    from raptor.capture import format as fmt
    from raptor.capture.frames import Decoder, decoder_factory

    make_decoder = decoder_factory(cap.devices)
    ports: dict[str, dict] = {}
    decoders: dict[str, Decoder] = {}
    for r in cap.serial:
        s = ports.setdefault(r.port, {"rx_chunks": 0, "rx_bytes": 0, "tx_chunks": 0,
                                      "tx_bytes": 0, "events": {}, "errors": []})
        dec = decoders.get(r.port) or decoders.setdefault(r.port, make_decoder(r.port))
        if r.kind is fmt.Kind.RX:
            s["rx_chunks"] += 1
            s["rx_bytes"] += len(r.data)
            dec.rx(r.data)
        elif r.kind is fmt.Kind.TX:
            s["tx_chunks"] += 1
            s["tx_bytes"] += len(r.data)
            dec.tx(r.data)
        else:
            s["events"][r.kind.value] = s["events"].get(r.kind.value, 0) + 1
            if r.kind is fmt.Kind.ERROR:
                s["errors"].append({"t_s": round((r.t_ns - cap.start_ns) / 1e9, 6),
                                    "detail": r.detail})
    for port, s in ports.items():
        dec = decoders[port]
        s["device"] = dec.device
        s["frames"] = ({c.direction: {"frames": c.frames, "errors": c.errors}
                        for c in dec.counts()} if dec.available else None)
        s["device_info"] = cap.devices.get(port, {})
    topics: dict[str, int] = {}
    for j in cap.json:
        topics[j.topic] = topics.get(j.topic, 0) + 1
    h = cap.header
    return {
        "files": [str(f) for f in cap.files],
        "wall_start": h.wall_start_iso if h else None,
        "software_version": h.software_version if h else None,
        "format_version": h.format_version if h else None,
        "duration_s": round((cap.end_ns - cap.start_ns) / 1e9, 6),
        "config_keys": sorted(cap.config),
        "ports": ports,
        "topics": topics,
        "problems": [str(p) for p in cap.problems],
    }


def _info(args: argparse.Namespace) -> int:
    from raptor.capture.reader import read_capture

    cap = read_capture(args.files)
    s = summarise(cap)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    print(f"files:     {', '.join(s['files'])}")
    print(f"started:   {s['wall_start'] or '?'} (software {s['software_version'] or '?'}, "
          f"format {s['format_version'] or '?'})")
    print(f"duration:  {s['duration_s']:.3f} s")
    print(f"config:    {', '.join(s['config_keys']) or '(empty)'}")
    w = max([len("port"), *map(len, s["ports"])]) + 2
    header = (f"{'port':<{w}}{'device':<12}{'rx chunks':>10}{'rx bytes':>10}{'tx chunks':>10}"
              f"{'tx bytes':>10}  events / frames")
    print(header)
    for port, p in sorted(s["ports"].items()):
        events = ", ".join(f"{k} {v}" for k, v in sorted(p["events"].items())) or "no events"
        if p["frames"] is None:
            frames = "frames: no codec" if p["device"] is None else \
                f"frames: {p['device']} codec not installed"
        else:
            frames = "; ".join(f"{d} frames {c['frames']} ({c['errors']} errors)"
                               for d, c in p["frames"].items())
        print(f"{port:<{w}}{p['device'] or '-':<12}{p['rx_chunks']:>10}{p['rx_bytes']:>10}"
              f"{p['tx_chunks']:>10}{p['tx_bytes']:>10}  {events}; {frames}")
        for k, v in sorted(p["device_info"].items()):
            print(f"{'':<{w}}{k}: {v}")
        for e in p["errors"]:
            print(f"{'':<{w}}error at {e['t_s']:.6f} s: {e['detail']}")
    for topic, n in sorted(s["topics"].items()):
        print(f"topic {topic}: {n} messages")
    for p in s["problems"]:
        print(f"problem: {p}")
    return 0


def _time_window(args: argparse.Namespace) -> tuple[float, float]:
    lo = -float("inf") if args.from_s is None else args.from_s
    hi = float("inf") if args.to_s is None else args.to_s
    if lo > hi:
        raise UsageError("--from", f"must not be after --to ({args.from_s} > {args.to_s})")
    return lo, hi


def _dump(args: argparse.Namespace) -> int:
    from raptor.capture import format as fmt
    from raptor.capture.frames import Decoder, decoder_factory

    lo, hi = _time_window(args)
    if args.csv and len(args.topic or []) != 1:
        raise UsageError("--csv", "needs exactly one --topic (each channel has its own columns)")
    if args.csv and args.port:
        raise UsageError("--csv", "is for a decoded channel (--topic), not --port")
    cap = _load(args.files)
    wanted = {resolve_port(cap.ports, p) for p in args.port} if args.port else None
    topics = None
    if args.topic:
        have = sorted({j.topic for j in cap.json})
        for t in args.topic:
            if t not in have:
                raise UsageError("--topic", f"no channel {t!r} in the capture; it has "
                                            f"{', '.join(have) or 'none'}")
        topics = set(args.topic)
    if args.csv:
        return _dump_csv(cap, args.topic[0], lo, hi)
    make_decoder = decoder_factory(cap.devices)
    decoders: dict[str, Decoder] = {}
    show_json = topics is not None or wanted is None
    show_serial = wanted is not None or topics is None
    items = sorted([*(cap.serial if show_serial else []),
                    *(cap.json if show_json else [])], key=lambda r: r.t_ns)
    w = max([14, *(len(p) + 1 for p in cap.ports), *(len(t) + 1 for t in topics or ())])
    out = sys.stdout
    for r in items:
        t = (r.t_ns - cap.start_ns) / 1e9
        if isinstance(r, fmt.JsonRecord):
            if lo <= t <= hi and (topics is None or r.topic in topics):
                body = (" ".join(f"{k}={_cell(v)}" for k, v in _flatten(r.obj).items())
                        if topics is not None else f"json {json.dumps(r.obj)}")
                out.write(f"{t:12.6f}  {r.topic:<{w}}{body}\n")
            continue
        if wanted is not None and r.port not in wanted:
            continue
        dec = decoders.get(r.port) or decoders.setdefault(r.port, make_decoder(r.port))
        frames = (dec.rx(r.data) if r.kind is fmt.Kind.RX else
                  dec.tx(r.data) if r.kind is fmt.Kind.TX else [])
        if not lo <= t <= hi:
            continue
        if r.kind.is_data:
            out.write(f"{t:12.6f}  {r.port:<{w}}{r.kind.value:<4} {len(r.data):4d}  "
                      f"{r.data.hex(' ')}\n")
        else:
            out.write(f"{t:12.6f}  {r.port:<{w}}{r.kind.value} {r.detail}\n")
        if args.decode:
            for f in frames:
                out.write(f"{'':14}{'':<{w}}= {f}\n")
    out.flush()
    return 0


def _flatten(obj: object, prefix: str = "") -> dict[str, object]:
    """``{"pose": [x, y, yaw]}`` → ``{"pose.0": x, ...}``; nested dicts as ``a.b``."""
    if isinstance(obj, dict):
        out: dict[str, object] = {}
        for k, v in obj.items():
            out.update(_flatten(v, f"{prefix}{k}."))
        return out if out or not prefix else {prefix[:-1]: ""}
    if isinstance(obj, list) and obj and all(not isinstance(v, dict | list) for v in obj) \
            and len(obj) <= 8:
        return {f"{prefix}{i}": v for i, v in enumerate(obj)}
    if isinstance(obj, list):
        return {prefix[:-1] or "value": json.dumps(obj)}
    return {prefix[:-1] or "value": obj}


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _dump_csv(cap, topic: str, lo: float, hi: float) -> int:
    import csv

    rows = []
    for j in cap.json:
        t = (j.t_ns - cap.start_ns) / 1e9
        if j.topic == topic and lo <= t <= hi:
            rows.append({"time_s": f"{t:.6f}", **_flatten(j.obj)})
    columns: dict[str, None] = {"time_s": None}
    for r in rows:
        columns.update(dict.fromkeys(r))
    writer = csv.DictWriter(sys.stdout, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: _cell(v) for k, v in r.items()})
    sys.stdout.flush()
    return 0


def _extract(args: argparse.Namespace) -> int:
    from raptor.capture import format as fmt

    _output_file(args.output)
    cap = _load(args.files)
    port = resolve_port(cap.ports, args.port)
    kind = fmt.Kind(args.direction)
    chunks = [r.data for r in cap.port_records(port) if r.kind is kind]
    data = b"".join(chunks)
    try:
        args.output.write_bytes(data)
    except OSError as exc:
        raise RaptorError(f"cannot write {args.output}: {exc.strerror or exc}") from exc
    print(f"wrote {len(data)} bytes ({len(chunks)} {args.direction} chunks of {port}) "
          f"to {args.output}")
    return 0


def split_marvelmind(data: bytes) -> list[bytes]:
    """Cut a raw hedgehog stream into one chunk per frame, by each frame's length byte.

    Only the framing is used (0xFF, type, code, N, then N + 2 bytes of payload and CRC); bytes
    that do not start a frame are kept, in chunks ending before the next 0xFF. Nothing is dropped
    or checked: the parser under test must do that.
    """
    out, i, n = [], 0, len(data)
    while i < n:
        if data[i] == 0xFF and i + 5 <= n:
            end = min(n, i + data[i + 4] + 7)
        else:
            nxt = data.find(b"\xff", i + 1)
            end = n if nxt < 0 else nxt
        out.append(data[i:end])
        i = end
    return out


def _import(args: argparse.Namespace) -> int:
    from raptor.capture.reader import CaptureError
    from raptor.capture.recorder import Recorder, RecorderConfig

    if not 0.0 < args.rate_hz <= MAX_RATE_HZ:
        raise UsageError("--rate-hz", f"must be in (0, {MAX_RATE_HZ:g}], got {args.rate_hz:g}")
    _output_file(args.output)
    try:
        raw = args.marvelmind.read_bytes()
    except OSError as exc:
        raise UsageError("--marvelmind", f"cannot read {args.marvelmind}: {exc.strerror}") from exc
    chunks = split_marvelmind(raw)
    out = args.output
    source = {"source": str(args.marvelmind), "sha256": hashlib.sha256(raw).hexdigest(),
              "bytes": len(raw), "rate_hz": args.rate_hz, "port": args.port}
    with tempfile.TemporaryDirectory(dir=out.parent, prefix=".import-") as tmp:
        rec = Recorder(RecorderConfig(Path(tmp), prefix="import"),
                       runtime_config={"import": {"marvelmind": source}},
                       header_extra={"imported_from": str(args.marvelmind)})
        rec.start(t_s=0.0)
        rec.set_device_info(args.port, device="marvelmind", source=str(args.marvelmind),
                            timestamps=f"synthetic, {args.rate_hz:g} frames/s")
        for k, chunk in enumerate(chunks):
            rec.on_rx(args.port, chunk, k / args.rate_hz)
        rec.close()
        st = rec.stats()
        if st.error is not None:
            raise CaptureError(f"cannot write {out}: {st.error}")
        (written,) = Path(tmp).glob("*.mcap")
        os.replace(written, out)
    print(f"imported {len(raw)} bytes as {len(chunks)} rx chunks on port {args.port!r} "
          f"at {args.rate_hz:g}/s ({(len(chunks) - 1) / args.rate_hz:.3f} s) into {out}")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from raptor.capture.plot import plot_capture

    out: Path = args.output
    if out.exists() and not out.is_dir():
        raise UsageError("-o", f"{out} is a file; give a folder")
    if not out.parent.is_dir():
        raise UsageError("-o", f"folder {out.parent} does not exist")
    cap = _load(args.files)
    out.mkdir(exist_ok=True)
    for path in plot_capture(cap, out):
        print(f"wrote {path}")
    return 0

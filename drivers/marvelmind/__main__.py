"""``python -m drivers.marvelmind decode FILE|-``: a byte stream to JSON lines, for debugging.

One JSON object per frame (``code``, ``type``, every field with its unit in the name, derived
values such as ``position_valid``), printed as soon as the frame is complete (so it works on a
live ``cat /dev/ttyACM0 |``), then one object with the parser's counters. An incomplete frame at
the end of the input counts as skipped bytes.
"""

from __future__ import annotations

import json
import os
import sys
from typing import BinaryIO

from drivers.marvelmind._cli import OneLineErrorParser
from drivers.marvelmind.frames import as_dict
from drivers.marvelmind.parser import MarvelmindParser


def decode_stream(src: BinaryIO, out, chunk_bytes: int = 4096) -> dict[str, int]:
    parser = MarvelmindParser()
    read = getattr(src, "read1", src.read)
    while chunk := read(chunk_bytes):
        for frame in parser.feed(chunk):
            out.write(json.dumps(as_dict(frame)) + "\n")
        out.flush()
    parser.reset()
    counters = parser.stats.as_dict()
    out.write(json.dumps({"type": "counters", **counters}) + "\n")
    out.flush()
    return counters


def main(argv: list[str] | None = None) -> int:
    ap = OneLineErrorParser(prog="python -m drivers.marvelmind",
                            description="Marvelmind hedgehog stream tools.")
    sub = ap.add_subparsers(dest="command", required=True)
    dec = sub.add_parser("decode", help="print the frames of a raw byte stream as JSON lines")
    dec.add_argument("file", help="a raw capture, or - for standard input")
    args = ap.parse_args(argv)
    try:
        if args.file == "-":
            decode_stream(sys.stdin.buffer, sys.stdout)
        else:
            with open(args.file, "rb") as src:
                decode_stream(src, sys.stdout)
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        print(f"error: {args.file}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

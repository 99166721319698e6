"""``python -m drivers.marvelmind decode FILE|-``: a byte stream to JSON lines, for debugging.

One JSON object per frame (``code``, ``type``, every field with its unit in the name, derived
values such as ``position_valid``), printed as soon as the frame is complete (so it works on a
live ``cat /dev/ttyACM0 |``), then one object with the parser's counters. An incomplete frame at
the end of the input counts as skipped bytes. An MCAP file (a Raptor capture) is refused with
the command that takes the hedgehog's bytes out of it: its framing would only read as CRC errors.
"""

from __future__ import annotations

import json
import os
import sys
from typing import BinaryIO

from drivers.marvelmind._cli import OneLineErrorParser
from drivers.marvelmind.codec import as_dict
from drivers.marvelmind.parser import MarvelmindParser

#: the first bytes of every MCAP file (the format of ``raptor capture``)
MCAP_MAGIC = b"\x89MCAP0\r\n"


class WrongFormat(Exception):
    """The input is a known container, not a raw hedgehog byte stream."""


def decode_stream(src: BinaryIO, out, chunk_bytes: int = 4096) -> dict[str, int]:
    parser = MarvelmindParser()
    read = getattr(src, "read1", src.read)
    head = b""
    while len(head) < len(MCAP_MAGIC) and (more := read(len(MCAP_MAGIC) - len(head))):
        head += more
    if head == MCAP_MAGIC:
        raise WrongFormat("an MCAP capture, not a raw byte stream: take the hedgehog's bytes "
                          "out of it with `raptor capture extract FILE --port hedgehog -o "
                          "hedgehog.bin`, or read its frames with `raptor capture dump FILE "
                          "--port hedgehog --decode`")
    chunk = head
    while chunk or (chunk := read(chunk_bytes)):
        for frame in parser.feed(chunk):
            out.write(json.dumps(as_dict(frame)) + "\n")
        out.flush()
        chunk = b""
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
    except WrongFormat as exc:
        print(f"error: {args.file}: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 0
        print(f"error: {args.file}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

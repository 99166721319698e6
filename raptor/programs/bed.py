"""`raptor bed check FILE|NAME`: validate a bed file (or a shipped bed by name) and summarise it.

Exit 0 with a summary (areas, feature counts, hash); a bad bed exits 2 with the one-line
:class:`raptor.bed.BedError` (the CLI's common handling of Raptor errors)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bed_command", metavar="ACTION", required=True)
    check = sub.add_parser("check", help="validate a raptor.bed/1 file and summarise it",
                           description="validate a raptor.bed/1 file and summarise it")
    check.add_argument("bed", metavar="FILE|NAME",
                       help="a bed file, or a shipped bed's name (e.g. b3-l-shape)")


def run(args: argparse.Namespace) -> int:
    from raptor.bed import FeatureKind, load_bed

    bed = load_bed(args.bed)
    counts = ", ".join(f"{len(bed.of_kind(k))} {k.value}" for k in FeatureKind)
    x0, y0, x1, y1 = bed.bounds
    print(f"{args.bed}: ok — bed {bed.name!r}, bounds [{x0:g}, {x1:g}] x [{y0:g}, {y1:g}] m")
    print(f"  area {bed.outline.area:.3f} m², target {bed.target.area:.3f} m², "
          f"free {bed.free.area:.3f} m², turn-admissible centres {bed.turn_space().area:.3f} m²")
    print(f"  features: {counts}")
    print(f"  hash {bed.hash}")
    return 0

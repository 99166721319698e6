"""`raptor energy fit CAPTURE...`: fit the energy model to recorded missions and write the
``[energy]`` table (:mod:`raptor.energy_fit` does the work; this module only parses options, so
that ``raptor --help`` stays fast)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="energy_command", metavar="ACTION", required=True)
    p = sub.add_parser("fit", help="fit the energy model to recorded missions",
                       description="fit C_rr and mu_lat of the energy model to recorded "
                                   "missions (RoboClaw commands 24/48/49 and /tick) and write "
                                   "the [energy] table")
    p.add_argument("captures", nargs="+", metavar="CAPTURE",
                   help="capture files or directories of a rotated run")
    p.add_argument("--config", metavar="FILE",
                   help="a TOML file whose [energy] table gives the fixed parameters "
                        "(efficiency, mass, a, c, p0)")
    p.add_argument("--out", metavar="FILE", help="write the [energy] table here (else stdout)")
    p.add_argument("--min-segment-s", type=float, default=0.5, metavar="S",
                   help="fit only segments at least this long (default 0.5)")


def run(args: argparse.Namespace) -> int:
    from raptor.energy_fit import EnergyFitError, base_model, energy_table, fit, measure

    if not args.min_segment_s >= 0:
        raise EnergyFitError(f"--min-segment-s must be ≥ 0, got {args.min_segment_s}")
    base = base_model(args.config)
    segments = [s for path in args.captures for s in measure(path)]
    result = fit(segments, base, args.min_segment_s)
    text = energy_table(result)
    if args.out:
        Path(args.out).write_text(text)
        print(f"wrote {args.out}: c_rr {result.model.c_rr:.4g}, mu_lat "
              f"{result.model.mu_lat:.4g}, residual rms {result.rms_j:.3g} J "
              f"({result.relative:.1%})", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0

"""Run every benchmark and print one table of figures and ratios to their in-run baselines."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import traceback
from dataclasses import asdict

from tools.bench import Result

BENCHES = ["footprint", "roboclaw", "marvelmind", "estimator", "runtime", "link", "capture",
           "replay", "console", "beds", "dask"]


def _fmt(v: float | None) -> str:
    if v is None:
        return ""
    if v == 0 or 0.01 <= abs(v) < 1e6:
        return f"{v:.4g}"
    return f"{v:.3e}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__)
    parser.add_argument("--only", nargs="*", default=None, help="run only these benchmarks")
    parser.add_argument("--quick", action="store_true", help="shorter runs, noisier figures")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    unknown = [n for n in args.only or [] if n not in BENCHES]
    if unknown:
        parser.error(f"--only: unknown benchmark {', '.join(map(repr, unknown))}; "
                     f"the benchmarks are {', '.join(BENCHES)}")
    results: list[Result] = []
    failed = []
    for name in args.only or BENCHES:
        try:
            module = importlib.import_module(f"tools.bench.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"tools.bench.{name}":
                continue
            raise
        print(f"running {name} ...", file=sys.stderr, flush=True)
        try:
            results += module.run(quick=args.quick)
        except Exception:
            traceback.print_exc()
            failed.append(name)
    header = ("bench", "metric", "value", "unit", "baseline", "baseline value", "ratio",
              "target", "ok")
    rows = [header] + [
        (r.bench, r.metric, _fmt(r.value), r.unit, r.baseline, _fmt(r.baseline_value),
         _fmt(r.ratio), r.target, {None: "", True: "yes", False: "NO"}[r.ok])
        for r in results
    ]
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    for i, row in enumerate(rows):
        print("| " + " | ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) + " |")
        if i == 0:
            print("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([asdict(r) | {"ratio": r.ratio} for r in results], f, indent=2)
    if failed:
        print(f"benchmarks that raised: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

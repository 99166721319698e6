"""A demo run's time, motion role by motion role: measured against the prediction.

Reads ``<out>/plan.json``, ``<out>/sim/raptor.toml`` (the simulated robot's config) and the
run's capture (``<out>/sim/captures/*.mcap``): each ``/energy`` record is one finished motion
with its duration; the prediction is ``raptor.energy.predict`` of the plan with that robot's
motion limits (``MotionLimits.from_config``), which is what the planner predicts when the
robot is the default one.

    python -m tools.motion_times out/demo
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path

from raptor.capture.reader import read_capture
from raptor.config import load_config
from raptor.energy import MotionLimits, predict
from raptor.plan import load_plan


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.motion_times")
    p.add_argument("out", type=Path, help="a raptor demo output folder")
    args = p.parse_args(argv)
    out: Path = args.out
    captures = sorted((out / "sim" / "captures").glob("*.mcap"))
    if not (out / "plan.json").is_file() or not captures:
        print(f"motion_times: {out} has no plan.json or no sim/captures/*.mcap", file=sys.stderr)
        return 2
    plan = load_plan(out / "plan.json")
    planner_s = (json.loads((out / "plan.json").read_text()).get("predicted") or {}).get("time_s")
    pred = predict(plan, MotionLimits.from_config(load_config(out / "sim" / "raptor.toml")))
    by: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0, 0.0])
    for rec in read_capture(captures).json:
        m = rec.obj.get("motion") if isinstance(rec.obj, dict) else None
        if not isinstance(m, dict) or m.get("index") is None:
            continue
        b = by[str(m["role"])]
        b[0] += float(m["duration_s"])
        b[1] += pred.motions[int(m["index"])].time_s
        b[2] += 1
    print(f"prediction: planner {planner_s} s, this robot's limits {pred.time_s:.1f} s")
    for role, (measured, predicted, n) in sorted(by.items()):
        print(f"{role:11} {int(n):4d} motions  measured {measured:8.1f} s  predicted "
              f"{predicted:8.1f} s  {100 * (measured / predicted - 1):+.1f} %")
    tm, tp = sum(b[0] for b in by.values()), sum(b[1] for b in by.values())
    if tp > 0:
        print(f"{'all':11} {int(sum(b[2] for b in by.values())):4d} motions  measured "
              f"{tm:8.1f} s  predicted {tp:8.1f} s  {100 * (tm / tp - 1):+.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""A demo run's energy predicted with a fitted ``[energy]`` table, against what it measured.

Why: ``raptor plan`` predicts with the default energy model (it takes no robot configuration),
so the prediction after ``raptor energy fit`` is made here: ``raptor.energy.predict`` of the
run's ``<out>/plan.json`` with the motion limits of the simulated robot (``<out>/sim/raptor.toml``,
``MotionLimits.from_config``) and the energy model of ``--energy FILE`` (the table
``raptor energy fit --out`` writes). The measured figures are the demo report's
(``<out>/report.json``, ``ceiling_bed``: the runtime meter's mission energy and the simulated
battery's truth over the mission window).

    python -m tools.energy_predict /tmp/ef2 --energy /tmp/ef1/energy.toml
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from raptor.config import load_config
from raptor.energy import EnergyModel, MotionLimits, predict
from raptor.energy_fit import EnergyFitError, base_model
from raptor.plan import load_plan


def _pct(measured: float | None, predicted: float) -> str:
    return "—" if measured is None else f"{100 * (measured - predicted) / predicted:+.2f} %"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.energy_predict")
    p.add_argument("out", type=Path, help="a raptor demo output folder (with report.json)")
    p.add_argument("--energy", metavar="FILE", help="a TOML file with the fitted [energy] table "
                   "(else the default model)")
    args = p.parse_args(argv)
    out: Path = args.out
    for need in ("plan.json", "report.json", "sim/raptor.toml"):
        if not (out / need).is_file():
            print(f"energy_predict: {out} has no {need}", file=sys.stderr)
            return 2
    try:
        model = base_model(args.energy)
    except EnergyFitError as exc:
        print(f"energy_predict: {exc}", file=sys.stderr)
        return 2
    limits = MotionLimits.from_config(load_config(out / "sim" / "raptor.toml"))
    plan = load_plan(out / "plan.json")
    fitted, default = predict(plan, limits, model), predict(plan, limits, EnergyModel())
    bed = json.loads((out / "report.json").read_text()).get("ceiling_bed") or {}
    meter_j, truth_j = bed.get("energy_j_measured"), bed.get("energy_j_battery_truth")
    print(f"plan {out / 'plan.json'}: {fitted.path_m:.3f} m, {fitted.turn_rad:.2f} rad")
    print(f"model: c_rr {model.c_rr:.4g}, mu_lat {model.mu_lat:.4g}, efficiency "
          f"{model.efficiency:g}, p0_w {model.p0_w:g}")
    print(f"predicted (fitted model):  {fitted.time_s:.1f} s, {fitted.energy_j:.1f} J")
    print(f"predicted (default model): {default.time_s:.1f} s, {default.energy_j:.1f} J")
    print(f"planner's prediction (plan.json): "
          f"{(json.loads((out / 'plan.json').read_text()).get('predicted') or {}).get('energy_j')}"
          " J")
    print(f"measured mission time: {bed.get('time_s_measured')} s")
    print(f"measured, runtime meter:   {meter_j} J ({_pct(meter_j, fitted.energy_j)} of fitted, "
          f"{_pct(meter_j, default.energy_j)} of default)")
    print(f"measured, battery truth:   {truth_j} J ({_pct(truth_j, fitted.energy_j)} of fitted, "
          f"{_pct(truth_j, default.energy_j)} of default)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""`python -m tools.energy_predict`: a demo folder's plan predicted with a given [energy]
table and the run's motion limits, against the report's measured energy."""

import json
import math
import shutil
from pathlib import Path

import pytest

from raptor.config import load_config
from raptor.energy import EnergyModel, MotionLimits, predict
from raptor.plan import MotionRole, Plan, Pose2D, Rotate, Straight
from tools import energy_predict

ROOT = Path(__file__).resolve().parents[1]
PLAN = Plan(4.0, 2.0, Pose2D(0.5, 0.5, 0.0), (
    Straight((0.5, 0.5), (3.5, 0.5), 0),
    Rotate((3.5, 0.5), math.pi / 2, role=MotionRole.SCAN),
    Straight((3.5, 0.5), (3.5, 1.5), None, role=MotionRole.CONNECTOR),
    Rotate((3.5, 1.5), math.pi),
    Straight((3.5, 1.5), (0.5, 1.5), 1)))


def _demo_folder(tmp_path: Path, measured_j: float) -> Path:
    (tmp_path / "sim").mkdir()
    shutil.copy(ROOT / "systemd" / "raptor.toml", tmp_path / "sim" / "raptor.toml")
    (tmp_path / "plan.json").write_text(json.dumps(PLAN.to_json()))
    (tmp_path / "report.json").write_text(json.dumps(
        {"ceiling_bed": {"energy_j_measured": measured_j, "energy_j_battery_truth": None,
                         "time_s_measured": 40.0}}))
    return tmp_path


def test_predicts_with_the_fitted_table_and_the_runs_limits(tmp_path, capsys):
    fitted = EnergyModel(c_rr=0.1, mu_lat=1.5)
    limits = MotionLimits.from_config(load_config(ROOT / "systemd" / "raptor.toml"))
    want = predict(PLAN, limits, fitted).energy_j
    default = predict(PLAN, limits, EnergyModel()).energy_j
    assert want > default * 1.05                     # the table changes the prediction
    out = _demo_folder(tmp_path, measured_j=1.02 * want)
    table = tmp_path / "energy.toml"
    table.write_text("[energy]\nc_rr = 0.1\nmu_lat = 1.5\n")
    assert energy_predict.main([str(out), "--energy", str(table)]) == 0
    text = capsys.readouterr().out
    assert f"predicted (fitted model):  {predict(PLAN, limits).time_s:.1f} s, {want:.1f} J" in text
    assert f"predicted (default model): {predict(PLAN, limits).time_s:.1f} s, {default:.1f} J" \
        in text
    assert "(+2.00 % of fitted" in text


@pytest.mark.parametrize("missing", ["plan.json", "report.json", "sim/raptor.toml"])
def test_a_folder_without_a_demos_files_is_a_one_line_error(tmp_path, capsys, missing):
    out = _demo_folder(tmp_path, measured_j=100.0)
    (out / missing).unlink()
    assert energy_predict.main([str(out)]) == 2
    assert capsys.readouterr().err.strip() == f"energy_predict: {out} has no {missing}"


def test_a_bad_energy_table_is_a_one_line_error(tmp_path, capsys):
    out = _demo_folder(tmp_path, measured_j=100.0)
    table = tmp_path / "energy.toml"
    table.write_text("[energy]\nfriction = 1\n")
    assert energy_predict.main([str(out), "--energy", str(table)]) == 2
    assert "unknown key 'friction'" in capsys.readouterr().err

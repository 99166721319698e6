"""`raptor plan --robot-config FILE`: the predictions are the robot's; a bad file is refused
before any optimisation starts, in one line naming the file and the key."""

import dataclasses
import json
from pathlib import Path

import pytest

from raptor import energy
from raptor.cli import main
from raptor.energy_model import EnergyModel
from raptor.errors import UsageError
from raptor.footprint import optimise, service
from raptor.footprint.robot_config import load_robot_config, parse_robot_config
from raptor.plan import MotionRole, plan_from_json

ROOT = Path(__file__).resolve().parents[2]
STAR = "-0.1499,-0.0999,0.0002,0.685"


def fitted_table(model: EnergyModel) -> str:
    """The form `raptor energy fit --out` writes (raptor.energy_fit.energy_table)."""
    lines = ["# raptor energy fit: 1 capture(s), 12 segments (8 straight, 4 turns)",
             "# residuals: rms 1.2 J, max 3.4 J, 2.0% of the measured motor energy", "[energy]"]
    lines += [f"{f.name} = {getattr(model, f.name)!r}" for f in dataclasses.fields(model)]
    return "\n".join(lines) + "\n"


def plan_doc(tmp_path: Path, *extra: str) -> dict:
    out = tmp_path / f"plan{len(list(tmp_path.iterdir()))}.json"
    argv = ["plan", "--bed", "4x2", "--model", "paper", "--design", STAR, "--out", str(out)]
    assert main([*argv, *extra]) == 0
    return json.loads(out.read_text())


def test_a_fitted_energy_table_changes_the_predicted_energy(tmp_path, capsys):
    fitted = EnergyModel(c_rr=0.06, mu_lat=0.9)
    table = tmp_path / "fit.toml"
    table.write_text(fitted_table(fitted))
    default = plan_doc(tmp_path)
    robot = plan_doc(tmp_path, "--robot-config", str(table))
    plan = plan_from_json(robot)
    want = energy.predict(plan, energy.MotionLimits(), fitted)
    assert robot["predicted"]["energy_j"] == pytest.approx(want.energy_j, rel=1e-9)
    assert robot["predicted"]["time_s"] == pytest.approx(default["predicted"]["time_s"])
    assert robot["predicted"]["energy_j"] > default["predicted"]["energy_j"] + 15.0
    assert "robot_config" in robot["predicted"]["basis"]
    # the front's predictions, which the selection uses, are the robot's too
    assert default["predicted"]["energy_j"] == pytest.approx(
        energy.predict(plan_from_json(default)).energy_j, rel=1e-9)


def test_a_runtime_config_gives_its_limits_and_energy(tmp_path):
    doc = (ROOT / "systemd" / "raptor.toml").read_text()
    slower = doc.replace("row_speed_m_s = 0.2 ", "row_speed_m_s = 0.1 ", 1)
    assert slower != doc
    cfg = tmp_path / "raptor.toml"
    cfg.write_text(slower)
    rc = load_robot_config(cfg)
    limits, _model = parse_robot_config(rc)
    assert limits.row_speed_m_s == pytest.approx(0.1)
    assert limits.track_slip_factor == pytest.approx(1.25)
    req = service.parse_request({"bed": {"length_m": 4, "width_m": 2}, "model": "paper",
                                 "design": [float(v) for v in STAR.split(",")],
                                 "robot_config": rc})
    doc_slow = service.plan_request(req_dict := {
        "bed": {"length_m": 4, "width_m": 2}, "model": "paper",
        "design": [float(v) for v in STAR.split(",")], "robot_config": rc})
    doc_fast = service.plan_request({k: v for k, v in req_dict.items() if k != "robot_config"})
    rows_m = sum(m.length_m for m in plan_from_json(doc_fast).motions
                 if m.role is MotionRole.ROW)
    # rows at half speed: each metre of row takes 5 s more
    assert doc_slow["predicted"]["time_s"] - doc_fast["predicted"]["time_s"] == pytest.approx(
        5.0 * rows_m, rel=0.05)
    assert req.motion_limits.row_speed_m_s == pytest.approx(0.1)


@pytest.mark.parametrize(("text", "key"), [
    ("[energy]\nc_rr = -1.0\n", "energy"),
    ("[energy]\nfriction = 0.3\n", "energy.friction"),
    ("[energy]\nc_rr = \"high\"\n", "energy.c_rr"),
    ("[motors]\nx = 1\n", "motors"),
    ("just words", "(file)"),
    ("[robot]\nname = \"r\"\n", "limits"),
])
def test_a_bad_file_is_refused_before_any_optimisation(tmp_path, capsys, monkeypatch, text,
                                                       key):
    def no_search(*a, **k):
        raise AssertionError("the optimisation started")

    monkeypatch.setattr(optimise, "optimise", no_search)
    bad = tmp_path / "robot.toml"
    bad.write_text(text)
    assert main(["plan", "--bed", "4x2", "--model", "paper", "--pop", "20", "--gens", "3",
                 "--robot-config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "--robot-config" in err[0] and str(bad) in err[0] and key in err[0], err[0]


def test_a_missing_file_is_one_line(tmp_path, capsys):
    missing = tmp_path / "nope.toml"
    assert main(["plan", "--bed", "4x2", "--robot-config", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert str(missing) in err and "cannot read" in err


def test_the_request_object_is_checked_naming_the_key():
    with pytest.raises(UsageError, match=r"robot_config\.energy\.c_rr"):
        parse_robot_config({"energy": {"c_rr": "x"}})
    with pytest.raises(UsageError, match=r"robot_config\.limits\.top_speed"):
        parse_robot_config({"limits": {"top_speed": 1.0}})
    with pytest.raises(UsageError, match=r"robot_config\.battery"):
        parse_robot_config({"battery": {}})
    with pytest.raises(UsageError, match=r"robot_config\.limits"):
        parse_robot_config({"limits": {"row_speed_m_s": 0.0}})


def test_the_planner_service_predicts_for_its_robot_config(tmp_path):
    """``raptor planner serve --robot-config``: a request without its own robot_config is
    planned for the service's robot; one with its own keeps it."""
    from raptor.link.planner_service import _work

    fitted = EnergyModel(c_rr=0.06, mu_lat=0.9)
    table = tmp_path / "fit.toml"
    table.write_text(fitted_table(fitted))
    robot = load_robot_config(table)
    request = {"bed": {"length_m": 4, "width_m": 2}, "model": "paper",
               "design": [float(v) for v in STAR.split(",")]}
    spec = "raptor.footprint.service:plan_request"
    status, doc, _ = _work(spec, 0, request, None, robot)
    assert status == "ok"
    want = energy.predict(plan_from_json(doc), energy.MotionLimits(), fitted).energy_j
    assert doc["predicted"]["energy_j"] == pytest.approx(want, rel=1e-9)
    own = {**request, "robot_config": {"energy": {"c_rr": 0.03}}}
    status, doc2, _ = _work(spec, 0, own, None, robot)
    assert status == "ok"
    assert doc2["predicted"]["energy_j"] == pytest.approx(
        energy.predict(plan_from_json(doc2)).energy_j, rel=1e-9)
    status, code, reason = _work(spec, 0, {**request, "robot_config": {"energy": {"x": 1}}})
    assert (status, code) == ("error", "bad-request") and "robot_config.energy.x" in reason


def test_planner_serve_refuses_a_bad_robot_config_in_one_line(tmp_path, capsys):
    bad = tmp_path / "robot.toml"
    bad.write_text("[energy]\nmu_lat = -2\n")
    assert main(["planner", "serve", "--robot-config", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("raptor planner: error: --robot-config: ")
    assert str(bad) in err[0] and "energy" in err[0]

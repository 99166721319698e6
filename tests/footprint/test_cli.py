"""`raptor plan`: --design output, the --out document, bad input → one line and exit 2."""

import json
import subprocess
import sys

import pytest

from raptor.cli import main
from raptor.plan import check_fits_bed, plan_from_json

STAR = "-0.1499,-0.0999,0.0002,0.685"


def figures(stdout: str) -> dict[str, float]:
    out = {}
    for line in stdout.splitlines():
        key, _, rest = line.partition(": ")
        if key in ("n_rows", "S_row", "S_transition", "path", "area missed"):
            out[key] = float(rest.split()[0])
    return out


@pytest.mark.parametrize(("bed", "row", "path"),
                         [("2x2", 1.401, 7.089), ("3x2", 2.401, 11.089), ("4x2", 3.401, 15.089)])
def test_design_prints_table2(capsys, bed, row, path):
    assert main(["plan", "--bed", bed, "--model", "paper", "--design", STAR]) == 0
    f = figures(capsys.readouterr().out)
    assert f["n_rows"] == 4
    assert f["S_row"] == pytest.approx(row, abs=1e-3)
    assert f["S_transition"] == pytest.approx(0.4951, abs=1e-3)
    assert f["path"] == pytest.approx(path, abs=0.01)
    assert f["area missed"] == pytest.approx(0.186, abs=0.005)


def test_design_out_document(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--bed", "4x2", "--model", "paper", "--design", STAR, "--out",
                 str(out)]) == 0
    doc = json.loads(out.read_text())
    plan = plan_from_json(doc)
    check_fits_bed(plan, 4.0, 2.0)
    assert doc["design"] == pytest.approx(
        {"x_m": -0.1499, "y_m": -0.0999, "alpha_rad": 0.0002, "beta_rad": 0.685})
    assert doc["zigzag"]["n_rows"] == 4
    assert doc["zigzag"]["row_length_m"] == pytest.approx(3.401, abs=1e-3)
    assert doc["objectives"]["path_length_m"] == pytest.approx(15.089, abs=0.01)
    assert doc["selection"]["rule"] == "given" and doc["algorithm"] is None


def test_optimisation_out_schema(tmp_path, capsys):
    out = tmp_path / "plan.json"
    argv = ["plan", "--bed", "4x2", "--model", "paper", "--algorithm", "nsga2", "--pop", "40",
            "--gens", "15", "--seed", "3", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    plan = plan_from_json(doc)
    check_fits_bed(plan, 4.0, 2.0)
    assert doc["schema"] == "raptor.plan/1"
    assert set(doc["design"]) == {"x_m", "y_m", "alpha_rad", "beta_rad"}
    assert set(doc["objectives"]) == {"area_missed_m2", "path_length_m"}
    assert {"n_rows", "row_length_m", "transition_length_m"} <= set(doc["zigzag"])
    assert doc["zigzag"]["n_rows"] == plan.n_rows
    assert doc["algorithm"]["name"] == "nsga2" and doc["algorithm"]["pop"] == 40
    assert doc["algorithm"]["gens"] == 15 and doc["algorithm"]["seed"] == 3
    assert doc["selection"]["rule"] == "knee"
    assert doc["wall_s"] > 0
    front = doc["front"]
    assert len(front) >= 2
    assert all(set(p) == {"design", "objectives", "predicted"} for p in front)
    assert all(p["predicted"]["time_s"] is None or p["predicted"]["time_s"] > 0 for p in front)
    assert doc["design"] in [p["design"] for p in front]
    for key in ("camera", "robot", "model"):
        assert key in doc
    # same seed, same front
    out2 = tmp_path / "again.json"
    assert main([*argv[:-1], str(out2)]) == 0
    assert json.loads(out2.read_text())["front"] == front


@pytest.mark.parametrize(("argv", "option"), [
    (["--bed", "0x2"], "--bed"),
    (["--bed", "4x-1"], "--bed"),
    (["--bed", "101x2"], "--bed"),
    (["--bed", "four"], "--bed"),
    (["--x-bounds", "0.1,-0.1"], "--x-bounds"),
    (["--beta-bounds", "0.5"], "--beta-bounds"),
    (["--design", "0.2,-0.05,0.1,0.5"], "--design"),
    (["--design", "0,-0.05,0.1,0.9"], "--design"),
    (["--fov", "0"], "--fov"),
    (["--fov", "3.2"], "--fov"),
    (["--camera-height", "-1"], "--camera-height"),
    (["--algorithm", "ga"], "--algorithm"),
    (["--select", "best"], "--select"),
    (["--pop", "0"], "--pop"),
    (["--gens", "0"], "--gens"),
    (["--gens", "1.5"], "--gens"),
    (["--model", "exact"], "--model"),
    (["--max-path", "-3"], "--max-path"),
    (["--robot-size", "0.39"], "--robot-size"),
    (["--bed", "1x2", "--model", "paper", "--design", STAR], "bed"),
    (["--bed", "4x2", "--design", STAR], "--design"),
    (["--bed", "0.5x2"], "--bed"),
    (["--model", "true", "--bed", "0.4x2"], "--bed"),
    (["--design", STAR, "--out", "/proc/no/such/plan.json"], "--out"),
    (["--model", "true", "--robot-size", "0.39x0.35x0.2"], "--robot-size"),
])
def test_bad_input_is_one_line_exit_2(capsys, argv, option):
    assert main(["plan", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert option in err[0] and "Traceback" not in err[0]


def test_max_path_below_the_front_is_refused(capsys):
    argv = ["plan", "--model", "paper", "--pop", "20", "--gens", "3", "--max-path", "1",
            "--quiet"]
    assert main(argv) == 2
    assert capsys.readouterr().err.startswith("raptor plan: error: --max-path: no design")
    argv = [*argv, "--select", "max-coverage"]
    assert main(argv) == 2
    assert "--max-path" in capsys.readouterr().err


def test_entry_point_is_quiet_when_piped(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "raptor", "plan", "--model", "paper", "--pop", "20", "--gens",
         "5", "--quiet"],
        capture_output=True, text=True, check=True)
    assert proc.stderr == ""
    assert "n_rows:" in proc.stdout
    bad = subprocess.run([sys.executable, "-m", "raptor", "plan", "--pop", "0"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_plots_are_written(tmp_path, capsys):
    argv = ["plan", "--bed", "2x2", "--pop", "8", "--gens", "2", "--workers", "1", "--quiet",
            "--plots", str(tmp_path / "plots"),
            "--out", str(tmp_path / "out" / "plan.json")]
    assert main(argv) == 0
    for name in ("bed.png", "path.png", "coverage.png", "front_objectives.png",
                 "front_design.png"):
        data = (tmp_path / "plots" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    assert (tmp_path / "out" / "plan.json").exists()


def test_evaluate_reports_true_coverage(tmp_path, capsys):
    out, png = tmp_path / "plan.json", tmp_path / "map.png"
    argv = ["plan", "--bed", "4x2", "--model", "paper", "--design", STAR, "--evaluate", "--out",
            str(out), "--coverage-plot", str(png)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "true coverage:" in text
    tc = json.loads(out.read_text())["true_coverage"]
    assert 0.5 < tc["coverage_fraction"] < 0.95       # the paper's plan covers far less
    assert tc["area_missed_m2"] == pytest.approx(8.0 * (1 - tc["coverage_fraction"]))
    assert tc["with_occlusion"]["coverage_fraction"] <= tc["coverage_fraction"]
    assert tc["tracking_error"]["tracking_m"] == 0.02
    assert tc["tracking_error"]["draws"] > 1
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_true_model_plan_is_drivable(tmp_path, capsys):
    from raptor.footprint.sweep import RobotBody, body_violations

    out = tmp_path / "plan.json"
    argv = ["plan", "--bed", "3x2", "--model", "true", "--pop", "12", "--gens", "2",
            "--workers", "1", "--seed", "4", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    plan = plan_from_json(doc)
    check_fits_bed(plan, 3.0, 2.0)
    assert not body_violations(plan, RobotBody())
    assert doc["model"] == "true" and doc["algorithm"]["name"] == "nsga2"
    assert doc["selection"]["rule"] == "quickest"              # the true model's default
    assert doc["selection"]["coverage_margin"] == 0.001
    assert 0 <= doc["objectives"]["coverage_fraction"] <= 1
    best = max(p["objectives"]["coverage_fraction"] for p in doc["front"])
    near = [p["objectives"]["path_length_m"] for p in doc["front"]
            if p["objectives"]["coverage_fraction"] >= best - 0.001 - 1e-12]
    assert doc["objectives"]["coverage_fraction"] >= best - 0.001 - 1e-12
    assert doc["objectives"]["path_length_m"] == min(near)
    assert set(doc["design"]) == {"x_m", "y_m", "alpha_rad", "beta_rad"}


def test_true_model_refuses_moead(capsys):
    assert main(["plan", "--model", "true", "--algorithm", "moead"]) == 2
    assert "--algorithm" in capsys.readouterr().err


class _Tty:
    def __init__(self, tty: bool):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_progress_redraws_on_a_terminal_and_prints_lines_otherwise():
    from raptor.footprint.cli import Progress

    for tty in (True, False):
        stream, clock = _Tty(tty), _Clock()
        progress = Progress(10, stream, clock=clock)
        for gen in range(1, 11):
            clock.t = 3.0 * gen
            progress.report({"coverage_fraction": 0.9 + 0.009 * gen, "path_length_m": 10 + gen})
            progress(gen / 10)
        progress.close()
        if tty:
            assert stream.text.count("\r") == 10 and stream.text.endswith("\n")
            assert "gen 5/10   best coverage 94.50 % at 15.00 m   0:15 elapsed, ETA 0:15" \
                in stream.text
        else:
            lines = stream.text.splitlines()
            assert "\r" not in stream.text
            assert [ln.split()[2] for ln in lines] == ["2/10", "4/10", "6/10", "8/10", "10/10"]
            assert lines[-1] == "planning: gen 10/10   best coverage 99.00 % at 20.00 m   " \
                "0:30 elapsed"
    quiet = _Tty(True)
    progress = Progress(10, quiet, quiet=True)
    progress(0.5)
    progress.close()
    assert quiet.text == ""


def test_paper_max_coverage_picks_the_best_true_coverage(tmp_path, capsys):
    from raptor.footprint import true_model, zigzag_paper
    from raptor.footprint.camera import CameraModel

    out = tmp_path / "plan.json"
    argv = ["plan", "--model", "paper", "--pop", "16", "--gens", "4", "--select", "max-coverage",
            "--max-path", "20", "--out", str(out)]
    assert main(argv) == 0
    doc = json.loads(out.read_text())
    covs = []
    for p in doc["front"]:
        d = tuple(p["design"][k] for k in ("x_m", "y_m", "alpha_rad", "beta_rad"))
        if p["objectives"]["path_length_m"] > 20:
            covs.append(-1.0)
            continue
        plan = zigzag_paper.build_plan(d, length_m=4.0, width_m=2.0)
        covs.append(true_model.evaluate_plan_coverage(plan, CameraModel(), d).coverage_fraction)
    assert doc["selection"]["index"] == covs.index(max(covs))
    assert doc["objectives"]["path_length_m"] <= 20

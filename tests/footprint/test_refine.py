"""The local refinement after NSGA-II, on a toy objective whose best sweep direction is not
the selected member's: it must find that direction, keep a front, and be reproducible."""

import numpy as np
import pytest

from raptor.footprint.refine import SWEEP_SEED, refine

LO = np.zeros(8)
HI = np.array([1, 1, 1, 1, 3, 0.2, 1, 1], float)


def toy(rows: np.ndarray) -> np.ndarray:
    """[missed, path, time, energy]: direction 2 misses least; x0 near 0.7 helps every one."""
    out = []
    for r in np.atleast_2d(rows):
        k = int(np.floor(r[SWEEP_SEED]))
        missed = (0.5 if k != 2 else 0.0) + (r[0] - 0.7) ** 2 + 0.1 * r[6]
        time_s = 100 + 10 * r[1] + 5 * k
        out.append([missed, 0.0, time_s, 0.0])
    return np.array(out)


def pick(F: np.ndarray) -> int:
    return int(np.argmin(F[:, 0] + 1e-3 * F[:, 2]))


def test_no_budget_is_the_identity():
    X = np.array([[0.1, 0.5, 0.5, 0.5, 0.5, 0.0, 0.5, 0.5]])
    F = toy(X)
    X2, F2, n = refine(X, F, toy, pick, LO, HI, 3, 0, 4, np.random.default_rng(1), [0, 2], 0.01)
    assert n == 0 and X2 is X and F2 is F


def test_it_finds_the_better_direction_and_keeps_a_front():
    X = np.array([[0.1, 0.5, 0.5, 0.5, 0.5, 0.0, 0.9, 0.5]])   # direction 0, x0 far off
    F = toy(X)
    X2, F2, n = refine(X, F, toy, pick, LO, HI, 3, 120, 4, np.random.default_rng(1), [0, 2], 0.01)
    assert n == 120
    best = X2[pick(F2)]
    assert int(best[SWEEP_SEED]) == 2 and F2[pick(F2), 0] < 0.1 < F[0, 0]
    for i in range(len(F2)):        # non-dominated in (missed, time)
        assert not any((F2[j, [0, 2]] <= F2[i, [0, 2]]).all()
                       and (F2[j, [0, 2]] < F2[i, [0, 2]]).any() for j in range(len(F2)))
    X3, F3, _ = refine(X, F, toy, pick, LO, HI, 3, 120, 4, np.random.default_rng(1), [0, 2], 0.01)
    assert np.array_equal(X2, X3) and np.array_equal(F2, F3)


def test_the_planner_spends_the_refinement_and_still_returns_a_front():
    from dataclasses import replace

    from raptor.bed import rectangle
    from raptor.footprint.ceiling import CeilingConfig, plan_bed

    base = plan_bed(rectangle(3.0, 2.0), CeilingConfig(), pop=6, gens=1, seed=1, workers=1)
    cfg = replace(CeilingConfig(), refine_evals=24)
    seen = []
    res = plan_bed(rectangle(3.0, 2.0), cfg, pop=6, gens=1, seed=1, workers=1,
                   progress=seen.append)
    assert res.evaluations >= base.evaluations + 24
    # the refinement reports its progress as the generations do: after every batch
    refining = [p for p in seen if p.refined is not None]
    assert seen[0].refined is None and refining and refining[-1].refined == 24
    assert all(p.refine_evals == 24 for p in seen)
    assert [p.refined for p in refining] == sorted({p.refined for p in refining})
    assert refining[-1].best_time_s == res.objectives[res.selected, 2]
    F = res.objectives[:, [0, 2]]
    assert not any((F[j] <= F[i]).all() and (F[j] < F[i]).any()
                   for i in range(len(F)) for j in range(len(F)))
    sel = res.objectives[res.selected]
    ref = base.objectives[base.selected]
    assert sel[0] <= ref[0] + 0.005 * res.visible_m2   # the rule: not worse beyond its margin



def test_the_refined_front_is_the_same_whatever_rule_then_selects_from_it():
    """The walks start from the default rule's pick, not the requested rule's: a user who
    asks for ``--max-time`` chooses from the front the default would have had (here a rule
    that picks the slowest member, far from the default's start)."""
    from dataclasses import replace

    from raptor.bed import rectangle
    from raptor.footprint.ceiling import CeilingConfig, plan_bed

    cfg = replace(CeilingConfig(), refine_evals=16)
    default = plan_bed(rectangle(3.0, 2.0), cfg, pop=6, gens=1, seed=1, workers=1)
    slowest = plan_bed(rectangle(3.0, 2.0), cfg, pop=6, gens=1, seed=1, workers=1,
                       select=lambda F, visible_m2: int(np.argmax(F[:, 2])))
    assert np.array_equal(default.objectives, slowest.objectives)
    assert slowest.objectives[slowest.selected, 2] == slowest.objectives[:, 2].max()

def test_a_request_asks_for_it_by_name_and_a_bad_count_names_the_key():
    from raptor.errors import UsageError
    from raptor.footprint.service import ceiling_config, parse_request

    req = parse_request({"bed": {"length_m": 3.0, "width_m": 2.0}, "refine": 50})
    assert req.refine_evals == 50 and ceiling_config(req).refine_evals == 50
    with pytest.raises(UsageError, match="refine"):
        parse_request({"bed": {"length_m": 3.0, "width_m": 2.0}, "refine": -1})


def test_the_progress_line_says_refine_and_the_fraction_spans_both_phases():
    from raptor.footprint.cli import Progress
    from raptor.footprint.service import nsga2_share, parse_request, run_fraction

    req = parse_request({"bed": {"length_m": 3.0, "width_m": 2.0}, "pop": 10, "gens": 4,
                         "refine": 60})
    share = nsga2_share(req)
    assert share == 40 / 100
    assert run_fraction(req, 2, 0) == pytest.approx(0.2)
    assert run_fraction(req, 4, 0) == pytest.approx(share)
    assert run_fraction(req, 4, 30) == pytest.approx(0.7)
    assert run_fraction(req, 4, 60) == 1.0
    plain = parse_request({"bed": {"length_m": 3.0, "width_m": 2.0}, "pop": 10, "gens": 4})
    assert nsga2_share(plain) == 1.0 and run_fraction(plain, 2, 0) == 0.5

    class Pipe:
        text = ""

        def isatty(self):
            return False

        def write(self, s):
            self.text += s

        def flush(self):
            pass

    t = [0.0]
    stream = Pipe()
    progress = Progress(4, stream, clock=lambda: t[0], nsga2_share=share)
    for gen in range(1, 5):
        t[0] = 1.0 * gen
        progress.report({"coverage_fraction": 0.98, "time_s": 90.0})
        progress(run_fraction(req, gen, 0))
    assert stream.text == ""                 # a pipe: nothing in the first 5 s
    assert progress.line(4.0).startswith("planning: gen 4/4   ")   # NSGA-II's share done
    progress.fraction = run_fraction(req, 2, 0)
    assert progress.line(4.0).startswith("planning: gen 2/4   ")
    t[0] = 4.5                               # the refinement starts: a line at once
    progress.report({"coverage_fraction": 0.985, "time_s": 88.0, "refined": 4,
                     "refine_evals": 60})
    progress(run_fraction(req, 4, 4))
    assert stream.text.splitlines() == [
        "planning: refine 4/60   best coverage 98.50 % in 88.0 s   0:04 elapsed, ETA 0:06"]
    t[0] = 12.0
    progress.report({"coverage_fraction": 0.99, "time_s": 87.0, "refined": 60,
                     "refine_evals": 60})
    progress(1.0)
    assert stream.text.splitlines()[-1] == \
        "planning: refine 60/60   best coverage 99.00 % in 87.0 s   0:12 elapsed"


@pytest.mark.parametrize(("argv", "why"), [
    (["--refine", "-1"], "must be an integer in [0, 100000], got -1"),
    (["--refine", "x"], "must be an integer in [0, 100000], got 'x'"),
    (["--refine", "2.5"], "must be an integer in [0, 100000], got '2.5'"),
    (["--bed", "4x2", "--model", "true", "--refine", "5"],
     "only the ceiling planner (the default model) has a local refinement; the true model "
     "has none"),
    (["--bed", "4x2", "--model", "paper", "--refine", "5"], "the paper model has none"),
])
def test_a_bad_refine_is_refused_before_planning(tmp_path, capsys, argv, why):
    import time

    from raptor.cli import main

    t0 = time.monotonic()
    assert main(["plan", *argv, "--pop", "200", "--gens", "500",
                 "--out", str(tmp_path / "plan.json")]) == 2
    assert time.monotonic() - t0 < 1.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("raptor plan: error: --refine: ")
    assert why in err[0]
    assert not (tmp_path / "plan.json").exists()


def test_refine_zero_is_accepted_with_any_model():
    from raptor.footprint.service import parse_request

    assert parse_request({"model": "true", "refine": 0}).refine_evals == 0

"""Print the paper's Tables 1 and 2 next to ours, measured in this run.

    python -m tools.reproduce_paper [--seeds 1,2,3] [--gens 10] [--json]

Table 1 (4 × 2 m): NSGA-II with populations 250 / 500 / 2000 and MOEA/D (15 neighbours, 0.7
mating probability, 100 uniform reference directions), each for ``--gens`` generations (10
reproduce the paper's wall times — reading guide §6), median wall time over the seeds, front
size, the front's best area missed and best path, and the front's hypervolume for the reference
point printed with the table (a quarter of the bed missed, 2.5 m of path per m² of bed:
(2 m², 20 m) on 4 × 2). The paper's best areas and paths are not reproducible under the reading
that reproduces Table 2: the paper's objective must differ in ways its text does not reveal.

Table 2 (NSGA-II 2000, 2 × 2 / 3 × 2 / 4 × 2 m): S_row, S_transition, area missed and path of
(a) the closed form at the paper's converged design X* = (−0.1499, −0.0999, 0.0002, 0.685),
which reproduces the paper's digits, and (b) the design our run selects with the knee rule (the
paper does not say how it chose its design); each with the true coverage of its zig-zag as the
robot drives it (the plan ``raptor plan --model paper --design`` writes), and for X* also of the
zig-zag as the paper's model lays it out (the reference point starting at the wall).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from raptor.footprint import optimise, paper_model, service, zigzag_paper

PAPER_TABLE1 = {  # time s, area missed, path m
    "nsga2-250": (0.0666, 0.87, 16.9),
    "nsga2-500": (0.182, 0.332, 15.2),
    "nsga2-2000": (1.424, 0.16, 14.6),
    "moead-100": (0.414, 0.37, 15.7),
}
PAPER_TABLE2 = {  # S_row, S_transition, area, path (printed digits; paths truncated)
    2.0: (1.401, 0.4951, 0.19, 7.089),
    3.0: (2.401, 0.4951, 0.21, 11.08),
    4.0: (3.401, 0.4951, 0.16, 15.08),
}
RUNS = (("nsga2-250", "nsga2", 250), ("nsga2-500", "nsga2", 500),
        ("nsga2-2000", "nsga2", 2000), ("moead-100", "moead", 100))


def table1(seeds: list[int], gens: int) -> list[dict]:
    problem = optimise.PaperProblem(length_m=4.0, width_m=2.0)
    ref = service.hv_reference(4.0, 2.0)
    for algorithm in ("nsga2", "moead"):       # pymoo's imports, not its speed
        optimise.optimise(problem, algorithm=algorithm, pop=20, gens=2, seed=0)
    rows = []
    for name, algorithm, pop in RUNS:
        results = [optimise.optimise(problem, algorithm=algorithm, pop=pop, gens=gens, seed=s)
                   for s in seeds]
        rows.append({
            "run": name, "gens": gens, "seeds": seeds,
            "time_s": statistics.median(r.wall_s for r in results),
            "front_size": statistics.median(len(r.F) for r in results),
            "best_area_m2": min(float(r.F[:, 0].min()) for r in results),
            "best_path_m": min(float(r.F[:, 1].min()) for r in results),
            "hypervolume": statistics.median(optimise.hypervolume(r.F, ref) for r in results),
            "hv_reference": ref,
            "paper": dict(zip(("time_s", "area_m2", "path_m"), PAPER_TABLE1[name], strict=True)),
        })
    return rows


def _true_coverage(design, length_m: float, *, driven: bool = True) -> float:
    """True coverage (1 cm raster, continuous capture) of the design's paper zig-zag: as the
    robot drives it (``driven``: :func:`raptor.footprint.service.paper_plan`, the plan
    ``raptor plan --model paper --design ... --evaluate`` writes and measures: row 0 starts
    half the body's length + 3 cm from the wall, every turn a half-diagonal + 3 cm from the
    walls), or as the paper's model lays it out (the reference point from the wall, rows at
    b/2 + k·S_transition, turns at the reach)."""
    from raptor.footprint import true_model
    from raptor.footprint.camera import CameraModel

    design = tuple(float(v) for v in design)
    if driven:
        req = service.parse_request({"bed": {"length_m": length_m, "width_m": 2.0},
                                     "model": "paper", "design": list(design)})
        plan = service.paper_plan(design, req)
    else:
        plan = zigzag_paper.build_plan(design, length_m=length_m, width_m=2.0)
    return true_model.evaluate_plan_coverage(plan, CameraModel(), design).coverage_fraction


def table2(seed: int, gens: int) -> list[dict]:
    rows = []
    for length_m, paper in PAPER_TABLE2.items():
        at_star = zigzag_paper.figures(paper_model.PAPER_DESIGN, length_m=length_m, width_m=2.0)
        problem = optimise.PaperProblem(length_m=length_m, width_m=2.0)
        res = optimise.optimise(problem, algorithm="nsga2", pop=2000, gens=gens, seed=seed)
        k = optimise.select(res.F, "knee")
        knee = zigzag_paper.figures(tuple(res.X[k]), length_m=length_m, width_m=2.0)
        ref = service.hv_reference(length_m, 2.0)
        rows.append({
            "bed": f"{length_m:g}x2",
            "paper": dict(zip(("s_row_m", "s_transition_m", "area_m2", "path_m"), paper,
                              strict=True)),
            "ours_at_paper_design": {"s_row_m": at_star.row_length_m,
                                     "s_transition_m": at_star.transition_length_m,
                                     "area_m2": at_star.area_missed_m2,
                                     "path_m": at_star.path_length_m,
                                     "n_rows": at_star.n_rows,
                                     "true_coverage": _true_coverage(paper_model.PAPER_DESIGN,
                                                                     length_m),
                                     "true_coverage_model_layout": _true_coverage(
                                         paper_model.PAPER_DESIGN, length_m, driven=False)},
            "ours_knee": {"design": [float(v) for v in res.X[k]],
                          "s_row_m": knee.row_length_m,
                          "s_transition_m": knee.transition_length_m,
                          "area_m2": knee.area_missed_m2, "path_m": knee.path_length_m,
                          "n_rows": knee.n_rows,
                          "true_coverage": _true_coverage(res.X[k], length_m)},
            "time_s": res.wall_s, "front_size": len(res.F),
            "hypervolume": optimise.hypervolume(res.F, ref), "hv_reference": ref,
        })
    return rows


def print_tables(t1: list[dict], t2: list[dict]) -> None:
    ref = t1[0]["hv_reference"]
    print(f"Table 1 — 4 x 2 m, {t1[0]['gens']} generations, seeds {t1[0]['seeds']} "
          f"(time: median; best: over the seeds); hypervolume reference point "
          f"(area {ref[0]:g} m2, path {ref[1]:g} m)")
    print(f"{'run':<11} {'time s':>8} {'paper':>7} | {'front':>5} | {'best area':>9} "
          f"{'paper':>6} | {'best path':>9} {'paper':>6} | {'HV':>7}")
    for r in t1:
        p = r["paper"]
        print(f"{r['run']:<11} {r['time_s']:8.3f} {p['time_s']:7.4f} | {r['front_size']:5.0f} | "
              f"{r['best_area_m2']:9.3f} {p['area_m2']:6.3f} | {r['best_path_m']:9.3f} "
              f"{p['path_m']:6.1f} | {r['hypervolume']:7.3f}")
    print("\n".join([
        "  Times are of the paper's order; they depend on the machine and its load (this VM's",
        "  2 cores are shared). The paper's best areas/paths are NOT reproducible under the",
        "  reading that reproduces Table 2: that closed form reaches ~0.02 m2 (more rows) and",
        "  14.85 m (yaw α ≈ 0.46 lengthens the view's reach, paid for by the S4 = n·L·l·sin α",
        "  term) on its front; the paper's objective must differ in ways its text does not",
        "  reveal (reading guide §6), so we do not tune the model to those numbers.",
        ""]))
    print("Table 2 — NSGA-II 2000: the closed form at the paper's X* = (-0.1499, -0.0999, 0.0002, "
          "0.685), and at our knee-selected design")
    print(f"{'bed':<4} {'':<9} {'S_row':>7} {'S_trans':>8} {'area m2':>8} {'path m':>8} "
          f"{'rows':>4} {'true cov':>8} | {'design (x, y, α, β)':<32} | {'time s':>6} "
          f"{'front':>5} {'HV':>7}")
    for r in t2:
        p, s, k = r["paper"], r["ours_at_paper_design"], r["ours_knee"]
        print(f"{r['bed']:<4} {'paper':<9} {p['s_row_m']:7.3f} {p['s_transition_m']:8.4f} "
              f"{p['area_m2']:8.3f} {p['path_m']:8.3f} {4:4d} {'':>8} |")
        print(f"{'':<4} {'ours @X*':<9} {s['s_row_m']:7.4f} {s['s_transition_m']:8.4f} "
              f"{s['area_m2']:8.4f} {s['path_m']:8.4f} {s['n_rows']:4d} "
              f"{100 * s['true_coverage']:7.2f}% |")
        d = ", ".join(f"{v:.4f}" for v in k["design"])
        print(f"{'':<4} {'ours knee':<9} {k['s_row_m']:7.4f} {k['s_transition_m']:8.4f} "
              f"{k['area_m2']:8.4f} {k['path_m']:8.4f} {k['n_rows']:4d} "
              f"{100 * k['true_coverage']:7.2f}% | {d:<32} | "
              f"{r['time_s']:6.3f} {r['front_size']:5d} {r['hypervolume']:7.3f}")
    layout = ", ".join(
        f"{r['bed']} {100 * r['ours_at_paper_design']['true_coverage_model_layout']:.2f}%"
        for r in t2)
    print("  'true cov' is of the zig-zag as the robot drives it (`raptor plan --model paper "
          "--design ... --evaluate`:\n  the body inside the bed, the turns a half-diagonal + 3 cm "
          "from the walls); the paper's own layout\n  (the reference point from the wall, rows at "
          f"b/2 + k·S_t) sees at X*: {layout}")
    print("  HV reference point per bed: (0.25·L·B m2, 2.5·L·B m). The paper's printed paths "
          "are truncated\n  (15.0893 -> 15.08). The paper does not say how it picked its design "
          "from the front; our knee\n  rule picks a design on the same four-row plateau with "
          "less closed-form area and a slightly\n  longer path. 'true cov': what the camera "
          "really sees along the driven zig-zag (1 cm raster,\n  continuous capture) — the "
          "closed form's ~0.19 m2 missed is far from the truth; `raptor plan\n  --model true "
          "--select max-coverage --max-path 15.09` optimises the real thing.")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3", help="seeds for Table 1 (1,2,3)")
    ap.add_argument("--gens", type=int, default=10, help="generations per run (10)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead")
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    t1, t2 = table1(seeds, args.gens), table2(seeds[0], args.gens)
    if args.json:
        json.dump({"table1": t1, "table2": t2}, sys.stdout, indent=1)
        print()
    else:
        print_tables(t1, t2)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""What a simulated mission achieved, measured against the simulator's ground truth.

Inputs are the files a run leaves behind: the plan (JSON), the ground-truth log of ``raptor
sim`` (``truth.jsonl``, loop time) and the runtime's capture (its decoded ``/pose`` channel — the
fused estimate — and ``/mission/state``). Because both processes run on the same scaled clock,
their times line up without an offset.

The true coverage of the *executed* run is the plan's camera footprint (its mount and camera)
swept along the ground-truth poses between mission start and end: the hull of the footprint at
each pair of consecutive poses, rasterised over the bed. Nothing counts as covered that was not
driven.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The paper's Table 3 (experiments with the NSGA2-2000 solutions): time [s], path [m].
PAPER_TABLE3 = {"2x2": (68.37, 7.452), "3x2": (82.237, 11.97), "4x2": (117.28, 15.96)}


@dataclass(frozen=True)
class Trajectory:
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def between(self, t0_s: float, t1_s: float) -> Trajectory:
        keep = (self.t_s >= t0_s) & (self.t_s <= t1_s)
        return Trajectory(self.t_s[keep], self.x_m[keep], self.y_m[keep], self.yaw_rad[keep])

    @property
    def path_length_m(self) -> float:
        return float(np.hypot(np.diff(self.x_m), np.diff(self.y_m)).sum())

    def poses(self) -> np.ndarray:
        return np.column_stack([self.x_m, self.y_m, self.yaw_rad])


def _trajectory(rows: list[tuple[float, float, float, float]]) -> Trajectory:
    arr = np.asarray(rows, dtype=float).reshape(-1, 4)
    order = np.argsort(arr[:, 0], kind="stable")
    arr = arr[order]
    return Trajectory(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])


def truth_collisions(path: str | Path) -> int:
    """How many times the body touched a wall (the truth log's last complete line)."""
    last = 0
    with open(path) as f:
        for line in f:
            try:
                last = json.loads(line)["collisions"]
            except (json.JSONDecodeError, KeyError):
                continue
    return last


def truth_falls(path: str | Path) -> int:
    """How many times the robot fell into an opening (0 or 1: a fall stops the world)."""
    return sum(e["event"] == "fall" for e in truth_events(path))


def truth_events(path: str | Path) -> list[dict[str, Any]]:
    """The collisions and falls of the truth log, in order: ``{"event": "collision"|"fall",
    "t_s", "x_m", "y_m", "yaw_rad", "feature", "kind"}`` (falls add ``wheel``, ``at``)."""
    events: list[dict[str, Any]] = []
    with open(path) as f:
        for line in f:
            try:
                events += json.loads(line).get("events", [])
            except json.JSONDecodeError:
                continue
    return events


def load_truth(path: str | Path) -> Trajectory:
    rows = []
    with open(path) as f:
        for line in f:
            try:
                d = json.loads(line)
                rows.append((d["t_s"], d["x_m"], d["y_m"], d["yaw_rad"]))
            except (json.JSONDecodeError, KeyError):
                continue  # a torn last line after a kill
    return _trajectory(rows)


def fused_from_capture(capture: Any) -> Trajectory:
    rows = [(r.t_s, r.obj["x_m"], r.obj["y_m"], r.obj["yaw_rad"])
            for r in capture.json if r.topic == "/pose"]
    return _trajectory(rows)


def mission_states(capture: Any) -> list[tuple[float, str, str]]:
    return [(r.t_s, r.obj.get("state", ""), r.obj.get("reason", ""))
            for r in capture.json if r.topic == "/mission/state"]


def mission_window(states: list[tuple[float, str, str]]) -> tuple[float, float] | None:
    """(start, end) loop times: leaving ``idle`` for the first time, reaching ``done``."""
    start = next((t for t, s, _ in states if s not in ("idle", "")), None)
    end = next((t for t, s, _ in states if s == "done"), None)
    if start is None:
        return None
    return start, end if end is not None else states[-1][0]


def _decimate(poses: np.ndarray, step_m: float, step_rad: float) -> np.ndarray:
    keep = [0]
    for i in range(1, len(poses)):
        p, q = poses[keep[-1]], poses[i]
        if (math.hypot(q[0] - p[0], q[1] - p[1]) >= step_m
                or abs(math.remainder(q[2] - p[2], math.tau)) >= step_rad):
            keep.append(i)
    if keep[-1] != len(poses) - 1:
        keep.append(len(poses) - 1)
    return poses[keep]


def trajectory_coverage(traj: Trajectory, plan_doc: dict[str, Any],
                        resolution_m: float = 0.01) -> tuple[float, float, np.ndarray]:
    """(coverage fraction, area missed m², covered raster [iy, ix]) of the footprint swept
    along ``traj`` over the plan's bed."""
    from raptor.footprint.camera import CameraModel, footprint_robot
    from raptor.footprint.coverage_raster import BedGrid, rasterise_convex
    from raptor.footprint.sweep import convex_hull, place

    length_m, width_m = plan_doc["bed"]["length_m"], plan_doc["bed"]["width_m"]
    cam_doc = plan_doc.get("camera", {})
    camera = CameraModel(**{k: cam_doc[k] for k in ("height_m", "fov_rad") if k in cam_doc})
    d = plan_doc["design"]
    footprint = footprint_robot(camera, (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"]))
    grid = BedGrid(length_m, width_m, resolution_m)
    if len(traj) == 0 or len(footprint) == 0:
        return 0.0, length_m * width_m, np.zeros((grid.ny, grid.nx), dtype=bool)
    poses = _decimate(traj.poses(), resolution_m, 0.02)
    placed = place(footprint, poses)
    hulls = [convex_hull(np.vstack([placed[i], placed[i + 1]]))[None]
             for i in range(len(placed) - 1)]
    covered = rasterise_convex(grid, hulls or [placed[:1]])
    fraction = float(covered.mean())
    return fraction, (1.0 - fraction) * length_m * width_m, covered


def position_errors(fused: Trajectory, truth: Trajectory) -> np.ndarray:
    """Distance between each fused pose and the truth interpolated at its time."""
    if len(fused) == 0 or len(truth) < 2:
        return np.zeros(0)
    inside = (fused.t_s >= truth.t_s[0]) & (fused.t_s <= truth.t_s[-1])
    t = fused.t_s[inside]
    tx = np.interp(t, truth.t_s, truth.x_m)
    ty = np.interp(t, truth.t_s, truth.y_m)
    return np.hypot(fused.x_m[inside] - tx, fused.y_m[inside] - ty)


def plot_trajectories(plan_doc: dict[str, Any], truth: Trajectory, fused: Trajectory,
                      path: Path) -> Path:
    """The fused trajectory over the bed with the ground truth and the plan (the paper's
    Figures 15–17)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    length_m, width_m = plan_doc["bed"]["length_m"], plan_doc["bed"]["width_m"]
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.add_patch(plt.Rectangle((0, 0), length_m, width_m, fill=False, lw=1.5, color="k"))
    xs, ys = [], []
    for m in plan_doc["motions"]:
        if m["kind"] == "straight":
            xs += [m["from_m"][0], m["to_m"][0], None]
            ys += [m["from_m"][1], m["to_m"][1], None]
    ax.plot(xs, ys, color="0.7", lw=3, label="plan")
    ax.plot(truth.x_m, truth.y_m, color="tab:green", lw=1.2, label="ground truth")
    ax.plot(fused.x_m, fused.y_m, color="tab:blue", lw=0.8, ls="--", label="fused (EKF)")
    ax.set_aspect("equal")
    ax.set_xlim(-0.1, length_m + 0.1)
    ax.set_ylim(-0.1, width_m + 0.1)
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(f"executed trajectory on the {length_m:g} x {width_m:g} m bed", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def build_report(plan_doc: dict[str, Any], truth: Trajectory, capture: Any, *,
                 bed: str, speed: float, wall_s: float, driver_counters: dict[str, Any],
                 out_dir: Path, capture_path: str, collisions: int = 0) -> dict[str, Any]:
    """The report's figures (``report.json``) and its plots in ``out_dir``."""
    from raptor.footprint import plots

    states = mission_states(capture)
    window = mission_window(states)
    fused = fused_from_capture(capture)
    driven = truth.between(*window) if window else truth
    fraction, missed_m2, covered = trajectory_coverage(driven, plan_doc)
    errors = position_errors(fused.between(*window) if window else fused, truth)
    predicted = (plan_doc.get("true_coverage") or {}).get("coverage_fraction")
    final_error = None
    if len(fused) and len(driven):
        final_error = math.hypot(fused.x_m[-1] - truth.x_m[-1], fused.y_m[-1] - truth.y_m[-1])
    paper = PAPER_TABLE3.get(bed)
    planned = plan_doc["objectives"]["path_length_m"]
    from raptor.plan import plan_from_json

    drive_m = plan_from_json(plan_doc).path_length_m
    report = {
        "bed": bed,
        "model": plan_doc.get("model"),
        "mission_state": states[-1][1] if states else "unknown",
        "mission_reason": states[-1][2] if states else "",
        "planned_path_m": drive_m,
        "planned_objective_path_m": planned,
        "executed_path_m": driven.path_length_m,
        "path_overshoot_fraction": driven.path_length_m / drive_m - 1 if drive_m else None,
        "mission_time_s": window[1] - window[0] if window else None,
        "true_coverage_fraction": fraction,
        "area_missed_m2": missed_m2,
        "predicted_coverage_fraction": predicted,
        "ekf_rms_m": float(np.sqrt(np.mean(errors**2))) if len(errors) else None,
        "ekf_max_m": float(errors.max()) if len(errors) else None,
        "final_pose_error_m": final_error,
        "collisions": collisions,
        "driver_counters": driver_counters,
        "speed": speed,
        "wall_s": wall_s,
        "capture": capture_path,
        "paper_table3": {"time_s": paper[0], "path_m": paper[1]} if paper else None,
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    report["plots"] = [str(p) for p in (
        plot_trajectories(plan_doc, truth, fused, out_dir / "trajectory.png"),
        plots.coverage_map(covered, plan_doc, out_dir / "coverage_executed.png",
                           title=f"executed run: {100 * fraction:.2f} % seen, "
                                 f"{missed_m2:.3f} m² missed (red)"),
    )]
    if plan_doc.get("front"):
        report["plots"].append(str(plots.front_objectives(plan_doc,
                                                          out_dir / "pareto_front.png")))
    return report


def _coverage_rows(r: dict[str, Any], f: Callable[[Any, str], str]) -> list[tuple[str, str, str]]:
    """The executed run's coverage rows. The executed figure is of the bed's bounding
    rectangle; on a ceiling whose target is not that rectangle (an L, voids, obstacles) the
    plan predicts the *visible* target's, and side by side they read as a 20-point miss (B3:
    80.77 % against 99.61 %). There the rectangle's rows say what they are, and the
    comparison is the bed section's visible coverage executed / predicted."""
    executed = f(100 * r["true_coverage_fraction"], ".2f")
    if (r.get("ceiling_bed") or {}).get("target_is_rectangle") is False:
        return [("bounding rectangle seen, executed [%]", executed, ""),
                ("bounding rectangle unseen [m²]", f(r["area_missed_m2"], ".4f"), "")]
    predicted = r["predicted_coverage_fraction"]
    return [("true coverage, executed [%]", executed, ""),
            ("true coverage, predicted [%]",
             f(None if predicted is None else 100 * predicted, ".2f"), ""),
            ("area missed [m²]", f(r["area_missed_m2"], ".4f"), "")]


def format_report(r: dict[str, Any]) -> str:
    def f(v: Any, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    paper = r.get("paper_table3") or {}
    rows = [
        ("mission", r["mission_state"], ""),
        ("planned drive path [m]", f(r["planned_path_m"], ".3f"), ""),
        ("executed path [m]", f(r["executed_path_m"], ".3f"), f(paper.get("path_m"), ".3f")),
        ("mission time at real-time scale [s]", f(r["mission_time_s"], ".1f"),
         f(paper.get("time_s"), ".2f")),
        *_coverage_rows(r, f),
        ("EKF position error RMS / max [m]",
         f"{f(r['ekf_rms_m'], '.4f')} / {f(r['ekf_max_m'], '.4f')}", ""),
        ("final pose error [m]", f(r["final_pose_error_m"], ".4f"), ""),
        ("wall collisions", str(r.get("collisions", 0)), ""),
        ("wall time [s]", f(r["wall_s"], ".1f"), ""),
    ]
    if r.get("achieved_speed") is not None:
        rows.append(("speed asked / achieved [x real time]",
                     f"{r['speed']:g} / {r['achieved_speed']:.2f}", ""))
    width = max(len(a) for a, _, _ in rows)
    lines = [f"{'':<{width}}  {'Raptor':>14}  {'paper Table 3':>14}"]
    lines += [f"{a:<{width}}  {b:>14}  {c:>14}" for a, b, c in rows]
    if r.get("ceiling_bed"):
        lines += format_bed(r["ceiling_bed"])
    if r["mission_state"] != "done":
        lines.append(f"mission ended {r['mission_state']}: "
                     f"{r.get('mission_reason') or 'no reason recorded'}")
    if r.get("clock"):
        lines.append(f"clock: {r['clock']}")
    for tip in r.get("advice") or []:
        lines.append(f"note: {tip}")
    for dev, counters in (r.get("driver_counters") or {}).items():
        flat = _flatten(counters)
        nonzero = {k: v for k, v in flat.items() if isinstance(v, int) and v}
        lines.append(f"counters {dev}: " + ", ".join(f"{k}={v}" for k, v in nonzero.items()))
    return "\n".join(lines)


def advice(r: dict[str, Any], *, lockstep: bool) -> list[str]:
    """What to try after this run: why it faulted, or that the host slowed it down."""
    tips: list[str] = []
    state, reason = r["mission_state"], (r.get("mission_reason") or "").lower()
    speed, achieved = r.get("speed"), r.get("achieved_speed")
    if state != "done":
        if "schedule" in reason:
            tips.append("the host could not run the control loop on time (a busy CPU): "
                        + ("lower --speed" if lockstep else
                           "run without --processes (lockstep is immune to a busy host) or "
                           "lower --speed"))
        elif "battery" in reason:
            tips.append("the simulated battery ran low: a smaller bed, or a larger battery "
                        "in a sim config ([battery])")
        elif "controller" in reason or "e-stop" in reason or "status" in reason:
            tips.append("a controller reported a fault: see logs/ and the capture "
                        "(raptor capture info)")
        else:
            tips.append(f"see {r.get('capture', 'the capture')} (raptor capture info, raptor "
                        f"replay) and logs/")
    if achieved is not None and speed and achieved < 0.9 * speed:
        tips.append(f"the host was busy: the simulation ran at x{achieved:.2f} instead of "
                    f"x{speed:g} (slower, not wrong: lockstep time waits for the CPU)")
    return tips


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        elif not isinstance(v, bool):
            out[f"{prefix}{k}"] = v
    return out


def format_bed(b: dict[str, Any]) -> list[str]:
    """The bed section as table lines (label, value)."""
    def pct(v: float | None) -> str:
        return "n/a" if v is None else f"{100 * v:.2f}"

    def num(v: float | None, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    rows = [
        (f"bed {b['name']}: visible coverage executed / predicted [%]",
         f"{pct(b['visible_coverage_executed'])} / {pct(b['visible_coverage_predicted'])}"),
        ("bed collisions (mapped) / falls", f"{b['bed_collisions']} / {b['falls']}"),
        ("min body clearance on the truth [m]",
         f"{num(b['min_clearance_m'], '.4f')} ({b['min_clearance_part']})"),
        ("mission time measured / predicted [s]",
         f"{num(b['time_s_measured'], '.1f')} / {num(b['time_s_predicted'], '.1f')}"),
        ("energy runtime / battery truth / predicted [J]",
         f"{num(b['energy_j_measured'], '.1f')} / {num(b['energy_j_battery_truth'], '.1f')} / "
         f"{num(b['energy_j_predicted'], '.1f')}"),
        ("energy per m of row / per rad of turn [J]",
         f"{num(b['row_j_per_m'], '.2f')} / {num(b['turn_j_per_rad'], '.2f')}"),
    ]
    rows += [(f"contacts with {k} (unmapped)", str(n))
             for k, n in b["unmapped_contacts"].items()]
    width = max(len(a) for a, _ in rows)
    return [f"{a:<{width}}  {v}" for a, v in rows]

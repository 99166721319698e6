"""PNG plots of a plan document (matplotlib, Agg backend; no display needed).

* :func:`front_objectives` — the Pareto front in objective space (area missed against path),
  the selected design marked, like the paper's Figs. 7–14 (left panels);
* :func:`front_design` — the same front in design space (every pair of x, y, α, β), coloured by
  area missed, like the figures' design-space panels;
* :func:`bed_plot` — the bed (:mod:`raptor.bed`): outline, voids, hatches, rods, obstacles,
  keep-outs (a plan without a ``bed_file`` is its L × B rectangle);
* :func:`path_plot` — the bed, the cells (when the plan's motions carry ``cell``) and the path:
  rows, transitions, connectors (by the motions' ``role``) and in-place turns;
* :func:`coverage_map` — a raster of the bed (True/1 = seen, row 0 at Y = 0): seen, missed
  target (red), not a target (grey), unseeable target (purple, when given), the path over it;
* :func:`write_all` — ``bed.png``, ``path.png``, ``coverage.png``, ``front_objectives.png``,
  ``front_design.png`` into a directory; :func:`coverage_map_for` — the coverage map of a plan
  document, computed with the true-coverage model over the bed's target.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.patches import Rectangle

DESIGN_LABELS = (("x_m", "x [m]"), ("y_m", "y [m]"), ("alpha_rad", "α [rad]"),
                 ("beta_rad", "β [rad]"))


def _front_arrays(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    front = doc.get("front") or []
    X = np.array([[p["design"][k] for k, _ in DESIGN_LABELS] for p in front]).reshape(-1, 4)
    F = np.array([[p["objectives"]["area_missed_m2"], p["objectives"]["path_length_m"]]
                  for p in front]).reshape(-1, 2)
    return X, F


def _title(doc: dict) -> str:
    bed = doc["bed"]
    alg = doc.get("algorithm") or {}
    what = f"{alg['name']} pop {alg['pop']} × {alg['gens']} gens" if alg else "given design"
    return f"{doc.get('model', '')} model, {bed['length_m']:g} × {bed['width_m']:g} m, {what}"


def _front_times(doc: dict) -> np.ndarray | None:
    """Predicted mission time of each front member (NaN where unknown); None without any."""
    front = doc.get("front") or []
    t = [(p.get("predicted") or {}).get("time_s") for p in front]
    if not any(v is not None for v in t):
        return None
    return np.array([np.nan if v is None else v for v in t], dtype=float)


def front_objectives(doc: dict, path: Path) -> Path:
    """The front against path and, when the plan predicts times, against mission time."""
    _, F = _front_arrays(doc)
    times = _front_times(doc)
    panels = [("path length [m]", F[:, 1], doc["objectives"]["path_length_m"])]
    if times is not None and doc.get("predicted"):
        panels.append(("predicted mission time [s]", times, doc["predicted"]["time_s"]))
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 4.5), squeeze=False)
    o = doc["objectives"]
    for ax, (label, xs, x_sel) in zip(axes[0], panels, strict=True):
        ax.scatter(xs, F[:, 0], s=12, label=f"Pareto front ({len(F)})")
        ax.scatter([x_sel], [o["area_missed_m2"]], s=80, marker="*", color="crimson",
                   zorder=3, label=f"selected ({doc.get('selection', {}).get('rule', '')})")
        ax.set_xlabel(label)
        ax.set_ylabel("area missed [m²]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(_title(doc), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def front_design(doc: dict, path: Path) -> Path:
    X, F = _front_arrays(doc)
    pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
    fig, axes = plt.subplots(2, 3, figsize=(10, 6))
    sel = [doc["design"][k] for k, _ in DESIGN_LABELS]
    for ax, (i, j) in zip(axes.flat, pairs, strict=True):
        sc = ax.scatter(X[:, i], X[:, j], c=F[:, 0] if len(F) else None, s=10, cmap="viridis")
        ax.scatter([sel[i]], [sel[j]], s=80, marker="*", color="crimson", zorder=3)
        ax.set_xlabel(DESIGN_LABELS[i][1])
        ax.set_ylabel(DESIGN_LABELS[j][1])
        ax.grid(alpha=0.3)
    if len(F):
        fig.colorbar(sc, ax=axes, label="area missed [m²]", shrink=0.8)
    fig.suptitle(f"design space — {_title(doc)}", fontsize=9)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


#: how a motion role is drawn: colour, line width, line style, legend label
ROLE_STYLE = {
    "row": ("#1f4e9c", 1.6, "-", "row"),
    "transition": ("#7f7f7f", 1.1, "-", "transition between rows"),
    "connector": ("#c2188b", 1.4, "--", "connector between cells"),
    "scan": ("#2ca02c", 1.2, ":", "scan"),
}
CELL_COLOURS = ("#1f4e9c", "#d95f02", "#1b9e77", "#7570b3", "#e7298a", "#66a61e", "#a6761d",
                "#e6ab02")


def motion_role(m: dict) -> str:
    """A motion's role (``raptor.plan/1``'s ``role``; absent in older plans: a straight with a
    row number is a row, one without a transition, a rotate a turn)."""
    if m.get("role"):
        return str(m["role"]).lower()
    if m["kind"] == "rotate":
        return "turn"
    return "row" if m.get("row") is not None else "transition"


def plan_bed(doc: dict):
    """The plan's bed: its ``bed_file`` document when it carries one, else the L × B rectangle."""
    from raptor.bed import bed_from_json, rectangle

    if doc.get("bed_file"):
        return bed_from_json(doc["bed_file"], "plan bed_file")
    return rectangle(doc["bed"]["length_m"], doc["bed"]["width_m"])


def _patch(ax, geom, **style) -> None:
    import shapely
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for poly in shapely.get_parts(geom):
        if poly.is_empty or poly.geom_type != "Polygon":
            continue
        verts, codes = [], []
        for ring in (poly.exterior, *poly.interiors):
            xy = np.asarray(ring.coords)
            verts += xy.tolist()
            codes += [MplPath.MOVETO] + [MplPath.LINETO] * (len(xy) - 2) + [MplPath.CLOSEPOLY]
        ax.add_patch(PathPatch(MplPath(verts, codes), **style))
        style.pop("label", None)


def draw_bed(ax, bed) -> None:
    """Outline, voids (outline holes and void features), hatches, obstacles, rods (drawn at
    least 0.8 % of the bed across so that 5 mm rods show), keep-outs; one legend entry per
    kind present."""
    from shapely.geometry import Polygon as ShapelyPolygon

    from raptor.bed import FeatureKind

    _patch(ax, ShapelyPolygon(bed.outline.exterior), fill=False, lw=1.6, ec="k",
           label="outline")
    voids = [ShapelyPolygon(r) for r in bed.outline.interiors]
    voids += [f.footprint for f in bed.of_kind(FeatureKind.VOID)]
    style: dict[FeatureKind, dict[str, Any]] = {
        FeatureKind.HATCH: {"fc": "#fdd49e", "ec": "#d94801", "hatch": "xx", "label": "hatch"},
        FeatureKind.OBSTACLE: {"fc": "#525252", "ec": "k", "alpha": 0.8, "label": "obstacle"},
        FeatureKind.KEEPOUT: {"fc": "#ffff99", "ec": "#b8860b", "ls": "--",
                              "label": "keep-out (still a target)"}}
    for i, v in enumerate(voids):
        _patch(ax, v, fc="#d9d9d9", ec="k", hatch="//", label="void" if i == 0 else None)
    for kind, base in style.items():
        for i, f in enumerate(bed.of_kind(kind)):
            st = {**base, "label": base["label"] if i == 0 else None}
            if kind is FeatureKind.OBSTACLE and f.target_below:
                st["alpha"] = 0.4
            _patch(ax, f.footprint, **st)
    x0, y0, x1, y1 = bed.bounds
    rods = bed.of_kind(FeatureKind.ROD)
    for i, f in enumerate(rods):
        r = max(f.radius_m, 0.004 * max(x1 - x0, y1 - y0))
        ax.add_patch(plt.Circle((f.geometry.x, f.geometry.y), r, fc="k", ec="w", lw=0.5,
                                zorder=4, label="rod" if i == 0 else None))
    pad = 0.04 * max(x1 - x0, y1 - y0)
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")


def _draw_motions(ax, doc: dict, color: str | None = None, numbers: bool = True) -> None:
    """Straights by role (rows by cell when the plan has cells), turns as dots, the start."""
    shown: set[str] = set()
    turns: list[tuple[float, float]] = []
    for m in doc["motions"]:
        role = motion_role(m)
        if m["kind"] == "rotate":
            turns.append(tuple(m["at_m"]))
            continue
        colour, lw, ls, label = ROLE_STYLE.get(role, ROLE_STYLE["transition"])
        if role == "row" and m.get("cell") is not None:
            colour = CELL_COLOURS[int(m["cell"]) % len(CELL_COLOURS)]
        if color is not None and role == "row":
            colour = color
        (x0, y0), (x1, y1) = m["from_m"], m["to_m"]
        ax.plot([x0, x1], [y0, y1], color=colour, lw=lw, ls=ls,
                label=None if role in shown else label, zorder=3)
        shown.add(role)
        ax.annotate("", xy=(x1, y1), xytext=(0.5 * (x0 + x1), 0.5 * (y0 + y1)),
                    arrowprops={"arrowstyle": "->", "color": colour, "lw": lw}, zorder=3)
        if numbers and m.get("row") is not None:
            ax.text((x0 + x1) / 2, (y0 + y1) / 2, str(m["row"]), fontsize=6, color=colour,
                    ha="center", va="bottom")
    if turns:
        t = np.asarray(turns)
        ax.plot(t[:, 0], t[:, 1], ".", color="k", ms=3, label="turn in place", zorder=4)
    s = doc["start"]
    ax.plot([s["x_m"]], [s["y_m"]], "o", color="green", ms=7, label="start", zorder=5)
    ax.arrow(s["x_m"], s["y_m"], 0.12 * np.cos(s["yaw_rad"]), 0.12 * np.sin(s["yaw_rad"]),
             color="green", width=0.01, zorder=5)


def _cells_in(doc: dict) -> list[int]:
    return sorted({int(m["cell"]) for m in doc["motions"] if m.get("cell") is not None})


def _draw_cells(ax, doc: dict) -> None:
    """The plan's cells (``cells``: polygons the rows' turning centres span), else each cell's
    rows' extent, outlined in its colour and numbered (when the plan has cells)."""
    if doc.get("cells"):
        for cell in doc["cells"]:
            c = int(cell["index"])
            colour = CELL_COLOURS[c % len(CELL_COLOURS)]
            xy = np.asarray(cell["polygon"], dtype=float)
            ax.add_patch(plt.Polygon(xy, closed=True, fc=colour, alpha=0.10, ec=colour,
                                     lw=1.0, ls=":"))
            from shapely.geometry import Polygon as ShapelyPolygon
            at = ShapelyPolygon(xy).representative_point()
            ax.text(at.x, at.y, f"cell {c}", fontsize=8, color=colour, ha="center",
                    va="center", weight="bold", zorder=6)
        return
    for c in _cells_in(doc):
        pts = np.array([p for m in doc["motions"] if m.get("cell") == c and m["kind"] ==
                        "straight" for p in (m["from_m"], m["to_m"])])
        if not len(pts):
            continue
        colour = CELL_COLOURS[c % len(CELL_COLOURS)]
        (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=True, fc=colour, alpha=0.08,
                               ec=colour, lw=1.0, ls=":"))
        ax.text(x0, y1, f"cell {c}", fontsize=7, color=colour, va="bottom")


def path_plot(doc: dict, path: Path) -> Path:
    """The bed, the cells and the path: rows, transitions, connectors and turns by role."""
    bed = plan_bed(doc)
    x0, y0, x1, y1 = bed.bounds
    fig, ax = plt.subplots(figsize=(9, max(3.5, 9 * (y1 - y0) / max(x1 - x0, 1e-9) + 1.2)))
    draw_bed(ax, bed)
    _draw_cells(ax, doc)
    _draw_motions(ax, doc)
    straights = [m for m in doc["motions"] if m["kind"] == "straight"]
    driven = sum(float(np.hypot(*np.subtract(m["to_m"], m["from_m"]))) for m in straights)
    cells = _cells_in(doc)
    what = f"{len(cells)} cells, " if cells else ""
    rows = len({m.get("row") for m in straights if m.get("row") is not None})
    ax.set_title(f"path: {what}{rows} rows, driven path {driven:.2f} m — {_title(doc)}",
                 fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def bed_plot(doc: dict, path: Path) -> Path:
    """The bed alone: outline, voids, hatches, rods, obstacles, keep-outs."""
    bed = plan_bed(doc)
    fig, ax = plt.subplots(figsize=(8, 5))
    draw_bed(ax, bed)
    ax.set_title(f"bed {bed.name}: {bed.outline.area:.2f} m², target {bed.target.area:.2f} m², "
                 f"{len(bed.features)} features", fontsize=9)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


#: coverage map classes and their colours
SEEN, MISSED, NOT_TARGET, UNSEEABLE = 0, 1, 2, 3
MAP_COLOURS = ListedColormap(["#e8f4e8", "#d62728", "#bdbdbd", "#6a3d9a"])


def classify(seen: np.ndarray, target: np.ndarray,
             unseeable: np.ndarray | None = None) -> np.ndarray:
    """Per raster cell: seen, missed (target not seen), not a target, unseeable (target that no
    admissible pose can see; never counted as missed)."""
    out = np.full(seen.shape, NOT_TARGET, dtype=np.int8)
    out[target & seen] = SEEN
    out[target & ~seen] = MISSED
    if unseeable is not None:
        out[target & unseeable & ~seen] = UNSEEABLE
    return out


def coverage_map(seen: np.ndarray, doc: dict, path: Path, title: str = "",
                 target: np.ndarray | None = None, unseeable: np.ndarray | None = None,
                 extent: tuple[float, float, float, float] | None = None) -> Path:
    """Draw ``seen`` (rows along Y from 0, columns along X from 0) over the bed of ``doc``:
    seen, missed target (red), not a target (grey), unseeable target (purple)."""
    L, B = doc["bed"]["length_m"], doc["bed"]["width_m"]
    seen = np.asarray(seen, dtype=float) > 0.5
    target = np.ones_like(seen) if target is None else target
    classes = classify(seen, target, unseeable)
    bed = plan_bed(doc)
    fig, ax = plt.subplots(figsize=(9, max(3.5, 9 * B / L + 1.2)))
    ax.imshow(classes, origin="lower", extent=extent or (0, L, 0, B), cmap=MAP_COLOURS,
              vmin=-0.5, vmax=3.5, interpolation="nearest")
    draw_bed(ax, bed)
    _draw_motions(ax, doc, color="#1f4e9c", numbers=False)
    cell_m2 = (L / seen.shape[1]) * (B / seen.shape[0])
    missed = float((classes == MISSED).sum()) * cell_m2
    unseen = float((classes == UNSEEABLE).sum()) * cell_m2
    visible = float(target.sum()) * cell_m2 - unseen
    for cls, label in ((MISSED, f"missed {missed:.4f} m²"),
                       (UNSEEABLE, f"unseeable {unseen:.4f} m²"),
                       (NOT_TARGET, "not a target")):
        if (classes == cls).any():
            ax.add_patch(Rectangle((0, 0), 0, 0, fc=MAP_COLOURS(cls), label=label))
    ax.set_title(title or f"coverage map: {100 * (1 - missed / max(visible, 1e-12)):.2f} % of "
                 f"the visible target seen, {missed:.4f} m² missed (red)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_all(doc: dict, directory: Path) -> list[Path]:
    """bed.png, path.png, coverage.png and, for an optimised plan, the fronts."""
    directory.mkdir(parents=True, exist_ok=True)
    out = [bed_plot(doc, directory / "bed.png"), path_plot(doc, directory / "path.png"),
           coverage_map_for(doc, directory / "coverage.png")]
    if doc.get("front"):
        out += [front_objectives(doc, directory / "front_objectives.png"),
                front_design(doc, directory / "front_design.png")]
    return out


def _target_mask(bed, shape: tuple[int, int], extent: tuple[float, float, float, float]
                 ) -> np.ndarray:
    return _geometry_mask(bed.target, shape, extent)


def _geometry_mask(geom, shape: tuple[int, int], extent: tuple[float, float, float, float]
                   ) -> np.ndarray:
    """Which raster cells of ``shape`` over ``extent`` have their centre inside ``geom``."""
    import shapely

    ny, nx = shape
    x0, x1, y0, y1 = extent
    xs = x0 + (np.arange(nx) + 0.5) * (x1 - x0) / nx
    ys = y0 + (np.arange(ny) + 0.5) * (y1 - y0) / ny
    X, Y = np.meshgrid(xs, ys)
    return shapely.contains_xy(geom, X, Y)


def coverage_map_for(doc: dict, path: Path, resolution_m: float | None = None) -> Path:
    """The true coverage map of a plan document (its motions, camera and mount), over the
    bed's target (voids and obstacles without ``target_below`` are not targets)."""
    from raptor.footprint import true_model
    from raptor.footprint.camera import CameraModel
    from raptor.plan import plan_from_json

    plan = plan_from_json(doc)
    L, B = doc["bed"]["length_m"], doc["bed"]["width_m"]
    resolution_m = resolution_m or max(0.01, max(L, B) / 1500)
    cam = CameraModel(height_m=doc["camera"]["height_m"], fov_rad=doc["camera"]["fov_rad"])
    d = doc["design"]
    mount = (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"])
    result = true_model.evaluate_plan_coverage(plan, cam, mount, resolution_m=resolution_m)
    extent = (0.0, L, 0.0, B)
    target = _target_mask(plan_bed(doc), result.covered.shape, extent)
    unseeable = None
    if doc.get("unseeable"):
        from shapely.geometry import shape
        unseeable = _geometry_mask(shape(doc["unseeable"]), result.covered.shape, extent)
    seen = np.asarray(result.covered, dtype=float) > 0.5
    cell_m2 = (L / seen.shape[1]) * (B / seen.shape[0])
    missed = float((target & ~seen).sum()) * cell_m2
    frac = 1.0 - missed / max(float(target.sum()) * cell_m2, 1e-12)
    path.parent.mkdir(parents=True, exist_ok=True)
    return coverage_map(result.covered, doc, path,
                        f"true coverage ({doc.get('model')} plan): {100 * frac:.2f} % of the "
                        f"target seen, {missed:.4f} m² missed (red)", target=target,
                        unseeable=unseeable, extent=extent)

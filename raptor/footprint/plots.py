"""PNG plots of a plan document (matplotlib, Agg backend; no display needed).

* :func:`front_objectives` — the Pareto front in objective space (area missed against path),
  the selected design marked, like the paper's Figs. 7–14 (left panels);
* :func:`front_design` — the same front in design space (every pair of x, y, α, β), coloured by
  area missed, like the figures' design-space panels;
* :func:`zigzag_path` — the plan's motions over the L × B bed (rows numbered, start marked);
* :func:`coverage_map` — a raster of the bed (boolean or float, True/1 = seen, row 0 at Y = 0)
  with the missed cells in red and the path drawn over it;
* :func:`write_all` — the first three into a directory; :func:`coverage_map_for` — the
  coverage map of a plan document, computed with the true-coverage model.
"""

from __future__ import annotations

from pathlib import Path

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


def front_objectives(doc: dict, path: Path) -> Path:
    _, F = _front_arrays(doc)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.scatter(F[:, 1], F[:, 0], s=12, label=f"Pareto front ({len(F)})")
    o = doc["objectives"]
    ax.scatter([o["path_length_m"]], [o["area_missed_m2"]], s=80, marker="*", color="crimson",
               zorder=3, label=f"selected ({doc.get('selection', {}).get('rule', '')})")
    ax.set_xlabel("path length [m]")
    ax.set_ylabel("area missed [m²]")
    ax.set_title(_title(doc), fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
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


def _draw_motions(ax, doc: dict, color: str = "k") -> None:
    for m in doc["motions"]:
        if m["kind"] != "straight":
            continue
        (x0, y0), (x1, y1) = m["from_m"], m["to_m"]
        row = m.get("row")
        ax.annotate("", xy=(x1, y1), xytext=(x0, y0),
                    arrowprops={"arrowstyle": "->", "color": color if row is not None else "grey",
                                "lw": 1.4 if row is not None else 1.0})
        if row is not None:
            ax.text((x0 + x1) / 2, (y0 + y1) / 2, str(row), fontsize=7, color=color,
                    ha="center", va="bottom")
    s = doc["start"]
    ax.plot([s["x_m"]], [s["y_m"]], "o", color="green", ms=6, label="start")


def _bed_axes(ax, doc: dict) -> None:
    L, B = doc["bed"]["length_m"], doc["bed"]["width_m"]
    ax.add_patch(Rectangle((0, 0), L, B, fill=False, lw=1.5, ec="k"))
    pad = 0.05 * max(L, B)
    ax.set_xlim(-pad, L + pad)
    ax.set_ylim(-pad, B + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("X [m]")
    ax.set_ylabel("Y [m]")


def zigzag_path(doc: dict, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(8, 4.5))
    _bed_axes(ax, doc)
    _draw_motions(ax, doc)
    straights = [m for m in doc["motions"] if m["kind"] == "straight"]
    driven = sum(float(np.hypot(*np.subtract(m["to_m"], m["from_m"]))) for m in straights)
    ax.set_title(f"zig-zag: {doc['zigzag']['n_rows']} rows, driven path {driven:.2f} m — "
                 f"{_title(doc)}", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def coverage_map(seen: np.ndarray, doc: dict, path: Path, title: str = "") -> Path:
    """Draw ``seen`` (rows along Y from 0, columns along X from 0) over the bed of ``doc``."""
    L, B = doc["bed"]["length_m"], doc["bed"]["width_m"]
    seen = np.asarray(seen, dtype=float)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    cmap = ListedColormap(["#d62728", "#e8f4e8"]) if seen.max(initial=0) <= 1 else "viridis"
    ax.imshow(np.clip(seen, 0, 1), origin="lower", extent=(0, L, 0, B), cmap=cmap,
              vmin=0, vmax=1, interpolation="nearest")
    _bed_axes(ax, doc)
    _draw_motions(ax, doc)
    missed = 1.0 - float(np.clip(seen, 0, 1).mean())
    ax.set_title(title or f"coverage map: {100 * (1 - missed):.2f} % seen, "
                 f"{missed * L * B:.4f} m² missed (red)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_all(doc: dict, directory: Path) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    out = [zigzag_path(doc, directory / "zigzag.png")]
    if doc.get("front"):
        out += [front_objectives(doc, directory / "front_objectives.png"),
                front_design(doc, directory / "front_design.png")]
    return out


def coverage_map_for(doc: dict, path: Path, resolution_m: float = 0.01) -> Path:
    """The true coverage map of a plan document (its motions, camera and mount)."""
    from raptor.footprint import true_model
    from raptor.footprint.camera import CameraModel
    from raptor.plan import plan_from_json

    plan = plan_from_json(doc)
    cam = CameraModel(height_m=doc["camera"]["height_m"], fov_rad=doc["camera"]["fov_rad"])
    d = doc["design"]
    mount = (d["x_m"], d["y_m"], d["alpha_rad"], d["beta_rad"])
    result = true_model.evaluate_plan_coverage(plan, cam, mount, resolution_m=resolution_m)
    path.parent.mkdir(parents=True, exist_ok=True)
    return coverage_map(result.covered, doc, path,
                        f"true coverage ({doc.get('model')} plan): "
                        f"{100 * result.coverage_fraction:.2f} % seen, "
                        f"{result.area_missed_m2:.4f} m² missed (red)")

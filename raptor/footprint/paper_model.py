"""The paper's closed-form footprint model (Pathmakumar et al., Sensors 2021, eqs. 2–16).

Every function takes numpy arrays of designs ``(x, y, α, β)`` (any broadcastable shape) and
returns arrays, so one call evaluates a whole pymoo population. The equations are read as in
``shared/reference/paper-model-reading.md``, the only reading that reproduces the paper's Table 2:

* eq. 2  ``l = z·tan(β + θ/2)`` — β is the pitch from the nadir; one θ (the paper's "horizontal"
  field of view) is used in the side view too.
* eq. 3  ``b = 2·l·tan(θ/2)`` — the top-view footprint is a wedge with its apex at the camera.
* eq. 7  ``n_rows = floor(B/b)`` (``rows="round"`` is the other reading that fits Table 2; ceil
  does not). At least one row is kept so that a bed narrower than b still gets a plan.
* eq. 5  ``S_row = L − R`` **per row**, with the forward reach ``R = (b/2)·sin α + l·cos α − y``.
  The **minus** sign on y is the reading's key choice: the paper's y axis points backwards, so
  the physical forward offset of the camera is −y. Only −y makes y_min optimal (as the paper
  reports) with physically sensible hidden camera parameters.
* eq. 6  ``S_transition = 2·b·tan(θ/2)`` **per transition**, kept as written (≈ b at θ ≈ 53°).
* eq. 8  ``path = n_rows·S_row + (n_rows − 1)·S_transition`` — rows counted once (eq. 4 as
  written double-counts them and gives 58.9 m on 4×2, unlike Table 2).
* eq. 9  ``S1 = ((b/2)·cos α + l·sin α)/2 · ((b/2)·sin α + l·cos α)`` (the start trapezoid).
* eq. 10 ``S2 = ((b/2)·sin α + l·cos α)·x`` — signed in x, as written (it rewards x < 0; that is
  the paper's objective, reproduced, not a physical area).
* eq. 11 ``S4 = n_rows·L·l·sin α`` — the x part of ``(l·sin α + x)`` is **dropped**: with it, A is
  negative near the paper's optimum (−2.21 m² on 4×2), whereas the paper reports 0.16–0.21 m².
* eqs. 12–15, the triangle ABC missed at each transition: line A ``Y = 3b/2``, line B ``X = r``,
  circle O centred at ``(0, k)`` with ``r = l − y`` (−y again) and ``k = b/2`` (the robot on row
  1's centre line; with k = 0 line A never meets the circle for θ ≳ 37°). B = (r, k) is the
  tangent point, A = (r, 3b/2), C = (√(r² − b²), 3b/2); the shoelace formula (eq. 15) is taken as
  an absolute value: ``T = ½·b·(r − √(r² − b²))`` when r ≥ b, else 0 (no intersection).
* eq. 16 ``A = S1 + S2 + S4 + (n_rows − 1)·T``, in m² (the paper's tables say "Metres").

Hidden parameters the paper never states, inferred from Table 2: camera height z = 0.2251 m and
field of view θ = 0.92412 rad (52.95°). Bounds of eq. 18 (section 6.1, read as (min, max)):
x ∈ [−0.15, 0.15] m, y ∈ [−0.10, 0] m, α ∈ [0, 0.9547] rad, β ∈ [0, 0.687] rad.

At the paper's converged design X* = (−0.1499, −0.0999, 0.0002, 0.685) on B = 2 m this gives
l = 0.4991 m, b = 0.4971 m, n_rows = 4, S_row = L − 0.5990 m, S_transition = 0.4951 m, path
7.089 / 11.089 / 15.089 m for L = 2 / 3 / 4 m and A ≈ 0.186 m². The closed form is optimistic
about coverage and is kept to reproduce the paper; Raptor's real coverage is measured
geometrically (:mod:`raptor.footprint.true_model`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: camera height above the floor, m (inferred from the paper's Table 2)
DEFAULT_CAMERA_HEIGHT_M = 0.2251
#: field of view used for both image axes, rad (inferred from Table 2; 52.95°)
DEFAULT_FOV_RAD = 0.92412
#: bounds of eq. 18 (min, max) for x_m, y_m, alpha_rad, beta_rad
DEFAULT_BOUNDS: dict[str, tuple[float, float]] = {
    "x_m": (-0.15, 0.15),
    "y_m": (-0.10, 0.0),
    "alpha_rad": (0.0, 0.9547),
    "beta_rad": (0.0, 0.687),
}
DESIGN_KEYS = ("x_m", "y_m", "alpha_rad", "beta_rad")
#: the paper's converged design on every bed (section 6.3)
PAPER_DESIGN = (-0.1499, -0.0999, 0.0002, 0.685)
ROW_RULES = ("floor", "round")


@dataclass(frozen=True)
class Camera:
    """The hidden camera parameters of the closed form."""

    height_m: float = DEFAULT_CAMERA_HEIGHT_M
    fov_rad: float = DEFAULT_FOV_RAD


@dataclass(frozen=True)
class PaperTerms:
    """Every intermediate of eqs. 2–16 for an array of designs (arrays of one shape)."""

    l_m: np.ndarray
    b_m: np.ndarray
    n_rows: np.ndarray
    reach_m: np.ndarray
    row_length_m: np.ndarray
    transition_length_m: np.ndarray
    path_length_m: np.ndarray
    s1_m2: np.ndarray
    s2_m2: np.ndarray
    s4_m2: np.ndarray
    triangle_m2: np.ndarray
    area_missed_m2: np.ndarray


#: the paper model's camera (z = 0.2251 m, θ = 0.92412 rad)
PAPER_CAMERA = Camera()


def evaluate(x_m, y_m, alpha_rad, beta_rad, *, length_m: float, width_m: float,
             camera: Camera = PAPER_CAMERA, rows: str = "floor") -> PaperTerms:
    """Evaluate eqs. 2–16 for designs given as broadcastable arrays (see module docstring)."""
    x, y, a, beta = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                          for v in (x_m, y_m, alpha_rad, beta_rad)))
    half_tan = np.tan(camera.fov_rad / 2.0)
    l = camera.height_m * np.tan(beta + camera.fov_rad / 2.0)
    b = 2.0 * l * half_tan
    ratio = width_m / b
    if rows == "floor":
        n = np.floor(ratio)
    elif rows == "round":
        n = np.round(ratio)
    else:
        raise ValueError(f"rows must be one of {ROW_RULES}, got {rows!r}")
    n = np.maximum(n, 1.0)
    sin_a, cos_a = np.sin(a), np.cos(a)
    ahead = 0.5 * b * sin_a + l * cos_a
    reach = ahead - y
    s_row = length_m - reach
    s_t = 2.0 * b * half_tan
    path = n * s_row + (n - 1.0) * s_t
    s1 = (0.5 * b * cos_a + l * sin_a) / 2.0 * ahead
    s2 = ahead * x
    s4 = n * length_m * l * sin_a
    r = l - y
    chord = np.sqrt(np.clip(r * r - b * b, 0.0, None))
    tri = np.where(r >= b, 0.5 * b * (r - chord), 0.0)
    area = s1 + s2 + s4 + (n - 1.0) * tri
    return PaperTerms(l, b, n.astype(int), reach, s_row, np.broadcast_to(s_t, l.shape).copy(),
                      path, s1, s2, s4, tri, area)


def objectives(designs: np.ndarray, *, length_m: float, width_m: float,
               camera: Camera = PAPER_CAMERA, rows: str = "floor") -> np.ndarray:
    """(N, 4) designs → (N, 2) objectives [area missed m², path length m] (eq. 17)."""
    d = np.asarray(designs, dtype=float)
    t = evaluate(d[..., 0], d[..., 1], d[..., 2], d[..., 3], length_m=length_m,
                 width_m=width_m, camera=camera, rows=rows)
    return np.stack([t.area_missed_m2, t.path_length_m], axis=-1)

"""The pinhole camera and its true footprint on the ceiling plane, in the robot frame.

This module is **the one place** that maps the paper's design vector (x, y, α, β) onto the robot
frame (x forward, y left, yaw counter-clockwise, origin at the robot's rotation centre — the point
a plan's motions move). The mapping, from ``shared/reference/paper-model-reading.md``:

* paper ``y`` is longitudinal and its axis points **backwards**: the camera sits ``−y`` ahead of
  the rotation centre (the paper's optimum y = −0.0999 puts it 0.0999 m forward);
* paper ``x`` is lateral and points **left** (the right-handed completion of a backward y axis
  with z up): the camera sits ``x`` to the left;
* ``α`` is the camera's yaw, counter-clockwise (towards +x, the left), so a positive α shifts the
  view the same way as a positive x — as the paper's ``l·sin α + x`` term says;
* ``β`` is the pitch of the optical axis from the nadir, towards the front.

The camera looks at the plane the robot drives on ("the ceiling plane": the false-ceiling panels)
from the height ``z = height_m`` above it. It is a pinhole with a square image (``aspect`` = image
width / height = 1 unless configured) and one field of view θ = ``fov_rad`` for the image's
horizontal axis; the vertical axis has ``tan(θ_v/2) = tan(θ/2)/aspect`` (so with the default
aspect both axes use θ, as the reading guide says). The image rectangle is projected onto the
plane; rays at or above the horizon are dropped and the footprint is clipped to ``max_range_m``
(horizontal distance from the camera's nadir point), so the footprint is always a bounded convex
polygon — the trapezoid at the paper's optimum runs from 0.051 m to 0.499 m ahead of the camera
with a far edge 0.488 m wide.

Public API:

* :class:`CameraModel` — height, θ, aspect, max range (validated).
* :class:`Mount` — the paper's design (x_m, y_m, alpha_rad, beta_rad); ``Mount.of(seq)``.
* :func:`camera_pose_robot` — (forward_m, left_m, yaw_rad) of the camera in the robot frame.
* :func:`footprint_robot` — the footprint as an (N, 2) counter-clockwise convex polygon in the
  robot frame (columns x forward, y left), empty (0, 2) when nothing is visible.
* :func:`clip_convex` — keep the part of a convex polygon with ``a·x + b·y ≤ c``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: the paper model's inferred camera (paper-model-reading.md §4)
DEFAULT_HEIGHT_M = 0.2251
DEFAULT_FOV_RAD = 0.92412
#: far enough never to clip inside the paper's bounds (the farthest corner is ≈ 0.56 m away)
DEFAULT_MAX_RANGE_M = 2.0
#: rays whose downward direction cosine is below this are treated as not reaching the plane
_MIN_DOWN = 1e-6
_RANGE_SIDES = 64


@dataclass(frozen=True)
class CameraModel:
    height_m: float = DEFAULT_HEIGHT_M
    fov_rad: float = DEFAULT_FOV_RAD
    aspect: float = 1.0
    max_range_m: float = DEFAULT_MAX_RANGE_M

    def __post_init__(self) -> None:
        if not (0.0 < self.fov_rad < math.pi):
            raise ValueError(f"fov_rad must be in (0, pi), got {self.fov_rad}")
        if not (self.height_m > 0.0 and math.isfinite(self.height_m)):
            raise ValueError(f"height_m must be > 0, got {self.height_m}")
        if not (self.aspect > 0.0 and math.isfinite(self.aspect)):
            raise ValueError(f"aspect must be > 0, got {self.aspect}")
        if not (self.max_range_m > 0.0):
            raise ValueError(f"max_range_m must be > 0, got {self.max_range_m}")

    @property
    def half_tan_h(self) -> float:
        return math.tan(self.fov_rad / 2.0)

    @property
    def half_tan_v(self) -> float:
        return self.half_tan_h / self.aspect


@dataclass(frozen=True)
class Mount:
    """The paper's design vector: lateral x, longitudinal y (backwards), yaw α, pitch β."""

    x_m: float
    y_m: float
    alpha_rad: float
    beta_rad: float

    @classmethod
    def of(cls, design: Mount | Sequence[float]) -> Mount:
        if isinstance(design, Mount):
            return design
        x, y, a, b = (float(v) for v in design)
        return cls(x, y, a, b)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x_m, self.y_m, self.alpha_rad, self.beta_rad)


def camera_pose_robot(mount: Mount | Sequence[float]) -> tuple[float, float, float]:
    """(forward_m, left_m, yaw_rad) of the camera in the robot frame (see module docstring)."""
    m = Mount.of(mount)
    return -m.y_m, m.x_m, m.alpha_rad


def clip_convex(poly: np.ndarray, a: float, b: float, c: float) -> np.ndarray:
    """The part of convex polygon ``poly`` (N, 2) where ``a·x + b·y ≤ c`` (Sutherland–Hodgman)."""
    if len(poly) == 0:
        return poly
    s = poly @ np.array([a, b]) - c
    inside = s <= 0.0
    if inside.all():
        return poly
    if not inside.any():
        return np.zeros((0, 2))
    out = []
    n = len(poly)
    for i in range(n):
        j = (i + 1) % n
        if inside[i]:
            out.append(poly[i])
        if inside[i] != inside[j]:
            t = s[i] / (s[i] - s[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.asarray(out)


def _image_polygon(cam: CameraModel, beta_rad: float) -> np.ndarray:
    """The image rectangle in normalised image coordinates (u left, v towards the far edge),
    clipped to the rays that go down towards the plane."""
    tu, tv = cam.half_tan_h, cam.half_tan_v
    rect = np.array([[-tu, -tv], [tu, -tv], [tu, tv], [-tu, tv]])
    # a ray d + u·e_u + v·e_v descends with cos β − v·sin β; keep it above a small margin
    return clip_convex(rect, 0.0, math.sin(beta_rad), math.cos(beta_rad) - _MIN_DOWN)


def _range_polygon(radius_m: float, n: int = _RANGE_SIDES) -> np.ndarray:
    """A regular n-gon inscribed in the circle of ``radius_m``: clipping to it never keeps a
    point beyond the range (and loses at most 0.12 % of it between vertices)."""
    ang = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    return radius_m * np.column_stack([np.cos(ang), np.sin(ang)])


def footprint_camera(cam: CameraModel, beta_rad: float) -> np.ndarray:
    """The footprint in the camera's own ground frame (origin below the camera, x along the
    camera's horizontal heading, y left), counter-clockwise, clipped to the maximum range."""
    img = _image_polygon(cam, beta_rad)
    if len(img) == 0:
        return np.zeros((0, 2))
    sb, cb = math.sin(beta_rad), math.cos(beta_rad)
    u, v = img[:, 0], img[:, 1]
    t = cam.height_m / (cb - v * sb)
    fwd = t * (sb + v * cb)
    left = t * u
    poly = np.column_stack([fwd, left])
    if float(np.hypot(fwd, left).max()) <= cam.max_range_m * math.cos(math.pi / _RANGE_SIDES):
        return _ccw(poly)
    ring = _range_polygon(cam.max_range_m)
    for i in range(len(ring)):
        p, q = ring[i], ring[(i + 1) % len(ring)]
        normal = np.array([q[1] - p[1], p[0] - q[0]])  # outward for a CCW ring
        poly = clip_convex(poly, normal[0], normal[1], float(normal @ p))
        if len(poly) == 0:
            break
    return _ccw(poly)


def _ccw(poly: np.ndarray) -> np.ndarray:
    if len(poly) < 3:
        return np.zeros((0, 2))
    x, y = poly[:, 0], poly[:, 1]
    area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
    if abs(area2) < 1e-15:
        return np.zeros((0, 2))
    return poly if area2 > 0 else poly[::-1].copy()


def footprint_robot(cam: CameraModel, mount: Mount | Sequence[float]) -> np.ndarray:
    """The footprint as an (N, 2) CCW convex polygon in the robot frame (x forward, y left)."""
    fwd, left, yaw = camera_pose_robot(mount)
    m = Mount.of(mount)
    local = footprint_camera(cam, m.beta_rad)
    if len(local) == 0:
        return local
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + np.array([fwd, left])


def polygon_area(poly: np.ndarray) -> float:
    """Shoelace area (positive for CCW)."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))

"""From a plan's motions to the footprint sweeps both coverage implementations consume.

A :class:`raptor.plan.Plan` is a start pose and a sequence of ``Straight`` (drive forwards from
point to point) and ``Rotate`` (turn in place, the shorter way, to an absolute heading) motions
in the bed frame. :func:`plan_moves` turns it into :class:`Move` s with explicit start and end
poses of the robot (its rotation centre, the origin of the robot frame): a ``translate`` at a
fixed heading or a ``rotate`` by a signed angle about a fixed point. A ``Straight`` whose
direction differs from the current heading gets the in-place rotation the robot must make first
(the mission does the same), so a plan that forgets a ``Rotate`` is still measured honestly.

Capture is continuous: the covered set is the union over time of the footprint at every pose
(``S = F(start) ∪ F(end) ∪ trace of ∂F`` for each move). The camera sees through the robot's own
body unless ``occlusion`` is asked for: then :func:`visible_pieces` removes the body's *shadow*
— the part of the plane hidden behind the body box (length × width × height, centred on the
rotation centre) as seen from the camera — and returns the visible footprint as convex pieces
(their union is the visible part), so both implementations keep working with convex polygons.

Also here: :class:`RobotBody` (390 × 350 mm, 200 mm high by default), :func:`body_violations`
(every pose keeps the body inside the bed; in-place turns keep the body's swept circle, radius
= half-diagonal, inside) and :func:`offset_rows` (each row driven off its line, for the tracking
robustness evaluation).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from raptor.footprint.camera import CameraModel, Mount, camera_pose_robot, clip_convex
from raptor.footprint.camera import footprint_robot as _footprint_robot
from raptor.plan import Plan, Pose2D, Rotate, Straight

_ANGLE_EPS = 1e-9
_LENGTH_EPS = 1e-9


@dataclass(frozen=True)
class RobotBody:
    length_m: float = 0.39
    width_m: float = 0.35
    height_m: float = 0.20

    def __post_init__(self) -> None:
        if not (self.length_m > 0 and self.width_m > 0 and self.height_m >= 0):
            raise ValueError(f"robot body must have positive size, got {self}")

    @property
    def half_diagonal_m(self) -> float:
        return 0.5 * math.hypot(self.length_m, self.width_m)

    def corners_robot(self) -> np.ndarray:
        hl, hw = self.length_m / 2, self.width_m / 2
        return np.array([[hl, hw], [-hl, hw], [-hl, -hw], [hl, -hw]])


@dataclass(frozen=True)
class Move:
    """One continuous robot motion: ``translate`` (heading fixed) or ``rotate`` (point fixed,
    by the signed ``delta_rad``, counter-clockwise positive)."""

    kind: str
    start: Pose2D
    end: Pose2D
    delta_rad: float = 0.0


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def plan_moves(plan: Plan) -> list[Move]:
    """The plan as continuous moves (implicit rotations made explicit, zero moves dropped).

    A motion that starts away from where the previous one ended is reached by turning and
    driving there: the gap is part of what the robot really does, so it is swept too."""
    moves: list[Move] = []
    x, y, h = plan.start.x_m, plan.start.y_m, plan.start.yaw_rad

    def rotate_to(target: float) -> None:
        nonlocal h
        delta = wrap_angle(target - h)
        if abs(delta) > _ANGLE_EPS:
            moves.append(Move("rotate", Pose2D(x, y, h), Pose2D(x, y, h + delta), delta))
            h = h + delta

    def drive_to(p: tuple[float, float]) -> None:
        nonlocal x, y
        if math.dist((x, y), p) > _LENGTH_EPS:
            rotate_to(math.atan2(p[1] - y, p[0] - x))
            moves.append(Move("translate", Pose2D(x, y, h), Pose2D(p[0], p[1], h)))
            x, y = p

    for m in plan.motions:
        if isinstance(m, Rotate):
            if math.dist((x, y), m.at_m) > 1e-6:
                drive_to(m.at_m)
            x, y = m.at_m
            rotate_to(m.heading_rad)
        else:
            if math.dist((x, y), m.from_m) > 1e-6:
                drive_to(m.from_m)
            x, y = m.from_m
            drive_to(m.to_m)
    return moves


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (monotone chain) of (N, 2) points."""
    pts = sorted({(float(p[0]), float(p[1])) for p in points})
    if len(pts) <= 2:
        return np.asarray(pts)

    def cross(o, a, b) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, float]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, float]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.asarray(lower[:-1] + upper[:-1])


def shadow_robot(cam: CameraModel, mount: Mount | Sequence[float], body: RobotBody) -> np.ndarray:
    """The part of the plane the body box hides from the camera, a convex polygon in the robot
    frame: the hull of the body's bottom corners and its top corners projected from the camera.
    Needs the camera above the body's top."""
    if body.height_m >= cam.height_m:
        raise ValueError(
            f"occlusion: the camera ({cam.height_m} m) must be above the body's top "
            f"({body.height_m} m)")
    fwd, left, _ = camera_pose_robot(mount)
    c = np.array([fwd, left])
    bottom = body.corners_robot()
    top = c + (bottom - c) * (cam.height_m / (cam.height_m - body.height_m))
    return convex_hull(np.vstack([bottom, top]))


def visible_pieces(cam: CameraModel, mount: Mount | Sequence[float], body: RobotBody,
                   occlusion: bool = False) -> list[np.ndarray]:
    """The footprint the camera really sees, as convex CCW pieces in the robot frame.

    Without occlusion this is ``[footprint]``. With it, ``footprint \\ shadow`` is the union of
    the footprint clipped to the outside of each shadow edge (pieces may overlap)."""
    fp = _footprint_robot(cam, mount)
    if len(fp) == 0:
        return []
    if not occlusion:
        return [fp]
    sh = shadow_robot(cam, mount, body)
    pieces = []
    for i in range(len(sh)):
        p, q = sh[i], sh[(i + 1) % len(sh)]
        # outside of edge p→q of a CCW polygon: cross(q − p, r − p) ≤ 0
        a, b = (q[1] - p[1]), -(q[0] - p[0])
        c = a * p[0] + b * p[1]
        piece = clip_convex(fp, -a, -b, -c)
        if len(piece) >= 3 and _area(piece) > 1e-12:
            pieces.append(piece)
    return pieces


def _area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)))


def place(poly: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Robot-frame polygon (N, 2) at bed-frame poses (S, 3) [x, y, yaw] → (S, N, 2)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    px, py = poly[:, 0], poly[:, 1]
    wx = poses[:, 0:1] + c[:, None] * px - s[:, None] * py
    wy = poses[:, 1:2] + s[:, None] * px + c[:, None] * py
    return np.stack([wx, wy], axis=-1)


def move_poses(move: Move, max_step_rad: float) -> np.ndarray:
    """Poses (S, 3) along a move: both ends of a translation, a rotation every ≤ max_step_rad."""
    a, b = move.start, move.end
    if move.kind == "translate":
        return np.array([[a.x_m, a.y_m, a.yaw_rad], [b.x_m, b.y_m, b.yaw_rad]])
    n = max(1, math.ceil(abs(move.delta_rad) / max_step_rad))
    yaw = a.yaw_rad + move.delta_rad * np.linspace(0.0, 1.0, n + 1)
    return np.column_stack([np.full(n + 1, a.x_m), np.full(n + 1, a.y_m), yaw])


def split_at_foot(poly: np.ndarray) -> np.ndarray:
    """Insert, on every edge, the point nearest the robot-frame origin when it lies inside the
    edge. A rotation about the origin then moves both ends of every edge to the same side of
    the edge's line, so an edge's trace between two nearby poses is the quad of its two copies."""
    out = []
    n = len(poly)
    for i in range(n):
        p, q = poly[i], poly[(i + 1) % n]
        out.append(p)
        d = q - p
        dd = float(d @ d)
        if dd <= 0:
            continue
        t = -float(p @ d) / dd
        if 1e-9 < t < 1 - 1e-9:
            out.append(p + t * d)
    return np.asarray(out)


def body_violations(plan: Plan, body: RobotBody, margin_m: float = 0.0,
                    tol_m: float = 1e-6) -> list[str]:
    """Every pose where the body would leave the bed (empty list: the plan is safe).

    Translations keep the body rectangle inside at both ends (the rectangle moves along a
    line, so that suffices); in-place turns keep the circle of the body's half-diagonal inside;
    ``margin_m`` is extra clearance from the walls."""
    L, B = plan.bed_length_m, plan.bed_width_m
    bad: list[str] = []
    corners = body.corners_robot()
    r = body.half_diagonal_m + margin_m

    def rect_ok(p: Pose2D) -> bool:
        w = place(corners, np.array([[p.x_m, p.y_m, p.yaw_rad]]))[0]
        lo, hi = margin_m - tol_m, tol_m - margin_m
        return bool((w[:, 0] >= lo).all() and (w[:, 0] <= L + hi).all()
                    and (w[:, 1] >= lo).all() and (w[:, 1] <= B + hi).all())

    if not rect_ok(plan.start):
        bad.append(f"start ({plan.start.x_m:.3f}, {plan.start.y_m:.3f})")
    for i, mv in enumerate(plan_moves(plan)):
        if mv.kind == "rotate":
            p = mv.start
            if not (r - tol_m <= p.x_m <= L - r + tol_m and r - tol_m <= p.y_m <= B - r + tol_m):
                bad.append(f"move {i}: turn at ({p.x_m:.3f}, {p.y_m:.3f}) needs {r:.3f} m "
                           f"clearance")
        else:
            for p in (mv.start, mv.end):
                if not rect_ok(p):
                    bad.append(f"move {i}: body outside at ({p.x_m:.3f}, {p.y_m:.3f})")
    return bad


def offset_rows(plan: Plan, offsets_m: Mapping[int, float]) -> Plan:
    """The plan with row k driven ``offsets_m[k]`` to the left of its line (negative: right).

    Points that coincide with a row's ends move with that row; the other points of the
    connecting motions move with the previous row (or the next one before the first row), so
    transitions stretch or shrink to meet the shifted rows, as a robot tracking a shifted
    estimate would drive them."""
    motions = list(plan.motions)
    row_shift: dict[int, np.ndarray] = {}
    ends: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # (from, to, shift) per row
    for m in motions:
        if isinstance(m, Straight) and m.row is not None and m.length_m > 0:
            d = np.subtract(m.to_m, m.from_m) / m.length_m
            shift = offsets_m.get(m.row, 0.0) * np.array([-d[1], d[0]])
            row_shift[m.row] = shift
            ends.append((np.array(m.from_m), np.array(m.to_m), shift))

    def shift_of(p: tuple[float, float], context: np.ndarray) -> np.ndarray:
        for a, b, s in ends:
            if math.dist(p, a) < 1e-3 or math.dist(p, b) < 1e-3:
                return s
        return context

    def moved(p: tuple[float, float], shift: np.ndarray) -> tuple[float, float]:
        return float(p[0] + shift[0]), float(p[1] + shift[1])

    context = ends[0][2] if ends else np.zeros(2)
    start_shift = shift_of((plan.start.x_m, plan.start.y_m), context)
    out: list[Straight | Rotate] = []
    for m in motions:
        if isinstance(m, Straight) and m.row in row_shift:
            context = row_shift[m.row]
            out.append(Straight(moved(m.from_m, context), moved(m.to_m, context), m.row))
        elif isinstance(m, Straight):
            out.append(Straight(moved(m.from_m, shift_of(m.from_m, context)),
                                moved(m.to_m, shift_of(m.to_m, context)), m.row))
        else:
            out.append(Rotate(moved(m.at_m, shift_of(m.at_m, context)), m.heading_rad))
    x0, y0 = moved((plan.start.x_m, plan.start.y_m), start_shift)
    return replace(plan, start=Pose2D(x0, y0, plan.start.yaw_rad), motions=tuple(out))

"""The obstacles a robot found: keep-outs marked where it was blocked, kept across a restart.

Why: a bed file is a survey, and a ceiling changes. Where the blocked detector
(:mod:`raptor.mission.blocked`) fires, the robot marks a square keep-out of ``size_m`` just
beyond the contact point (:meth:`Obstacle.footprint`) in its *working copy* of the bed
(:meth:`ObstacleStore.working_bed`: the bed it was given plus these, as ``keepout`` features,
clipped to the outline), so that the geofence, a replan (:mod:`raptor.mission.replan_local`)
and a second contact in the same place know about it.

The store is a small JSON file, ``obstacles.json`` in the mission's state directory
(``{"schema": "raptor.obstacles/1", "bed_hash": ..., "obstacles": [...]}``), written whole and
atomically (temporary file, fsync, rename) on each new obstacle — a rare event, not a tick's
work. A file made for another bed (its hash) is not loaded: those obstacles belong elsewhere.
A corrupt file is an error naming it (the robot must not forget obstacles silently).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from shapely.geometry import MultiPolygon, Polygon, box

from raptor.bed import Bed, BedError, bed_from_json
from raptor.errors import RaptorError

SCHEMA = "raptor.obstacles/1"
FILE_NAME = "obstacles.json"


class ObstacleError(RaptorError):
    """The obstacle file cannot be read."""


@dataclass(frozen=True)
class Obstacle:
    """One marked obstacle: ``index`` (0, 1, … in the order found), the contact point, the
    keep-out's side, when (``t_s``, the runtime's clock), what the detector saw (``motion``,
    ``evidence``), the robot's pose then, and ``margin_m``: how far the keep-out reaches back
    from the contact point towards the body, because the contact is only known to the
    beacon's accuracy (0 in files written before it existed)."""

    index: int
    x_m: float
    y_m: float
    size_m: float
    t_s: float
    motion: str
    evidence: str
    pose: tuple[float, float, float]
    margin_m: float = 0.0

    def to_json(self) -> dict[str, Any]:
        return asdict(self) | {"pose": list(self.pose)}

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Obstacle:
        pose = doc["pose"]
        return cls(int(doc["index"]), float(doc["x_m"]), float(doc["y_m"]),
                   float(doc["size_m"]), float(doc["t_s"]), str(doc["motion"]),
                   str(doc["evidence"]), (float(pose[0]), float(pose[1]), float(pose[2])),
                   float(doc.get("margin_m", 0.0)))

    def footprint(self, outline: Polygon) -> Polygon | None:
        """The keep-out clipped to ``outline`` (its largest piece), or None: beyond the
        contact point — ``size_m`` deep past it and ``margin_m`` before it, ``size_m`` wide,
        facing the body's centre (``pose``), since what blocked the body lies past where it
        touched and the touch is known only to a few centimetres — or a square centred on it
        when the contact is the centre (a blocked turn)."""
        h = self.size_m / 2
        dx, dy = self.x_m - self.pose[0], self.y_m - self.pose[1]
        d = math.hypot(dx, dy)
        if d > 1e-6:
            u, v = dx / d, dy / d
            square = Polygon([(self.x_m + a * u - b * v, self.y_m + a * v + b * u)
                              for a, b in ((-self.margin_m, -h), (self.size_m, -h),
                                           (self.size_m, h), (-self.margin_m, h))])
        else:
            square = box(self.x_m - h, self.y_m - h, self.x_m + h, self.y_m + h)
        part = square.intersection(outline)
        if isinstance(part, MultiPolygon):
            part = max(part.geoms, key=lambda g: g.area)
        return part if isinstance(part, Polygon) and part.area > 1e-6 else None


class ObstacleStore:
    """The obstacles found on one bed, in ``state_dir``; see the module docstring."""

    def __init__(self, state_dir: str | Path, bed: Bed, *, fsync: bool = True) -> None:
        self.path = Path(state_dir) / FILE_NAME
        self.bed = bed
        self.fsync = fsync
        self.obstacles: list[Obstacle] = self._load()

    def _load(self) -> list[Obstacle]:
        try:
            text = self.path.read_text(encoding="utf-8")
        except FileNotFoundError:
            return []
        except OSError as exc:
            raise ObstacleError(f"{self.path}: cannot read: {exc.strerror}") from None
        try:
            doc = json.loads(text)
            if doc.get("schema") != SCHEMA:
                raise ValueError(f"schema must be {SCHEMA!r}")
            if doc.get("bed_hash") != self.bed.hash:
                return []
            return [Obstacle.from_json(o) for o in doc["obstacles"]]
        except (ValueError, KeyError, TypeError, AttributeError, IndexError) as exc:
            raise ObstacleError(f"{self.path}: not an obstacle file: {exc}") from None

    def add(self, x_m: float, y_m: float, size_m: float, t_s: float, motion: str,
            evidence: str, pose: tuple[float, float, float], margin_m: float = 0.0) -> Obstacle:
        """Mark one and write the file (before returning: a restart right after keeps it)."""
        ob = Obstacle(len(self.obstacles), round(x_m, 4), round(y_m, 4), size_m, t_s, motion,
                      evidence, (round(pose[0], 4), round(pose[1], 4), round(pose[2], 4)),
                      margin_m)
        self.obstacles.append(ob)
        self._write()
        return ob

    def clear(self) -> None:
        """Forget them all (an operator cleared the ceiling)."""
        self.obstacles = []
        self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        doc = {"schema": SCHEMA, "bed_hash": self.bed.hash,
               "obstacles": [o.to_json() for o in self.obstacles]}
        tmp = self.path.with_suffix(".json.tmp")
        with tmp.open("w", encoding="utf-8") as f:
            f.write(json.dumps(doc, indent=1))
            if self.fsync:
                f.flush()
                os.fsync(f.fileno())
        tmp.replace(self.path)

    def nearest(self, x_m: float, y_m: float) -> tuple[Obstacle, float] | None:
        """The marked obstacle nearest to a point and its distance, if any."""
        if not self.obstacles:
            return None
        ob = min(self.obstacles, key=lambda o: math.hypot(o.x_m - x_m, o.y_m - y_m))
        return ob, math.hypot(ob.x_m - x_m, ob.y_m - y_m)

    def working_bed(self) -> Bed:
        """The bed plus a ``keepout`` feature (named ``found-<index>``) per obstacle. When the
        keep-outs leave no admissible pose at all, the bed without those that do (in order)."""
        bed = self.bed
        for ob in self.obstacles:
            geom = ob.footprint(self.bed.outline)
            if geom is None:
                continue
            doc = dict(bed.doc)
            doc["features"] = [*bed.doc["features"], {
                "type": "Feature",
                "geometry": {"type": "Polygon",
                             "coordinates": [[list(c) for c in geom.exterior.coords]]},
                "properties": {"kind": "keepout", "name": f"found-{ob.index}"}}]
            try:
                bed = bed_from_json(doc, f"{self.bed.name}+found")
            except BedError:
                continue
        return bed

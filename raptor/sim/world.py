"""The simulated world: one plant, two RoboClaws and a hedgehog on pseudo-terminals.

Each simulated device speaks its real byte protocol on a pty (through the drivers' own codecs)
under a stable symlink in ``device_dir`` — ``roboclaw-front``, ``roboclaw-back``, ``hedgehog`` —
exactly as udev names the real devices, so ``raptor run`` drives it unchanged. A physics task
owns time: every ``tick_s`` of loop time it advances the controllers' motor models, turns wheel
speeds into body motion through :class:`~raptor.sim.plant.SkidSteerPlant` on the bed (slip,
walls, obstacles, openings, battery), feeds back to the controllers what the wheels must push
(rolling resistance, turn scrub, a wall), the battery voltage under their draw, and appends the
ground truth to a JSON-lines log (``t_s`` is loop time: on a scaled clock the same in every
process, so it lines up with the runtime's capture). The hedgehog reads the true pose of its
own mounting point (the lever arm from the robot centre) through its ``pose_source`` hook, and
loses most fixes (``shadow_drop_rate``) while that point is under a ``beacon_shadow`` feature
(its footprint grown by ``shadow_reach_m``).

The world is the bed: ``WorldConfig.bed_file`` (a file or a shipped name, see
:func:`raptor.bed.load_bed`), or the ``bed_length_m × bed_width_m`` rectangle. A contact is
logged (``collision: ...``) and counted; a fall (a wheel over an opening) is logged
(``fall: ...``), written to the truth log, and stops the world: :meth:`SimWorld.run` returns.

Truth log lines: ``t_s, x_m, y_m, yaw_rad, v_m_s, omega_rad_s, battery_v, battery_a, soc,
energy_j`` (energy delivered by the battery since the start), ``contact``, ``collisions``,
``falls``, and, on the first line after one happened, ``events``: a list of
``{"event": "collision"|"fall", "t_s", "x_m", "y_m", "yaw_rad", "feature", "kind"}`` (with
``"unmapped": true`` for what the bed file does not show — ``feature`` is then the world
bed's index, or the step's for ``"kind": "step"``; a fall
adds ``wheel`` and the wheel's ``at``; ``feature`` is the bed feature's index, null for the
outline).

Time is the event loop's, so ``raptor sim --speed K`` on a scaled loop runs the whole world K
times faster, and the runtime on the same K sees consistent time.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

import shapely
from shapely.geometry import Polygon

from drivers.marvelmind.sim import HedgehogSim, Outage, TruePose
from drivers.roboclaw.sim import RoboclawSim, SimFaults
from drivers.transport import PtyDevice
from raptor.bed import Bed, load_bed, rectangle
from raptor.sim.ceiling import Fall
from raptor.sim.plant import BatteryConfig, BodyConfig, PlantEvent, SkidSteerPlant
from raptor.sim.unmapped import read_unmapped, world_bed

DEVICE_NAMES = ("roboclaw-front", "roboclaw-back", "hedgehog")
log = logging.getLogger("raptor.sim")


@dataclass(frozen=True)
class MotorMap:
    """Which side a controller channel drives and the sign that makes positive mean forward."""

    side: str = "left"
    sign: int = 1


@dataclass(frozen=True)
class HedgehogConfig:
    position_rate_hz: float = 16.0
    imu_rate_hz: float = 100.0
    noise_m: float = 0.02
    latency_s: float = 0.06
    position_code: int = 0x0011
    outlier_rate: float = 0.0
    outages: tuple[Outage, ...] = ()
    garbage_rate_hz: float = 0.0
    gyro_noise_rad_s: float = 0.002
    gyro_bias_rad_s: float = 0.002
    lever_arm_m: tuple[float, float] = (0.0, 0.0)
    height_m: float = 0.25
    shadow_drop_rate: float = 0.8
    #: how far around a ``beacon_shadow`` feature the ultrasound is shadowed: every feature
    #: keeps the body off its footprint, so with 0 the antenna would never be under one; a
    #: duct or tray above the panels casts a shadow wider than what it covers
    shadow_reach_m: float = 0.3

    def __post_init__(self) -> None:
        if not 0.0 <= self.shadow_drop_rate <= 1.0:
            raise ValueError(f"shadow_drop_rate must be in [0, 1], got {self.shadow_drop_rate}")
        if not 0.0 <= self.shadow_reach_m <= 10.0:
            raise ValueError(f"shadow_reach_m must be in [0, 10] m, got {self.shadow_reach_m}")


@dataclass(frozen=True)
class WorldConfig:
    """``bed_file``: a ``raptor.bed/1`` file or shipped name; empty = the L × B rectangle
    (with a bed file, ``bed_length_m``/``bed_width_m`` are its bounding box);
    ``unmapped_file``: what the world holds beyond it (:mod:`raptor.sim.unmapped`; the
    runtime config written for the robot names only ``bed_file``)."""

    bed_length_m: float = 4.0
    bed_width_m: float = 2.0
    bed_file: str = ""
    unmapped_file: str = ""
    start: tuple[float, float, float] = (0.25, 0.25, 0.0)
    wheel_diameter_m: float = 0.065
    encoder_counts_per_rev: float = 1920.0
    front_map: tuple[MotorMap, MotorMap] = (MotorMap("left", 1), MotorMap("right", -1))
    back_map: tuple[MotorMap, MotorMap] = (MotorMap("left", 1), MotorMap("right", -1))
    front_address: int = 0x80
    back_address: int = 0x80
    body: BodyConfig = field(default_factory=BodyConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    hedgehog: HedgehogConfig = field(default_factory=HedgehogConfig)
    front_faults: SimFaults = field(default_factory=SimFaults)
    back_faults: SimFaults = field(default_factory=SimFaults)
    tick_s: float = 0.005
    truth_period_s: float = 0.02
    seed: int = 0


class SimWorld:
    """The simulated robot and its devices; see the module docstring."""

    def __init__(self, config: WorldConfig, device_dir: str | Path,
                 truth_path: str | Path | None = None, bed: Bed | None = None) -> None:
        self.config = config
        self.device_dir = Path(device_dir)
        self.truth_path = Path(truth_path) if truth_path else None
        if bed is None:
            bed = (load_bed(config.bed_file) if config.bed_file
                   else rectangle(config.bed_length_m, config.bed_width_m))
        self.mapped_bed = bed
        self.first_unmapped = len(bed.features)
        steps: tuple[Polygon, ...] = ()
        if config.unmapped_file:
            world = world_bed(bed, read_unmapped(config.unmapped_file), config.unmapped_file)
            bed, steps = world.bed, world.steps
        self.bed = bed
        self.plant = SkidSteerPlant(bed, config.start, config.body, config.battery,
                                    seed=config.seed, steps=steps)
        d = self.device_dir
        self.front = RoboclawSim(PtyDevice("roboclaw-front", link=d / "roboclaw-front"),
                                 config.front_address, seed=config.seed + 1)
        self.back = RoboclawSim(PtyDevice("roboclaw-back", link=d / "roboclaw-back"),
                                config.back_address, seed=config.seed + 2)
        self._m_per_count = math.pi * config.wheel_diameter_m / config.encoder_counts_per_rev
        for sim, faults in ((self.front, config.front_faults), (self.back, config.back_faults)):
            sim.external_clock = True
            sim.faults = faults
            sim.main_battery_v = self.plant.battery_v
            for motor in sim.motors:
                motor.efficiency = config.body.motor_efficiency
                motor.m_per_count = self._m_per_count
                motor.supply_v = self.plant.battery_v
        h = config.hedgehog
        zone = self.mapped_bed.shadows
        if h.shadow_reach_m > 0 and not zone.is_empty:
            zone = zone.buffer(h.shadow_reach_m)
        shapely.prepare(zone)
        self._shadow_zone = zone
        self.hedgehog = HedgehogSim(
            PtyDevice("hedgehog", link=d / "hedgehog"),
            position_rate_hz=h.position_rate_hz, imu_rate_hz=h.imu_rate_hz, noise_m=h.noise_m,
            latency_s=h.latency_s, position_code=h.position_code, outlier_rate=h.outlier_rate,
            dropout=h.outages, garbage_rate_hz=h.garbage_rate_hz,
            gyro_noise_rad_s=h.gyro_noise_rad_s, gyro_bias_rad_s=h.gyro_bias_rad_s,
            pose_source=self.beacon_truth, shadowed=self._shadowed,
            shadow_drop_rate=h.shadow_drop_rate, seed=config.seed + 3)
        self._truth_file: IO[str] | None = None
        self._pending: list[dict[str, object]] = []
        self.fall_event: dict[str, object] | None = None

    @property
    def device_paths(self) -> dict[str, str]:
        return {name: str(self.device_dir / name) for name in DEVICE_NAMES}

    def wheel_speeds_m_s(self) -> tuple[float, float, float, float]:
        """(front-left, front-right, back-left, back-right) surface speeds, forward positive."""
        out: dict[str, float] = {}
        for pos, sim, maps in (("front", self.front, self.config.front_map),
                               ("back", self.back, self.config.back_map)):
            for motor, m in zip(sim.motors, maps, strict=True):
                out[f"{pos}-{m.side}"] = m.sign * motor.speed_qpps * self._m_per_count
        return out["front-left"], out["front-right"], out["back-left"], out["back-right"]

    def beacon_truth(self, _t_s: float) -> TruePose:
        """The true pose and motion of the hedgehog's mounting point (for HedgehogSim)."""
        p, h = self.plant, self.config.hedgehog
        c, s = math.cos(p.yaw_rad), math.sin(p.yaw_rad)
        ox, oy = h.lever_arm_m
        bx, by = p.x_m + c * ox - s * oy, p.y_m + s * ox + c * oy
        st = p.state()
        ax = c * st.accel_x_m_s2 - s * st.accel_y_m_s2
        ay = s * st.accel_x_m_s2 + c * st.accel_y_m_s2
        return TruePose(bx, by, h.height_m, p.yaw_rad, p.v_m_s * c, p.v_m_s * s,
                        p.omega_rad_s, ax, ay)

    def _shadowed(self, pose: TruePose) -> bool:
        """Whether the antenna is in a ``beacon_shadow`` feature's shadow (its footprint
        grown by ``shadow_reach_m``) of the mapped bed."""
        return not self._shadow_zone.is_empty and bool(
            shapely.intersects_xy(self._shadow_zone, pose.x_m, pose.y_m))

    def swap_battery(self, config: BatteryConfig | None = None) -> None:
        """A battery swap: the plant gets another pack (default: the same make, full) and the
        controllers read its voltage from the next step on. On the robot a swap powers
        everything down; here the controllers keep their state (encoder counts included), and
        whoever swaps stops and restarts the runtime around it (the fault campaign does)."""
        self.plant.pack = self.plant.pack.swapped(config)
        log.info("battery swapped: %.0f mAh at %.0f %% (%.2f V)",
                 self.plant.battery.capacity_mah, 100 * self.plant.soc, self.plant.battery_v)
        for sim in (self.front, self.back):
            sim.main_battery_v = self.plant.battery_v
            for motor in sim.motors:
                motor.supply_v = self.plant.battery_v

    @property
    def fallen(self) -> bool:
        return self.plant.fall is not None

    def step(self, dt_s: float) -> None:
        """One physics step of ``dt_s``: motors, plant, feedback (the physics loop calls it;
        a test may drive the world with it without serving the devices)."""
        self.front.step(dt_s)
        self.back.step(dt_s)
        motors = (*self.front.motors, *self.back.motors)
        battery_a = sum(m.battery_current_a for m in motors)
        moved = self.plant.step(dt_s, self.wheel_speeds_m_s(), battery_a)
        for event in self.plant.events:
            self._report(event)
        self.plant.events.clear()
        forces = dict(zip(("front-left", "front-right", "back-left", "back-right"),
                          self.plant.wheel_forces_n, strict=True))
        battery_v = self.plant.battery_v
        for pos, sim, maps in (("front", self.front, self.config.front_map),
                               ("back", self.back, self.config.back_map)):
            sim.main_battery_v = battery_v
            for motor, m in zip(sim.motors, maps, strict=True):
                motor.set_traction(m.sign * forces[f"{pos}-{m.side}"])
                motor.set_load(0.0 if moved or self.fallen else 0.9)
                motor.supply_v = battery_v

    def _report(self, event: PlantEvent) -> None:
        """Log a contact or a fall (one line a person or a grep reads) and queue it for the
        truth log (what the demo report reads)."""
        what = event.what
        name = ("the outline" if what.feature is None else f"step {what.feature}"
                if what.kind == "step" else f"feature {what.feature}")
        doc: dict[str, object] = {
            "event": "fall" if isinstance(what, Fall) else "collision",
            "t_s": round(event.t_s, 4), "x_m": round(event.x_m, 4), "y_m": round(event.y_m, 4),
            "yaw_rad": round(event.yaw_rad, 4), "feature": what.feature, "kind": what.kind}
        if what.kind == "step" or (what.feature is not None
                                   and what.feature >= self.first_unmapped):
            doc["unmapped"] = True
        if isinstance(what, Fall):
            doc.update(wheel=what.wheel, at=[round(what.x_m, 4), round(what.y_m, 4)])
            self.fall_event = doc
            log.error("fall: the %s wheel went over %s (%s) at (%.3f, %.3f) m; the body at "
                      "(%.3f, %.3f) m, yaw %.3f rad; the world stops", what.wheel, name,
                      what.kind, what.x_m, what.y_m, event.x_m, event.y_m, event.yaw_rad)
        else:
            log.warning("collision: the body touches %s (%s) near (%.3f, %.3f) m; the body at "
                        "(%.3f, %.3f) m, yaw %.3f rad", name, what.kind, what.x_m, what.y_m,
                        event.x_m, event.y_m, event.yaw_rad)
        self._pending.append(doc)

    def _write_truth(self, t_s: float) -> None:
        if self._truth_file is None:
            return
        st = self.plant.state()
        pack = self.plant.pack
        line: dict[str, object] = {
            "t_s": round(t_s, 4), "x_m": round(st.x_m, 5),
            "y_m": round(st.y_m, 5), "yaw_rad": round(st.yaw_rad, 5),
            "v_m_s": round(st.v_m_s, 4), "omega_rad_s": round(st.omega_rad_s, 4),
            "battery_v": round(st.battery_v, 3), "battery_a": round(pack.current_a, 3),
            "soc": round(pack.soc, 5), "energy_j": round(pack.energy_j, 2),
            "contact": st.in_contact, "collisions": self.plant.collisions,
            "falls": int(self.fallen)}
        if self._pending:
            line["events"] = self._pending
            self._pending = []
        self._truth_file.write(json.dumps(line) + "\n")

    async def _physics_loop(self) -> None:
        """Fixed ``tick_s`` steps of loop time (catching up after a late wake-up, at most ten
        at once), so the physics does not depend on how the host schedules this task. Returns
        after a fall, with the truth log written up to it."""
        loop = asyncio.get_running_loop()
        cfg = self.config
        sim_t = next_truth = next_flush = loop.time()
        while True:
            await asyncio.sleep(cfg.tick_s)
            now = loop.time()
            sim_t = max(sim_t, now - 10 * cfg.tick_s)
            while sim_t + cfg.tick_s <= now and not self.fallen:
                self.step(cfg.tick_s)
                sim_t += cfg.tick_s
            if self.fallen:
                self._write_truth(now)
                return
            if now >= next_truth:
                self._write_truth(now)
                next_truth = max(next_truth + cfg.truth_period_s, now)
            if now >= next_flush and self._truth_file is not None:
                self._truth_file.flush()
                next_flush = now + 0.5

    async def open(self) -> None:
        """Create the ptys and their symlinks (so clients can open them before ``run``)."""
        self.device_dir.mkdir(parents=True, exist_ok=True)
        for sim in (self.front, self.back):
            await sim.device.open()
        await self.hedgehog.device.open()

    async def run(self) -> None:
        """Serve every device and run the physics until cancelled or the robot falls."""
        if not self.front.device.is_open:
            await self.open()
        if self.truth_path is not None:
            self.truth_path.parent.mkdir(parents=True, exist_ok=True)
            self._truth_file = self.truth_path.open("w")
        try:
            async with asyncio.TaskGroup() as tg:
                servers = [tg.create_task(self.front.serve()), tg.create_task(self.back.serve()),
                           tg.create_task(self.hedgehog.serve())]
                await self._physics_loop()
                for task in servers:
                    task.cancel()
        finally:
            if self._truth_file is not None:
                self._truth_file.close()
                self._truth_file = None
            for dev in (self.front.device, self.back.device, self.hedgehog.device):
                await dev.close()

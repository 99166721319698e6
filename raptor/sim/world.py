"""The simulated world: one plant, two RoboClaws and a hedgehog on pseudo-terminals.

Each simulated device speaks its real byte protocol on a pty (through the drivers' own codecs)
under a stable symlink in ``device_dir`` — ``roboclaw-front``, ``roboclaw-back``, ``hedgehog`` —
exactly as udev names the real devices, so ``raptor run`` drives it unchanged. A physics task
owns time: every ``tick_s`` of loop time it advances the controllers' motor models, turns wheel
speeds into body motion through :class:`~raptor.sim.plant.SkidSteerPlant` (slip, walls,
battery), feeds the battery voltage and wall load back to the controllers, and appends the
ground truth to a JSON-lines log (``t_s`` is loop time: on a scaled clock the same in every
process, so it lines up with the runtime's capture). The hedgehog reads the true pose of its
own mounting point (the lever arm from the robot centre) through its ``pose_source`` hook.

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

from drivers.marvelmind.sim import HedgehogSim, Outage, TruePose
from drivers.roboclaw.sim import RoboclawSim, SimFaults
from drivers.transport import PtyDevice
from raptor.sim.plant import BatteryConfig, BodyConfig, SkidSteerPlant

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


@dataclass(frozen=True)
class WorldConfig:
    bed_length_m: float = 4.0
    bed_width_m: float = 2.0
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
                 truth_path: str | Path | None = None) -> None:
        self.config = config
        self.device_dir = Path(device_dir)
        self.truth_path = Path(truth_path) if truth_path else None
        self.plant = SkidSteerPlant(config.bed_length_m, config.bed_width_m, config.start,
                                    config.body, config.battery, seed=config.seed)
        d = self.device_dir
        self.front = RoboclawSim(PtyDevice("roboclaw-front", link=d / "roboclaw-front"),
                                 config.front_address, seed=config.seed + 1)
        self.back = RoboclawSim(PtyDevice("roboclaw-back", link=d / "roboclaw-back"),
                                config.back_address, seed=config.seed + 2)
        for sim, faults in ((self.front, config.front_faults), (self.back, config.back_faults)):
            sim.external_clock = True
            sim.faults = faults
        h = config.hedgehog
        self.hedgehog = HedgehogSim(
            PtyDevice("hedgehog", link=d / "hedgehog"),
            position_rate_hz=h.position_rate_hz, imu_rate_hz=h.imu_rate_hz, noise_m=h.noise_m,
            latency_s=h.latency_s, position_code=h.position_code, outlier_rate=h.outlier_rate,
            dropout=h.outages, garbage_rate_hz=h.garbage_rate_hz,
            gyro_noise_rad_s=h.gyro_noise_rad_s, gyro_bias_rad_s=h.gyro_bias_rad_s,
            pose_source=self.beacon_truth, seed=config.seed + 3)
        self._m_per_count = math.pi * config.wheel_diameter_m / config.encoder_counts_per_rev
        self._truth_file: IO[str] | None = None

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

    def _physics(self, dt_s: float) -> None:
        self.front.step(dt_s)
        self.back.step(dt_s)
        motors = (*self.front.motors, *self.back.motors)
        current_a = sum(abs(m.current_a) for m in motors)
        collisions = self.plant.collisions
        moved = self.plant.step(dt_s, self.wheel_speeds_m_s(), current_a)
        if self.plant.collisions != collisions:
            p = self.plant
            log.warning("collision: the body touches a wall at (%.3f, %.3f) m, yaw %.3f rad",
                        p.x_m, p.y_m, p.yaw_rad)
        for m in motors:
            m.set_load(0.0 if moved else 0.9)
        battery_v = self.plant.battery_v
        self.front.main_battery_v = self.back.main_battery_v = battery_v

    def _write_truth(self, t_s: float) -> None:
        if self._truth_file is None:
            return
        st = self.plant.state()
        self._truth_file.write(json.dumps({
            "t_s": round(t_s, 4), "x_m": round(st.x_m, 5),
            "y_m": round(st.y_m, 5), "yaw_rad": round(st.yaw_rad, 5),
            "v_m_s": round(st.v_m_s, 4), "omega_rad_s": round(st.omega_rad_s, 4),
            "battery_v": round(st.battery_v, 3), "contact": st.in_contact,
            "collisions": self.plant.collisions}) + "\n")

    async def _physics_loop(self) -> None:
        """Fixed ``tick_s`` steps of loop time (catching up after a late wake-up, at most ten
        at once), so the physics does not depend on how the host schedules this task."""
        loop = asyncio.get_running_loop()
        cfg = self.config
        sim_t = next_truth = next_flush = loop.time()
        while True:
            await asyncio.sleep(cfg.tick_s)
            now = loop.time()
            sim_t = max(sim_t, now - 10 * cfg.tick_s)
            while sim_t + cfg.tick_s <= now:
                self._physics(cfg.tick_s)
                sim_t += cfg.tick_s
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
        """Serve every device and run the physics until cancelled."""
        if not self.front.device.is_open:
            await self.open()
        if self.truth_path is not None:
            self.truth_path.parent.mkdir(parents=True, exist_ok=True)
            self._truth_file = self.truth_path.open("w")
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self.front.serve())
                tg.create_task(self.back.serve())
                tg.create_task(self.hedgehog.serve())
                tg.create_task(self._physics_loop())
        finally:
            if self._truth_file is not None:
                self._truth_file.close()
                self._truth_file = None
            for dev in (self.front.device, self.back.device, self.hedgehog.device):
                await dev.close()

"""The sensor suite: what the autopilot feels, as pure functions of truth and seeded streams.

A vehicle's `[sensors.*]` tables configure it (every key has a documented default, so a vehicle
file without any `[sensors]` still gets a full PX4-ready suite: 1 IMU at 250 Hz, baro 50 Hz,
mag 100 Hz, GPS; rangefinder, optical flow and airspeed are off until enabled).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from sitl.config import Section
from sitl.env.magnetic import MagneticField
from sitl.sensors import airspeed, barometer, gps, imu, magnetometer, optical_flow, rangefinder
from sitl.sensors.base import Schedule, Streams, Truth

__all__ = ["Readings", "Schedule", "SensorSuite", "SensorsConfig", "Streams", "Truth"]

# table name in the vehicle file → (module, sensor class, on by default)
KINDS: dict[str, tuple[Any, str, bool]] = {
    "imu": (imu, "Imu", True),
    "baro": (barometer, "Barometer", True),
    "mag": (magnetometer, "Magnetometer", True),
    "gps": (gps, "Gps", True),
    "rangefinder": (rangefinder, "Rangefinder", False),
    "optical_flow": (optical_flow, "OpticalFlow", False),
    "airspeed": (airspeed, "Airspeed", False),
}


@dataclass(frozen=True)
class SensorsConfig:
    """Which sensors a vehicle carries and their settings (None = not fitted)."""

    imu: imu.Config | None = field(default_factory=imu.Config)
    baro: barometer.Config | None = field(default_factory=barometer.Config)
    mag: magnetometer.Config | None = field(default_factory=magnetometer.Config)
    gps: gps.Config | None = field(default_factory=gps.Config)
    rangefinder: rangefinder.Config | None = None
    optical_flow: optical_flow.Config | None = None
    airspeed: airspeed.Config | None = None

    @classmethod
    def from_section(cls, s: Section) -> SensorsConfig:
        """Read a vehicle's `[sensors]` table: one sub-table per sensor, `enabled` switches it."""
        values: dict[str, Any] = {}
        for name, (module, _cls, default_on) in KINDS.items():
            table = s.table(name, {})
            data = dict(table.data)
            enabled = table.boolean("enabled", default_on)
            data.pop("enabled", None)
            if name == "airspeed":
                data["enabled"] = enabled
            config = module.Config.from_section(Section(data, table.source, table.prefix))
            values[name] = config if enabled else None
        s.finish()
        return cls(**values)

    def fitted(self) -> list[tuple[str, Any]]:
        return [(f.name, getattr(self, f.name)) for f in fields(self) if getattr(self, f.name) is not None]


@dataclass(slots=True)
class Readings:
    """The samples that came due at one instant; None where a sensor had nothing new."""

    imu: list[imu.Sample | None]
    baro: list[barometer.Sample | None]
    mag: list[magnetometer.Sample | None]
    gps: gps.Sample | None = None
    rangefinder: rangefinder.Sample | None = None
    optical_flow: optical_flow.Sample | None = None
    airspeed: airspeed.Sample | None = None


class SensorSuite:
    """Every fitted sensor of N vehicles, each on its own schedule and random streams."""

    def __init__(
        self,
        config: SensorsConfig,
        streams: Streams,
        count: int,
        magnetic: MagneticField | None = None,
        hover_rotor_speed: float | None = None,
        step_us: int | None = None,
    ) -> None:
        self.config = config
        self.count = count
        self.magnetic = magnetic or MagneticField()
        self.hover_rotor_speed = hover_rotor_speed  # the baro's rotor-wash term scales with (Ω/Ω_hover)²
        self.step_us = step_us  # truth every step_us (a World's step), or None: any spacing
        self.imus = self._instances("imu", config.imu, streams)
        self.baros = self._instances("baro", config.baro, streams)
        self.mags = self._instances("mag", config.mag, streams)
        self.gps = self._single("gps", config.gps, streams)
        self.rangefinder = self._single("rangefinder", config.rangefinder, streams)
        self.optical_flow = self._single("optical_flow", config.optical_flow, streams)
        self.airspeed = self._single("airspeed", config.airspeed, streams)
        single = (self.rangefinder, self.optical_flow, self.airspeed)  # in Readings' order
        self._optional = None if all(s is None for s in single) else single

    def _make(self, kind: str, config: Any, streams: Streams, instance: int) -> Any:
        module, class_name, _ = KINDS[kind]
        cls = getattr(module, class_name)
        if kind == "mag":
            return cls(config, streams, self.count, instance, model=self.magnetic)
        if kind == "gps":
            return cls(config, streams, self.count, instance, step_us=self.step_us)
        if kind == "baro":
            return cls(config, streams, self.count, instance, hover_rotor_speed=self.hover_rotor_speed)
        return cls(config, streams, self.count, instance)

    def _instances(self, kind: str, config: Any, streams: Streams) -> list[Any]:
        if config is None:
            return []
        return [self._make(kind, config, streams, i) for i in range(config.instances)]

    def _single(self, kind: str, config: Any, streams: Streams) -> Any:
        return None if config is None else self._make(kind, config, streams, 0)

    def update(self, truth: Truth) -> Readings:
        """Feed one instant of truth (every physics step); collect the samples that are due."""
        imus, baros, mags = self.imus, self.baros, self.mags
        return Readings(
            [imus[0].update(truth)] if len(imus) == 1 else [s.update(truth) for s in imus],
            [baros[0].update(truth)] if len(baros) == 1 else [s.update(truth) for s in baros],
            [mags[0].update(truth)] if len(mags) == 1 else [s.update(truth) for s in mags],
            *self.update_others(truth),
        )

    def collect(
        self,
        imu_sample: imu.Sample | None,
        baro_sample: barometer.Sample | None,
        mag_sample: magnetometer.Sample | None,
        others: tuple[Any, Any, Any, Any],
    ) -> Readings:
        """`update`'s Readings for a suite of one IMU, baro and magnetometer whose samples the
        caller's kernel took (`sitl.world_kernel`), with what `update_others` gave that instant."""
        return Readings([imu_sample], [baro_sample], [mag_sample], *others)

    def update_others(self, truth: Truth) -> tuple[Any, Any, Any, Any]:
        """The GPS, rangefinder, optical-flow and airspeed samples due now (Readings' order)."""
        gps = self.gps
        if gps is not None:
            gps = None if truth.time_us < gps.next_update_us else gps.update(truth)
        optional = self._optional
        if optional is None:
            return gps, None, None, None
        rangefinder, flow, airspeed = (None if s is None else s.update(truth) for s in optional)
        return gps, rangefinder, flow, airspeed

    def sensors(self) -> list[Any]:
        single = [self.gps, self.rangefinder, self.optical_flow, self.airspeed]
        return [*self.imus, *self.baros, *self.mags, *(s for s in single if s is not None)]

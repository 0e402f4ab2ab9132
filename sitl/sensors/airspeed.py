"""Differential-pressure airspeed sensor (a pitot along body +x), off by default on multicopters.

    Δp = ½ ρ u_x |u_x| + b + σ N(0, 1),   u = Rᵀ (v − wind)

with ρ the ISA density at the vehicle's altitude. Defaults are an MS4525DO-class sensor:
50 Hz, 0.5 Pa RMS, zero offset. PX4 reads HIL_SENSOR.diff_pressure in hPa.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.config import Section
from sitl.env import atmosphere
from sitl.model.state import rotate_to_body
from sitl.sensors.base import Sensor, Streams, Truth


@dataclass(frozen=True)
class Config:
    enabled: bool = False
    rate_hz: float = 50.0
    noise_pa: float = 0.5
    offset_pa: float = 0.0

    @classmethod
    def from_section(cls, s: Section) -> Config:
        d = cls()
        config = cls(
            enabled=s.boolean("enabled", d.enabled),
            rate_hz=s.number("rate_hz", d.rate_hz, positive=True),
            noise_pa=s.number("noise_pa", d.noise_pa, min=0.0),
            offset_pa=s.number("offset_pa", d.offset_pa),
        )
        s.finish()
        return config


@dataclass(frozen=True)
class Sample:
    time_us: int
    instance: int
    differential_pressure_pa: np.ndarray  # (N,)

    @property
    def differential_pressure_hpa(self) -> np.ndarray:
        return self.differential_pressure_pa / 100.0


class Airspeed(Sensor):
    name = "airspeed"

    def __init__(self, config: Config, streams: Streams, count: int, instance: int = 0) -> None:
        super().__init__(config, streams, count, instance)
        self.white = streams.normal(self.name, instance, "white", 1)

    def update(self, truth: Truth) -> Sample | None:
        if not self.schedule.due(truth.time_us):
            return None
        air = rotate_to_body(truth.attitude, truth.velocity - truth.wind)
        rho = atmosphere.density(truth.home.altitude_m - truth.position[:, 2])
        dp = 0.5 * rho * air[:, 0] * np.abs(air[:, 0]) + self.config.offset_pa
        return Sample(truth.time_us, self.instance, dp + self.config.noise_pa * self.white.draw()[:, 0])

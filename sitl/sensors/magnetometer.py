"""Magnetometer: the World Magnetic Model field at the vehicle, seen in the body, in gauss.

    m_body = Rᵀ m_WMM(lat, lon, alt) + hard-iron bias + b(t) + σ_d N(0, 1)

The WMM field is evaluated at the vehicle's geodetic position every `field_update_s` of sim time
(it changes by < 0.1 % over 100 m, and the model is costly to evaluate), then rotated with the
attitude every sample. Defaults are Gazebo's magnetometer plugin: 100 Hz, 4e-4 G/√Hz, bias
random walk 6.4e-6 G/√s with τ 600 s; hard-iron bias 0 unless configured.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.config import Section
from sitl.env.geodesy import ned_to_geodetic
from sitl.env.magnetic import MagneticField
from sitl.model.batch import PARALLEL_THRESHOLD, over_rows
from sitl.model.jit import njit
from sitl.model.rigid_body import rotate_ned_to_body
from sitl.sensors.base import NoiseBank, Sensor, Streams, Truth, gauss_markov_coefficients
from sitl.sensors.pcg64 import standard_normal


@dataclass(frozen=True)
class Config:
    rate_hz: float = 100.0
    instances: int = 1
    noise_density: float = 4.0e-4  # G/√Hz
    random_walk: float = 6.4e-6  # G/√s
    bias_tau_s: float = 600.0
    hard_iron: tuple[float, float, float] = (0.0, 0.0, 0.0)  # G, FRD
    field_update_s: float = 1.0

    @classmethod
    def from_section(cls, s: Section) -> Config:
        d = cls()
        config = cls(
            rate_hz=s.number("rate_hz", d.rate_hz, positive=True),
            instances=s.integer("instances", d.instances, min=1, max=2),
            noise_density=s.number("noise_density", d.noise_density, min=0.0),
            random_walk=s.number("random_walk", d.random_walk, min=0.0),
            bias_tau_s=s.number("bias_tau_s", d.bias_tau_s, positive=True),
            hard_iron=tuple(s.vector("hard_iron", 3, list(d.hard_iron)).tolist()),
            field_update_s=s.number("field_update_s", d.field_update_s, positive=True),
        )
        s.finish()
        return config


@dataclass(slots=True)
class Sample:
    """One magnetometer sample of N vehicles (treat as read-only)."""

    time_us: int
    instance: int
    field: np.ndarray  # (N, 3) gauss, FRD


# the noise bank's channels, in this order: what the kernel indexes
CHANNELS = ("bias", "white")


class Magnetometer(Sensor):
    name = "mag"

    def __init__(
        self, config: Config, streams: Streams, count: int, instance: int = 0, model: MagneticField | None = None
    ) -> None:
        super().__init__(config, streams, count, instance)
        self.model = model or MagneticField()
        self._noise = NoiseBank(streams, [(self.name, instance, channel) for channel in CHANNELS], 3)
        self.bias = np.zeros((count, 3))  # Gauss–Markov bias, G, advanced in place
        self.wmm_ned: np.ndarray | None = None  # the field last looked up (N, 3) G NED; None before the first
        dt = self.schedule.period_s  # fixed: the coefficients are computed once
        phi, gain = gauss_markov_coefficients(config.random_walk, config.bias_tau_s, dt)
        # [φ, gain x, gain y, gain z, σ, hard iron x, y, z]
        sigma = config.noise_density / np.sqrt(dt)
        self._coef = np.array([phi, *np.broadcast_to(gain, (3,)), sigma, *config.hard_iron])
        self._field_due_us = 0
        self._arguments: tuple[Any, ...] | None = None

    def field_ned(self, truth: Truth) -> np.ndarray:
        """WMM field (N, 3) gauss, NED, refreshed every `field_update_s` of sim time."""
        if self.wmm_ned is None or truth.time_us >= self._field_due_us:
            lat, lon, alt = ned_to_geodetic(truth.position, truth.home)
            self.wmm_ned = np.asarray(self.model.ned_gauss(lat, lon, alt), dtype=float).reshape(-1, 3)
            self._arguments = None  # kernel_arguments' tuple holds the old field
            self._field_due_us = truth.time_us + round(self.config.field_update_s * 1e6)
        return self.wmm_ned

    def field_current(self, time_us: int) -> bool:
        """Whether a sample at `time_us` would use the field already looked up (no WMM refresh due)."""
        return self.wmm_ned is not None and time_us < self._field_due_us

    def kernel_arguments(self, truth: Truth) -> tuple[Any, ...] | None:
        """`measure_rows`' inputs but `out` and the row bounds, for a caller that takes the sample
        inside its own kernel (`sitl.world_kernel`) while `field_current`; None before the first
        field lookup. Views of live arrays, the same tuple until the field is looked up again."""
        if self.wmm_ned is None:
            return None
        if self._arguments is None or self._arguments[0] is not truth.attitude:
            self._arguments = (truth.attitude, self.wmm_ned, self.bias, self._coef, self._noise.rows)
        return self._arguments

    def output(self) -> np.ndarray:
        """A new array for one sample's values ((N, 3) gauss)."""
        return np.empty((self.count, 3))

    def sample(self, time_us: int, out: np.ndarray) -> Sample:
        """The sample `measure_rows` wrote into `out` (from `output`)."""
        return Sample(time_us, self.instance, out)

    def update(self, truth: Truth) -> Sample | None:
        if truth.time_us < self.schedule.next_us or not self.schedule.due(truth.time_us):
            return None
        value = self.output()
        self.measure(truth, value)
        return self.sample(truth.time_us, value)

    def measure(self, truth: Truth, out: np.ndarray) -> None:
        """One sample of `truth` into `out` (from `output`), the field looked up first when its
        refresh is due; the schedule is the caller's (`update`, or a compiled step that takes
        this one sample outside its kernel because the lookup needs the new position)."""
        args = (truth.attitude, self.field_ned(truth), self.bias, self._coef, self._noise.rows, out)
        if self.count < PARALLEL_THRESHOLD:
            _measure(*args)
        else:
            over_rows(measure_rows, self.count, *args)


@njit
def measure_rows(attitude, field_ned, bias, coef, noise, out, start, stop):
    """Rᵀ m_WMM + hard iron + b + σ w for N vehicles, the bias advanced in place. `coef`:
    [φ, gain x, gain y, gain z, σ, hard iron x, y, z]; noise drawn from the bank's channels (bias,
    white), three of each per vehicle; vehicles start…stop−1."""
    phi, sigma = coef[0], coef[4]
    for i in range(start, stop):
        bx, by, bz = rotate_ned_to_body(
            attitude[i, 0], attitude[i, 1], attitude[i, 2], attitude[i, 3],
            field_ned[i, 0], field_ned[i, 1], field_ned[i, 2],
        )  # fmt: skip
        body = (bx, by, bz)
        for j in range(3):
            bias[i, j] = phi * bias[i, j] + coef[1 + j] * standard_normal(noise[0, i])
            out[i, j] = body[j] + coef[5 + j] + bias[i, j] + sigma * standard_normal(noise[1, i])


@njit
def _measure(attitude, field_ned, bias, coef, noise, out):
    """`measure_rows` over every vehicle, in one call (the few-vehicle path)."""
    measure_rows(attitude, field_ned, bias, coef, noise, out, 0, out.shape[0])

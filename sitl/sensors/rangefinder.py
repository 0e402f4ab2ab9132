"""Rangefinder: distance along a body axis to the flat ground, with DISTANCE_SENSOR semantics.

Geometry (sensor at the centre of mass, a pencil beam along the unit body axis e, FRD):

    c = (R e)·e_down              cosine between the beam and the local vertical
    h = ground_down − z           height of the vehicle above the ground plane (NED down)
    d = h / c                     when c > 1e-3 and h ≥ 0; otherwise the beam never meets the ground

A reading is *in range* when min_range_m ≤ d ≤ max_range_m; it is then d + σ(d)·N(0, 1) with
σ(d) = noise_m + noise_per_m·d, clipped into [min, max]. Out of range the sample has
distance_m = NaN and `status` = +1 (too far, or no ground along the beam) or −1 (too close).

Defaults are those of a LidarLite-v3-class laser: 0.1–40 m, σ 2 cm, 50 Hz, pointing down.

DISTANCE_SENSOR (`to_mavlink_fields`), from the MAVLink common.xml field text (pymavlink 2.4):
- min/max/current_distance are uint16 in cm. The message defines no out-of-range value; we use
  the convention OBSTACLE_DISTANCE states ("A value of max_distance +1 means no obstacle is
  present") for too far / no target, and min_distance − 1 (≥ 0) for too close, both with
  signal_quality = 1.
- signal_quality: "0 = unknown/unset signal quality, 1 = invalid signal, 100 = perfect signal":
  in range 100, out of range 1. (PX4's receiver maps 0 → −1 unknown, 1 → 0 invalid, 100 → 100.)
- orientation: "downward-facing: ROTATION_PITCH_270, upward-facing: ROTATION_PITCH_90,
  backward-facing: ROTATION_PITCH_180, forward-facing: ROTATION_NONE" — used for axes +z, −z, −x,
  +x; any other axis is sent as MAV_SENSOR_ROTATION_CUSTOM with `quaternion` (w, x, y, z) of the
  shortest rotation taking the body x axis onto the beam ("Zero-rotation is along the vehicle
  body x-axis"); otherwise quaternion is all zeros ("Set it to 0 if invalid").
- covariance: variance in cm² (uint8), "UINT8_MAX if unknown": σ(d)² in cm² in range, 255 out
  of range or when it does not fit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.config import Section
from sitl.sensors.base import Sensor, Streams, Truth

MIN_COSINE = 1e-3  # beams flatter than this never meet the ground
UINT8_MAX = 255
UINT16_MAX = 65535
TYPES = {
    "laser": mavlink.MAV_DISTANCE_SENSOR_LASER,
    "ultrasound": mavlink.MAV_DISTANCE_SENSOR_ULTRASOUND,
    "infrared": mavlink.MAV_DISTANCE_SENSOR_INFRARED,
    "radar": mavlink.MAV_DISTANCE_SENSOR_RADAR,
    "unknown": mavlink.MAV_DISTANCE_SENSOR_UNKNOWN,
}
QUALITY_GOOD = 100
QUALITY_INVALID = 1
TOO_CLOSE, IN_RANGE, TOO_FAR = -1, 0, 1


def orientation_of(axis: np.ndarray) -> tuple[int, tuple[float, float, float, float]]:
    """MAV_SENSOR_ORIENTATION (and the CUSTOM quaternion, else zeros) of a unit body axis."""
    axis = np.asarray(axis, dtype=float)
    named = {
        (0.0, 0.0, 1.0): mavlink.MAV_SENSOR_ROTATION_PITCH_270,
        (0.0, 0.0, -1.0): mavlink.MAV_SENSOR_ROTATION_PITCH_90,
        (1.0, 0.0, 0.0): mavlink.MAV_SENSOR_ROTATION_NONE,
        (-1.0, 0.0, 0.0): mavlink.MAV_SENSOR_ROTATION_PITCH_180,
    }
    for key, value in named.items():
        if np.allclose(axis, key, atol=1e-9):
            return value, (0.0, 0.0, 0.0, 0.0)
    # shortest rotation x → axis: q = (1 + x·a, x × a) normalized
    x = np.array([1.0, 0.0, 0.0])
    w = 1.0 + float(x @ axis)
    v = np.cross(x, axis)
    if w < 1e-12:  # axis = −x is named above; kept for safety
        w, v = 0.0, np.array([0.0, 0.0, 1.0])
    q = np.array([w, *v])
    q /= np.linalg.norm(q)
    qw, qx, qy, qz = (float(c) for c in q)
    return mavlink.MAV_SENSOR_ROTATION_CUSTOM, (qw, qx, qy, qz)


@dataclass(frozen=True)
class Config:
    rate_hz: float = 50.0
    min_range_m: float = 0.1
    max_range_m: float = 40.0  # ≤ 655.34 m (uint16 cm, with max + 1 meaning "out of range")
    noise_m: float = 0.02  # σ of the reading at zero distance
    noise_per_m: float = 0.0  # σ growth per metre of distance (σ = noise_m + noise_per_m·d)
    axis: tuple[float, float, float] = (0.0, 0.0, 1.0)  # beam direction, body FRD (normalized)
    type: str = "laser"  # MAV_DISTANCE_SENSOR: laser, ultrasound, infrared, radar, unknown
    fov_deg: float = 0.0  # field of view reported in DISTANCE_SENSOR (0 = unknown); beam is a line

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"rangefinder rate_hz must be > 0, got {self.rate_hz}")
        if not 0 <= self.min_range_m < self.max_range_m <= (UINT16_MAX - 1) / 100.0:
            raise ValueError(
                f"rangefinder needs 0 ≤ min_range_m < max_range_m ≤ 655.34, got {self.min_range_m}, {self.max_range_m}"
            )
        if self.noise_m < 0 or self.noise_per_m < 0:
            raise ValueError("rangefinder noise_m and noise_per_m must be ≥ 0")
        if self.type not in TYPES:
            raise ValueError(f"rangefinder type must be one of {tuple(TYPES)}, got {self.type!r}")
        norm = float(np.linalg.norm(self.axis)) if len(self.axis) == 3 else 0.0
        if not np.isfinite(norm) or norm == 0:
            raise ValueError(f"rangefinder axis must be a non-zero 3-vector, got {self.axis}")
        object.__setattr__(self, "axis", tuple(float(a) / norm for a in self.axis))

    @classmethod
    def from_section(cls, s: Section) -> Config:
        d = cls()
        rate = s.number("rate_hz", d.rate_hz, positive=True)
        lo = s.number("min_range_m", d.min_range_m, min=0.0)
        hi = s.number("max_range_m", d.max_range_m, positive=True, max=(UINT16_MAX - 1) / 100.0)
        if not lo < hi:
            raise s.error("max_range_m", f"a number > min_range_m ({lo:g})", hi)
        config = cls(
            rate_hz=rate,
            min_range_m=lo,
            max_range_m=hi,
            noise_m=s.number("noise_m", d.noise_m, min=0.0),
            noise_per_m=s.number("noise_per_m", d.noise_per_m, min=0.0),
            axis=_axis(s.vector("axis", 3, list(d.axis), unit=True)),
            type=s.string("type", d.type, choices=tuple(TYPES)),
            fov_deg=s.number("fov_deg", d.fov_deg, min=0.0, max=180.0),
        )
        s.finish()
        return config


@dataclass(frozen=True)
class Sample:
    """One rangefinder reading of N vehicles, plus what DISTANCE_SENSOR needs to describe it."""

    time_us: int
    instance: int
    distance_m: np.ndarray  # (N,) the reading; NaN when out of range
    true_distance_m: np.ndarray  # (N,) geometric distance along the beam; inf if it misses the ground
    status: np.ndarray  # (N,) int: 0 in range, +1 too far / no ground, −1 too close
    signal_quality: np.ndarray  # (N,) int, MAVLink semantics: 100 good, 1 invalid
    sigma_m: np.ndarray  # (N,) noise σ at this distance (NaN when out of range)
    min_distance_m: float
    max_distance_m: float
    sensor_type: int  # MAV_DISTANCE_SENSOR
    orientation: int  # MAV_SENSOR_ORIENTATION
    quaternion: tuple[float, float, float, float]  # for MAV_SENSOR_ROTATION_CUSTOM, else zeros
    fov_rad: float

    @property
    def in_range(self) -> np.ndarray:
        return self.status == IN_RANGE


def beam_distance(truth: Truth, axis: np.ndarray) -> np.ndarray:
    """Distance (N,) along the body axis to the flat ground at `truth.ground_down`; inf if none."""
    w, x, y, z = np.asarray(truth.attitude, dtype=float).T
    e = np.asarray(axis, dtype=float)
    # (R e)·e_down with the third row of R(q): [2(xz − wy), 2(yz + wx), 1 − 2(x² + y²)]
    cosine = 2.0 * (x * z - w * y) * e[0] + 2.0 * (y * z + w * x) * e[1] + (1.0 - 2.0 * (x * x + y * y)) * e[2]
    height = np.asarray(truth.ground_down, dtype=float) - truth.position[:, 2]
    hits = (cosine > MIN_COSINE) & (height >= 0.0)
    return np.where(hits, height / np.where(hits, cosine, 1.0), np.inf)


class Rangefinder(Sensor):
    """A rangefinder on N vehicles; `update` every physics step, a `Sample` when due."""

    name = "rangefinder"

    def __init__(self, config: Config, streams: Streams, count: int, instance: int = 0) -> None:
        super().__init__(config, streams, count, instance)
        self.axis = np.array(config.axis, dtype=float)
        self.orientation, self.quaternion = orientation_of(self.axis)
        self._noise = streams.normal(self.name, instance, "distance", 1)

    def update(self, truth: Truth) -> Sample | None:
        if not self.schedule.due(truth.time_us):
            return None
        c = self.config
        noise = self._noise.draw()[:, 0]  # drawn at every sample, in range or not
        d = beam_distance(truth, self.axis)
        status = np.where(d > c.max_range_m, TOO_FAR, np.where(d < c.min_range_m, TOO_CLOSE, IN_RANGE))
        ok = status == IN_RANGE
        sigma = np.where(ok, c.noise_m + c.noise_per_m * np.where(ok, d, 0.0), np.nan)
        reading = np.where(ok, np.clip(np.where(ok, d, 0.0) + sigma * noise, c.min_range_m, c.max_range_m), np.nan)
        return Sample(
            time_us=truth.time_us,
            instance=self.instance,
            distance_m=reading,
            true_distance_m=d,
            status=status,
            signal_quality=np.where(ok, QUALITY_GOOD, QUALITY_INVALID),
            sigma_m=sigma,
            min_distance_m=c.min_range_m,
            max_distance_m=c.max_range_m,
            sensor_type=TYPES[c.type],
            orientation=self.orientation,
            quaternion=self.quaternion,
            fov_rad=float(np.radians(c.fov_deg)),
        )


def to_mavlink_fields(sample: Sample, i: int) -> dict[str, Any]:
    """DISTANCE_SENSOR fields (pymavlink names, wire units) of vehicle i; see the module text."""
    min_cm = round(sample.min_distance_m * 100.0)
    max_cm = round(sample.max_distance_m * 100.0)
    status = int(sample.status[i])
    if status == IN_RANGE:
        current = int(np.clip(round(float(sample.distance_m[i]) * 100.0), min_cm, max_cm))
        variance = float(sample.sigma_m[i] * 100.0) ** 2
        covariance = round(variance) if variance < UINT8_MAX - 0.5 else UINT8_MAX
    else:
        current = max_cm + 1 if status == TOO_FAR else max(min_cm - 1, 0)
        covariance = UINT8_MAX
    return {
        "time_boot_ms": int(sample.time_us // 1000),
        "min_distance": min_cm,
        "max_distance": max_cm,
        "current_distance": current,
        "type": int(sample.sensor_type),
        "id": int(sample.instance),
        "orientation": int(sample.orientation),
        "covariance": covariance,
        "horizontal_fov": float(sample.fov_rad),
        "vertical_fov": float(sample.fov_rad),
        "quaternion": [float(q) for q in sample.quaternion],
        "signal_quality": int(sample.signal_quality[i]),
    }


def _axis(v: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return (x, y, z)

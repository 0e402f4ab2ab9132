"""Inertial measurement unit: accelerometer (specific force) and gyroscope (body rate), FRD.

For each axis of each instance (up to 3, like PX4's accel/gyro ids 0–2):

    measured = clip( M (truth + turn-on bias + b(t) + vibration) + white noise )
    white noise σ_d = N_d / √Δt  (N_d the noise density, Δt the sample period)
    b(t): first-order Gauss–Markov, exact discretization (`gauss_markov_coefficients`)
    M = (I + diag(scale errors)) (I + [misalignment]×): drawn once per instance at start

Defaults are the Analog Devices ADIS16448 figures Gazebo's IMU plugin ships (docs/vehicles.md, "Sensor noise"):
gyro 3.394e-4 rad/s/√Hz, bias random walk 3.879e-5 rad/s²/√Hz, τ 1000 s, turn-on 8.73e-3 rad/s;
accel 4e-3 m/s²/√Hz, τ 300 s — except two accelerometer figures. The turn-on bias is 0.05 m/s²
per axis, the residual of an autopilot's accelerometer calibration: the plugin's 0.196 m/s² is
a raw sensor's, and with it real PX4 refused to arm ("High Accelerometer Bias", EKF2's estimate
beyond 0.75 · EKF2_ABL_LIM) at one of 13 seeds. And the bias random walk is
4.33e-4 m/s³/√Hz as measured on an ADIS16448 by Allan variance (Kalibr's `imu_adis16448.yaml`):
the plugin's 6e-3 (a doubled guess in rotors_simulator) is 14× that, and with it PX4's EKF2 lags a
vertical bias that wanders by 0.05 m/s² a minute, so real PX4's hover height wandered by 0.8 m
(`tools/bench_px4.py`, docs/px4-estimator-and-sensors.md). Range ±16 g and
±2000 °/s as PX4's sensor 0. Vibration (off by default) is the once-per-revolution imbalance of
each rotor: amplitude k (Ω/1000 rad/s)², rotating in the body x–y plane at the rotor's speed, so
it aliases into the samples as it does in a real airframe.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.config import Section
from sitl.model.batch import PARALLEL_THRESHOLD, over_rows
from sitl.model.jit import njit
from sitl.sensors.base import NoiseBank, Sensor, Streams, Truth, gauss_markov_coefficients
from sitl.sensors.pcg64 import standard_normal

STANDARD_GRAVITY = 9.80665


@dataclass(frozen=True)
class Config:
    rate_hz: float = 250.0
    instances: int = 1
    accel_noise_density: float = 4.0e-3  # m/s²/√Hz
    accel_random_walk: float = 4.33e-4  # m/s³/√Hz (ADIS16448 measured; Gazebo's plugin: 6e-3)
    accel_bias_tau_s: float = 300.0
    accel_turn_on_bias: float = 0.05  # m/s², σ per axis: what is left after the autopilot's calibration
    accel_range: float = 16.0 * STANDARD_GRAVITY  # m/s²
    gyro_noise_density: float = 3.394e-4  # rad/s/√Hz
    gyro_random_walk: float = 3.879e-5  # rad/s²/√Hz
    gyro_bias_tau_s: float = 1000.0
    gyro_turn_on_bias: float = 8.73e-3  # rad/s, σ per axis
    gyro_range: float = np.deg2rad(2000.0)  # rad/s
    scale_factor: float = 0.0  # σ of the per-axis scale error (0.001 = 0.1 %)
    misalignment: float = 0.0  # σ of the per-axis misalignment angle, rad
    vibration_accel: float = 0.0  # m/s² at 1000 rad/s rotor speed
    vibration_gyro: float = 0.0  # rad/s at 1000 rad/s rotor speed

    @classmethod
    def from_section(cls, s: Section) -> Config:
        d = cls()
        config = cls(
            rate_hz=s.number("rate_hz", d.rate_hz, positive=True),
            instances=s.integer("instances", d.instances, min=1, max=3),
            accel_noise_density=s.number("accel_noise_density", d.accel_noise_density, min=0.0),
            accel_random_walk=s.number("accel_random_walk", d.accel_random_walk, min=0.0),
            accel_bias_tau_s=s.number("accel_bias_tau_s", d.accel_bias_tau_s, positive=True),
            accel_turn_on_bias=s.number("accel_turn_on_bias", d.accel_turn_on_bias, min=0.0),
            accel_range=s.number("accel_range", d.accel_range, positive=True),
            gyro_noise_density=s.number("gyro_noise_density", d.gyro_noise_density, min=0.0),
            gyro_random_walk=s.number("gyro_random_walk", d.gyro_random_walk, min=0.0),
            gyro_bias_tau_s=s.number("gyro_bias_tau_s", d.gyro_bias_tau_s, positive=True),
            gyro_turn_on_bias=s.number("gyro_turn_on_bias", d.gyro_turn_on_bias, min=0.0),
            gyro_range=s.number("gyro_range", d.gyro_range, positive=True),
            scale_factor=s.number("scale_factor", d.scale_factor, min=0.0, max=0.5),
            misalignment=s.number("misalignment", d.misalignment, min=0.0, max=0.5),
            vibration_accel=s.number("vibration_accel", d.vibration_accel, min=0.0),
            vibration_gyro=s.number("vibration_gyro", d.vibration_gyro, min=0.0),
        )
        s.finish()
        return config


@dataclass(slots=True)
class Sample:
    """One IMU sample of N vehicles (treat as read-only: built per sample, never changed)."""

    time_us: int
    instance: int
    accel: np.ndarray  # (N, 3) m/s², FRD specific force
    gyro: np.ndarray  # (N, 3) rad/s, FRD


def _skew(v: np.ndarray) -> np.ndarray:
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


class _Triad:
    """The fixed part of one triad (accelerometer or gyroscope) of one instance: its turn-on bias,
    scale/misalignment matrix and kernel coefficients. The running bias lives in `Imu.bias`."""

    def __init__(
        self,
        kind: str,
        streams: Streams,
        count: int,
        instance: int,
        density: float,
        walk: float,
        tau: float,
        turn_on: float,
        limit: float,
        scale: float,
        misalign: float,
        vibration: float,
        dt: float,
    ) -> None:
        name = f"imu.{kind}"
        self.turn_on_bias = turn_on * streams.normal_once(name, instance, "turn_on", 3)
        s = streams.normal_once(name, instance, "scale", 3) * scale
        m = streams.normal_once(name, instance, "misalignment", 3) * misalign
        self.matrix = np.ascontiguousarray(np.broadcast_to(np.eye(3), (count, 3, 3)))
        if scale > 0.0 or misalign > 0.0:
            self.matrix = np.ascontiguousarray(
                (np.eye(3) + np.einsum("ni,ij->nij", s, np.eye(3))) @ (np.eye(3) + _skew(m))
            )
        phi, gain = gauss_markov_coefficients(walk, tau, dt)
        gain3 = np.broadcast_to(gain, (3,))
        # [φ, gain x, gain y, gain z, white σ, vibration gain, limit] for samples dt apart
        self.coefficients = np.array([phi, *gain3, density / np.sqrt(dt), vibration, limit])


# the noise bank's channels, in this order: what the kernel indexes
CHANNELS = (("accel", "white"), ("accel", "bias"), ("gyro", "white"), ("gyro", "bias"))


@njit
def measure_rows(specific_force, body_rate, vibration, turn_on, bias, coef, matrix, noise, out, start, stop):
    """clip(M (truth + turn-on + b + vibration) + σ w) for both triads of N vehicles, the
    Gauss–Markov biases b advanced in place (the turn-on bias is fixed for the run). Triad t
    (0 accel, 1 gyro) reads `turn_on[t]`, `bias[t]`, `coef[t]`, `matrix[t]` and draws from the noise
    bank's channels 2t (white) and 2t + 1 (bias), three of each per vehicle; vehicles start…stop−1."""
    for t in range(2):
        truth = specific_force if t == 0 else body_rate
        phi, sigma, shake, limit = coef[t, 0], coef[t, 4], coef[t, 5], coef[t, 6]
        white, walk = noise[2 * t], noise[2 * t + 1]
        for i in range(start, stop):
            b, b0 = bias[t, i], turn_on[t, i]
            for j in range(3):
                b[j] = phi * b[j] + coef[t, 1 + j] * standard_normal(walk[i])
            v0 = truth[i, 0] + b0[0] + b[0] + shake * vibration[i, 0]
            v1 = truth[i, 1] + b0[1] + b[1] + shake * vibration[i, 1]
            v2 = truth[i, 2] + b0[2] + b[2] + shake * vibration[i, 2]
            m = matrix[t, i]
            for j in range(3):
                value = m[j, 0] * v0 + m[j, 1] * v1 + m[j, 2] * v2 + sigma * standard_normal(white[i])
                out[t, i, j] = min(max(value, -limit), limit)


class Imu(Sensor):
    """One IMU instance (accelerometer + gyroscope) for N vehicles."""

    name = "imu"

    def __init__(self, config: Config, streams: Streams, count: int, instance: int = 0) -> None:
        super().__init__(config, streams, count, instance)
        c, dt = config, self.schedule.period_s
        accel = _Triad(
            "accel", streams, count, instance, c.accel_noise_density, c.accel_random_walk, c.accel_bias_tau_s,
            c.accel_turn_on_bias, c.accel_range, c.scale_factor, c.misalignment, c.vibration_accel, dt,
        )  # fmt: skip
        gyro = _Triad(
            "gyro", streams, count, instance, c.gyro_noise_density, c.gyro_random_walk, c.gyro_bias_tau_s,
            c.gyro_turn_on_bias, c.gyro_range, c.scale_factor, c.misalignment, c.vibration_gyro, dt,
        )  # fmt: skip
        # (2, N, 3) each, accel then gyro: the turn-on bias, fixed for the run (Gazebo's IMU plugin
        # adds it apart), and the in-run Gauss–Markov bias from 0, advanced in place. (Until 0.1 the
        # turn-on bias was the Gauss–Markov state's start, so it decayed with τ: 0.13 m/s² of
        # accelerometer drift in the first 150 s for a 1.6σ draw, which PX4's EKF2 flew on.)
        self.turn_on_bias = np.stack([accel.turn_on_bias, gyro.turn_on_bias])
        self.bias = np.zeros_like(self.turn_on_bias)
        self._coef = np.stack([accel.coefficients, gyro.coefficients])
        self._matrix = np.stack([accel.matrix, gyro.matrix])
        self._noise = NoiseBank(streams, [(f"imu.{t}", instance, ch) for t, ch in CHANNELS], 3)
        self._vibrating = c.vibration_accel > 0.0 or c.vibration_gyro > 0.0
        self._phase: np.ndarray | None = None
        self._phase_stream = streams.generators("imu.vibration", instance, "phase")
        self._still = np.zeros((count, 3))  # the vibration term when there is none

    def _vibration(self, truth: Truth, dt: float) -> np.ndarray:
        """Σ (Ω_i/1000)² (cos φ_i, sin φ_i, 0), φ_i advancing at each rotor's speed."""
        omega = truth.rotor_speed
        if self._phase is None:
            self._phase = np.array([g.uniform(0.0, 2 * np.pi, omega.shape[1]) for g in self._phase_stream])
        self._phase = np.mod(self._phase + omega * dt, 2 * np.pi)
        amplitude = (omega / 1000.0) ** 2
        return np.stack(
            [
                np.sum(amplitude * np.cos(self._phase), axis=1),
                np.sum(amplitude * np.sin(self._phase), axis=1),
                np.zeros(omega.shape[0]),
            ],
            axis=1,
        )

    def kernel_arguments(self, truth: Truth) -> tuple[Any, ...] | None:
        """`measure_rows`' inputs for this instance but `out` and the row bounds, for a caller that
        takes the sample inside its own kernel (`sitl.world_kernel`); None while a vibration term
        needs its rotor phases stepped in Python. Views of live arrays: valid until a reset."""
        if self._vibrating:
            return None
        return (
            truth.specific_force, truth.body_rate, self._still, self.turn_on_bias, self.bias, self._coef,
            self._matrix, self._noise.rows,
        )  # fmt: skip

    def output(self) -> np.ndarray:
        """A new array for one sample's values (accel then gyro, (2, N, 3))."""
        return np.empty((2, self.count, 3))

    def sample(self, time_us: int, out: np.ndarray) -> Sample:
        """The sample `measure_rows` wrote into `out` (from `output`)."""
        return Sample(time_us, self.instance, out[0], out[1])

    def update(self, truth: Truth) -> Sample | None:
        if truth.time_us < self.schedule.next_us or not self.schedule.due(truth.time_us):
            return None
        out = self.output()
        args = (
            truth.specific_force, truth.body_rate,
            self._vibration(truth, self.schedule.period_s) if self._vibrating else self._still, self.turn_on_bias,
            self.bias, self._coef, self._matrix, self._noise.rows, out,
        )  # fmt: skip
        if self.count < PARALLEL_THRESHOLD:
            _measure(*args)
        else:
            over_rows(measure_rows, self.count, *args)
        return self.sample(truth.time_us, out)


@njit
def _measure(specific_force, body_rate, vibration, turn_on, bias, coef, matrix, noise, out):
    """`measure_rows` over every vehicle, in one call (no row bounds to pass: this is the N = 1 path)."""
    measure_rows(specific_force, body_rate, vibration, turn_on, bias, coef, matrix, noise, out, 0, out.shape[1])

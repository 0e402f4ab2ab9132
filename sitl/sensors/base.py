"""What every sensor shares: the truth it samples, its random streams, and its schedule.

Randomness. Every noise channel of every sensor instance of every vehicle draws from its own
`numpy.random.Generator`, seeded from (vehicle seed, sensor name, instance, channel name) through
`SeedSequence` spawn keys. So the same seed gives the same bits; adding a sensor, an instance or
a channel never changes another's noise; and vehicle i of a batch draws exactly what a single
run with vehicle i's seed draws. The draws themselves are made by a compiled copy of NumPy's PCG64
and ziggurat normal (`sitl.sensors.pcg64`, bit for bit NumPy's) over all N vehicles in one kernel
call: in blocks (`NormalStream`), or inside a sensor's own kernel (`NoiseBank`). A generator yields
the same sequence one draw at a time or in blocks, so neither changes what is drawn.

Schedule. A sensor samples at its own rate in Hz of *sim* time: it is due whenever the sim time
reaches its next due time (integer µs), whatever the physics step.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.env.geodesy import Home
from sitl.sensors.pcg64 import fill_standard_normal, streams_state


@dataclass(slots=True)
class Truth:
    """Ground truth of N vehicles at one instant, in docs/conventions.md's conventions (SI, NED, FRD).

    A `World` keeps one and moves it on every step (its arrays are views of the live state, its
    `time_us` is reassigned): building a new one per step was a measurable part of the step.
    Copy what you keep."""

    time_us: int
    position: np.ndarray  # (N, 3) NED m from home
    velocity: np.ndarray  # (N, 3) NED m/s
    attitude: np.ndarray  # (N, 4) quaternion w, x, y, z, body → NED
    body_rate: np.ndarray  # (N, 3) FRD rad/s
    specific_force: np.ndarray  # (N, 3) FRD m/s²
    rotor_speed: np.ndarray  # (N, R) rad/s
    wind: np.ndarray  # (N, 3) NED m/s
    home: Home
    ground_down: np.ndarray  # (N,) NED down of the ground under each vehicle, m

    @property
    def count(self) -> int:
        return int(self.position.shape[0])

    def rotation(self) -> np.ndarray:
        """R(q) body → NED, (N, 3, 3)."""
        from sitl.model.state import quaternion_to_matrix

        return quaternion_to_matrix(self.attitude)


def _key(text: str) -> int:
    """A stable 32-bit key for a name (Python's hash() changes between processes)."""
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "little")


class Streams:
    """The random streams of a run: one seed per vehicle, one stream per noise channel."""

    def __init__(self, seeds: int | np.ndarray | list[int], count: int = 1) -> None:
        array = np.atleast_1d(np.asarray(seeds, dtype=np.int64))
        if array.size == 1:
            # one run seed for the batch: vehicle i draws from (seed, i)
            self._entropy = [(int(array[0]), i) for i in range(count)]
        elif array.size == count:
            # a seed per vehicle: vehicle i draws what a single run with seed s_i draws
            self._entropy = [(int(s), 0) for s in array]
        else:
            raise ValueError(f"give one seed or {count} seeds (one per vehicle), got {array.size}")
        if np.any(array < 0):
            raise ValueError(f"seeds must be ≥ 0, got {array.tolist()}")
        self.count = count

    def generators(self, sensor: str, instance: int, channel: str) -> list[np.random.Generator]:
        """One generator per vehicle for one noise channel of one sensor instance."""
        key = (_key(sensor), instance, _key(channel))
        return [
            np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy=list(e), spawn_key=key)))
            for e in self._entropy
        ]

    def normal(self, sensor: str, instance: int, channel: str, width: int) -> NormalStream:
        return NormalStream(self.generators(sensor, instance, channel), width)

    def normal_once(self, sensor: str, instance: int, channel: str, width: int) -> np.ndarray:
        """One (N, width) draw of standard normals, for values fixed at start (turn-on biases)."""
        return np.stack([g.standard_normal(width) for g in self.generators(sensor, instance, channel)])


class NormalStream:
    """Standard normal draws, (N, width) per call, refilled in blocks: one kernel call draws the
    next block of every vehicle's generator (`sitl.sensors.pcg64`, NumPy's bits)."""

    def __init__(self, generators: list[np.random.Generator], width: int) -> None:
        self.rows = streams_state(generators)
        self.width = width
        self.count = n = len(generators)
        self._block = block_length(n, width)
        self._buffer = np.empty((n, self._block, width))
        self._flat = self._buffer.reshape(n, self._block * width)
        self._next = self._block

    def draw(self) -> np.ndarray:
        """The next (N, width) draw, a view into the block."""
        k = self.take()
        return self._buffer[:, k, :]

    def take(self) -> int:
        """The next draw as an index into `buffer` (N, block, width): what a kernel reads, with no
        view built per draw (a view costs more than the kernel's use of it)."""
        if self._next == self._block:
            fill_standard_normal(self.rows, self._flat)
            self._next = 0
        k = self._next
        self._next = k + 1
        return k

    @property
    def buffer(self) -> np.ndarray:
        """The current block of draws, (N, block, width); `take()` says which column is next."""
        return self._buffer


class NoiseBank:
    """Several noise channels of one sensor instance that its kernel draws from itself.

    The channels (an IMU's accel white/bias and gyro white/bias, a baro's white/temperature/drift)
    are the same streams `Streams.normal` gives, held as PCG64 state rows (channels, N, 4): the
    kernel calls `pcg64.standard_normal(rows[c, i])` `width` times per channel and vehicle per
    sample, so each stream yields what NumPy's generator would, in the same order (the bits are
    those of the block-drawn buffers before them), with no buffer to refill or read one vehicle-row
    apart. A kernel must draw every channel's `width` values for every vehicle at every sample,
    whatever it does with them, or the streams fall out of step."""

    def __init__(self, streams: Streams, channels: list[tuple[str, int, str]], width: int) -> None:
        self.rows = np.stack([streams_state(streams.generators(*channel)) for channel in channels])
        self.width = width


def block_length(count: int, width: int) -> int:
    """Draws held ahead per stream: up to 256, within 16 MB per stream (a refill is one kernel call
    for all vehicles, so a longer block only spreads that call's fixed cost). The block never
    changes what is drawn, only when."""
    return max(1, min(256, 2_097_152 // max(1, count * width)))


def gauss_markov_coefficients(random_walk: Any, tau_s: float, dt_s: float) -> tuple[float, np.ndarray]:
    """(φ, noise gain) of a first-order Gauss–Markov bias discretized exactly (Gazebo's IMU plugin
    form) for a step of dt_s:

        b ← φ b + σ_rw √(τ/2 · (1 − φ²)) · N(0, 1),   φ = e^(−dt/τ)

    σ_rw is the random-walk density (unit/√s): for dt ≪ τ the bias random-walks with variance
    σ_rw² t; its steady-state standard deviation is σ_rw √(τ/2). τ = inf gives the random walk
    φ = 1, gain = σ_rw √dt. The sensors' kernels advance their terms with these."""
    if np.isinf(tau_s):
        phi, scale = 1.0, float(np.sqrt(dt_s))
    else:
        phi = float(np.exp(-dt_s / tau_s))
        scale = float(np.sqrt(tau_s / 2.0 * -np.expm1(-2.0 * dt_s / tau_s)))
    return phi, np.asarray(random_walk, dtype=float) * scale


def preset_figures(sensor: str, presets: dict[str, dict[str, float]], preset: str) -> dict[str, float]:
    """The figures a sensor preset sets (a copy), or a clear error naming the presets there are."""
    if preset not in presets:
        raise ValueError(f"{sensor} preset must be one of {', '.join(presets)}, got {preset!r}")
    return dict(presets[preset])


class Schedule:
    """When a sensor running at `rate_hz` of sim time is due (integer µs, no drift).

    The k-th sample is due at start + round(k · 10⁶ / rate) µs; `next_us` is kept as an int so
    the per-step test is one comparison."""

    def __init__(self, rate_hz: float, start_us: int = 0) -> None:
        if not rate_hz > 0:
            raise ValueError(f"a sensor rate must be > 0 Hz, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.period_s = 1.0 / self.rate_hz
        self._count = 0
        self._start = start_us
        self.next_us = start_us
        period = 1e6 / self.rate_hz
        # a whole number of µs (250 Hz: 4000): the k-th due time is start + k·period exactly, so
        # adding the period is the same sum without a division and a round per sample
        self.period_us = int(period) if period == int(period) else 0

    def due(self, time_us: int) -> bool:
        """True (and advance) when `time_us` has reached the next sample time."""
        next_us = self.next_us
        if time_us < next_us:
            return False
        period, count = self.period_us, self._count
        while time_us >= next_us:
            count += 1
            next_us = next_us + period if period else self._start + round(count * 1e6 / self.rate_hz)
        self.next_us, self._count = next_us, count
        return True


class Sensor:
    """What every sensor instance has: its settings, vehicle count, instance and schedule.
    Subclasses set `name` (the stream namespace) and implement `update(truth)`."""

    name = "sensor"

    def __init__(self, config: Any, streams: Streams, count: int, instance: int = 0) -> None:
        if streams.count != count:
            raise ValueError(f"streams are for {streams.count} vehicles, the sensor for {count}")
        self.config = config
        self.count = count
        self.instance = instance
        self.schedule = Schedule(config.rate_hz)


def vehicle_mask(mask: np.ndarray | None, count: int) -> np.ndarray:
    """The vehicles an event applies to: a bool array (N,), or None for all of them."""
    if mask is None:
        return np.ones(count, dtype=bool)
    m = np.asarray(mask)
    if m.dtype != bool or m.shape != (count,):
        raise ValueError(f"a vehicle mask must be a bool array of shape ({count},) or None, got {m.dtype} {m.shape}")
    return m

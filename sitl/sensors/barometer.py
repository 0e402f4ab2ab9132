"""Barometer: ISA static pressure at the vehicle's altitude (MSL), with noise, drift, self-heating
and, opt-in, the rotors' pressure disturbance.

    p = p_ISA(h_home − down) + b(t) + k_T ΔT(t) + Δp_rotor + σ N(0, 1)
    ΔT(t) = warm-up · (1 − e^(−t/τ_w))                       the board heating itself after power-on
    Δp_rotor = f (propwash + ground effect · e^(−h_agl/h_ge)),  f = mean Ω² / Ω_hover² (thrust share)
    pressure altitude = ISA inverse of the measured pressure;  T = T_ISA(h) + offset + ΔT(t) + noise

- b: Gauss–Markov drift (`gauss_markov_coefficients`), the sensor's slow wander at constant
  temperature.
- k_T: the residual temperature coefficient of the compensated pressure. The BMP388 data sheet
  gives ±0.75 Pa/K (offset temperature coefficient); the MS5611 data sheet gives only its error
  band (±2.5 hPa over −20…85 °C), so its 0.5 Pa/K is a judgment. With the presets' warm-up of a
  few kelvin over ten minutes this makes the baro height creep by 0.1–0.2 m over a flight, as
  logged Pixhawk baros do relative to GNSS.
- Δp_rotor (off unless `propwash_pa`/`ground_effect_pa` are set): rotor wash raises or lowers
  the static pressure at the baro port by an amount that depends on where the port sits; near
  the ground the wash is trapped and the error grows (PX4's EKF2_GND_EFF_DZ dead zone exists for
  it: baro height reads low by up to metres at take-off on some airframes). The share f uses the
  vehicle's hover rotor speed (thrust ∝ Ω²), handed in by the sensor suite.

Presets (`preset`, `PRESETS`): `ms5611` (the default: PX4's Pixhawk boards; 1.2 Pa RMS, 50 Hz,
drift 0.1 Pa/√s with τ 1000 s — steady state ≈ 2.2 Pa, ≈ 0.2 m; real PX4 logs show 0.10–0.13 m
per sample from MS5611s), `bmp388` (newer boards: ±8 Pa relative accuracy, 0.75 Pa/K) and
`ideal`. PX4 reads HIL_SENSOR.abs_pressure in hPa, pressure_alt in m and temperature in °C.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.config import Section
from sitl.env.atmosphere import isa_altitude, isa_pressure, isa_temperature
from sitl.model.batch import PARALLEL_THRESHOLD, over_rows
from sitl.model.jit import njit
from sitl.sensors.base import NoiseBank, Sensor, Streams, Truth, gauss_markov_coefficients, preset_figures
from sitl.sensors.pcg64 import standard_normal

# the figures a preset sets (every other key keeps its own default)
PRESETS: dict[str, dict[str, float]] = {
    "ms5611": dict(
        noise_pa=1.2, drift_pa=0.1, drift_tau_s=1000.0, temperature_offset_c=8.0, warmup_c=3.0,
        warmup_tau_s=600.0, temperature_coefficient_pa_per_k=0.5,
    ),
    "bmp388": dict(
        noise_pa=1.5, drift_pa=0.15, drift_tau_s=1000.0, temperature_offset_c=5.0, warmup_c=2.0,
        warmup_tau_s=600.0, temperature_coefficient_pa_per_k=0.75,
    ),
    "ideal": dict(
        noise_pa=0.1, drift_pa=0.0, drift_tau_s=1000.0, temperature_offset_c=0.0, warmup_c=0.0,
        warmup_tau_s=600.0, temperature_coefficient_pa_per_k=0.0,
    ),
}  # fmt: skip
DEFAULT_PRESET = "ms5611"
_D = PRESETS[DEFAULT_PRESET]


@dataclass(frozen=True)
class Config:
    rate_hz: float = 50.0
    instances: int = 1
    preset: str = DEFAULT_PRESET  # the sensor class the figures below come from
    noise_pa: float = _D["noise_pa"]  # white noise σ per sample
    drift_pa: float = _D["drift_pa"]  # random-walk density of the drift, Pa/√s
    drift_tau_s: float = _D["drift_tau_s"]
    temperature_offset_c: float = _D["temperature_offset_c"]  # board above ambient at power-on
    temperature_noise_c: float = 0.01
    warmup_c: float = _D["warmup_c"]  # further self-heating after power-on, K
    warmup_tau_s: float = _D["warmup_tau_s"]  # its time constant
    temperature_coefficient_pa_per_k: float = _D["temperature_coefficient_pa_per_k"]  # k_T
    propwash_pa: float = 0.0  # pressure change at the port at hover thrust, clear of the ground (opt-in)
    ground_effect_pa: float = 0.0  # extra change at hover thrust on the ground (opt-in)
    ground_effect_height_m: float = 0.5  # its decay height above ground (≈ a rotor diameter)

    def __post_init__(self) -> None:
        preset_figures("baro", PRESETS, self.preset)  # a known preset

    @classmethod
    def from_preset(cls, preset: str, **fields: Any) -> Config:
        """A barometer of class `preset` (see `PRESETS`); `fields` override single figures."""
        return cls(preset=preset, **{**preset_figures("baro", PRESETS, preset), **fields})

    @property
    def rotor_disturbance(self) -> bool:
        return self.propwash_pa != 0.0 or self.ground_effect_pa != 0.0

    @classmethod
    def from_section(cls, s: Section) -> Config:
        preset = s.string("preset", DEFAULT_PRESET, choices=tuple(PRESETS))
        d = cls.from_preset(preset)
        config = cls(
            rate_hz=s.number("rate_hz", d.rate_hz, positive=True),
            instances=s.integer("instances", d.instances, min=1, max=2),
            preset=preset,
            noise_pa=s.number("noise_pa", d.noise_pa, min=0.0),
            drift_pa=s.number("drift_pa", d.drift_pa, min=0.0),
            drift_tau_s=s.number("drift_tau_s", d.drift_tau_s, positive=True),
            temperature_offset_c=s.number("temperature_offset_c", d.temperature_offset_c),
            temperature_noise_c=s.number("temperature_noise_c", d.temperature_noise_c, min=0.0),
            warmup_c=s.number("warmup_c", d.warmup_c),
            warmup_tau_s=s.number("warmup_tau_s", d.warmup_tau_s, positive=True),
            temperature_coefficient_pa_per_k=s.number(
                "temperature_coefficient_pa_per_k", d.temperature_coefficient_pa_per_k, min=-100.0, max=100.0
            ),
            propwash_pa=s.number("propwash_pa", d.propwash_pa, min=-1000.0, max=1000.0),
            ground_effect_pa=s.number("ground_effect_pa", d.ground_effect_pa, min=-1000.0, max=1000.0),
            ground_effect_height_m=s.number("ground_effect_height_m", d.ground_effect_height_m, positive=True),
        )
        s.finish()
        return config


@dataclass(slots=True)
class Sample:
    """One barometer sample of N vehicles (treat as read-only)."""

    time_us: int
    instance: int
    pressure_pa: np.ndarray  # (N,)
    pressure_altitude_m: np.ndarray  # (N,) ISA altitude of the measured pressure
    temperature_c: np.ndarray  # (N,)

    @property
    def pressure_hpa(self) -> np.ndarray:
        return self.pressure_pa / 100.0


# the noise bank's channels, in this order: what the kernel indexes
CHANNELS = ("drift", "white", "temperature")


class Barometer(Sensor):
    name = "baro"

    def __init__(
        self, config: Config, streams: Streams, count: int, instance: int = 0, hover_rotor_speed: float | None = None
    ) -> None:
        super().__init__(config, streams, count, instance)
        self._noise = NoiseBank(streams, [(self.name, instance, channel) for channel in CHANNELS], 1)
        self.drift = np.zeros((count, 1))  # Gauss–Markov drift, Pa, advanced in place
        c = config
        if c.rotor_disturbance and not (hover_rotor_speed and hover_rotor_speed > 0):
            raise ValueError("the baro's propwash/ground effect needs the vehicle's hover rotor speed")
        inverse_hover_speed2 = 1.0 / hover_rotor_speed**2 if c.rotor_disturbance and hover_rotor_speed else 0.0
        phi, gain = gauss_markov_coefficients(c.drift_pa, c.drift_tau_s, self.schedule.period_s)  # fixed period
        self._coef = np.array([
            phi, float(gain), c.noise_pa, c.temperature_offset_c, c.temperature_noise_c, c.warmup_c,
            c.warmup_tau_s, c.temperature_coefficient_pa_per_k, c.propwash_pa, c.ground_effect_pa,
            c.ground_effect_height_m, inverse_hover_speed2,
        ])  # fmt: skip

    def kernel_arguments(self, truth: Truth) -> tuple[Any, ...]:
        """`measure_rows`' inputs before and after its `time_s` (position, rotor speed, ground,
        home altitude; drift, coefficients, noise), for a caller that takes the sample inside its
        own kernel (`sitl.world_kernel`). Views of live arrays: valid until a reset."""
        return (
            truth.position, truth.rotor_speed, truth.ground_down, truth.home.altitude_m, self.drift, self._coef,
            self._noise.rows,
        )  # fmt: skip

    def output(self) -> np.ndarray:
        """A new array for one sample's values (pressure, altitude, temperature rows, (3, N))."""
        return np.empty((3, self.count))

    def sample(self, time_us: int, out: np.ndarray) -> Sample:
        """The sample `measure_rows` wrote into `out` (from `output`)."""
        return Sample(time_us, self.instance, out[0], out[1], out[2])

    def update(self, truth: Truth) -> Sample | None:
        if truth.time_us < self.schedule.next_us or not self.schedule.due(truth.time_us):
            return None
        out = self.output()
        args = (
            truth.position, truth.rotor_speed, truth.ground_down, truth.home.altitude_m, truth.time_us * 1e-6,
            self.drift, self._coef, self._noise.rows, out,
        )  # fmt: skip
        if self.count < PARALLEL_THRESHOLD:
            _measure(*args)
        else:
            over_rows(measure_rows, self.count, *args)
        return self.sample(truth.time_us, out)


@njit
def measure_rows(position, rotor_speed, ground_down, home_altitude, time_s, drift, coef, noise, out, start, stop):
    """The module docstring's equations for N vehicles, the drift advanced in place. `coef`:
    [φ, drift gain, noise σ Pa, temperature offset, temperature σ, warm-up K, warm-up τ, k_T,
    propwash Pa, ground effect Pa, ground-effect height, 1/Ω_hover²]; noise from the bank's
    channels (drift, white, temperature), one of each per vehicle; out rows: pressure, altitude,
    temperature; vehicles start…stop−1."""
    phi, gain, noise_pa, temperature_offset, temperature_noise = coef[0], coef[1], coef[2], coef[3], coef[4]
    warm = coef[5] * -np.expm1(-time_s / coef[6])
    thermal = coef[7] * warm
    propwash, ground_effect, ground_height, inverse_hover2 = coef[8], coef[9], coef[10], coef[11]
    for i in range(start, stop):
        h = home_altitude - position[i, 2]
        drift[i, 0] = phi * drift[i, 0] + gain * standard_normal(noise[0, i])
        white = standard_normal(noise[1, i])
        temperature_white = standard_normal(noise[2, i])
        rotor = 0.0
        if inverse_hover2 > 0.0:
            share = 0.0
            for r in range(rotor_speed.shape[1]):
                share += rotor_speed[i, r] * rotor_speed[i, r]
            share *= inverse_hover2 / rotor_speed.shape[1]
            above_ground = max(ground_down[i] - position[i, 2], 0.0)
            rotor = share * (propwash + ground_effect * np.exp(-above_ground / ground_height))
        p = isa_pressure(h) + drift[i, 0] + thermal + rotor + noise_pa * white
        out[0, i] = p
        out[1, i] = isa_altitude(p)
        out[2, i] = isa_temperature(h) - 273.15 + temperature_offset + warm + temperature_noise * temperature_white


@njit
def _measure(position, rotor_speed, ground_down, home_altitude, time_s, drift, coef, noise, out):
    """`measure_rows` over every vehicle, in one call (the few-vehicle path)."""
    measure_rows(position, rotor_speed, ground_down, home_altitude, time_s, drift, coef, noise, out, 0, out.shape[1])

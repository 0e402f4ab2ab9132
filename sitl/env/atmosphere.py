"""International Standard Atmosphere (ISO 2533 / ICAO): pressure, temperature and density by
geopotential altitude above mean sea level, troposphere and lower stratosphere (to 20 km).

    T = T0 − L h,                  p = p0 (T/T0)^(g0 M / (R L))              (h ≤ 11 km)
    T = 216.65 K,                  p = p11 exp(−g0 M (h − 11 km) / (R T11))   (11–20 km)
    ρ = p M / (R T)

with T0 = 288.15 K, p0 = 101 325 Pa, L = 0.0065 K/m, g0 = 9.80665 m/s², M = 0.0289644 kg/mol,
R = 8.3144598 J/(mol K). `altitude_from_pressure` is the exact inverse (what a barometer's
"pressure altitude" means).
"""

from __future__ import annotations

import numpy as np

T0 = 288.15  # K, sea level
P0 = 101_325.0  # Pa, sea level
LAPSE = 0.0065  # K/m, troposphere
G0 = 9.80665  # m/s²
MOLAR_MASS = 0.0289644  # kg/mol, dry air
GAS_CONSTANT = 8.3144598  # J/(mol K)
TROPOPAUSE = 11_000.0  # m
T11 = T0 - LAPSE * TROPOPAUSE  # 216.65 K
EXPONENT = G0 * MOLAR_MASS / (GAS_CONSTANT * LAPSE)  # ≈ 5.2559
P11 = P0 * (T11 / T0) ** EXPONENT


def temperature(altitude_m: np.ndarray | float) -> np.ndarray:
    """ISA temperature, K."""
    h = np.minimum(np.asarray(altitude_m, dtype=float), 20_000.0)
    return np.where(h <= TROPOPAUSE, T0 - LAPSE * h, T11)


def pressure(altitude_m: np.ndarray | float) -> np.ndarray:
    """ISA static pressure, Pa."""
    h = np.minimum(np.asarray(altitude_m, dtype=float), 20_000.0)
    low = P0 * (np.maximum(T0 - LAPSE * np.minimum(h, TROPOPAUSE), 1.0) / T0) ** EXPONENT
    high = P11 * np.exp(-G0 * MOLAR_MASS * (h - TROPOPAUSE) / (GAS_CONSTANT * T11))
    return np.where(h <= TROPOPAUSE, low, high)


def density(altitude_m: np.ndarray | float) -> np.ndarray:
    """ISA air density, kg/m³ (1.225 at sea level)."""
    return pressure(altitude_m) * MOLAR_MASS / (GAS_CONSTANT * temperature(altitude_m))


def altitude_from_pressure(pressure_pa: np.ndarray | float) -> np.ndarray:
    """Pressure altitude (m) of a static pressure: the inverse of `pressure`."""
    p = np.asarray(pressure_pa, dtype=float)
    low = T0 / LAPSE * (1.0 - (p / P0) ** (1.0 / EXPONENT))
    high = TROPOPAUSE - GAS_CONSTANT * T11 / (G0 * MOLAR_MASS) * np.log(p / P11)
    return np.where(p >= P11, low, high)

"""Gravity: the standard value, or WGS-84 normal gravity by latitude and height.

WGS-84 normal gravity (NIMA TR8350.2, 3rd ed., §4.2):

- on the ellipsoid, Somigliana's closed formula (eq. 4-1)
      γ_φ = γ_e (1 + k sin²φ) / √(1 − e² sin²φ),   k = b γ_p / (a γ_e) − 1;
- above it, the Taylor series in height h (eq. 4-3)
      γ_h = γ_φ [1 − (2/a)(1 + f + m − 2 f sin²φ) h + (3/a²) h²],   m = ω² a² b / GM.

The height is ellipsoidal; the simulator passes MSL altitude (geoid separation ignored, as in
`sitl.env.geodesy`): the free-air gradient is ≈ 3.09e-6 m/s² per metre, so a geoid undulation
of ≈ 48 m (Zurich) shifts γ by ≈ 1.5e-4 m/s².
"""

from __future__ import annotations

import numpy as np

STANDARD_GRAVITY = 9.80665  # m/s², CGPM 1901 / ISO 80000-3

# WGS-84 defining and derived constants (NIMA TR8350.2 tables 3.1, 3.3)
SEMI_MAJOR_AXIS = 6_378_137.0  # a, m
FLATTENING = 1.0 / 298.257223563  # f
ECCENTRICITY_SQUARED = 6.69437999014e-3  # e², first eccentricity squared
GAMMA_EQUATOR = 9.7803253359  # γ_e, m/s², normal gravity at the equator
GAMMA_POLE = 9.8321849378  # γ_p, m/s², normal gravity at the poles
SOMIGLIANA_K = 0.00193185265241  # k = b γ_p / (a γ_e) − 1
M_RATIO = 0.00344978650684  # m = ω² a² b / GM


def standard_gravity() -> float:
    """g₀ = 9.80665 m/s², the conventional standard acceleration of gravity."""
    return STANDARD_GRAVITY


def wgs84_gravity(latitude_deg: np.ndarray | float, altitude_m: np.ndarray | float = 0.0) -> np.ndarray:
    """WGS-84 normal gravity magnitude (m/s²) at geodetic latitude (°) and height (m), TR8350.2
    eq. 4-1 (Somigliana) and 4-3 (second-order free-air series). Broadcasts over its inputs."""
    s2 = np.sin(np.radians(np.asarray(latitude_deg, dtype=float))) ** 2
    h = np.asarray(altitude_m, dtype=float)
    surface = GAMMA_EQUATOR * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - ECCENTRICITY_SQUARED * s2)
    a = SEMI_MAJOR_AXIS
    return surface * (1.0 - 2.0 / a * (1.0 + FLATTENING + M_RATIO - 2.0 * FLATTENING * s2) * h + 3.0 * h**2 / a**2)

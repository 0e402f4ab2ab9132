"""NED ↔ geodetic (WGS-84) about a home point, through pymap3d (a maintained implementation).

Home defaults to PX4 SITL's: 47.397742° N, 8.545594° E, 488 m above mean sea level. Altitudes
here are MSL as GPS reports them; the geoid–ellipsoid separation is ignored (taken as 0), as
PX4's own SITL does, so "ellipsoid height" and "MSL" coincide in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True)
class Home:
    """The origin of the local NED frame."""

    latitude_deg: float = 47.397742
    longitude_deg: float = 8.545594
    altitude_m: float = 488.0  # MSL

    def __post_init__(self) -> None:
        if not (-90.0 <= self.latitude_deg <= 90.0 and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(
                f"home must be latitude in [-90, 90] and longitude in [-180, 180], got "
                f"{self.latitude_deg}, {self.longitude_deg}"
            )
        if not np.isfinite(self.altitude_m):
            raise ValueError(f"home altitude must be finite, got {self.altitude_m}")


def ned_to_geodetic(ned: np.ndarray, home: Home) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(latitude °, longitude °, altitude m MSL) of NED points (…, 3) relative to `home`."""
    ned = np.asarray(ned, dtype=float)
    lat, lon, alt = pymap3d.ned2geodetic(
        ned[..., 0], ned[..., 1], ned[..., 2], home.latitude_deg, home.longitude_deg, home.altitude_m
    )
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_to_ned(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray, home: Home) -> np.ndarray:
    """NED points (…, 3) of geodetic coordinates relative to `home`."""
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, home.latitude_deg, home.longitude_deg, home.altitude_m)
    return np.stack(np.broadcast_arrays(n, e, d), axis=-1).astype(float)

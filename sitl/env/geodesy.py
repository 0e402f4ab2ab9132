"""NED ↔ geodetic (WGS-84) about a home point.

Geodetic ↔ ECEF goes through PROJ (pyproj: EPSG:4979 ↔ EPSG:4978), a maintained implementation
that costs ~1.3 µs per point (pymap3d's iterative ECEF → geodetic costs ~70 µs, too slow for
ground truth at every 250 Hz step); ECEF ↔ NED is the exact rotation about home (precomputed).
`tests/test_env.py` checks both against pymap3d and an independent textbook computation.

Home defaults to PX4 SITL's: 47.397742° N, 8.545594° E, 488 m above mean sea level. Altitudes
here are MSL as GPS reports them; the geoid–ellipsoid separation is taken as 0, as PX4's own
SITL does, so "ellipsoid height" and "MSL" coincide in the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pyproj
from numpy.typing import ArrayLike


@lru_cache(maxsize=1)
def _to_ecef() -> pyproj.Transformer:
    return pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)


@lru_cache(maxsize=1)
def _to_geodetic() -> pyproj.Transformer:
    return pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)


@dataclass(frozen=True)
class Home:
    """The origin of the local NED frame."""

    latitude_deg: float = 47.397742
    longitude_deg: float = 8.545594
    altitude_m: float = 488.0  # MSL
    _ecef: np.ndarray = field(init=False, repr=False, compare=False)
    _ned_from_ecef: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (-90.0 <= self.latitude_deg <= 90.0 and -180.0 <= self.longitude_deg <= 180.0):
            raise ValueError(
                f"home must be latitude in [-90, 90] and longitude in [-180, 180], got "
                f"{self.latitude_deg}, {self.longitude_deg}"
            )
        if not np.isfinite(self.altitude_m):
            raise ValueError(f"home altitude must be finite, got {self.altitude_m}")
        x, y, z = _to_ecef().transform(self.longitude_deg, self.latitude_deg, self.altitude_m)
        phi, lam = np.radians(self.latitude_deg), np.radians(self.longitude_deg)
        sp, cp, sl, cl = np.sin(phi), np.cos(phi), np.sin(lam), np.cos(lam)
        # rows: north, east, down unit vectors in ECEF
        rotation = np.array([[-sp * cl, -sp * sl, cp], [-sl, cl, 0.0], [-cp * cl, -cp * sl, -sp]])
        object.__setattr__(self, "_ecef", np.array([x, y, z]))
        object.__setattr__(self, "_ned_from_ecef", rotation)


def ned_to_geodetic(ned: ArrayLike, home: Home) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(latitude °, longitude °, altitude m MSL) of NED points (…, 3) relative to `home`."""
    ned = np.asarray(ned, dtype=float)
    ecef = home._ecef + ned @ home._ned_from_ecef
    lon, lat, alt = _to_geodetic().transform(ecef[..., 0], ecef[..., 1], ecef[..., 2])
    return np.asarray(lat), np.asarray(lon), np.asarray(alt)


def geodetic_to_ned(lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike, home: Home) -> np.ndarray:
    """NED points (…, 3) of geodetic coordinates relative to `home`."""
    x, y, z = _to_ecef().transform(lon_deg, lat_deg, alt_m)
    ecef = np.stack(np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)), -1)
    return (ecef - home._ecef) @ home._ned_from_ecef.T

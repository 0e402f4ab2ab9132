"""Earth's magnetic field from the World Magnetic Model (NOAA/BGS WMM2025), through `pygeomag`.

No hand-typed field tables: the field is the WMM spherical-harmonic model (degree 12) evaluated
by `pygeomag` (a maintained pure-Python port of NOAA's reference code, WMM2025 coefficients
shipped). Its north/east/down components X, Y, Z are exactly NED, so no rotation is needed.

Cost. One pygeomag evaluation takes ≈ 64 µs (warm, measured on this kind of machine; the first
call ≈ 0.7 ms, loading the coefficients ≈ 3 ms) — too slow for every vehicle at 250 Hz. The
field is therefore evaluated at the centre of a coarse grid cell (1e-3° ≈ 111 m in latitude,
10 m in altitude) and cached per cell; the field's gradient at that scale is < 1 nT and
< 0.002° in declination, far below a magnetometer's noise. Evaluating at the cell *centre*
(never at the first point that happened to fall in the cell) keeps the result a pure function
of the position, so a run is bit-identical whatever order vehicles query it in.

Heights: WMM wants height above the WGS-84 ellipsoid; the simulator passes MSL altitude
(geoid separation ignored, as in `sitl.env.geodesy`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from pygeomag import GeoMag

NANOTESLA_PER_GAUSS = 1e5
LATITUDE_CELL_DEG = 1e-3
LONGITUDE_CELL_DEG = 1e-3
ALTITUDE_CELL_M = 10.0
CACHE_CELLS = 1 << 16

ArrayLike = np.ndarray | float


@functools.cache
def model_life_span() -> tuple[float, float]:
    """(first, last) decimal year of the shipped model's validity (WMM2025: 2025.0, 2030.0)."""
    start, end = GeoMag().life_span
    return float(start), float(end)


def check_date(decimal_year: float) -> float:
    """`decimal_year` as a float, or ValueError if outside the model's life span."""
    start, end = model_life_span()
    year = float(decimal_year)
    if not (math.isfinite(year) and start <= year <= end):
        raise ValueError(
            f"magnetic model date {decimal_year} is outside the life span of the World Magnetic Model "
            f"shipped with pygeomag ({start:g}–{end:g}); give a decimal year in that range"
        )
    return year


class MagneticField:
    """WMM field at a fixed date, cached on a coarse grid.

    `decimal_year` defaults to 2026.0 — a fixed date, never the wall clock, so a run does not
    change with the day it is run on. It must lie in the model's life span (WMM2025:
    2025.0–2030.0), else ValueError.
    """

    def __init__(self, decimal_year: float = 2026.0) -> None:
        self.decimal_year = check_date(decimal_year)
        self._model = GeoMag()
        self.model_name = self._model.model
        self._cell = functools.lru_cache(maxsize=CACHE_CELLS)(self._evaluate_cell)

    def _evaluate_cell(self, i_lat: int, i_lon: int, i_alt: int) -> tuple[float, float, float]:
        result = self._model.calculate(
            i_lat * LATITUDE_CELL_DEG, i_lon * LONGITUDE_CELL_DEG, i_alt * ALTITUDE_CELL_M / 1000.0, self.decimal_year
        )
        return (result.x / NANOTESLA_PER_GAUSS, result.y / NANOTESLA_PER_GAUSS, result.z / NANOTESLA_PER_GAUSS)

    @staticmethod
    def _cell_index(lat: float, lon: float, alt: float) -> tuple[int, int, int]:
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
            raise ValueError("magnetic field position must be finite")
        if abs(lat) > 90.0:
            raise ValueError(f"latitude must be in [-90, 90], got {lat}")
        wrapped = (lon + 180.0) % 360.0 - 180.0
        return round(lat / LATITUDE_CELL_DEG), round(wrapped / LONGITUDE_CELL_DEG), round(alt / ALTITUDE_CELL_M)

    @staticmethod
    def _cell_indices(lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
        """`_cell_index` of every point, (n, 3) int64: numpy's `%` and `round` are Python's
        (floored modulo, round half to even), so a batch's cells are the single points' cells (a
        test compares them). Two versions because one point through numpy costs ~80 µs against
        ~6 µs, once a sim second for a single vehicle's magnetometer."""
        if not (np.isfinite(lat).all() and np.isfinite(lon).all() and np.isfinite(alt).all()):
            raise ValueError("magnetic field position must be finite")
        if (np.abs(lat) > 90.0).any():
            raise ValueError(f"latitude must be in [-90, 90], got {lat[np.abs(lat) > 90.0][0]}")
        wrapped = (lon + 180.0) % 360.0 - 180.0
        columns = (lat / LATITUDE_CELL_DEG, wrapped / LONGITUDE_CELL_DEG, alt / ALTITUDE_CELL_M)
        return np.stack([np.round(c) for c in columns], axis=-1).astype(np.int64)

    def ned_gauss(self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike) -> np.ndarray:
        """Field (…, 3) in gauss (1 G = 1e5 nT), NED, at geodetic latitude/longitude (°) and
        altitude (m MSL); inputs broadcast together. WMM components X (north), Y (east), Z (down).
        A batch is looked up once per distinct cell (10,000 vehicles near home: a few cells)."""
        lat = np.asarray(lat_deg, dtype=float)
        lon = np.asarray(lon_deg, dtype=float)
        alt = np.asarray(alt_m, dtype=float)
        shape = np.broadcast_shapes(lat.shape, lon.shape, alt.shape)
        points = math.prod(shape)
        if points == 0:
            return np.zeros((*shape, 3))
        if points == 1:  # one point, whatever its shape: no array machinery
            point = self._cell(*self._cell_index(float(lat.flat[0]), float(lon.flat[0]), float(alt.flat[0])))
            return np.array(point).reshape((*shape, 3))
        flat = [np.broadcast_to(x, shape).ravel() for x in (lat, lon, alt)]
        index = self._cell_indices(*flat)
        # one int64 key a cell (latitude and longitude cells fit 18 and 19 bits, altitude ±2²⁵):
        # a 1-d unique is ~20× faster than unique rows
        low = index - [-90_000, -180_000, -(1 << 25)]
        keys = (low[:, 0] << 45) | (low[:, 1] << 26) | low[:, 2]
        if not (low[:, 2].min() >= 0 and low[:, 2].max() < 1 << 26):  # beyond ±335,000 km: rows, slower
            keys = index
        _, first, which = np.unique(keys, axis=0 if keys.ndim > 1 else None, return_index=True, return_inverse=True)
        fields = np.array([self._cell(*cell) for cell in index[first].tolist()], dtype=float).reshape(-1, 3)
        return fields[which.reshape(-1)].reshape((*shape, 3))

    def declination_inclination(
        self, lat_deg: ArrayLike, lon_deg: ArrayLike, alt_m: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """(declination °, east of true north positive; inclination °, down positive):
        D = atan2(Y, X), I = atan2(Z, √(X² + Y²))."""
        b = self.ned_gauss(lat_deg, lon_deg, alt_m)
        declination = np.degrees(np.arctan2(b[..., 1], b[..., 0]))
        inclination = np.degrees(np.arctan2(b[..., 2], np.hypot(b[..., 0], b[..., 1])))
        return declination, inclination

    def cache_info(self) -> functools._CacheInfo:
        """Hits, misses and size of the cell cache."""
        return self._cell.cache_info()

"""The environment: geodesy, ISA, gravity, WMM, wind (constant, gusts, Dryden turbulence)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal
from pygeomag import GeoMag

from sitl.config import ConfigError, Section
from sitl.env import (
    EnvironmentConfig,
    Gust,
    Home,
    MagneticField,
    Wind,
    WindConfig,
    atmosphere,
    geodetic_to_ned,
    ned_to_geodetic,
    standard_gravity,
    wgs84_gravity,
)
from sitl.env import wind as wind_module
from sitl.env.wind import (
    SHAPE_A,
    SHAPE_B,
    TURBULENCE_W20,
    DrydenTurbulence,
    dryden_parameters,
    dryden_psd,
    shaping_discrete,
    van_loan,
)
from sitl.sensors.base import Streams

HOME = Home()  # PX4's: 47.397742, 8.545594, 488 m

# ----------------------------------------------------------------------------- geodesy

A_WGS84 = 6_378_137.0
F_WGS84 = 1.0 / 298.257223563
E2_WGS84 = F_WGS84 * (2.0 - F_WGS84)


def textbook_ecef(lat_deg: float, lon_deg: float, h: float) -> np.ndarray:
    """Geodetic → ECEF on WGS-84 (e.g. Hofmann-Wellenhof, GNSS, eq. 5.7)."""
    phi, lam = np.radians(lat_deg), np.radians(lon_deg)
    n = A_WGS84 / np.sqrt(1.0 - E2_WGS84 * np.sin(phi) ** 2)
    r = (n + h) * np.cos(phi)
    return np.array([r * np.cos(lam), r * np.sin(lam), (n * (1 - E2_WGS84) + h) * np.sin(phi)])


def textbook_ned(lat_deg: float, lon_deg: float, h: float, home: Home) -> np.ndarray:
    """ECEF difference rotated into the home's local NED axes."""
    phi, lam = np.radians(home.latitude_deg), np.radians(home.longitude_deg)
    rotation = np.array(
        [
            [-np.sin(phi) * np.cos(lam), -np.sin(phi) * np.sin(lam), np.cos(phi)],
            [-np.sin(lam), np.cos(lam), 0.0],
            [-np.cos(phi) * np.cos(lam), -np.cos(phi) * np.sin(lam), -np.sin(phi)],
        ]
    )
    d = textbook_ecef(lat_deg, lon_deg, h) - textbook_ecef(home.latitude_deg, home.longitude_deg, home.altitude_m)
    return rotation @ d


def test_geodetic_round_trip_10_km_below_1_mm() -> None:
    bearings = np.radians(np.arange(0.0, 360.0, 15.0))
    ranges = np.array([1.0, 100.0, 1000.0, 5000.0, 10_000.0])
    downs = np.array([-1000.0, -100.0, 0.0, 100.0, 1000.0])
    b, r, d = np.meshgrid(bearings, ranges, downs, indexing="ij")
    ned = np.stack([r * np.cos(b), r * np.sin(b), d], axis=-1).reshape(-1, 3)
    lat, lon, alt = ned_to_geodetic(ned, HOME)
    back = geodetic_to_ned(lat, lon, alt, HOME)
    assert np.max(np.linalg.norm(back - ned, axis=1)) < 1e-3
    # and the geodetic points really are that far away (not an identity map)
    assert np.ptp(lat) > 0.15 and np.ptp(lon) > 0.2 and np.ptp(alt) > 1900


def test_geodetic_against_textbook_wgs84() -> None:
    ned = np.array([7000.0, -5000.0, -800.0])
    lat, lon, alt = ned_to_geodetic(ned, HOME)
    assert np.allclose(textbook_ned(float(lat), float(lon), float(alt), HOME), ned, atol=1e-6, rtol=0)
    # the other direction from an arbitrary geodetic point
    point = (47.45, 8.49, 1234.5)
    assert np.allclose(geodetic_to_ned(*point, HOME), textbook_ned(*point, HOME), atol=1e-6, rtol=0)


# ----------------------------------------------------------------------------- ISA


def test_isa_sea_level_and_tropopause() -> None:
    assert atmosphere.pressure(0.0) == pytest.approx(101_325.0, abs=1e-9)
    assert atmosphere.temperature(0.0) == pytest.approx(288.15, abs=1e-12)
    assert atmosphere.density(0.0) == pytest.approx(1.225, rel=1e-4)
    assert atmosphere.pressure(11_000.0) == pytest.approx(22_632.0, rel=1e-4)
    assert atmosphere.temperature(11_000.0) == pytest.approx(216.65, abs=1e-9)
    assert atmosphere.temperature(15_000.0) == pytest.approx(216.65, abs=1e-9)


def test_isa_at_home_altitude() -> None:
    # p = p0 (1 − L h / T0)^(g0 M / (R L)); at 488 m: 101325 · (1 − 0.0065·488/288.15)^5.25579 ≈ 95 598 Pa
    # (the often-quoted 95 461 Pa is the ISA table value at 500 m)
    expected = 101_325.0 * (1.0 - 0.0065 * 488.0 / 288.15) ** (9.80665 * 0.0289644 / (8.3144598 * 0.0065))
    assert expected == pytest.approx(95_598.4, abs=0.1)
    assert atmosphere.pressure(488.0) == pytest.approx(expected, rel=1e-12)
    assert atmosphere.pressure(500.0) == pytest.approx(95_461.0, abs=1.0)
    assert atmosphere.temperature(488.0) == pytest.approx(288.15 - 0.0065 * 488.0, abs=1e-12)


def test_isa_pressure_altitude_inverts() -> None:
    h = np.linspace(0.0, 15_000.0, 3001)
    assert np.max(np.abs(atmosphere.altitude_from_pressure(atmosphere.pressure(h)) - h)) < 1e-6


# ----------------------------------------------------------------------------- gravity


def test_gravity_known_values() -> None:
    assert standard_gravity() == 9.80665
    assert wgs84_gravity(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert wgs84_gravity(90.0, 0.0) == pytest.approx(9.8321849378, abs=1e-10)
    assert wgs84_gravity(-90.0, 0.0) == pytest.approx(9.8321849378, abs=1e-10)
    # the series form of Somigliana's formula (Moritz): γ = γe (1 + f* sin²φ − ¼ f4 sin²2φ),
    # f* = (γp − γe)/γe, f4 = −½ f² + 5/2 f m; its neglected terms are O(f³) ≈ 4e-8 relative
    ge, gp, f, m = 9.7803253359, 9.8321849378, 1 / 298.257223563, 0.00344978650684
    f_star, f4 = (gp - ge) / ge, -0.5 * f**2 + 2.5 * f * m
    for lat in (15.0, 45.0, 47.397742, 70.0):
        phi = np.radians(lat)
        series = ge * (1 + f_star * np.sin(phi) ** 2 - 0.25 * f4 * np.sin(2 * phi) ** 2)
        assert wgs84_gravity(lat, 0.0) == pytest.approx(series, abs=1e-6)
    # free-air gradient ≈ −0.3086 mGal/m = −3.086e-6 s⁻²
    gradient = (wgs84_gravity(45.0, 1000.0) - wgs84_gravity(45.0, 0.0)) / 1000.0
    assert gradient == pytest.approx(-3.086e-6, rel=2e-3)
    assert wgs84_gravity(np.array([0.0, 45.0]), np.array([[0.0], [100.0]])).shape == (2, 2)


# ----------------------------------------------------------------------------- WMM


def test_magnetic_field_at_px4_home() -> None:
    field = MagneticField(2026.0)
    b = field.ned_gauss(HOME.latitude_deg, HOME.longitude_deg, HOME.altitude_m)
    ref = GeoMag().calculate(HOME.latitude_deg, HOME.longitude_deg, HOME.altitude_m / 1000.0, 2026.0)
    # cached on a grid cell centre 28 m / 2 m away: well within 1 nT of the exact point
    assert np.allclose(b, np.array([ref.x, ref.y, ref.z]) / 1e5, atol=1e-5, rtol=0)
    declination, inclination = field.declination_inclination(HOME.latitude_deg, HOME.longitude_deg, HOME.altitude_m)
    assert declination == pytest.approx(ref.d, abs=0.01)
    assert inclination == pytest.approx(ref.i, abs=0.01)
    # sanity against WMM2025 at Zurich: D ≈ 3.55° E, I ≈ 63.5°, F ≈ 0.484 G
    assert 3.4 < declination < 3.7
    assert inclination == pytest.approx(63.5, abs=0.2)
    assert np.linalg.norm(b) == pytest.approx(0.484, abs=0.002)


def test_magnetic_field_grid_point_exact_and_batched() -> None:
    field = MagneticField()
    lat, lon, alt = 47.398, 8.546, 490.0  # a cell centre: the exact pygeomag value
    ref = GeoMag().calculate(lat, lon, alt / 1000.0, 2026.0)
    assert np.array_equal(field.ned_gauss(lat, lon, alt), np.array([ref.x, ref.y, ref.z]) / 1e5)
    d, i = field.declination_inclination(lat, lon, alt)
    assert d == pytest.approx(ref.d, abs=1e-9) and i == pytest.approx(ref.i, abs=1e-9)
    batch = field.ned_gauss(np.array([lat, -33.9, 64.1]), np.array([lon, 151.2, -21.9]), np.array([alt, 0.0, 50.0]))
    assert batch.shape == (3, 3)
    assert np.array_equal(batch[0], field.ned_gauss(lat, lon, alt))
    assert batch[1, 2] < 0 < batch[2, 2]  # southern hemisphere field points up
    assert field.cache_info().misses == 3


def test_magnetic_field_batch_is_each_point_alone() -> None:
    """A batch is looked up per distinct cell: each point still gets its own cell's field, at the
    rounding ties (half a cell, round half to even), across the antimeridian and at the poles."""
    field = MagneticField()
    rng = np.random.default_rng(11)
    half = [0.5e-3 * k for k in range(-3, 4)]  # ties of the 1e-3° grid
    lat = np.concatenate([47.0 + rng.uniform(-0.01, 0.01, 40), 47.0 + np.array(half), [90.0, -90.0, 0.0]])
    lon = np.concatenate([8.5 + rng.uniform(-0.01, 0.01, 40), 8.5 + np.array(half), [179.9996, -180.0, 180.0]])
    alt = np.concatenate([rng.uniform(-20, 600, 40), 5.0 * np.arange(-3, 4), [15.0, 25.0, 0.0]])
    batch = field.ned_gauss(lat, lon, alt)
    alone = MagneticField()
    for k in range(lat.size):
        assert np.array_equal(batch[k], alone.ned_gauss(float(lat[k]), float(lon[k]), float(alt[k]))), k
    assert field.cache_info().misses == alone.cache_info().misses  # each distinct cell evaluated once
    assert field.ned_gauss(lat.reshape(2, -1), lon.reshape(2, -1), alt.reshape(2, -1)).shape == (2, lat.size // 2, 3)
    assert field.ned_gauss(np.array([lat[0]]), lon[0], alt[0]).shape == (1, 3)
    assert field.ned_gauss(np.zeros(0), 0.0, 0.0).shape == (0, 3)
    # altitudes beyond the packed cell key (±335,000 km) take the row-wise lookup: the same cells
    far = field.ned_gauss(np.array([47.0, 47.0, -10.0]), np.array([8.5, 8.5, 20.0]), np.array([0.0, 4e8, -4e8]))
    assert np.array_equal(far[1], alone.ned_gauss(47.0, 8.5, 4e8))
    assert np.array_equal(far[2], alone.ned_gauss(-10.0, 20.0, -4e8))
    assert np.array_equal(far[0], alone.ned_gauss(47.0, 8.5, 0.0))


@pytest.mark.parametrize(
    ("lat", "lon", "alt", "match"),
    [(91.0, 0.0, 0.0, "latitude"), (0.0, float("nan"), 0.0, "finite"), (0.0, 0.0, float("inf"), "finite")],
)
def test_magnetic_field_rejects_bad_positions_alone_and_batched(lat: float, lon: float, alt: float, match: str) -> None:
    field = MagneticField()
    with pytest.raises(ValueError, match=match):
        field.ned_gauss(lat, lon, alt)
    with pytest.raises(ValueError, match=match):
        field.ned_gauss(np.array([47.0, lat]), np.array([8.5, lon]), np.array([400.0, alt]))


def test_magnetic_field_rejects_dates_outside_model() -> None:
    for year in (2024.5, 2030.5, float("nan")):
        with pytest.raises(ValueError, match="life span"):
            MagneticField(year)


# ----------------------------------------------------------------------------- wind: constant, gusts


def still(count: int = 1) -> tuple[np.ndarray, np.ndarray]:
    return np.tile([[0.0, 0.0, -30.0]], (count, 1)), np.zeros((count, 3))


def test_constant_wind_from_direction() -> None:
    cases = {0.0: (-5.0, 0.0), 90.0: (0.0, -5.0), 180.0: (5.0, 0.0), 225.0: (5 / np.sqrt(2), 5 / np.sqrt(2))}
    for direction, (n, e) in cases.items():
        section = Section({"speed": 5.0, "direction_deg": direction}, "test.toml", "wind")
        wind = Wind(WindConfig.from_section(section), Streams(0), 1)
        assert np.allclose(wind.sample(0, 0.004, *still()), [[n, e, 0.0]], atol=1e-12)
    wind = Wind(WindConfig(velocity=(1.0, 2.0, 0.5)), Streams(0, 3), 3)
    assert np.array_equal(wind.sample(123, 0.004, *still(3)), np.tile([1.0, 2.0, 0.5], (3, 1)))


@pytest.mark.parametrize(
    ("shape", "values"),
    [
        # t (s) → fraction of V_m; start 2 s, duration 1 s
        ("bump", {0.0: 0.0, 1.999999: 0.0, 2.0: 0.0, 2.25: 0.5, 2.5: 1.0, 2.75: 0.5, 3.0: 0.0, 3.5: 0.0}),
        ("ramp", {0.0: 0.0, 1.999999: 0.0, 2.25: 0.5 * (1 - np.cos(np.pi / 4)), 2.5: 0.5, 3.0: 1.0, 60.0: 1.0}),
    ],
)
def test_gust_shape_and_timing(shape: str, values: dict[float, float]) -> None:
    section = Section(
        {
            "velocity": [1.0, 0.0, 0.0],
            "gust": [{"start_s": 2.0, "duration_s": 1.0, "velocity": [0.0, 4.0, -2.0], "shape": shape}],
        },
        "test.toml",
        "wind",
    )
    wind = Wind(WindConfig.from_section(section), Streams(0), 1)
    for t, fraction in values.items():
        expected = np.array([1.0, 4.0 * fraction, -2.0 * fraction])
        assert np.allclose(wind.sample(round(t * 1e6), 0.004, *still())[0], expected, atol=1e-12, rtol=0), t
    bump = Gust(2.0, 1.0, (0.0, 4.0, 0.0))
    assert bump.factor(2_500_000) == 1.0 and bump.factor(1_999_999) == 0.0


def test_wind_config_errors() -> None:
    def parse(data: dict) -> WindConfig:
        return WindConfig.from_section(Section(data, "v.toml", "wind"))

    assert parse({}).velocity == (0.0, 0.0, 0.0) and parse({}).turbulence_w20 == 0.0
    assert parse({"turbulence": "moderate"}).turbulence_w20 == pytest.approx(30 * 0.514444, rel=1e-5)
    assert parse({"turbulence_w20": 3.0}).turbulence_w20 == 3.0
    for bad, key in [
        ({"speed": 3.0, "direction": 10.0}, "wind.direction"),  # misspelt: unknown key
        ({"speed": 3.0}, "wind.direction_deg"),  # missing
        ({"velocity": [1, 2, 3], "speed": 3.0}, "wind.velocity"),
        ({"turbulence": "extreme"}, "wind.turbulence"),
        ({"turbulence": "light", "turbulence_w20": 2.0}, "wind.turbulence_w20"),
        ({"gust": [{"start_s": 1.0, "duration_s": 0.0, "velocity": [1, 0, 0]}]}, "wind.gust[0].duration_s"),
        ({"gust": [{"start_s": 1.0, "duration_s": 1.0, "velocity": [1, 0, 0], "shap": "ramp"}]}, "wind.gust[0].shap"),
    ]:
        with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
            parse(bad)


def test_environment_config() -> None:
    config = EnvironmentConfig.from_section(Section({}, "v.toml", "environment"))
    assert config == EnvironmentConfig() and config.home == HOME and config.gravity == "standard"
    config = EnvironmentConfig.from_section(
        Section(
            {
                "home": {"latitude_deg": 0.0},
                "gravity": "wgs84",
                "date_decimal_year": 2027.5,
                "wind": {"velocity": [1, 0, 0]},
            },
            "v.toml",
            "environment",
        )
    )
    assert config.home.latitude_deg == 0.0 and config.home.longitude_deg == HOME.longitude_deg
    assert config.gravity_at(0.0, 0.0) == pytest.approx(9.7803253359)
    assert config.wind.velocity == (1.0, 0.0, 0.0) and config.date_decimal_year == 2027.5
    for bad, key in [
        ({"date_decimal_year": 2040.0}, "date_decimal_year"),
        ({"gravity": "moon"}, "gravity"),
        ({"home": {"lat": 3.0}}, "home.lat"),
        ({"windd": {}}, "windd"),
    ]:
        with pytest.raises(ConfigError, match=key):
            EnvironmentConfig.from_section(Section(bad, "v.toml", "environment"))


# ----------------------------------------------------------------------------- Dryden


def test_shaping_filter_closed_form_equals_van_loan() -> None:
    for x in np.logspace(-8, 0, 17):
        phi, q, chol = shaping_discrete(np.array(x))
        phi_ref, q_ref = van_loan(SHAPE_A, SHAPE_B, 1.0, x)
        assert np.allclose(phi, phi_ref, rtol=1e-12, atol=1e-15)
        assert np.allclose(q, q_ref, rtol=1e-12, atol=0), x  # elementwise: Q11 ~ x³/3 ≪ Q22 ~ x
        assert np.allclose(chol @ chol.T, q, rtol=1e-12, atol=0)
    # beyond x ~ 1 Van Loan's block exponential loses digits; check by quadrature instead
    for x in (3.0, 30.0):
        _, q, _ = shaping_discrete(np.array(x))

        def integrand(r: float, i: int, j: int) -> float:
            g = scipy.linalg.expm(SHAPE_A * r) @ SHAPE_B
            return float(g[i, 0] * g[j, 0])

        for i, j in ((0, 0), (0, 1), (1, 1)):
            assert q[i, j] == pytest.approx(scipy.integrate.quad(integrand, 0, x, args=(i, j))[0], rel=1e-9, abs=1e-15)
    # stationary law of the normalized states is I/4 and the output has unit variance
    p0 = scipy.linalg.solve_continuous_lyapunov(SHAPE_A, -SHAPE_B @ SHAPE_B.T)
    assert np.allclose(p0, np.eye(2) / 4, atol=1e-14)
    assert wind_module.SHAPE_C @ p0 @ wind_module.SHAPE_C == pytest.approx(1.0, abs=1e-14)


def test_dryden_parameters_low_altitude_model() -> None:
    w20 = TURBULENCE_W20["light"]
    assert w20 == pytest.approx(7.7167, abs=1e-4)  # 15 kt
    p = dryden_parameters(np.array([100 * 0.3048, 1.0, 5000.0]), w20)
    base = 0.177 + 0.000823 * 100.0
    assert p["sigma_w"][0] == pytest.approx(0.1 * w20)
    assert p["sigma_u"][0] == pytest.approx(0.1 * w20 / base**0.4)
    assert p["L_w"][0] == pytest.approx(100 * 0.3048)
    assert p["L_u"][0] == pytest.approx(100 / base**1.2 * 0.3048)
    assert p["L_w"][1] == pytest.approx(10 * 0.3048) and p["L_w"][2] == pytest.approx(1000 * 0.3048)  # clamped
    # at 1000 ft the model is isotropic: σ_u = σ_w, L_u = L_w (0.177 + 0.823 = 1)
    assert p["sigma_u"][2] == pytest.approx(p["sigma_w"][2]) and p["L_u"][2] == pytest.approx(p["L_w"][2])


AIRSPEED = 30.0  # m/s
HEIGHT = 50.0  # m
RATE = 100.0  # Hz


@pytest.fixture(scope="module")
def dryden_series() -> np.ndarray:
    """(steps, vehicles, 3) u, v, w at fixed V and h: 2^16 samples at 100 Hz for 64 vehicles."""
    vehicles, steps = 64, 2**16
    turbulence = DrydenTurbulence(TURBULENCE_W20["moderate"], Streams(2024, vehicles), vehicles)
    speed, height = np.full(vehicles, AIRSPEED), np.full(vehicles, HEIGHT)
    out = np.empty((steps, vehicles, 3))
    for k in range(steps):
        out[k] = turbulence.step(1.0 / RATE, speed, height)
    return out


def test_dryden_variance(dryden_series: np.ndarray) -> None:
    p = dryden_parameters(HEIGHT, TURBULENCE_W20["moderate"])
    for column, name in enumerate("uvw"):
        sigma = float(p[f"sigma_{name}"])
        assert np.var(dryden_series[:, :, column]) == pytest.approx(sigma**2, rel=0.05), name
        assert abs(np.mean(dryden_series[:, :, column])) < 0.05 * sigma, name


def test_dryden_psd_matches_analytic(dryden_series: np.ndarray) -> None:
    # Welch's default ("density", one-sided) P(f) integrates to the variance over [0, fs/2] Hz;
    # Φ(ω) integrates to σ² over [0, ∞) rad/s. Φ(ω) dω = Φ(2πf) 2π df, so P(f) = 2π Φ(2πf).
    f, psd = scipy.signal.welch(dryden_series, fs=RATE, nperseg=8192, axis=0)
    psd = psd.mean(axis=1)  # average over vehicles
    p = dryden_parameters(HEIGHT, TURBULENCE_W20["moderate"])
    bands = [(0.02, 0.05), (0.05, 0.2), (0.2, 1.0), (1.0, 5.0)]  # corners: u 0.024 Hz, w 0.095 Hz; Nyquist 50
    for column, name in enumerate("uvw"):
        analytic = (
            2 * np.pi * dryden_psd(name, 2 * np.pi * f, float(p[f"sigma_{name}"]), float(p[f"L_{name}"]), AIRSPEED)
        )
        for lo, hi in bands:
            band = (f >= lo) & (f < hi)
            ratio = float(np.mean(psd[band, column] / analytic[band]))
            assert ratio == pytest.approx(1.0, abs=0.15), (name, lo, hi, ratio)
    # the shapes differ (1st vs 2nd order): a u-shaped spectrum would fail the w check, and back
    ratio_uw = psd[(f > 1) & (f < 5), 0].mean() / psd[(f > 1) & (f < 5), 2].mean()
    assert ratio_uw == pytest.approx(
        dryden_psd("u", 2 * np.pi * 3, p["sigma_u"], p["L_u"], AIRSPEED)
        / dryden_psd("w", 2 * np.pi * 3, p["sigma_w"], p["L_w"], AIRSPEED),
        rel=0.2,
    )


def test_dryden_analytic_psd_integrates_to_variance() -> None:
    for name in "uw":
        total = scipy.integrate.quad(lambda w, n=name: dryden_psd(n, w, 2.0, 80.0, 12.0), 0, np.inf)[0]
        assert total == pytest.approx(4.0, rel=1e-8)


def turbulent_run(streams: Streams, count: int, steps: int = 300) -> np.ndarray:
    config = WindConfig(velocity=(3.0, 4.0, 0.0), turbulence_w20=TURBULENCE_W20["light"])
    wind = Wind(config, streams, count)
    position, velocity = np.tile([[0.0, 0.0, -20.0]], (count, 1)), np.tile([[5.0, 0.0, 0.0]], (count, 1))
    return np.stack([wind.sample(k * 4000, 0.004, position, velocity) for k in range(steps)])


def test_turbulence_seeded() -> None:
    a = turbulent_run(Streams(7, 2), 2)
    assert np.array_equal(a, turbulent_run(Streams(7, 2), 2))  # same seed: bit-identical
    assert not np.allclose(a, turbulent_run(Streams(8, 2), 2))  # different seed: different
    assert not np.allclose(a[:, 0], a[:, 1])  # vehicles of a batch are independent
    # vehicle i of a batch with per-vehicle seeds is exactly the single run with that seed
    batch = turbulent_run(Streams([11, 12, 13], 3), 3)
    assert np.array_equal(batch[:, 1:2], turbulent_run(Streams(12, 1), 1))
    # turbulence rides on the mean wind
    assert np.allclose(a.mean(axis=(0, 1))[:2], [3.0, 4.0], atol=1.5)


def test_turbulence_axes_follow_mean_wind() -> None:
    # u is along the mean wind's horizontal direction (here east, wind from the west): NED = (−v, u, w)
    streams = Streams(3)
    wind = Wind(WindConfig(velocity=(0.0, 6.0, 0.0), turbulence_w20=5.0), streams, 1)
    twin = DrydenTurbulence(5.0, Streams(3), 1)
    position, velocity = np.array([[0.0, 0.0, -40.0]]), np.array([[2.0, -1.0, 0.5]])
    for k in range(5):
        total = wind.sample(k * 10_000, 0.01, position, velocity)
        airspeed = np.linalg.norm(velocity - [0.0, 6.0, 0.0], axis=1)
        uvw = twin.step(0.01, airspeed, np.array([40.0]))[0]
        assert np.allclose(total[0], [-uvw[1], 6.0 + uvw[0], uvw[2]], atol=1e-12)


def test_turbulence_defined_on_the_ground_and_hovering() -> None:
    wind = Wind(WindConfig(turbulence_w20=TURBULENCE_W20["severe"]), Streams(1, 2), 2)
    position = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 5.0]])  # on the ground, and below it
    for k in range(100):
        out = wind.sample(k * 4000, 0.004, position, np.zeros((2, 3)))
        assert np.all(np.isfinite(out))
    with pytest.raises(ValueError):
        wind.sample(0, -0.004, position, np.zeros((2, 3)))


def test_geodesy_agrees_with_pymap3d() -> None:
    """PROJ-based conversions equal pymap3d's (an independent maintained implementation) to 0.1 mm."""
    import pymap3d

    from sitl.env.geodesy import Home, geodetic_to_ned, ned_to_geodetic

    home = Home()
    rng = np.random.default_rng(4)
    ned = rng.uniform([-10_000, -10_000, -1000], [10_000, 10_000, 200], size=(50, 3))
    lat, lon, alt = ned_to_geodetic(ned, home)
    lat2, lon2, alt2 = pymap3d.ned2geodetic(
        ned[:, 0], ned[:, 1], ned[:, 2], home.latitude_deg, home.longitude_deg, home.altitude_m
    )
    assert np.max(np.abs(lat - lat2)) * 111_000 < 1e-4
    assert np.max(np.abs(lon - lon2)) * 75_000 < 1e-4
    assert np.max(np.abs(alt - alt2)) < 1e-4
    back = geodetic_to_ned(lat2, lon2, alt2, home)
    assert np.max(np.abs(back - ned)) < 1e-4


def test_closed_form_ned_to_geodetic_matches_proj_within_100_km() -> None:
    """The compiled closed form (Heikkinen) the sensors use equals PROJ's ECEF → geodetic to < 1 mm
    anywhere within 100 km of home, from 500 m below to 10 km above it, at three homes."""
    import pyproj

    from sitl.env.geodesy import Home, ned_to_geodetic

    to_geodetic = pyproj.Transformer.from_crs("EPSG:4978", "EPSG:4979", always_xy=True)
    rng = np.random.default_rng(7)
    for home in (Home(), Home(-33.9, 151.2, 30.0), Home(78.2, 15.6, 10.0)):
        ned = rng.uniform(-100e3, 100e3, (5000, 3))
        ned[:, 2] = rng.uniform(-10e3, 500.0, 5000)
        lat, lon, alt = ned_to_geodetic(ned, home)
        ecef = home.ecef + ned @ home.ned_from_ecef
        ref_lon, ref_lat, ref_alt = to_geodetic.transform(ecef[:, 0], ecef[:, 1], ecef[:, 2])
        radius = 6.371e6
        assert np.max(np.abs(np.radians(lat - ref_lat))) * radius < 1e-3
        assert np.max(np.abs(np.radians(lon - ref_lon)) * np.cos(np.radians(ref_lat))) * radius < 1e-3
        assert np.max(np.abs(alt - ref_alt)) < 1e-3


def test_gamma_p3_matches_scipy() -> None:
    """The compiled P(3, y) of the Dryden kernel equals scipy's gammainc(3, y) (the reference)
    to 1e-13 relative, from the series' range (y ≪ 1, where 1 − e^{−y}(…) cancels) to y = 50."""
    import scipy.special

    from sitl.env.wind import gamma_p3

    for y in np.concatenate([np.geomspace(1e-9, 1.0, 400), np.linspace(1.0, 50.0, 400)]):
        reference = scipy.special.gammainc(3.0, y)
        assert abs(gamma_p3(float(y)) - reference) <= 1e-13 * reference, y

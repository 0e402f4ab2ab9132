"""GPS receiver: delayed, noisy, biased geodetic position and NED velocity, with fix events.

Model, per vehicle and axis (NED), at each sample time t (rate `rate_hz` of sim time):

    p_reported(t) = p_truth(t − delay) + k_dop · (w + b + d) + jump
    v_reported(t) = v_truth(t − delay) + k_dop · w_v

- **Delay line.** Every truth handed to `update` (every physics step) goes into a ring buffer keyed
  by sim time (one compiled push per step; the ring grows while the delay fills it); a sample at t
  reports the latest truth at or before t − delay. When the delay is a whole number of physics
  steps this is exactly truth(t − delay); otherwise the delay is rounded *up* to the next step
  boundary (the reported truth is never newer than t − delay). Until the sim has run for
  `delay_s`, the oldest truth seen is reported. `measured_at_us` says which truth time a sample
  carries.
- **Error as a sum of processes**, the structure found in the Allan variance of receiver
  positions (white + Gauss–Markov + slower terms: Niu et al., GPS Solutions 18, 2014,
  doi:10.1007/s10291-013-0324-x; a first-order Gauss–Markov of τ ≈ 1100 s as the standard model
  for the slow part: Beard & McLain, *Small Unmanned Aircraft*, 2012, §7.5):
  - w ~ N(0, σ_w²) white per fix (`noise_xy_m`, `noise_z_m`): what is left after the receiver's
    own filter — centimetres in consumer receivers, whose fix-to-fix change is far smaller than
    their absolute error;
  - b, the **multipath** term: first-order Gauss–Markov, stationary σ_b (`bias_xy_m`,
    `bias_z_m`), correlation time `bias_tau_s` (tens of seconds to minutes: reflections change
    as satellites move and the vehicle turns);
  - d, the **atmosphere/orbit** term: first-order Gauss–Markov, stationary σ_d (`drift_xy_m`,
    `drift_z_m`), correlation time `drift_tau_s` (hours: ionospheric and tropospheric delay,
    broadcast orbit and clock errors change with the sky, not with the flight).
  Each Gauss–Markov term is discretized exactly (`gauss_markov_coefficients`):

      x ← e^(−dt/τ) x + σ √(1 − e^(−2dt/τ)) N(0, 1)

  and starts from its stationary distribution (`bias_init = "stationary"`, a receiver that has
  been on) or at zero (`"zero"`, as Gazebo does: Var x_k = σ² (1 − e^(−2 t_k/τ))). Over a flight
  of T ≪ τ_d the slow term moves by only σ_d √(2T/τ_d): it is an offset of the whole flight, which
  PX4 takes in at its origin, while the multipath term is what an estimator that follows GNSS
  height (PX4's default) flies. Quantisation is the wire's: lat/lon 1e-7°, altitude mm, as a
  u-blox NAV-PVT message.
- **Presets** (`preset`, see `PRESETS`) set all the error figures for a receiver class; keys given
  next to a preset override it.
- **Accuracy figures.** eph_m = k_dop·√(σ_w,xy² + σ_b,xy² + σ_d,xy²) and epv_m likewise vertically:
  the honest 1-σ of the error produced, per horizontal axis and vertically, which is how PX4's EKF
  uses them (the position observation noise per axis: `gps_control.cpp`,
  `gnss_height_control.cpp`). PX4 wants eph ≤ 3 m, epv ≤ 5 m to use the receiver. HIL_GPS
  carries them in cm (PX4 reads `eph`/`epv` as cm although the MAVLink text says "HDOP × 100").
  Drift checks before arming (EKF2_REQ_HDRIFT 0.1 m/s on a 10 s low-pass of the position
  derivative at rest) see only the multipath and white terms: every preset passes them.
- **Satellites and DOP.** With n visible satellites, k_dop = √((n₀ − 3)/(n − 3)) where n₀ is the
  configured `satellites` (k_dop = 1 there); DOP grows as 1/√(n − 3) (4 satellites solve a 3D fix
  plus clock; each extra one adds redundancy). Both the errors and eph/epv scale with k_dop, so
  the reported accuracy stays honest. Below 4 satellites there is no fix.
- **Course** = atan2(v_e, v_n) in degrees [0, 360) from the reported velocity; NaN when the
  reported ground speed is below `course_min_speed_mps` (HIL_GPS `cog` = UINT16_MAX, "unknown").

Events (each takes a vehicle mask: a bool array (N,) or None for all vehicles; they act on the
next sample, not through the delay line, as a receiver's status does):
`lose_fix` / `restore_fix`, `set_satellites(n)`, `jump(offset_ned)` (adds a persistent offset,
like a multipath jump) / `clear_jump`. Without a fix: fix_type = GPS_FIX_TYPE_NO_FIX, satellites
as counted (0 after `lose_fix`), eph = epv = inf (UINT16_MAX on the wire), and lat/lon/alt,
velocity, speed and course hold the last values reported with a fix (a vehicle that never had
one reports the computed solution). Random draws happen at every sample whatever the events, so
an event never shifts later noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sitl.config import Section
from sitl.env.geodesy import ned_point_to_geodetic
from sitl.model.jit import njit
from sitl.sensors.base import NoiseBank, Sensor, Streams, Truth, gauss_markov_coefficients, preset_figures, vehicle_mask
from sitl.sensors.pcg64 import standard_normal

FIX_3D = mavlink.GPS_FIX_TYPE_3D_FIX
NO_FIX = mavlink.GPS_FIX_TYPE_NO_FIX
MIN_SATELLITES_3D = 4
UINT16_MAX = 65535
UINT8_MAX = 255
BIAS_INIT = ("stationary", "zero")


# Receiver classes: the error figures each sets (every other key keeps its default). The white
# terms are fix-to-fix noise after the receiver's own filter: 2 cm per
# horizontal axis and 3 cm vertical at 5 Hz in real PX4 flight logs, with a positive lag-1
# autocorrelation of the residual — the receivers smooth (`tools/gnss_log_stats.py`). The totals
# follow the data sheets' CEP (the median horizontal radius: σ per axis ≈ CEP / 1.18), vertical
# ≈ 1.7 × horizontal as VDOP/HDOP and the logs' epv/eph give. How the total splits between the
# multipath and atmosphere terms, and their time constants, are a judgment: no public log
# long enough to measure them was found (a flight log's ground segments last seconds), so they
# are set from the Allan-variance literature (module docstring) and stated here:
# - multipath, τ 1–2 min: what a receiver's fix does over a hover; largest for a single-band
#   receiver on a small antenna, much smaller dual-band;
# - atmosphere/orbit, τ hours: the ionosphere and troposphere change with the sky over hours;
#   a dual-band receiver removes the ionosphere's first-order delay.
PRESETS: dict[str, dict[str, float]] = {
    # as jMAVSim/Gazebo users know it: centimetre white noise and nothing slow
    "ideal": dict(
        noise_xy_m=0.01, noise_z_m=0.02, bias_xy_m=0.0, bias_z_m=0.0, bias_tau_s=60.0,
        drift_xy_m=0.0, drift_z_m=0.0, drift_tau_s=3600.0, velocity_noise_xy_mps=0.01, velocity_noise_z_mps=0.02,
    ),
    # u-blox M8N class (single band L1, GPS + GLONASS; NEO-M8 data sheet UBX-15031086: 2.5 m CEP,
    # 2.0 m with SBAS, 0.05 m/s): the receiver most PX4 airframes flew until ~2020
    "m8n": dict(
        noise_xy_m=0.02, noise_z_m=0.04, bias_xy_m=0.4, bias_z_m=0.6, bias_tau_s=120.0,
        drift_xy_m=1.5, drift_z_m=2.5, drift_tau_s=5400.0, velocity_noise_xy_mps=0.05, velocity_noise_z_mps=0.08,
    ),
    # u-blox M9N class (single band, four constellations, SBAS; 1.5 m CEP as recalled from the
    # NEO-M9N data sheet UBX-19014285)
    "m9n": dict(
        noise_xy_m=0.015, noise_z_m=0.03, bias_xy_m=0.2, bias_z_m=0.3, bias_tau_s=120.0,
        drift_xy_m=1.2, drift_z_m=2.0, drift_tau_s=10800.0, velocity_noise_xy_mps=0.04, velocity_noise_z_mps=0.06,
    ),
    # u-blox ZED-F9P class without corrections (dual band L1/L2, SBAS; 1.5 m CEP, 1.0 m with SBAS,
    # as recalled from UBX-17051259): today's Holybro/CubePilot kits; the default
    "f9p": dict(
        noise_xy_m=0.01, noise_z_m=0.02, bias_xy_m=0.06, bias_z_m=0.08, bias_tau_s=60.0,
        drift_xy_m=0.7, drift_z_m=1.0, drift_tau_s=21600.0, velocity_noise_xy_mps=0.03, velocity_noise_z_mps=0.05,
    ),
    # the same receiver with an RTK fixed solution: 1 cm + 1 ppm CEP; correlation 5–20 min
    # (GPS Solutions 2011, doi:10.1007/s10291-011-0213-0)
    "f9p-rtk": dict(
        noise_xy_m=0.004, noise_z_m=0.007, bias_xy_m=0.008, bias_z_m=0.012, bias_tau_s=600.0,
        drift_xy_m=0.0, drift_z_m=0.0, drift_tau_s=3600.0, velocity_noise_xy_mps=0.01, velocity_noise_z_mps=0.02,
    ),
}  # fmt: skip
DEFAULT_PRESET = "f9p"


@dataclass(frozen=True)
class Config:
    rate_hz: float = 10.0  # PX4 wants 5–10 Hz; 10 Hz as a u-blox M8/M9 set up by PX4
    delay_s: float = 0.12  # latency of the reported solution (Gazebo 0.12 s, jMAVSim 0.2 s)
    preset: str = DEFAULT_PRESET  # the receiver class the error figures below come from
    noise_xy_m: float = PRESETS[DEFAULT_PRESET]["noise_xy_m"]  # white position σ per fix, per horizontal axis
    noise_z_m: float = PRESETS[DEFAULT_PRESET]["noise_z_m"]  # white position σ per fix, vertical
    bias_xy_m: float = PRESETS[DEFAULT_PRESET]["bias_xy_m"]  # multipath Gauss–Markov, stationary σ per axis
    bias_z_m: float = PRESETS[DEFAULT_PRESET]["bias_z_m"]  # multipath Gauss–Markov, stationary σ vertical
    bias_tau_s: float = PRESETS[DEFAULT_PRESET]["bias_tau_s"]  # multipath correlation time
    drift_xy_m: float = PRESETS[DEFAULT_PRESET]["drift_xy_m"]  # atmosphere/orbit Gauss–Markov, σ per axis
    drift_z_m: float = PRESETS[DEFAULT_PRESET]["drift_z_m"]  # atmosphere/orbit Gauss–Markov, σ vertical
    drift_tau_s: float = PRESETS[DEFAULT_PRESET]["drift_tau_s"]  # atmosphere/orbit correlation time
    bias_init: str = "stationary"  # "stationary": terms start ~ N(0, σ²); "zero": at 0 (Gazebo)
    velocity_noise_xy_mps: float = PRESETS[DEFAULT_PRESET]["velocity_noise_xy_mps"]  # white, horizontal axes
    velocity_noise_z_mps: float = PRESETS[DEFAULT_PRESET]["velocity_noise_z_mps"]  # white, vertical
    satellites: int = 10  # satellites visible in normal conditions (PX4 wants ≥ 6)
    course_min_speed_mps: float = 0.1  # below this ground speed the course is unknown (NaN)

    def __post_init__(self) -> None:
        if not self.rate_hz > 0:
            raise ValueError(f"gps rate_hz must be > 0, got {self.rate_hz}")
        if not 0 <= self.delay_s <= 2.0:
            raise ValueError(f"gps delay_s must be in [0, 2] s, got {self.delay_s}")
        preset_figures("gps", PRESETS, self.preset)  # a known preset
        for name in ("bias_tau_s", "drift_tau_s"):
            if not getattr(self, name) > 0 or not np.isfinite(getattr(self, name)):
                raise ValueError(f"gps {name} must be finite and > 0, got {getattr(self, name)}")
        if self.bias_init not in BIAS_INIT:
            raise ValueError(f"gps bias_init must be one of {BIAS_INIT}, got {self.bias_init!r}")
        if not MIN_SATELLITES_3D <= self.satellites < UINT8_MAX:
            raise ValueError(f"gps satellites must be in [{MIN_SATELLITES_3D}, 254], got {self.satellites}")
        for name in (
            "noise_xy_m",
            "noise_z_m",
            "bias_xy_m",
            "bias_z_m",
            "drift_xy_m",
            "drift_z_m",
            "velocity_noise_xy_mps",
            "velocity_noise_z_mps",
            "course_min_speed_mps",
        ):
            if not getattr(self, name) >= 0:
                raise ValueError(f"gps {name} must be ≥ 0, got {getattr(self, name)}")

    @classmethod
    def from_preset(cls, preset: str, **fields: Any) -> Config:
        """A receiver of class `preset` (see `PRESETS`); `fields` override single figures."""
        return cls(preset=preset, **{**preset_figures("gps", PRESETS, preset), **fields})

    @classmethod
    def from_section(cls, s: Section) -> Config:
        preset = s.string("preset", DEFAULT_PRESET, choices=tuple(PRESETS))
        d = cls.from_preset(preset)
        config = cls(
            rate_hz=s.number("rate_hz", d.rate_hz, positive=True),
            delay_s=s.number("delay_s", d.delay_s, min=0.0, max=2.0),
            preset=preset,
            noise_xy_m=s.number("noise_xy_m", d.noise_xy_m, min=0.0),
            noise_z_m=s.number("noise_z_m", d.noise_z_m, min=0.0),
            bias_xy_m=s.number("bias_xy_m", d.bias_xy_m, min=0.0),
            bias_z_m=s.number("bias_z_m", d.bias_z_m, min=0.0),
            bias_tau_s=s.number("bias_tau_s", d.bias_tau_s, positive=True),
            drift_xy_m=s.number("drift_xy_m", d.drift_xy_m, min=0.0),
            drift_z_m=s.number("drift_z_m", d.drift_z_m, min=0.0),
            drift_tau_s=s.number("drift_tau_s", d.drift_tau_s, positive=True),
            bias_init=s.string("bias_init", d.bias_init, choices=BIAS_INIT),
            velocity_noise_xy_mps=s.number("velocity_noise_xy_mps", d.velocity_noise_xy_mps, min=0.0),
            velocity_noise_z_mps=s.number("velocity_noise_z_mps", d.velocity_noise_z_mps, min=0.0),
            satellites=s.integer("satellites", d.satellites, min=MIN_SATELLITES_3D, max=UINT8_MAX - 1),
            course_min_speed_mps=s.number("course_min_speed_mps", d.course_min_speed_mps, min=0.0),
        )
        s.finish()
        return config

    @property
    def eph_m(self) -> float:
        """Nominal 1-σ horizontal error per axis (at the configured satellite count)."""
        return float(np.sqrt(self.noise_xy_m**2 + self.bias_xy_m**2 + self.drift_xy_m**2))

    @property
    def epv_m(self) -> float:
        """Nominal 1-σ vertical error (at the configured satellite count)."""
        return float(np.sqrt(self.noise_z_m**2 + self.bias_z_m**2 + self.drift_z_m**2))


@dataclass(slots=True)
class Sample:
    """One GPS solution of N vehicles (SI; `to_mavlink_fields` converts to HIL_GPS units; treat
    as read-only). Not frozen, as the other sensors' samples: a frozen one cost 2 µs more to build."""

    time_us: int  # sim time the solution is output
    measured_at_us: int  # sim time of the truth it describes (time_us − delay, on a step)
    instance: int
    lat_deg: np.ndarray  # (N,)
    lon_deg: np.ndarray  # (N,)
    alt_msl_m: np.ndarray  # (N,)
    position_ned: np.ndarray  # (N, 3) the reported position in the local NED frame, m
    velocity_ned: np.ndarray  # (N, 3) m/s
    ground_speed: np.ndarray  # (N,) m/s, horizontal
    course_deg: np.ndarray  # (N,) [0, 360), NaN when unknown (slow)
    eph_m: np.ndarray  # (N,) 1-σ horizontal error per axis; inf without a fix
    epv_m: np.ndarray  # (N,) 1-σ vertical error; inf without a fix
    satellites: np.ndarray  # (N,) int
    fix_type: np.ndarray  # (N,) int, GPS_FIX_TYPE_*


class Gps(Sensor):
    """A GPS receiver on N vehicles; `update` every physics step, a `Sample` when due."""

    name = "gps"

    def __init__(
        self, config: Config, streams: Streams, count: int, instance: int = 0, step_us: int | None = None
    ) -> None:
        super().__init__(config, streams, count, instance)
        c = config
        self._delay_us = round(c.delay_s * 1e6)
        # truth arrives every `step_us` (a World's fixed step): the delay line then holds only the
        # truths a sample will report (see `_next_reported`); None = every truth, whatever its spacing
        self._step_us = step_us if step_us and self.schedule.period_us else None
        self._next_push_us = -(2**62)  # the first truth is always kept
        # before this sim time `update` has nothing to do (no sample due, no truth to keep) and
        # returns None: a caller stepping at 250 Hz may skip the call (`SensorSuite.update_others`)
        self.next_update_us = -(2**62)
        self._white_sigma = np.array([c.noise_xy_m, c.noise_xy_m, c.noise_z_m])
        # the solution's constants: satellites in view nominally, the course's speed floor, eph, epv
        self._nominal = (c.satellites, max(c.course_min_speed_mps, 1e-9), c.eph_m, c.epv_m)
        self._velocity_sigma = np.array([c.velocity_noise_xy_mps, c.velocity_noise_xy_mps, c.velocity_noise_z_mps])
        # the white position and velocity noise and the two Gauss–Markov terms' streams, drawn by
        # the sample kernel (`NoiseBank`: the bits of `Streams.normal`'s block draws)
        self._noise = NoiseBank(streams, [(self.name, instance, ch) for ch in CHANNELS], 3)
        self._bias = _Term(self, streams, "bias", np.array([c.bias_xy_m, c.bias_xy_m, c.bias_z_m]), c.bias_tau_s)
        self._drift = _Term(self, streams, "drift", np.array([c.drift_xy_m, c.drift_xy_m, c.drift_z_m]), c.drift_tau_s)
        self._times = np.zeros(64, dtype=np.int64)  # the delay line: truth times and (N, 6) rows
        self._rows = np.zeros((64, count, 6))
        self._ring = np.zeros(2, dtype=np.int64)  # oldest index, entries held
        self._last_sample_us: int | None = None
        self.last_sample: Sample | None = None  # the last solution reported
        # event state
        self._satellites = np.full(count, c.satellites, dtype=np.int64)
        self._lost = np.zeros(count, dtype=bool)
        self._jump = np.zeros((count, 3))
        # the values held while a vehicle has no fix: lat, lon, alt, N, E, D, vN, vE, vD, speed, course
        self._held = np.zeros((count, HELD_SIZE))
        self._has_held = False

    # ---- events -------------------------------------------------------------------------------

    def lose_fix(self, mask: np.ndarray | None = None) -> None:
        """No fix from the next sample on: NO_FIX, 0 satellites, position held."""
        self._lost |= vehicle_mask(mask, self.count)

    def restore_fix(self, mask: np.ndarray | None = None) -> None:
        """Undo `lose_fix` (the satellite count set by `set_satellites` applies again)."""
        self._lost &= ~vehicle_mask(mask, self.count)

    def set_satellites(self, n: int | np.ndarray, mask: np.ndarray | None = None) -> None:
        """Satellites in view: fewer ⇒ larger DOP, errors and eph/epv; below 4 ⇒ no fix."""
        m = vehicle_mask(mask, self.count)
        values = np.broadcast_to(np.asarray(n), (self.count,))
        if not np.issubdtype(values.dtype, np.integer) or np.any(values < 0) or np.any(values >= UINT8_MAX):
            raise ValueError(f"satellites must be integers in [0, 254], got {n!r}")
        self._satellites[m] = values[m]

    def jump(self, offset_ned: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Add a persistent NED position offset (m), (3,) or (N, 3), as a multipath jump does."""
        m = vehicle_mask(mask, self.count)
        offset = np.broadcast_to(np.asarray(offset_ned, dtype=float), (self.count, 3))
        if not np.all(np.isfinite(offset)):
            raise ValueError(f"a GPS jump must be finite, got {offset_ned!r}")
        self._jump[m] += offset[m]

    def clear_jump(self, mask: np.ndarray | None = None) -> None:
        self._jump[vehicle_mask(mask, self.count)] = 0.0

    @property
    def bias_ned(self) -> np.ndarray:
        """The multipath term's state (N, 3), m, before the DOP scaling."""
        return self._bias.value

    @property
    def drift_ned(self) -> np.ndarray:
        """The atmosphere/orbit term's state (N, 3), m, before the DOP scaling."""
        return self._drift.value

    @property
    def jump_ned(self) -> np.ndarray:
        return self._jump.copy()

    # ---- sampling -----------------------------------------------------------------------------

    def _grow(self) -> None:
        """Double the delay line, oldest entry first (once or twice per run, while it fills)."""
        head, held = int(self._ring[0]), int(self._ring[1])
        order = (head + np.arange(held)) % len(self._times)
        capacity = 2 * len(self._times)
        times, rows = np.zeros(capacity, dtype=np.int64), np.zeros((capacity, *self._rows.shape[1:]))
        times[:held], rows[:held] = self._times[order], self._rows[order]
        self._times, self._rows = times, rows
        self._ring[0] = 0

    def _next_reported(self, time_us: int) -> int:
        """The next truth after `time_us` that a sample will report (push it; skip those before).

        With truths `step_us` apart, the sample of due time T is taken at S(T), the first truth
        at or after T, and reports the latest truth at or before S(T) − delay: the truth at t
        exactly when S(T) = t + M, M = ⌈delay / step⌉·step, i.e. when a due time falls in
        (t + M − step, t + M]. Those windows tile the time line, so the next truth reported
        after t is the one whose window holds the first due time after t + M (due times are
        next_us + k·period, a whole number of µs). Pushing only those truths, the first and the
        one at each due time (which trims the line for its own read) keeps every entry a sample
        reads: the samples are those of a line fed every step, for a comparison per step."""
        step = self._step_us
        if step is None:
            return time_us + 1
        period, due = self.schedule.period_us, self.schedule.next_us
        after = time_us - (-self._delay_us // step) * step  # t + M
        if due <= after:
            due += ((after - due) // period + 1) * period
        return time_us - (-(due - after) // step) * step  # t + ⌈(due − t − M) / step⌉·step

    def update(self, truth: Truth) -> Sample | None:
        time_us = truth.time_us
        if time_us < self.next_update_us:
            return None
        due = time_us >= self.schedule.next_us
        if due or time_us >= self._next_push_us:
            held = _push(
                self._times, self._rows, self._ring, time_us, truth.position, truth.velocity, time_us - self._delay_us
            )
            if held == len(self._times):
                self._grow()
            self._next_push_us = self._next_reported(time_us)
        sample = self._solution(truth) if due and self.schedule.due(time_us) else None
        self.next_update_us = min(self.schedule.next_us, self._next_push_us)
        return sample

    def _solution(self, truth: Truth) -> Sample:
        """The sample due now, from the delay line's oldest truth (`_sample`)."""
        dt = 0.0 if self._last_sample_us is None else (truth.time_us - self._last_sample_us) * 1e-6
        self._last_sample_us = truth.time_us
        # the white noise is drawn at every sample, whatever the events (streams stay aligned); the
        # Gauss–Markov terms advance (a new array each: one kept from before stays as it was) when
        # time has passed since the last sample
        bias, drift = self._bias.value, self._drift.value
        advance = dt > 0
        if advance:
            self._bias.value, self._drift.value = np.empty_like(bias), np.empty_like(drift)
        bias_phi, bias_gain = self._bias.coefficients(dt)
        drift_phi, drift_gain = self._drift.coefficients(dt)
        oldest = int(self._ring[0])
        n = self.count
        empty = np.empty
        lat, lon, alt, speed, course, eph, epv = (empty(n), empty(n), empty(n), empty(n), empty(n), empty(n), empty(n))
        ned, vel = empty((n, 3)), empty((n, 3))
        satellites, fix_type = empty(n, dtype=np.int64), empty(n, dtype=np.int64)
        home = truth.home
        nominal, course_min_speed, eph_nominal, epv_nominal = self._nominal
        _sample(
            self._noise.rows, advance, bias, bias_phi, bias_gain, self._bias.value, drift, drift_phi, drift_gain,
            self._drift.value, self._rows[oldest], self._white_sigma, self._velocity_sigma, nominal, self._satellites,
            self._lost, self._jump, home.ecef, home.ned_from_ecef, course_min_speed, eph_nominal, epv_nominal,
            self._has_held, self._held, lat, lon, alt, ned, vel, speed, course, eph, epv, satellites, fix_type,
        )  # fmt: skip
        self._has_held = True
        sample = self.last_sample = Sample(
            time_us=truth.time_us,
            measured_at_us=int(self._times[oldest]),
            instance=self.instance,
            lat_deg=lat,
            lon_deg=lon,
            alt_msl_m=alt,
            position_ned=ned,
            velocity_ned=vel,
            ground_speed=speed,
            course_deg=course,
            eph_m=eph,
            epv_m=epv,
            satellites=satellites,
            fix_type=fix_type,
        )
        return sample


HELD_SIZE = 11

# the noise bank's channels, in this order: what `_sample` indexes
CHANNELS = ("position", "velocity", "bias", "drift")


class _Term:
    """One Gauss–Markov error term's state (N, 3), m: stationary σ per axis, correlation time τ
    (random-walk density σ √(2/τ)), started stationary (from its own `<channel>_init` stream) or
    at zero; `coefficients` gives (φ, gain) of `gauss_markov_coefficients` for a sample interval,
    recomputed only when the interval changes."""

    def __init__(self, gps: Gps, streams: Streams, channel: str, sigma: np.ndarray, tau_s: float) -> None:
        self.value = np.zeros((gps.count, 3))
        if gps.config.bias_init == "stationary":
            self.value = sigma * streams.normal(gps.name, gps.instance, f"{channel}_init", 3).draw()
        self.random_walk = sigma * np.sqrt(2.0 / tau_s)
        self.tau_s = float(tau_s)
        self._dt = -1.0
        self._phi, self._gain = 0.0, np.zeros(3)

    def coefficients(self, dt_s: float) -> tuple[float, np.ndarray]:
        if dt_s != self._dt and dt_s > 0:
            self._dt = dt_s
            self._phi, gain = gauss_markov_coefficients(self.random_walk, self.tau_s, dt_s)
            self._gain = np.ascontiguousarray(np.broadcast_to(gain, (3,)))
        return self._phi, self._gain


@njit
def _sample(
    noise, advance, bias, bias_phi, bias_gain, new_bias, drift, drift_phi, drift_gain, new_drift, delayed,
    white_sigma, velocity_sigma, nominal_satellites, satellites_in_view, lost, jump, home_ecef, ned_from_ecef,
    course_min_speed, eph_nominal, epv_nominal, has_held, held, lat, lon, alt, ned, vel, speed, course, eph, epv,
    satellites, fix_type,
):  # fmt: skip
    """One sample of N vehicles: the draws (white position and velocity noise from the bank's
    channels 0 and 1, three per vehicle; when `advance`, each Gauss–Markov term b ← φ b + gain w
    into its new array, w from channels 2 and 3), then `_solve`."""
    n = delayed.shape[0]
    white, velocity_noise = np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        for j in range(3):
            white[i, j] = standard_normal(noise[0, i])
        for j in range(3):
            velocity_noise[i, j] = standard_normal(noise[1, i])
    if advance:
        for i in range(n):
            for j in range(3):
                new_bias[i, j] = bias_phi * bias[i, j] + bias_gain[j] * standard_normal(noise[2, i])
            for j in range(3):
                new_drift[i, j] = drift_phi * drift[i, j] + drift_gain[j] * standard_normal(noise[3, i])
        bias, drift = new_bias, new_drift
    _solve(
        delayed, white, white_sigma, velocity_noise, velocity_sigma, bias, drift, nominal_satellites,
        satellites_in_view, lost, jump, home_ecef, ned_from_ecef, course_min_speed, eph_nominal, epv_nominal, has_held,
        held, lat, lon, alt, ned, vel, speed, course, eph, epv, satellites, fix_type,
    )  # fmt: skip


@njit
def _push(times, rows, ring, time_us, position, velocity, target_us):
    """Append one truth to the delay line, then drop the entries older than the one a sample at
    `target_us` reports (the latest at or before it); returns the entries held."""
    capacity = times.shape[0]
    head, count = ring[0], ring[1]
    k = (head + count) % capacity
    times[k] = time_us
    for i in range(position.shape[0]):
        for j in range(3):
            rows[k, i, j] = position[i, j]
            rows[k, i, 3 + j] = velocity[i, j]
    count += 1
    while count >= 2 and times[(head + 1) % capacity] <= target_us:
        head = (head + 1) % capacity
        count -= 1
    ring[0], ring[1] = head, count
    return count


@njit
def _solve(
    delayed, white, white_sigma, velocity_noise, velocity_sigma, bias, drift, nominal_satellites, satellites_in_view,
    lost, jump, home_ecef, ned_from_ecef, course_min_speed, eph_nominal, epv_nominal, has_held, held,
    lat, lon, alt, ned, vel, speed, course, eph, epv, satellites, fix_type,
):  # fmt: skip
    """The module docstring's solution for N vehicles; a vehicle without a fix repeats `held`."""
    for i in range(delayed.shape[0]):
        sats = 0 if lost[i] else satellites_in_view[i]
        fixed = sats >= MIN_SATELLITES_3D
        k_dop = np.sqrt((nominal_satellites - 3) / max(sats - 3, 1))
        for j in range(3):
            error = white[i, j] * white_sigma[j] + bias[i, j] + drift[i, j]
            ned[i, j] = delayed[i, j] + k_dop * error + jump[i, j]
            vel[i, j] = delayed[i, 3 + j] + k_dop * (velocity_noise[i, j] * velocity_sigma[j])
        lat[i], lon[i], alt[i] = ned_point_to_geodetic(ned[i, 0], ned[i, 1], ned[i, 2], home_ecef, ned_from_ecef)
        speed[i] = np.hypot(vel[i, 0], vel[i, 1])
        if speed[i] >= course_min_speed:
            course[i] = np.mod(np.degrees(np.arctan2(vel[i, 1], vel[i, 0])), 360.0)
        else:
            course[i] = np.nan
        eph[i] = k_dop * eph_nominal if fixed else np.inf
        epv[i] = k_dop * epv_nominal if fixed else np.inf
        satellites[i] = sats
        fix_type[i] = FIX_3D if fixed else NO_FIX
        if has_held and not fixed:  # no fix: the last values reported with one
            lat[i], lon[i], alt[i] = held[i, 0], held[i, 1], held[i, 2]
            for j in range(3):
                ned[i, j] = held[i, 3 + j]
                vel[i, j] = held[i, 6 + j]
            speed[i], course[i] = held[i, 9], held[i, 10]
        if fixed or not has_held:
            held[i, 0], held[i, 1], held[i, 2] = lat[i], lon[i], alt[i]
            for j in range(3):
                held[i, 3 + j] = ned[i, j]
                held[i, 6 + j] = vel[i, j]
            held[i, 9], held[i, 10] = speed[i], course[i]


# `wire_fields`' order: HIL_GPS's fields but `time_usec` and `id`, by their pymavlink names
WIRE_FIELDS = (
    "fix_type", "lat", "lon", "alt", "eph", "epv", "vel", "vn", "ve", "vd", "cog", "satellites_visible", "yaw",
)  # fmt: skip


@njit
def wire_fields(fix_type, lat, lon, alt, eph, epv, speed, velocity, course, satellites, i, out):
    """Vehicle i's HIL_GPS values in wire units (`WIRE_FIELDS`' order) into the int64 `out`, from
    a `Sample`'s arrays in that order: lat/lon degE7, alt mm MSL; eph/epv cm as PX4 reads them,
    vel cm/s (UINT16_MAX when unknown or past the type); vn/ve/vd cm/s saturated to INT16; cog
    cdeg in [0, 35999] (UINT16_MAX when unknown); satellites at most 254 (255 means unknown);
    yaw 0 (not available). Python's rounding (half to even), as pymavlink's callers use. False,
    nothing meaningful written, when lat/lon/alt or the velocity is not finite (no wire value
    says "unknown" for them). The link packs HIL_GPS from these (`sitl.link.hil`); pymavlink's
    field arithmetic is the reference in the tests."""
    if not (np.isfinite(lat[i]) and np.isfinite(lon[i]) and np.isfinite(alt[i])):
        return False
    for j in range(3):
        if not np.isfinite(velocity[i, j]):
            return False
    out[0] = fix_type[i]
    out[1], out[2], out[3] = round(lat[i] * 1e7), round(lon[i] * 1e7), round(alt[i] * 1e3)
    out[4], out[5], out[6] = _wire_uint16(eph[i], 100.0), _wire_uint16(epv[i], 100.0), _wire_uint16(speed[i], 100.0)
    for j in range(3):
        out[7 + j] = max(-32768, min(32767, round(velocity[i, j] * 100.0)))
    out[10] = UINT16_MAX if not np.isfinite(course[i]) else round(course[i] * 100.0) % 36000
    out[11] = min(satellites[i], UINT8_MAX - 1)
    out[12] = 0
    return True


@njit
def _wire_uint16(value, scale):
    """A non-negative reading in wire units, UINT16_MAX when unknown or not representable."""
    if not np.isfinite(value):
        return UINT16_MAX
    return min(round(value * scale), UINT16_MAX - 1)


def to_mavlink_fields(sample: Sample, i: int) -> dict[str, Any]:
    """HIL_GPS fields of vehicle i by pymavlink's names, as `wire_fields` gives them; a clear
    ValueError when its position or velocity is not finite (nothing can be sent for it)."""
    out = np.zeros(len(WIRE_FIELDS), dtype=np.int64)
    s = sample
    if not wire_fields(s.fix_type, s.lat_deg, s.lon_deg, s.alt_msl_m, s.eph_m, s.epv_m, s.ground_speed,
                       s.velocity_ned, s.course_deg, s.satellites, i, out):  # fmt: skip
        raise ValueError(
            f"GPS sample of vehicle {i} at t={s.time_us} µs has a non-finite (NaN or inf) position "
            f"({s.lat_deg[i]}, {s.lon_deg[i]}, {s.alt_msl_m[i]}) or velocity {s.velocity_ned[i].tolist()}: not sent"
        )
    fields = dict(zip(WIRE_FIELDS, out.tolist(), strict=True))
    fields["time_usec"] = int(s.time_us)
    fields["id"] = int(s.instance)
    return fields

"""Where RTL returns to: home, a rally (safe) point or a mission landing, by RTL_TYPE (PX4
`src/modules/navigator/rtl.cpp` `RTL::findRtlDestination`, `findClosestSafePoint`, `rtl_params.yaml`).

PX4's selection, for a multicopter (no VTOL approach rules), distances horizontal:

- home is the default; its distance is the first minimum unless RTL_TYPE is 1 (home deprioritised);
- a mission landing (if the engine has one) competes when RTL_TYPE is 1 or 3, or nothing else did;
- every rally point more than 10 m from home (`MAX_DIST_FROM_HOME_FOR_LAND_APPROACHES`; any
  distance for RTL_TYPE 5) replaces the choice when it is closer by more than 2 m
  (`MIN_DIST_THRESHOLD`);
- RTL_TYPE 5 considers neither home nor the mission landing; with no rally point it returns to
  where it is (PX4: "fallback to current position").

RTL_TYPE values and what they map to here:

- 0 (direct to the closest of home and rally points): as PX4;
- 1 (direct to the closest of mission landing and rally points, else home): as PX4;
- 2 (mission path to the mission landing, else reverse mission home; no rally points): home,
  direct — the stack has no mission-path return;
- 3 (direct to the closest of home, mission landing and rally points): as PX4;
- 4 (mission path, closest of landing or home; no rally points): home, direct (as 2);
- 5 (direct to the closest rally point only, else stay): as PX4;
- 6 (home if the battery's time estimate allows, else the closest rally point): as 0, which is
  PX4's rule without a remaining-time estimate — the stack makes none.

The answer is the destination (NED, the altitude the point's own) and which one it is; the RTL
part flies to it at its return altitude and lands there (`sitl.control.navigator.guide_rtl` with
the destination in place of home).
"""

from __future__ import annotations

import math

import numpy as np

from sitl.model.jit import njit

RALLY_MIN_DIST_FROM_HOME_M = 10.0  # rtl.cpp MAX_DIST_FROM_HOME_FOR_LAND_APPROACHES: nearer home, a point is ignored
MIN_DIST_THRESHOLD_M = 2.0  # rtl.cpp: a candidate must be this much closer to replace the choice
HOME, MISSION_LAND, HERE = -1, -2, -3  # `destinations`' index for what is not a rally point
RTL_TYPES = {
    0: "home or rally point",
    1: "mission landing or rally point, else home",
    2: "home (mission path returns not modelled)",
    3: "closest of home, mission landing, rally point",
    4: "home (mission path returns not modelled)",
    5: "rally point only",
    6: "home or rally point (no flight-time estimate)",
}


@njit
def _hypot_ne(a: np.ndarray, b: np.ndarray) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


@njit
def destinations(
    position: np.ndarray,
    home: np.ndarray,
    rally: np.ndarray,
    mission_land: np.ndarray,
    rtl_type: int,
    out: np.ndarray,
    index: np.ndarray,
) -> None:
    """The RTL destination of every row: `out[i]` NED and `index[i]` (`HOME`, `MISSION_LAND`,
    `HERE` or the rally point's row in `rally`). `position`, `home`, `mission_land` are (N, 3)
    (a mission landing row of NaN: none); `rally` is (M, 3), M ≥ 0, shared by the rows. A
    non-finite rally point is skipped, as PX4 skips an invalid one."""
    kind = rtl_type
    if kind == 2 or kind == 4:
        kind = -2  # home only: no rally points, no mission landing (see the module table)
    elif kind == 6:
        kind = 0
    for i in range(position.shape[0]):
        p = position[i]
        out[i, :] = home[i, :]
        index[i] = HOME
        best = math.inf
        if kind == -2:
            continue
        if kind != 5:
            if kind != 1:
                best = _hypot_ne(p, home[i])
            land = mission_land[i]
            has_land = math.isfinite(land[0]) and math.isfinite(land[1]) and math.isfinite(land[2])
            if has_land and (kind == 1 or kind == 3 or best == math.inf):
                d = _hypot_ne(p, land)
                if d + MIN_DIST_THRESHOLD_M < best:
                    best = d if kind != 0 else math.inf
                    out[i, :] = land
                    index[i] = MISSION_LAND
        for k in range(rally.shape[0]):
            r = rally[k]
            if not (math.isfinite(r[0]) and math.isfinite(r[1]) and math.isfinite(r[2])):
                continue
            if kind == 5 or _hypot_ne(home[i], r) > RALLY_MIN_DIST_FROM_HOME_M:
                d = _hypot_ne(p, r)
                if d + MIN_DIST_THRESHOLD_M < best:
                    best = d
                    out[i, :] = r
                    index[i] = k
        if kind == 5 and index[i] < 0:
            out[i, :] = p
            index[i] = HERE


def destination(
    position: np.ndarray,
    home: np.ndarray,
    rally: np.ndarray,
    rtl_type: int,
    mission_land: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """One vehicle's RTL destination (NED) and its index (see `destinations`)."""
    out = np.zeros((1, 3))
    index = np.zeros(1, np.int64)
    land = np.full((1, 3), np.nan) if mission_land is None else np.asarray(mission_land, float).reshape(1, 3)
    destinations(
        np.asarray(position, float).reshape(1, 3),
        np.asarray(home, float).reshape(1, 3),
        np.asarray(rally, float).reshape(-1, 3),
        land,
        int(rtl_type),
        out,
        index,
    )
    return out[0], int(index[0])

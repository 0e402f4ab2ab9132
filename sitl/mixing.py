"""Rotor geometry and the actuator ↔ rotor map, read from `mixers/*.toml`.

A mixer file lists rotors as PX4's geometry files do (`[info]`, `[rotor_default]`,
`[[rotors]]` with name, position, direction CW/CCW, axis), plus the actuator channel that
drives each rotor. The same data gives, in both directions:

- the simulator's map from actuator channels to rotors (`RotorGeometry.channel`);
- the effectiveness matrix B (wrench per unit rotor thrust) and its pseudo-inverse, the
  allocation a controller or test harness uses to turn a thrust/torque demand into actuators;
- PX4's `CA_ROTORi_*` parameters, so autopilot and simulator describe one vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.config import ConfigError, Section
from sitl.resources import load_named


@dataclass(frozen=True)
class RotorGeometry:
    """One rotor: where it is, which way it pushes and spins, and which channel drives it."""

    name: str
    position: np.ndarray  # m, FRD, from the centre of mass
    axis: np.ndarray  # unit thrust direction, FRD ([0, 0, −1] pushes up)
    spin: int  # +1 CCW (right-handed about the thrust axis), −1 CW, seen from above
    channel: int  # actuator channel index (PX4 motor i+1 = controls[i])


@dataclass(frozen=True)
class Mixer:
    """A rotor layout with positions in metres."""

    name: str
    description: str
    rotors: tuple[RotorGeometry, ...]
    source: str

    @property
    def rotor_count(self) -> int:
        return len(self.rotors)

    @property
    def channel_count(self) -> int:
        return max(r.channel for r in self.rotors) + 1

    def effectiveness(self, moment_constant: float) -> np.ndarray:
        """B (6×R): body force and moment (FRD) per newton of each rotor's thrust.

        Column i = [a_i; r_i × a_i − s_i c_m a_i], c_m = k_m/k_f (m): the thrust's moment arm
        and the drag torque that opposes the spin.
        """
        columns = []
        for r in self.rotors:
            moment = np.cross(r.position, r.axis) - r.spin * moment_constant * r.axis
            columns.append(np.concatenate([r.axis, moment]))
        return np.array(columns).T

    def allocation(self, moment_constant: float) -> np.ndarray:
        """Pseudo-inverse of B (R×6): per-rotor thrusts for a demanded body wrench."""
        return np.linalg.pinv(self.effectiveness(moment_constant))

    def px4_params(self, moment_constant: float) -> dict[str, float | int]:
        """PX4 control-allocation parameters describing the same rotors, motor i = channel i."""
        params: dict[str, float | int] = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": self.rotor_count}
        for r in sorted(self.rotors, key=lambda r: r.channel):
            i = r.channel
            params[f"CA_ROTOR{i}_PX"] = round(float(r.position[0]), 6)
            params[f"CA_ROTOR{i}_PY"] = round(float(r.position[1]), 6)
            params[f"CA_ROTOR{i}_PZ"] = round(float(r.position[2]), 6)
            params[f"CA_ROTOR{i}_KM"] = round(float(r.spin * moment_constant), 6)
            if not np.allclose(r.axis, [0.0, 0.0, -1.0]):
                params[f"CA_ROTOR{i}_AX"] = round(float(r.axis[0]), 6)
                params[f"CA_ROTOR{i}_AY"] = round(float(r.axis[1]), 6)
                params[f"CA_ROTOR{i}_AZ"] = round(float(r.axis[2]), 6)
        return params


_DIRECTIONS = {"CCW": 1, "CW": -1}


def load_mixer(spec: str | dict[str, Any], *, arm_length: float | None = None, source: str = "") -> Mixer:
    """A mixer by name (`quad_x`), by path, or from an inline table.

    Positions in units of `arm` (the PX4 geometry files' unit-arm layouts) are scaled by the
    vehicle's `arm_length`; positions in `m` are used as they are.
    """
    if isinstance(spec, str):
        data, source = load_named("mixers", spec)
    else:
        data, source = spec, source or "inline mixer"
    top = Section(data, source)
    info = top.table("info")
    name = info.string("name")
    description = info.string("description", "")
    units = info.string("position_units", "arm", choices=("arm", "m"))
    info.finish()
    if units == "arm":
        if arm_length is None:
            raise ConfigError(
                source,
                "info.position_units",
                "'m' here, or an arm_length in the vehicle file",
                "arm",
                detail="positions are in arm lengths but the vehicle gives no arm_length",
            )
        scale = arm_length
    else:
        scale = 1.0
    default = top.table("rotor_default", {})
    default_axis = default.vector("axis", 3, [0.0, 0.0, -1.0], unit=True)
    default_direction = default.string("direction", "CCW", choices=tuple(_DIRECTIONS))
    default.finish()
    rotors = []
    for index, item in enumerate(top.tables("rotors")):
        rotors.append(
            RotorGeometry(
                name=item.string("name", f"rotor{index}"),
                position=item.vector("position", 3) * scale,
                axis=item.vector("axis", 3, default_axis.tolist(), unit=True),
                spin=_DIRECTIONS[item.string("direction", default_direction, choices=tuple(_DIRECTIONS))],
                channel=item.integer("channel", index, min=0, max=15),
            )
        )
        item.finish()
    top.finish()
    channels = [r.channel for r in rotors]
    if len(set(channels)) != len(channels):
        raise ConfigError(source, "rotors[].channel", "each channel to drive one rotor", channels)
    return Mixer(name=name, description=description, rotors=tuple(rotors), source=source)

"""Where each named state field lives in the row the integrator advances.

The public `State` exposes these as named views; only the compiled core indexes rows directly,
and it does so through these constants, never through bare numbers.
"""

from __future__ import annotations

POSITION = 0  # NED position, m (3)
VELOCITY = 3  # NED velocity, m/s (3)
ATTITUDE = 6  # quaternion w, x, y, z, body FRD → NED (4)
BODY_RATE = 10  # FRD body rates p, q, r, rad/s (3)
ROTOR_SPEED = 13  # rotor speeds, rad/s (R), then the battery's state of charge (1)
RIGID = ROTOR_SPEED  # the rigid-body part held by ground contact: rows [0, RIGID)


def row_size(rotor_count: int) -> int:
    """Length of one vehicle's state row: rigid body, rotors, state of charge."""
    return ROTOR_SPEED + rotor_count + 1


def charge_index(rotor_count: int) -> int:
    """Row index of the battery's state of charge (0…1)."""
    return ROTOR_SPEED + rotor_count

"""Ground-station MAVLink micro-services of the standalone vehicle (checklist: mavlink-vehicle-checklist.md)."""

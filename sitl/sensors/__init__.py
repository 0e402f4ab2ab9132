"""Sensors: pure functions of ground truth and seeded random streams (`sitl.sensors.suite`)."""

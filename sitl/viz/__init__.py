"""Rerun for every flight: live (`spawn`, `serve`, `connect`) or recorded (`save`), one layout.

    from sitl.viz import FlightRecorder, Recording

    with Recording(["save:flight.rrd", "spawn"]) as recording:
        FlightRecorder(world, recording)          # observes world.step from now on
        ...                                       # fly; recorder.event("motor 2 lost", "error")

`sitl run --rerun SINK` does the same for the demo flight and for PX4/harness fleets;
`sitl view FILE.rrd` opens a recording. Modules: `recorder` (what is logged, batching),
`sinks` (the SINK syntax, binding, clean closing), `blueprint` (the default layout),
`columns` (fast `send_columns` columns), `readback` (an .rrd back into numpy, for tests),
`bench` (the recorder's cost per step), `importers` (`sitl import-log`), `screenshot` (a
headless viewer that renders a recording to PNG, for checks and the README). Names below are
imported on first use, so `import sitl.viz.<module>` stays as light as that module.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_EXPORTS = {
    "EventLogHandler": "sitl.viz.recorder",
    "FlightRecorder": "sitl.viz.recorder",
    "record_fleet": "sitl.viz.recorder",
    "Recording": "sitl.viz.sinks",
    "SinkSpec": "sitl.viz.sinks",
    "parse_sink": "sitl.viz.sinks",
    "default_blueprint": "sitl.viz.blueprint",
    "read_rrd": "sitl.viz.readback",
    "HeadlessViewer": "sitl.viz.screenshot",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'sitl.viz' has no attribute {name!r}")

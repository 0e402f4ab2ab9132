"""The built-in flight stack: estimator, cascaded controller, modes, for the standalone vehicle.

`FlightStack` (sitl.control.stack) implements `sitl.control.interface.Autopilot`; estimators are
made by `make_estimator` (sitl.control.estimator). Both are imported lazily, so importing the
contract (`sitl.control.interface`) stays cheap for the link.
"""

from __future__ import annotations

from typing import Any

__all__ = ["FlightStack", "make_estimator"]


def __getattr__(name: str) -> Any:
    if name == "FlightStack":
        from sitl.control.stack import FlightStack

        return FlightStack
    if name == "make_estimator":
        from sitl.control.estimator import make_estimator

        return make_estimator
    raise AttributeError(f"module 'sitl.control' has no attribute {name!r}")

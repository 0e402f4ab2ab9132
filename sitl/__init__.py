"""mavsitl: a software-in-the-loop MAVLink vehicle emulator for multicopters.

The public API:

    import sitl
    vehicle = sitl.load_vehicle("iris", {"body.mass": 1.6})   # name, path or dict + overrides
    sim = sitl.Simulation(vehicle, count=1, dt_us=4000)
    sim.reset(position=[0, 0, -10], rotor_speed=vehicle.hover_speeds())
    sim.step(actuators=vehicle.hover_commands())               # or rotor_speeds=[...]
    sim.state.position, sim.state.attitude, sim.outputs.specific_force
"""

from sitl.config import ConfigError
from sitl.mixing import Mixer, RotorGeometry, load_mixer
from sitl.model import ModelParams, Outputs, State, StateError, step
from sitl.model.state import euler_to_quaternion, quaternion_to_euler, quaternion_to_matrix
from sitl.simulation import CommandError, Simulation
from sitl.vehicle import Vehicle, load_vehicle

__version__ = "0.1.0"

__all__ = [
    "CommandError",
    "ConfigError",
    "Mixer",
    "ModelParams",
    "Outputs",
    "RotorGeometry",
    "Simulation",
    "State",
    "StateError",
    "Vehicle",
    "euler_to_quaternion",
    "load_mixer",
    "load_vehicle",
    "quaternion_to_euler",
    "quaternion_to_matrix",
    "step",
]

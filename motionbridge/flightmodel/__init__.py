"""Flight model: JSBSim flying the DA42 (``aircraft/DA42``), trim, pilot inputs -> AircraftMotion.

Public API: :class:`FlightModel`, :class:`AircraftMotion`, :class:`PilotCommand` and the inputs
(:class:`ScriptedInput`, :class:`JoystickInput`, :class:`KeyboardInput`, :class:`VirtualStick`,
:class:`InputRecorder`), the errors (:class:`FlightModelError`, :class:`TrimError`,
:class:`ScriptError`) and the parameters (:func:`flightmodel_params`). See docs/flightmodel.md.
"""

from motionbridge.flightmodel.errors import AircraftNotFoundError, FlightModelError, ScriptError, TrimError
from motionbridge.flightmodel.model import FlightModel, find_aircraft, project_aircraft_dir
from motionbridge.flightmodel.motion import AircraftMotion, ControlPositions, jsbsim_controls
from motionbridge.flightmodel.params import (
    AirStart, FlightModelParams, JoystickParams, KeyboardParams, PilotInputParams, RunwayStart,
    flightmodel_params, pilot_input_params,
)
from motionbridge.flightmodel.pilot_input import (
    InputRecorder, KeyboardInput, PilotCommand, PilotInput, RecordingInput, ScriptedInput, VirtualStick,
)
from motionbridge.flightmodel.joystick import JoystickInput

__all__ = [
    "AirStart", "AircraftMotion", "AircraftNotFoundError", "ControlPositions", "FlightModel",
    "FlightModelError", "FlightModelParams", "InputRecorder", "JoystickInput", "JoystickParams",
    "KeyboardInput", "KeyboardParams", "PilotCommand", "PilotInput", "PilotInputParams",
    "RecordingInput", "RunwayStart", "ScriptError", "ScriptedInput", "TrimError", "VirtualStick",
    "find_aircraft", "flightmodel_params", "jsbsim_controls", "pilot_input_params", "project_aircraft_dir",
]

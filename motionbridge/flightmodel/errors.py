"""Errors of the flight model: one family the runtime can catch and act on (controlled descent)."""

from __future__ import annotations

from motionbridge.errors import UserError


class FlightModelError(RuntimeError):
    """The flight model cannot go on: load error, JSBSim exception, NaN/inf output or divergence.

    ``reason`` is a short machine-readable tag (``"load"``, ``"jsbsim"``, ``"non_finite"``,
    ``"divergence"``, ``"crash"``, ``"trim"``), ``t_s`` the simulated time since the trimmed start when it
    happened (None before the start).
    """

    def __init__(self, message: str, reason: str, t_s: float | None = None):
        super().__init__(message)
        self.reason = reason
        self.t_s = t_s


class AircraftNotFoundError(FlightModelError, UserError):
    """No aircraft of that name in the project's aircraft folder nor among JSBSim's own."""

    def __init__(self, message: str):
        FlightModelError.__init__(self, message, "load", None)


class TrimError(FlightModelError):
    """The model could not be brought to the requested steady state."""

    def __init__(self, message: str):
        super().__init__(message, "trim", None)


class ScriptError(UserError, ValueError):
    """A manoeuvre script (CSV) is malformed: the message names the file, the row and the column."""

"""Scripted manoeuvres by name, and a script that starts when motion is engaged.

:func:`resolve_script` finds a script file (a path, or the name of one shipped in
``motionbridge/scripts``); :class:`DelayedScript` plays a :class:`~.pilot_input.ScriptedInput` from a
time set later (``motionbridge run --script``, the fault scenarios, the closed-loop tests).
"""

from __future__ import annotations

from pathlib import Path

from motionbridge.errors import UserError
from motionbridge.flightmodel.pilot_input import PilotCommand, PilotInput, ScriptedInput


class DelayedScript(PilotInput):
    """A scripted manoeuvre whose time 0 is set later (when motion is engaged); before that, and
    after it ends, the trimmed controls."""

    def __init__(self, script: ScriptedInput, hold: PilotCommand):
        self.script = script
        self.hold = hold
        self.t0: float | None = None

    def start(self, t_s: float) -> None:
        if self.t0 is None:
            self.t0 = t_s

    def read(self, t_s: float) -> PilotCommand:
        if self.t0 is None or t_s < self.t0:
            return self.hold.restamped()
        return self.script.read(t_s - self.t0)


def resolve_script(name: str) -> Path:
    """The script file ``name`` (a path), else the shipped script of that name (``.csv`` optional)."""
    p = Path(name)
    if p.is_file():
        return p
    from importlib import resources

    shipped = resources.files("motionbridge") / "scripts" / (name if name.endswith(".csv") else name + ".csv")
    if shipped.is_file():
        return Path(str(shipped))
    raise UserError(f"script {name!r}: no such file and no shipped script of that name")


__all__ = ["DelayedScript", "resolve_script"]

"""The dashboard in its own process, so that its drawing never holds the control loop's GIL.

The loop's side: :meth:`DashboardProcess.publish` sends the newest snapshot over a
:class:`~motionbridge.io.channel.Channel` (no helper thread in the loop's process, never blocks: when the
dashboard is behind, the snapshot is dropped and counted) and :meth:`DashboardProcess.drain` takes the
operator's commands from another. The child process runs the
:class:`~motionbridge.dashboard.app.Dashboard` over its own :class:`SnapshotBox` and
:class:`CommandQueue` and moves snapshots and commands between them and the channels.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time

from motionbridge.errors import UserError
from motionbridge.io.channel import Channel
from motionbridge.snapshot import snapshot_to_wire


def _child(cfg, host, port, token, snapshots, commands_out, started, stop) -> None:
    # the parent's standard output is its own (``run --json`` and ``soak --json`` print one object there);
    # the server's banner and messages go to standard error
    sys.stdout = sys.stderr
    try:
        from motionbridge.dashboard.app import Dashboard
        from motionbridge.platform.geometry import geometry_from_config
        from motionbridge.snapshot import CommandQueue, SnapshotBox, snapshot_from_wire

        box, commands = SnapshotBox(), CommandQueue()
        dash = Dashboard(box, commands, geometry_from_config(cfg), host=host, port=port, operator_token=token)
        dash.start()
    except Exception as exc:  # reported to the parent as one line
        started.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    started.send(("ready", None))
    try:
        while not stop.is_set():
            wire = snapshots.wait(0.05)
            if wire is not None:
                newer = snapshots.newest()  # keep only the newest
                box.publish(snapshot_from_wire(newer if newer is not None else wire))
            for cmd in commands.drain():
                commands_out.send(cmd)  # dropped (counted by the channel) when the loop is behind
    finally:
        dash.stop()


class DashboardProcess:
    """A :class:`Dashboard` served from a child process (see the module docstring)."""

    def __init__(self, cfg, host: str = "127.0.0.1", port: int = 8080, operator_token: str | None = None):
        ctx = mp.get_context("spawn")
        self._snapshots = Channel("dashboard snapshots")
        self._commands = Channel("dashboard commands")
        self._started = Channel("dashboard start")
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_child, name="motionbridge-dashboard", daemon=True,
                                 args=(cfg, host, port, operator_token, self._snapshots, self._commands,
                                       self._started, self._stop))
        self.host, self.port = host, port

    @property
    def dropped(self) -> int:
        """Snapshots not sent because the dashboard was behind."""
        return self._snapshots.dropped + self._snapshots.too_big

    @property
    def pid(self) -> int | None:
        """The child's process id (None before :meth:`start`)."""
        return self._proc.pid

    def start(self, timeout_s: float = 60.0) -> None:
        self._proc.start()
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            msg = self._started.wait(0.1)
            if msg is not None:
                kind, value = msg
                if kind == "error":
                    raise UserError(f"dashboard: {value}")
                return
            if not self._proc.is_alive():
                raise UserError("dashboard: its process exited while starting")
        raise UserError(f"dashboard: not ready after {timeout_s:.0f} s")

    def publish(self, snap) -> None:
        """Send ``snap`` in its wire form (:func:`~motionbridge.snapshot.snapshot_to_wire`: a pickled
        snapshot's arrays would cost the loop's tick three times as much)."""
        self._snapshots.send(snapshot_to_wire(snap))

    def drain(self) -> list:
        return self._commands.drain()

    def stop(self) -> None:
        self._stop.set()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
        for ch in (self._snapshots, self._commands, self._started):
            ch.close()

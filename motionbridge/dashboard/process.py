"""The dashboard in its own process, so that its drawing never holds the control loop's GIL.

The loop's side: :meth:`DashboardProcess.publish` puts the newest snapshot into a small queue
(never blocks: when the dashboard is behind, the snapshot is dropped and counted) and
:meth:`DashboardProcess.drain` takes the operator's commands. The child process runs the
:class:`~motionbridge.dashboard.app.Dashboard` over its own :class:`SnapshotBox` and
:class:`CommandQueue` and moves snapshots and commands between them and the queues.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time

from motionbridge.errors import UserError


def _child(cfg, host, port, token, snap_q, cmd_q, ready, stop, error_q) -> None:
    try:
        from motionbridge.dashboard.app import Dashboard
        from motionbridge.platform.geometry import geometry_from_config
        from motionbridge.snapshot import CommandQueue, SnapshotBox

        box, commands = SnapshotBox(), CommandQueue()
        dash = Dashboard(box, commands, geometry_from_config(cfg), host=host, port=port, operator_token=token)
        dash.start()
    except Exception as exc:  # reported to the parent as one line
        error_q.put(f"{type(exc).__name__}: {exc}")
        return
    ready.set()
    try:
        while not stop.is_set():
            try:
                snap = snap_q.get(timeout=0.05)
                while True:  # keep only the newest
                    try:
                        snap = snap_q.get_nowait()
                    except queue.Empty:
                        break
                box.publish(snap)
            except queue.Empty:
                pass
            for cmd in commands.drain():
                try:
                    cmd_q.put_nowait(cmd)
                except queue.Full:
                    pass
    finally:
        dash.stop()


class DashboardProcess:
    """A :class:`Dashboard` served from a child process (see the module docstring)."""

    def __init__(self, cfg, host: str = "127.0.0.1", port: int = 8080, operator_token: str | None = None):
        ctx = mp.get_context("spawn")
        self._snap_q = ctx.Queue(maxsize=2)
        self._cmd_q = ctx.Queue(maxsize=256)
        self._error_q = ctx.Queue()
        self._ready = ctx.Event()
        self._stop = ctx.Event()
        self._proc = ctx.Process(target=_child, name="motionbridge-dashboard", daemon=True,
                                 args=(cfg, host, port, operator_token, self._snap_q, self._cmd_q, self._ready,
                                       self._stop, self._error_q))
        self.dropped = 0
        self.host, self.port = host, port

    @property
    def pid(self) -> int | None:
        """The child's process id (None before :meth:`start`)."""
        return self._proc.pid

    def start(self, timeout_s: float = 60.0) -> None:
        self._proc.start()
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self._ready.wait(0.1):
                return
            try:
                raise UserError(f"dashboard: {self._error_q.get_nowait()}")
            except queue.Empty:
                pass
            if not self._proc.is_alive():
                raise UserError("dashboard: its process exited while starting")
        raise UserError(f"dashboard: not ready after {timeout_s:.0f} s")

    def publish(self, snap) -> None:
        try:
            self._snap_q.put_nowait(snap)
        except queue.Full:
            self.dropped += 1

    def drain(self) -> list:
        out = []
        while True:
            try:
                out.append(self._cmd_q.get_nowait())
            except queue.Empty:
                return out

    def stop(self) -> None:
        self._stop.set()
        self._proc.join(5.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(2.0)
        for q in (self._snap_q, self._cmd_q, self._error_q):
            q.cancel_join_thread()
            q.close()

"""CAN buses through python-can: ``virtual`` (in-process), ``socketcan`` (hardware), ``remote`` (processes
over loopback), built from the ``[can]`` table (:class:`BusConfig`).

* ``virtual``: python-can's in-process bus; every bus opened on the same channel name in the same
  process sees the others' frames (not its own). The default, and the one the tests use.
* ``socketcan``: a Linux CAN interface (``can0``). The kernel owns the bit timing (python-can cannot
  set it without privileges), so :func:`open_bus` checks the link's bit rates and sample points
  against the configuration (``ip -details -json link show``) and, if they differ or the link is
  down, fails naming the ``ip link set ...`` command that configures it (:func:`socketcan_setup_command`).
* ``remote``: python-can-remote's websocket client (``channel`` = ``ws://127.0.0.1:PORT/``) to a
  ``python -m can_remote -i virtual -c NAME -H 127.0.0.1 -p PORT`` server: separate processes on one
  machine. Only loopback hosts are accepted (the server must be started with ``-H 127.0.0.1``; its
  default listens on every interface). :class:`RemoteServer` starts such a server as a subprocess.

python-can's ``udp_multicast`` interface is refused: its frames leave the machine.
"""

from __future__ import annotations

import ipaddress
import json
import queue
import shutil
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from typing import Any, Literal, Mapping
from urllib.parse import urlparse

from motionbridge.config import ConfigError, check_range, from_table, require, section

BusKind = Literal["virtual", "socketcan", "remote"]
BUS_KINDS: tuple[str, ...] = ("virtual", "socketcan", "remote")


class BusError(RuntimeError):
    """A bus cannot be opened or is configured differently from the configuration (one line)."""


@dataclass(frozen=True)
class BusConfig:
    """The ``[can]`` table: which bus, and its bit timing.

    ``kind``/``channel``: see the module docstring (virtual: any name; socketcan: an interface such as
    ``can0``; remote: a ``ws://127.0.0.1:PORT/`` URL). ``fd``: CAN FD (the message set needs it: its
    frames are longer than 8 bytes). ``bitrate``/``sample_point``: arbitration phase (nominal);
    ``data_bitrate``/``data_sample_point``: FD data phase (bit rate switch on). Sample points are
    fractions of the bit time (0.8 = 80 %, CiA 601-3's recommendation for 1 Mbit/s nominal; 0.75 for the
    5 Mbit/s data phase). ``f_clock_hz``: the CAN controller clock the bit timing is derived from (80 MHz,
    CiA 601-3). ``max_load_percent``: the bus-load limit ``motionbridge can-budget`` enforces.
    """

    kind: BusKind = "virtual"
    channel: str = "motionbridge"
    fd: bool = True
    bitrate: int = 1_000_000
    data_bitrate: int = 5_000_000
    sample_point: float = 0.8
    data_sample_point: float = 0.75
    f_clock_hz: int = 80_000_000
    max_load_percent: float = 70.0

    def __post_init__(self) -> None:
        require(self.kind in BUS_KINDS, f"kind must be one of {', '.join(BUS_KINDS)}, got {self.kind!r}"
                + (" (udp_multicast is refused: its frames leave the machine)" if self.kind == "udp_multicast" else ""))
        require(isinstance(self.channel, str) and self.channel.strip() != "", f"channel must be a non-empty string, got {self.channel!r}")
        check_range("bitrate", self.bitrate, 10_000, 1_000_000)
        check_range("data_bitrate", self.data_bitrate, self.bitrate, 12_000_000)
        check_range("sample_point", self.sample_point, 0.5, 0.95)
        check_range("data_sample_point", self.data_sample_point, 0.5, 0.95)
        check_range("f_clock_hz", self.f_clock_hz, 8_000_000, 160_000_000)
        check_range("max_load_percent", self.max_load_percent, 1.0, 100.0)
        require(self.fd, "fd must be true: the message set's frames are longer than 8 bytes (see docs/can.md)")
        if self.kind == "remote":
            check_remote_url(self.channel)
        self.bit_timing()  # raises ValueError if the controller clock cannot realise these rates

    def bit_timing(self):
        """python-can's ``BitTimingFd`` realising the bit rates and sample points at ``f_clock_hz``."""
        import can

        try:
            return can.BitTimingFd.from_sample_point(
                f_clock=self.f_clock_hz, nom_bitrate=self.bitrate, nom_sample_point=100.0 * self.sample_point,
                data_bitrate=self.data_bitrate, data_sample_point=100.0 * self.data_sample_point)
        except ValueError as exc:
            raise ValueError(f"bit timing: {self.bitrate} / {self.data_bitrate} bit/s at sample points "
                             f"{self.sample_point} / {self.data_sample_point} cannot be realised with a "
                             f"{self.f_clock_hz} Hz clock ({exc})") from None

    def with_bus(self, kind: str | None = None, channel: str | None = None) -> "BusConfig":
        """The same configuration on another bus (``--bus``/``--channel`` of the command line)."""
        from dataclasses import replace

        try:
            return replace(self, kind=kind or self.kind, channel=channel or self.channel)
        except ValueError as exc:
            raise ConfigError(f"can: {exc}") from None

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "BusConfig":
        table = {k: v for k, v in section(cfg, "can").items() if not isinstance(v, Mapping)}
        return from_table(cls, table, "can")


# ====================================================================== remote
_LOOPBACK_NAMES = ("localhost",)


def check_remote_url(url: str) -> tuple[str, int]:
    """(host, port) of a ``ws://HOST:PORT/`` URL whose host is a loopback address; ValueError otherwise."""
    u = urlparse(url if "://" in url else "ws://" + url)
    if u.scheme not in ("ws", "wss"):
        raise ValueError(f"remote channel must be a ws:// URL, got {url!r}")
    host = u.hostname or ""
    try:
        port = u.port
    except ValueError:
        port = None
    if port is None:
        raise ValueError(f"remote channel must name a port (ws://127.0.0.1:PORT/), got {url!r}")
    if host not in _LOOPBACK_NAMES:
        try:
            ok = ipaddress.ip_address(host).is_loopback
        except ValueError:
            ok = False
        if not ok:
            raise ValueError(f"remote channel must be on loopback (127.0.0.1, ::1, localhost), got host {host!r} in {url!r}")
    return host, port


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RemoteServer:
    """A python-can-remote server on 127.0.0.1 as a subprocess, serving an in-process virtual channel.

    ``with RemoteServer() as srv: open_bus("remote", srv.url, cfg)``. The server only listens on
    127.0.0.1. :meth:`close` terminates it (then kills it if it does not exit in 5 s).
    """

    def __init__(self, port: int | None = None, channel: str = "motionbridge", startup_timeout_s: float = 10.0,
                 fifo_priority: int | None = None):
        self.port = int(port) if port is not None else free_port()
        self.channel = channel
        self.url = f"ws://127.0.0.1:{self.port}/"
        # ``fifo_priority``: the relay and all its threads at SCHED_FIFO (chrt(1)); every frame of both sides
        # passes through it, so a relay starved by other work is a stale bus
        prefix = ["chrt", "-f", str(int(fifo_priority))] if fifo_priority is not None else []
        self.proc = subprocess.Popen(
            [*prefix, sys.executable, "-m", "can_remote", "-i", "virtual", "-c", channel, "-H", "127.0.0.1",
             "-p", str(self.port), "--fd"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + startup_timeout_s
        while True:
            if self.proc.poll() is not None:
                raise BusError(f"can_remote server exited at start-up (code {self.proc.returncode})")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    self.close()
                    raise BusError(f"can_remote server did not listen on 127.0.0.1:{self.port} "
                                   f"within {startup_timeout_s} s") from None
                time.sleep(0.05)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5.0)

    def __enter__(self) -> "RemoteServer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ====================================================================== socketcan
def socketcan_setup_command(cfg: BusConfig, channel: str | None = None) -> str:
    """The ``ip link`` command that gives a socketcan interface this configuration's bit timing."""
    ch = channel or cfg.channel
    return (f"ip link set {ch} down; ip link set {ch} up type can bitrate {cfg.bitrate} sample-point "
            f"{cfg.sample_point:g} dbitrate {cfg.data_bitrate} dsample-point {cfg.data_sample_point:g} fd on")


@dataclass(frozen=True)
class LinkTiming:
    """What the kernel reports of a CAN link (``ip -details -json link show``)."""

    up: bool
    fd: bool
    bitrate: int | None
    sample_point: float | None
    data_bitrate: int | None
    data_sample_point: float | None


def parse_ip_link_json(text: str) -> LinkTiming:
    """Parse ``ip -details -json link show DEV`` output into a :class:`LinkTiming`."""
    try:
        info = json.loads(text)[0]
    except (ValueError, IndexError, TypeError) as exc:
        raise BusError(f"cannot parse 'ip -details -json link show' output ({exc})") from None
    data = (info.get("linkinfo") or {}).get("info_data") or {}
    bt, dbt = data.get("bittiming") or {}, data.get("data_bittiming") or {}
    ctrl = data.get("ctrlmode") or []
    fsp = lambda v: None if v is None else float(v)  # noqa: E731
    return LinkTiming(
        up=("UP" in (info.get("flags") or [])) or info.get("operstate") == "UP",
        fd="FD" in ctrl, bitrate=bt.get("bitrate"), sample_point=fsp(bt.get("sample_point")),
        data_bitrate=dbt.get("bitrate"), data_sample_point=fsp(dbt.get("sample_point")))


def timing_mismatches(link: LinkTiming, cfg: BusConfig, tol: float = 0.0125) -> list[str]:
    """What differs between a link and the configuration (sample points within ``tol``)."""
    out = []
    if not link.up:
        out.append("link is down")
    if not link.fd:
        out.append("FD mode is off")
    if link.bitrate != cfg.bitrate:
        out.append(f"bitrate {link.bitrate} != {cfg.bitrate}")
    if link.data_bitrate != cfg.data_bitrate:
        out.append(f"dbitrate {link.data_bitrate} != {cfg.data_bitrate}")
    if link.sample_point is None or abs(link.sample_point - cfg.sample_point) > tol:
        out.append(f"sample-point {link.sample_point} != {cfg.sample_point}")
    if link.data_sample_point is None or abs(link.data_sample_point - cfg.data_sample_point) > tol:
        out.append(f"dsample-point {link.data_sample_point} != {cfg.data_sample_point}")
    return out


def _check_socketcan(cfg: BusConfig) -> None:
    ip = shutil.which("ip")
    if ip is None:
        raise BusError("socketcan: the 'ip' tool (iproute2) is needed to check the link's bit timing")
    res = subprocess.run([ip, "-details", "-json", "link", "show", cfg.channel], capture_output=True, text=True,
                         timeout=5.0)
    if res.returncode != 0:
        raise BusError(f"socketcan: no interface {cfg.channel!r} ({res.stderr.strip() or 'ip failed'})")
    bad = timing_mismatches(parse_ip_link_json(res.stdout), cfg)
    if bad:
        raise BusError(f"socketcan {cfg.channel}: {'; '.join(bad)}; configure it with: "
                       f"sudo sh -c '{socketcan_setup_command(cfg)}'")


# ====================================================================== frames
def fd_frame(arbitration_id: int, data):
    """``can.Message(arbitration_id=..., data=data, is_fd=True, bitrate_switch=True,
    is_extended_id=False)``: a CAN FD data frame with bit rate switch and an 11-bit id, the only kind
    the message set sends. A bytearray ``data`` is kept as it is, anything else is copied into one (as
    the constructor does)."""
    import can

    return can.Message(arbitration_id=arbitration_id, data=data, is_fd=True, bitrate_switch=True,
                       is_extended_id=False, check=False)


def send_fd_frame(bus, arbitration_id: int, data) -> None:
    """``bus.send(fd_frame(arbitration_id, data))``: the 1 kHz loops' send."""
    bus.send(fd_frame(arbitration_id, data))


# ====================================================================== the in-process bus
def _in_process_bus_class():
    """:class:`InProcessBus`, defined on first use (python-can is imported lazily)."""
    global _IN_PROCESS_BUS
    if _IN_PROCESS_BUS is not None:
        return _IN_PROCESS_BUS
    import can
    from can.interfaces.virtual import VirtualBus

    class InProcessBus(VirtualBus):
        """python-can's ``virtual`` bus (same channels, same queues, interoperable with any
        ``can.Bus(interface="virtual")`` on the channel), with two public methods done more cheaply:

        * ``send``: each receiver's copy is made with the ``can.Message`` constructor (its own payload,
          stamped, ``channel`` and ``is_rx`` set, as python-can's ``send`` sets them) instead of
          ``copy.deepcopy`` (python-can's generic copy costs several times the constructor);
        * ``recv`` with ``timeout=0`` and no filters (the 1 kHz loops' poll): an empty queue returns None
          without raising and catching ``queue.Empty`` (``BusABC.recv``'s path).

        Both use only the ``queue.Queue`` API (``put``, ``empty``, ``get_nowait``), so python-can's
        blocking readers and writers on the same channel work unchanged."""

        def send(self, msg, timeout=None) -> None:
            self._check_if_open()
            timestamp = msg.timestamp if self.preserve_timestamps else time.time()
            all_sent = True
            own = self.queue
            for bus_queue in self.channel:
                if bus_queue is own and not self.receive_own_messages:
                    continue
                copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                                   is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                                   is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                                   data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=bus_queue is not own,
                                   bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator,
                                   check=False)
                try:
                    bus_queue.put(copy, block=True, timeout=timeout)
                except queue.Full:
                    all_sent = False
            if not all_sent:
                raise can.CanOperationError("Could not send message to one or more recipients")

        def recv(self, timeout=None):
            if timeout == 0.0 and self.filters is None:
                self._check_if_open()
                if self.queue.empty():
                    return None
                try:
                    return self.queue.get_nowait()
                except queue.Empty:  # (taken by another reader of this bus object in between)
                    return None
            return super().recv(timeout)

    _IN_PROCESS_BUS = InProcessBus
    return InProcessBus


_IN_PROCESS_BUS = None


# ====================================================================== the factory
def open_bus(kind: str | None = None, channel: str | None = None, config: BusConfig | None = None,
             check_timing: bool = True):
    """Open a python-can bus; ``kind``/``channel`` override ``config`` (default :class:`BusConfig`).

    Raises :class:`BusError` (one line) if the bus cannot be opened, ``ValueError`` for a bad kind or
    channel. For ``socketcan``, ``check_timing`` compares the link's bit timing with the configuration.
    """
    import can

    if kind == "udp_multicast":
        raise ValueError("bus kind udp_multicast is refused: its frames leave the machine")
    cfg = (config or BusConfig()).with_bus(kind, channel)
    try:
        if cfg.kind == "virtual":
            return _in_process_bus_class()(channel=cfg.channel, protocol=can.CanProtocol.CAN_FD)
        if cfg.kind == "socketcan":
            if check_timing:
                _check_socketcan(cfg)
            return can.Bus(interface="socketcan", channel=cfg.channel, fd=True)
        check_remote_url(cfg.channel)
        return can.Bus(interface="remote", channel=cfg.channel, fd=True, bitrate=cfg.bitrate,
                       data_bitrate=cfg.data_bitrate)
    except BusError:
        raise
    except (OSError, can.CanError, ConnectionError) as exc:
        raise BusError(f"cannot open {cfg.kind} bus {cfg.channel!r}: {exc}") from None


__all__ = ["BusKind", "BUS_KINDS", "BusError", "BusConfig", "check_remote_url", "free_port", "RemoteServer", "fd_frame",
           "send_fd_frame",
           "socketcan_setup_command", "LinkTiming", "parse_ip_link_json", "timing_mismatches", "open_bus"]

"""FlightGear's native FDM protocol (``FGNetFDM``, version 24, network byte order), in and out.

Sources of the layout and of the units (every field below cites them):

* FlightGear ``src/Network/net_fdm.hxx`` (identical in JSBSim ``src/input_output/net_fdm.hxx``):
  ``FG_NET_FDM_VERSION = 24``, the field order, ``FG_MAX_ENGINES = 4``, ``FG_MAX_WHEELS = 3``,
  ``FG_MAX_TANKS = 4``. The C struct has natural alignment: the three doubles sit at offset 8 (after
  ``version`` and ``padding``), every other field is 4 bytes, and the 408-byte total is a multiple of 8,
  so ``sizeof(FGNetFDM) == 408`` with no tail padding (``tests/test_fgnet.py`` checks it against a
  ``ctypes`` copy of the header). JSBSim 1.3.3 sends 408-byte datagrams (measured).
* JSBSim ``src/input_output/FGOutputFG.cpp`` (``SocketDataFill``) and FlightGear
  ``src/Network/native_fdm.cxx`` (``FGProps2NetFDM`` / ``FGNetFDM2Props``): what each field carries,
  and the byte order (every field big-endian: ``htonl``/``htonf``/``htond``, the double's two words
  swapped as one 8-byte big-endian value). Here: :mod:`struct` with ``'!'``.

Directions:

* In: :class:`FgnetSource`, the motion computer's receiver of FGNetFDM packets from FlightGear
  (``fgfs --native-fdm=socket,out,60,127.0.0.1,5500,udp``) or a JSBSim run whose output directive is
  ``<output name="127.0.0.1" type="FLIGHTGEAR" port="5500" protocol="UDP" rate="60"/>``. It turns
  each good packet into a :class:`~motionbridge.io.motion_input.MotionInput` (see its docstring for
  the conversions, the frame time and the angular-acceleration filter).
* Out: :func:`visual_packet` and :class:`FgnetVisualSender`, the host's out-the-window picture for a
  FlightGear visual slave (``fgfs --fdm=null --native-fdm=socket,in,60,,5501,udp``), optionally with
  the platform's measured rotation removed (a world-fixed screen, :func:`screen_fixed_euler`).

FGNetFDM has no authentication: :func:`check_listen_address` refuses a non-loopback listen address
unless the operator allows an unauthenticated source, and the source reports that it is exposed.
"""

from __future__ import annotations

import ipaddress
import math
import socket
import struct
from typing import NamedTuple

import numpy as np

from motionbridge.conventions import FT_TO_M, KT_TO_MPS, RAD_TO_DEG, E_body, R_from_euler, euler_from_R
from motionbridge.errors import UserError
from motionbridge.flightmodel.aircraft_state import LB_TO_KG, AircraftState
from motionbridge.io.net import is_loopback as is_loopback_host, parse_address  # noqa: F401 (re-exported)
from motionbridge.io.motion_input import FLAG_ON_GROUND, MotionInput, input_problem

FG_NET_FDM_VERSION = 24                        # net_fdm.hxx
FG_MAX_ENGINES, FG_MAX_WHEELS, FG_MAX_TANKS = 4, 3, 4
DEFAULT_LISTEN = ("127.0.0.1", 5500)           # the fgfs / JSBSim lines
DEFAULT_VISUAL = ("127.0.0.1", 5501)           # fgfs --fdm=null --native-fdm=socket,in,60,,5501,udp
# JSBSim's FGOutputFG sets cur_time to this constant ("not processed by FGFS anyway")
JSBSIM_CUR_TIME = 1234567890
JSBSIM_VISIBILITY_M = 25000.0


class FGNetFDM(NamedTuple):
    """Every field of ``FGNetFDM`` v24 in the header's order, in the protocol's own units (the
    unit is in the name; arrays are tuples of FG_MAX_* entries). Comments: net_fdm.hxx's text, and
    what JSBSim's FGOutputFG.cpp / FlightGear's native_fdm.cxx put there when it differs."""

    version: int                   # uint32, increment when data values change (24)
    padding: int                   # uint32, padding
    # Positions
    longitude_rad: float           # double, geodetic
    latitude_rad: float            # double, geodetic (JSBSim 1.3.3: position/lat-geod-rad, measured)
    altitude_m: float              # double, above sea level
    agl_m: float                   # float, above ground level
    phi_rad: float                 # float, roll
    theta_rad: float               # float, pitch
    psi_rad: float                 # float, yaw or true heading
    alpha_rad: float               # float, angle of attack
    beta_rad: float                # float, side slip angle
    # Velocities
    phidot_radps: float            # float, roll rate: the Euler-angle rate d(phi)/dt (FGAuxiliary::GetEulerRates)
    thetadot_radps: float          # float, pitch rate: d(theta)/dt
    psidot_radps: float            # float, yaw rate: d(psi)/dt
    vcas_kt: float                 # float, calibrated airspeed (native_fdm.cxx: knots; JSBSim 1.3.3: knots)
    climb_rate_fps: float          # float, feet per second
    v_north_fps: float             # float, north velocity in local/body frame
    v_east_fps: float              # float, east velocity
    v_down_fps: float              # float, down/vertical velocity
    v_wind_body_north_fps: float   # float, "relative to local airmass"; native_fdm.cxx and JSBSim 1.3.3: body u
    v_wind_body_east_fps: float    # float, body v
    v_wind_body_down_fps: float    # float, body w
    # Accelerations
    A_X_pilot_fps2: float          # float, X accel in body frame (specific force at the eye point)
    A_Y_pilot_fps2: float          # float, Y accel in body frame
    A_Z_pilot_fps2: float          # float, Z accel in body frame (about -32.2 in level flight)
    # Stall
    stall_warning: float           # float, 0.0 - 1.0 indicating the amount of stall
    slip_deg: float                # float, slip ball deflection (JSBSim: beta in degrees)
    # Engine status
    num_engines: int               # uint32, number of valid engines
    eng_state: tuple               # uint32[4], off 0, cranking 1, running 2
    rpm: tuple                     # float[4], engine rpm, rev/min
    fuel_flow_gph: tuple           # float[4], gallons/hr
    fuel_px_psi: tuple             # float[4], fuel pressure psi
    egt_degf: tuple                # float[4], exhaust gas temp deg F
    cht_degf: tuple                # float[4], cylinder head temp deg F
    mp_osi: tuple                  # float[4], manifold pressure (JSBSim: inHg)
    tit: tuple                     # float[4], turbine inlet temperature
    oil_temp_degf: tuple           # float[4], oil temp deg F
    oil_px_psi: tuple              # float[4], oil pressure psi
    # Consumables
    num_tanks: int                 # uint32, max number of fuel tanks
    fuel_quantity: tuple           # float[4] (JSBSim: contents in lbs; FlightGear: US gallons)
    # Gear status
    num_wheels: int                # uint32
    wow: tuple                     # uint32[3], weight on wheels
    gear_pos_norm: tuple           # float[3], 1 down, 0 up
    gear_steer_norm: tuple         # float[3]
    gear_compression: tuple        # float[3] (JSBSim: compression length, ft; FlightGear: normalised)
    # Environment
    cur_time_s: int                # uint32, current unix time (JSBSim: the constant 1234567890)
    warp_s: int                    # int32, offset in seconds to unix time
    visibility_m: float            # float, visibility in meters
    # Control surface positions (normalized values)
    elevator: float
    elevator_trim_tab: float
    left_flap: float
    right_flap: float
    left_aileron: float
    right_aileron: float
    rudder: float
    nose_wheel: float
    speedbrake: float
    spoilers: float


# field kinds in order: (name, struct code, count); arrays are counts > 1
FGNET_LAYOUT = (
    ("version", "I", 1), ("padding", "I", 1),
    ("longitude_rad", "d", 1), ("latitude_rad", "d", 1), ("altitude_m", "d", 1),
    *((n, "f", 1) for n in FGNetFDM._fields[5:27]),
    ("num_engines", "I", 1), ("eng_state", "I", FG_MAX_ENGINES),
    *((n, "f", FG_MAX_ENGINES) for n in FGNetFDM._fields[29:38]),
    ("num_tanks", "I", 1), ("fuel_quantity", "f", FG_MAX_TANKS),
    ("num_wheels", "I", 1), ("wow", "I", FG_MAX_WHEELS),
    *((n, "f", FG_MAX_WHEELS) for n in FGNetFDM._fields[42:45]),
    ("cur_time_s", "I", 1), ("warp_s", "i", 1), ("visibility_m", "f", 1),
    *((n, "f", 1) for n in FGNetFDM._fields[48:]),
)
if tuple(n for n, _, _ in FGNET_LAYOUT) != FGNetFDM._fields:    # the layout names every field once, in order
    raise RuntimeError("FGNetFDM layout and record disagree")
FGNET_STRUCT = struct.Struct("!" + "".join(f"{c}" if k == 1 else f"{k}{c}" for _, c, k in FGNET_LAYOUT))
FGNET_SIZE = FGNET_STRUCT.size        # 408 == sizeof(FGNetFDM) (see the module docstring)


def _slices(layout) -> tuple:
    """(start, count) of each field in the flat tuple ``struct`` unpacks."""
    out, start = [], 0
    for _, _, count in layout:
        out.append((start, count))
        start += count
    return tuple(out)


_SLICES = _slices(FGNET_LAYOUT)
_IX = {n: start for n, (start, _) in zip(FGNetFDM._fields, _SLICES)}   # field -> its flat index


class FgnetDecodeError(ValueError):
    """A datagram that is not an FGNetFDM v24 packet; ``reason`` is "size" or "version"."""

    reason = "decode"


class FgnetSizeError(FgnetDecodeError):
    reason = "size"


class FgnetVersionError(FgnetDecodeError):
    reason = "version"


class UnauthenticatedSourceError(UserError):
    """A non-loopback listen address for an unauthenticated protocol without the operator's consent."""


def pack_fgnet(r: FGNetFDM) -> bytes:
    """The 408 network-order bytes of ``r`` (floats are rounded to float32 as the C struct holds them)."""
    flat = []
    for (name, _, k), v in zip(FGNET_LAYOUT, r):
        if k == 1:
            flat.append(v)
        else:
            v = tuple(v)
            if len(v) != k:
                raise ValueError(f"FGNetFDM field {name} needs {k} values, got {len(v)}")
            flat.extend(v)
    return FGNET_STRUCT.pack(*flat)


def _check_header(buf) -> None:
    if len(buf) != FGNET_SIZE:
        raise FgnetSizeError(f"FGNetFDM packet of {len(buf)} bytes, expected {FGNET_SIZE} (version 24)")
    version = struct.unpack_from("!I", buf, 0)[0]
    if version != FG_NET_FDM_VERSION:
        raise FgnetVersionError(f"FGNetFDM version {version}, expected {FG_NET_FDM_VERSION}")


def unpack_fgnet(buf) -> FGNetFDM:
    """Decode one packet; raises :class:`FgnetSizeError` / :class:`FgnetVersionError` (ValueErrors)."""
    _check_header(buf)
    flat = FGNET_STRUCT.unpack_from(buf)
    return FGNetFDM(*(flat[s] if k == 1 else flat[s:s + k] for s, k in _SLICES))


# ---------------------------------------------------------------- conversions (pure)
def body_rates_from_euler_rates(euler_rad, euler_d1_radps) -> np.ndarray:
    """Body rates (p, q, r) from ZYX Euler angles and their rates: omega = E(beta) beta_d1
    (``motionbridge.conventions.E_body``): p = phi' - psi' sin(theta),
    q = theta' cos(phi) + psi' sin(phi) cos(theta), r = -theta' sin(phi) + psi' cos(phi) cos(theta)."""
    return E_body(euler_rad) @ np.asarray(euler_d1_radps, dtype=float)


def normal_gravity_mps2(latitude_geod_rad: float, altitude_m: float) -> float:
    """WGS84 normal gravity (the apparent gravity of the ellipsoid, centrifugal term included) at a
    geodetic latitude and height: Somigliana's closed form (NIMA TR8350.2, eq 4-1) with the
    second-order height correction (eq 4-3). FGNetFDM carries no gravity; this is the g_local a
    WGS84 flight model (JSBSim's default) uses within about 1e-3 m/s^2 (tests/test_fgnet.py)."""
    a, f, m = 6378137.0, 1.0 / 298.257223563, 0.00344978650684
    ge, k, e2 = 9.7803253359, 0.00193185265241, 0.00669437999013
    s2 = math.sin(latitude_geod_rad) ** 2
    g0 = ge * (1.0 + k * s2) / math.sqrt(1.0 - e2 * s2)
    h = altitude_m
    return g0 * (1.0 - 2.0 / a * (1.0 + f + m - 2.0 * f * s2) * h + 3.0 * h * h / (a * a))


class SlopeFilter:
    """Least-squares slope of the last ``n`` samples (a line fitted to (t_i, x_i), per component):
    the filtered derivative of the source's body rates.

    slope = sum (t_i - tm)(x_i - xm) / sum (t_i - tm)^2, tm and xm the window means. It is exact on
    a ramp and, for samples T apart, a linear-phase FIR: on x = sin(w t) it returns
    w cos(w (t_k - D)) G(w) with the pure delay D = (n - 1) T / 2 (the window's mean time) and the
    real gain G(w) = sum_j j sin(w j T) / (w T sum_j j^2), j = i - (n - 1)/2 (n = 3: the central
    difference, G = sin(wT)/(wT)). Uneven sample times (lost frames) are fitted as they are. Fewer
    than two samples: slope 0. State in preallocated arrays; :meth:`slope_with` evaluates a
    candidate sample without taking it (a bad frame never enters the window), :meth:`push` takes it.
    """

    def __init__(self, n: int = 3, dim: int = 3):
        if n < 2:
            raise ValueError(f"slope window must hold at least 2 samples, got {n}")
        self.n, self.dim = n, dim
        # a ring of Python floats: a window of three 3-vectors costs a few microseconds in plain
        # arithmetic, where numpy's per-call overhead would be tens
        self._t = [0.0] * n
        self._x = [[0.0] * dim for _ in range(n)]
        self._count = 0
        self._head = 0          # index of the oldest sample

    def reset(self) -> None:
        self._count = 0
        self._head = 0

    def slope_with(self, t_s: float, x) -> tuple[np.ndarray, float]:
        """(slope, delay_s) of the window that would hold the candidate (t_s, x) as its newest sample;
        delay_s = t_s - the window's mean time (the time the slope belongs to). The slope is a new
        array (the frame that carries it keeps it)."""
        xc = [float(v) for v in x]
        k = min(self._count, self.n - 1)
        m = k + 1
        if m < 2:
            return np.zeros(self.dim), 0.0
        first = self._head + self._count - k
        idx = [(first + j) % self.n for j in range(k)]
        ts = [self._t[i] - t_s for i in idx]
        ts.append(0.0)
        tm = sum(ts) / m
        dts = [t - tm for t in ts]
        den = sum(d * d for d in dts)
        rows = [self._x[i] for i in idx]
        rows.append(xc)
        out = [0.0] * self.dim
        for c in range(self.dim):
            col = [r[c] for r in rows]
            xm = sum(col) / m
            out[c] = sum(d * (v - xm) for d, v in zip(dts, col)) / den
        return np.array(out), -tm

    def push(self, t_s: float, x) -> None:
        if self._count < self.n:
            i = (self._head + self._count) % self.n
            self._count += 1
        else:
            i = self._head
            self._head = (self._head + 1) % self.n
        self._t[i] = float(t_s)
        row = self._x[i]
        for c in range(self.dim):
            row[c] = float(x[c])


# ---------------------------------------------------------------- authentication rule
def check_listen_address(host: str, allow_unauthenticated: bool) -> bool:
    """The rule for an unauthenticated protocol (FGNetFDM): loopback is fine; any other address is
    refused with :class:`UnauthenticatedSourceError` unless ``allow_unauthenticated``. Returns True
    when the source listens unauthenticated beyond loopback (the dashboard shows it)."""
    if is_loopback_host(host):
        return False
    if not allow_unauthenticated:
        raise UnauthenticatedSourceError(
            f"FGNetFDM has no authentication: refusing to listen on {host} (not loopback); "
            "pass --allow-unauthenticated-source to accept motion from anyone who can reach it")
    return True


# ---------------------------------------------------------------- the receiver
class FgnetStatus(NamedTuple):
    """What the dashboard and the run summary show of the FGNetFDM source."""

    kind: str                       # "fgnet"
    listen: tuple                   # (host, port) bound
    unauthenticated_exposed: bool   # listening unauthenticated on a non-loopback address
    frames: int                     # good packets applied
    lost: int                       # nominal frames missing between good packets (from arrival gaps)
    bad: int                        # packets dropped, all reasons
    bad_by_reason: dict             # reason -> count (BAD_REASONS)
    last_problem: str               # one line naming what was wrong with the last bad packet
    max_gap_ms: float               # largest arrival gap between two good packets
    rate_measured_hz: float         # mean arrival rate of good packets (0 until two arrived)
    last_arrival_ns: int            # now_ns of the poll that took the newest good frame (0: none yet)
    newest: MotionInput | None      # the newest good frame


ANCHOR_GAIN = 0.05     # per good frame: the nominal clock's phase follows the arrivals (20-frame time constant)
BAD_REASONS = ("sender", "size", "version", "non_finite", "out_of_range")
_USED_FLOATS = ("latitude_rad", "altitude_m", "phi_rad", "theta_rad", "psi_rad", "phidot_radps",
                "thetadot_radps", "psidot_radps", "A_X_pilot_fps2", "A_Y_pilot_fps2", "A_Z_pilot_fps2")
_I_USED = tuple(_IX[n] for n in _USED_FLOATS)
_I_PHI, _I_PHIDOT, _I_AX = _IX["phi_rad"], _IX["phidot_radps"], _IX["A_X_pilot_fps2"]   # three in a row each
_I_LAT, _I_ALT, _I_NUM_WHEELS, _I_WOW = _IX["latitude_rad"], _IX["altitude_m"], _IX["num_wheels"], _IX["wow"]


class FgnetSource:
    """Receives FGNetFDM v24 packets on a non-blocking UDP socket and gives :class:`MotionInput` frames.

    Conversions (net_fdm.hxx units to SI, motionbridge.conventions axes):

    * specific force at the pilot: ``A_{X,Y,Z}_pilot`` (ft/s^2, body axes) times 0.3048. They are
      JSBSim's ``accelerations/a-pilot-{x,y,z}-ft_sec2`` (FGAuxiliary: the non-gravitational body
      acceleration plus the lever-arm terms to the eye point), the sign convention of
      ``f_pilot_B_mps2``: about (0, 0, -g) in level flight (checked against a real JSBSim run);
    * attitude: ``phi, theta, psi`` (rad, ZYX);
    * body rates: omega = E(beta) beta' from the Euler angles and the Euler rates
      ``phidot, thetadot, psidot`` (:func:`body_rates_from_euler_rates`);
    * angular accelerations: the least-squares slope of the body rates over the last
      ``slope_window`` frames (:class:`SlopeFilter`): a delay of (slope_window - 1)/2 frames
      (one frame, 16.7 ms at 60 Hz, for the default window of 3) and the gain sin(wT)/(wT)
      (0.2 % low at 1 Hz); the rates and the attitude themselves are not delayed;
    * g_local from the packet's latitude and altitude (:func:`normal_gravity_mps2`);
      FLAG_ON_GROUND when any of the first ``num_wheels`` ``wow`` is set; no pause flag (not carried).

    Frame time. FGNetFDM carries no sub-second simulation time (``cur_time`` is unix seconds; JSBSim
    sends a constant) and no sequence. The frame time is therefore the nominal rate's clock driven by
    arrivals: the first good packet is frame 0 at t = 0; a packet received (``now_ns`` of the poll
    that drains it) is frame k = max(k_last + 1, round((now_ns - anchor) / T)), T = 1 / rate_hz,
    t = k T. The anchor is the first arrival, then follows the arrivals' mean phase
    (``ANCHOR_GAIN`` per frame), so a sender whose clock is a little off (0.5 %: a phase offset of
    0.1 T) stays on it. A sender paced at its rate (FlightGear, JSBSim in real time) then gets the
    exact spacing of its simulation frames whatever the jitter of the arrivals (below T/2), which a
    filtered derivative needs: 1 ms of jitter on a 16.7 ms frame would be a 6 % error in each
    difference of raw arrival times. A lost packet shows as a skipped frame and is counted
    (``lost``); packets arriving together (a burst, or a sender running faster than real time) are
    taken one period apart, and for such a sender ``lost`` undercounts. ``seq`` is k. ``rate_hz``
    must be the sender's output rate (``rate_measured_hz`` in the status shows if it is not).

    ``poll(now_ns)`` never blocks: it drains the datagrams waiting (at most ``max_per_poll``, so that
    a flood cannot hold the tick) into one preallocated buffer and returns the newest good frame
    received in this poll (None if none). A bad packet (from a sender
    not in ``senders``, wrong size or version, a non-finite value in a field used, or what
    :func:`input_problem` names) is counted under its reason and dropped: it never reaches the filter
    or the frame.
    """

    kind = "fgnet"

    def __init__(self, listen=DEFAULT_LISTEN, *, rate_hz: float = 60.0, slope_window: int = 3,
                 allow_unauthenticated: bool = False, senders=None, max_per_poll: int = 64,
                 rcvbuf_bytes: int = 1 << 20):
        host, port = parse_address(listen, DEFAULT_LISTEN[1])
        # senders: None takes a datagram from anyone who can reach the address; else only from these
        # source addresses (the others are counted under "sender"): no authentication, but it keeps
        # a second simulator or a stray tool on the network from moving the platform by mistake
        self.senders = None if senders is None else frozenset(str(a) for a in senders)
        # the refusal comes before any socket exists
        self.unauthenticated_exposed = check_listen_address(host, allow_unauthenticated)
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 1000.0):
            raise ValueError(f"rate_hz must be in 1..1000, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        if max_per_poll < 1:
            raise ValueError(f"max_per_poll must be at least 1, got {max_per_poll!r}")
        self.max_per_poll = int(max_per_poll)   # a flood cannot hold one poll (one tick) for long
        self._period_ns = 1e9 / self.rate_hz
        try:
            family = socket.AF_INET6 if ipaddress.ip_address(host).version == 6 else socket.AF_INET
        except ValueError:
            family = socket.AF_INET          # "localhost"
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise UserError(f"FGNetFDM source: cannot listen on {host}:{port} ({exc.strerror or exc})") from None
        self._sock.setblocking(False)
        self.listen = self._sock.getsockname()
        self._buf = bytearray(FGNET_SIZE + 1)     # one byte more: a longer datagram shows as too long
        self._view = memoryview(self._buf)
        self.filter = SlopeFilter(slope_window, 3)
        self.frames = 0
        self.lost = 0
        self.bad = 0
        self.bad_by_reason = dict.fromkeys(BAD_REASONS, 0)
        self.last_problem = ""
        self.max_gap_ns = 0
        self.newest: MotionInput | None = None
        self._k = -1                 # frame index on the nominal clock
        self._last_arrival_ns = 0
        self._first_arrival_ns = 0
        self._anchor_ns = 0.0
        self._gap_open = False  # the next good packet ends a gap measured since the previous one
        self.closed = False

    @property
    def port(self) -> int:
        return self.listen[1]

    @property
    def max_gap_ms(self) -> float:
        """The largest time between two good packets' arrivals (ms)."""
        return self.max_gap_ns / 1e6

    def restart_gap_clock(self, forget: bool = False) -> None:
        """The next good packet starts a new gap measurement (``max_gap_ms`` keeps the largest so far):
        the caller was not polling (start-up, the collection before a live loop)."""
        self._gap_open = False
        if forget:  # the start-up's: gaps, and frames the socket's buffer dropped before the loop read it
            self.max_gap_ns = 0
            self.lost = 0

    def fileno(self) -> int:
        """The socket's descriptor (for a caller that waits with select/poll before polling)."""
        return self._sock.fileno()

    def close(self) -> None:
        if not self.closed:
            self._sock.close()
            self.closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _drop(self, reason: str, line: str) -> None:
        self.bad += 1
        self.bad_by_reason[reason] += 1
        self.last_problem = line

    def poll(self, now_ns: int) -> MotionInput | None:
        """Drain the waiting datagrams, at most ``max_per_poll`` (never blocks; the rest wait for the
        next poll); the newest good frame of them, or None."""
        got = None
        for _ in range(self.max_per_poll):
            try:
                n, addr = self._sock.recvfrom_into(self._buf)
            except (BlockingIOError, InterruptedError):
                return got
            if self.senders is not None and addr[0] not in self.senders:
                self._drop("sender", f"FGNetFDM packet from {addr[0]}, not one of the senders {sorted(self.senders)}")
                continue
            m = self._accept(self._view[:n], now_ns)
            if m is not None:
                got = m
        return got

    def _accept(self, buf, now_ns: int) -> MotionInput | None:
        try:
            _check_header(buf)
        except FgnetDecodeError as exc:
            self._drop(exc.reason, str(exc))
            return None
        flat = FGNET_STRUCT.unpack_from(buf)
        for i, name in zip(_I_USED, _USED_FLOATS):
            if not math.isfinite(flat[i]):
                self._drop("non_finite", f"FGNetFDM field {name} is {flat[i]!r}")
                return None
        euler = np.array(flat[_I_PHI:_I_PHI + 3])
        if abs(math.cos(flat[_I_PHI + 1])) < 1e-6:
            self._drop("out_of_range",
                       f"FGNetFDM pitch {flat[_I_PHI + 1]!r} rad: the Euler rates are singular at 90 deg")
            return None
        omega = body_rates_from_euler_rates(euler, flat[_I_PHIDOT:_I_PHIDOT + 3])
        f = np.array(flat[_I_AX:_I_AX + 3]) * FT_TO_M
        # the frame's time on the nominal clock (class docstring)
        if self._k < 0:
            k, gap_ns = 0, 0
        else:
            gap_ns = now_ns - self._last_arrival_ns
            k = max(self._k + 1, int(round((now_ns - self._anchor_ns) / self._period_ns)))
        t_s = k / self.rate_hz
        if k - self._k > self.filter.n:       # a gap longer than the window: start the slope afresh
            self.filter.reset()
        omega_d1, _ = self.filter.slope_with(t_s, omega)
        n_wheels = min(flat[_I_NUM_WHEELS], FG_MAX_WHEELS)
        on_ground = any(flat[_I_WOW:_I_WOW + n_wheels])
        m = MotionInput(t_s=t_s, seq=k, f_pilot_B_mps2=f, omega_B_radps=omega, omega_d1_B_radps2=omega_d1,
                        euler_rad=euler,
                        g_local_mps2=normal_gravity_mps2(flat[_I_LAT], flat[_I_ALT]),
                        flags=FLAG_ON_GROUND if on_ground else 0, input_stamp_ns=0)
        why = input_problem(m)
        if why is not None:
            self._drop("out_of_range", f"FGNetFDM frame: {why}")
            return None
        # good: commit
        self.filter.push(t_s, omega)
        if self._k >= 0:
            self.lost += k - self._k - 1
            if self._gap_open:
                self.max_gap_ns = max(self.max_gap_ns, gap_ns)
        else:
            self._first_arrival_ns = self._anchor_ns = now_ns
        # the anchor (arrival time of frame 0 on the nominal clock) follows the arrivals' mean phase
        self._anchor_ns += ANCHOR_GAIN * (now_ns - (self._anchor_ns + k * self._period_ns))
        self._k = k
        self._last_arrival_ns = now_ns
        self._gap_open = True
        self.frames += 1
        self.newest = m
        return m

    @property
    def slope_delay_s(self) -> float:
        """The delay the angular-acceleration filter adds at the nominal rate: (window - 1) / 2 frames."""
        return (self.filter.n - 1) / (2.0 * self.rate_hz)

    def status(self) -> FgnetStatus:
        span_ns = self._last_arrival_ns - self._first_arrival_ns
        rate = (self.frames - 1) * 1e9 / span_ns if self.frames > 1 and span_ns > 0 else 0.0
        return FgnetStatus(kind=self.kind, listen=tuple(self.listen),
                           unauthenticated_exposed=self.unauthenticated_exposed, frames=self.frames,
                           lost=self.lost, bad=self.bad, bad_by_reason=dict(self.bad_by_reason),
                           last_problem=self.last_problem, max_gap_ms=self.max_gap_ns / 1e6,
                           rate_measured_hz=rate, last_arrival_ns=self._last_arrival_ns, newest=self.newest)


# ---------------------------------------------------------------- the visuals
def screen_fixed_euler(aircraft_euler_rad, platform_euler_rad) -> np.ndarray:
    """The picture's attitude for a world-fixed screen: R_pic = R_aircraft R_platform^T.

    The pilot's head rides the platform (rotation R_p = R_B_C, cab to floor); the screen is fixed to
    the floor. A direction d on the screen is the direction R_p^T d in the cab, which must show the
    world as the aircraft sees it along that cab direction, R_a R_p^T d: the camera's attitude is
    R_a R_p^T. Level aircraft, platform pitched +d: R_pic = Ry(-d), the picture pitched -d, so the
    horizon stays where a cab-fixed picture would show it; a zero pose leaves the attitude unchanged.
    The platform's translation (decimetres) is not removed: the picture's eye point stays at the
    aircraft's. The heading is returned on the aircraft's branch (JSBSim's psi is 0..2 pi).
    """
    R = R_from_euler(aircraft_euler_rad) @ R_from_euler(platform_euler_rad).T
    e = euler_from_R(R)
    psi_a = float(aircraft_euler_rad[2])
    e[2] = psi_a + math.remainder(e[2] - psi_a, 2.0 * math.pi)
    return e


def visual_record(s: AircraftState, platform_euler_rad=None) -> FGNetFDM:
    """The FGNetFDM record of the host's aircraft, field for field as JSBSim's FGOutputFG fills it
    (net_fdm.hxx units); with ``platform_euler_rad`` the attitude is :func:`screen_fixed_euler`."""
    euler = s.euler_rad if platform_euler_rad is None else tuple(screen_fixed_euler(s.euler_rad, platform_euler_rad))

    def pad(values, n, fill=0.0):
        v = tuple(values)[:n]
        return v + (fill,) * (n - len(v))

    n_eng, n_tank, n_gear = min(len(s.engine_rpm), FG_MAX_ENGINES), min(len(s.fuel_kg), FG_MAX_TANKS), \
        min(len(s.wow), FG_MAX_WHEELS)
    z4 = (0.0,) * FG_MAX_ENGINES
    return FGNetFDM(
        version=FG_NET_FDM_VERSION, padding=0,
        longitude_rad=s.longitude_rad, latitude_rad=s.latitude_geod_rad, altitude_m=s.altitude_m, agl_m=s.agl_m,
        phi_rad=euler[0], theta_rad=euler[1], psi_rad=euler[2], alpha_rad=s.alpha_rad, beta_rad=s.beta_rad,
        phidot_radps=s.euler_d1_radps[0], thetadot_radps=s.euler_d1_radps[1], psidot_radps=s.euler_d1_radps[2],
        vcas_kt=s.vcas_mps / KT_TO_MPS, climb_rate_fps=s.climb_rate_mps / FT_TO_M,
        v_north_fps=s.v_ned_mps[0] / FT_TO_M, v_east_fps=s.v_ned_mps[1] / FT_TO_M, v_down_fps=s.v_ned_mps[2] / FT_TO_M,
        v_wind_body_north_fps=s.v_body_mps[0] / FT_TO_M, v_wind_body_east_fps=s.v_body_mps[1] / FT_TO_M,
        v_wind_body_down_fps=s.v_body_mps[2] / FT_TO_M,
        A_X_pilot_fps2=s.a_pilot_B_mps2[0] / FT_TO_M, A_Y_pilot_fps2=s.a_pilot_B_mps2[1] / FT_TO_M,
        A_Z_pilot_fps2=s.a_pilot_B_mps2[2] / FT_TO_M,
        stall_warning=0.0, slip_deg=s.slip_rad * RAD_TO_DEG,
        num_engines=n_eng, eng_state=pad((2 if r else 0 for r in s.engine_running[:n_eng]), FG_MAX_ENGINES, 0),
        rpm=pad(s.engine_rpm, FG_MAX_ENGINES), fuel_flow_gph=z4, fuel_px_psi=z4, egt_degf=z4, cht_degf=z4,
        mp_osi=z4, tit=z4, oil_temp_degf=z4, oil_px_psi=z4,
        num_tanks=n_tank, fuel_quantity=pad((q / LB_TO_KG for q in s.fuel_kg), FG_MAX_TANKS),
        num_wheels=n_gear, wow=pad((1 if w else 0 for w in s.wow), FG_MAX_WHEELS, 0),
        gear_pos_norm=pad((1.0 if s.gear_down else 0.0,) * n_gear, FG_MAX_WHEELS),
        gear_steer_norm=pad(s.gear_steer_norm, FG_MAX_WHEELS),
        gear_compression=pad((c / FT_TO_M for c in s.gear_compression_m), FG_MAX_WHEELS),
        cur_time_s=JSBSIM_CUR_TIME, warp_s=0, visibility_m=JSBSIM_VISIBILITY_M,
        elevator=s.elevator_norm, elevator_trim_tab=s.pitch_trim_norm, left_flap=s.flap_norm, right_flap=s.flap_norm,
        left_aileron=s.left_aileron_norm, right_aileron=s.right_aileron_norm, rudder=s.rudder_norm,
        nose_wheel=s.rudder_norm, speedbrake=s.speedbrake_norm, spoilers=s.spoiler_norm,
    )


def visual_packet(s: AircraftState, platform_euler_rad=None) -> bytes:
    """The FGNetFDM v24 packet (408 bytes) of :func:`visual_record` for a FlightGear visual slave."""
    return pack_fgnet(visual_record(s, platform_euler_rad))


class FgnetVisualSender:
    """Sends visual packets to a FlightGear visual slave (UDP ``sendto``, default 127.0.0.1:5501).
    ``send`` never blocks; a datagram the system cannot take now is counted in ``dropped``."""

    def __init__(self, target=DEFAULT_VISUAL):
        self.target = parse_address(target, DEFAULT_VISUAL[1])
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self.sent = 0
        self.dropped = 0

    def send(self, s: AircraftState, platform_euler_rad=None) -> None:
        try:
            self._sock.sendto(visual_packet(s, platform_euler_rad), self.target)
            self.sent += 1
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            self.dropped += 1

    def close(self) -> None:
        self._sock.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


__all__ = [
    "FGNetFDM", "FGNET_LAYOUT", "FGNET_STRUCT", "FGNET_SIZE", "FG_NET_FDM_VERSION", "parse_address",
    "FgnetDecodeError", "FgnetSizeError", "FgnetVersionError",
    "UnauthenticatedSourceError", "pack_fgnet", "unpack_fgnet", "body_rates_from_euler_rates",
    "normal_gravity_mps2", "SlopeFilter", "is_loopback_host", "check_listen_address", "FgnetSource",
    "FgnetStatus", "screen_fixed_euler", "visual_record", "visual_packet", "FgnetVisualSender",
]

"""Linear filters of the cueing channels as state-space "derivative chains", discretised exactly.

Every channel filter here maps one scalar input u (an acceleration, a specific force or an Euler
acceleration) to one output axis of the platform and to that axis' first three derivatives. Each is
a single-input LTI system ``z' = A z + B u`` with an output map ``Y = C z + D u`` whose four rows
are the position, velocity, acceleration and jerk of the axis. Position, velocity and acceleration
are plain linear combinations of the states (D = 0 in those rows), so they are continuous for any
bounded input; the jerk row carries the direct feedthrough where the filter has relative degree one
in acceleration. No derivative is ever taken numerically.

Discretisation: the input is held constant over a tick (zero-order hold, the way the runtime
delivers it), and the state-space model is discretised exactly, ``Ad = expm(A dt)``,
``Bd = int_0^dt expm(A s) ds B`` (one block matrix exponential, scipy.linalg.expm). Sampled at the
ticks, the discrete filter equals the continuous filter driven by the held input, to rounding:
tests/test_cueing_filters.py checks it against scipy.signal's closed-form step and frequency
responses. ZOH of a stable system is stable (the poles map to exp(p dt), inside the unit circle).

The filters (paper section 4.1.2-4.1.3, eqs 52 and 54; Reid and Nahon 1986 for the classical ones):

* :func:`c3_highpass` - the paper's eq 52. Printed: ``HPF = k s^3 / (s^4 + 4 w s^3 + 6 w^2 s^2
  + 4 w^3 s + w^4)`` = ``k s^3 / (s + w)^4``, taken as the map from the aircraft acceleration to
  the platform acceleration (the controller's x''' = s HPF a then has relative degree zero, as
  docs/architecture.md says). With all four poles at one w the printed filter is a band-pass whose
  high-frequency acceleration gain falls as k/w (k carries 1/s): either the washout is slow and the
  onset is slow, or both are fast. Corrected/generalised here: the four poles are split into a
  third-order washout (s/(s + w_hp))^3 and one first-order onset smoothing pole w_c/(s + w_c):
  ``H_a(s) = K s^3 w_c / ((s + w_hp)^3 (s + w_c))``. K is the dimensionless gain; the printed
  form is the special case w_c = w_hp, k = K w_c. The s^3 numerator makes the platform position
  return to zero after a sustained acceleration step (the final value of H_a(s)/s^3 * s is 0).
* :func:`tilt_lowpass` - the paper's eq 54, ``HPF_TC = k_TC/g * s^3 / (s + w)^3``, feeds the
  *third derivative* of the tilt angle, so the tilt angle is ``k_TC/g / (s + w)^3`` times the
  specific force. As printed its DC gain is k_TC/(g w^3): the tilt angle of eq 53 (a/g) needs
  k_TC = w^3. Normalised here: ``theta(s) = K_TC w^3 / (g (s + w)^3) * f``, so K_TC = 1 gives
  eq 53's small-angle tilt exactly in the steady state and K_TC is the fraction of it.
* :func:`classical_highpass2`, :func:`classical_highpass3`, :func:`classical_lowpass2` - the
  classical washout's second-order and third-order high-pass and second-order tilt low-pass; their
  acceleration output has a direct feedthrough (a step in input is a step in acceleration), which is
  why the paper calls them C2 at best; the jerk row excludes the impulsive part (see each function).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from motionbridge.config import check_range
from motionbridge.conventions import G0_MPS2


@dataclass(frozen=True, eq=False)
class DerivativeChain:
    """A SISO LTI filter ``z' = A z + B u`` with output rows ``[x, x', x'', x''']`` = ``C z + D u``.

    ``num``/``den`` are the transfer function from u to the position row (highest power first), kept
    for the closed-form references in tests and the OMCT's analytic curves.
    """

    A: np.ndarray
    B: np.ndarray  # (n,)
    C: np.ndarray  # (4, n)
    D: np.ndarray  # (4,)
    num: tuple[float, ...]
    den: tuple[float, ...]
    name: str = ""

    @property
    def order(self) -> int:
        return int(self.A.shape[0])

    def discretise(self, dt_s: float) -> "DiscreteChain":
        """Exact ZOH discretisation (block matrix exponential), see the module docstring."""
        check_range("dt_s", dt_s, 0.0, 0.1, lo_open=True)
        n = self.order
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = self.A
        M[:n, n] = self.B
        E = expm(M * dt_s)
        return DiscreteChain(self, E[:n, :n].copy(), E[:n, n].copy(), float(dt_s))

    def frequency_response(self, w_rad_s) -> np.ndarray:
        """Complex gain of the position row at the angular frequencies ``w_rad_s``."""
        s = 1j * np.asarray(w_rad_s, dtype=float)
        return np.polyval(self.num, s) / np.polyval(self.den, s)


@dataclass(frozen=True, eq=False)
class DiscreteChain:
    """The ZOH discretisation of a :class:`DerivativeChain` at a fixed step."""

    chain: DerivativeChain
    Ad: np.ndarray
    Bd: np.ndarray
    dt_s: float

    def outputs(self, z: np.ndarray, u: float) -> np.ndarray:
        """(x, x', x'', x''') at a tick from the state and the input held from that tick."""
        return self.chain.C @ z + self.chain.D * u

    def advance(self, z: np.ndarray, u: float) -> np.ndarray:
        """State at the next tick with ``u`` held over the step."""
        return self.Ad @ z + self.Bd * u


def _companion(den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Controllable canonical form of 1/den(s): states (w, w', ..., w^(n-1)), w^(n) = u - sum d_k w^(k)."""
    den = np.asarray(den, dtype=float) / den[0]
    n = len(den) - 1
    A = np.zeros((n, n))
    A[:-1, 1:] = np.eye(n - 1)
    A[-1, :] = -den[::-1][:-1]
    B = np.zeros(n)
    B[-1] = 1.0
    return A, B


def _chain_from_numerator_power(den, gain: float, power: int, name: str) -> DerivativeChain:
    """Position = gain * s^power / den(s) * u, built on 1/den(s)'s companion states.

    Row r (derivative order r) is gain * w^(power + r); where power + r equals the filter order n
    it is gain * (u - sum d_k w^(k)) (the feedthrough row).
    """
    den = np.asarray(den, dtype=float)
    den = den / den[0]
    A, B = _companion(den)
    n = A.shape[0]
    C = np.zeros((4, n))
    D = np.zeros(4)
    for r in range(4):
        k = power + r
        if k < n:
            C[r, k] = gain
        elif k == n:
            C[r, :] = gain * A[-1, :]
            D[r] = gain
        else:  # beyond the feedthrough: not representable without derivatives of u
            raise ValueError(f"{name}: derivative {r} of the position needs derivatives of the input")
    num = np.zeros(power + 1)
    num[0] = gain
    return DerivativeChain(A, B, C, D, tuple(num.tolist()), tuple(den.tolist()), name)


def _poly(*factors) -> np.ndarray:
    out = np.array([1.0])
    for f in factors:
        out = np.polymul(out, f)
    return out


def c3_highpass(gain: float, omega_hp_rad_s: float, omega_c_rad_s: float) -> DerivativeChain:
    """Eq 52 (generalised): acceleration = K s^3 w_c / ((s + w_hp)^3 (s + w_c)) * input acceleration.

    Position = K w_c s / ((s + w_hp)^3 (s + w_c)) * u; states (w, w', w'', w''') of the 4th-order
    companion form give x = K w_c w', x' = K w_c w'', x'' = K w_c w''' and x''' = K w_c w''''
    (with the input's feedthrough: bounded, not impulsive).
    """
    check_range("gain", gain, 0.0, 10.0)
    check_range("omega_hp_rad_s", omega_hp_rad_s, 0.0, 100.0, lo_open=True)
    check_range("omega_c_rad_s", omega_c_rad_s, 0.0, 1000.0, lo_open=True)
    den = _poly([1.0, omega_hp_rad_s], [1.0, omega_hp_rad_s], [1.0, omega_hp_rad_s], [1.0, omega_c_rad_s])
    return _chain_from_numerator_power(den, gain * omega_c_rad_s, 1, "c3_highpass")


def tilt_lowpass(gain: float, omega_rad_s: float, g_mps2: float = G0_MPS2) -> DerivativeChain:
    """Eq 54 (normalised): tilt angle = K_TC w^3 / (g (s + w)^3) * specific force; jerk = eq 54's output.

    States (w, w', w'') of 1/(s + w)^3 give the angle, its rate and acceleration; the third derivative
    is the eq 54 high-pass of the input (direct feedthrough K_TC w^3 / g).
    """
    check_range("gain", gain, 0.0, 10.0)
    check_range("omega_rad_s", omega_rad_s, 0.0, 100.0, lo_open=True)
    den = _poly([1.0, omega_rad_s], [1.0, omega_rad_s], [1.0, omega_rad_s])
    return _chain_from_numerator_power(den, gain * omega_rad_s**3 / g_mps2, 0, "tilt_lowpass")


def classical_highpass2(gain: float, omega_rad_s: float, zeta: float) -> DerivativeChain:
    """Classical 2nd-order washout: acceleration = K s^2/(s^2 + 2 z w s + w^2) * input acceleration.

    Position = K / (s^2 + 2 z w s + w^2) * u: states (w, w') give x, x'; x'' = K (u - ...) has the
    input's feedthrough (a step in the input is a step in the platform acceleration: C1 position
    derivatives only). The jerk row would need u': it is not representable (raises) - see
    :func:`classical_jerk_chain`, which reports the jerk without the impulsive part.
    """
    return classical_jerk_chain(_classical2_den(omega_rad_s, zeta), gain, 0, "classical_highpass2")


def classical_highpass3(gain: float, omega_rad_s: float, zeta: float, omega_b_rad_s: float) -> DerivativeChain:
    """Reid & Nahon's translational washout: K s^2/(s^2 + 2 z w s + w^2) * s/(s + w_b) on acceleration.

    Position = K s / ((s^2 + 2 z w s + w^2)(s + w_b)) * u (returns to zero after a sustained step).
    """
    check_range("omega_b_rad_s", omega_b_rad_s, 0.0, 100.0, lo_open=True)
    den = np.polymul(_classical2_den(omega_rad_s, zeta), [1.0, omega_b_rad_s])
    return classical_jerk_chain(den, gain, 1, "classical_highpass3")


def classical_lowpass2(gain: float, omega_rad_s: float, zeta: float, g_mps2: float = G0_MPS2) -> DerivativeChain:
    """Classical tilt coordination: angle = K w^2 / (g (s^2 + 2 z w s + w^2)) * specific force."""
    check_range("gain", gain, 0.0, 10.0)
    return classical_jerk_chain(_classical2_den(omega_rad_s, zeta), gain * omega_rad_s**2 / g_mps2, 0,
                                "classical_lowpass2")


def _classical2_den(omega_rad_s: float, zeta: float) -> np.ndarray:
    check_range("omega_rad_s", omega_rad_s, 0.0, 100.0, lo_open=True)
    check_range("zeta", zeta, 0.1, 5.0)
    return np.array([1.0, 2.0 * zeta * omega_rad_s, omega_rad_s**2])


def classical_jerk_chain(den, gain: float, power: int, name: str) -> DerivativeChain:
    """A chain whose acceleration row has the input's feedthrough; the jerk row omits the u' impulse.

    For position = gain s^power / den(s) u with power + 2 == order, acceleration = gain (u - d.w) and
    its true derivative is gain (u' - d.w'); the row given here is gain * (-d.w'), the jerk away from
    input steps (the classical washout is not C3, which is the point of comparing it).
    """
    check_range("gain", gain, 0.0, 100.0)
    den = np.asarray(den, dtype=float)
    den = den / den[0]
    A, B = _companion(den)
    n = A.shape[0]
    if power + 2 != n:
        raise ValueError(f"{name}: expected power + 2 == order, got power {power}, order {n}")
    C = np.zeros((4, n))
    D = np.zeros(4)
    for r in range(2):
        C[r, power + r] = gain
    C[2, :] = gain * A[-1, :]
    D[2] = gain
    # d/dt of (u - d.w) without u': -d . (A w + B u) = -(d A) w - (d B) u, with -d = A[-1, :]
    C[3, :] = gain * (A[-1, :] @ A)
    D[3] = gain * float(A[-1, :] @ B)
    num = np.zeros(power + 1)
    num[0] = gain
    return DerivativeChain(A, B, C, D, tuple(num.tolist()), tuple(den.tolist()), name)


def step_onset_s(t_s: np.ndarray, y: np.ndarray, t_step_s: float, fraction: float = 0.5) -> float:
    """Time after ``t_step_s`` at which |y| first reaches ``fraction`` of its peak |y| (NaN if never)."""
    t = np.asarray(t_s, dtype=float)
    a = np.abs(np.asarray(y, dtype=float))
    after = t >= t_step_s - 1e-12
    if not np.any(after):
        return math.nan
    peak = float(np.max(a[after]))
    if peak <= 0.0:
        return math.nan
    idx = np.flatnonzero(after & (a >= fraction * peak))
    return float(t[idx[0]] - t_step_s) if idx.size else math.nan

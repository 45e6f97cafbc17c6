"""The platform servo: pose reference and sensor readings in, seven valve commands out.

One call of :meth:`PlatformServo.step` is the platform part of the 1 kHz tick (DESIGN section 1):
measured strokes -> lengths -> forward kinematics (eq 5, from the previous pose) -> measured pose;
reference pose and its derivatives -> cylinder references (eq 55-57) and the seven-force
distribution at the measured pose (eq 70) -> the dual controller (eq 39, 46) -> valve commands.
It holds the controller's state and the previous pose estimate; it knows nothing of buses or clocks.

The tick runs as ONE compiled call (:func:`motionbridge.platform._kernels.servo_tick`), which gives
the results of the readable sequence (:meth:`PlatformServo.step_reference`: ``PlatformTick`` methods
and ``Controller.step``; ``tests/test_kernels.py`` checks the two against each other along a closed
loop). Any input the kernel does not handle (a wrong size, a non-finite number, a reference pitch
beyond +-80 deg, an ill-conditioned Q) sends the tick down the readable path, which raises or
decides as before. The reference is validated before any state changes: a call that raises
leaves the servo as it was.

Every tick's results live in three freshly allocated arrays, of which the output's arrays
are views: an output keeps its values after later ticks (the runtime hands them to the dashboard and
the recorder), at the cost of three small allocations a tick.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from motionbridge.platform import _kernels as K
from motionbridge.platform.control import Controller, ControlOutput, ControllerState, initial_state
from motionbridge.platform.forces import ForceDistribution, ForceReference
from motionbridge.platform.geometry import PlatformGeometry
from motionbridge.platform.kinematics import CylinderReferences
from motionbridge.platform.tick import PlatformTick, _vec


@dataclass(frozen=True, eq=False)
class ServoOutput:
    """One servo tick: commands, what they were computed from, and the estimates."""

    u: np.ndarray  # (7,)
    pose_meas: np.ndarray  # (6,) forward kinematics of the measured strokes (last good if it failed)
    fk_ok: bool
    fk_iterations: int
    references: CylinderReferences
    forces: ForceReference
    control: ControlOutput


def _fast_constructor(cls):
    """A constructor for one of the tick's frozen output dataclasses, all fields positional, that
    fills the instance's ``__dict__`` directly: a frozen dataclass's ``__init__`` sets each field
    through ``object.__setattr__`` (0.8 us for six fields; a tick builds six objects), this takes
    0.3 us. Generated from the dataclass's own field list (as ``dataclasses`` generates ``__init__``),
    so it follows the class; only for plain dataclasses (no ``__post_init__``, no slots): checked."""
    if not dataclasses.is_dataclass(cls) or hasattr(cls, "__post_init__") or "__slots__" in vars(cls):
        raise TypeError(f"{cls.__name__} is not a plain dataclass: construct it normally")
    names = [f.name for f in dataclasses.fields(cls)]
    if not all(n.isidentifier() for n in names):
        raise TypeError(f"{cls.__name__} has unexpected field names {names}")
    body = "".join(f"    d[{n!r}] = {n}\n" for n in names)
    src = (f"def make_{cls.__name__}({', '.join(names)}):\n    obj = new(cls)\n    d = obj.__dict__\n"
           f"{body}    return obj\n")
    scope = {"new": object.__new__, "cls": cls}
    exec(compile(src, f"<fast constructor of {cls.__qualname__}>", "exec"), scope)  # noqa: S102 (code built above)
    return scope[f"make_{cls.__name__}"]


# PlatformServo.step unpacks the kernel's output rows and scalars in this order
if ((K.R7_U, K.R7_LEN, K.R7_LEN_D1, K.R7_LEN_D2, K.R7_LEN_D3, K.R7_STROKE, K.R7_F, K.R7_FD1, K.R7_FMEAS, K.R7_TARGET,
     K.R7_PERR, K.R7_SHAT, K.R7_VHAT, K.N_R7) != tuple(range(14))
        or (K.R6_POSE, K.R6_POSE_OUT, K.R6_FR, K.R6_THETA, K.R6_SCALARS, K.N_R6) != tuple(range(6))
        or (K.C_INTEG, K.C_FK_STATUS, K.C_FK_IT, K.C_FK_RES, K.C_FK_COND, K.C_F_COND) != tuple(range(6))):
    raise ImportError("servo.py unpacks servo_tick's outputs in the order of the R7_*, R6_*, C_* constants")

_refs = _fast_constructor(CylinderReferences)
_distribution = _fast_constructor(ForceDistribution)
_forces = _fast_constructor(ForceReference)
_state = _fast_constructor(ControllerState)
_control = _fast_constructor(ControlOutput)
_servo_output = _fast_constructor(ServoOutput)


class PlatformServo:
    """References, force distribution, estimation and control for one platform."""

    def __init__(self, geom: PlatformGeometry, controller: Controller) -> None:
        self.geom = geom
        self.controller = controller
        self.tick = PlatformTick(geom)
        self.state: ControllerState = initial_state()
        self.pose_meas = geom.neutral_pose.copy()
        self.fk_failures = 0
        # ticks that ``step`` handed to the readable path (an input the kernel declines): the tests that
        # compare the two paths assert which one ran
        self.reference_ticks = 0
        _, P, M, G = controller._packed()
        self._P, self._M, self._G = P, M, G
        self._wk = np.zeros(K.N_WK_TICK)  # the fused tick's scratch (never handed out)
        self._piv = np.zeros(K.N_IWK, dtype=np.int64)
        self._par_tick = None  # the PlatformTick whose parameters self._par packs
        self._par = None

    def reset(self, pose=None) -> None:
        self.state = initial_state()
        self.pose_meas = (self.geom.neutral_pose if pose is None else np.asarray(pose, dtype=float)).copy()
        self.fk_failures = 0

    def step(self, stroke_m, p1_pa, p2_pa, x, x_d1, x_d2, x_d3) -> ServoOutput:
        """One tick on the fused kernel (same result as :meth:`step_reference`)."""
        o7 = np.empty((K.N_R7, 7))
        o6 = np.empty((K.N_R6, 6))
        fl = np.empty((2, 7), dtype=np.bool_)
        st = self.state
        par = self._par if self.tick is self._par_tick else self._pack()
        try:
            code = K.servo_tick(stroke_m, p1_pa, p2_pa, x, x_d1, x_d2, x_d3, self.pose_meas, st.theta_n, st.s_hat_m,
                                st.v_hat_mps, st.force_integral_n_s, st.initialised, par, o7, o6, fl, self._wk,
                                self._piv)
        except TypeError:  # lists, integer arrays, odd scalars: the readable path converts (or raises)
            code = K.SERVO_SLOW
        if code != K.SERVO_OK:
            self.reference_ticks += 1
            return self.step_reference(stroke_m, p1_pa, p2_pa, x, x_d1, x_d2, x_d3)
        u, q, q1, q2, q3, s_d, f, f_d1, f_meas, target, perr, s_hat, v_hat = o7
        pose, pose_out, f_r, theta, scal = o6
        within, sat = fl
        integral, fk_status, fk_it, _, _, f_cond = scal.tolist()  # the C_* columns
        fk_ok = fk_status == 0.0
        if fk_ok:
            self.pose_meas = pose
        else:
            self.fk_failures += 1
        state = _state(theta, integral, s_hat, v_hat, True)
        self.state = state
        return _servo_output(u, pose_out, fk_ok, int(fk_it), _refs(q, q1, q2, q3, s_d, within),
                             _forces(f, f_d1, _distribution(f, f_cond, True, "measured")),
                             _control(u, state, f_meas, target, f_r, perr, sat))

    def _pack(self) -> np.ndarray:
        """servo_tick's packed parameters for the current ``tick`` (its arrays are read-only; a new
        ``tick`` is packed on its first step)."""
        tk = self.tick
        self._par = K.pack_params(tk._base7, tk._top7, tk._cg, tk._I_O, tk._lim, tk._sc, self._P, self._M, self._G)
        self._par_tick = tk
        return self._par

    def step_reference(self, stroke_m, p1_pa, p2_pa, x, x_d1, x_d2, x_d3) -> ServoOutput:
        """One tick as a readable sequence of the per-stage calls (the fused kernel's reference and
        its fallback): the reference is checked first, so a ValueError leaves the servo unchanged."""
        for v, n in ((x, "x"), (x_d1, "x_d1"), (x_d2, "x_d2"), (x_d3, "x_d3")):
            _vec(v, n)
        refs = self.tick.references(x, x_d1, x_d2, x_d3)
        stroke = np.asarray(stroke_m, dtype=float)
        lengths = stroke[:6] + self.geom.retracted_length_m[:6]
        fk = self.tick.forward_kinematics(lengths, self.pose_meas)
        pose = fk.pose if fk.ok else self.pose_meas
        forces = self.tick.forces(pose, x, x_d1, x_d2, x_d3)
        out = self.controller.step(self.state, stroke, p1_pa, p2_pa, refs, forces)
        if fk.ok:
            self.pose_meas = fk.pose
        else:
            self.fk_failures += 1
        self.state = out.state
        return ServoOutput(out.u, pose.copy(), fk.ok, fk.iterations, refs, forces, out)

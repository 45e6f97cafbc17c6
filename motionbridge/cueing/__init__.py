"""Motion cueing: the paper's C3 algorithm with tilt coordination, a classical washout for comparison,
workspace-safe C3 limiting, and the objective motion cueing test (docs/cueing.md).

Pure math: no I/O, clocks or threads. The runtime builds a :class:`MotionCueing` with
:func:`build_cueing` and calls :meth:`MotionCueing.step` once per control tick; :func:`blend` is the
first-order hold it interpolates the flight model's frames with.
"""

from motionbridge.cueing.mca import CueingInput, MotionCueing, PoseReference, blend, build_cueing
from motionbridge.cueing.params import CueingParams, params_from_config

__all__ = ["CueingInput", "CueingParams", "MotionCueing", "PoseReference", "blend", "build_cueing",
           "params_from_config"]

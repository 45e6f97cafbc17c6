"""motionbridge: from a JSBSim flight model to a pneumatic seven-cylinder motion platform.

Layout (docs/architecture.md): ``flightmodel`` (JSBSim, pilot inputs), ``cueing`` (motion cueing),
``platform`` (geometry, kinematics, dynamics, pneumatics, controllers, the simulated plant; pure math),
``io`` (CAN, devices, recording). The CLI lives in :mod:`motionbridge.cli`.
"""

__version__ = "0.1.0"

from pathlib import Path as _Path

from motionbridge.kernel_cache import drop_stale_kernel_caches as _drop_stale

_drop_stale(_Path(__file__).resolve().parent)

"""What is left of the platform's former kernel module: ``euler_R`` for the cueing's compiled pipeline,
which imports it from here (the one rotation matrix is :func:`motionbridge.conventions.rotation_B_C_into`).
Delete this module once the cueing imports that instead."""

from motionbridge.conventions import rotation_B_C_into as euler_R  # noqa: F401

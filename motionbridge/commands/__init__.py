"""CLI subcommands; each module defines ``register(subparsers)``. Shared helpers in ``_output``."""

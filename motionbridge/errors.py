"""Errors that reach the user as one clear line (never a traceback)."""


class UserError(Exception):
    """A mistake the user can fix (bad argument, missing file, bad value): printed as one line."""

"""Exceptions of the front door (kept apart so that ``python -m bpa.cli`` and the sub-commands
share one class)."""


class CommandError(Exception):
    """A user-facing failure: printed as ``bpa: error: ...`` with exit status 2."""

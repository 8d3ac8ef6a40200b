"""Exceptions of the front door (a module of its own so that the CLI and every sub-command
share one class without importing each other)."""


class CommandError(Exception):
    """A user-facing failure: printed as ``bpa: error: ...`` with exit status 2."""

"""Sub-commands of the ``bpa`` CLI, one module each, every one exposing ``configure(parser)``.

:mod:`bpa.app.cli` imports a module only when its command runs, so each may import what it
needs at the top.
"""

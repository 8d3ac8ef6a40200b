"""What each ``bpa`` sub-command does: one module per command, each exposing ``run(args)``.

Their options are in :mod:`bpa.app.options`. :mod:`bpa.app.cli` imports a command's module only
when that command runs, so each may import what it needs at the top.
"""

"""Sub-commands of the ``bpa`` CLI, one module each, every one exposing ``register(subparsers)``."""

"""``python -m bpa``: the ``bpa`` command."""
import sys

from bpa.app.cli import main

sys.exit(main())

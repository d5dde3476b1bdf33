"""The ``tether-studies`` console script: ``python -m studies`` under its own name."""

from __future__ import annotations

import os
import sys


def cli() -> None:
    """Run :func:`studies.__main__.main` on the command line's arguments and exit with its status."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    from studies.__main__ import main

    sys.exit(main())

"""``python -m service [--host H] [--port P] [--workers N]``: same as ``sre serve``."""

from __future__ import annotations

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())

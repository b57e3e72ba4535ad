"""``python -m tests.bench [--quick] [--runs N] ...``: see ``python -m tests.bench --help``."""

import sys

from .run import main

sys.exit(main())

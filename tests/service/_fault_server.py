"""``python -m tests.service._fault_server``: ``sre serve`` whose workers fail to import while a marker file exists.

The pool's warm-up becomes :func:`warm_up`, which imports a module that does not exist while
the file named by ``SRE_TEST_FAIL_START_MARKER`` exists (an import failure in the spawned
process, as a missing shared library gives), then runs the real warm-up.
"""

from __future__ import annotations

import sys
from typing import Any

from service import cli
from service import app as app_module

from . import _jobs


def warm_up() -> dict[str, Any]:
    _jobs.warm_up_or_fail()
    from service.work import warm_up as real

    return real()


def _create_app(settings: Any = None) -> Any:
    app = _real_create_app(settings)
    app.state.pool.warm_up = warm_up
    return app


_real_create_app = app_module.create_app

if __name__ == "__main__":
    app_module.create_app = _create_app      # cli.serve imports create_app from service.app at call time
    sys.exit(cli.main())

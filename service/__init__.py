"""The SRE HTTP service: ``service.app:app`` (FastAPI), run with ``sre serve`` or ``python -m service``.

Layout: :mod:`service.app` wires; :mod:`service.settings` (``SRE_*``), :mod:`service.dependencies`,
:mod:`service.routers` (analyze, health, metrics), :mod:`service.errors` (every error answer),
:mod:`service.pool` (the worker supervisor, bounded queue and memory admission), :mod:`service.worker`
(a worker process's loop), :mod:`service.worker_handles` (the server's end of a worker), :mod:`service.memory` (budget and peak-memory model), :mod:`service.work`
(the job: api decode -> sre.analyze -> api encode), :mod:`service.metrics`, :mod:`service.cli`.
"""

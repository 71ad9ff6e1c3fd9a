"""The viewpoint service: REST API (FastAPI) over a Celery + Redis work queue for sim_core runs.

Layout follows the FastAPI full-stack template: ``main.py`` (app factory), ``api/`` (routers and
dependencies), ``core/config.py`` (settings), ``worker.py`` (Celery app), ``tasks.py`` (chunk and
aggregate tasks), ``store.py`` (run records in Redis), ``cli.py`` (``tumbleweed serve``/``submit``).
"""

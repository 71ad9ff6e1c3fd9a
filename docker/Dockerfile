# syntax=docker/dockerfile:1
# Viewpoint service image: one image, two roles (api: the default CMD; worker: compose overrides the command).
# Build from the repository root:  docker build -f docker/Dockerfile -t tumbleweed-service .

FROM python:3.11-slim AS build
WORKDIR /src
COPY pyproject.toml README.md ./
COPY sim_core ./sim_core
COPY service ./service
# the README's install step, with the service extra, into a venv that is copied as a whole
RUN python3 -m venv /opt/venv && /opt/venv/bin/pip install -q '.[service]'

FROM python:3.11-slim AS runtime
# the commit the image was built from, for every run's provenance (the image has no git):
#   TUMBLEWEED_COMMIT=$(git rev-parse HEAD) docker compose -f docker/docker-compose.yml build
ARG TUMBLEWEED_COMMIT=unknown
# fixed UID/GID so the shared artifacts volume has a predictable owner
RUN groupadd --gid 10001 tumbleweed \
    && useradd --uid 10001 --gid 10001 --create-home --shell /usr/sbin/nologin tumbleweed \
    && mkdir -p /artifacts /var/cache/tumbleweed \
    && chown 10001:10001 /artifacts /var/cache/tumbleweed
COPY --from=build /opt/venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    TUMBLEWEED_COMMIT=${TUMBLEWEED_COMMIT} \
    TUMBLEWEED_ARTIFACTS_DIR=/artifacts \
    NUMBA_CACHE_DIR=/var/cache/tumbleweed/numba \
    MPLCONFIGDIR=/var/cache/tumbleweed/matplotlib
USER 10001:10001
WORKDIR /home/tumbleweed
EXPOSE 8000
# exec form: uvicorn is PID 1 and gets SIGTERM directly
CMD ["uvicorn", "service.main:app", "--host", "0.0.0.0", "--port", "8000"]

# Single-host mode: artifacts in one shared volume instead of the object store (every worker must
# then run on this host).
#   docker compose -f docker/docker-compose.yml -f docker/docker-compose.local-volume.yml up --scale worker=4
x-local: &local
  environment:
    TUMBLEWEED_ARTIFACTS_URL: file:///artifacts
  volumes:
    - artifacts:/artifacts

services:
  api: *local
  worker: *local

volumes:
  artifacts:

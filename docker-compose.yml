# Distributed hypodyn: API, Celery workers (one pool for short mesh work, a scalable pool for
# sweeps), Redis as the broker, PostgreSQL as the database of record; Flower for the queues on
# request (profile monitoring). Prometheus scrapes http://api:8000/metrics.
#   docker compose up --scale worker-sweeps=4
# The same topology runs as plain processes in tests/e2e (no Docker engine on CI machines).
# The image (Dockerfile) installs requirements.lock: the runtime dependencies with the postgresql
# extra (psycopg), the driver of HYPODYN_DATABASE_URL below.
x-hypodyn-env: &hypodyn-env
  HYPODYN_DATABASE_URL: postgresql://hypodyn:hypodyn@postgres:5432/hypodyn
  HYPODYN_BROKER_URL: redis://redis:6379/0
  HYPODYN_SWEEP_CHUNK_POINTS: "10"
  HYPODYN_HEARTBEAT_TIMEOUT_S: "120"

services:
  postgres:
    image: postgres:15
    environment:
      POSTGRES_USER: hypodyn
      POSTGRES_PASSWORD: hypodyn
      POSTGRES_DB: hypodyn
    volumes: [pgdata:/var/lib/postgresql/data]
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "hypodyn"]
      interval: 5s
      retries: 10

  redis:
    image: redis:7
    # a broker must never evict keys (kombu state) and must survive restarts (queued tasks)
    command: ["redis-server", "--maxmemory-policy", "noeviction", "--appendonly", "yes",
              "--appendfsync", "everysec"]
    volumes: [redisdata:/data]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      retries: 10

  api:
    build: .
    environment: *hypodyn-env
    command: ["hypodyn", "serve", "--host", "0.0.0.0", "--port", "8000"]
    ports: ["8000:8000"]
    depends_on:
      postgres: {condition: service_healthy}
      redis: {condition: service_healthy}

  worker-mesh:
    build: .
    environment: *hypodyn-env
    command: ["hypodyn", "worker", "--queues", "mesh", "--concurrency", "2"]
    depends_on: [api]
    stop_grace_period: 60s

  worker-sweeps:
    build: .
    environment: *hypodyn-env
    command: ["hypodyn", "worker", "--queues", "sweeps", "--concurrency", "2"]
    depends_on: [api]
    stop_grace_period: 120s   # soft shutdown lets a running chunk finish or requeue
    deploy:
      replicas: 2

  # Flower: the Celery queues and tasks (workers send task events), behind basic auth, not
  # started by `docker compose up`: `FLOWER_BASIC_AUTH=user:password docker compose --profile
  # monitoring up -d flower`, then http://127.0.0.1:5555 on the Docker host only (from elsewhere
  # an SSH tunnel: ssh -L 5555:127.0.0.1:5555 HOST). It refuses to start without credentials.
  # See docs/operations.md.
  flower:
    image: mher/flower:2.0
    profiles: [monitoring]
    environment:
      FLOWER_BASIC_AUTH: ${FLOWER_BASIC_AUTH:-}  # user:password[,user2:password2]; Flower reads it
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        test -n "$$FLOWER_BASIC_AUTH" || { echo "set FLOWER_BASIC_AUTH=user:password" >&2; exit 1; };
        exec celery --broker=redis://redis:6379/0 flower --port=5555
    ports: ["127.0.0.1:5555:5555"]
    depends_on: [redis]

volumes:
  pgdata:
  redisdata:

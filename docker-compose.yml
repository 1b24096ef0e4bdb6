# Distributed hypodyn: API, Celery workers (one pool for short mesh work, a scalable pool for
# sweeps), Redis as the broker, PostgreSQL as the database of record, Flower for the queues.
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

  flower:
    image: mher/flower:2.0
    command: ["celery", "--broker=redis://redis:6379/0", "flower", "--port=5555"]
    ports: ["5555:5555"]
    depends_on: [redis]

volumes:
  pgdata:
  redisdata:

# hypodyn: one image for the API, the workers and the CLI.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 NUMBA_CACHE_DIR=/tmp/numba-cache
WORKDIR /app
RUN apt-get update && apt-get install -y --no-install-recommends gcc libpq5 \
    && rm -rf /var/lib/apt/lists/*
# The locked runtime dependencies, PostgreSQL's driver (the postgresql extra) included, hash-checked
# and in a layer of their own (a code change does not reinstall them); refresh: bash .ci/run lock
COPY requirements.lock ./
RUN pip install --no-cache-dir -r requirements.lock
COPY pyproject.toml README.md ./
COPY solver ./solver
COPY service ./service
COPY worker ./worker
# the project itself, nothing resolved again; then check the lock covered its requirements
RUN pip install --no-cache-dir --no-deps . && pip check && python -c "import psycopg"
# the embedded data folder (SQLite) of an image run alone; docker-compose points every process
# at PostgreSQL instead. Commands other than create-project refuse a missing data folder.
RUN useradd --create-home hypodyn && mkdir /data && chown hypodyn /data
ENV HYPODYN_DATA_DIR=/data
VOLUME /data
USER hypodyn
EXPOSE 8000
CMD ["hypodyn", "serve", "--host", "0.0.0.0", "--port", "8000"]

# hypodyn: one image for the API, the workers and the CLI.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 NUMBA_CACHE_DIR=/tmp/numba-cache
WORKDIR /app
RUN apt-get update && apt-get install -y --no-install-recommends gcc libpq5 \
    && rm -rf /var/lib/apt/lists/*
COPY pyproject.toml README.md ./
COPY solver ./solver
COPY service ./service
COPY worker ./worker
RUN pip install --no-cache-dir .
RUN useradd --create-home hypodyn
USER hypodyn
EXPOSE 8000
CMD ["hypodyn", "serve", "--host", "0.0.0.0", "--port", "8000"]

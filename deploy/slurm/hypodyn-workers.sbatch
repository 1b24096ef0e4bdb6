#!/usr/bin/env bash
# hypodyn workers on a Slurm cluster: one Celery worker per array task, consuming the shared
# broker and writing to the shared database of a running hypodyn API (docs/operations.md).
#
#   export HYPODYN_BROKER_URL=redis://broker.example.org:6379/0
#   export HYPODYN_DATABASE_URL=postgresql://hypodyn:SECRET@db.example.org:5432/hypodyn
#   sbatch --array=0-7 deploy/slurm/hypodyn-workers.sbatch      # 8 sweep workers
#
# or put those two lines in a file only you can read and give its path instead:
#   HYPODYN_ENV_FILE=~/.config/hypodyn/cluster.env sbatch deploy/slurm/hypodyn-workers.sbatch
#
# Stopping: Slurm sends SIGTERM to this script 120 s before the time limit (--signal below);
# the script has exec'd the worker, so the worker gets it and shuts down warm: it takes no new
# task, lets its running chunk commit (a few seconds) and exits 0. A chunk cut off anyway (a
# scancel followed by SIGKILL, a node failure) is requeued by the service's reaper from its last
# checkpoint; nothing is lost. Work never has to be drained by hand before a job ends.
#
#SBATCH --job-name=hypodyn-workers
#SBATCH --array=0-3
#SBATCH --cpus-per-task=2
#SBATCH --mem-per-cpu=2G
#SBATCH --time=08:00:00
#SBATCH --signal=B:TERM@120
#SBATCH --output=hypodyn-workers-%A_%a.log
#
# Settings (environment variables; sbatch passes on the submitting shell's by default):
#   HYPODYN_BROKER_URL, HYPODYN_DATABASE_URL  required: the broker and database of the API
#   HYPODYN_ENV_FILE          optional file of KEY=VALUE lines read first (keeps secrets out of
#                             the job's command line and of `scontrol show job`)
#   HYPODYN_VENV              optional virtual environment to activate (hypodyn installed there
#                             with its postgresql extra: pip install 'hypodyn[postgresql]')
#   HYPODYN_WORKER_QUEUES     queues to consume (default: sweeps; mesh,sweeps for both)
#   HYPODYN_WORKER_CONCURRENCY  pool processes (default: the CPUs Slurm gave the task)
#   HYPODYN_WORKER_LOGLEVEL   default INFO
set -euo pipefail

if [[ -n "${HYPODYN_ENV_FILE:-}" ]]; then
  set -a
  # shellcheck disable=SC1090
  source "$HYPODYN_ENV_FILE"
  set +a
fi
if [[ -n "${HYPODYN_VENV:-}" ]]; then
  # shellcheck disable=SC1091
  source "$HYPODYN_VENV/bin/activate"
fi

: "${HYPODYN_BROKER_URL:?set HYPODYN_BROKER_URL to the broker of the hypodyn API (redis://HOST:6379/0)}"
: "${HYPODYN_DATABASE_URL:?set HYPODYN_DATABASE_URL to the database of the hypodyn API (postgresql://...)}"
export HYPODYN_BROKER_URL HYPODYN_DATABASE_URL

queues="${HYPODYN_WORKER_QUEUES:-sweeps}"
concurrency="${HYPODYN_WORKER_CONCURRENCY:-${SLURM_CPUS_PER_TASK:-1}}"
# A node name unique across the cluster and readable in Flower: job, array task, host.
node="slurm-${SLURM_ARRAY_JOB_ID:-${SLURM_JOB_ID:-local}}-${SLURM_ARRAY_TASK_ID:-0}@%h"
# numba's compiled kernels: a cache on the node's local disk (a shared, read-only installation
# cannot hold one), kept between jobs of the same user on that node.
export NUMBA_CACHE_DIR="${NUMBA_CACHE_DIR:-${TMPDIR:-/tmp}/hypodyn-numba-${USER:-$(id -u)}}"
# One numerical thread per pool process: Slurm counted the CPUs for the pool.
export OMP_NUM_THREADS="${OMP_NUM_THREADS:-1}" OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"

echo "hypodyn worker ${node} on $(hostname): queues ${queues}, ${concurrency} processes"
# exec: the worker replaces this shell, so Slurm's SIGTERM reaches it (warm shutdown)
exec hypodyn worker --queues "$queues" --concurrency "$concurrency" --hostname "$node" \
  --loglevel "${HYPODYN_WORKER_LOGLEVEL:-INFO}"

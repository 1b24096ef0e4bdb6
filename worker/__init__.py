"""hypodyn workers: the Celery app and tasks, and the jobs they share with the embedded pool."""

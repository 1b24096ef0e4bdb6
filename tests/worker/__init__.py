"""Tests of the workers ``worker``: jobs, the reaper, durability, Celery, the worker CLI."""

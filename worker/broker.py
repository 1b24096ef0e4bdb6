"""What a Redis broker holds for hypodyn: the task ids of the messages waiting in its queues
and of those delivered to a worker and not yet acknowledged (kombu's Redis layout).

The reaper compares them with the outbox (``worker.reaper``): a job whose message the broker
no longer holds, neither queued nor recently delivered, was lost (a flushed or restarted
Redis), and is sent again. With late acknowledgement a message stays in the ``unacked`` hash
from its delivery until its task has run. A delivered message whose job nobody claimed within
``unacked_max_age_s`` sits in the reservation of a worker that died (Redis gives it back only
after the visibility timeout, an hour): it does not count as held.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Sequence

import redis

#: kombu's Redis transport: the priority steps of a queue (a key per step but the first), the
#: separator of a queue's name and its priority, and the hash of unacknowledged deliveries.
PRIORITY_STEPS: tuple[int, ...] = (0, 3, 6, 9)
PRIORITY_SEPARATOR = "\x06\x16"
UNACKED_KEY = "unacked"
UNACKED_INDEX_KEY = "unacked_index"  # delivery tag → delivery time (Unix s)
#: Seconds a query of the broker may take before it counts as "cannot tell".
SOCKET_TIMEOUT_S = 5.0


def queue_keys(queues: Iterable[str]) -> list[str]:
    """The Redis list of each queue and of each of its priority steps."""
    return [key for q in queues
            for key in (q, *(f"{q}{PRIORITY_SEPARATOR}{p}" for p in PRIORITY_STEPS[1:]))]


def _task_id(raw: bytes | str, unacked: bool) -> str | None:
    try:
        message = json.loads(raw)
        if unacked:  # [message, exchange, routing key]
            message = message[0]
        task_id = message["headers"]["id"]
    except (ValueError, KeyError, IndexError, TypeError):
        return None
    return task_id if isinstance(task_id, str) else None


def redis_task_ids(url: str, queues: Sequence[str], unacked_max_age_s: float
                   ) -> frozenset[str]:
    """Task ids of every message in ``queues``, and of those delivered less than
    ``unacked_max_age_s`` ago and not yet acknowledged, read from the Redis at ``url`` in one
    round trip. Raises ``redis.RedisError`` when Redis cannot be asked."""
    client = redis.Redis.from_url(url, socket_timeout=SOCKET_TIMEOUT_S,
                                  socket_connect_timeout=SOCKET_TIMEOUT_S)
    try:
        pipe = client.pipeline(transaction=False)
        for key in queue_keys(queues):
            pipe.lrange(key, 0, -1)
        pipe.hgetall(UNACKED_KEY)
        pipe.zrange(UNACKED_INDEX_KEY, 0, -1, withscores=True)
        *listed, unacked, index = pipe.execute()
    finally:
        client.close()
    ids = {_task_id(raw, unacked=False) for rows in listed for raw in rows}
    recent = time.time() - unacked_max_age_s
    delivered = {tag: score for tag, score in index}
    ids |= {_task_id(raw, unacked=True) for tag, raw in unacked.items()
            if delivered.get(tag, float("inf")) >= recent}
    return frozenset(i for i in ids if i is not None)

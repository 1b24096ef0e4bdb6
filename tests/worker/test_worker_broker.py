"""What the Redis broker holds (worker.broker): the task ids of queued messages and of recently
delivered, unacknowledged ones, read from a real Redis in kombu's layout, as the Celery
transport of the outbox reports them to the reaper."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
import redis
from kombu import Connection

from service.outbox import QUEUES, RUN_CHUNK_TASK, TASKS
from service.settings import Settings
from worker.broker import redis_task_ids
from worker.celery_app import CeleryTransport

pytestmark = pytest.mark.integration

#: A Redis database of its own (the Celery tests use 3, the e2e stack 5).
REDIS_URL = "redis://127.0.0.1:6379/7"


@pytest.fixture()
def broker() -> Iterator[redis.Redis]:
    client = redis.Redis.from_url(REDIS_URL, socket_connect_timeout=2)
    try:
        client.ping()
    except redis.RedisError:
        pytest.fail(f"Redis not reachable at {REDIS_URL}")
    client.flushdb()
    yield client
    client.flushdb()
    client.close()


def _send(transport: CeleryTransport, run: str, chunk: int, attempt: int) -> str:
    payload = {"run_id": run, "chunk": chunk, "attempt": attempt}
    task_id = TASKS[RUN_CHUNK_TASK].task_id(payload)
    transport.send(RUN_CHUNK_TASK, {"run_id": run, "chunk": chunk}, task_id=task_id,
                   queue=TASKS[RUN_CHUNK_TASK].queue, attempt=attempt)
    return task_id


def test_queued_and_delivered_messages_are_held_and_flushed_ones_are_not(
        broker: redis.Redis) -> None:
    transport = CeleryTransport(Settings(broker_url=REDIS_URL, heartbeat_timeout_s=10.0))
    first = _send(transport, "r1", 0, 1)
    second = _send(transport, "r2", 3, 2)
    assert transport.in_flight() == {first, second}
    # a worker takes one message and has not acknowledged it yet: still held
    with Connection(REDIS_URL) as conn:
        queue = conn.SimpleQueue(TASKS[RUN_CHUNK_TASK].queue)
        message = queue.get(timeout=5)
        assert message.headers["id"] == first
        assert broker.llen(TASKS[RUN_CHUNK_TASK].queue) == 1 and broker.hlen("unacked") == 1
        assert transport.in_flight() == {first, second}
        # delivered longer ago than the heartbeat timeout and never claimed: a dead
        # worker's reservation, which does not count as held
        assert redis_task_ids(REDIS_URL, QUEUES, unacked_max_age_s=0.0) == {second}
        message.ack()
        queue.close()
    assert transport.in_flight() == {second}
    broker.flushall()
    assert transport.in_flight() == frozenset()


def test_a_broker_that_cannot_be_asked_tells_nothing() -> None:
    down = CeleryTransport(Settings(broker_url="redis://127.0.0.1:1/0"))
    started = time.monotonic()
    assert down.in_flight() is None
    assert time.monotonic() - started < 10
    assert CeleryTransport(Settings(broker_url="amqp://guest@127.0.0.1//")).in_flight() is None

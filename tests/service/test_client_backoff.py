"""The client's retry and polling rules in isolation: ``Retry-After`` in both of its forms,
the policy's limits and its environment variables, the typed error of each status, and the
growing poll interval of the waits."""

from __future__ import annotations

import itertools
import time
from datetime import UTC, datetime
from typing import Any

import httpx
import pytest

from service.client import (
    ApiError,
    ClientConfigError,
    Conflict,
    HypodynClient,
    HypodynError,
    NotFound,
    RetryPolicy,
    ServerError,
    ServerUnavailable,
    ValidationFailed,
    error_for,
    retry_after_s,
)

pytestmark = pytest.mark.unit


def test_retry_after_in_seconds_or_as_an_http_date() -> None:
    now = datetime(2026, 12, 17, 20, 0, 0, tzinfo=UTC)
    assert retry_after_s(httpx.Response(503, headers={"Retry-After": "7"})) == 7.0
    date = "Thu, 17 Dec 2026 20:00:30 GMT"
    assert retry_after_s(httpx.Response(503, headers={"Retry-After": date}), now) == 30.0
    past = "Thu, 17 Dec 2026 19:00:00 GMT"
    assert retry_after_s(httpx.Response(503, headers={"Retry-After": past}), now) == 0.0
    assert retry_after_s(httpx.Response(503, headers={"Retry-After": "soon"})) is None
    assert retry_after_s(httpx.Response(503)) is None


def test_policy_limits_and_environment() -> None:
    with pytest.raises(ValueError, match=r"RetryPolicy.attempts must be at least 1, not 0"):
        RetryPolicy(attempts=0)
    with pytest.raises(ValueError, match=r"RetryPolicy.deadline_s must be a number ≥ 0"):
        RetryPolicy(deadline_s=float("nan"))
    assert RetryPolicy.from_env({}) == RetryPolicy()
    assert RetryPolicy.from_env({"HYPODYN_CLIENT_RETRY_ATTEMPTS": "3",
                                 "HYPODYN_CLIENT_RETRY_DEADLINE_S": "2.5"}) == RetryPolicy(
        attempts=3, deadline_s=2.5)
    with pytest.raises(ClientConfigError, match=r"^HYPODYN_CLIENT_RETRY_DEADLINE_S: not a "
                                                r"number: 'x'$"):
        RetryPolicy.from_env({"HYPODYN_CLIENT_RETRY_DEADLINE_S": "x"})
    with pytest.raises(ClientConfigError, match=r"attempts must be at least 1, not -1 \(from "):
        RetryPolicy.from_env({"HYPODYN_CLIENT_RETRY_ATTEMPTS": "-1"})


def test_each_status_has_its_typed_error() -> None:
    assert type(error_for(404, "study not found")) is NotFound
    assert type(error_for(409, "busy")) is Conflict
    assert type(error_for(503, "down")) is ServerUnavailable
    assert type(error_for(500, "bug")) is ServerError
    assert type(error_for(418, "teapot")) is ApiError
    assert HypodynError is ApiError
    invalid = error_for(422, [{"loc": "spec.space", "msg": "unknown"}], method="POST",
                        path="/api/v1/studies")
    assert isinstance(invalid, ValidationFailed)
    assert invalid.problems == [{"loc": "spec.space", "msg": "unknown"}]
    assert str(invalid) == "HTTP 422 (POST /api/v1/studies): spec.space: unknown"


def test_waits_poll_less_and_less_often_up_to_the_cap() -> None:
    calls: list[float] = []

    def fetch() -> dict[str, Any]:
        calls.append(time.monotonic())
        return {"state": "done" if len(calls) == 8 else "running"}

    with HypodynClient("http://127.0.0.1:9", "token") as hd:
        hd._poll(fetch, lambda s: s["state"] == "done", "study x", timeout=30, poll=0.05,
                 max_poll=0.25)
        gaps = [b - a for a, b in itertools.pairwise(calls)]
        assert len(gaps) == 7
        assert 0.04 <= gaps[0] < 0.15, gaps  # 0.05 s ± 20 % (and the machine's load)
        assert all(0.2 <= g < 0.5 for g in gaps[-3:]), gaps  # ×1.5 each, capped at 0.25 s

        calls.clear()
        t0 = time.monotonic()
        with pytest.raises(TimeoutError, match=r"^study x still running after 0.3 s$"):
            hd._poll(fetch, lambda s: False, "study x", timeout=0.3, poll=0.05, max_poll=1.0)
        assert 0.3 <= time.monotonic() - t0 < 0.6  # the last sleep stops at the deadline


def test_a_request_that_cannot_be_sent_is_not_retried() -> None:
    t0 = time.monotonic()
    with HypodynClient("htp://127.0.0.1:9", "token") as hd, \
            pytest.raises(ServerUnavailable, match=r"^no answer \(GET /api/v1/designs\): cannot "
                                                   r"reach htp://127.0.0.1:9: UnsupportedProtocol"):
        hd.designs()
    assert time.monotonic() - t0 < 0.5  # one try, no backoff

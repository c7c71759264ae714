"""Property-based fuzzing of the API against its own OpenAPI schema: no request gets a 5xx.

Schemathesis generates requests from ``/openapi.json``, valid and invalid ones,
for every operation, with the API token (test_auth checks the door itself);
they go to a live app (lifespan running, no vehicles), so
planning runs in its worker pool and submissions meet the empty fleet. A 503
is the server's word that it cannot serve now (it is never expected here, and
fails the test like any other 5xx).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, settings

from server.app import create_app
from server.settings import Settings

SKIP = {"/api/v1/live"}
"""An endless stream by design (its parameters are checked in test_live_api)."""


@pytest.fixture(scope="module")
def live_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    from tests.server.conftest import free_udp_port, open_client

    tmp = tmp_path_factory.mktemp("fuzz")
    app_settings = Settings(
        mavlink=[f"udpin:127.0.0.1:{free_udp_port()}"], data_dir=tmp, plan_time_limit_s=0.5
    )
    with open_client(app_settings, raise_server_exceptions=False) as client:
        yield client


schema = schemathesis.openapi.from_dict(create_app(Settings()).openapi())  # opens nothing


@pytest.mark.slow
@schema.parametrize()
@settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_request_gets_a_server_error(case: Any, live_client: TestClient) -> None:
    if case.path in SKIP:
        return
    kwargs = case.as_transport_kwargs(base_url="http://testserver")
    body: dict[str, Any] = {}
    if "json" in kwargs:
        body["json"] = kwargs["json"]
    elif kwargs.get("data") is not None:
        body["content"] = kwargs["data"]
    reply = live_client.request(
        kwargs["method"],
        kwargs["url"],
        params=kwargs.get("params"),
        headers={  # with the API token, so that the requests get past the door
            **(kwargs.get("headers") or {}),
            "Authorization": live_client.headers["Authorization"],
        },
        timeout=30,
        **body,
    )
    assert reply.status_code < 500, (case.method, case.formatted_path, kwargs, reply.text)

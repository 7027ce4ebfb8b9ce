"""Property-based checks of the OpenAPI document (schemathesis), authenticated as the
administrator over API token: no 5xx from any generated request, and every response
conforms to the schema. Bounded (a few examples per operation) so the suite stays fast.

Not generated: creating a session and previewing one (each spawns a loop process or runs a
full simulation; they have their own tests), and the login route (its rate limiter would
lock the test's own user out, which is its job)."""

from __future__ import annotations

from pathlib import Path

import schemathesis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import response_schema_conformance

from tests._server import PATIENT, bearer, build_app, do_setup, login

EXAMPLES_PER_OPERATION = 8
SKIPPED = {("POST", "/api/v1/sessions"), ("POST", "/api/v1/sessions/preview"),
           ("POST", "/api/v1/auth/login"), ("POST", "/api/v1/setup"),
           ("POST", "/api/v1/auth/logout")}


def test_openapi_fuzz_no_server_errors_and_schema_conformance(tmp_path: Path) -> None:
    app = build_app(tmp_path)
    with TestClient(app) as client:
        do_setup(client, app)
        auth = bearer(client, login(client, "admin"))
        client.post("/api/v1/patients", json=PATIENT, headers=auth).raise_for_status()
        schema = schemathesis.openapi.from_asgi("/openapi.json", app)
        ran = 0
        for result in schema.get_all_operations():
            op = result.ok()
            if (op.method.upper(), op.path) in SKIPPED:
                continue

            @given(case=op.as_strategy())
            @settings(max_examples=EXAMPLES_PER_OPERATION, deadline=None, database=None,
                      derandomize=True, suppress_health_check=list(HealthCheck))
            def check(case: schemathesis.Case) -> None:
                case.call_and_validate(headers=auth, checks=[not_a_server_error,
                                                             response_schema_conformance])

            check()
            ran += 1
        assert ran >= 25

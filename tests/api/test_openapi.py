"""The exported OpenAPI document: deterministic, checked in, and it documents auth and problems."""

from __future__ import annotations

from pathlib import Path

from utm.api.openapi import export_openapi
from utm.cli.schemas import render

CHECKED_IN = Path(__file__).resolve().parents[2] / "schemas" / "openapi.json"


def test_export_is_deterministic_and_matches_the_checked_in_file() -> None:
    first = render(export_openapi()["openapi.json"])
    assert first == render(export_openapi()["openapi.json"])
    assert first == CHECKED_IN.read_text(encoding="utf-8"), "run `make schemas`"


def test_every_route_but_healthz_requires_the_bearer_key_and_documents_problems() -> None:
    doc = export_openapi()["openapi.json"]
    assert doc["components"]["securitySchemes"]["ApiKey"] == {
        "type": "http",
        "scheme": "bearer",
        "description": doc["components"]["securitySchemes"]["ApiKey"]["description"],
    }
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            if path in ("/healthz", "/.well-known/jwks.json", "/v1/certifications/revoked"):  # public by design
                assert "security" not in op
                continue
            assert op["security"] == [{"ApiKey": []}], (method, path)
            for status in ("401", "422"):
                content = op["responses"][status]["content"]
                assert list(content) == ["application/problem+json"], (method, path, status)

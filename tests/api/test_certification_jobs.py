"""``/v1/certifications/jobs`` through the real app: 202 and Location, progress, outcome, cancel, errors."""

from __future__ import annotations

import datetime as dt
import time
from typing import Any

from sqlalchemy import func, select

from utm.registry.models import Certificate, CertificateBatch
from utm.signing.verify_batch import verify_document

from .conftest import LINK_B, UAV_A, Api


def _register(api: Api, ids: list[str], *, link: bool = True) -> None:
    for vid in ids:
        r = api.client.post("/v1/vehicles", json={"id": vid, "kind": "uav", **UAV_A}, headers=api.auth("operator"))
        assert r.status_code == 201, r.text
        if link:
            r = api.client.post(f"/v1/vehicles/{vid}/links", json=LINK_B, headers=api.auth("operator"))
            assert r.status_code == 201, r.text


def _wait_ended(api: Api, url: str, timeout: float = 30.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        r = api.client.get(url, headers=api.auth("auditor"))
        assert r.status_code == 200, r.text
        body: dict[str, Any] = r.json()
        if body["status"] not in ("queued", "running"):
            return body
        assert time.monotonic() < deadline, f"job still {body['status']} after {timeout} s"
        time.sleep(0.05)


def test_a_fleet_job_is_accepted_at_once_and_certifies_every_pair(api: Api) -> None:
    ids = [f"j{k}" for k in range(8)]
    _register(api, ids)
    r = api.client.post(
        "/v1/certifications/jobs", json={"vehicle_ids": ids, "validity_s": 3600}, headers=api.auth("authority")
    )
    assert r.status_code == 202, r.text
    job = r.json()
    assert r.headers["Location"] == job["self_url"] == f"/v1/certifications/jobs/{job['id']}"
    assert job["status"] in ("queued", "running") and job["vehicles"] == 8
    assert job["formula"]["name"] == "utm/held-age-bound"
    done = _wait_ended(api, job["self_url"])
    assert done["status"] == "succeeded", done
    assert (done["pairs_total"], done["pairs_done"], done["progress"]) == (56, 56, 1.0)
    assert done["result"]["issued"] == 56 and done["error"] is None
    with api.session() as s:
        assert s.scalar(select(func.count()).select_from(Certificate)) == 56
        # one batch (format 2): no JWS per row, one signature for the batch
        assert s.scalar(select(func.count()).select_from(Certificate).where(Certificate.jws.is_not(None))) == 0
        (batch,) = s.scalars(select(CertificateBatch))
        assert batch.jws is not None and batch.certificates == 56
        cert_id = s.scalars(select(Certificate.id)).first()
    r = api.client.get(f"/v1/certifications/{cert_id}/jws", headers=api.auth("authority"))
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/json")
    assert r.json()["format"] == 2 and r.json()["id"] == cert_id
    one = api.client.get(f"/v1/certifications/{cert_id}", headers=api.auth("authority")).json()
    assert one["jws"] is None and one["inputs"]["ownship_version"] == 1 and len(one["inputs_hash"]) == 64
    assert one["formula"]["tau_dm_meaning"] is not None  # the batch's
    jwks = api.client.get("/.well-known/jwks.json").json()
    verdict = verify_document(r.text, jwks, at=dt.datetime.now(dt.UTC))
    assert verdict.valid, verdict.reason
    listed = api.client.get("/v1/certifications/jobs", headers=api.auth("authority")).json()
    assert [j["id"] for j in listed] == [job["id"]]
    # ended: cancelling it now is a conflict, and changes nothing
    r = api.client.post(f"{job['self_url']}/cancel", headers=api.auth("authority"))
    assert r.status_code == 409 and r.headers["content-type"].startswith("application/problem+json")
    assert _wait_ended(api, job["self_url"])["status"] == "succeeded"


def test_bad_job_requests_are_refused_before_anything_is_queued(api: Api) -> None:
    _register(api, ["k1", "k2"])
    _register(api, ["nolink"], link=False)
    auth = api.auth("authority")
    cases = [
        ({"vehicle_ids": ["k1", "ghost"]}, auth, 404),
        ({"vehicle_ids": ["k1", "nolink"]}, auth, 422),
        ({"vehicle_ids": ["k1", "k1"]}, auth, 422),
        ({"vehicle_ids": ["k1"]}, auth, 422),
        ({"vehicle_ids": ["k1", "k2"], "formula": "quan-fu-cai-2022/theorem-2", "n_max": 3}, auth, 422),
        ({"vehicle_ids": ["k1", "k2"]}, api.auth("operator"), 403),
        ({"vehicle_ids": ["k1", "k2"]}, {}, 401),
    ]
    for body, headers, status in cases:
        r = api.client.post("/v1/certifications/jobs", json=body, headers=headers)
        assert r.status_code == status, (body, r.text)
        assert r.headers["content-type"].startswith("application/problem+json")
    assert api.client.get("/v1/certifications/jobs", headers=auth).json() == []
    assert api.client.get("/v1/certifications/jobs/nope", headers=auth).status_code == 404
    assert api.client.post("/v1/certifications/jobs/nope/cancel", headers=auth).status_code == 404
    assert api.client.get("/v1/certifications/jobs", headers=api.auth("operator")).status_code == 403

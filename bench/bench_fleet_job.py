"""Benchmark: fleet certification as a background job on PostgreSQL, against the synchronous path.

Issue 15's target: 1,000 vehicles (999,000 directed pairs) certified on
PostgreSQL as a job in under 30 s.  One run, through the real service (the app
of ``utm serve`` with its lifespan, its signing keyring and its job worker,
driven in-process over ASGI), two fleets seeded alike so that neither run
supersedes the other's rows:

- **baseline**: ``POST /v1/certifications/fleet``, the synchronous path (one
  request holds its worker and its transaction until the 999,000 rows are in);
- **job**: ``POST /v1/certifications/jobs`` (202 at once), then the job's
  progress polled until it succeeds; the seconds are from the POST to the
  outcome, as a client sees them.  While the job runs, single-pair
  ``POST /v1/certifications`` of vehicles outside the fleet measure whether the
  service still answers writes.

Every certificate is signed, as the service always does: the synchronous route
signs each one (format 1, an ES256 JWS per row), the job signs its batch once
(format 2, docs/certificates.md).  ``--unsigned`` measures the registry writes
alone (``certify_fleet_bulk`` without a signer, directly, sync vs the job runner,
format 1).  ``--formats`` runs the job runner twice on fleets seeded alike, both
signed: format 1 (compact rows off, a JWS per row: the job as it was) as the
baseline, then format 2 (compact rows, vectorised leaves, one signature), then,
as a diagnostic of where format 2's time goes, format 2 again after dropping
the certificate rows' three foreign keys in the throw-away schema.

    .venv/bin/python bench/bench_fleet_job.py [--n 1000] [--postgres-url URL] [--unsigned | --formats]

PostgreSQL defaults to ``UTM_TEST_POSTGRES_URL``; each run uses a fresh schema
and drops it.  Writes bench/results/fleet_job.json (fleet_job_unsigned.json,
fleet_job_formats.json).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from _common import machine, write_results
from bench_registry import postgres_engine, seed
from fastapi.testclient import TestClient
from sqlalchemy import Engine, func, select

from utm.api import create_app
from utm.registry import jobs, keys
from utm.registry.batches import certificate_document
from utm.registry.certification import certify_fleet_bulk
from utm.registry.db import session_factory, unit_of_work, upgrade_to_head
from utm.registry.job_runner import FleetJobRunner
from utm.registry.models import Certificate
from utm.registry.radius_policy import DEFAULT_CHOICE
from utm.settings import Settings
from utm.signing import keyring
from utm.signing.jws import KeyringSigner
from utm.signing.verify_batch import verify_document

RESULTS = Path(__file__).parent / "results" / "fleet_job.json"
UNSIGNED_RESULTS = Path(__file__).parent / "results" / "fleet_job_unsigned.json"
FORMATS_RESULTS = Path(__file__).parent / "results" / "fleet_job_formats.json"
DAY = dt.timedelta(days=1)


def _count(engine: Engine, prefix: str) -> int:
    with unit_of_work(session_factory(engine)) as s:
        return int(
            s.scalar(select(func.count()).select_from(Certificate).where(Certificate.ownship_id.like(f"{prefix}%")))
            or 0
        )


def run_service(engine: Engine, url: str, args: argparse.Namespace) -> dict[str, Any]:
    """Both paths through the real app: signed certificates, the job worker of the lifespan."""
    upgrade_to_head(engine)
    sync_ids = seed(engine, args.n, "a", seed=7)
    job_ids = seed(engine, args.n, "j", seed=7)
    probe_ids = seed(engine, 2, "p", seed=8)
    with unit_of_work(session_factory(engine)) as s:
        _, secret = keys.create_api_key(s, role="authority", label="bench")
    auth = {"Authorization": f"Bearer {secret}"}
    out: dict[str, Any] = {"backend": "postgresql", "vehicles": args.n, "signed": True}
    with tempfile.TemporaryDirectory(prefix="utm-bench-job-") as d:
        settings = Settings(data_dir=Path(d), database_url=url, rate_limit="off")
        with TestClient(create_app(settings), raise_server_exceptions=True) as client:
            t0 = time.perf_counter()
            r = client.post("/v1/certifications/fleet", json={"vehicle_ids": sync_ids}, headers=auth)
            sync_s = time.perf_counter() - t0
            assert r.status_code == 201, r.text
            out.update(baseline_sync_status=201, baseline_sync_s=sync_s, pairs=r.json()["issued"])

            probes: list[float] = []
            stop = threading.Event()

            def probe() -> None:  # single-pair writes while the job runs
                k = 0
                while not stop.is_set():
                    pair = (probe_ids[k % 2], probe_ids[(k + 1) % 2])
                    t = time.perf_counter()
                    p = client.post(
                        "/v1/certifications", json={"ownship_id": pair[0], "obstacle_id": pair[1]}, headers=auth
                    )
                    probes.append(time.perf_counter() - t)
                    assert p.status_code == 201, p.text
                    k += 1
                    stop.wait(0.5)

            t0 = time.perf_counter()
            r = client.post("/v1/certifications/jobs", json={"vehicle_ids": job_ids}, headers=auth)
            accepted_s = time.perf_counter() - t0
            assert r.status_code == 202, r.text
            url_job = r.headers["Location"]
            prober = threading.Thread(target=probe, daemon=True)
            prober.start()
            samples: list[tuple[float, int]] = []
            while True:
                body = client.get(url_job, headers=auth).json()
                samples.append((time.perf_counter() - t0, body["pairs_done"]))
                if body["status"] not in ("queued", "running"):
                    break
                time.sleep(0.25)
            job_s = time.perf_counter() - t0
            stop.set()
            prober.join()
            assert body["status"] == "succeeded", body
            out.update(
                job_accepted_status=202,
                job_accepted_s=accepted_s,
                job_s=job_s,
                job_pairs=body["result"]["issued"],
                job_over_baseline=job_s / sync_s,
                job_target_s=30.0,
                job_progress_samples=len(samples),
                job_progress_first_nonzero_s=next((t for t, done in samples if done > 0), None),
                single_certifications_during_job=len(probes),
                single_certification_during_job_p50_ms=1e3 * statistics.median(probes) if probes else None,
                single_certification_during_job_max_ms=1e3 * max(probes) if probes else None,
            )
    out["rows_sync"] = _count(engine, "a")
    out["rows_job"] = _count(engine, "j")
    return out


def run_unsigned(engine: Engine, args: argparse.Namespace) -> dict[str, Any]:
    """The registry writes alone: ``certify_fleet_bulk`` in one transaction vs the job runner, no signing."""
    upgrade_to_head(engine)
    factory = session_factory(engine)
    sync_ids = seed(engine, args.n, "a", seed=7)
    job_ids = seed(engine, args.n, "j", seed=7)
    t0 = time.perf_counter()
    with unit_of_work(factory) as s:
        done = certify_fleet_bulk(s, vehicle_ids=sync_ids, issued_by="bench", validity=DAY)
    sync_s = time.perf_counter() - t0
    runner = FleetJobRunner(factory, worker="bench")
    t0 = time.perf_counter()
    with unit_of_work(factory) as s:
        job_id = jobs.submit(s, vehicle_ids=job_ids, issued_by="bench", validity=DAY, formula=DEFAULT_CHOICE).id
    runner.run_pending()
    job_s = time.perf_counter() - t0
    with unit_of_work(factory) as s:
        job = jobs.get_job(s, job_id=job_id)
        assert job.status == "succeeded", (job.status, job.error)
    return {
        "backend": "postgresql",
        "vehicles": args.n,
        "signed": False,
        "pairs": done.issued,
        "baseline_sync_s": sync_s,
        "job_s": job_s,
        "job_over_baseline": job_s / sync_s,
        "job_target_s": 30.0,
        "rows_per_s_sync": done.issued / sync_s,
        "rows_per_s_job": done.issued / job_s,
    }


_ROW_FOREIGN_KEYS = (
    "fk_certificates_ownship_id_vehicles",
    "fk_certificates_obstacle_id_vehicles",
    "fk_certificates_batch_id_certificate_batches",
)


def _timed_job(factory: Any, ids: list[str], *, signer: Any, batch: bool) -> tuple[float, int, float]:
    """Seconds from submitting the job to its outcome, rows issued, and the client CPU seconds spent."""
    runner = FleetJobRunner(factory, worker="bench", signer=lambda: signer, batch=batch)
    cpu0, t0 = time.process_time(), time.perf_counter()
    with unit_of_work(factory) as s:
        job_id = jobs.submit(s, vehicle_ids=ids, issued_by="bench", validity=DAY, formula=DEFAULT_CHOICE).id
    runner.run_pending()
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    with unit_of_work(factory) as s:
        job = jobs.get_job(s, job_id=job_id)
        assert job.status == "succeeded", (job.status, job.error)
        return wall, int(job.issued or 0), cpu


def run_formats(engine: Engine, args: argparse.Namespace) -> dict[str, Any]:
    """The job runner signed, format 1 (a JWS per row) as the baseline, then format 2 (one per batch)."""
    upgrade_to_head(engine)
    factory = session_factory(engine)
    old_ids = seed(engine, args.n, "a", seed=7)
    new_ids = seed(engine, args.n, "j", seed=7)
    with tempfile.TemporaryDirectory(prefix="utm-bench-formats-") as d:
        keyring.init(Path(d) / "keys")
        signer = KeyringSigner(Path(d) / "keys", issuer="urn:utm:bench").signer()
        loads = [os.getloadavg()[0]]
        old_s, old_n, old_cpu = _timed_job(factory, old_ids, signer=signer, batch=False)
        loads.append(os.getloadavg()[0])
        new_s, new_n, new_cpu = _timed_job(factory, new_ids, signer=signer, batch=True)
        loads.append(os.getloadavg()[0])
        jwks = keyring.load(Path(d) / "keys").jwks()
        # diagnostic only, in this throw-away schema: the same job without the rows' foreign keys, to
        # say what their per-row checks cost (the service never runs without them)
        diag_ids = seed(engine, args.n, "x", seed=7)
        with engine.begin() as conn:
            for fk in _ROW_FOREIGN_KEYS:
                conn.exec_driver_sql(f"ALTER TABLE certificates DROP CONSTRAINT {fk}")
        diag_s, diag_n, _ = _timed_job(factory, diag_ids, signer=signer, batch=True)
        loads.append(os.getloadavg()[0])
    assert old_n == new_n == diag_n == _count(engine, "a") == _count(engine, "j")
    with unit_of_work(factory) as s:  # one certificate's format 2 document, as /jws builds it
        cert = s.scalars(select(Certificate).where(Certificate.ownship_id == new_ids[-1]).limit(1)).one()
        t0 = time.perf_counter()
        doc = json.dumps(certificate_document(s, cert))
        doc_ms = 1e3 * (time.perf_counter() - t0)
        verdict = verify_document(doc, jwks, at=cert.issued_at)
        assert verdict.valid, verdict.reason
    return {
        "backend": "postgresql",
        "vehicles": args.n,
        "signed": True,
        "pairs": new_n,
        "baseline_format1_job_s": old_s,
        "baseline_format1_client_cpu_s": old_cpu,
        "format2_job_s": new_s,
        "format2_client_cpu_s": new_cpu,
        "speedup": old_s / new_s,
        "format2_us_per_pair": 1e6 * new_s / new_n,
        "job_target_s": 30.0,
        "target_met": new_s < 30.0,
        "load_average_1min_before_between_after": loads,
        "diagnostic_format2_without_row_foreign_keys_s": diag_s,
        "diagnostic_foreign_keys_dropped": list(_ROW_FOREIGN_KEYS),
        "format2_document_bytes": len(doc),
        "format2_document_build_ms": doc_ms,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="vehicles per fleet (n * (n - 1) directed pairs)")
    parser.add_argument("--postgres-url", default=os.environ.get("UTM_TEST_POSTGRES_URL"))
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--unsigned", action="store_true", help="registry writes only, no signing, no API")
    mode.add_argument("--formats", action="store_true", help="the job, format 1 vs format 2, both signed")
    args = parser.parse_args()
    if not args.postgres_url:
        print("bench_fleet_job: skipped, it needs PostgreSQL (--postgres-url or UTM_TEST_POSTGRES_URL)")
        return
    load = list(os.getloadavg())
    with postgres_engine(args.postgres_url) as (engine, _):
        url = engine.url.render_as_string(hide_password=False)
        if args.formats:
            run = run_formats(engine, args)
        else:
            run = run_unsigned(engine, args) if args.unsigned else run_service(engine, url, args)
    flag = " --unsigned" if args.unsigned else " --formats" if args.formats else ""
    doc = {
        "benchmark": "fleet_job" + flag.replace(" --", "_"),
        "note": "wall seconds; baseline in the same run, on a fleet seeded alike",
        "command": f"bench/bench_fleet_job.py --n {args.n}{flag}",
        "machine": machine(load),
        "run": run,
    }
    print(doc)
    write_results(UNSIGNED_RESULTS if args.unsigned else FORMATS_RESULTS if args.formats else RESULTS, doc)


if __name__ == "__main__":
    main()

"""``/v1/certifications/jobs``: fleet certification as a background job.

``POST`` answers ``202 Accepted`` with the job and its ``Location`` at once; a worker of
the service runs it (:mod:`utm.registry.job_runner`).  ``GET .../{id}`` shows its status
and progress, ``POST .../{id}/cancel`` stops it.  The job's certificates are committed
together with its outcome: a job that fails or is cancelled changes nothing.

Authority and admin submit and cancel; they and the auditor read.  The request is the
one of ``POST /v1/certifications/fleet``; its vehicles are checked when it is submitted
(404 for an unknown one, 422 for one that lacks a parameter or a declared link), so a
job fails later only if the registry changed meanwhile.
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, BackgroundTasks, Path, Response

from utm.api.auth import Principal, require_role
from utm.api.deps import PrincipalDep, ServicesDep, SessionDep, WriteSessionDep
from utm.api.formula import Formula
from utm.api.models import FleetCertificationRequest
from utm.api.models_jobs import JobError, JobOut, JobResult
from utm.api.problems import PROBLEM_RESPONSES
from utm.api.state import Services
from utm.registry import jobs
from utm.registry.models import CertificationJob
from utm.registry.snapshot import load_fleet

__all__ = ["router"]

router = APIRouter(prefix="/v1/certifications/jobs", tags=["certifications"], responses=PROBLEM_RESPONSES)

JobIdPath = Annotated[str, Path(min_length=1, max_length=64)]


def _job_out(row: CertificationJob, services: Services) -> JobOut:
    order = jobs.order_of(row)
    done, total, cancel_at = row.pairs_done, row.pairs_total, row.cancel_requested_at
    local = None if services.jobs is None or row.status != "running" else services.jobs.local_progress(row.id)
    if local is not None:  # fresher than the row (on SQLite the row is written only when the job ends)
        done, total = local.pairs_done, local.pairs_total if local.pairs_total is not None else total
        if local.cancel_requested and cancel_at is None:
            cancel_at = dt.datetime.now(dt.UTC)
    error = None if row.error is None else JobError(field=row.error_field or "job", detail=row.error)
    result = None
    if row.status == "succeeded" and row.issued_at is not None and row.expires_at is not None:
        result = JobResult(
            issued=row.issued or 0,
            superseded=row.superseded or 0,
            issued_at=row.issued_at,
            expires_at=row.expires_at,
            details="/v1/certifications?vehicle_id=<id>&as_role=ownship",
        )
    return JobOut(
        id=row.id,
        status=row.status,
        vehicles=row.vehicles,
        pairs_total=total,
        pairs_done=done,
        progress=None if not total else min(1.0, done / total),
        attempts=row.attempts,
        issued_by=row.issued_by,
        phase=order.phase,
        validity_s=order.validity.total_seconds(),
        formula=Formula.of(order.formula.info),
        created_at=row.created_at,
        started_at=row.started_at,
        finished_at=row.finished_at,
        cancel_requested_at=cancel_at,
        error=error,
        result=result,
        self_url=f"{router.prefix}/{row.id}",
    )


def _issuer(principal: Principal) -> None:
    require_role(principal, "authority", "admin")


@router.post(
    "",
    status_code=202,
    summary="Certify every directed pair among vehicles, as a background job (authority, admin)",
)
def submit_fleet_job(
    body: FleetCertificationRequest,
    principal: PrincipalDep,
    session: WriteSessionDep,
    services: ServicesDep,
    response: Response,
    background: BackgroundTasks,
) -> JobOut:
    """Queue the certification and answer at once; follow ``Location`` (or ``self_url``) for its progress."""
    _issuer(principal)
    choice = body.formula_choice()
    load_fleet(session, body.vehicle_ids)  # unknown vehicles 404, incomplete ones 422, before anything is queued
    row = jobs.submit(
        session,
        vehicle_ids=body.vehicle_ids,
        issued_by=principal.key_id,
        validity=dt.timedelta(seconds=body.validity_s),
        phase=body.phase,
        formula=choice,
    )
    if services.jobs is not None:
        background.add_task(services.jobs.wake)  # after the commit, so the worker finds the job
    out = _job_out(row, services)
    response.headers["Location"] = out.self_url
    return out


@router.get("", summary="The newest fleet certification jobs (authority, admin, auditor)")
def list_jobs(principal: PrincipalDep, session: SessionDep, services: ServicesDep) -> list[JobOut]:
    """The 100 newest jobs, newest first (an authority key sees its own)."""
    require_role(principal, "authority", "admin", "auditor")
    mine = principal.key_id if principal.role == "authority" else None
    return [_job_out(r, services) for r in jobs.list_jobs(session, issued_by=mine)]


@router.get("/{job_id}", summary="A fleet certification job: status and progress (authority, admin, auditor)")
def get_job(job_id: JobIdPath, principal: PrincipalDep, session: SessionDep, services: ServicesDep) -> JobOut:
    """The job's status, rows written so far, and its outcome once it has ended."""
    require_role(principal, "authority", "admin", "auditor")
    return _job_out(jobs.get_job(session, job_id=job_id), services)


@router.post("/{job_id}/cancel", status_code=202, summary="Stop a fleet certification job (authority, admin)")
def cancel_job(job_id: JobIdPath, principal: PrincipalDep, session: WriteSessionDep, services: ServicesDep) -> JobOut:
    """A queued job is cancelled at once; a running one stops at its next chunk and writes nothing.

    409 if the job has already ended.
    """
    _issuer(principal)
    row = jobs.get_job(session, job_id=job_id)
    if row.status == "running" and services.jobs is not None and services.jobs.cancel(job_id):
        # Running here: stopped through memory (on SQLite the job holds the one writer, so no row is written).
        return _job_out(row, services)
    return _job_out(jobs.request_cancel(session, job_id=job_id), services)

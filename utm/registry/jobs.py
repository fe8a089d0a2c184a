"""Fleet certification jobs: submit, claim, report progress, cancel, finish.

A fleet certification of 1,000 vehicles writes 999,000 rows; asked for over
the API it is a job (``202 Accepted``) that a worker runs in the background
(:mod:`utm.registry.job_runner`).  The job row is the contract between the
API process that accepted it and whichever worker runs it:

- ``queued`` -> ``running`` by a compare-and-set :func:`claim_next` (so two
  workers never run one job), then ``succeeded``, ``failed`` or ``cancelled``.
- The certificates and the job's final state are written in **one**
  transaction: a job that fails or is cancelled (or whose worker dies) writes
  no certificate and supersedes none.
- A running job's worker renews ``heartbeat_at`` (with ``pairs_done``) in short
  transactions of their own; a job whose heartbeat is older than ``stale_after``
  is claimed again by another worker (its first attempt's transaction died with
  its connection, so running it again is safe), at most :data:`MAX_ATTEMPTS` times.
- Cancelling a queued job ends it at once; a running one is asked to stop
  (``cancel_requested_at``) and stops at its next chunk.

Repositories never commit.
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from utm.errors import ConflictError, DomainError, NotFoundError
from utm.registry._common import check_id, now_utc
from utm.registry.models import PHASES, CertificationJob
from utm.registry.radius_policy import FormulaChoice

__all__ = [
    "FINAL_STATUSES",
    "MAX_ATTEMPTS",
    "MAX_JOB_VEHICLES",
    "Heartbeat",
    "JobOrder",
    "claim_next",
    "finish",
    "get_job",
    "heartbeat",
    "list_jobs",
    "order_of",
    "request_cancel",
    "submit",
]

FINAL_STATUSES = ("succeeded", "failed", "cancelled")
MAX_ATTEMPTS = 3
"""Runs of one job at most (a job whose worker died is run again, up to this many times in all)."""
MAX_JOB_VEHICLES = 1000
"""Most vehicles in one job, as in the synchronous ``POST /v1/certifications/fleet`` (999,000 pairs)."""


@dataclass(frozen=True)
class JobOrder:
    """What a job certifies, as read back from its row."""

    vehicle_ids: tuple[str, ...]
    validity: dt.timedelta
    phase: str
    formula: FormulaChoice
    issued_by: str


def submit(
    session: Session,
    *,
    vehicle_ids: Sequence[str],
    issued_by: str,
    validity: dt.timedelta,
    phase: str = "design",
    formula: FormulaChoice,
    now: dt.datetime | None = None,
) -> CertificationJob:
    """Queue a fleet certification; checks what can be checked without reading the fleet."""
    ids = [check_id("vehicle_ids", v) for v in vehicle_ids]
    if not 2 <= len(ids) <= MAX_JOB_VEHICLES:
        raise DomainError("vehicle_ids", f"must list 2 to {MAX_JOB_VEHICLES} vehicles, got {len(ids)}")
    if len(set(ids)) != len(ids):
        raise DomainError("vehicle_ids", "an id appears more than once")
    if not isinstance(issued_by, str) or not issued_by:
        raise DomainError("issued_by", "must name the issuing key")
    if not isinstance(validity, dt.timedelta) or validity <= dt.timedelta(0):
        raise DomainError("validity", f"must be a positive duration, got {validity!r}")
    if phase not in PHASES:
        raise DomainError("phase", f"must be one of {', '.join(PHASES)}, got {phase!r}")
    job = CertificationJob(
        id=str(uuid.uuid4()),
        kind="fleet",
        status="queued",
        request={
            "vehicle_ids": ids,
            "validity_s": validity.total_seconds(),
            "phase": phase,
            "formula": {"name": formula.name, "risk_per_hour": formula.risk_per_hour, "n_max": formula.n_max},
        },
        issued_by=issued_by,
        vehicles=len(ids),
        pairs_done=0,
        attempts=0,
        created_at=now_utc(now),
    )
    session.add(job)
    session.flush()
    return job


def order_of(job: CertificationJob) -> JobOrder:
    """The job's request as typed values (the row was written by :func:`submit`)."""
    req: dict[str, Any] = job.request
    f = req["formula"]
    return JobOrder(
        vehicle_ids=tuple(req["vehicle_ids"]),
        validity=dt.timedelta(seconds=float(req["validity_s"])),
        phase=str(req["phase"]),
        formula=FormulaChoice(name=f["name"], risk_per_hour=f.get("risk_per_hour"), n_max=f.get("n_max")),
        issued_by=job.issued_by,
    )


def get_job(session: Session, *, job_id: str) -> CertificationJob:
    """The job, or :class:`NotFoundError`."""
    row = session.get(CertificationJob, job_id)
    if row is None:
        raise NotFoundError("job", job_id)
    return row


def list_jobs(session: Session, *, issued_by: str | None = None, limit: int = 100) -> list[CertificationJob]:
    """The newest jobs (of one key if ``issued_by``), newest first."""
    stmt = select(CertificationJob).order_by(CertificationJob.created_at.desc(), CertificationJob.id).limit(limit)
    if issued_by is not None:
        stmt = stmt.where(CertificationJob.issued_by == issued_by)
    return list(session.scalars(stmt))


def claim_next(
    session: Session, *, worker: str, stale_after: dt.timedelta, now: dt.datetime | None = None
) -> CertificationJob | None:
    """Take the oldest queued job, or a running one whose worker stopped beating; ``None`` if there is none.

    The take is a compare-and-set on ``(status, attempts)``, so of two workers
    that read the same candidate only one gets it.  A stale job that already
    had :data:`MAX_ATTEMPTS` runs is failed instead of run again.
    """
    t = now_utc(now)
    c = CertificationJob
    stale = t - stale_after
    candidates = session.scalars(
        select(c)
        .where(or_(c.status == "queued", (c.status == "running") & (c.heartbeat_at < stale)))
        .order_by(c.created_at, c.id)
        .limit(5)
    ).all()
    for job in candidates:
        status, attempts = job.status, job.attempts
        if attempts >= MAX_ATTEMPTS:
            values: dict[str, Any] = {
                "status": "failed",
                "finished_at": t,
                "error_field": "job",
                "error": f"its worker stopped {attempts} times (last: {job.worker}); not run again",
            }
        elif job.cancel_requested_at is not None:
            values = {"status": "cancelled", "finished_at": t}
        else:
            values = {
                "status": "running",
                "worker": worker,
                "attempts": attempts + 1,
                "started_at": t,
                "heartbeat_at": t,
                "pairs_done": 0,
            }
        done = session.execute(
            update(c).where(c.id == job.id, c.status == status, c.attempts == attempts).values(**values)
        )
        session.refresh(job)
        if int(getattr(done, "rowcount", 0) or 0) == 1 and values["status"] == "running":
            return job
    return None


@dataclass(frozen=True)
class Heartbeat:
    """What a worker learns when it renews its job: whether it still holds it and whether to stop."""

    held: bool
    cancel_requested: bool


def heartbeat(
    session: Session,
    *,
    job_id: str,
    worker: str,
    pairs_done: int,
    pairs_total: int | None,
    now: dt.datetime | None = None,
) -> Heartbeat:
    """Renew ``worker``'s hold on a running job and record its progress."""
    c = CertificationJob
    values: dict[str, Any] = {"heartbeat_at": now_utc(now), "pairs_done": pairs_done}
    if pairs_total is not None:
        values["pairs_total"] = pairs_total
    done = session.execute(update(c).where(c.id == job_id, c.worker == worker, c.status == "running").values(**values))
    held = int(getattr(done, "rowcount", 0) or 0) == 1
    asked = session.scalar(select(c.cancel_requested_at).where(c.id == job_id)) is not None
    return Heartbeat(held=held, cancel_requested=asked)


def finish(
    session: Session,
    *,
    job_id: str,
    worker: str,
    status: str,
    now: dt.datetime | None = None,
    pairs_done: int = 0,
    pairs_total: int | None = None,
    error_field: str | None = None,
    error: str | None = None,
    issued: int | None = None,
    superseded: int | None = None,
    issued_at: dt.datetime | None = None,
    expires_at: dt.datetime | None = None,
) -> bool:
    """Record a running job's outcome; ``False`` (and nothing written) if ``worker`` no longer holds it."""
    if status not in FINAL_STATUSES:
        raise DomainError("status", f"must be one of {', '.join(FINAL_STATUSES)}, got {status!r}")
    c = CertificationJob
    done = session.execute(
        update(c)
        .where(c.id == job_id, c.worker == worker, c.status == "running")
        .values(
            status=status,
            finished_at=now_utc(now),
            heartbeat_at=now_utc(now),
            pairs_done=pairs_done,
            pairs_total=pairs_total,
            error_field=error_field,
            error=error,
            issued=issued,
            superseded=superseded,
            issued_at=issued_at,
            expires_at=expires_at,
        )
    )
    return int(getattr(done, "rowcount", 0) or 0) == 1


def request_cancel(session: Session, *, job_id: str, now: dt.datetime | None = None) -> CertificationJob:
    """Cancel a queued job now, or ask a running one to stop; :class:`ConflictError` if it has ended."""
    t = now_utc(now)
    job = get_job(session, job_id=job_id)
    if job.status in FINAL_STATUSES:
        raise ConflictError(f"job {job_id!r} has already {'ended: ' + job.status}")
    c = CertificationJob
    if job.status == "queued":
        session.execute(
            update(c)
            .where(c.id == job_id, c.status == "queued")
            .values(status="cancelled", cancel_requested_at=t, finished_at=t)
        )
    session.execute(update(c).where(c.id == job_id, c.cancel_requested_at.is_(None)).values(cancel_requested_at=t))
    session.refresh(job)
    return job

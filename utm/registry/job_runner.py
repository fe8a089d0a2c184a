"""The worker that runs fleet certification jobs (:mod:`utm.registry.jobs`) in the background.

One thread per runner takes jobs one at a time (:func:`~utm.registry.jobs.claim_next`),
woken when this process queues one (:meth:`FleetJobRunner.wake`) and otherwise every
``poll_s`` (a job queued by another process, or one whose worker died).  A job runs
:func:`~utm.registry.certification.certify_fleet_bulk` (COPY on PostgreSQL) in one
transaction that also records the job's outcome, so its certificates appear all at
once or not at all.

While a job runs, a second thread renews its heartbeat with the rows written so far,
in short transactions of their own, and learns of a cancel request made by any
process; the insert stops at its next chunk.  SQLite has one writer at a time and the
job holds it, so there the heartbeat is not written: progress and cancel of a running
job are served from this process's memory (:meth:`FleetJobRunner.local_progress`,
:meth:`FleetJobRunner.cancel`), and the row is brought up to date when the job ends.

:meth:`FleetJobRunner.stop` (shutdown) aborts a running job and puts it back in the
queue, so the next start (or another worker) runs it from the beginning.
"""

from __future__ import annotations

import datetime as dt
import logging
import os
import socket
import threading
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import update
from sqlalchemy.orm import Session, sessionmaker

from utm.errors import DomainError, NotFoundError, UtmError
from utm.registry import jobs
from utm.registry.certification import certify_fleet_bulk
from utm.registry.db import unit_of_work
from utm.registry.models import CertificationJob
from utm.signing.jws import Signer

__all__ = ["FleetJobRunner", "JobStoppedError", "LocalProgress"]

logger = logging.getLogger(__name__)

Clock = Callable[[], dt.datetime]


class JobStoppedError(Exception):
    """Raised inside a running job's insert to stop it (cancelled, shutting down, or taken over)."""

    def __init__(self, why: str) -> None:
        super().__init__(why)
        self.why = why


@dataclass(frozen=True)
class LocalProgress:
    """A job running in this process: rows written so far, of how many (``None`` until the fleet is read)."""

    pairs_done: int
    pairs_total: int | None
    cancel_requested: bool


@dataclass
class _Running:
    job_id: str
    on_chunk: Callable[[str, int], None] | None = None
    pairs_done: int = 0
    pairs_total: int | None = None
    stop_why: str | None = None
    beat_stop: threading.Event = field(default_factory=threading.Event)

    def on_total(self, n: int) -> None:
        self.pairs_total = n
        self._check()

    def on_progress(self, done: int) -> None:
        self.pairs_done = done
        if self.on_chunk is not None:
            self.on_chunk(self.job_id, done)
        self._check()

    def _check(self) -> None:
        if self.stop_why is not None:
            raise JobStoppedError(self.stop_why)


def _default_worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"


class FleetJobRunner:
    """Runs queued fleet certification jobs, one at a time, in a background thread."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        signer: Callable[[], Signer | None] = lambda: None,
        worker: str | None = None,
        heartbeat_s: float = 1.0,
        stale_after: dt.timedelta = dt.timedelta(seconds=30),
        poll_s: float = 5.0,
        chunk_size: int = 5_000,
        clock: Clock = lambda: dt.datetime.now(dt.UTC),
        on_chunk: Callable[[str, int], None] | None = None,
        batch: bool = True,
    ) -> None:
        self.sessions = sessions
        self.batch = batch
        """Issue each job's certificates as one batch (format 2, one signature); ``False``: a JWS per row."""
        self.on_chunk = on_chunk
        """Told ``(job_id, rows written)`` after every chunk, in the job's thread (metrics, tests)."""
        self.signer = signer
        self.worker = worker or _default_worker()
        self.heartbeat_s = heartbeat_s
        self.stale_after = stale_after
        self.poll_s = poll_s
        self.chunk_size = chunk_size
        self.clock = clock
        bind = sessions.kw.get("bind")
        self.beats = getattr(getattr(bind, "dialect", None), "name", "") != "sqlite"
        """Heartbeats are written while a job runs (not on SQLite, whose one writer the job holds)."""
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._running: dict[str, _Running] = {}
        self.completed = 0
        """Jobs this runner has ended (any final state), for tests and metrics."""

    # -- control -------------------------------------------------------------------------

    def start(self) -> None:
        """Start the background thread (idempotent)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stopping.clear()
        self._thread = threading.Thread(target=self._loop, name="fleet certification jobs", daemon=True)
        self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Stop taking jobs; a running one is aborted (rolled back) and queued again."""
        self._stopping.set()
        with self._lock:
            for r in self._running.values():
                r.stop_why = "shutdown"
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None

    def wake(self) -> None:
        """Look for queued jobs now (called after this process queued one)."""
        self._wake.set()

    def cancel(self, job_id: str) -> bool:
        """Ask a job running in this process to stop; ``False`` if it does not run here."""
        with self._lock:
            r = self._running.get(job_id)
            if r is None:
                return False
            r.stop_why = r.stop_why or "cancelled"
            return True

    def local_progress(self, job_id: str) -> LocalProgress | None:
        """Progress of a job running in this process, fresher than its row; ``None`` if it does not run here."""
        with self._lock:
            r = self._running.get(job_id)
            if r is None:
                return None
            return LocalProgress(r.pairs_done, r.pairs_total, r.stop_why == "cancelled")

    # -- work ----------------------------------------------------------------------------

    def run_pending(self) -> int:
        """Claim and run jobs until none is left (in the calling thread); returns how many were run."""
        n = 0
        while not self._stopping.is_set():
            job = self._claim()
            if job is None:
                return n
            self._run(job)
            n += 1
        return n

    def _loop(self) -> None:
        while not self._stopping.is_set():
            try:
                self.run_pending()
            except Exception:  # keep the worker alive; the job row says what happened
                logger.exception("fleet certification job runner")
            self._wake.wait(self.poll_s)
            self._wake.clear()

    def _claim(self) -> CertificationJob | None:
        try:
            with unit_of_work(self.sessions) as session:
                return jobs.claim_next(session, worker=self.worker, stale_after=self.stale_after, now=self.clock())
        except UtmError as exc:  # e.g. SQLite busy with another process's job: try again later
            logger.info("no job claimed now: %s", exc)
            return None

    def _run(self, job: CertificationJob) -> None:
        state = _Running(job.id, self.on_chunk)
        with self._lock:
            self._running[job.id] = state
        beat = threading.Thread(target=self._beat, args=(state,), name=f"job {job.id} heartbeat", daemon=True)
        if self.beats:
            beat.start()
        logger.info("job %s: certifying %d vehicles (attempt %d)", job.id, job.vehicles, job.attempts)
        try:
            self._certify(job, state, beat)
        except JobStoppedError as exc:
            self._end_stopped(job, state, exc.why)
        except (DomainError, NotFoundError) as exc:
            where = exc.field if isinstance(exc, DomainError) else "vehicle_ids"
            self._end(job, state, "failed", error_field=where, error=str(exc))
        except UtmError as exc:
            self._end(job, state, "failed", error_field="job", error=str(exc))
        except Exception as exc:
            logger.exception("job %s failed", job.id)
            self._end(job, state, "failed", error_field="job", error=f"internal error: {type(exc).__name__}")
        finally:
            state.beat_stop.set()
            if beat.is_alive():
                beat.join()
            with self._lock:
                self._running.pop(job.id, None)

    def _certify(self, job: CertificationJob, state: _Running, beat: threading.Thread) -> None:
        order = jobs.order_of(job)
        with unit_of_work(self.sessions) as session:
            done = certify_fleet_bulk(
                session,
                vehicle_ids=order.vehicle_ids,
                issued_by=order.issued_by,
                validity=order.validity,
                phase=order.phase,
                formula=order.formula,
                signer=self.signer(),
                now=self.clock,  # read once the ownships are locked
                chunk_size=self.chunk_size,
                progress=state.on_progress,
                on_total=state.on_total,
                batch=self.batch,
            )
            state.beat_stop.set()  # no heartbeat may wait on the row lock the outcome takes
            if beat.is_alive():
                beat.join()
            state._check()  # a cancel that came during the last chunk still counts
            if not jobs.finish(
                session,
                job_id=job.id,
                worker=self.worker,
                status="succeeded",
                now=self.clock(),
                pairs_done=done.issued,
                pairs_total=done.issued,
                issued=done.issued,
                superseded=done.superseded,
                issued_at=done.issued_at,
                expires_at=done.expires_at,
            ):
                raise JobStoppedError("taken over")
        self.completed += 1
        logger.info("job %s: issued %d certificates", job.id, done.issued)

    def _end_stopped(self, job: CertificationJob, state: _Running, why: str) -> None:
        if why == "taken over":
            logger.warning("job %s was taken over by another worker; this run is rolled back", job.id)
            return
        if why == "shutdown":
            with unit_of_work(self.sessions) as session:
                c = CertificationJob
                session.execute(
                    update(c)
                    .where(c.id == job.id, c.worker == self.worker, c.status == "running")
                    .values(status="queued", worker=None, pairs_done=0, attempts=c.attempts - 1)
                )
            logger.info("job %s: stopped by shutdown, queued again", job.id)
            return
        self._end(job, state, "cancelled")

    def _end(
        self,
        job: CertificationJob,
        state: _Running,
        status: str,
        *,
        error_field: str | None = None,
        error: str | None = None,
    ) -> None:
        try:
            with unit_of_work(self.sessions) as session:
                jobs.finish(
                    session,
                    job_id=job.id,
                    worker=self.worker,
                    status=status,
                    now=self.clock(),
                    pairs_done=state.pairs_done if status == "cancelled" else 0,
                    pairs_total=state.pairs_total,
                    error_field=error_field,
                    error=error,
                )
            self.completed += 1
        except Exception:
            logger.exception("job %s: could not record its end (%s)", job.id, status)

    def _beat(self, state: _Running) -> None:
        while not state.beat_stop.wait(self.heartbeat_s):
            try:
                with unit_of_work(self.sessions) as session:
                    hb = jobs.heartbeat(
                        session,
                        job_id=state.job_id,
                        worker=self.worker,
                        pairs_done=state.pairs_done,
                        pairs_total=state.pairs_total,
                        now=self.clock(),
                    )
            except Exception:
                logger.exception("job %s: heartbeat failed", state.job_id)
                continue
            if not hb.held:
                state.stop_why = "taken over"
            elif hb.cancel_requested and state.stop_why is None:
                state.stop_why = "cancelled"

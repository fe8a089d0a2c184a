"""Fleet certification jobs on SQLite and PostgreSQL: run, fail, cancel, take over; nothing half-written."""

from __future__ import annotations

import datetime as dt
import threading
import time

import pytest
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from utm.errors import ConflictError, DomainError
from utm.registry import jobs
from utm.registry.certification import certify_fleet_bulk
from utm.registry.db import unit_of_work
from utm.registry.job_runner import FleetJobRunner
from utm.registry.models import Certificate, CertificationJob
from utm.registry.radius_policy import DEFAULT_CHOICE

from .data import DAY, T0, seed_balloon, seed_operator, seed_uav

N = 12  # 12 UAVs and a balloon: 12 * 12 = 144 directed pairs


def _fleet(factory: sessionmaker[Session], *, broken: str | None = None) -> list[str]:
    ids = [f"u{k:02d}" for k in range(N)]
    with unit_of_work(factory) as s:
        seed_operator(s)
        for vid in ids:
            seed_uav(s, vid, link=vid != broken)
        seed_balloon(s, "balloon")
    return [*ids, "balloon"]


def _submit(factory: sessionmaker[Session], ids: list[str], *, now: dt.datetime = T0) -> str:
    with unit_of_work(factory) as s:
        return jobs.submit(s, vehicle_ids=ids, issued_by="auth-key", validity=DAY, formula=DEFAULT_CHOICE, now=now).id


def _job(factory: sessionmaker[Session], job_id: str) -> CertificationJob:
    with unit_of_work(factory) as s:
        return jobs.get_job(s, job_id=job_id)


def _certs(factory: sessionmaker[Session], status: str | None = None) -> int:
    with unit_of_work(factory) as s:
        stmt = select(func.count()).select_from(Certificate)
        if status is not None:
            stmt = stmt.where(Certificate.status == status)
        return int(s.scalar(stmt) or 0)


def _runner(factory: sessionmaker[Session], **kw: object) -> FleetJobRunner:
    kw.setdefault("clock", lambda: T0 + dt.timedelta(hours=1))
    return FleetJobRunner(factory, worker="w1", chunk_size=20, heartbeat_s=0.05, **kw)  # type: ignore[arg-type]


def test_a_job_certifies_the_fleet_and_records_its_outcome(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory)
    job_id = _submit(factory, ids)
    assert _job(factory, job_id).status == "queued"
    seen: list[int] = []
    runner = _runner(factory, on_chunk=lambda _j, done: seen.append(done))
    assert runner.run_pending() == 1
    job = _job(factory, job_id)
    pairs = N * N  # each UAV against the 11 other UAVs and the balloon
    assert (job.status, job.pairs_total, job.pairs_done, job.issued, job.attempts) == (
        "succeeded",
        pairs,
        pairs,
        pairs,
        1,
    )
    assert job.error is None and job.finished_at == T0 + dt.timedelta(hours=1)
    assert seen == [*list(range(20, pairs, 20)), pairs]
    assert _certs(factory, "valid") == pairs
    assert runner.run_pending() == 0  # nothing left to claim


def test_a_failed_job_writes_nothing_and_says_why(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory, broken="u03")  # u03 has no declared link: it cannot be an obstacle
    with unit_of_work(factory) as s:  # an earlier certification of the others, which must stay as it is
        certify_fleet_bulk(s, vehicle_ids=[v for v in ids if v != "u03"], issued_by="k", validity=DAY, now=T0)
    before = _certs(factory, "valid")
    job_id = _submit(factory, ids)
    _runner(factory).run_pending()
    job = _job(factory, job_id)
    assert (job.status, job.error_field, job.issued) == ("failed", "link", None)
    assert "u03" in (job.error or "")
    assert _certs(factory) == before and _certs(factory, "valid") == before


def test_cancelling_a_running_job_rolls_back_every_row_and_supersedes_nothing(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory)
    with unit_of_work(factory) as s:
        certify_fleet_bulk(s, vehicle_ids=ids, issued_by="k", validity=DAY, now=T0)
    before = _certs(factory, "valid")
    job_id = _submit(factory, ids)
    runner: FleetJobRunner

    def cancel_after_two_chunks(jid: str, done: int) -> None:
        if done >= 40:
            assert runner.cancel(jid)
            progress = runner.local_progress(jid)
            assert progress is not None and progress.cancel_requested

    runner = _runner(factory, on_chunk=cancel_after_two_chunks)
    runner.run_pending()
    job = _job(factory, job_id)
    assert (job.status, job.pairs_done, job.issued) == ("cancelled", 40, None)
    # the supersede of the earlier rows and the 40 new rows went with the rollback
    assert _certs(factory) == before and _certs(factory, "valid") == before


@pytest.mark.postgres_only
def test_a_cancel_asked_elsewhere_reaches_the_running_job(factory: sessionmaker[Session], backend: str) -> None:
    ids = _fleet(factory)
    job_id = _submit(factory, ids)
    asked = threading.Event()

    def ask_in_the_registry(jid: str, done: int) -> None:
        if not asked.is_set():
            with unit_of_work(factory) as s:  # as another API process would
                jobs.request_cancel(s, job_id=jid)
            asked.set()
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline:  # the heartbeat reads the request
                p = runner.local_progress(jid)
                if p is not None and p.cancel_requested:
                    return
                time.sleep(0.02)
            raise AssertionError("the heartbeat never saw the cancel request")

    runner = _runner(factory, on_chunk=ask_in_the_registry)
    runner.run_pending()
    job = _job(factory, job_id)
    assert job.status == "cancelled" and job.cancel_requested_at is not None
    assert _certs(factory) == 0


def test_cancelling_a_queued_job_ends_it_and_an_ended_job_cannot_be_cancelled(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory)
    job_id = _submit(factory, ids)
    with unit_of_work(factory) as s:
        assert jobs.request_cancel(s, job_id=job_id, now=T0).status == "cancelled"
    assert _runner(factory).run_pending() == 0
    assert _certs(factory) == 0
    with pytest.raises(ConflictError), unit_of_work(factory) as s:
        jobs.request_cancel(s, job_id=job_id)


def test_a_job_whose_worker_died_is_taken_over_then_given_up(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory)
    job_id = _submit(factory, ids)
    with unit_of_work(factory) as s:  # worker "dead" took it and stopped beating at T0
        assert jobs.claim_next(s, worker="dead", stale_after=dt.timedelta(seconds=30), now=T0) is not None
        # a live one is not taken from it
        assert jobs.claim_next(s, worker="w1", stale_after=dt.timedelta(seconds=30), now=T0) is None
    _runner(factory, stale_after=dt.timedelta(seconds=30)).run_pending()  # an hour later: stale
    job = _job(factory, job_id)
    assert (job.status, job.worker, job.attempts) == ("succeeded", "w1", 2)

    second = _submit(factory, ids)
    with unit_of_work(factory) as s:
        s.execute(
            update(CertificationJob)
            .where(CertificationJob.id == second)
            .values(status="running", worker="dead", attempts=jobs.MAX_ATTEMPTS, heartbeat_at=T0)
        )
    valid = _certs(factory, "valid")
    _runner(factory).run_pending()
    job = _job(factory, second)
    assert (job.status, job.error_field) == ("failed", "job") and "stopped 3 times" in (job.error or "")
    assert _certs(factory, "valid") == valid


def test_submit_refuses_bad_orders(factory: sessionmaker[Session]) -> None:
    with unit_of_work(factory) as s:
        for bad, field in (
            ({"vehicle_ids": ["a"]}, "vehicle_ids"),
            ({"vehicle_ids": ["a", "a"]}, "vehicle_ids"),
            ({"vehicle_ids": ["a", "b c"]}, "vehicle_ids"),
            ({"validity": dt.timedelta(0)}, "validity"),
            ({"phase": "cruise"}, "phase"),
        ):
            kw = {"vehicle_ids": ["a", "b"], "validity": DAY, "phase": "design", **bad}
            with pytest.raises(DomainError) as exc:
                jobs.submit(s, issued_by="k", formula=DEFAULT_CHOICE, **kw)  # type: ignore[arg-type]
            assert exc.value.field == field
        assert s.scalar(select(func.count()).select_from(CertificationJob)) == 0


def test_the_background_thread_runs_a_job_when_woken(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory)
    runner = FleetJobRunner(factory, worker="bg", poll_s=60.0)
    runner.start()
    try:
        job_id = _submit(factory, ids)
        runner.wake()
        deadline = time.monotonic() + 30
        while _job(factory, job_id).status in ("queued", "running"):
            assert time.monotonic() < deadline, "the job did not end within 30 s"
            time.sleep(0.05)
    finally:
        runner.stop()
    assert _job(factory, job_id).status == "succeeded"


def test_a_job_stopped_by_shutdown_goes_back_to_the_queue_and_runs_again(factory: sessionmaker[Session]) -> None:
    ids = _fleet(factory)
    job_id = _submit(factory, ids)
    first: FleetJobRunner

    def shut_down(_jid: str, done: int) -> None:
        if done >= 20:
            first.stop()  # as the service's lifespan does when it stops

    first = _runner(factory, on_chunk=shut_down)
    first.run_pending()
    job = _job(factory, job_id)
    assert (job.status, job.worker, job.attempts, job.pairs_done) == ("queued", None, 0, 0)
    assert _certs(factory) == 0
    _runner(factory).run_pending()  # the next start
    assert _job(factory, job_id).status == "succeeded"
    assert _certs(factory, "valid") == N * N


@pytest.mark.postgres_only
def test_two_workers_share_the_queue_and_never_run_a_job_twice(factory: sessionmaker[Session], backend: str) -> None:
    ids = _fleet(factory)
    queued = [_submit(factory, ids[:6]), _submit(factory, ids[6:]), _submit(factory, ids)]
    runners = [FleetJobRunner(factory, worker=w, chunk_size=20, heartbeat_s=0.05) for w in ("w1", "w2")]
    threads = [threading.Thread(target=r.run_pending) for r in runners]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
        assert not t.is_alive()
    ended = [_job(factory, j) for j in queued]
    assert [(j.status, j.attempts) for j in ended] == [("succeeded", 1)] * 3
    assert sum(r.completed for r in runners) == 3
    with unit_of_work(factory) as s:  # every directed pair once per job that named it, the last one valid
        total = int(s.scalar(select(func.count()).select_from(Certificate)) or 0)
    assert total == 6 * 5 + 6 * 6 + N * N  # u00-u05 among themselves; u06-u11 and the balloon; everything
    assert _certs(factory, "valid") == N * N

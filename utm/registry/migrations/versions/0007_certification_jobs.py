"""Fleet certification jobs.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-17

``certification_jobs``: a fleet certification asked for over the API and run
in the background (``202 Accepted``), with its progress, cancel request,
outcome and the heartbeat by which another worker takes over a job whose
worker died (:mod:`utm.registry.jobs`).  A new table only, so the same
revision runs on SQLite and PostgreSQL.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

from utm.registry.models import UTCDateTime

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "certification_jobs",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("request", sa.JSON(), nullable=False),
        sa.Column("issued_by", sa.String(length=64), nullable=False),
        sa.Column("vehicles", sa.Integer(), nullable=False),
        sa.Column("pairs_total", sa.Integer(), nullable=True),
        sa.Column("pairs_done", sa.Integer(), nullable=False),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("worker", sa.String(length=200), nullable=True),
        sa.Column("created_at", UTCDateTime(timezone=True), nullable=False),
        sa.Column("started_at", UTCDateTime(timezone=True), nullable=True),
        sa.Column("heartbeat_at", UTCDateTime(timezone=True), nullable=True),
        sa.Column("finished_at", UTCDateTime(timezone=True), nullable=True),
        sa.Column("cancel_requested_at", UTCDateTime(timezone=True), nullable=True),
        sa.Column("error_field", sa.String(length=100), nullable=True),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("issued", sa.Integer(), nullable=True),
        sa.Column("superseded", sa.Integer(), nullable=True),
        sa.Column("issued_at", UTCDateTime(timezone=True), nullable=True),
        sa.Column("expires_at", UTCDateTime(timezone=True), nullable=True),
        sa.CheckConstraint(
            "status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')",
            name=op.f("ck_certification_jobs_status"),
        ),
        sa.CheckConstraint("pairs_done >= 0", name=op.f("ck_certification_jobs_pairs_done_nonneg")),
        sa.CheckConstraint("attempts >= 0", name=op.f("ck_certification_jobs_attempts_nonneg")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_certification_jobs")),
    )
    op.create_index(
        "ix_certification_jobs_status_created", "certification_jobs", ["status", "created_at"], unique=False
    )


def downgrade() -> None:
    op.drop_index("ix_certification_jobs_status_created", table_name="certification_jobs")
    op.drop_table("certification_jobs")

"""The registry's change feed.

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17

``registry_changes``: one row per vehicle and kind of change of each committed
transaction (:mod:`utm.registry.changes`), so that monitors read what changed
since the version they hold instead of reloading every certificate.  Existing
data gets no rows: a reader starts with a full load.  A new table only.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import utm.registry.models

revision: str = "0008"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "registry_changes",
        sa.Column("version", sa.Integer(), autoincrement=True, nullable=False),
        sa.Column("vehicle_id", sa.String(length=64), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("at", utm.registry.models.UTCDateTime(timezone=True), nullable=False),
        sa.CheckConstraint("kind IN ('vehicle', 'certificates')", name=op.f("ck_registry_changes_kind")),
        sa.PrimaryKeyConstraint("version", name=op.f("pk_registry_changes")),
    )


def downgrade() -> None:
    op.drop_table("registry_changes")

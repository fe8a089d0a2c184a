"""Provisional obstacles and the provenance of link statistics.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17

``vehicles.provisional`` (NOT NULL, false on every existing row) and
``provisional_basis``: obstacles the service registered itself from what it
observed (crewed aircraft on ADS-B).  ``link_statistics.measured_by``,
``delay_basis``, ``loss_basis``: where a measured row was measured and what
its delay and loss are relative to (NULL on existing rows: not recorded
then); ``uncertainty_policy``: the policy a declared ``b_o``/``v_bo`` was
derived under (NULL: declared by the operator).  Batch mode, so the same
revision runs on SQLite and PostgreSQL.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Not in batch mode: on SQLite a batch rebuilds the table, which the foreign keys of certificates and
    # link statistics forbid; ADD COLUMN needs no rebuild (hence no CHECK here, the repository checks).
    op.add_column("vehicles", sa.Column("provisional", sa.Boolean(), nullable=False, server_default=sa.false()))
    op.add_column("vehicles", sa.Column("provisional_basis", sa.Text(), nullable=True))
    with op.batch_alter_table("link_statistics", schema=None) as batch_op:
        batch_op.add_column(sa.Column("measured_by", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("delay_basis", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("loss_basis", sa.String(length=16), nullable=True))
        batch_op.add_column(sa.Column("uncertainty_policy", sa.String(length=100), nullable=True))
        batch_op.create_check_constraint(
            op.f("ck_link_statistics_measured_by"), "measured_by IS NULL OR measured_by IN ('monitor', 'bridge')"
        )
        batch_op.create_check_constraint(
            op.f("ck_link_statistics_delay_basis"),
            "delay_basis IS NULL OR delay_basis IN ('source_time', 'receive_time', 'send_time')",
        )
        batch_op.create_check_constraint(
            op.f("ck_link_statistics_loss_basis"), "loss_basis IS NULL OR loss_basis IN ('source_seq', 'wire_seq')"
        )


def downgrade() -> None:
    with op.batch_alter_table("link_statistics", schema=None) as batch_op:
        batch_op.drop_constraint(op.f("ck_link_statistics_loss_basis"), type_="check")
        batch_op.drop_constraint(op.f("ck_link_statistics_delay_basis"), type_="check")
        batch_op.drop_constraint(op.f("ck_link_statistics_measured_by"), type_="check")
        batch_op.drop_column("uncertainty_policy")
        batch_op.drop_column("loss_basis")
        batch_op.drop_column("delay_basis")
        batch_op.drop_column("measured_by")
    op.drop_column("vehicles", "provisional_basis")  # SQLite >= 3.35 drops a column without a rebuild
    op.drop_column("vehicles", "provisional")

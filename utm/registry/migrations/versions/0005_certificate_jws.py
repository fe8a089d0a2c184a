"""Signed certificates: the JWS each certificate was issued as, and the kid of the key that signed it.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-17

Rows issued before keep NULL in both (they were not signed).  A partial index
on revoked rows serves the public revocation list.  Batch mode, so
the same revision runs on SQLite and PostgreSQL.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0005"
down_revision: str | None = "0004"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("certificates", schema=None) as batch_op:
        batch_op.add_column(sa.Column("jws", sa.Text(), nullable=True))
        batch_op.add_column(sa.Column("signing_kid", sa.String(length=64), nullable=True))
    # the revocation list's query: partial, so only revoked rows are indexed
    op.create_index(
        "ix_certificates_revoked",
        "certificates",
        ["expires_at"],
        sqlite_where=sa.text("status = 'revoked'"),
        postgresql_where=sa.text("status = 'revoked'"),
    )


def downgrade() -> None:
    op.drop_index("ix_certificates_revoked", table_name="certificates")
    with op.batch_alter_table("certificates", schema=None) as batch_op:
        batch_op.drop_column("signing_kid")
        batch_op.drop_column("jws")

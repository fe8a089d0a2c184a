"""One access table for API keys and access-token identities.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-17

A row of ``api_keys`` is now an API key (``key_hash``) or the identity of
OAuth 2 access tokens (``issuer`` + ``subject``, unique together), never
both.  Existing rows are keys and stay as they are.  Downgrading deletes the
token identities (the old schema cannot hold them); keys are kept.  Batch
mode, so the same revision runs on SQLite and PostgreSQL.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_CREDENTIAL = (
    "(key_hash IS NOT NULL AND issuer IS NULL AND subject IS NULL)"
    " OR (key_hash IS NULL AND issuer IS NOT NULL AND subject IS NOT NULL)"
)


def upgrade() -> None:
    with op.batch_alter_table("api_keys", schema=None) as batch_op:
        batch_op.add_column(sa.Column("issuer", sa.String(length=512), nullable=True))
        batch_op.add_column(sa.Column("subject", sa.String(length=255), nullable=True))
        batch_op.alter_column("key_hash", existing_type=sa.String(length=64), nullable=True)
        batch_op.create_check_constraint(op.f("ck_api_keys_credential"), _CREDENTIAL)
        batch_op.create_unique_constraint(op.f("uq_api_keys_issuer"), ["issuer", "subject"])


def downgrade() -> None:
    op.execute("DELETE FROM api_keys WHERE key_hash IS NULL")
    with op.batch_alter_table("api_keys", schema=None) as batch_op:
        batch_op.drop_constraint(op.f("uq_api_keys_issuer"), type_="unique")
        batch_op.drop_constraint(op.f("ck_api_keys_credential"), type_="check")
        batch_op.alter_column("key_hash", existing_type=sa.String(length=64), nullable=False)
        batch_op.drop_column("subject")
        batch_op.drop_column("issuer")

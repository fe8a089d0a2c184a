"""Bus credentials: the client certificates utm's deployment CA issued for the Zenoh bus.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-17

One row per issued certificate (public facts only: serial, common name,
role, operator, validity, revocation); the router's access control is
generated from the rows that are in force.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import utm.registry.models

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_ROLES = "role IN ('operator', 'dashboard', 'simulator', 'service', 'auditor', 'recorder')"
_SCOPE = "(role IN ('operator', 'dashboard', 'simulator')) = (operator_id IS NOT NULL)"


def upgrade() -> None:
    op.create_table(
        "bus_credentials",
        sa.Column("serial", sa.String(length=40), nullable=False),
        sa.Column("common_name", sa.String(length=128), nullable=False),
        sa.Column("role", sa.String(length=16), nullable=False),
        sa.Column("operator_id", sa.String(length=64), nullable=True),
        sa.Column("label", sa.String(length=200), nullable=False),
        sa.Column("not_before", utm.registry.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("not_after", utm.registry.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("issued_at", utm.registry.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("revoked_at", utm.registry.models.UTCDateTime(timezone=True), nullable=True),
        sa.CheckConstraint(_ROLES, name=op.f("ck_bus_credentials_role")),
        sa.CheckConstraint(_SCOPE, name=op.f("ck_bus_credentials_operator_scope")),
        sa.CheckConstraint("not_after > not_before", name=op.f("ck_bus_credentials_validity")),
        sa.ForeignKeyConstraint(
            ["operator_id"], ["operators.id"], name=op.f("fk_bus_credentials_operator_id_operators")
        ),
        sa.PrimaryKeyConstraint("serial", name=op.f("pk_bus_credentials")),
        sa.UniqueConstraint("common_name", name=op.f("uq_bus_credentials_common_name")),
    )
    with op.batch_alter_table("bus_credentials", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_bus_credentials_operator_id"), ["operator_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("bus_credentials", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_bus_credentials_operator_id"))
    op.drop_table("bus_credentials")

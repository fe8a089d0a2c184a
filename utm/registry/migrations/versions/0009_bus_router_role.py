"""Router credentials: the ``router`` role for the bus's per-router certificates.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-24

``utm bus issue --role router --host ...`` issues each router of a mesh its own certificate (its own common
name, revocable alone); the registry records it like any other bus credential, and the routers' access
control gives every router credential in force the mesh's ``router`` subject (:mod:`utm.bus.acl`).  Only the
role's CHECK constraint changes.  Downgrade refuses while router credentials are recorded (the older code
cannot read them); revoke or delete them first.  Batch mode, so the same revision runs on SQLite and
PostgreSQL.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0008"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_OLD = "role IN ('operator', 'dashboard', 'simulator', 'service', 'auditor', 'recorder')"
_NEW = "role IN ('operator', 'dashboard', 'simulator', 'service', 'auditor', 'recorder', 'router')"


def _role_check(check: str) -> None:
    with op.batch_alter_table("bus_credentials", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("ck_bus_credentials_role"), type_="check")
        batch_op.create_check_constraint(batch_op.f("ck_bus_credentials_role"), check)


def upgrade() -> None:
    _role_check(_NEW)


def downgrade() -> None:
    routers = op.get_bind().execute(sa.text("SELECT count(*) FROM bus_credentials WHERE role = 'router'")).scalar()
    if routers:
        raise RuntimeError(
            f"{routers} router credential(s) recorded in bus_credentials: revision 0008 has no router role; "
            "delete those rows first (their routers then fall back to the bus's shared router/ certificate)"
        )
    _role_check(_OLD)

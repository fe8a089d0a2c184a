"""Formula 2 on certificates: the meaning of tau_dm, n_max, the age bound, the risk and the run probability.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-17

Every certificate now says how its formula read ``tau_dm``; rows issued
before keep NULL there (their meaning was not pinned).  Formula 2 rows
(``utm/held-age-bound``) must carry ``n_max``, ``age_bound`` and
``run_probability``.  Batch mode, so the same revision runs on SQLite and
PostgreSQL.
"""

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_HELD_AGE = (
    "formula_name <> 'utm/held-age-bound' OR (n_max IS NOT NULL AND age_bound IS NOT NULL"
    " AND run_probability IS NOT NULL)"
)


def upgrade() -> None:
    with op.batch_alter_table("certificates", schema=None) as batch_op:
        batch_op.add_column(sa.Column("tau_dm_meaning", sa.Text(), nullable=True))
        batch_op.add_column(sa.Column("n_max", sa.Integer(), nullable=True))
        batch_op.add_column(sa.Column("age_bound", sa.Double(), nullable=True))
        batch_op.add_column(sa.Column("risk_per_hour", sa.Double(), nullable=True))
        batch_op.add_column(sa.Column("run_probability", sa.Double(), nullable=True))
        batch_op.create_check_constraint(op.f("ck_certificates_held_age_fields"), _HELD_AGE)
        batch_op.create_check_constraint(
            op.f("ck_certificates_risk_range"), "risk_per_hour IS NULL OR (risk_per_hour > 0 AND risk_per_hour < 1)"
        )
        batch_op.create_check_constraint(
            op.f("ck_certificates_run_probability_range"),
            "run_probability IS NULL OR (run_probability >= 0 AND run_probability <= 1)",
        )
        batch_op.create_check_constraint(op.f("ck_certificates_n_max_nonneg"), "n_max IS NULL OR n_max >= 0")
        batch_op.create_check_constraint(
            op.f("ck_certificates_age_bound_nonneg"), "age_bound IS NULL OR age_bound >= 0"
        )


def downgrade() -> None:
    with op.batch_alter_table("certificates", schema=None) as batch_op:
        for name in ("age_bound_nonneg", "n_max_nonneg", "run_probability_range", "risk_range", "held_age_fields"):
            batch_op.drop_constraint(op.f(f"ck_certificates_{name}"), type_="check")
        for column in ("run_probability", "risk_per_hour", "age_bound", "n_max", "tau_dm_meaning"):
            batch_op.drop_column(column)

"""Certificate format 2: batches of certificates under one signature, and certificate rows without inputs.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-24

``certificate_batches`` holds each batch's vehicle documents, Merkle roots and
JWS (docs/certificates.md, "Format 2"); ``certificates`` gains ``batch_id`` and
``leaf``, and its ``inputs`` / ``inputs_hash`` may be NULL (a batch's rows: their
inputs come from the batch, as does their ``tau_dm_meaning``, 185 characters
that format 1 repeats in every row).  Existing rows are format 1 and unchanged.

Downgrade writes every batch row's inputs, hash and ``tau_dm_meaning`` into the row (the same
values, from its batch's vehicle documents), so the columns can be NOT NULL
again; those rows lose their signature (the batch goes), and
``utm signing backfill`` signs the valid ones as format 1.  Batch mode, so the
same revision runs on SQLite and PostgreSQL.
"""

import hashlib
import json
from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

import utm.registry.models
from utm.signing.batch import pair_inputs
from utm.signing.claims import canonical

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "certificate_batches",
        sa.Column("id", sa.String(length=36), nullable=False),
        sa.Column("issued_at", utm.registry.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("expires_at", utm.registry.models.UTCDateTime(timezone=True), nullable=False),
        sa.Column("issued_by", sa.String(length=64), nullable=False),
        sa.Column("certificates", sa.Integer(), nullable=False),
        sa.Column("tau_dm_meaning", sa.Text(), nullable=True),
        sa.Column("vehicles", sa.JSON(), nullable=False),
        sa.Column("ownship_roots", sa.Text(), nullable=False),
        sa.Column("root", sa.String(length=64), nullable=False),
        sa.Column("jws", sa.Text(), nullable=True),
        sa.Column("signing_kid", sa.String(length=64), nullable=True),
        sa.CheckConstraint("certificates >= 0", name=op.f("ck_certificate_batches_certificates_nonneg")),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_certificate_batches")),
    )
    with op.batch_alter_table("certificates", schema=None) as batch_op:
        batch_op.add_column(sa.Column("batch_id", sa.String(length=36), nullable=True))
        batch_op.add_column(sa.Column("leaf", sa.Integer(), nullable=True))
        batch_op.alter_column("inputs", existing_type=sa.JSON(), nullable=True)
        batch_op.alter_column("inputs_hash", existing_type=sa.String(length=64), nullable=True)
        batch_op.create_foreign_key(
            batch_op.f("fk_certificates_batch_id_certificate_batches"), "certificate_batches", ["batch_id"], ["id"]
        )


def _materialise_batch_rows() -> None:
    bind = op.get_bind()
    batches = bind.execute(sa.text("SELECT id, vehicles, tau_dm_meaning FROM certificate_batches")).all()
    for batch_id, vehicles, meaning in batches:
        docs = json.loads(vehicles) if isinstance(vehicles, str) else vehicles
        by_id = {d["id"]: d for d in docs}
        rows = bind.execute(
            sa.text(
                "SELECT id, ownship_id, obstacle_id, v_o, n_max, risk_per_hour FROM certificates WHERE batch_id = :b"
            ),
            {"b": batch_id},
        ).all()
        updates = []
        for cid, own, obs, v_o, n_max, risk in rows:
            inputs = pair_inputs(by_id[own], by_id[obs], v_o=v_o, n_max=n_max, risk_per_hour=risk)
            text = canonical(inputs)
            h = hashlib.sha256(text.encode("utf-8")).hexdigest()
            updates.append({"id": cid, "inputs": text, "h": h, "m": meaning})
        if updates:
            cast = "CAST(:inputs AS JSON)" if bind.dialect.name == "postgresql" else ":inputs"
            bind.execute(
                sa.text(f"UPDATE certificates SET inputs = {cast}, inputs_hash = :h, tau_dm_meaning = :m, signing_kid = NULL"
                    " WHERE id = :id"),
                updates,
            )


def downgrade() -> None:
    _materialise_batch_rows()
    with op.batch_alter_table("certificates", schema=None) as batch_op:
        batch_op.drop_constraint(batch_op.f("fk_certificates_batch_id_certificate_batches"), type_="foreignkey")
        batch_op.alter_column("inputs_hash", existing_type=sa.String(length=64), nullable=False)
        batch_op.alter_column("inputs", existing_type=sa.JSON(), nullable=False)
        batch_op.drop_column("leaf")
        batch_op.drop_column("batch_id")
    op.drop_table("certificate_batches")

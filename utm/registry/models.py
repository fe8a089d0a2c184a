"""Registry tables: SQLAlchemy 2.x typed declarative models.

One class per table, nothing else: API request/response models and wire
messages live elsewhere and convert at their boundary.  The same models and
the same Alembic revisions serve SQLite (embedded default) and PostgreSQL.

Units are SI (m, s, m/s); the columns keep the paper's symbols (``r_m``,
``l``, ``v_m``, ``b``, ``v_b``, ``r_o``, ``v_o``, ``T_s``, ``tau_dm``,
``theta_m``, ``b_o``, ``v_bo``).  Times are timezone-aware UTC on the way in
and on the way out (:class:`UTCDateTime`), on both back ends.

Enumerations are strings checked by named CHECK constraints (portable, and
Alembic migrations need no native ENUM types); domain ranges (``l > 0``,
``0 <= theta_m < 1``, bounds ``>= 0``) are CHECK constraints too, as a last
line behind the repositories' own validation.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from typing import Any, ClassVar

from sqlalchemy import (
    JSON,
    Boolean,
    CheckConstraint,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
    false,
    text,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship
from sqlalchemy.types import TypeDecorator

from utm.core.formula2 import FORMULA2_NAME
from utm.signing.batch import pair_inputs
from utm.signing.claims import canonical

__all__ = [
    "BUS_ROLES",
    "CERTIFICATE_STATUSES",
    "CHANGE_KINDS",
    "DELAY_BASES",
    "JOB_STATUSES",
    "LINK_ORIGINS",
    "LOSS_BASES",
    "MEASURERS",
    "PHASES",
    "ROLES",
    "VEHICLE_KINDS",
    "ApiKey",
    "Base",
    "BusCredential",
    "Certificate",
    "CertificationJob",
    "LinkStatistics",
    "Operator",
    "RegistryChange",
    "UTCDateTime",
    "Vehicle",
]

ROLES = ("admin", "authority", "operator", "auditor")
VEHICLE_KINDS = ("uav", "obstacle")
LINK_ORIGINS = ("declared", "measured")
MEASURERS = ("monitor", "bridge")
"""Where a measured link row was measured: at the monitor (wire ``send_time_ns`` and ``seq``) or at a bridge."""
DELAY_BASES = ("source_time", "receive_time", "send_time")
"""What a measured row's delays are arrival minus: the source's own time stamps; the bridge's receive time
(the source had none: the delays miss the source-to-bridge part); the wire's ``send_time_ns`` as put."""
LOSS_BASES = ("source_seq", "wire_seq")
"""Whose sequence numbers a measured row's loss comes from: the source's own, or the wire's ``seq``."""
PHASES = ("design", "flight")
CERTIFICATE_STATUSES = ("valid", "superseded", "revoked")
CHANGE_KINDS = ("vehicle", "certificates")
"""What a change-feed row says changed: a vehicle (row or declared link), or certificates naming it."""
JOB_STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
"""A certification job's life: queued, running, then one of the three final states."""
BUS_ROLES = ("operator", "dashboard", "simulator", "service", "auditor", "recorder", "router")
"""Zenoh bus identities (utm.bus): the first three act for one operator, the others for none (``router``: a
router's own certificate, the mesh's ``router`` subject)."""

UAV_FIELDS = ("r_m", "l", "v_m", "b", "v_b")
"""Parameters of a cooperative UAV (ownship model of the paper)."""
OBSTACLE_FIELDS = ("r_o", "v_o")
"""Parameters of a non-cooperative obstacle (balloon, aircraft)."""
LINK_FIELDS = ("T_s", "tau_dm", "theta_m", "b_o", "v_bo")
"""Link statistics of a broadcaster, as the ownship receives it (Assumption 2)."""

# Stable constraint names: Alembic can diff and drop them on both back ends.
_CREDENTIAL = (
    "(key_hash IS NOT NULL AND issuer IS NULL AND subject IS NULL)"
    " OR (key_hash IS NULL AND issuer IS NOT NULL AND subject IS NOT NULL)"
)
"""An access-table row is an API key or a token identity, never both nor neither."""

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class UTCDateTime(TypeDecorator[dt.datetime]):
    """A timestamp that is timezone-aware UTC in Python on every back end.

    PostgreSQL stores ``timestamptz``.  SQLite has no time type, so the value
    is stored as naive UTC text (fixed width, so SQL comparisons still order
    correctly) and given back its UTC zone on the way out.  Naive datetimes
    are refused on the way in: a time without a zone is ambiguous.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None or value.utcoffset() is None:
            raise ValueError(f"naive datetime {value!r}: registry times must be timezone-aware")
        value = value.astimezone(dt.UTC)
        if dialect.name == "sqlite":
            return value.replace(tzinfo=None)
        return value

    def process_result_value(self, value: dt.datetime | None, dialect: Dialect) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=dt.UTC)
        return value.astimezone(dt.UTC)


def _in(column: str, values: tuple[str, ...]) -> str:
    return f"{column} IN ({', '.join(repr(v) for v in values)})"


def _nonneg(*columns: str) -> list[CheckConstraint]:
    return [CheckConstraint(f"{c} IS NULL OR {c} >= 0", name=f"{c.lower()}_nonneg") for c in columns]


class Base(DeclarativeBase):
    """Declarative base with a naming convention for every constraint."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map: ClassVar[dict[Any, Any]] = {
        dt.datetime: UTCDateTime(),
        dict[str, Any]: JSON(),
        float: Double(),
    }


class Operator(Base):
    """An organisation that operates vehicles and declares their links."""

    __tablename__ = "operators"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[dt.datetime]


class ApiKey(Base):
    """The access table: one row per identity that may call the API, an API key or a token subject.

    - an API key: ``key_hash`` is the SHA-256 of its secret (``issuer``/``subject`` NULL);
    - an access-token identity: ``issuer`` + ``subject`` (the token's ``iss`` and ``sub``; ``key_hash``
      NULL), recorded the first time one of its tokens is accepted, with the role and operator its
      latest token granted.

    ``operator_id`` is set for (and only for) the ``operator`` role, whose
    rights are limited to that operator's vehicles.  ``revoked_at`` refuses
    the identity from then on: the key, or every token of the subject.
    """

    __tablename__ = "api_keys"
    __table_args__ = (
        CheckConstraint(_in("role", ROLES), name="role"),
        CheckConstraint("(role = 'operator') = (operator_id IS NOT NULL)", name="operator_scope"),
        CheckConstraint(_CREDENTIAL, name="credential"),
        UniqueConstraint("issuer", "subject"),
    )

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    key_hash: Mapped[str | None] = mapped_column(String(64), unique=True)
    issuer: Mapped[str | None] = mapped_column(String(512))
    subject: Mapped[str | None] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    operator_id: Mapped[str | None] = mapped_column(ForeignKey("operators.id"), index=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    created_at: Mapped[dt.datetime]
    revoked_at: Mapped[dt.datetime | None]


class Vehicle(Base):
    """A broadcaster: a cooperative UAV or a non-cooperative obstacle.

    ``id`` is the id the vehicle broadcasts.  A ``uav`` has ``r_m`` (m),
    ``l`` (1/s), ``v_m`` (m/s), ``b`` (m), ``v_b`` (m/s); an ``obstacle``
    has ``r_o`` (m) and ``v_o`` (m/s, bound on its filtered-position rate).
    Parameters may be missing while a vehicle is being registered; certifying
    it then fails with a :class:`~utm.errors.DomainError` naming the field.
    Fields of the other kind are always NULL.

    ``version`` starts at 1 and is bumped by every update (SQLAlchemy's
    optimistic version counter, so concurrent writers conflict instead of
    overwriting each other).  Deletion is soft (``deleted_at``): certificates
    and audits keep pointing at the row, and its id is never reused.

    ``provisional`` marks an obstacle the service registered itself from what
    it observed (a crewed aircraft seen on ADS-B, :mod:`utm.registry.provisional`),
    not one an operator declared; ``provisional_basis`` says from what
    (table, emitter category, observed speed).
    """

    __tablename__ = "vehicles"
    __table_args__ = (
        CheckConstraint(_in("kind", VEHICLE_KINDS), name="kind"),
        CheckConstraint(
            "kind = 'obstacle' OR (r_o IS NULL AND v_o IS NULL)",
            name="uav_fields",
        ),
        CheckConstraint(
            "kind = 'uav' OR (r_m IS NULL AND l IS NULL AND v_m IS NULL AND b IS NULL AND v_b IS NULL)",
            name="obstacle_fields",
        ),
        CheckConstraint("l IS NULL OR l > 0", name="l_positive"),
        CheckConstraint("version >= 1", name="version_positive"),
        *_nonneg("r_m", "v_m", "b", "v_b", "r_o", "v_o"),
    )

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    operator_id: Mapped[str] = mapped_column(ForeignKey("operators.id"), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    r_m: Mapped[float | None]
    l: Mapped[float | None]
    v_m: Mapped[float | None]
    b: Mapped[float | None]
    v_b: Mapped[float | None]
    r_o: Mapped[float | None]
    v_o: Mapped[float | None]
    created_at: Mapped[dt.datetime]
    updated_at: Mapped[dt.datetime]
    deleted_at: Mapped[dt.datetime | None]
    version: Mapped[int] = mapped_column(Integer)
    provisional: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    provisional_basis: Mapped[str | None] = mapped_column(Text)

    __mapper_args__ = {"version_id_col": version}  # noqa: RUF012 (SQLAlchemy reads it once)


class LinkStatistics(Base):
    """One row of a broadcaster's link history (append-only, never updated).

    ``declared`` rows come from the operator and have every link field
    (``T_s`` s, ``tau_dm`` s, ``theta_m``, ``b_o`` m, ``v_bo`` m/s; ``tau_dm``
    bounds the transport delay, receive minus send time, of a packet that
    counts as received: :data:`utm.core.TAU_DM_MEANING`); the
    current declaration is the latest declared row (highest ``id``).
    ``measured`` rows come from the conflict monitor; fields it cannot
    measure are NULL, and it adds ``samples``, ``loss_rate``, delay quantiles
    (s) and ``interval_mean`` (s).  ``observed_at`` is when the statistics
    hold (end of the measuring window), ``created_at`` when the row was written.

    A measured row says where it was measured (``measured_by``, one of
    :data:`MEASURERS`), what its delays are relative to (``delay_basis``,
    :data:`DELAY_BASES`) and whose sequence numbers its loss counts
    (``loss_basis``, :data:`LOSS_BASES`); NULL on rows written before they
    were recorded.  A declared row whose ``b_o``/``v_bo`` the service derived
    from a source's accuracy figures names the policy it used
    (``uncertainty_policy``, :data:`utm.wire.uncertainty.POLICY_ID`); NULL
    when the operator declared them.
    """

    __tablename__ = "link_statistics"
    __table_args__ = (
        CheckConstraint(_in("origin", LINK_ORIGINS), name="origin"),
        CheckConstraint(
            "origin = 'measured' OR (\"T_s\" IS NOT NULL AND tau_dm IS NOT NULL AND theta_m IS NOT NULL"
            " AND b_o IS NOT NULL AND v_bo IS NOT NULL)",
            name="declared_complete",
        ),
        CheckConstraint('"T_s" IS NULL OR "T_s" > 0', name="t_s_positive"),
        CheckConstraint("theta_m IS NULL OR (theta_m >= 0 AND theta_m < 1)", name="theta_m_range"),
        CheckConstraint("loss_rate IS NULL OR (loss_rate >= 0 AND loss_rate <= 1)", name="loss_rate_range"),
        CheckConstraint("samples IS NULL OR samples >= 0", name="samples_nonneg"),
        CheckConstraint(f"measured_by IS NULL OR {_in('measured_by', MEASURERS)}", name="measured_by"),
        CheckConstraint(f"delay_basis IS NULL OR {_in('delay_basis', DELAY_BASES)}", name="delay_basis"),
        CheckConstraint(f"loss_basis IS NULL OR {_in('loss_basis', LOSS_BASES)}", name="loss_basis"),
        *_nonneg("tau_dm", "b_o", "v_bo", "delay_p50", "delay_p99", "delay_max", "interval_mean"),
        Index("ix_link_statistics_vehicle_origin", "vehicle_id", "origin", "id"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    vehicle_id: Mapped[str] = mapped_column(ForeignKey("vehicles.id"))
    origin: Mapped[str] = mapped_column(String(16))
    T_s: Mapped[float | None]
    tau_dm: Mapped[float | None]
    theta_m: Mapped[float | None]
    b_o: Mapped[float | None]
    v_bo: Mapped[float | None]
    samples: Mapped[int | None]
    loss_rate: Mapped[float | None]
    delay_p50: Mapped[float | None]
    delay_p99: Mapped[float | None]
    delay_max: Mapped[float | None]
    interval_mean: Mapped[float | None]
    observed_at: Mapped[dt.datetime]
    source: Mapped[str] = mapped_column(String(200))
    created_at: Mapped[dt.datetime]
    measured_by: Mapped[str | None] = mapped_column(String(16))
    delay_basis: Mapped[str | None] = mapped_column(String(16))
    loss_basis: Mapped[str | None] = mapped_column(String(16))
    uncertainty_policy: Mapped[str | None] = mapped_column(String(100))


class CertificateBatch(Base):
    """Certificates issued together under one signature: certificate format 2 (docs/certificates.md).

    ``vehicles`` holds each vehicle's document (:func:`utm.signing.batch.vehicle_document`), in the
    fleet's order, so the batch's certificates store no inputs of their own: a pair's inputs are put
    together from its two vehicles' documents.  ``ownship_roots`` is the hex of the Merkle root of each
    ownship's certificates (in the order of the ownships in ``vehicles``), ``root`` the root of the tree
    over them, which ``jws`` signs (NULL for a batch issued without a signer).  Rows are never deleted.
    """

    __tablename__ = "certificate_batches"
    __table_args__ = (CheckConstraint("certificates >= 0", name="certificates_nonneg"),)

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    issued_at: Mapped[dt.datetime]
    expires_at: Mapped[dt.datetime]
    issued_by: Mapped[str] = mapped_column(String(64))
    certificates: Mapped[int] = mapped_column(Integer)
    tau_dm_meaning: Mapped[str | None] = mapped_column(Text)
    """Of the batch's formula, stored once here instead of in each of its rows."""
    vehicles: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    ownship_roots: Mapped[str] = mapped_column(Text)
    root: Mapped[str] = mapped_column(String(64))
    jws: Mapped[str | None] = mapped_column(Text)
    signing_kid: Mapped[str | None] = mapped_column(String(64))

    def vehicle(self, vehicle_id: str) -> dict[str, Any]:
        """The document of one of the batch's vehicles."""
        by_id: dict[str, dict[str, Any]] | None = self.__dict__.get("_by_id")
        if by_id is None:
            by_id = {d["id"]: d for d in self.vehicles}
            self.__dict__["_by_id"] = by_id
        return by_id[vehicle_id]


class Certificate(Base):
    """The certified radius of one **directed** pair (ownship <- obstacle).

    ``inputs`` snapshots every :class:`utm.core.RadiusInputs` field plus the
    vehicle versions and the link-statistics row used; ``inputs_hash`` is
    the SHA-256 of its canonical JSON.  ``r_v``, ``r_e``, ``r_s``,
    ``r_s_plus_r_o`` (m), ``v_o`` (m/s, the obstacle rate used),
    ``condition_iii`` and ``speed_margin`` (m/s) are what the formula
    (``formula_name`` / ``formula_version``) returned.  ``tau_dm_meaning`` is
    how that formula read ``tau_dm`` (:data:`utm.core.TAU_DM_MEANING`; NULL on
    rows issued before one meaning was pinned).  A formula 2 row
    (``utm/held-age-bound``) also holds ``n_max`` (packets lost in a row it
    was built for; also in ``inputs``), ``age_bound`` (s, ``tau_dm + (n_max +
    1) T_s``: the certificate holds while the held obstacle data is younger),
    ``risk_per_hour`` (the target ``n_max`` was derived from, NULL when
    ``n_max`` was given) and ``run_probability`` (the i.i.d. union bound on a
    longer run in one flight hour); a formula 1 row has them NULL.

    ``status`` is stored: ``valid`` until the certificate is ``superseded``
    (its inputs changed, or it was reissued) or ``revoked``.  Expiry is not
    a stored status: a ``valid`` certificate is in force only while
    ``now < expires_at``.  Rows are never deleted.

    ``jws`` is the signed document a verifier checks offline (stored, so the
    same certificate always gives the same bytes); ``signing_kid`` names its key.
    """

    __tablename__ = "certificates"
    __table_args__ = (
        CheckConstraint(_in("phase", PHASES), name="phase"),
        CheckConstraint(_in("status", CERTIFICATE_STATUSES), name="status"),
        CheckConstraint("ownship_id <> obstacle_id", name="distinct_pair"),
        CheckConstraint("expires_at > issued_at", name="expiry_after_issue"),
        CheckConstraint("status <> 'superseded' OR superseded_at IS NOT NULL", name="superseded_at"),
        CheckConstraint("status <> 'revoked' OR revoked_at IS NOT NULL", name="revoked_at"),
        CheckConstraint(
            f"formula_name <> '{FORMULA2_NAME}' OR (n_max IS NOT NULL AND age_bound IS NOT NULL"
            " AND run_probability IS NOT NULL)",
            name="held_age_fields",
        ),
        CheckConstraint("risk_per_hour IS NULL OR (risk_per_hour > 0 AND risk_per_hour < 1)", name="risk_range"),
        CheckConstraint(
            "run_probability IS NULL OR (run_probability >= 0 AND run_probability <= 1)", name="run_probability_range"
        ),
        *_nonneg("n_max", "age_bound"),
        Index("ix_certificates_pair", "ownship_id", "obstacle_id", "issued_at"),
        Index("ix_certificates_ownship_status", "ownship_id", "status"),
        Index("ix_certificates_obstacle_status", "obstacle_id", "status"),
        # Partial: only revoked rows enter it, so the public revocation list costs O(revoked), not a table
        # scan, and bulk inserts of valid rows pay nothing for it.
        Index(
            "ix_certificates_revoked",
            "expires_at",
            sqlite_where=text("status = 'revoked'"),
            postgresql_where=text("status = 'revoked'"),
        ),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    ownship_id: Mapped[str] = mapped_column(ForeignKey("vehicles.id"))
    obstacle_id: Mapped[str] = mapped_column(ForeignKey("vehicles.id"))
    phase: Mapped[str] = mapped_column(String(16))
    stored_inputs: Mapped[dict[str, Any] | None] = mapped_column("inputs", JSON)
    """The inputs snapshot as stored: NULL on a row of a batch (format 2), whose :attr:`inputs` come from it."""
    stored_inputs_hash: Mapped[str | None] = mapped_column("inputs_hash", String(64))
    r_v: Mapped[float]
    r_e: Mapped[float]
    r_s: Mapped[float]
    r_s_plus_r_o: Mapped[float]
    v_o: Mapped[float]
    condition_iii: Mapped[bool] = mapped_column(Boolean)
    speed_margin: Mapped[float]
    cooperative: Mapped[bool] = mapped_column(Boolean)
    formula_name: Mapped[str] = mapped_column(String(100))
    formula_version: Mapped[str] = mapped_column(String(32))
    stored_tau_dm_meaning: Mapped[str | None] = mapped_column("tau_dm_meaning", Text)
    """As stored: NULL on a row of a batch (format 2), whose :attr:`tau_dm_meaning` is the batch's."""
    n_max: Mapped[int | None] = mapped_column(Integer)
    age_bound: Mapped[float | None]
    risk_per_hour: Mapped[float | None]
    run_probability: Mapped[float | None]
    issued_at: Mapped[dt.datetime]
    expires_at: Mapped[dt.datetime]
    issued_by: Mapped[str] = mapped_column(String(64))
    status: Mapped[str] = mapped_column(String(16), default="valid")
    superseded_at: Mapped[dt.datetime | None]
    superseded_reason: Mapped[str | None] = mapped_column(Text)
    revoked_at: Mapped[dt.datetime | None]
    revoked_reason: Mapped[str | None] = mapped_column(Text)
    revoked_by: Mapped[str | None] = mapped_column(String(64))
    jws: Mapped[str | None] = mapped_column(Text)
    """The certificate as issued, a compact JWS signed by the deployment's key (docs/certificates.md);
    NULL on rows issued unsigned (before signing, or by a caller without a signer)."""
    signing_kid: Mapped[str | None] = mapped_column(String(64))
    """``kid`` of the key that signed ``jws`` (NULL on a batch's row: its batch names the kid); a key retires
    once every certificate it signed has expired."""
    batch_id: Mapped[str | None] = mapped_column(ForeignKey("certificate_batches.id"))
    """The batch (format 2) the certificate was issued in; NULL for a certificate signed alone (format 1)."""
    leaf: Mapped[int | None] = mapped_column(Integer)
    """Position of the certificate among its ownship's leaves in its batch."""
    batch: Mapped[CertificateBatch | None] = relationship(lazy="select")

    @property
    def inputs(self) -> dict[str, Any]:
        """The inputs snapshot: stored (format 1), or from the two vehicle documents of its batch (format 2)."""
        if self.stored_inputs is not None or self.batch is None:
            return self.stored_inputs or {}
        b = self.batch
        return pair_inputs(
            b.vehicle(self.ownship_id),
            b.vehicle(self.obstacle_id),
            v_o=self.v_o,
            n_max=self.n_max,
            risk_per_hour=self.risk_per_hour,
        )

    @inputs.setter
    def inputs(self, value: dict[str, Any]) -> None:
        self.stored_inputs = value

    @property
    def tau_dm_meaning(self) -> str | None:
        """How the formula read ``tau_dm`` (:data:`utm.core.TAU_DM_MEANING`): stored, or its batch's."""
        if self.stored_tau_dm_meaning is None and self.batch is not None:
            return self.batch.tau_dm_meaning
        return self.stored_tau_dm_meaning

    @tau_dm_meaning.setter
    def tau_dm_meaning(self, value: str | None) -> None:
        self.stored_tau_dm_meaning = value

    @property
    def inputs_hash(self) -> str:
        """SHA-256 of the canonical JSON of :attr:`inputs` (stored for format 1, computed for format 2)."""
        if self.stored_inputs_hash is not None:
            return self.stored_inputs_hash
        return hashlib.sha256(canonical(self.inputs).encode("utf-8")).hexdigest()

    @inputs_hash.setter
    def inputs_hash(self, value: str) -> None:
        self.stored_inputs_hash = value


class BusCredential(Base):
    """A client certificate utm's deployment CA issued for the Zenoh bus (:mod:`utm.bus`).

    The router's access control matches ``common_name`` (unique per
    credential, so one credential can be revoked alone).  Only the
    certificate's public facts are kept; the private key is never stored.
    ``operator_id`` is set for the roles that act for one operator
    (``operator``, ``dashboard``, ``simulator``) and only for them.
    """

    __tablename__ = "bus_credentials"
    __table_args__ = (
        CheckConstraint(_in("role", BUS_ROLES), name="role"),
        CheckConstraint(
            "(role IN ('operator', 'dashboard', 'simulator')) = (operator_id IS NOT NULL)", name="operator_scope"
        ),
        CheckConstraint("not_after > not_before", name="validity"),
    )

    serial: Mapped[str] = mapped_column(String(40), primary_key=True)
    common_name: Mapped[str] = mapped_column(String(128), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    operator_id: Mapped[str | None] = mapped_column(ForeignKey("operators.id"), index=True)
    label: Mapped[str] = mapped_column(String(200), default="")
    not_before: Mapped[dt.datetime]
    not_after: Mapped[dt.datetime]
    issued_at: Mapped[dt.datetime]
    revoked_at: Mapped[dt.datetime | None]


class CertificationJob(Base):
    """A fleet certification run in the background (:mod:`utm.registry.jobs`).

    ``request`` is what was asked (``vehicle_ids``, ``validity_s``, ``phase``, the formula choice);
    ``issued_by`` the key that asked, which also issues the certificates.  ``status`` is one of
    :data:`JOB_STATUSES`; ``pairs_total`` is known once the fleet is read, ``pairs_done`` counts the rows
    written so far (they are committed only with the last one: a job that fails or is cancelled writes no
    certificate).  ``heartbeat_at`` is renewed while a worker runs it, so another worker can tell a job
    whose worker died (and take it over); ``cancel_requested_at`` asks the worker to stop.  ``error_field``
    and ``error`` say why a job failed; ``issued``, ``superseded``, ``issued_at``, ``expires_at`` what a
    successful one did.  Rows are kept.
    """

    __tablename__ = "certification_jobs"
    __table_args__ = (
        CheckConstraint(_in("status", JOB_STATUSES), name="status"),
        CheckConstraint("pairs_done >= 0", name="pairs_done_nonneg"),
        CheckConstraint("attempts >= 0", name="attempts_nonneg"),
        Index("ix_certification_jobs_status_created", "status", "created_at"),
    )

    id: Mapped[str] = mapped_column(String(36), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16), default="fleet")
    status: Mapped[str] = mapped_column(String(16), default="queued")
    request: Mapped[dict[str, Any]]
    issued_by: Mapped[str] = mapped_column(String(64))
    vehicles: Mapped[int] = mapped_column(Integer)
    pairs_total: Mapped[int | None] = mapped_column(Integer)
    pairs_done: Mapped[int] = mapped_column(Integer, default=0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime]
    started_at: Mapped[dt.datetime | None]
    heartbeat_at: Mapped[dt.datetime | None]
    finished_at: Mapped[dt.datetime | None]
    cancel_requested_at: Mapped[dt.datetime | None]
    error_field: Mapped[str | None] = mapped_column(String(100))
    error: Mapped[str | None] = mapped_column(Text)
    issued: Mapped[int | None] = mapped_column(Integer)
    superseded: Mapped[int | None] = mapped_column(Integer)
    issued_at: Mapped[dt.datetime | None]
    expires_at: Mapped[dt.datetime | None]


class RegistryChange(Base):
    """One row of the change feed (:mod:`utm.registry.changes`): what a committed transaction changed.

    ``version`` increases in commit order; ``kind`` (:data:`CHANGE_KINDS`) says whether the vehicle
    ``vehicle_id`` itself changed (its row or its declared link) or certificates naming it did.  No
    foreign key: the feed only names what to read again.
    """

    __tablename__ = "registry_changes"
    __table_args__ = (CheckConstraint(_in("kind", CHANGE_KINDS), name="kind"),)

    version: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    vehicle_id: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(16))
    at: Mapped[dt.datetime]

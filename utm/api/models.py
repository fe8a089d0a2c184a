"""Request and response models of the REST API (pydantic), kept apart from tables and wire messages.

Routes convert at the boundary: request models to :class:`utm.core.RadiusInputs`
or repository keyword arguments, registry rows to response models
(``from_attributes``).  Numbers are SI (m, s, m/s) and keep the paper's symbols.
Bounds are validated here so that a 422 names the exact field (``link.theta_m``);
:mod:`utm.core` checks them again and remains the authority.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Generic, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, field_validator

from utm.api.formula import Formula, FormulaChoiceIn, FormulaList, FormulaName, HeldAge
from utm.api.models_base import TAU_DM_DESCRIPTION, ApiModel, Bound, Interval, IsoDateTime, Positive, Probability
from utm.api.models_radius import (
    ConditionIII,
    InverseAnswer,
    InverseParameterName,
    InverseRequest,
    InverseResponse,
    LinkIn,
    ObstacleIn,
    OwnshipIn,
    RadiusRequest,
    RadiusResponse,
)

__all__ = [
    "MAX_FLEET",
    "MAX_VERSION",
    "ApiModel",
    "Bound",
    "CertificateOut",
    "CertificationIssued",
    "CertificationRequest",
    "ConditionIII",
    "FleetCertificationOut",
    "FleetCertificationRequest",
    "Formula",
    "FormulaChoiceIn",
    "FormulaList",
    "FormulaName",
    "HeldAge",
    "Ident",
    "InForce",
    "InverseAnswer",
    "InverseParameterName",
    "InverseRequest",
    "InverseResponse",
    "KeyCreate",
    "KeyCreated",
    "KeyOut",
    "LinkCurrent",
    "LinkDeclare",
    "LinkIn",
    "LinkOut",
    "ObstacleIn",
    "OperatorCreate",
    "OperatorOut",
    "OwnshipIn",
    "Page",
    "Phase",
    "Positive",
    "Probability",
    "RadiusRequest",
    "RadiusResponse",
    "RevokeRequest",
    "RoleName",
    "Stored",
    "ValiditySeconds",
    "VehicleCreate",
    "VehicleOut",
    "VehicleParameters",
    "VehicleTransfer",
    "VehicleUpdate",
]

T = TypeVar("T")

MAX_VERSION = 2**31 - 1
"""Largest ``expected_version`` accepted (a vehicle's version counts its changes)."""


class Page(BaseModel, Generic[T]):
    """One page of a list: ``items[offset : offset + limit]`` of ``total``."""

    items: list[T]
    total: int
    offset: int
    limit: int


class Stored(BaseModel):
    """Base of response models read from registry rows (``model_validate(row)``)."""

    model_config = ConfigDict(from_attributes=True)


Ident = Annotated[
    str,
    Field(
        pattern=r"^[A-Za-z0-9][A-Za-z0-9._:-]{0,63}$",
        description="1-64 characters of A-Z a-z 0-9 . _ : - starting alphanumeric.",
    ),
]


class OperatorCreate(ApiModel):
    """A new operator (an organisation that flies vehicles)."""

    id: Ident
    name: str = Field(min_length=1, max_length=200)


class OperatorOut(Stored):
    """A registered operator."""

    id: str
    name: str
    created_at: datetime


RoleName = Literal["admin", "authority", "operator", "auditor"]


class KeyCreate(ApiModel):
    """A new API key; ``operator_id`` is required for, and only for, the ``operator`` role."""

    model_config = ConfigDict(
        json_schema_extra={
            "if": {"properties": {"role": {"const": "operator"}}},
            "then": {"required": ["operator_id"], "properties": {"operator_id": {"type": "string"}}},
            "else": {"properties": {"operator_id": {"type": "null"}}},
        }
    )

    role: RoleName
    operator_id: Ident | None = None
    label: str = Field(default="", max_length=200)


class KeyOut(Stored):
    """An API key as stored: never its secret."""

    id: str
    role: RoleName
    operator_id: str | None
    label: str
    created_at: datetime
    revoked_at: datetime | None


class KeyCreated(KeyOut):
    """A new key with its secret, shown this once only: store it, it cannot be recovered."""

    secret: str = Field(description="The bearer secret (`Authorization: Bearer <secret>`).")


class VehicleParameters(ApiModel):
    """Parameters of a vehicle (SI).  A ``uav`` has ``r_m, l, v_m, b, v_b``; an ``obstacle`` ``r_o, v_o``.

    Giving a parameter of the other kind (``r_o`` on a ``uav``, ``l`` on an ``obstacle``) is refused (422).
    """

    r_m: Bound | None = Field(default=None, description="UAV physical radius (m).")
    l: Positive | None = Field(default=None, description="UAV maneuver constant (1/s).")
    v_m: Bound | None = Field(default=None, description="UAV speed bound (m/s).")
    b: Bound | None = Field(default=None, description="UAV estimate-noise bound (m).")
    v_b: Bound | None = Field(default=None, description="UAV estimate-noise rate bound (m/s).")
    r_o: Bound | None = Field(default=None, description="Obstacle radius (m).")
    v_o: Bound | None = Field(default=None, description="Obstacle bound on its filtered-position rate (m/s).")


_UAV_ONLY = ("r_m", "l", "v_m", "b", "v_b")
_OBSTACLE_ONLY = ("r_o", "v_o")


class VehicleCreate(VehicleParameters):
    """A new vehicle; ``id`` is the id it broadcasts.  Missing parameters can be set later."""

    model_config = ConfigDict(
        json_schema_extra={
            "if": {"properties": {"kind": {"const": "uav"}}},
            "then": {"properties": {name: {"type": "null"} for name in _OBSTACLE_ONLY}},
            "else": {"properties": {name: {"type": "null"} for name in _UAV_ONLY}},
        }
    )

    id: Ident
    kind: Literal["uav", "obstacle"]
    operator_id: Ident | None = Field(default=None, description="Owner; an operator key may leave it out (its own).")


class VehicleUpdate(VehicleParameters):
    """Changes to some parameters (a field given as ``null`` is cleared); every certificate using it is superseded."""

    expected_version: int | None = Field(
        default=None,
        ge=1,
        le=MAX_VERSION,
        description="Refuse (409) unless the stored version is this (optimistic concurrency).",
    )


class VehicleTransfer(ApiModel):
    """The vehicle's new operator (admin only); its certificates stay in force, its bus keys change."""

    operator_id: Ident = Field(description="The operator the vehicle goes to (404 if unknown).")
    expected_version: int | None = Field(
        default=None,
        ge=1,
        le=MAX_VERSION,
        description="Refuse (409) unless the stored version is this (optimistic concurrency).",
    )


class VehicleOut(Stored):
    """A registered vehicle."""

    id: str
    operator_id: str
    kind: Literal["uav", "obstacle"]
    r_m: float | None
    l: float | None
    v_m: float | None
    b: float | None
    v_b: float | None
    r_o: float | None
    v_o: float | None
    version: int
    created_at: datetime
    updated_at: datetime
    provisional: bool = Field(
        default=False, description="Registered by the service from observation (a crewed aircraft), not by an operator."
    )
    provisional_basis: str | None = Field(
        default=None, description="From what r_o and v_o were derived (table, emitter category, observed speed)."
    )


class LinkDeclare(ApiModel):
    """An operator's declaration of a broadcaster's link, as the receivers get it (Assumption 2)."""

    T_s: Interval = Field(description="Interval between packets (s).")
    tau_dm: Bound = Field(description=TAU_DM_DESCRIPTION)
    theta_m: Probability = Field(description="Bound on the packet-loss probability, 0 <= theta_m < 1.")
    b_o: Bound = Field(description="Bound on the broadcast estimate's noise (m).")
    v_bo: Bound = Field(description="Bound on its rate (m/s).")
    observed_at: IsoDateTime | None = Field(
        default=None, description="When the statistics hold (ISO 8601 with a zone; a number is refused); default: now."
    )
    source: str | None = Field(default=None, min_length=1, max_length=200, description="Default: the calling key.")


class LinkOut(Stored):
    """One row of a broadcaster's link history; ``measured`` rows come from the monitor."""

    id: int
    vehicle_id: str
    origin: Literal["declared", "measured"]
    T_s: float | None
    tau_dm: float | None
    theta_m: float | None
    b_o: float | None
    v_bo: float | None
    samples: int | None
    loss_rate: float | None
    delay_p50: float | None
    delay_p99: float | None
    delay_max: float | None
    interval_mean: float | None
    observed_at: datetime
    source: str
    created_at: datetime
    measured_by: Literal["monitor", "bridge"] | None = Field(
        default=None, description="Measured rows: where (null on rows written before it was recorded)."
    )
    delay_basis: Literal["source_time", "receive_time", "send_time"] | None = Field(
        default=None,
        description="Measured rows: the delays are arrival minus the source's own time stamps (source_time), the "
        "bridge's receive time because the source has none (receive_time), or the wire's send_time_ns (send_time).",
    )
    loss_basis: Literal["source_seq", "wire_seq"] | None = Field(
        default=None, description="Measured rows: whose sequence numbers the loss counts."
    )
    uncertainty_policy: str | None = Field(
        default=None,
        description="Declared rows: the policy (name@version) under which b_o and v_bo came from the broadcaster's "
        "accuracy figures; null when the operator declared them (docs/uncertainty.md).",
    )


class LinkCurrent(BaseModel):
    """The declaration certification uses now, and the latest measurement to compare it with."""

    declared: LinkOut | None
    measured: LinkOut | None


Phase = Literal["design", "flight"]
MAX_FLEET = 1000
"""Most vehicles in one fleet certification (the largest request body: about 70 kB)."""
ValiditySeconds = Annotated[
    float, Field(gt=0, le=366 * 86400, allow_inf_nan=False, description="How long the certificate is valid (s).")
]


class CertificationRequest(FormulaChoiceIn):
    """Certify ``ownship_id <- obstacle_id`` (and the reverse pair with ``both_directions``).

    Refused (422): the same id twice (a vehicle is not its own obstacle), an ownship that is not a ``uav``,
    ``both_directions`` with an obstacle that is not a ``uav``, a vehicle without every parameter of its kind,
    an obstacle without a declared link.  Unknown or deleted vehicles are 404.
    """

    ownship_id: Ident
    obstacle_id: Ident
    both_directions: bool = Field(default=False, description="Also certify obstacle <- ownship (both must be UAVs).")
    validity_s: ValiditySeconds = 86400.0
    phase: Phase = "design"


class FleetCertificationRequest(FormulaChoiceIn):
    """Certify every directed pair among ``vehicle_ids`` (each UAV as ownship against every other vehicle)."""

    vehicle_ids: list[Ident] = Field(
        min_length=2,
        max_length=MAX_FLEET,
        json_schema_extra={"uniqueItems": True},
        description=(
            "2 to 1,000 distinct vehicles (999,000 directed pairs) per request; at least one must be a uav, "
            "and every one needs all parameters of its kind and a declared link (else 422)."
        ),
    )
    validity_s: ValiditySeconds = 86400.0
    phase: Phase = "design"

    @field_validator("vehicle_ids")
    @classmethod
    def _distinct(cls, ids: list[str]) -> list[str]:
        if len(set(ids)) != len(ids):
            raise ValueError("vehicle ids must be distinct")
        return ids


class RevokeRequest(ApiModel):
    """Why the certificate is revoked (kept with it)."""

    reason: str = Field(min_length=1, max_length=2000)


class CertificateOut(BaseModel):
    """A certificate of one directed pair; ``status`` is ``expired`` for a valid one past ``expires_at``."""

    id: str
    ownship_id: str
    obstacle_id: str
    phase: Phase
    status: Literal["valid", "expired", "superseded", "revoked"]
    r_v: float
    r_e: float
    r_s: float
    r_s_plus_r_o: float
    v_o: float
    condition_iii: ConditionIII
    cooperative: bool
    formula: Formula
    held_age: HeldAge | None = Field(description="Formula 2's loss-run bound and age bound; null for formula 1.")
    inputs: dict[str, Any] = Field(description="Snapshot of every input, vehicle versions and the link row used.")
    inputs_hash: str = Field(description="SHA-256 of the canonical JSON of inputs.")
    issued_at: datetime
    expires_at: datetime
    issued_by: str
    superseded_at: datetime | None
    superseded_reason: str | None
    revoked_at: datetime | None
    revoked_reason: str | None
    revoked_by: str | None
    jws: str | None = Field(
        None,
        description="The certificate as issued: a compact JWS (ES256, typ utm-certificate+jwt) anyone can verify "
        "offline against /.well-known/jwks.json (docs/certificates.md); null if it was issued unsigned.",
    )


class CertificationIssued(BaseModel):
    """The certificates just issued (one, or two with ``both_directions``)."""

    certificates: list[CertificateOut]


class FleetCertificationOut(BaseModel):
    """Summary of a fleet certification; list the certificates per vehicle (paginated) for details."""

    vehicles: int
    issued: int = Field(description="Directed pairs certified (n_uav * (n - 1)).")
    superseded: int = Field(description="Previous certificates of those pairs superseded.")
    issued_at: datetime
    expires_at: datetime
    phase: Phase
    formula: Formula
    details: str = Field(description="Where to read the certificates, e.g. `/v1/certifications?vehicle_id=<id>`.")


class InForce(BaseModel):
    """The certificate of a directed pair in force at ``at`` (``null`` when none was)."""

    ownship_id: str
    obstacle_id: str
    at: datetime
    certificate: CertificateOut | None

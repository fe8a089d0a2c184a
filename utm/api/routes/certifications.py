"""``/v1/certifications``: issue, read, list, "in force at t", revoke.

Issued by formula 2 (``n_max`` from a risk of 1e-6 per flight hour) unless
the body names formula 1, another risk or ``n_max``.

Authority and admin issue and revoke; every role reads (an operator key only
certificates that concern one of its vehicles).  Issuing supersedes the pair's
previous certificate; nothing is ever overwritten, so "what radius was in
force at t" stays answerable.
"""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Literal

from fastapi import APIRouter, Query

from utm.api.access import readable_certificate, readable_vehicle
from utm.api.auth import READ_ALL_ROLES, Principal, require_role
from utm.api.certifier import CertificationOrder
from utm.api.convert import certificate_out
from utm.api.deps import IdPath, LimitQuery, OffsetQuery, PrincipalDep, ServicesDep, SessionDep, WriteSessionDep
from utm.api.models import (
    CertificateOut,
    CertificationIssued,
    CertificationRequest,
    FleetCertificationOut,
    FleetCertificationRequest,
    Formula,
    InForce,
    Page,
    RevokeRequest,
)
from utm.api.models_base import IsoDateTime
from utm.api.problems import PROBLEM_RESPONSES
from utm.errors import DomainError, PermissionDeniedError
from utm.registry import certificates, certification, vehicles

__all__ = ["router"]

router = APIRouter(prefix="/v1/certifications", tags=["certifications"], responses=PROBLEM_RESPONSES)

IdQuery = Annotated[str, Query(min_length=1, max_length=64)]


def _issuer(principal: Principal) -> None:
    require_role(principal, "authority", "admin")


@router.post("", status_code=201, summary="Certify one directed pair, or both directions (authority, admin)")
async def certify_pair(
    body: CertificationRequest, principal: PrincipalDep, services: ServicesDep
) -> CertificationIssued:
    """Issue ``ownship <- obstacle`` (and ``obstacle <- ownship`` with ``both_directions``) from registry data.

    Answered after the commit; concurrent requests share a transaction (:mod:`utm.api.certifier`).
    """
    _issuer(principal)
    pairs = [(body.ownship_id, body.obstacle_id)]
    if body.both_directions:
        pairs.append((body.obstacle_id, body.ownship_id))
    if body.ownship_id == body.obstacle_id:
        raise DomainError("obstacle_id", "a vehicle is not its own obstacle")
    order = CertificationOrder(
        pairs=tuple(pairs),
        issued_by=principal.key_id,
        validity=dt.timedelta(seconds=body.validity_s),
        phase=body.phase,
        formula=body.formula_choice(),
    )
    return CertificationIssued(certificates=await services.certifier.issue(order))


@router.post("/fleet", status_code=201, summary="Certify every directed pair among vehicles (authority, admin)")
def certify_fleet(
    body: FleetCertificationRequest, principal: PrincipalDep, session: WriteSessionDep, services: ServicesDep
) -> FleetCertificationOut:
    """Each UAV against every other listed vehicle, in one core call; the answer is a summary, not the rows."""
    _issuer(principal)
    choice = body.formula_choice()
    done = certification.certify_fleet_bulk(
        session,
        vehicle_ids=body.vehicle_ids,
        issued_by=principal.key_id,
        validity=dt.timedelta(seconds=body.validity_s),
        phase=body.phase,
        formula=choice,
        signer=None if services.signer is None else services.signer.signer(),
    )
    return FleetCertificationOut(
        vehicles=len(body.vehicle_ids),
        issued=done.issued,
        superseded=done.superseded,
        issued_at=done.issued_at,
        expires_at=done.expires_at,
        phase=body.phase,
        formula=Formula.of(choice.info),
        details="/v1/certifications?vehicle_id=<id>&as_role=ownship",
    )


@router.get("", summary="Certificates of a vehicle, newest first")
def list_certificates(
    principal: PrincipalDep,
    session: SessionDep,
    vehicle_id: IdQuery,
    as_role: Annotated[Literal["any", "ownship", "obstacle"], Query(description="The vehicle's side.")] = "any",
    status: Annotated[Literal["valid", "superseded", "revoked"] | None, Query(description="Stored status.")] = None,
    offset: OffsetQuery = 0,
    limit: LimitQuery = 100,
) -> Page[CertificateOut]:
    """A page of the certificates naming ``vehicle_id``, with the total."""
    readable_vehicle(session, principal, vehicle_id, include_deleted=True)
    rows, total = certificates.list_for_vehicle(
        session, vehicle_id=vehicle_id, as_role=as_role, status=status, offset=offset, limit=limit
    )
    now = dt.datetime.now(dt.UTC)
    return Page(items=[certificate_out(r, now=now) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/in-force", summary="The certificate of a directed pair in force at a time")
def in_force(
    principal: PrincipalDep,
    session: SessionDep,
    ownship: IdQuery,
    obstacle: IdQuery,
    at: Annotated[
        IsoDateTime | None, Query(description="ISO 8601 with a zone (a number is refused); default: now.")
    ] = None,
) -> InForce:
    """``issued_at <= at < min(expires_at, superseded_at, revoked_at)``; ``certificate`` is null if none."""
    t = dt.datetime.now(dt.UTC) if at is None else at.astimezone(dt.UTC)
    pair = (ownship, obstacle)
    owners = {vehicles.get_vehicle(session, vehicle_id=v, include_deleted=True).operator_id for v in pair}
    if principal.role not in READ_ALL_ROLES and principal.operator_id not in owners:
        raise PermissionDeniedError("neither vehicle of the pair belongs to this operator")
    row = certificates.in_force_at(session, ownship_id=ownship, obstacle_id=obstacle, t=t)
    return InForce(
        ownship_id=ownship,
        obstacle_id=obstacle,
        at=t,
        certificate=None if row is None else certificate_out(row, now=t),
    )


@router.get("/{certificate_id}", summary="One certificate")
def get_certificate(certificate_id: IdPath, principal: PrincipalDep, session: SessionDep) -> CertificateOut:
    """Certificate ``certificate_id`` with its effective status now."""
    row = certificates.get_certificate(session, certificate_id=certificate_id)
    return certificate_out(readable_certificate(session, principal, row))


@router.post("/{certificate_id}/revoke", summary="Revoke a certificate (authority, admin)")
def revoke_certificate(
    certificate_id: IdPath, body: RevokeRequest, principal: PrincipalDep, session: WriteSessionDep
) -> CertificateOut:
    """Revoke from now on; 409 if already revoked or superseded."""
    _issuer(principal)
    row = certificates.revoke_certificate(
        session, certificate_id=certificate_id, reason=body.reason, revoked_by=principal.key_id
    )
    return certificate_out(row)

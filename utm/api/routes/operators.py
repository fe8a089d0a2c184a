"""``/v1/operators``: the organisations that own vehicles (admin creates; readers list)."""

from __future__ import annotations

from fastapi import APIRouter

from utm.api.auth import require_role
from utm.api.deps import IdPath, LimitQuery, OffsetQuery, PrincipalDep, SessionDep, WriteSessionDep
from utm.api.models import OperatorCreate, OperatorOut, Page
from utm.api.problems import PROBLEM_RESPONSES
from utm.errors import PermissionDeniedError
from utm.registry import operators

__all__ = ["router"]

router = APIRouter(prefix="/v1/operators", tags=["operators"], responses=PROBLEM_RESPONSES)


@router.post("", status_code=201, summary="Register an operator (admin)")
def create_operator(body: OperatorCreate, principal: PrincipalDep, session: WriteSessionDep) -> OperatorOut:
    """Create operator ``body.id``; 409 if it exists."""
    require_role(principal, "admin")
    row = operators.create_operator(session, id=body.id, name=body.name)
    return OperatorOut.model_validate(row)


@router.get("", summary="List operators (admin, authority, auditor)")
def list_operators(
    principal: PrincipalDep, session: SessionDep, offset: OffsetQuery = 0, limit: LimitQuery = 100
) -> Page[OperatorOut]:
    """A page of operators ordered by id."""
    require_role(principal, "admin", "authority", "auditor")
    rows, total = operators.list_operators(session, offset=offset, limit=limit)
    return Page(items=[OperatorOut.model_validate(r) for r in rows], total=total, offset=offset, limit=limit)


@router.get("/{operator_id}", summary="One operator (an operator key reads only its own)")
def get_operator(operator_id: IdPath, principal: PrincipalDep, session: SessionDep) -> OperatorOut:
    """Operator ``operator_id``; 404 if unknown."""
    if not principal.can_read_operator(operator_id):
        raise PermissionDeniedError("an operator key reads only its own operator")
    return OperatorOut.model_validate(operators.get_operator(session, operator_id=operator_id))

"""A stored certificate recomputed from its own inputs snapshot, with the scalar :mod:`utm.core`.

Split from :mod:`utm.registry.certification` (which re-exports both): issuing
there, rechecking here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from utm.core import FORMULA_1, FORMULA_2, RadiusInputs, certify, certify_held_age
from utm.errors import DomainError
from utm.registry.models import Certificate
from utm.registry.pair_records import RADIUS_INPUT_FIELDS, inputs_hash

__all__ = ["radius_inputs_from_snapshot", "verify_certificate"]


def radius_inputs_from_snapshot(inputs: Mapping[str, Any]) -> RadiusInputs:
    """The :class:`utm.core.RadiusInputs` a certificate's ``inputs`` snapshot records."""
    missing = [f for f in RADIUS_INPUT_FIELDS if f not in inputs]
    if missing:
        raise DomainError(missing[0], "missing from the certificate's inputs snapshot")
    return RadiusInputs(**{f: float(inputs[f]) for f in RADIUS_INPUT_FIELDS})


def verify_certificate(cert: Certificate) -> bool:
    """Recompute a stored certificate from its own snapshot: same hash and bit-identical radii.

    A formula 1 row is recomputed with :func:`utm.core.certify`, a formula 2
    row with :func:`utm.core.certify_held_age` at the ``n_max`` its snapshot
    records; a row of an unknown formula (or version) does not verify.
    """
    inputs = radius_inputs_from_snapshot(cert.inputs)
    if cert.formula_name == FORMULA_1.name and cert.formula_version == FORMULA_1.version:
        res: Any = certify(inputs)
        extra = cert.n_max is None and cert.age_bound is None
    elif cert.formula_name == FORMULA_2.name and cert.formula_version == FORMULA_2.version:
        n_max = cert.inputs.get("n_max")
        if not isinstance(n_max, int) or n_max != cert.n_max:
            return False
        res = certify_held_age(inputs, n_max)
        extra = float(res.age_bound) == cert.age_bound
    else:
        return False
    return (
        extra
        and inputs_hash(cert.inputs) == cert.inputs_hash
        and float(res.r_v) == cert.r_v
        and float(res.r_e) == cert.r_e
        and float(res.r_s) == cert.r_s
        and float(res.r_s_plus_r_o) == cert.r_s_plus_r_o
        and bool(res.condition_iii) == cert.condition_iii
        and float(res.speed_margin) == cert.speed_margin
    )

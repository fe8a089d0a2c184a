"""Pure numerics of the safety radius: numpy and the standard library only.

An import-linter contract (``pyproject.toml``) forbids this package from
importing the service's I/O layers (registry, API, wire, monitor) and any
web, database or messaging library.
"""

from utm.core.inverse import INVERSE_PARAMETERS, InverseResult, max_tolerable
from utm.core.radius import (
    FORMULA_NAME,
    FORMULA_VERSION,
    Fleet,
    PairRadii,
    RadiusInputs,
    RadiusResult,
    certify,
    certify_fleet,
    certify_pairs,
    filtered_rate_bound,
    noncooperative_condition,
    r_e,
    r_s,
    r_v,
)

__all__ = [
    "FORMULA_NAME",
    "FORMULA_VERSION",
    "INVERSE_PARAMETERS",
    "Fleet",
    "InverseResult",
    "PairRadii",
    "RadiusInputs",
    "RadiusResult",
    "certify",
    "certify_fleet",
    "certify_pairs",
    "filtered_rate_bound",
    "max_tolerable",
    "noncooperative_condition",
    "r_e",
    "r_s",
    "r_v",
]

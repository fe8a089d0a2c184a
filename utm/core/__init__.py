"""Pure numerics of the safety radius: numpy and the standard library only.

An import-linter contract (``pyproject.toml``) forbids this package from
importing the service's I/O layers (registry, API, wire, monitor) and any
web, database or messaging library.
"""

from utm.core.formula2 import (
    FORMULA2_NAME,
    FORMULA2_VERSION,
    HeldAgeResult,
    certify_held_age,
    monitor_threshold,
    safety_threshold,
    separation_core,
)
from utm.core.formulas import FORMULA_1, FORMULA_2, FORMULAS, TAU_DM_MEANING, FormulaInfo, formula_info
from utm.core.heldage import (
    age_bound,
    n_max_for_risk,
    packets_per_hour,
    run_probability_bound,
    run_probability_gilbert_elliott,
    run_probability_iid,
)
from utm.core.inverse import (
    HELD_AGE_INVERSE_PARAMETERS,
    INVERSE_PARAMETERS,
    InverseResult,
    max_tolerable,
    max_tolerable_held_age,
)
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
    "FORMULA2_NAME",
    "FORMULA2_VERSION",
    "FORMULAS",
    "FORMULA_1",
    "FORMULA_2",
    "FORMULA_NAME",
    "FORMULA_VERSION",
    "HELD_AGE_INVERSE_PARAMETERS",
    "INVERSE_PARAMETERS",
    "TAU_DM_MEANING",
    "Fleet",
    "FormulaInfo",
    "HeldAgeResult",
    "InverseResult",
    "PairRadii",
    "RadiusInputs",
    "RadiusResult",
    "age_bound",
    "certify",
    "certify_fleet",
    "certify_held_age",
    "certify_pairs",
    "filtered_rate_bound",
    "formula_info",
    "max_tolerable",
    "max_tolerable_held_age",
    "monitor_threshold",
    "n_max_for_risk",
    "noncooperative_condition",
    "packets_per_hour",
    "r_e",
    "r_s",
    "r_v",
    "run_probability_bound",
    "run_probability_gilbert_elliott",
    "run_probability_iid",
    "safety_threshold",
    "separation_core",
]

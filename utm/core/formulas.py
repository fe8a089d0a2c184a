"""Which formula produced a number: name, version, and what its inputs mean.

Every certificate records one of these.  Both formulas read ``tau_dm`` the
same way (:data:`TAU_DM_MEANING`); they differ in how they treat loss.
"""

from __future__ import annotations

from dataclasses import dataclass

from utm.core.formula2 import FORMULA2_NAME, FORMULA2_VERSION
from utm.core.radius import FORMULA_NAME, FORMULA_VERSION
from utm.errors import DomainError

__all__ = ["FORMULAS", "FORMULA_1", "FORMULA_2", "TAU_DM_MEANING", "FormulaInfo", "formula_info"]

TAU_DM_MEANING = (
    "transport delay: bound on receive time minus send time of every packet that counts as received; "
    "a later packet counts as lost (Remark 3). The wait for the next packet is not part of it."
)


@dataclass(frozen=True)
class FormulaInfo:
    """A formula's identity and the reading of its inputs, as stated in every certificate."""

    name: str
    version: str
    loss_model: str
    guarantee: str
    tau_dm_meaning: str = TAU_DM_MEANING


FORMULA_1 = FormulaInfo(
    name=FORMULA_NAME,
    version=FORMULA_VERSION,
    loss_model="averaged receiver of Remark 2: theta_m T_s / (1 - theta_m) v_o is the mean extra age of a loss run",
    guarantee=(
        "the paper's Theorem 2; not a bound on a hold-last-value link: runs of lost packets and the wait for the "
        "next packet are not covered (docs/formula2.md, docs/montecarlo.md)"
    ),
)

FORMULA_2 = FormulaInfo(
    name=FORMULA2_NAME,
    version=FORMULA2_VERSION,
    loss_model="hold-last-value receiver with at most n_max packets lost in a row; held age < tau_dm + (n_max + 1) T_s",
    guarantee=(
        "docs/formula2.md Theorem B: no collision while the held age stays within the certificate's age bound, "
        "under condition (iii), for a controller that escapes at full speed on and inside the sphere"
    ),
)

FORMULAS: dict[str, FormulaInfo] = {f.name: f for f in (FORMULA_1, FORMULA_2)}


def formula_info(name: str) -> FormulaInfo:
    """The formula called ``name``; :class:`utm.errors.DomainError` for an unknown one."""
    try:
        return FORMULAS[name]
    except KeyError:
        raise DomainError("formula", f"unknown formula {name!r}; known: {', '.join(FORMULAS)}") from None

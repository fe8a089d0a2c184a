"""Which formula a request asks for and which one an answer comes from (API models).

Every request that computes or issues a radius may name ``formula``
(default formula 2, ``utm/held-age-bound``) and, for formula 2, either
``n_max`` or ``risk_per_hour`` (default 1e-6 per flight hour).  Every answer
says which formula produced it, in full (:class:`Formula`: name, version,
loss model, guarantee, the meaning of ``tau_dm``), and for formula 2 the
loss-run bound and age bound it holds under (:class:`HeldAge`).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field

from utm.api.models_base import ApiModel
from utm.core import FORMULA2_NAME, FORMULA2_VERSION, FORMULA_NAME, FORMULAS, TAU_DM_MEANING, FormulaInfo
from utm.registry.radius_policy import DEFAULT_RISK_PER_HOUR, FormulaChoice

__all__ = ["Formula", "FormulaChoiceIn", "FormulaList", "FormulaName", "HeldAge"]

FormulaName = Literal["quan-fu-cai-2022/theorem-2", "utm/held-age-bound"]
assert set(FORMULAS) == set(FormulaName.__args__)  # type: ignore[attr-defined]
assert FORMULA2_NAME == "utm/held-age-bound"  # the request's default below

_N_MAX_LIMIT = 100_000  # utm.core.heldage refuses longer runs: a dead link, not a lossy one
MIN_RISK_PER_HOUR = 1e-12
"""Smallest accepted risk per flight hour: far below any airworthiness target (1e-9), and far above the
subnormal numbers whose logarithm the n_max search cannot take."""


class FormulaChoiceIn(ApiModel):
    """The formula to use; formula 2 takes ``n_max`` or ``risk_per_hour`` (not both), else the default risk."""

    formula: FormulaName = Field(
        default="utm/held-age-bound",
        description=f"{FORMULA2_NAME!r} (default, docs/formula2.md Theorem B) or {FORMULA_NAME!r} (the paper).",
    )
    risk_per_hour: Annotated[float, Field(ge=MIN_RISK_PER_HOUR, lt=1, allow_inf_nan=False, strict=True)] | None = Field(
        default=None,
        description=(
            f"Formula 2: accepted probability per flight hour of a loss run longer than n_max "
            f"(default {DEFAULT_RISK_PER_HOUR:g}); n_max is the smallest run that meets it."
        ),
    )
    n_max: Annotated[int, Field(ge=0, le=_N_MAX_LIMIT, strict=True)] | None = Field(
        default=None, description="Formula 2: most packets lost in a row, given instead of risk_per_hour."
    )

    def formula_choice(self) -> FormulaChoice:
        """The registry's choice; :class:`utm.errors.DomainError` (422 naming the field) for a meaningless one."""
        return FormulaChoice.of(self.formula, risk_per_hour=self.risk_per_hour, n_max=self.n_max)


class Formula(BaseModel):
    """Which formula produced a number, and how it reads its inputs; bumped whenever the number could change."""

    name: str = Field(examples=[FORMULA2_NAME])
    version: str = Field(examples=[FORMULA2_VERSION])
    loss_model: str | None = Field(default=None, description="How the formula treats packet loss.")
    guarantee: str | None = Field(default=None, description="What the number guarantees, and under what.")
    tau_dm_meaning: str | None = Field(
        default=TAU_DM_MEANING,
        description="How tau_dm was read; null on certificates issued before one meaning was pinned.",
    )

    @classmethod
    def of(cls, info: FormulaInfo) -> Formula:
        """The model of a core formula descriptor."""
        return cls(
            name=info.name,
            version=info.version,
            loss_model=info.loss_model,
            guarantee=info.guarantee,
            tau_dm_meaning=info.tau_dm_meaning,
        )

    @classmethod
    def stored(cls, name: str, version: str, tau_dm_meaning: str | None) -> Formula:
        """The model of a stored certificate's formula (loss model and guarantee when the formula is known)."""
        info = FORMULAS.get(name)
        known = info is not None and info.version == version
        return cls(
            name=name,
            version=version,
            loss_model=info.loss_model if known and info else None,
            guarantee=info.guarantee if known and info else None,
            tau_dm_meaning=tau_dm_meaning,
        )


class HeldAge(BaseModel):
    """Formula 2's loss-run assumption: the radius holds while the held obstacle data is younger than ``age_bound``."""

    n_max: int = Field(description="Most packets of the obstacle's broadcast lost in a row.")
    age_bound: float = Field(description="tau_dm + (n_max + 1) T_s (s).")
    risk_per_hour: float | None = Field(description="The target n_max was derived from; null when n_max was given.")
    run_probability: float = Field(
        description="Union bound on P(a longer run in one flight hour), i.i.d. loss at theta_m; not for bursty links."
    )


class FormulaList(BaseModel):
    """The formulas the service knows, and the one it uses when a request names none."""

    default: str
    default_risk_per_hour: float
    formulas: list[Formula]

"""Request and response models of the stateless calculator (``/v1/radius``, ``/v1/radius/inverse``).

Numbers are SI (m, s, m/s) and keep the paper's symbols; bounds are validated
here so that a 422 names the exact field (``link.theta_m``); :mod:`utm.core`
checks them again and remains the authority.
"""

from __future__ import annotations

from typing import Literal, Self

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from utm.api.formula import Formula, FormulaChoiceIn, HeldAge
from utm.api.models_base import TAU_DM_DESCRIPTION, ApiModel, Bound, Interval, Positive, Probability
from utm.core import HELD_AGE_INVERSE_PARAMETERS, INVERSE_PARAMETERS

__all__ = [
    "ConditionIII",
    "InverseAnswer",
    "InverseParameterName",
    "InverseRequest",
    "InverseResponse",
    "LinkIn",
    "ObstacleIn",
    "OwnshipIn",
    "RadiusRequest",
    "RadiusResponse",
]


class OwnshipIn(ApiModel):
    """The ownship UAV (Assumption 1 for its navigation noise)."""

    r_m: Bound = Field(description="Physical radius (m).")
    l: Positive = Field(description="Maneuver constant of the velocity autopilot (1/s).")
    v_m: Bound = Field(description="Speed bound ||v_c|| <= v_m (m/s).")
    b: Bound = Field(description="Bound on the ownship's estimate noise ||eps|| (m).")
    v_b: Bound = Field(description="Bound on its rate ||eps'|| (m/s).")


class ObstacleIn(ApiModel):
    """The obstacle: either ``v_o`` directly, or as a UAV with ``v_m_o`` and ``l_o``.

    For a UAV obstacle ``v_o = v_m_o * max(1, 2 l_o / l - 1)`` (``utm.core.filtered_rate_bound``):
    the ownship builds the obstacle's filtered position with its own ``l``.
    """

    # The rule of the validator below, stated in the document (JSON Schema): v_o alone, or v_m_o with l_o.
    model_config = ConfigDict(
        json_schema_extra={
            "oneOf": [
                {
                    "required": ["v_o"],
                    "properties": {"v_o": {"type": "number"}, "v_m_o": {"type": "null"}, "l_o": {"type": "null"}},
                },
                {
                    "required": ["v_m_o", "l_o"],
                    "properties": {"v_o": {"type": "null"}, "v_m_o": {"type": "number"}, "l_o": {"type": "number"}},
                },
            ]
        }
    )

    r_o: Bound = Field(description="Obstacle radius (m).")
    v_o: Bound | None = Field(None, description="Bound on the obstacle's filtered-position rate ||xi_o'|| (m/s).")
    v_m_o: Bound | None = Field(None, description="Speed bound of an obstacle UAV (m/s); give with l_o, not v_o.")
    l_o: Positive | None = Field(None, description="Maneuver constant of an obstacle UAV (1/s); give with v_m_o.")
    b_o: Bound = Field(description="Bound on the obstacle estimate's noise ||eps_o|| (m).")
    v_bo: Bound = Field(description="Bound on its rate ||eps_o'|| (m/s).")

    @model_validator(mode="after")
    def _one_way_to_give_v_o(self) -> Self:
        as_uav = self.v_m_o is not None or self.l_o is not None
        if self.v_o is not None and as_uav:
            raise ValueError("give either v_o, or v_m_o and l_o (an obstacle UAV), not both")
        if self.v_o is None and (self.v_m_o is None or self.l_o is None):
            raise ValueError("give v_o, or both v_m_o and l_o (an obstacle UAV)")
        return self


class LinkIn(ApiModel):
    """The broadcast link from obstacle to ownship (Assumption 2)."""

    T_s: Interval = Field(description="Interval between packets (s).")
    tau_dm: Bound = Field(description=TAU_DM_DESCRIPTION)
    theta_m: Probability = Field(description="Bound on the packet-loss probability, 0 <= theta_m < 1.")


class RadiusRequest(FormulaChoiceIn):
    """One directed pair: the radius the ownship must keep from the obstacle, by formula 2 unless asked otherwise."""

    ownship: OwnshipIn
    obstacle: ObstacleIn
    link: LinkIn


class ConditionIII(BaseModel):
    """Theorem 1 (iii) for a non-cooperative obstacle: ``v_m >= v_o + v_b + v_bo``."""

    holds: bool
    speed_margin: float = Field(description="v_m - (v_o + v_b + v_bo) (m/s); negative when it fails.")


class RadiusResponse(BaseModel):
    """The radius of one directed pair by ``formula``; keep ``||e_o|| >= r_s_plus_r_o``."""

    r_v: float = Field(description="(v_m + v_o) / l (m).")
    r_e: float = Field(
        description=(
            "Formula 2: (v_o + v_bo) (tau_dm + (n_max + 1) T_s) + b + b_o; "
            "formula 1: theta_m T_s / (1 - theta_m) v_o + v_o tau_dm + b + b_o (m)."
        )
    )
    r_s: float = Field(description="sqrt((r_m + r_o)^2 + r_v^2) + r_e - r_o (m).")
    r_s_plus_r_o: float = Field(description="Threshold on the estimated filtered-position distance ||e_o|| (m).")
    v_o: float = Field(description="The obstacle rate bound used (m/s): given, or from v_m_o and l_o.")
    v_o_source: Literal["given", "filtered_rate_bound"]
    condition_iii: ConditionIII
    formula: Formula
    held_age: HeldAge | None = Field(description="Formula 2's loss-run bound and age bound; null for formula 1.")


InverseParameterName = Literal["tau_dm", "theta_m", "b", "b_o", "T_s", "n_max"]
assert set(INVERSE_PARAMETERS) | set(HELD_AGE_INVERSE_PARAMETERS) == set(InverseParameterName.__args__)  # type: ignore[attr-defined]


class InverseRequest(RadiusRequest):
    """How large may each asked bound be, everything else fixed, for ``r_s <= budget``?

    The value given for an asked parameter is ignored for its own question and
    used as fixed for the others.
    """

    budget: Bound = Field(description="Largest acceptable r_s (m); compare r_s, not r_s + r_o.")
    parameters: list[InverseParameterName] | None = Field(
        default=None,
        min_length=1,
        max_length=len(InverseParameterName.__args__),  # type: ignore[attr-defined]
        json_schema_extra={"uniqueItems": True},
        description=(
            "Which bounds to solve for, each at most once (default: all of the formula's). "
            "n_max is formula 2's only, and formula 2 answers theta_m only under a risk (the default), "
            "not with n_max given: asking otherwise is refused (422)."
        ),
    )

    @field_validator("parameters")
    @classmethod
    def _distinct(cls, names: list[str] | None) -> list[str] | None:
        if names is not None and len(set(names)) != len(names):
            raise ValueError("each parameter at most once")
        return names


class InverseAnswer(BaseModel):
    """One answer: ``bounded`` (``max_value`` set), ``unbounded`` (no limit) or ``infeasible``."""

    parameter: InverseParameterName
    status: Literal["bounded", "unbounded", "infeasible"]
    max_value: float | None = Field(description="Largest tolerable value (SI), when bounded.")
    r_s_at_zero: float = Field(description="r_s with this parameter at its most favourable value (m).")


class InverseResponse(BaseModel):
    """Answers in the order asked."""

    budget: float
    answers: list[InverseAnswer]
    formula: Formula
    held_age: HeldAge | None = Field(
        description="Formula 2: the n_max held fixed for the answers other than n_max and theta_m; null for formula 1."
    )

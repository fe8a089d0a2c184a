"""The base of every API request model, and the numeric field types they share (SI units)."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["TAU_DM_DESCRIPTION", "ApiModel", "Bound", "Positive", "Probability"]

# strict: a JSON string "5" is not a number; allow_inf_nan=False: no "Infinity" either.
Bound = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
Probability = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False, strict=True)]

TAU_DM_DESCRIPTION = (
    "Bound on the transport delay (s): receive minus send time of every packet that counts as received; "
    "a later packet counts as lost. The wait for the next packet is not part of it (utm.core.TAU_DM_MEANING)."
)


class ApiModel(BaseModel):
    """Base of every request model: unknown fields are refused, so a misspelt bound is not ignored."""

    model_config = ConfigDict(extra="forbid")

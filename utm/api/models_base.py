"""The base of every API request model, and the numeric field types they share (SI units)."""

from __future__ import annotations

import datetime as dt
import re
from typing import Annotated

from pydantic import AwareDatetime, BaseModel, BeforeValidator, ConfigDict, Field

__all__ = [
    "MAX_MAGNITUDE",
    "MIN_POSITIVE",
    "MIN_T_S",
    "TAU_DM_DESCRIPTION",
    "ApiModel",
    "Bound",
    "Interval",
    "IsoDateTime",
    "Positive",
    "Probability",
]

MAX_MAGNITUDE = 1e9
"""Largest value of any physical input (m, s, m/s, 1/s): far beyond every real aircraft and link, and small
enough that no formula's arithmetic overflows (so a 422 names the input, not a result)."""
MIN_POSITIVE = 1e-9
"""Smallest value of an input that must be > 0 (``l``, ``l_o``): a smaller one makes ``r_v`` overflow."""
MIN_T_S = 1e-5
"""Smallest packet interval (s): formula 2 counts packets per flight hour and refuses more than 10^9."""

# strict: a JSON string "5" is not a number; allow_inf_nan=False: no "Infinity" either.
Bound = Annotated[float, Field(ge=0, le=MAX_MAGNITUDE, allow_inf_nan=False, strict=True)]
Positive = Annotated[float, Field(ge=MIN_POSITIVE, le=MAX_MAGNITUDE, allow_inf_nan=False, strict=True)]
Interval = Annotated[float, Field(ge=MIN_T_S, le=MAX_MAGNITUDE, allow_inf_nan=False, strict=True)]
Probability = Annotated[float, Field(ge=0, lt=1, allow_inf_nan=False, strict=True)]

_ISO_8601 = re.compile(r"^\d{4}-\d{2}-\d{2}[Tt ]\d{2}:\d{2}")


def _iso_8601_only(value: object) -> object:
    # pydantic reads a bare number (91, "91") as seconds since 1970; a time here is ISO 8601 text only.
    if isinstance(value, str) and _ISO_8601.match(value):
        return value
    if isinstance(value, dt.datetime):
        return value
    raise ValueError("must be an ISO 8601 date-time with a zone, e.g. 2026-01-31T12:00:00Z")


IsoDateTime = Annotated[AwareDatetime, BeforeValidator(_iso_8601_only)]
"""An ISO 8601 date-time with a time zone (``2026-01-31T12:00:00Z``); numbers are refused."""

TAU_DM_DESCRIPTION = (
    "Bound on the transport delay (s): receive minus send time of every packet that counts as received; "
    "a later packet counts as lost. The wait for the next packet is not part of it (utm.core.TAU_DM_MEANING)."
)


class ApiModel(BaseModel):
    """Base of every request model: unknown fields are refused, so a misspelt bound is not ignored."""

    model_config = ConfigDict(extra="forbid")

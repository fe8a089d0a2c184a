"""Response models of fleet certification jobs (``/v1/certifications/jobs``)."""

from __future__ import annotations

from datetime import datetime
from typing import Literal

from pydantic import BaseModel, Field

from utm.api.formula import Formula

__all__ = ["JobError", "JobOut", "JobResult"]

JobStatus = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class JobError(BaseModel):
    """Why a job failed; nothing it would have written was written."""

    field: str = Field(description="The input at fault (e.g. `vehicle_ids`, `theta_m`), or `job`.")
    detail: str


class JobResult(BaseModel):
    """What a succeeded job did."""

    issued: int = Field(description="Directed pairs certified (n_uav * (n - 1)).")
    superseded: int = Field(description="Previous certificates of those pairs superseded.")
    issued_at: datetime
    expires_at: datetime
    details: str = Field(description="Where to read the certificates, e.g. `/v1/certifications?vehicle_id=<id>`.")


class JobOut(BaseModel):
    """A fleet certification job: its state, progress, and outcome.

    ``pairs_done`` counts the rows written so far; they become visible all at once when the job
    succeeds (a failed or cancelled job writes no certificate).
    """

    id: str
    kind: Literal["fleet"] = "fleet"
    status: JobStatus
    vehicles: int
    pairs_total: int | None = Field(description="Directed pairs to certify; null until the fleet is read.")
    pairs_done: int
    progress: float | None = Field(description="pairs_done / pairs_total, 0 to 1; null until pairs_total is known.")
    attempts: int = Field(description="Runs so far (a job whose worker died is run again).")
    issued_by: str
    phase: Literal["design", "flight"]
    validity_s: float
    formula: Formula
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    cancel_requested_at: datetime | None
    error: JobError | None
    result: JobResult | None
    self_url: str = Field(description="This job: GET it for progress; POST `<self_url>/cancel` to stop it.")

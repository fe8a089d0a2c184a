"""Monitor options from ``UTM_MONITOR_*`` environment variables, beside :class:`utm.settings.Settings`.

Kept in the monitor's package so that the service's one settings object
does not grow a field per monitor threshold; entry points build both once
and pass them down explicitly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from utm.monitor.config import Airspace, MonitorConfig
from utm.monitor.service import ServiceConfig
from utm.settings import Settings
from utm.wire.geodesy import EnuFrame

__all__ = ["MonitorSettings"]


class MonitorSettings(BaseSettings):
    """Every field can be set as ``UTM_MONITOR_<FIELD>``; SI units."""

    model_config = SettingsConfigDict(env_prefix="UTM_MONITOR_", extra="ignore")

    enabled: bool = Field(True, description="Run the monitor inside `utm serve`.")
    policy: Literal["certificate", "recompute"] = "certificate"
    threshold: Literal["held_age", "fixed"] = Field(
        "held_age", description="Violation threshold: Theorem A' with held ages (held_age) or r_s + r_o (fixed)."
    )
    period_s: float = Field(0.1, gt=0, le=10, description="Evaluation period (s).")
    reload_s: float = Field(5.0, gt=0, description="Registry reload period (s).")
    link_check_s: float = Field(1.0, gt=0)
    link_publish_s: float = Field(5.0, gt=0)
    link_record_s: float = Field(30.0, gt=0)
    advisory_frac: float = Field(0.5, ge=0)
    advisory_m: float = Field(0.0, ge=0)
    hysteresis_frac: float = Field(0.05, ge=0)
    hysteresis_m: float = Field(0.5, ge=0)
    min_dwell_s: float = Field(1.0, ge=0)
    uncertified_proximity_m: float = Field(100.0, ge=0)
    clock_tolerance_s: float = Field(0.5, ge=0)
    track_expiry_s: float = Field(60.0, gt=0)
    airspace_range_m: float = Field(50_000.0, gt=0, description="Horizontal extent around the ENU origin (m).")
    airspace_floor_m: float = Field(-500.0, description="Lowest accepted ENU up (m).")
    airspace_ceiling_m: float = Field(10_000.0, description="Highest accepted ENU up (m).")
    restart_grace_s: float = Field(10.0, ge=0)
    plausibility: bool = Field(
        True, description="Refuse states their held track cannot have reached (anti-lockout, docs/monitor.md)."
    )
    plausible_speed_mps: float = Field(150.0, ge=0, description="Gate speed bound without registered bounds (m/s).")
    plausible_noise_m: float = Field(100.0, ge=0, description="Gate noise bound without registered bounds (m).")
    state_file: Path | None = Field(
        None, description="Open conflicts for restarts; default <data_dir>/monitor-open.json."
    )
    alert_cache: int = Field(
        4,
        ge=0,
        le=1000,
        description="Last alerts per alert key kept for subscribers that (re)join (Zenoh advanced publisher); 0: off.",
    )
    alert_sessions: int = Field(
        4,
        ge=1,
        le=64,
        description="Zenoh sessions utm monitor spreads its alert publishers over as a client of routers "
        "(declaring is cheaper in each); a peer uses one.",
    )

    def engine_config(self) -> MonitorConfig:
        r = self.airspace_range_m
        return MonitorConfig(
            policy=self.policy,
            threshold=self.threshold,
            # a quiet evaluation must also cover the time until the next one (docs/monitor.md)
            age_margin_s=self.period_s,
            advisory_frac=self.advisory_frac,
            advisory_m=self.advisory_m,
            hysteresis_frac=self.hysteresis_frac,
            hysteresis_m=self.hysteresis_m,
            min_dwell_s=self.min_dwell_s,
            uncertified_proximity_m=self.uncertified_proximity_m,
            clock_tolerance_s=self.clock_tolerance_s,
            track_expiry_s=self.track_expiry_s,
            plausibility=self.plausibility,
            plausible_speed_mps=self.plausible_speed_mps,
            plausible_noise_m=self.plausible_noise_m,
            airspace=Airspace((-r, r), (-r, r), (self.airspace_floor_m, self.airspace_ceiling_m), max_range_m=r),
        )

    def service_config(self, settings: Settings) -> ServiceConfig:
        return ServiceConfig(
            airspace=settings.airspace,
            frame=EnuFrame(settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0),
            period_s=self.period_s,
            reload_s=self.reload_s,
            link_check_s=self.link_check_s,
            link_publish_s=self.link_publish_s,
            link_record_s=self.link_record_s,
            state_file=self.state_file or settings.data_dir / "monitor-open.json",
            restart_grace_s=self.restart_grace_s,
            alert_cache=self.alert_cache,
        )

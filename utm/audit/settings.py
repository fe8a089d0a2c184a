"""Recorder options from ``UTM_AUDIT_*`` environment variables, beside :class:`utm.settings.Settings`."""

from __future__ import annotations

from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from utm.audit.recorder import RecorderConfig
from utm.settings import Settings
from utm.wire.geodesy import EnuFrame

__all__ = ["AuditSettings"]


class AuditSettings(BaseSettings):
    """Every field can be set as ``UTM_AUDIT_<FIELD>``; sizes in MB, times in s."""

    model_config = SettingsConfigDict(env_prefix="UTM_AUDIT_", extra="ignore")

    enabled: bool = Field(True, description="Record inside `utm serve`.")
    out_dir: Path | None = Field(None, description="Folder of the MCAP files; default <data_dir>/recordings.")
    flush_interval_s: float = Field(
        1.0, gt=0, le=60, description="Chunk flush + fsync period (s): the most a crash loses."
    )
    rotate_mb: float = Field(512.0, gt=0, description="Rotate after this many MB.")
    rotate_s: float = Field(3600.0, gt=0, description="Rotate after this many seconds.")
    scene_hz: float = Field(10.0, ge=0, description="Foxglove scene rate (0: off).")
    queue_max: int = Field(1_000_000, ge=1, description="Messages held in memory before dropping.")
    record_truth: bool = Field(True, description="Also subscribe to the truth keys (simulations).")

    def recorder_config(self, settings: Settings) -> RecorderConfig:
        """The :class:`RecorderConfig` for the service's airspace."""
        return RecorderConfig(
            out_dir=self.out_dir if self.out_dir is not None else settings.data_dir / "recordings",
            airspace=settings.airspace,
            frame=EnuFrame(settings.airspace_lat0, settings.airspace_lon0, settings.airspace_alt0),
            flush_interval_s=self.flush_interval_s,
            rotate_bytes=int(self.rotate_mb * 1e6),
            rotate_interval_s=self.rotate_s,
            scene_rate_hz=self.scene_hz,
            queue_max=self.queue_max,
        )

"""Signing options from ``UTM_SIGNING_*`` environment variables, beside :class:`utm.settings.Settings`."""

from __future__ import annotations

import datetime as dt
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from utm.settings import Settings

__all__ = ["SigningSettings"]


class SigningSettings(BaseSettings):
    """Every field can be set as ``UTM_SIGNING_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="UTM_SIGNING_", extra="ignore")

    keys_dir: Path | None = Field(
        None, description="The key directory (keyring.json and one 0600 PEM per key); default <data_dir>/signing."
    )
    issuer: str | None = Field(
        None,
        min_length=1,
        max_length=200,
        description="The `iss` of every certificate and revocation list; default urn:utm:<airspace>.",
    )
    auto_init: bool = Field(
        True, description="Create the key directory with a first key when the service starts without one."
    )
    revocations_ttl_s: int = Field(
        3600, ge=60, le=7 * 86400, description="Lifetime (exp - iat, s) of the signed revocation list."
    )

    def resolved_keys_dir(self, settings: Settings) -> Path:
        """``keys_dir`` or ``<data_dir>/signing``."""
        return self.keys_dir if self.keys_dir is not None else settings.data_dir / "signing"

    def resolved_issuer(self, settings: Settings) -> str:
        """``issuer`` or ``urn:utm:<airspace>``."""
        return self.issuer if self.issuer is not None else f"urn:utm:{settings.airspace}"

    @property
    def revocations_ttl(self) -> dt.timedelta:
        return dt.timedelta(seconds=self.revocations_ttl_s)

"""One settings object for the whole service, read from ``UTM_*`` environment variables.

Entry points build it once (``Settings()``) and pass it down explicitly;
nothing reads the environment anywhere else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings"]


class Settings(BaseSettings):
    """Service configuration.  Every field can be set as ``UTM_<FIELD>``."""

    model_config = SettingsConfigDict(env_prefix="UTM_", extra="ignore")

    data_dir: Path = Field(Path("var"), description="Where the embedded default keeps its files.")
    database_url: str | None = Field(
        None,
        description="SQLAlchemy URL of the registry; default: SQLite file <data_dir>/utm.sqlite3.",
    )
    # Zenoh and airspace (utm.transport builds the zenoh.Config from these; lists are JSON in the environment).
    zenoh_mode: Literal["peer", "client", "router"] = Field(default="peer", description="Zenoh session mode.")
    zenoh_listen: list[str] = Field(default_factory=list, description='Endpoints to listen on, ["tcp/127.0.0.1:7447"].')
    zenoh_connect: list[str] = Field(default_factory=list, description="Endpoints to connect to (routers, peers).")
    # Bus security (utm.bus, docs/bus.md).
    bus_credential: Path | None = Field(
        None, description="Credential directory from `utm bus issue` (ca.pem, cert.pem, key.pem): mutual TLS."
    )
    bus_dev: bool = Field(
        False, description="Local development run: let utm serve/monitor/record use an unauthenticated bus."
    )
    airspace: str = Field(
        default="default", pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$", description="Airspace key chunk."
    )
    airspace_lat0: float = Field(default=47.3977, ge=-89.9, le=89.9, description="ENU origin WGS84 latitude (deg).")
    airspace_lon0: float = Field(default=8.5456, ge=-180.0, le=180.0, description="ENU origin WGS84 longitude (deg).")
    airspace_alt0: float = Field(
        default=488.0, ge=-500.0, le=100_000.0, description="ENU origin height above ellipsoid (m)."
    )

    # OAuth 2 access tokens beside the API keys (utm.api.tokens, docs/auth.md); off while jwt_jwks is unset.
    jwt_jwks: str | None = Field(
        None,
        description="JWKS that signs access tokens: a file path (re-read when it changes) or an https:// URL;"
        " unset = API keys only.",
    )
    jwt_issuer: str | None = Field(None, max_length=512, description="Required `iss` of access tokens.")
    jwt_audience: str | None = Field(None, max_length=512, description="Required `aud` of access tokens.")
    jwt_max_lifetime_s: float = Field(
        3600.0, gt=0, le=3600.0, description="Longest accepted token lifetime, exp - iat and exp - now (s)."
    )
    jwt_leeway_s: float = Field(10.0, ge=0, le=60.0, description="Clock skew allowed on exp, nbf and iat (s).")
    jwt_operator_claim: str = Field(
        "utm_operator", min_length=1, max_length=64, description="Claim that names a utm.operator token's operator."
    )
    jwt_jwks_timeout_s: float = Field(5.0, gt=0, le=60.0, description="Bound on one JWKS URL fetch (s).")
    jwt_jwks_cache_s: float = Field(300.0, ge=1.0, le=86_400.0, description="How long a fetched JWKS is kept (s).")

    @model_validator(mode="after")
    def _tokens_need_issuer_and_audience(self) -> Settings:
        if self.jwt_jwks and not (self.jwt_issuer and self.jwt_audience):
            raise ValueError("UTM_JWT_JWKS is set: UTM_JWT_ISSUER and UTM_JWT_AUDIENCE must be set too")
        return self

    # The API's limits (utm.api.limits, docs/api.md).
    max_body_bytes: int = Field(
        default=1_048_576,
        ge=1024,
        le=1 << 30,
        description="Largest request body (bytes); larger ones get 413. The largest fleet request is about 70 kB.",
    )
    rate_limit: str = Field(
        default="1000/second",
        description='Requests per identity (key or token), a `limits` rate string ("100/second;5000/minute"); "off".',
    )
    rate_limit_storage: str = Field(
        default="memory://",
        description="Where the rate counters live (a `limits` storage URI); one shared store for several workers.",
    )
    rate_limit_strategy: Literal["fixed-window", "moving-window", "sliding-window-counter"] = Field(
        default="fixed-window", description="How the `limits` library counts a window."
    )
    api_fast_path: bool = Field(
        default=True,
        description="Answer valid, authenticated POST /v1/radius without FastAPI's routing (utm.api.fastpath).",
    )
    bootstrap_admin_key: SecretStr | None = Field(
        default=None,
        description="An admin secret (utm_..., >= 32 characters) installed at start-up if no admin key exists.",
    )

    @field_validator("rate_limit")
    @classmethod
    def _rate_limit_parses(cls, value: str) -> str:
        value = value.strip()
        if value.lower() in ("", "off", "none", "false", "0"):
            return "off"
        from limits import parse_many  # only the check needs it here

        try:
            parse_many(value)
        except ValueError as exc:
            raise ValueError(f"not a rate limit ({exc}); e.g. 1000/second or 100/second;5000/minute") from None
        return value

    def with_overrides(self, **values: object) -> Settings:
        """A copy with the given fields replaced (``None`` = keep), validated like the environment.

        For command-line options that override ``UTM_*`` variables; raises pydantic's ValidationError.
        """
        given = {name: value for name, value in values.items() if value is not None}
        return type(self).model_validate({**self.model_dump(), **given})

    def resolved_database_url(self) -> str:
        """The registry URL: ``database_url`` or the embedded SQLite file."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'utm.sqlite3').as_posix()}"

"""One settings object for the whole service, read from ``UTM_*`` environment variables.

Entry points build it once (``Settings()``) and pass it down explicitly;
nothing reads the environment anywhere else.
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field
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

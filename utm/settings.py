"""One settings object for the whole service, read from ``UTM_*`` environment variables.

Entry points build it once (``Settings()``) and pass it down explicitly;
nothing reads the environment anywhere else.
"""

from __future__ import annotations

from pathlib import Path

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

    def resolved_database_url(self) -> str:
        """The registry URL: ``database_url`` or the embedded SQLite file."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'utm.sqlite3').as_posix()}"

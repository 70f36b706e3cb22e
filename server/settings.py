"""Server settings, read from ``QUADSAT_*`` environment variables (pydantic-settings).

Every setting can also be passed to :class:`Settings` directly (tests) or from the command line
(``quadsat serve --host … --port …``). Defaults are safe: loopback only, no CORS, a SQLite file in
the data directory, a local process pool.
"""
from __future__ import annotations

import ipaddress
import json
import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/quadsat`` (``~/.local/share/quadsat`` when unset)."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "quadsat"


def configured_data_dir() -> Path:
    """The data directory as the server's settings give it, without reading its other settings.

    Returns
    -------
    Path
        ``QUADSAT_DATA_DIR`` when set, else :func:`default_data_dir` (the default of
        :attr:`Settings.data_dir`).
    """
    value = os.environ.get("QUADSAT_DATA_DIR")
    return Path(value) if value else default_data_dir()


def cflib_cache_dir() -> Path:
    """Where ``quadsat fly crazyflie`` and ``fly-loop --link crazyflie`` let cflib cache a vehicle's tables of contents.

    Returns
    -------
    Path
        ``<data directory>/cflib-cache`` (:func:`configured_data_dir`): never the current
        directory (cflib's examples use ``./cache``).
    """
    return configured_data_dir() / "cflib-cache"


LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")


def is_loopback(host: str) -> bool:
    """True when ``host`` only accepts connections from this machine.

    ``localhost`` and loopback addresses (127.0.0.0/8, ::1) count; every other name or address,
    including the wildcards ``0.0.0.0`` and ``::``, does not.
    """
    name = host.strip().strip("[]")
    if name.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


class InsecureBindError(ValueError):
    """Refusal to listen on a non-loopback address without an API token."""


class Settings(BaseSettings):
    """Settings of the quadsat server (environment prefix ``QUADSAT_``)."""

    model_config = SettingsConfigDict(env_prefix="QUADSAT_", extra="ignore")

    host: str = Field("127.0.0.1", min_length=1, description="Address the API listens on.")
    port: int = Field(8000, ge=0, le=65535, description="API port (0: any free port).")
    viser_port: int = Field(8080, ge=0, le=65535, description="Port of the viser live 3D view.")
    live_view: bool = Field(True, description="Start the viser live view with the app.")
    insecure: bool = Field(False, description="Allow a non-loopback host without an API token.")
    data_dir: Path = Field(default_factory=default_data_dir, description="Where the database file lives.")
    database_url: str | None = Field(None, description="SQLAlchemy URL; default sqlite:///<data_dir>/quadsat.db.")
    web_dir: Path | None = Field(None, description="Folder of the web page served at / (default: the repository's web/).")
    executor: Literal["local", "dask"] = Field("local", description="Batch executor.")
    dask_scheduler_address: str | None = Field(
        None, description="Dask scheduler (tcp://host:8786); unset with executor=dask starts a local cluster.")
    workers: int | None = Field(None, ge=1, le=512, description="Local pool processes (default: CPU count).")
    batch_chunk_size: int | None = Field(
        None, ge=1, le=100_000, description="Members per chunk (default: a few chunks per worker, at most 256).")
    max_duration_s: float = Field(600.0, gt=0, le=3600, description="Longest simulated duration a request may ask for (s).")
    max_batch_size: int = Field(10_000, ge=1, le=100_000, description="Most members in one batch.")
    max_queued_jobs: int = Field(8, ge=1, le=10_000, description="Most batches queued or running at once.")
    max_waiting_runs: int = Field(16, ge=1, le=10_000, description="Most single runs waiting for the simulator.")
    max_request_bytes: int = Field(1_000_000, ge=1024, description="Largest request body (bytes).")
    max_series_rows: int = Field(20_001, ge=2, le=2_000_001, description="Most stored rows of a run's series.")
    api_token: SecretStr | None = Field(None, description="Bearer token every /api route but health requires.")
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Origins allowed by CORS (comma-separated or JSON list); none by default.")
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=lambda: list(LOOPBACK_NAMES),
        description="Host header names the server answers (comma-separated or JSON list; '*.example.com' "
                    "wildcards, '*' for any); loopback names by default, against DNS rebinding. The --host "
                    "address is always allowed.")
    viser_host: str = Field("127.0.0.1", min_length=1,
                            description="Address of the viser live view; it has no token or host check, so it "
                                        "stays on loopback unless set here.")
    max_memory_mb: float = Field(4096.0, gt=0, le=1_048_576,
                                 description="Largest memory one run or one batch chunk may need (MiB, estimated "
                                             "before it starts); sized so two pool workers and the API fit in "
                                             "24 GiB.")
    run_wait_s: float = Field(60.0, gt=0, le=3600,
                              description="Longest a single run waits for the simulator before a 429 (s).")
    batch_stall_s: float = Field(1800.0, gt=0, le=86_400,
                                 description="A running batch with no finished chunk for this long fails with a "
                                             "reason (s).")
    max_stored_runs: int | None = Field(None, ge=1, le=10**9,
                                        description="Keep at most this many runs and batches; oldest first go "
                                                    "(running batches never).")
    max_stored_mb: float | None = Field(None, gt=0, le=10**9,
                                        description="Keep the stored series and members under this size (MiB); "
                                                    "oldest first go (running batches never).")

    @field_validator("api_token", mode="before")
    @classmethod
    def _empty_token_is_none(cls, v):
        if v is None:
            return None
        text = v.get_secret_value() if isinstance(v, SecretStr) else str(v)
        return text.strip() or None

    @field_validator("cors_origins", "allowed_hosts", mode="before")
    @classmethod
    def _split_origins(cls, v):
        if isinstance(v, str):
            text = v.strip()
            if text.startswith("["):
                return json.loads(text)
            return [part.strip() for part in text.split(",") if part.strip()]
        return v

    @field_validator("allowed_hosts")
    @classmethod
    def _host_patterns(cls, v: list[str]) -> list[str]:
        out = []
        for pattern in v:
            name = pattern.strip().lower()
            if name.startswith("[") and name.endswith("]"):
                name = name[1:-1]
            if not name or "*" in name[1:] or (name.startswith("*") and name != "*" and not name.startswith("*.")):
                raise ValueError(f"{pattern!r} is not a host name, an address, '*.domain' or '*'")
            out.append(name)
        return out

    @field_validator("dask_scheduler_address", "database_url", mode="before")
    @classmethod
    def _empty_is_none(cls, v):
        return v.strip() or None if isinstance(v, str) else v

    @property
    def resolved_database_url(self) -> str:
        """The database URL in use (the SQLite file in ``data_dir`` by default)."""
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(Path(self.data_dir) / 'quadsat.db').resolve()}"

    @property
    def trusted_hosts(self) -> list[str]:
        """Host header names answered: ``allowed_hosts`` and the address listened on (not a wildcard)."""
        hosts = list(self.allowed_hosts)
        name = self.host.strip().strip("[]").lower()
        if name not in ("0.0.0.0", "::", "") and name not in hosts:
            hosts.append(name)
        return hosts

    @property
    def token(self) -> str | None:
        """The API token in clear, or None."""
        return self.api_token.get_secret_value() if self.api_token is not None else None

    def check_exposure(self) -> None:
        """Refuse a non-loopback host without an API token unless ``insecure`` is set.

        Raises
        ------
        InsecureBindError
            Saying which setting to change.
        """
        if is_loopback(self.host) or self.token or self.insecure:
            return
        raise InsecureBindError(
            f"host {self.host!r} is reachable from other machines and no API token is set: set QUADSAT_API_TOKEN "
            "(or --token), or pass --insecure to serve without one")

"""Daemon settings: one pydantic-settings class.

Precedence (highest first): explicit overrides (command-line options) > environment
(``BENCHD_*``, e.g. ``BENCHD_DATABASE_URL``) > TOML file (``--config FILE``) > defaults.
Defaults give a fresh clone a simulated bench with SQLite under ``./var``.
"""

from __future__ import annotations

import contextvars
import dataclasses
import secrets
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from pydantic_settings import (
    BaseSettings,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

from benchd.protocol import ProtocolConfig
from benchd.storage import DEFAULT_BENCH_ID, SQLITE_NAME

# Protocol limits: names, defaults and rules are ProtocolConfig's (written once, there); the
# settings fields below only expose them to the environment and the TOML file.
_LIMITS = ProtocolConfig()

# The TOML file of the current load_settings() call (a class-level source needs it).
_TOML_FILE: contextvars.ContextVar[Path | None] = contextvars.ContextVar(
    "benchd_toml", default=None
)


class LabSettings(BaseModel):
    """The ``[lab]`` section: who calibrates, for whom, against what (certificate identities,
    ISO/IEC 17025 section 7.8.2.1 b, c, e).  A campaign may name its own ``customer`` and
    ``plate_certificates``; those win over these defaults."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    name: str = ""
    address: str = ""
    accreditation: str = Field(default="", description="accreditation body and number, or empty")
    customer: str = Field(default="", description="default customer when the campaign names none")
    authorised_by: str = Field(default="", description="name and function printed on the sign line")
    plate_certificates: dict[str, str] = Field(
        default_factory=dict, description="plate name -> the plate's own certificate id")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="BENCHD_", extra="forbid", frozen=True)

    # --- device --------------------------------------------------------------------------
    device_url: str | None = Field(
        None, description="driver URL (serial://, can://, replay://, sim://); None = simulated"
    )
    sim_format: Literal["kvh1750", "fogq"] = "kvh1750"
    sim_rate_hz: float = Field(200.0, gt=0, le=4000)
    sim_speed: float = Field(1.0, gt=0, le=1000, description="simulated clock acceleration")
    sim_seed: int = 0
    sim_plan: str = "standard"
    # --- storage -------------------------------------------------------------------------
    bench_id: str = Field(
        DEFAULT_BENCH_ID, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]{0,99}$",
        description="this bench's id, on every dataset, transition and audit row it writes; "
        "each daemon on a shared PostgreSQL needs its own (letters, digits, . _ -)")
    data_dir: Path = Path("var")
    database_url: str | None = Field(None, description="None = sqlite file under data_dir")
    db_busy_timeout_s: float = Field(
        30.0, gt=0, le=3600, description="SQLite: how long a write waits for another "
        "process's lock before the API answers 503 (the recorder keeps retrying)")
    memory_trim_s: float = Field(
        60.0, ge=0, le=86400, description="every so many seconds the daemon returns freed "
        "heap to the system (glibc malloc_trim; 0 = never): RSS stays flat on long runs")
    store_retry_s: float = Field(
        120.0, gt=0, le=3600, description="how long the recorder retries a transition's "
        "write while the database is locked; then the dataset ends interrupted")
    action_wait_s: float = Field(
        5.0, gt=0, le=600, description="how long an action waits for the bench lock "
        "held by a storage retry before answering 503")
    min_free_mb: float = Field(
        1024.0, ge=0, description="warn (/api/device storage.low) below this free space")
    # --- server --------------------------------------------------------------------------
    host: str = "127.0.0.1"
    port: int = Field(8765, ge=0, le=65535)
    token: str | None = Field(None, description="bearer token for POSTs; None = random")
    cors_origins: list[str] = Field(default_factory=list)
    allowed_hosts: list[str] = Field(
        default_factory=lambda: ["localhost", "127.0.0.1", "::1"],
        description="Host header names accepted (DNS-rebinding guard); add the bench's "
        "host name when serving beyond localhost; '*' accepts any")
    max_body_bytes: int = Field(
        1 << 20, ge=1024, description="largest JSON request body (zip imports: "
        "max_import_bytes)")
    max_import_bytes: int = Field(2 << 30, ge=1024, description="largest campaign zip")
    max_downloads: int = Field(
        2, ge=1, le=64, description="concurrent heavy downloads (CSV, zip); more get 503")
    # --- protocol limits (device time, seconds; counts): ProtocolConfig's fields ---------
    min_rest_s: float = _LIMITS.min_rest_s
    max_motion_s: float = _LIMITS.max_motion_s
    motion_start_timeout_s: float = _LIMITS.motion_start_timeout_s
    rest_timeout_s: float = _LIMITS.rest_timeout_s
    max_gaps: int = _LIMITS.max_gaps
    max_crc_errors: int = _LIMITS.max_crc_errors
    max_invalid: int = _LIMITS.max_invalid
    max_bus_errors: int = _LIMITS.max_bus_errors
    max_clock_drift_ppm: float = Field(
        _LIMITS.max_clock_drift_ppm,
        description="reject a dataset whose device clock drifts more (ppm)")
    # --- live stream ---------------------------------------------------------------------
    live_rate_hz: float = Field(20.0, gt=0, le=200)
    sse_queue: int = Field(256, ge=8, description="events buffered per client before dropping")
    ring_seconds: float = Field(600.0, gt=1)
    # --- solve jobs ----------------------------------------------------------------------
    solve_workers: int = Field(1, ge=1, le=16)
    solve_worker: Literal["daemon", "external"] = Field(
        "daemon", description="PostgreSQL: 'daemon' also runs a queue worker in the daemon; "
        "'external' leaves the lab's solves to `benchd worker` processes (SQLite: the daemon "
        "always runs its own solves)")
    solve_lease_s: float = Field(
        30.0, ge=1, le=3600, description="PostgreSQL queue: a worker's lease on a solve; "
        "renewed while it runs, another worker retries the solve once it expires")
    # --- certificate (ISO/IEC 17025 section 7.8) -----------------------------------------
    lab: LabSettings = Field(default_factory=LabSettings)
    # The flat keys of earlier configuration files; a [lab] value wins when both are set.
    lab_name: str = "IMU calibration laboratory"
    lab_address: str = ""
    customer: str = ""
    authorised_by: str = ""
    chromium_path: Path = Field(
        Path("/usr/bin/chromium"),
        description="headless Chromium that renders certificate PDFs (--print-to-pdf)")

    @field_validator("token")
    @classmethod
    def _token_length(cls, v: str | None) -> str | None:
        if v is not None and len(v) < 8:
            raise ValueError("token must have at least 8 characters")
        return v

    @model_validator(mode="after")
    def _limits(self) -> Settings:
        self.protocol_config()  # ProtocolConfig's own rules, with its messages
        return self

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        sources: list[PydanticBaseSettingsSource] = [init_settings, env_settings]
        toml = _TOML_FILE.get()
        if toml is not None:
            sources.append(TomlConfigSettingsSource(settings_cls, toml_file=toml))
        return tuple(sources)

    # --- derived -------------------------------------------------------------------------
    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / SQLITE_NAME).resolve()}"

    @property
    def resolved_device_url(self) -> str:
        if self.device_url:
            return self.device_url
        return (
            f"sim://?format={self.sim_format}&rate={self.sim_rate_hz:g}&plan={self.sim_plan}"
            f"&speed={self.sim_speed:g}&seed={self.sim_seed}"
        )

    @property
    def simulated(self) -> bool:
        return self.resolved_device_url.startswith("sim://")

    def lab_identity(self) -> dict[str, Any]:
        """The laboratory block of the certificate: the [lab] section over the flat keys."""
        lab = self.lab
        return {
            "name": lab.name or self.lab_name,
            "address": lab.address or self.lab_address,
            "accreditation": lab.accreditation,
            "customer": lab.customer or self.customer,
            "authorised_by": lab.authorised_by or self.authorised_by,
            "plate_certificates": dict(lab.plate_certificates),
        }

    def protocol_config(self) -> ProtocolConfig:
        """The protocol limits of these settings (every ProtocolConfig field)."""
        return ProtocolConfig(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(ProtocolConfig)})

    def protocol_limits(self) -> dict[str, Any]:
        """The protocol limits as plain data (for records and the API)."""
        return dataclasses.asdict(self.protocol_config())


def load_settings(config: Path | str | None = None, **overrides: Any) -> Settings:
    """Settings from ``config`` (TOML), the environment and ``overrides`` (None values are
    ignored, so unset command-line options fall through).  A random token if none is set."""
    if config is not None:
        config = Path(config)
        if not config.is_file():
            raise ValueError(f"--config {config}: no such file")
    given = {k: v for k, v in overrides.items() if v is not None}
    reset = _TOML_FILE.set(config)
    try:
        s = Settings(**given)
    finally:
        _TOML_FILE.reset(reset)
    if s.token is None:
        s = s.model_copy(update={"token": secrets.token_urlsafe(24)})
    return s

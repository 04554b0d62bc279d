"""Settings of the workbench, read from the environment with the `ROBOCAL_` prefix.

Nothing is built at import time: `Settings()` is created by whoever starts the app
(`robocal serve`, the tests) and passed to `create_app(settings)`.
"""

from __future__ import annotations

import contextlib
import ipaddress
import socket
from pathlib import Path
from typing import Annotated

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from robocal.measure.camera import DETECT_BUDGET_S  # a plain number: no OpenCV import


class Settings(BaseSettings):
    """Workbench settings (environment: ROBOCAL_DATA_DIR, ROBOCAL_DATABASE_URL, …)."""

    model_config = SettingsConfigDict(env_prefix="ROBOCAL_", extra="ignore")

    data_dir: Path = Field(default=Path("robocal-data"), description="directory of the SQLite file and job scratch")
    database_url: str | None = Field(default=None,
                                     description="any SQLAlchemy URL; default sqlite:///<data_dir>/robocal.db")
    api_token: SecretStr | None = Field(default=None,
                                        description="when set, every write needs 'Authorization: Bearer <token>'")
    host: str = Field(default="127.0.0.1", description="bind address (loopback by default)")
    port: int = Field(default=8000, ge=0, le=65535)
    viewer: bool = Field(default=True, description="start the 3D viewer (viser) with the app")
    viewer_port: int = Field(default=8080, ge=0, le=65535, description="3D viewer port (next free one if taken)")
    upload_limit_mb: float = Field(default=64.0, gt=0, description="largest accepted upload")
    workers: int = Field(default=1, ge=0,
                         description="solver processes started with the app (0: none, use `robocal worker`)")
    heartbeat_seconds: float = Field(default=1.0, gt=0)
    stale_after_seconds: float = Field(default=15.0, gt=0, description="a running job silent this long is recovered")
    max_attempts: int = Field(default=3, ge=1)
    seed_demo: bool = Field(default=True, description="seed a demo on an empty database")
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Host header names the API and the viewer answer to (DNS-rebinding guard); empty: the "
                    "loopback names, plus this machine's name and addresses when bound to a non-loopback "
                    "address; ['*'] turns the check off (behind a proxy that checks it)")
    job_timeout_seconds: float = Field(default=3600.0, gt=0,
                                       description="a job running longer than this is stopped and failed")
    camera_detect_budget_s: float = Field(default=DETECT_BUDGET_S, gt=0, le=600,
                                          description="time budget of the board search in one image of a camera "
                                                      "import, s (robocal's Chessboard.detect)")

    @field_validator("api_token", mode="before")
    @classmethod
    def _empty_token_is_none(cls, value: object) -> object:
        # ROBOCAL_API_TOKEN="" (an unset compose variable) means no token, not an empty one
        return None if value in ("", None) else value

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        # ROBOCAL_ALLOWED_HOSTS=cell3.plant,10.0.0.7 reads as a list, as an engineer writes it
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @property
    def upload_limit_bytes(self) -> int:
        return int(self.upload_limit_mb * 1024 * 1024)

    def resolved_allowed_hosts(self) -> frozenset[str] | None:
        """Lower-case host names (no port) a request may name in `Host`; None: any."""
        if "*" in self.allowed_hosts:
            return None
        hosts = {"localhost", "127.0.0.1", "::1", *(h.lower().strip("[]") for h in self.allowed_hosts)}
        bind = self.host.strip("[]").lower()
        if bind in ("0.0.0.0", "::"):
            # reachable from the cell network: the names and addresses other PCs use for this one
            name = socket.gethostname()
            hosts |= {name.lower(), socket.getfqdn().lower()}
            with contextlib.suppress(OSError):
                hosts |= {str(info[4][0]).lower() for info in socket.getaddrinfo(name, None)}
        elif bind:
            hosts.add(bind)
        return frozenset(h for h in hosts if h)

    def is_loopback_bind(self) -> bool:
        """True when the server listens on a loopback address only."""
        host = self.host.strip("[]")
        if host == "localhost":
            return True
        try:
            return ipaddress.ip_address(host).is_loopback
        except ValueError:
            return False

    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'robocal.db').resolve()}"

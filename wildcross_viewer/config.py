"""Settings: every folder, database, budget and limit the tool uses, read in this one place.

Each field's value is the one given (``Settings(db=...)``: command-line options), else the environment's
``WILDCROSS_<FIELD>`` (e.g. ``WILDCROSS_DB``, ``WILDCROSS_CACHE``, ``WILDCROSS_RUNS``,
``WILDCROSS_POINT_BUDGET``), else the default below. This module imports nothing else of the package:
every layer may read it.
"""

from __future__ import annotations

import hashlib
import ipaddress
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

# The committed synthetic sample, beside the package in a source checkout.
SAMPLE_NAME = "wildcross_sample"
# 9 bytes a point on the wire (float16 x, y, z and an RGB colour): 950 K points leave room within 10 MB for
# the rest of a first 3D scene (GUI, trajectories, frustum images, the frame's depth and submap).
DEFAULT_POINT_BUDGET = 950_000
# Finer map levels near and in front of a view's camera, within the point budget: 180 K points at 9 bytes
# (float16 x, y, z and RGB) keep what one camera move streams under 2 MB, messages included.
DEFAULT_FINE_BUDGET = 180_000


def _xdg(variable: str, fallback: str) -> Path:
    return Path(os.environ.get(variable) or Path.home() / fallback) / "wildcross-viewer"


def default_db_url() -> str:
    """A SQLite file in ``$XDG_DATA_HOME/wildcross-viewer`` (``~/.local/share``)."""
    return f"sqlite:///{_xdg('XDG_DATA_HOME', '.local/share') / 'qa.sqlite3'}"


def bundled_sample() -> Path:
    """``data_samples/wildcross_sample`` of the source tree this package was installed from."""
    return Path(__file__).resolve().parent.parent / "data_samples" / SAMPLE_NAME


def static_dir() -> Path:
    """The web pages, shipped inside the package (``wildcross_viewer/static/``)."""
    return Path(__file__).resolve().parent / "static"


def _is_address(host: str) -> bool:
    try:
        ipaddress.ip_address(host.strip("[]"))
        return True
    except ValueError:
        return host == ""


def dataset_key(root: Path) -> str:
    """A dataset's name in caches: its folder's name and a hash of its resolved path."""
    resolved = Path(root).expanduser().resolve()
    return f"{resolved.name}-{hashlib.sha1(str(resolved).encode()).hexdigest()[:10]}"


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address to listen on) is reachable from this machine only."""
    if host in ("localhost", ""):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _env(field: str, default: Callable[[], Any] | Any) -> Any:
    """A default factory: ``$WILDCROSS_<FIELD>`` when set (checked like any value), else ``default``."""

    def make() -> Any:
        raw = os.environ.get(f"WILDCROSS_{field.upper()}")
        if raw:
            listed = field in ("cors_origins", "allowed_hosts")
            return tuple(v.strip() for v in raw.split(",") if v.strip()) if listed else raw
        return default() if callable(default) else default

    return make


class Settings(BaseModel):
    """What the tool reads and writes where, and how much it may hold. Immutable: derive a changed copy
    with ``settings.model_copy(update={...})``."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    # Where things are.
    root: Path | None = Field(default_factory=_env("root", None), description="the dataset; None: the bundled sample")
    db: str = Field(default_factory=_env("db", default_db_url), description="QA database URL (SQLite or PostgreSQL)")
    runs: Path = Field(
        default_factory=_env("runs", lambda: _xdg("XDG_DATA_HOME", ".local/share") / "runs"),
        description="stored evaluation runs, for the failure browser",
    )
    cache: Path = Field(
        default_factory=_env("cache", lambda: _xdg("XDG_CACHE_HOME", ".cache")),
        description="global maps, their normals, and other derived data",
    )
    static: Path = Field(default_factory=_env("static", static_dir), description="the web pages")

    # The server.
    host: str = Field(default_factory=_env("host", "127.0.0.1"))
    port: int = Field(default_factory=_env("port", 8000), ge=0, le=65535)
    public_read: bool = Field(
        default_factory=_env("public_read", False), description="on a non-loopback address, serve reads without a token"
    )
    cors_origins: tuple[str, ...] = Field(
        default_factory=_env("cors_origins", ()), description="browser origins allowed to call the API"
    )
    allowed_hosts: tuple[str, ...] = Field(
        default_factory=_env("allowed_hosts", ()),
        description="names (besides IP addresses and localhost) the server answers to in the Host header",
    )
    follow_symlinks: bool = Field(
        default_factory=_env("follow_symlinks", False),
        description="read dataset files that are symbolic links to places outside the dataset",
    )

    # Limits.
    max_body_bytes: int = Field(
        default_factory=_env("max_body_bytes", 64 * 2**10), ge=1024, description="largest request body accepted"
    )
    work_threads: int = Field(
        default_factory=_env("work_threads", 0),
        ge=0,
        description="threads for expensive requests (0: one per core but one)",
    )
    work_queue: int = Field(
        default_factory=_env("work_queue", 16), ge=0, description="expensive requests that may wait; more get 503"
    )
    max_3d_clients: int = Field(
        default_factory=_env("max_3d_clients", 32), ge=1, description="3D views connected at once"
    )

    # Budgets and caches.
    point_budget: int = Field(
        default_factory=_env("point_budget", DEFAULT_POINT_BUDGET),
        ge=1000,
        description="map points a 3D view gets at first",
    )
    fine_budget: int = Field(
        default_factory=_env("fine_budget", DEFAULT_FINE_BUDGET),
        ge=0,
        description="of the point budget, how many go to finer map levels near and in front of a view's camera",
    )
    response_cache_bytes: int = Field(
        default_factory=_env("response_cache_bytes", 256 * 2**20), ge=0, description="encoded images kept by the API"
    )
    decoded_cache_bytes: int = Field(
        default_factory=_env("decoded_cache_bytes", 128 * 2**20),
        ge=0,
        description="decoded depth and normal images kept for the pixel readout",
    )
    annotation_cache_bytes: int = Field(
        default_factory=_env("annotation_cache_bytes", 256 * 2**20),
        ge=0,
        description="on-demand annotations kept in memory",
    )
    tile_cache_bytes: int = Field(
        default_factory=_env("tile_cache_bytes", 512 * 2**20),
        ge=0,
        description="global-map tiles and their normals read from disk, kept in memory per process",
    )
    map_cache_bytes: int = Field(
        default_factory=_env("map_cache_bytes", 512 * 2**20),
        ge=0,
        description="environment maps prepared for the 3D view, shared by its clients",
    )

    # Triage.
    triage_threshold: float = Field(
        default_factory=_env("triage_threshold", 0.5),
        ge=0,
        le=1,
        description="suspect score from which the page queues a frame and the summary counts it as flagged",
    )

    @field_validator("db")
    @classmethod
    def _database_url(cls, value: str) -> str:
        """A plain path is a SQLite file."""
        return value if "://" in value else f"sqlite:///{Path(value).expanduser().resolve()}"

    @property
    def allowed_names(self) -> set[str]:
        """Host names this server answers to (IP addresses and localhost always)."""
        return {*self.allowed_hosts, *([] if _is_address(self.host) else [self.host])}

    def dataset_cache(self, root: Path) -> Path:
        """The cache folder of one dataset, by its resolved path: two copies called alike never share it."""
        return self.cache / "datasets" / dataset_key(root)

    @property
    def dataset_root(self) -> Path:
        return self.root if self.root is not None else bundled_sample()

    @property
    def reads_need_token(self) -> bool:
        return not is_loopback(self.host) and not self.public_read

"""Settings: every folder, database, budget and limit the tool uses, read in this one place.

Each field's value is the one given (``Settings(db=...)``: command-line options), else the environment's
``WILDCROSS_<FIELD>`` (e.g. ``WILDCROSS_DB``, ``WILDCROSS_CACHE``, ``WILDCROSS_POINT_BUDGET``), else the
settings file's (TOML, the field names as keys: ``$WILDCROSS_SETTINGS``, by default
``~/.config/wildcross-viewer/settings.toml``), else the default below. Commands and the app make one
``Settings`` and pass it down; nothing below them reads the environment. Also here: the few fixed numbers
of the benchmark that every layer shares. This module imports nothing else of the package: every layer may
read it.
"""

from __future__ import annotations

import hashlib
import ipaddress
import os
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, field_validator
from pydantic_settings import (
    BaseSettings,
    NoDecode,
    PydanticBaseSettingsSource,
    SettingsConfigDict,
    TomlConfigSettingsSource,
)

# The committed synthetic sample, beside the package in a source checkout.
SAMPLE_NAME = "wildcross_sample"
# The benchmark keeps depth within 0.001–60 m: annotations, scores, palettes and the error view all do.
MIN_DEPTH_M, MAX_DEPTH_M = 0.001, 60.0
# A map holds points within this many metres (across) of its first submap: WildCross's longest walk is
# 6.3 km. A broken submap's points at 1e6 m are left out, and named, instead of taking the map down.
MAP_EXTENT_M = 20_000.0
# 9 bytes a point on the wire (float16 x, y, z and an RGB colour): 950 K points leave room within 10 MB for
# the rest of a first 3D scene (GUI, trajectories, frustum images, the frame's depth and submap).
DEFAULT_POINT_BUDGET = 950_000
# Finer map levels near and in front of a view's camera, within the point budget: 180 K points at 9 bytes
# (float16 x, y, z and RGB) keep what one camera move streams under 2 MB, messages included.
DEFAULT_FINE_BUDGET = 180_000
# The largest websocket message a browser may send (the 3D view's, the server's only websocket). The
# largest viser's page sends is a GUI update carrying a sequence's or a reason's name, a few hundred bytes
# (a camera report is ~300 B): 16 KiB leaves room, and a larger frame is refused from its header.
MAX_BROWSER_MESSAGE = 16 * 2**10


def _xdg(variable: str, fallback: str) -> Path:
    return Path(os.environ.get(variable) or Path.home() / fallback) / "wildcross-viewer"


def settings_file() -> Path:
    """The settings file read below the environment (it need not exist)."""
    given = os.environ.get("WILDCROSS_SETTINGS")
    return Path(given) if given else _xdg("XDG_CONFIG_HOME", ".config") / "settings.toml"


def default_db_url() -> str:
    """A SQLite file in ``$XDG_DATA_HOME/wildcross-viewer`` (``~/.local/share``)."""
    return f"sqlite:///{_xdg('XDG_DATA_HOME', '.local/share') / 'qa.sqlite3'}"


def bundled_sample() -> Path:
    """``data_samples/wildcross_sample`` of the source tree this package was installed from."""
    return Path(__file__).resolve().parent.parent / "data_samples" / SAMPLE_NAME


def static_dir() -> Path:
    """The web pages: the package ``wildcross_viewer.static`` (the source tree's top-level ``static/``)."""
    from importlib.resources import files

    return Path(str(files("wildcross_viewer.static")))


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


Names = Annotated[tuple[str, ...], NoDecode]  # in the environment: comma-separated


class Settings(BaseSettings):
    """What the tool reads and writes where, and how much it may hold. Immutable: derive a changed copy
    with ``settings.model_copy(update={...})``."""

    model_config = SettingsConfigDict(
        env_prefix="WILDCROSS_", env_ignore_empty=True, frozen=True, extra="forbid", validate_default=True
    )

    # Where things are.
    root: Path | None = Field(None, description="the dataset; None: the bundled sample")
    db: str = Field(default_factory=default_db_url, description="QA database URL (SQLite or PostgreSQL)")
    runs: Path = Field(
        default_factory=lambda: _xdg("XDG_DATA_HOME", ".local/share") / "runs",
        description="stored evaluation runs, for the failure browser",
    )
    cache: Path = Field(
        default_factory=lambda: _xdg("XDG_CACHE_HOME", ".cache"),
        description="global maps, their normals, and other derived data",
    )
    static: Path = Field(default_factory=static_dir, description="the web pages")

    # The server.
    host: str = Field("127.0.0.1")
    port: int = Field(8000, ge=0, le=65535)
    public_read: bool = Field(False, description="on a non-loopback address, serve reads without a token")
    cors_origins: Names = Field((), description="browser origins allowed to call the API")
    allowed_hosts: Names = Field(
        (),
        description="names (besides IP addresses and localhost) the server answers to in the Host header",
    )
    follow_symlinks: bool = Field(
        False,
        description="read dataset files that are symbolic links to places outside the dataset",
    )

    # Limits.
    max_body_bytes: int = Field(64 * 2**10, ge=1024, description="largest request body accepted")
    request_threads: int = Field(
        6,
        ge=1,
        le=256,
        description="threads for the quick requests' database calls and file reads (a few overlap their waits; "
        "dozens only take the interpreter from each other)",
    )
    work_threads: int = Field(
        0,
        ge=0,
        description="threads for expensive requests (0: one per core but one)",
    )
    work_queue: int = Field(16, ge=0, description="expensive requests that may wait; more get 503")
    render_queue: int = Field(
        256,
        ge=0,
        description="shipped images waiting to be coloured and encoded (a pool of their own, with the work "
        "pool's thread count); more get 503",
    )
    max_3d_clients: int = Field(32, ge=1, description="3D views connected at once")

    # Budgets and caches.
    point_budget: int = Field(
        DEFAULT_POINT_BUDGET,
        ge=1000,
        description="map points a 3D view gets at first",
    )
    fine_budget: int = Field(
        DEFAULT_FINE_BUDGET,
        ge=0,
        description="of the point budget, how many go to finer map levels near and in front of a view's camera",
    )
    response_cache_bytes: int = Field(256 * 2**20, ge=0, description="encoded images kept by the API")
    listing_cache_bytes: int = Field(
        64 * 2**20, ge=0, description="sequences' frame lists kept as JSON by the API (about 250 bytes a frame)"
    )
    decoded_cache_bytes: int = Field(
        128 * 2**20,
        ge=0,
        description="decoded depth and normal images kept for the pixel readout",
    )
    annotation_cache_bytes: int = Field(
        256 * 2**20,
        ge=0,
        description="on-demand annotations kept in memory",
    )
    tile_cache_bytes: int = Field(
        512 * 2**20,
        ge=0,
        description="global-map tiles and their normals read from disk, kept in memory per process",
    )
    map_extent_m: float = Field(
        MAP_EXTENT_M, gt=0, le=1e6, description="map points farther than this across from the first submap are left out"
    )
    map_cache_bytes: int = Field(
        512 * 2**20,
        ge=0,
        description="environment maps prepared for the 3D view, shared by its clients",
    )

    # Triage.
    triage_threshold: float = Field(
        0.5,
        ge=0,
        le=1,
        description="suspect score from which the page queues a frame and the summary counts it as flagged",
    )

    @classmethod
    def settings_customise_sources(
        cls,
        settings_cls: type[BaseSettings],
        init_settings: PydanticBaseSettingsSource,
        env_settings: PydanticBaseSettingsSource,
        dotenv_settings: PydanticBaseSettingsSource,
        file_secret_settings: PydanticBaseSettingsSource,
    ) -> tuple[PydanticBaseSettingsSource, ...]:
        """Given values, then the environment, then the settings file."""
        return init_settings, env_settings, TomlConfigSettingsSource(settings_cls, toml_file=settings_file())

    @field_validator("cors_origins", "allowed_hosts", mode="before")
    @classmethod
    def _names(cls, value: Any) -> Any:
        """``a, b`` (the environment's form) is two names."""
        return tuple(v.strip() for v in value.split(",") if v.strip()) if isinstance(value, str) else value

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

"""Request and response models: the OpenAPI document these make is the API's contract."""

from __future__ import annotations

from typing import Annotated, Literal
from uuid import UUID

from fastapi import Response
from pydantic import BaseModel, ConfigDict, Field, StringConstraints, field_validator
from pydantic.json_schema import SkipJsonSchema

from ..annotate import AnnotationStats
from ..annotate.truth import TruthScore
from ..qa.records import SERVER_SOURCES, Decision, FlagRecord, Role, Status

DepthStyle = Literal["raw", "color", "overlay"]
NormalsStyle = Literal["raw", "color"]
AnnotationStyle = Literal["raw", "color", "overlay", "normals"]
ImageFormat = Literal["png", "jpeg"]
ErrorOf = Literal["shipped", "annotation", "variant"]


MAX_INT = 2**31 - 1  # integers go into 32-bit database columns; larger ones are refused as invalid


def json_response(model: BaseModel, status_code: int = 200) -> Response:
    """``model`` serialised once. A route returning the model itself has FastAPI dump it, validate that
    against the response model and serialise it again (for a plain ``def`` route, in a second trip to the
    thread pool): the hot routes answer this way instead, their ``response_model`` still the contract."""
    return Response(model.model_dump_json().encode(), status_code=status_code, media_type="application/json")


class Strict(BaseModel):
    """A request body: unknown fields and NUL characters refused (422). A database text cannot hold NUL
    (PostgreSQL refuses it), and no person types one."""

    model_config = ConfigDict(extra="forbid")

    @field_validator("*", mode="after")
    @classmethod
    def _no_nul(cls, v: object) -> object:
        texts = v if isinstance(v, list) else [v]
        if any(isinstance(t, str) and "\x00" in t for t in texts):
            raise ValueError("must not contain the NUL character (\\u0000)")
        return v


class Health(BaseModel):
    status: Literal["ok", "degraded"] = Field(description="degraded: writes are refused (503) until fixed")
    problem: str | None = Field(None, description="why it is degraded")
    # Only with a token:
    version: str | None = None
    dataset: str | None = None
    sequences: int | None = None
    database: str | None = None


class Me(BaseModel):
    id: int
    name: str
    role: Role


class CameraInfo(BaseModel):
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    T_base_cam: list[list[float]]


class SequenceInfo(BaseModel):
    name: str
    environment: str | None
    frames: int
    submaps: int
    time_start: float | None
    time_end: float | None
    camera: CameraInfo | None
    has_depth: bool
    has_normals: bool
    has_truth: bool
    variants: list[str] = Field(
        default_factory=list, description="depth and normals made again (annotate --out-variant)"
    )
    problems: list[str]


class FrameInfo(BaseModel):
    index: int
    stamp: str
    t: float
    position: list[float] = Field(description="camera centre in the world frame, metres")
    quaternion: list[float] = Field(description="T_world_cam rotation, (qx, qy, qz, qw)")
    files: list[str] = Field(description="which of rgb, depth, normals, depth_gt, normals_gt the frame has")


class FramePage(BaseModel):
    sequence: str
    total: int
    offset: int
    frames: list[FrameInfo]


class SubmapInfo(BaseModel):
    index: int
    stamp: str
    t: float
    T_world_submap: list[list[float]]


class AnnotatedStats(AnnotationStats):
    """The pipeline's stats and, on synthetic frames with depth_gt and normals_gt, the score against them."""

    truth: TruthScore | None = Field(None, description="only for synthetic frames with depth_gt and normals_gt")


class PixelValues(BaseModel):
    shipped: float | None = Field(None, description="the dataset's file; None: no file or no value here")
    on_demand: float | None = Field(None, description="the annotation made now with the query's method")
    truth: float | None = Field(None, description="the synthetic sequences' exact value")


class PixelNormals(BaseModel):
    shipped: list[float] | None = None
    on_demand: list[float] | None = None
    truth: list[float] | None = None


class PixelReadout(BaseModel):
    """One pixel's depth (metres) and camera-frame unit normal, from every source the frame has."""

    u: int = Field(description="column, 0 at the left")
    v: int = Field(description="row, 0 at the top")
    depth: PixelValues
    normal: PixelNormals


class ErrorStats(BaseModel):
    """The error view's figures (also in its ``X-Error-Stats`` header)."""

    leak: float | None = Field(description="share of the annotated pixels more than 10 % behind the truth")
    miss: float | None = Field(description="share of the truth's surface pixels (≤ 60 m) left empty")
    median_abs_rel: float | None = Field(description="median |d − truth| / truth where both have depth")


class ReasonCreate(Strict):
    code: str = Field(pattern=r"^[a-z][a-z0-9_]{1,39}$")
    label: str = Field(min_length=1, max_length=200)
    description: str = Field(default="", max_length=2000)
    shortcut: int | None = Field(default=None, ge=1, le=9)


class FlagCreate(Strict):
    id: UUID = Field(description="made by the client: posting the same id again does not make a second flag")
    sequence: str = Field(min_length=1, max_length=64)
    frame_start: int = Field(ge=0, le=MAX_INT)
    frame_end: int | None = Field(
        default=None, ge=0, le=MAX_INT, description="last frame of a range (default: one frame)"
    )
    reason: str = Field(min_length=1, max_length=40)
    note: str = Field(default="", max_length=4000)
    source: str = Field(
        default="manual",
        max_length=40,
        description=f"the tool that made it; {', '.join(SERVER_SOURCES)} are set by the server for its own flags",
    )

    @field_validator("source")
    @classmethod
    def _not_the_servers(cls, v: str) -> str:
        if v in SERVER_SOURCES:
            raise ValueError(f"source {v!r} is set by the server for the flags it makes (the triage queue: POST "
                             "/api/triage/flags; the 3D view): name your own tool, or leave it out")  # fmt: skip
        return v


class FlagPatch(Strict):
    """Only the fields sent change; ``null`` is not a value any of them can take (422)."""

    version: int = Field(ge=1, le=MAX_INT, description="the version you read; another one gets 409")
    status: Status | SkipJsonSchema[None] = None
    note: str | SkipJsonSchema[None] = Field(default=None, max_length=4000)
    reason: str | SkipJsonSchema[None] = Field(default=None, min_length=1, max_length=40)
    frame_start: int | SkipJsonSchema[None] = Field(default=None, ge=0, le=MAX_INT)
    frame_end: int | SkipJsonSchema[None] = Field(default=None, ge=0, le=MAX_INT)

    @field_validator("status", "note", "reason", "frame_start", "frame_end", mode="before")
    @classmethod
    def _no_null(cls, v: object) -> object:
        if v is None:
            raise ValueError("may be left out, but not null")
        return v


class FlagPage(BaseModel):
    total: int
    offset: int
    flags: list[FlagRecord]


class ReviewCreate(Strict):
    decision: Decision
    comment: str = Field(default="", max_length=4000)


SequenceName = Annotated[str, StringConstraints(min_length=1, max_length=64)]
ReasonCode = Annotated[str, StringConstraints(min_length=1, max_length=40)]


class ReleaseCreate(Strict):
    sequences: list[SequenceName] = Field(default_factory=list, max_length=100)
    reasons: list[ReasonCode] = Field(default_factory=list, max_length=100)


class ReleasePreview(BaseModel):
    count: int = Field(description="frames a release with this filter would list now")


class Problem(BaseModel):
    detail: str
    current: FlagRecord | None = None


class JobCreate(Strict):
    """A job: a frame range of a sequence (``sequence``, ``frame_start``, ``frame_end``), a whole sequence
    (``sequence`` alone), or the worst ``suspects`` of the triage (of ``sequence``, or of all)."""

    name: str = Field(default="", max_length=200)
    sequence: SequenceName | None = None
    frame_start: int | None = Field(default=None, ge=0, le=MAX_INT)
    frame_end: int | None = Field(default=None, ge=0, le=MAX_INT)
    suspects: int | None = Field(default=None, ge=1, le=50_000, description="the top N suspects, worst first")
    min_score: float | None = Field(default=None, ge=0, le=1, description="suspects: default the server's threshold")
    assignees: list[Annotated[str, StringConstraints(min_length=1, max_length=100)]] = Field(
        default_factory=list, max_length=3, description="annotators' names: each gets a copy of the job, leased now"
    )
    copies: int = Field(default=1, ge=1, le=3, description="2: two people work it, for agreement")
    lease_s: int = Field(default=1800, ge=1, le=7 * 86400, description="quiet this long, a holder loses the job")


class JobFine(Strict):
    sequence: SequenceName
    frame: int = Field(ge=0, le=MAX_INT)


class ProgressSequence(BaseModel):
    sequence: str
    frames: int
    seen: int
    flagged: int
    confirmed: int
    fixed: int
    seen_share: float | None
    flagged_share: float | None
    confirmed_share: float | None
    fixed_share: float | None


class ProgressAnnotator(BaseModel):
    annotator: str
    frames: int = Field(description="frames looked at: marked in a job, marked looks fine, or flagged")
    hours: float = Field(description="working time: activity split at pauses over 10 min, a session ≥ 1 min")
    frames_per_hour: float | None
    agreement: float | None = Field(description="share of frames compared with another copy that agreed")
    compared: int


class ProgressTimeline(BaseModel):
    bucket: Literal["day", "hour"]
    starts: list[str] = Field(description="each bucket's start (UTC)")
    reasons: dict[str, list[int]] = Field(description="per reason, the flags made in each bucket")


class ProgressKappa(BaseModel):
    reason: str
    kappa: float | None
    frames: int
    both: int
    either: int


class ProgressAgreement(BaseModel):
    frames: int
    share: float | None
    kappa: list[ProgressKappa]


class Progress(BaseModel):
    sequences: list[ProgressSequence]
    annotators: list[ProgressAnnotator]
    timeline: ProgressTimeline
    agreement: ProgressAgreement

"""Request and response models: the OpenAPI document these make is the API's contract."""

from __future__ import annotations

from typing import Any, Literal
from uuid import UUID

from pydantic import BaseModel, ConfigDict, Field

DepthStyle = Literal["raw", "color", "overlay"]
NormalsStyle = Literal["raw", "color"]
AnnotationStyle = Literal["raw", "color", "overlay", "normals"]
ImageFormat = Literal["png", "jpeg"]
Status = Literal["open", "confirmed", "rejected", "fixed", "withdrawn"]
Decision = Literal["confirm", "reject", "fixed"]


MAX_INT = 2**31 - 1  # integers go into 32-bit database columns; larger ones are refused as invalid


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Health(BaseModel):
    status: Literal["ok"]
    version: str
    dataset: str
    sequences: int
    database: str


class Me(BaseModel):
    id: int
    name: str
    role: str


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


class TruthScore(BaseModel):
    """An annotation against a synthetic frame's exact truth (wildcross_viewer/synth/fidelity.py); shares
    of the annotated pixels, None when nothing is annotated. Of the pixels that miss at their centre, at
    most 3000 (a fixed random sample) are checked over their square, and the shares estimated from them."""

    density: float
    inlier: float | None = Field(description="within 5 % of a depth the pixel sees (centre or its square)")
    leak: float | None = Field(description="more than 10 % behind every surface the pixel sees")
    centre: float | None = Field(description="within 5 % of depth_gt at the pixel centre")
    normal_deg: float | None = Field(description="median angle to the true normal, degrees")


class AnnotationStats(BaseModel):
    model_config = ConfigDict(extra="allow")
    method: str
    gamma: float | None
    max_range: float
    pixels_annotated: int
    points_visible: int
    truth: TruthScore | None = Field(None, description="only for synthetic frames with depth_gt and normals_gt")


class Reason(BaseModel):
    code: str
    label: str
    description: str
    shortcut: int | None


class ReasonCreate(Strict):
    code: str = Field(pattern=r"^[a-z][a-z0-9_]{1,39}$")
    label: str = Field(min_length=1, max_length=200)
    description: str = ""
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
    source: str = Field(default="manual", max_length=40)


class FlagPatch(Strict):
    version: int = Field(ge=1, le=MAX_INT, description="the version you read; another one gets 409")
    status: Literal["open", "withdrawn", "confirmed", "rejected", "fixed"] | None = None
    note: str | None = Field(default=None, max_length=4000)
    reason: str | None = Field(default=None, min_length=1, max_length=40)
    frame_start: int | None = Field(default=None, ge=0, le=MAX_INT)
    frame_end: int | None = Field(default=None, ge=0, le=MAX_INT)


class Flag(BaseModel):
    id: str
    sequence: str
    frame_start: int
    frame_end: int
    stamp_start: str
    stamp_end: str
    t_start: float
    t_end: float
    reason_code: str
    note: str
    status: Status
    source: str
    version: int
    created_by: int
    created_at: str
    updated_at: str


class ReviewOut(BaseModel):
    id: int
    reviewer_id: int
    decision: Decision
    comment: str
    created_at: str


class FlagDetail(Flag):
    reviews: list[ReviewOut]


class FlagPage(BaseModel):
    total: int
    offset: int
    flags: list[Flag]


class ReviewCreate(Strict):
    decision: Decision
    comment: str = Field(default="", max_length=4000)


class ReviewResult(BaseModel):
    id: int
    decision: Decision
    comment: str
    flag: Flag


class AuditEntry(BaseModel):
    id: int
    at: str
    actor_id: int | None
    actor: str | None
    action: str
    entity: str
    entity_id: str
    before: Any = None
    after: Any = None


class ReleaseCreate(Strict):
    sequences: list[str] = Field(default_factory=list, max_length=100)
    reasons: list[str] = Field(default_factory=list, max_length=100)


class ReleaseFrame(BaseModel):
    sequence: str
    stamp: str
    index: int
    reasons: list[str]
    flags: list[str]


class ReleaseSummary(BaseModel):
    id: int
    created_at: str
    created_by: int
    filter: dict[str, list[str]]
    count: int
    sha256: str = Field(description='SHA-256 of the canonical JSON (sorted keys, no spaces) of {"filter", "frames"}')


class Release(ReleaseSummary):
    frames: list[ReleaseFrame]


class Problem(BaseModel):
    detail: str
    current: Flag | None = None

"""QA: reasons, flags, reviews, the audit log and releases. Writes need a token and a role."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request, Response
from fastapi.responses import PlainTextResponse
from pydantic import ValidationError

from ...dataset import Dataset, DatasetError
from ...qa import (
    AuditRecord,
    FlagDetail,
    FlagRecord,
    NotFound,
    ReasonRecord,
    Release,
    ReleaseSummary,
    ReviewResult,
    Status,
)
from ...render.images import error_colour
from ...triage.run import dataset_key
from .. import schemas
from ..deps import READ_COOKIE, AdminActor, AnnotatorActor, Context, ContextDep, CurrentActor, ReviewerActor, reader

router = APIRouter(prefix="/api", tags=["qa"])
CONFLICT: dict[int | str, dict[str, Any]] = {
    409: {"model": schemas.Problem, "description": "stale version or reused id; `current` is the stored flag"}
}
Offset = Annotated[int, Query(ge=0, le=schemas.MAX_INT)]
Limit = Annotated[int, Query(ge=1, le=1000)]


@router.get("/me", response_model=schemas.Me)
def me(who: CurrentActor) -> schemas.Me:
    return schemas.Me(id=who.id, name=who.name, role=who.role)


@router.put("/session", status_code=204, response_class=Response)
def open_session(who: CurrentActor, request: Request, response: Response) -> None:
    """Read as this token's holder where a request cannot send it (the page's pictures): sets an HttpOnly,
    SameSite=Strict cookie for ``/api`` that GET and HEAD requests without a token are made with. Writes
    always need the header, and so does this (a PUT: the cookie itself is never enough)."""
    token = request.headers["authorization"].split(" ", 1)[-1].strip()  # checked by CurrentActor
    response.set_cookie(READ_COOKIE, token, path="/api", httponly=True, samesite="strict",
                        secure=request.url.scheme == "https")  # fmt: skip


@router.delete("/session", status_code=204, response_class=Response)
def close_session(response: Response) -> None:
    """Forget the read cookie (the page's "forget", or a token it was refused)."""
    response.delete_cookie(READ_COOKIE, path="/api")


@router.get("/reasons", response_model=list[ReasonRecord], dependencies=[Depends(reader)])
def list_reasons(ctx: ContextDep) -> list[ReasonRecord]:
    return ctx.store.reasons()


@router.post("/reasons", response_model=ReasonRecord, status_code=201)
def add_reason(body: schemas.ReasonCreate, ctx: ContextDep, who: AdminActor) -> ReasonRecord:
    return ctx.store.add_reason(who, body.code, body.label, body.description, body.shortcut)


@router.post("/flags", response_model=FlagRecord, status_code=201, responses={200: {"model": FlagRecord}, **CONFLICT})
def create_flag(body: schemas.FlagCreate, ctx: ContextDep, who: AnnotatorActor) -> Response:
    """Flag one frame (``frame_start``) or a range (to ``frame_end``). 201 when new; 200 when the same
    ``id`` and content were posted before (a retry); 409 when the ``id`` belongs to another flag."""
    flag, created = ctx.flagging.create(who, id=str(body.id), **body.model_dump(exclude={"id"}))
    return schemas.json_response(flag, status_code=201 if created else 200)


@router.get("/flags", response_model=schemas.FlagPage, dependencies=[Depends(reader)])
def list_flags(
    ctx: ContextDep,
    sequence: Annotated[str | None, Query(max_length=64)] = None,
    status: Annotated[Status | None, Query()] = None,
    reason: Annotated[str | None, Query(max_length=40)] = None,
    frame: Annotated[int | None, Query(ge=0, le=schemas.MAX_INT, description="flags covering this frame")] = None,
    created_by: Annotated[int | None, Query(ge=1, le=schemas.MAX_INT, description="an annotator's id")] = None,
    offset: Offset = 0,
    limit: Limit = 100,
) -> Response:
    """Flags matching the filters, newest first (so ``created_by=<your id>&status=open&limit=1`` is the
    flag an undo withdraws)."""
    flags, total = ctx.store.list_flags(
        sequence=sequence,
        status=status,
        reason=reason,
        frame=frame,
        created_by=created_by,
        offset=offset,
        limit=limit,
    )
    return schemas.json_response(schemas.FlagPage(total=total, offset=offset, flags=flags))


@router.get("/flags/{flag_id}", response_model=FlagDetail, dependencies=[Depends(reader)])
def get_flag(flag_id: str, ctx: ContextDep) -> FlagDetail:
    return ctx.store.get_flag(flag_id)


@router.patch("/flags/{flag_id}", response_model=FlagRecord, responses=CONFLICT)
def patch_flag(flag_id: str, body: schemas.FlagPatch, ctx: ContextDep, who: AnnotatorActor) -> FlagRecord:
    """Change a flag, sending the ``version`` you read: another writer's change since gets 409."""
    changes: dict[str, Any] = body.model_dump(exclude_unset=True, exclude={"version"})
    if "reason" in changes:
        changes["reason_code"] = changes.pop("reason")
    if "frame_start" in changes or "frame_end" in changes:
        current = ctx.store.get_flag(flag_id)
        start = changes.pop("frame_start", current.frame_start)
        end = changes.pop("frame_end", current.frame_end)
        changes.update(ctx.flagging.span(current.sequence, start, end).__dict__)
    changes = {k: v for k, v in changes.items() if v is not None}
    return ctx.store.update_flag(who, flag_id, body.version, changes)


@router.post("/flags/{flag_id}/reviews", response_model=ReviewResult, status_code=201)
def review_flag(flag_id: str, body: schemas.ReviewCreate, ctx: ContextDep, who: AnnotatorActor) -> ReviewResult:
    """Confirm, reject or mark fixed an open flag (reviewers and admins; anyone else's attempt is refused
    403 and written to the audit log). "fixed" records, per frame of the flag, its triage score and the
    error stats of each variant that remade it (where the frame has exact depth to compare with)."""
    evidence = (
        _fix_evidence(ctx, ctx.store.get_flag(flag_id)) if body.decision == "fixed" and who.can("reviewer") else None
    )
    return ctx.store.review_flag(who, flag_id, body.decision, body.comment, evidence=evidence)


EVIDENCE_FRAMES = 20  # a "fixed" on a long range records its first frames' figures


def _fix_evidence(ctx: Context, flag: FlagRecord) -> dict[str, Any] | None:
    """What a "fixed" is recorded with: per frame (the first EVIDENCE_FRAMES), the triage's score and, for
    each variant with depth there, its error stats against the truth beside the shipped depth's."""
    seq = ctx.dataset.sequences.get(flag.sequence)
    if seq is None:
        return None
    key = dataset_key(ctx.dataset.root)
    frames = []
    for i in range(
        flag.frame_start, min(flag.frame_end, flag.frame_start + EVIDENCE_FRAMES - 1, len(seq.frames) - 1) + 1
    ):
        stamp = seq.frames[i].stamp
        entry: dict[str, Any] = {"frame": i, "stamp": stamp, "triage": None, "variants": {}}
        try:
            t = ctx.store.triage_frame(key, seq.name, stamp)
            entry["triage"] = {"score": t.score, "reasons": t.reasons}
        except NotFound:
            pass
        truth = seq.has_file("depth_gt", i)
        try:
            gt = seq.load_depth_gt(i) if truth else None
            for v in seq.variants:
                if seq.has_file("depth", i, v):
                    entry["variants"][v] = {
                        "error": error_colour(seq.load_depth(i, v), gt)[1] if gt is not None else None
                    }
            if entry["variants"] and gt is not None and seq.has_file("depth", i):
                entry["shipped_error"] = error_colour(seq.load_depth(i), gt)[1]
        except DatasetError as e:
            entry["unreadable"] = str(e)[:300]
        frames.append(entry)
    return {"frames": frames, "variants": sorted({v for f in frames for v in f["variants"]})}


@router.get("/audit", response_model=list[AuditRecord], dependencies=[Depends(reader)])
def audit(
    ctx: ContextDep,
    entity_id: Annotated[str | None, Query(max_length=64)] = None,
    offset: Offset = 0,
    limit: Limit = 100,
) -> list[AuditRecord]:
    """The append-only log, newest first: who did what, the record before and after, when."""
    return ctx.store.audit(entity_id=entity_id, offset=offset, limit=limit)


def _expand(ds: Dataset) -> Callable[[FlagRecord], list[tuple[str, str, int]]]:
    """A flag's frames: every frame of its sequence between its start and end stamps' times."""

    def frames_of(flag: FlagRecord) -> list[tuple[str, str, int]]:
        seq = ds.sequences.get(flag.sequence)
        if seq is None:  # a sequence no longer served: keep the flag's own ends
            ends = {(flag.stamp_start, flag.frame_start), (flag.stamp_end, flag.frame_end)}
            return [(flag.sequence, s, i) for s, i in sorted(ends)]
        return [(seq.name, f.stamp, f.index) for f in seq.frames if flag.t_start <= f.t <= flag.t_end]

    return frames_of


@router.post("/releases", response_model=ReleaseSummary, status_code=201)
def create_release(body: schemas.ReleaseCreate, ctx: ContextDep, who: ReviewerActor) -> ReleaseSummary:
    """Freeze the confirmed-bad frames that match the filter into an immutable blocklist."""
    return ctx.store.create_release(who, body.model_dump(), _expand(ctx.dataset))


@router.get("/releases/preview", response_model=schemas.ReleasePreview, dependencies=[Depends(reader)])
def preview_release(
    ctx: ContextDep,
    sequence: Annotated[list[str], Query(max_length=64)] = [],  # noqa: B006 (FastAPI copies it)
    reason: Annotated[list[str], Query(max_length=40)] = [],  # noqa: B006
) -> schemas.ReleasePreview:
    """How many frames a release with this filter would list now; nothing is stored."""
    try:
        filt = schemas.ReleaseCreate(sequences=sequence, reasons=reason).model_dump()
    except ValidationError as e:
        raise HTTPException(422, f"bad filter: {e.errors()[0]['msg']}") from e
    return schemas.ReleasePreview(count=ctx.store.preview_release(filt, _expand(ctx.dataset)))


@router.get("/releases", response_model=list[ReleaseSummary], dependencies=[Depends(reader)])
def list_releases(ctx: ContextDep) -> list[ReleaseSummary]:
    return ctx.store.releases()


@router.get(
    "/releases/{release_id}",
    response_model=Release,
    dependencies=[Depends(reader)],
    responses={200: {"content": {"text/csv": {}}}},
)
def get_release(
    release_id: Annotated[int, Path(ge=1, le=schemas.MAX_INT)],
    ctx: ContextDep,
    format: Annotated[str, Query(pattern="^(json|csv)$")] = "json",
) -> Response:
    """The blocklist as JSON, or ``?format=csv`` (sequence, stamp, index, reasons, flags)."""
    rel = ctx.store.get_release(release_id)
    if format == "csv":
        return PlainTextResponse(
            rel.csv,
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="wildcross-release-{release_id}.csv"',
                     "X-Content-SHA256": rel.sha256},
        )  # fmt: skip
    return Response(
        Release(**rel.model_dump(exclude={"csv"})).model_dump_json(),
        media_type="application/json",
        headers={"X-Content-SHA256": rel.sha256},
    )

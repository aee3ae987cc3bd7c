"""Work shared out: jobs cut by a reviewer (a frame range, a sequence, the top triage suspects), leased to
annotators, worked frame by frame ("looked, fine", or flagged with the page's keys); agreement between two
copies of a job (Cohen's κ per reason); progress at a glance (``GET /api/progress`` and the /progress page)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Response
from fastapi.responses import FileResponse

from ...qa.records import Agreement, JobFramePage, JobRecord
from ...triage.run import dataset_key
from .. import schemas
from ..deps import AnnotatorActor, Context, ContextDep, MaybeActor, ReviewerActor, reader

router = APIRouter(prefix="/api", tags=["jobs"])
pages = APIRouter(include_in_schema=False)
JobId = Annotated[int, Path(ge=1, le=schemas.MAX_INT)]
CONFLICT: dict[int | str, dict[str, object]] = {409: {"model": schemas.Problem, "description": "the lease says no"}}


def _frames_of(ctx: Context, body: schemas.JobCreate) -> tuple[str, dict[str, object], list[tuple[str, int, str]]]:
    """The job's kind, what it was cut from, and its frames (sequence, frame, stamp) in working order."""
    if body.suspects is not None:
        if body.frame_start is not None or body.frame_end is not None:
            raise HTTPException(422, "a job is a frame range, a sequence or the top suspects: not several")
        threshold = ctx.settings.triage_threshold if body.min_score is None else body.min_score
        rows, _ = ctx.store.triage_queue(dataset_key(ctx.dataset.root), sequence=body.sequence,
                                         min_score=threshold, limit=body.suspects)  # fmt: skip
        frames = [(r.sequence, r.frame, r.stamp) for r in rows if r.frame is not None]
        spec: dict[str, object] = {"suspects": body.suspects, "min_score": threshold, "sequence": body.sequence}
        return "suspects", spec, frames
    if body.sequence is None:
        raise HTTPException(422, "which frames? give a sequence (and frame_start, frame_end), or suspects: N")
    seq = ctx.dataset.sequences.get(body.sequence)
    if seq is None:
        raise HTTPException(404, f"no sequence {body.sequence!r} (the dataset has {', '.join(ctx.dataset.sequences)})")
    if body.frame_start is None and body.frame_end is None:
        return "sequence", {"sequence": seq.name}, [(seq.name, f.index, f.stamp) for f in seq.frames]
    start = body.frame_start or 0
    end = len(seq.frames) - 1 if body.frame_end is None else body.frame_end
    if not 0 <= start <= end < len(seq.frames):
        raise HTTPException(422, f"frames {start}–{end} are not in {seq.name} (it has 0–{len(seq.frames) - 1})")
    frames = [(seq.name, f.index, f.stamp) for f in seq.frames[start : end + 1]]
    return "range", {"sequence": seq.name, "frame_start": start, "frame_end": end}, frames


@router.post("/jobs", response_model=JobRecord, status_code=201)
def create_job(body: schemas.JobCreate, ctx: ContextDep, who: ReviewerActor) -> JobRecord:
    """Cut a job and hand out its copies: to ``assignees`` (leased from now) and, for the rest, the pool."""
    kind, spec, frames = _frames_of(ctx, body)
    return ctx.store.create_job(who, name=body.name or _name(kind, spec), kind=kind, spec=spec, frames=frames,
                                assignees=body.assignees, copies=body.copies, lease_s=body.lease_s)  # fmt: skip


def _name(kind: str, spec: dict[str, object]) -> str:
    if kind == "suspects":
        return f"top {spec['suspects']} suspects" + (f" of {spec['sequence']}" if spec.get("sequence") else "")
    if kind == "range":
        return f"{spec['sequence']} frames {spec['frame_start']}–{spec['frame_end']}"
    return f"all of {spec['sequence']}"


@router.get("/jobs", response_model=list[JobRecord], dependencies=[Depends(reader)])
def list_jobs(
    ctx: ContextDep,
    who: MaybeActor,
    mine: Annotated[bool, Query(description="only the jobs you hold a live lease on")] = False,
    pool: Annotated[bool, Query(description="only the jobs with a copy free to take")] = False,
) -> list[JobRecord]:
    """Jobs, newest first, each copy with who holds it (None: in the pool), until when, and frames seen."""
    if mine and who is None:
        raise HTTPException(401, "mine=true needs your token", headers={"WWW-Authenticate": "Bearer"})
    return ctx.store.jobs(holder=who.id if mine and who else None, open_only=pool)


@router.get("/jobs/{job_id}", response_model=JobRecord, dependencies=[Depends(reader)])
def get_job(job_id: JobId, ctx: ContextDep) -> JobRecord:
    return ctx.store.job(job_id)


@router.get("/jobs/{job_id}/frames", response_model=JobFramePage, dependencies=[Depends(reader)])
def job_frames(
    job_id: JobId,
    ctx: ContextDep,
    who: MaybeActor,
    offset: Annotated[int, Query(ge=0, le=schemas.MAX_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=10_000)] = 1000,
) -> Response:
    """The job's frames in working order, each with what your copy says of it (fine, flagged, not yet)."""
    return schemas.json_response(ctx.store.job_frames(who, job_id, offset=offset, limit=limit))


@router.post("/jobs/{job_id}/lease", response_model=JobRecord, responses=CONFLICT)
def take_job(job_id: JobId, ctx: ContextDep, who: AnnotatorActor) -> JobRecord:
    """Take a copy from the pool, or renew the lease on yours (the page does this as you work)."""
    return ctx.store.take_job(who, job_id)


@router.delete("/jobs/{job_id}/lease", response_model=JobRecord, responses=CONFLICT)
def leave_job(job_id: JobId, ctx: ContextDep, who: AnnotatorActor) -> JobRecord:
    """Give your copy back to the pool; what you marked stays."""
    return ctx.store.leave_job(who, job_id)


@router.post("/jobs/{job_id}/fine", response_model=JobFramePage, responses=CONFLICT)
def mark_fine(job_id: JobId, body: schemas.JobFine, ctx: ContextDep, who: AnnotatorActor) -> Response:
    """ "Looked, fine": the frame counts as seen in your copy (flagging one of the job's frames does too)."""
    return schemas.json_response(ctx.store.mark_job_frame(who, job_id, body.sequence, body.frame))


@router.get("/jobs/{job_id}/agreement", response_model=Agreement, dependencies=[Depends(reader)])
def job_agreement(job_id: JobId, ctx: ContextDep) -> Agreement:
    return ctx.store.agreement(job_id=job_id)


@router.get("/agreement", response_model=Agreement, dependencies=[Depends(reader)])
def agreement(ctx: ContextDep, limit: Annotated[int, Query(ge=0, le=10_000)] = 200) -> Agreement:
    """Over every job worked in two copies by two people: the frames both looked at, how many agreed,
    Cohen's κ per reason, and the disagreements (the first ``limit``) for a reviewer to settle."""
    return ctx.store.agreement(limit=limit)


@router.get("/progress", response_model=schemas.Progress, dependencies=[Depends(reader)])
def progress(ctx: ContextDep) -> schemas.Progress:
    """Per sequence the share of frames seen, flagged, confirmed, fixed; per annotator frames/hour and
    agreement; flags per reason by day (by hour over the first days); the κ per reason."""
    counts = {name: len(seq.frames) for name, seq in ctx.dataset.sequences.items()}
    return schemas.Progress.model_validate(ctx.store.progress(dataset_key(ctx.dataset.root), counts))


@pages.get("/progress")
def progress_page(ctx: ContextDep) -> FileResponse:
    return FileResponse(ctx.settings.static / "progress.html", headers={"Cache-Control": "no-cache"})

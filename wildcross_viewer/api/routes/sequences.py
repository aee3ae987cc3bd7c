"""Sequences, frames, their images (shipped and on demand) and submaps."""

from __future__ import annotations

import hashlib
from array import array
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Annotated, Any, Literal, get_args

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from starlette.concurrency import run_in_threadpool

from ...annotate import DEFAULT_METHOD, Annotation, AnnotationParams
from ...annotate.truth import TruthScore
from ...annotate.visibility import GAMMA_RANGE
from ...config import MAX_DEPTH_M
from ...dataset import DatasetError, Sequence
from ...dataset import io as dio
from ...dataset.poses import matrix_to_quat
from ...dataset.sequence import FileKind
from ...render.images import depth_colour, encode, error_colour, normals_colour, shrink, topdown
from .. import schemas
from ..deps import Context, ContextDep, SequenceDep, reader

router = APIRouter(prefix="/api/sequences", tags=["sequences"], dependencies=[Depends(reader)])

IMAGE_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}, "image/jpeg": {}}, "description": "the image"},
    304: {},
}
MEDIA = {"png": "image/png", "jpeg": "image/jpeg"}
FILE_KINDS: tuple[FileKind, ...] = get_args(FileKind)


def _frame_index(seq: Sequence, i: int) -> int:
    if not 0 <= i < len(seq.frames):
        raise HTTPException(404, f"{seq.name} has no frame {i} (it has {len(seq.frames)}: 0–{len(seq.frames) - 1})")
    return i


VariantQuery = Annotated[
    str | None, Query(max_length=40, pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$", description="a variant's files instead")
]


def _file_version(seq: Sequence, kind: FileKind | Literal["submap"], i: int, variant: str | None = None) -> str:
    """Size and mtime of frame ``i``'s ``kind`` file (or submap ``i``'s, for ``kind="submap"``): part of
    a cache key, so an edited file is served anew."""
    try:
        path = seq.submap_path(i) if kind == "submap" else seq.path_of(kind, i, variant)
        st = path.stat()
    except (DatasetError, OSError) as e:
        raise HTTPException(404, str(e)) from e
    return f"{st.st_size}-{st.st_mtime_ns}"


Maker = Callable[[], bytes]


async def _cached(
    request: Request,
    ctx: Context,
    key: str,
    media_type: str,
    make: Maker,
    *,
    run: Callable[[Maker], Awaitable[bytes]] | None = None,
) -> Response:
    """Serve ``make()`` with an ETag; 304 when the client has it; encoded bytes kept in the LRU cache, and
    made by ``run`` (default: in the work pool; 503 when it is full). A cached answer waits for no pool."""
    etag = '"' + hashlib.sha1(key.encode()).hexdigest()[:20] + '"'
    extra = {"ETag": etag, "Cache-Control": "private, max-age=3600"}
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304, headers=extra)
    data = ctx.cache.get(etag)
    if data is None:
        try:
            data = await (run or ctx.work.run)(lambda: ctx.cache.get_or_make(etag, make))
        except DatasetError as e:
            raise HTTPException(404, str(e)) from e
    return Response(data, media_type=media_type, headers=extra)


def _shipped_run(ctx: Context, as_is: bool) -> Callable[[Maker], Awaitable[bytes]]:
    """How a shipped file's image is made: the file as it is is a read (in the cheap routes' threads);
    coloured or re-encoded, in the render pool."""
    return run_in_threadpool if as_is else ctx.renders.run


def _info(seq: Sequence) -> schemas.SequenceInfo:
    cam = seq.camera
    times = seq.camera_track.times
    return schemas.SequenceInfo(
        name=seq.name,
        environment=seq.environment,
        frames=len(seq.frames),
        submaps=len(seq.submaps),
        time_start=float(times[0]) if times.size else None,
        time_end=float(times[-1]) if times.size else None,
        camera=schemas.CameraInfo(
            width=cam.width,
            height=cam.height,
            fx=cam.fx,
            fy=cam.fy,
            cx=cam.cx,
            cy=cam.cy,
            T_base_cam=cam.T_base_cam.tolist(),
        )
        if cam
        else None,
        has_depth=seq.has("depth"),
        has_normals=seq.has("normals"),
        has_truth=seq.has("depth_gt"),
        variants=seq.variants,
        problems=[str(p) for p in seq.problems],
    )


@router.get("", response_model=list[schemas.SequenceInfo])
def list_sequences(ctx: ContextDep) -> list[schemas.SequenceInfo]:
    return [_info(s) for s in ctx.dataset.sequences.values()]


@router.get("/{name}", response_model=schemas.SequenceInfo)
def get_sequence(seq: SequenceDep) -> schemas.SequenceInfo:
    return _info(seq)


@dataclass(frozen=True)
class FrameListing:
    """A sequence's frames as JSON, made once: a sequence's frames and files are fixed when the dataset is
    opened, and validating and serialising a model per frame on every request cost the listing most of its
    time. ``body`` is the frames' JSON objects joined by commas; frame k's is ``body[starts[k]:ends[k]]``."""

    body: bytes
    starts: array[int]
    ends: array[int]

    @property
    def nbytes(self) -> int:
        return len(self.body) + self.starts.itemsize * (len(self.starts) + len(self.ends))

    def page(self, sequence: str, offset: int, limit: int) -> bytes:
        """The bytes of a :class:`schemas.FramePage` of frames ``offset`` … ``offset + limit - 1``."""
        last = min(offset + limit, len(self.starts)) - 1
        frames = self.body[self.starts[offset] : self.ends[last]] if offset <= last else b""
        head = schemas.FramePage(sequence=sequence, total=len(self.starts), offset=offset, frames=[])
        return head.model_dump_json().encode()[: -len(b"[]}")] + b"[" + frames + b"]}"


def _frame_listing(seq: Sequence) -> FrameListing:
    frames = seq.frames
    quats = matrix_to_quat(np.array([f.T_world_cam[:3, :3] for f in frames]).reshape(-1, 3, 3))
    parts = [
        schemas.FrameInfo(
            index=f.index,
            stamp=f.stamp,
            t=f.t,
            position=f.T_world_cam[:3, 3].tolist(),
            quaternion=q.tolist(),
            files=[k for k in FILE_KINDS if seq.has_file(k, f.index)],
        )
        .model_dump_json()
        .encode()
        for f, q in zip(frames, quats, strict=True)
    ]
    starts, ends, at = array("q"), array("q"), 0
    for part in parts:
        starts.append(at)
        ends.append(at + len(part))
        at += len(part) + 1  # the comma
    return FrameListing(b",".join(parts), starts, ends)


@router.get("/{name}/frames", response_model=schemas.FramePage)
async def list_frames(
    seq: SequenceDep,
    ctx: ContextDep,
    offset: Annotated[int, Query(ge=0)] = 0,
    limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
) -> Response:
    """A page of the sequence's frames: their stamps, poses and which files each has."""
    key = f"frames|{seq.path}"
    listing: FrameListing | None = ctx.listings.get(key)
    if listing is None:  # made in a thread: a long sequence takes a while; kept, it is answered on the loop
        listing = await run_in_threadpool(ctx.listings.get_or_make, key, lambda: _frame_listing(seq))
    return Response(listing.page(seq.name, offset, limit), media_type="application/json")


@router.get("/{name}/frames/{i}/rgb", responses=IMAGE_RESPONSES, response_class=Response)
async def frame_rgb(
    request: Request,
    i: int,
    seq: SequenceDep,
    ctx: ContextDep,
    format: Annotated[schemas.ImageFormat, Query()] = "png",
    width: Annotated[int | None, Query(ge=16, le=8192, description="downscale to this width")] = None,
) -> Response:
    """The frame's RGB image: the dataset's own file, or re-encoded (``format``, ``width``)."""
    _frame_index(seq, i)
    key = f"rgb|{seq.path}|{i}|{_file_version(seq, 'rgb', i)}|{format}|{width}"

    def make() -> bytes:
        if format == "png" and width is None:
            return seq.read_file("rgb", i)
        rgb = seq.load_rgb(i)
        return encode(shrink(rgb, width) if width is not None else rgb, format)

    as_is = format == "png" and width is None
    return await _cached(request, ctx, key, MEDIA[format], make, run=_shipped_run(ctx, as_is))


@router.get("/{name}/frames/{i}/depth", responses=IMAGE_RESPONSES, response_class=Response)
async def frame_depth(
    request: Request,
    i: int,
    seq: SequenceDep,
    ctx: ContextDep,
    style: Annotated[schemas.DepthStyle, Query()] = "color",
    truth: Annotated[bool, Query(description="the synthetic sequences' exact depth_gt")] = False,
    variant: VariantQuery = None,
) -> Response:
    """The shipped depth (or a ``variant``'s): ``raw`` is the dataset's uint16 millimetre PNG; ``color`` the
    dataset's palette (gist_ncar_r over 0–60 m, none black); ``overlay`` the palette over the RGB image
    halved where none."""
    _frame_index(seq, i)
    kind: FileKind = "depth_gt" if truth else "depth"
    if truth and variant is not None:
        raise HTTPException(422, "the truth has no variants: ask for truth or for a variant")
    key = f"{kind}|{seq.path}|{i}|{variant}|{_file_version(seq, kind, i, variant)}|{style}"

    def make() -> bytes:
        if style == "raw":
            return seq.read_file(kind, i, variant)
        depth = seq.load_depth_gt(i) if truth else seq.load_depth(i, variant)
        return encode(depth_colour(depth, seq.load_rgb(i) if style == "overlay" else None))

    return await _cached(request, ctx, key, "image/png", make, run=_shipped_run(ctx, style == "raw"))


@router.get("/{name}/frames/{i}/normals", responses=IMAGE_RESPONSES, response_class=Response)
async def frame_normals(
    request: Request,
    i: int,
    seq: SequenceDep,
    ctx: ContextDep,
    style: Annotated[schemas.NormalsStyle, Query()] = "color",
    truth: Annotated[bool, Query()] = False,
    variant: VariantQuery = None,
) -> Response:
    """The shipped normals (or a ``variant``'s): ``raw`` is the dataset's BGR PNG; ``color`` shows X, Y, Z
    as red, green, blue."""
    _frame_index(seq, i)
    kind: FileKind = "normals_gt" if truth else "normals"
    if truth and variant is not None:
        raise HTTPException(422, "the truth has no variants: ask for truth or for a variant")
    key = f"{kind}|{seq.path}|{i}|{variant}|{_file_version(seq, kind, i, variant)}|{style}"

    def make() -> bytes:
        if style == "raw":
            return seq.read_file(kind, i, variant)
        return encode(normals_colour(seq.load_normals_gt(i) if truth else seq.load_normals(i, variant)))

    return await _cached(request, ctx, key, "image/png", make, run=_shipped_run(ctx, style == "raw"))


def _params(method: str, gamma: float | None, max_range: float) -> AnnotationParams:
    try:
        return AnnotationParams(method=method, gamma=gamma, max_range=max_range)
    except ValueError as e:
        raise HTTPException(422, str(e)) from e


def _annotate(ctx: Context, seq: Sequence, i: int, params: AnnotationParams) -> Annotation:
    try:
        return ctx.annotations.annotate(seq, i, params)
    except (ValueError, DatasetError) as e:
        raise HTTPException(422, str(e)) from e


MethodQuery = Annotated[str, Query(max_length=40, description="a visibility method: see /api/vocabulary")]
GammaQuery = Annotated[
    float | None,
    Query(ge=GAMMA_RANGE[0], le=GAMMA_RANGE[1], description="GHPR's γ (< 0; see /api/vocabulary's gamma_range); "
          "default: from the focal length"),
]  # fmt: skip
RangeQuery = Annotated[float, Query(gt=0, le=1000, description="metres")]


@router.get("/{name}/frames/{i}/annotation", responses=IMAGE_RESPONSES, response_class=Response)
async def frame_annotation(
    request: Request,
    i: int,
    seq: SequenceDep,
    ctx: ContextDep,
    method: MethodQuery = DEFAULT_METHOD,
    gamma: GammaQuery = None,
    max_range: RangeQuery = MAX_DEPTH_M,
    style: Annotated[schemas.AnnotationStyle, Query()] = "color",
) -> Response:
    """Depth (or normals) made now by the annotation pipeline; its stats are in ``X-Annotation-Stats``
    and at ``…/annotation/stats``."""
    _frame_index(seq, i)
    params = _params(method, gamma, max_range)
    ann = await ctx.work.run(lambda: _annotate(ctx, seq, i, params))  # kept: the image and its stats share it

    def make() -> bytes:
        if style == "raw":
            return encode(dio.encode_depth(ann.depth))
        if style == "normals":
            return encode(normals_colour(ann.normals))
        return encode(depth_colour(ann.depth, seq.load_rgb(i) if style == "overlay" else None))

    response = await _cached(request, ctx, f"annotation|{seq.path}|{i}|{params}|{style}", "image/png", make)
    response.headers["X-Annotation-Stats"] = ann.stats.model_dump_json()
    return response


@router.get("/{name}/frames/{i}/annotation/stats", response_model=schemas.AnnotatedStats)
async def frame_annotation_stats(
    i: int,
    seq: SequenceDep,
    ctx: ContextDep,
    method: MethodQuery = DEFAULT_METHOD,
    gamma: GammaQuery = None,
    max_range: RangeQuery = MAX_DEPTH_M,
) -> schemas.AnnotatedStats:
    _frame_index(seq, i)
    params = _params(method, gamma, max_range)
    scorer = ctx.truth
    truth_key = (
        f"truth|{seq.path}|{i}|{_file_version(seq, 'depth_gt', i)}|{params}"
        if scorer is not None and scorer.has_truth(seq, i)
        else None
    )

    def work() -> schemas.AnnotatedStats:
        ann = _annotate(ctx, seq, i, params)
        truth = None
        if scorer is not None and truth_key is not None:

            def score() -> bytes:
                return scorer.score(seq, i, ann.depth, ann.normals).model_dump_json().encode()

            try:
                truth = TruthScore.model_validate_json(ctx.cache.get_or_make(truth_key, score))
            except DatasetError as e:
                raise HTTPException(422, f"cannot score against the truth: {e}") from e
        return schemas.AnnotatedStats(**ann.stats.model_dump(), truth=truth)

    return await ctx.work.run(work)


def _value(image: np.ndarray | None, u: int, v: int) -> float | None:
    if image is None:
        return None
    x = float(image[v, u])
    return x if x > 0 else None


def _normal(image: np.ndarray | None, u: int, v: int) -> list[float] | None:
    if image is None or not np.any(image[v, u] != 0):
        return None
    return [round(float(c), 4) for c in image[v, u]]


@router.get("/{name}/frames/{i}/pixel", response_model=schemas.PixelReadout)
async def frame_pixel(
    i: int,
    seq: SequenceDep,
    ctx: ContextDep,
    u: Annotated[int, Query(ge=0, le=schemas.MAX_INT, description="column")],
    v: Annotated[int, Query(ge=0, le=schemas.MAX_INT, description="row")],
    method: Annotated[str | None, Query(max_length=40, description="also read this on-demand annotation")] = None,
    gamma: GammaQuery = None,
    max_range: RangeQuery = MAX_DEPTH_M,
) -> schemas.PixelReadout:
    """The readout under the page's cursor: depth and normal at pixel (u, v) from the shipped files, the
    on-demand annotation (when ``method`` is given; it is cached, so the page's image and this agree)
    and the truth, where each exists."""
    _frame_index(seq, i)
    cam = seq.camera
    if cam is not None and not (u < cam.width and v < cam.height):
        raise HTTPException(422, f"pixel ({u}, {v}) is outside the {cam.width}×{cam.height} image")
    params = _params(method, gamma, max_range) if method is not None else None

    def load(kind: FileKind) -> np.ndarray | None:
        if not seq.has_file(kind, i):
            return None
        decode = {"depth": seq.load_depth, "normals": seq.load_normals, "depth_gt": seq.load_depth_gt,
                  "normals_gt": seq.load_normals_gt}[kind]  # fmt: skip
        # decoded once: a pointer moving over a frame asks for many of its pixels
        image = ctx.decoded.get_or_make(f"{kind}|{seq.path}|{i}|{_file_version(seq, kind, i)}", lambda: decode(i))
        if not (v < image.shape[0] and u < image.shape[1]):
            raise HTTPException(422, f"pixel ({u}, {v}) is outside the {image.shape[1]}×{image.shape[0]} image")
        return image

    def read() -> schemas.PixelReadout:
        try:
            depth, normals, depth_gt, normals_gt = (load(k) for k in ("depth", "normals", "depth_gt", "normals_gt"))
        except DatasetError as e:
            raise HTTPException(404, str(e)) from e
        ann = _annotate(ctx, seq, i, params) if params is not None else None
        if ann is not None and not (v < ann.depth.shape[0] and u < ann.depth.shape[1]):
            raise HTTPException(422, f"pixel ({u}, {v}) is outside the annotation")
        return schemas.PixelReadout(
            u=u,
            v=v,
            depth=schemas.PixelValues(
                shipped=_value(depth, u, v),
                on_demand=_value(ann.depth if ann else None, u, v),
                truth=_value(depth_gt, u, v),
            ),
            normal=schemas.PixelNormals(
                shipped=_normal(normals, u, v),
                on_demand=_normal(ann.normals if ann else None, u, v),
                truth=_normal(normals_gt, u, v),
            ),
        )

    return await ctx.work.run(read)


@dataclass(frozen=True)
class ErrorOf:
    """What the error view compares with the truth: the shipped depth, an on-demand annotation, or a
    variant's depth."""

    of: schemas.ErrorOf
    params: AnnotationParams | None  # the annotation's, when ``of`` is one
    variant: str | None = None  # when ``of`` is "variant"


def _error_of(
    of: Annotated[
        schemas.ErrorOf, Query(description="the shipped depth, the on-demand annotation, or a variant's depth")
    ] = "annotation",
    method: MethodQuery = DEFAULT_METHOD,
    gamma: GammaQuery = None,
    max_range: RangeQuery = MAX_DEPTH_M,
    variant: VariantQuery = None,
) -> ErrorOf:
    if (of == "variant") != (variant is not None):
        raise HTTPException(422, "of=variant goes with variant=NAME, and variant=NAME with of=variant")
    return ErrorOf(of, _params(method, gamma, max_range) if of == "annotation" else None, variant)


ErrorOfDep = Annotated[ErrorOf, Depends(_error_of)]


def _error(
    ctx: Context, seq: Sequence, i: int, what: ErrorOf
) -> tuple[str, Callable[[], tuple[np.ndarray, dict[str, float | None]]]]:
    """The error view's cache key and its maker, for both of its routes."""
    _frame_index(seq, i)
    if not seq.has_file("depth_gt", i):
        raise HTTPException(404, f"{seq.name} frame {i} has no exact depth to compare with")
    params, variant = what.params, what.variant
    if params is None and not seq.has_file("depth", i, variant):
        raise HTTPException(404, f"{seq.name} frame {i} has no {'shipped' if variant is None else variant} depth")
    of_version = str(params) if params is not None else _file_version(seq, "depth", i, variant)
    key = f"error|{seq.path}|{i}|{_file_version(seq, 'depth_gt', i)}|{what.of}|{variant}|{of_version}"

    def make() -> tuple[np.ndarray, dict[str, float | None]]:
        depth = _annotate(ctx, seq, i, params).depth if params is not None else seq.load_depth(i, variant)
        return error_colour(depth, seq.load_depth_gt(i))

    return key, make


@router.get("/{name}/frames/{i}/error", responses=IMAGE_RESPONSES, response_class=Response)
async def frame_error(request: Request, i: int, seq: SequenceDep, ctx: ContextDep, what: ErrorOfDep) -> Response:
    """On frames with exact depth (the synthetic sample's every n-th frame), the shipped or on-demand
    depth against it: the signed relative error (blue nearer, grey right, orange farther, over ±10 %),
    leaks (more than 10 % behind the truth, or depth where it sees nothing) magenta, misses (truth within
    60 m, no depth) dark teal."""
    key, make = _error(ctx, seq, i, what)
    return await _cached(request, ctx, key, "image/png", lambda: encode(make()[0]))


@router.get("/{name}/frames/{i}/error/stats", response_model=schemas.ErrorStats)
async def frame_error_stats(i: int, seq: SequenceDep, ctx: ContextDep, what: ErrorOfDep) -> schemas.ErrorStats:
    """The error view's figures."""
    key, make = _error(ctx, seq, i, what)

    def figures() -> bytes:
        return schemas.ErrorStats(**make()[1]).model_dump_json().encode()

    try:
        data = await ctx.work.run(lambda: ctx.cache.get_or_make(key + "|stats", figures))
    except DatasetError as e:
        raise HTTPException(404, str(e)) from e
    return schemas.ErrorStats.model_validate_json(data)


@router.get("/{name}/submaps", response_model=list[schemas.SubmapInfo])
def list_submaps(seq: SequenceDep) -> list[schemas.SubmapInfo]:
    return [
        schemas.SubmapInfo(index=s.index, stamp=s.stamp, t=s.t, T_world_submap=s.T_world_submap.tolist())
        for s in seq.submaps
    ]


@router.get(
    "/{name}/submaps/{j}",
    response_class=Response,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "N×4 float32 little-endian"}},
)
async def submap_points(j: int, seq: SequenceDep, ctx: ContextDep) -> Response:
    """The submap's points as raw little-endian float32, four per point: x, y, z (metres, in the submap's
    own sensor frame; ``T_world_submap`` is in ``/submaps``) and intensity. ``X-Point-Count`` says how many."""
    if not 0 <= j < len(seq.submaps):
        raise HTTPException(404, f"{seq.name} has no submap {j} (it has {len(seq.submaps)})")
    try:
        points = await ctx.work.run(lambda: seq.load_submap(j))
    except DatasetError as e:
        raise HTTPException(404, str(e)) from e
    return Response(
        np.ascontiguousarray(points, dtype="<f4").tobytes(),
        media_type="application/octet-stream",
        headers={
            "X-Point-Count": str(len(points)),
            "X-Point-Fields": "x,y,z,intensity",
            "Cache-Control": "private, max-age=3600",
        },
    )


@router.get("/{name}/submaps/{j}/topdown", responses=IMAGE_RESPONSES, response_class=Response)
async def submap_topdown(
    request: Request,
    j: int,
    seq: SequenceDep,
    ctx: ContextDep,
    size: Annotated[int, Query(ge=32, le=1024, description="pixels per side")] = 192,
    extent: Annotated[float, Query(gt=1, le=500, description="metres from the centre to an edge")] = 30.0,
) -> Response:
    """The submap from above, north up (turned by its pose, so two visits of a place look alike whichever
    way they drove), centred on the sensor and coloured by height: the failure browser's lidar thumbnail."""
    if not 0 <= j < len(seq.submaps):
        raise HTTPException(404, f"{seq.name} has no submap {j} (it has {len(seq.submaps)})")
    key = f"topdown|{seq.path}|{j}|{_file_version(seq, 'submap', j)}|{size}|{extent}"

    def make() -> bytes:
        points = seq.load_submap(j)[:, :3].astype(np.float64)
        return encode(topdown(points @ seq.submaps[j].T_world_submap[:3, :3].T, size, extent), "png")

    return await _cached(request, ctx, key, "image/png", make)

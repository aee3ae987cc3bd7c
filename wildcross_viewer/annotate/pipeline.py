"""One frame's depth and normal annotation, made on demand the way the WildCross paper makes it.

global map → the camera's frustum (only the tiles it touches) → map normals → back-face culling → a
visibility method (:mod:`.methods`) → the nearest visible point of each pixel → depth (metres along the
ray) and normals (camera frame). Nothing is cached here: :class:`~.service.OnDemand` keeps results for
the server's threads.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, Field

from ..config import MAX_DEPTH_M
from ..dataset.poses import rigidity_error, rotate_columns
from ..dataset.sequence import Sequence
from .methods import DEFAULT_METHOD, Candidates, get_method
from .normals import normal_columns_of, tile_normal_columns
from .project import images_of, nearest_points, pixels_in
from .visibility import check_gamma, gamma_for_scale

# With γ unset, GHPR lets a surface hide what lies twice as far within this many pixels. On the synthetic
# forest that is the knee where leaks stop falling fast as density keeps falling, both at 192×144
# (γ ≈ −3.8e-3) and at 1280×720 (γ ≈ −8.6e-5, inside the −3e-5 … −1e-4 measured on a dense synthetic
# forest): see bench/annotation_fidelity.py.
DEFAULT_OCCLUSION_SCALE_PX = 7.0


def default_gamma(focal: float) -> float:
    """GHPR's γ when none is given: the one whose occlusion scale is DEFAULT_OCCLUSION_SCALE_PX pixels."""
    return gamma_for_scale(DEFAULT_OCCLUSION_SCALE_PX, focal)


@dataclass(frozen=True)
class AnnotationParams:
    """Everything that changes an annotation. Distances in metres."""

    method: str = DEFAULT_METHOD  # a name in annotate.methods
    gamma: float | None = None  # GHPR kernel exponent, < 0 (distances scaled by their maximum); None: from the camera
    max_range: float = MAX_DEPTH_M  # the benchmark keeps depth within 0.001–60 m
    backface: bool = True  # drop points whose normal faces away from the camera
    backface_min_cos: float = 0.0
    voxel: float = 0.1  # global map voxel
    normal_radius: float = 0.5
    normal_max_nn: int = 30
    hpr_radius_factor: float = 100.0  # HPR's sphere radius, in multiples of the farthest candidate

    def __post_init__(self) -> None:
        uses = get_method(self.method).settings  # ValueError for an unknown method
        if "gamma" in uses and self.gamma is not None:
            check_gamma(self.gamma)
        if not self.max_range > 0:
            raise ValueError(f"max_range must be positive, got {self.max_range}")


class AnnotationStats(BaseModel):
    """What the pipeline did for one frame: counts of points at each step, and seconds per step."""

    method: str
    gamma: float | None = Field(description="the γ used (from the camera when not given)")
    max_range: float
    points_in: int = Field(0, description="map points in the camera's frustum within max_range")
    tiles_read: int = 0
    points_culled: int = Field(0, description="of those, facing away from the camera")
    points_visible: int = 0
    pixels_annotated: int = 0
    density: float = 0.0
    seconds: dict[str, float] = Field(
        default_factory=dict, description="map, cut, normals, cull, visibility, project, total"
    )
    reason: str | None = Field(None, description="why nothing was annotated, when nothing was")


@dataclass
class Annotation:
    """A frame's annotation: ``depth`` H×W float32 metres (0 = none), ``normals`` H×W×3 float32 camera
    frame (0 = none), the visible points (world frame) and their rows in the map, and ``stats``."""

    sequence: str
    frame: int
    params: AnnotationParams
    depth: NDArray[np.float32]
    normals: NDArray[np.float32]
    visible_points: NDArray[np.float64]
    visible_index: NDArray[np.int64]
    stats: AnnotationStats

    @property
    def empty(self) -> bool:
        return not np.any(self.depth > 0)

    @property
    def nbytes(self) -> int:
        return int(self.depth.nbytes + self.normals.nbytes + self.visible_points.nbytes + self.visible_index.nbytes)


def annotate_frame(
    seq: Sequence,
    i: int,
    method: str = DEFAULT_METHOD,
    gamma: float | None = None,
    max_range: float = MAX_DEPTH_M,
    *,
    params: AnnotationParams | None = None,
    T_world_cam: NDArray[np.float64] | None = None,
    progress: bool = False,
    threads: int = 2,
) -> Annotation:
    """Annotate frame ``i`` of ``seq``. ``params`` overrides method, gamma and max_range when given;
    ``T_world_cam`` replaces the frame's pose (it must be rigid). ``threads`` run GHPR's hull strips.

    Raises IndexError for a frame out of range, ValueError for bad parameters, a pose that is not rigid
    or a sequence without a camera model. A frame that sees no map point gets an empty annotation
    whose ``stats.reason`` says why.
    """
    params = params or AnnotationParams(method=method, gamma=gamma, max_range=max_range)
    frame = seq.frame(i)
    T = frame.T_world_cam if T_world_cam is None else np.asarray(T_world_cam, dtype=np.float64)
    err = rigidity_error(T)
    if err > 1e-6:
        raise ValueError(f"{seq.name} frame {i}: camera pose is not a rigid transform (error {err:.3g})")
    if seq.camera is None:
        raise ValueError(f"{seq.name}: no camera model (calibration missing or unreadable); cannot annotate")

    cam = seq.camera
    used = params.gamma if params.gamma is not None else default_gamma(cam.fx)
    stats = AnnotationStats(method=params.method, gamma=used, max_range=params.max_range)
    timings: dict[str, float] = {}
    shape = (cam.height, cam.width)
    started = time.perf_counter()

    def finish(
        depth: NDArray[np.float32], normals: NDArray[np.float32], points: NDArray[np.float64], index: NDArray[np.int64]
    ) -> Annotation:
        stats.seconds = {**timings, "total": time.perf_counter() - started}
        return Annotation(seq.name, frame.index, params, depth, normals, points, index, stats)

    def empty(reason: str) -> Annotation:
        stats.reason = reason
        blank = np.zeros(shape, np.float32), np.zeros((*shape, 3), np.float32)
        return finish(*blank, np.zeros((0, 3)), np.zeros(0, np.int64))

    if not seq.submaps:
        return empty("the sequence has no submaps, so no map")
    t = time.perf_counter()
    gmap = seq.global_map(params.voxel, progress=progress)
    timings["map"] = time.perf_counter() - t

    t = time.perf_counter()
    normals_seconds = 0.0

    def tile_normals(k: int) -> NDArray[np.float32]:  # from the index, or made now the first time
        nonlocal normals_seconds
        c = time.perf_counter()
        n = tile_normal_columns(gmap, k, radius=params.normal_radius, max_nn=params.normal_max_nn)
        normals_seconds += time.perf_counter() - c
        return n

    # Back-face culling is done by the cut, on each slice while it is in cache: the timings part its time.
    facing = tile_normals if params.backface else None
    cut = gmap.cut_frustum(T, cam, params.max_range, facing=facing, min_cos=params.backface_min_cos)
    stats.points_in, stats.tiles_read = cut.in_view, cut.tiles_read
    stats.points_culled = cut.in_view - len(cut)
    timings["cut"] = time.perf_counter() - t - normals_seconds - cut.cull_seconds
    timings["normals"], timings["cull"] = normals_seconds, cut.cull_seconds
    if cut.in_view == 0:
        return empty(f"no map points within {params.max_range:g} m in view")
    if len(cut) == 0:
        return empty("every point in view faces away from the camera")

    t = time.perf_counter()
    px = pixels_in(cut.uv, shape)
    candidates = Candidates(
        points=cut.points_cam,
        pixels=px,
        distance=cut.distance,
        shape=shape,
        focal=cam.fx,
        gamma=used,
        hpr_radius_factor=params.hpr_radius_factor,
        threads=threads,
    )
    vis = get_method(params.method).run(candidates)
    timings["visibility"] = time.perf_counter() - t

    t = time.perf_counter()
    sel = np.flatnonzero(vis)
    at, win = nearest_points(px, cut.distance, shape, sel)  # each annotated pixel's point
    # Normals only where a pixel shows a point: its map normal turned into the camera frame (rows: Rᵀ n).
    c = time.perf_counter()
    normals_world = normal_columns_of(gmap, cut.index[win], radius=params.normal_radius, max_nn=params.normal_max_nn)
    timings["normals"] += time.perf_counter() - c
    depth, normals = images_of(at, cut.distance[win], rotate_columns(T[:3, :3].T, normals_world), shape)
    timings["project"] = time.perf_counter() - t - (timings["normals"] - normals_seconds)
    stats.points_visible = int(sel.size)
    stats.pixels_annotated = int(np.count_nonzero(depth))
    stats.density = float(np.count_nonzero(depth)) / depth.size
    return finish(depth, normals, cut.world(sel), np.take(cut.index, sel))

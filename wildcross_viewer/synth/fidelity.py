"""How right a depth and normal annotation is, against the exact truth of the synthetic forest.

A pixel sees the surfaces at its centre (``depth_gt``) and at points spread over its square (rays cast
in the analytic scene, :func:`~.render.footprint_depths`). A map point anywhere in the square projects
into the pixel, so its depth is right when one of those surfaces is at that depth. Scored at centres
only, a small image cannot be annotated from points at all: where a pixel straddles a trunk's edge, or
the ground's depth changes by more than 5 % across one pixel, the centre sees one depth and a point in
the same pixel another. Both scores are given.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..annotate.truth import TruthScore
from ..config import MAX_DEPTH_M
from ..dataset.sequence import Sequence
from ..lru import ByteLRU
from .render import RayFn, footprint_depths
from .scene import Forest
from .writer import World, spec_of

INLIER = 0.05  # relative depth error of an inlier
LEAK = 0.10  # how far behind a surface an annotated depth is an occluded point let through


SCORE_FIELDS = tuple(TruthScore.model_fields)  # density, inlier, leak, centre, normal_deg
CHECKED = 3000  # pixels checked over their square for a server's score: ≤ 0.3 s, shares within ~1 %
FOOTPRINT_CACHE_BYTES = 64 * 2**20  # a server's cast rays, kept per frame (γ dragged: the same pixels again)

# The exact depths over the squares of the pixels given as (rows, cols): (M, samples²), inf where none.
Footprint = Callable[[NDArray[np.intp], NDArray[np.intp]], NDArray[np.float64]]


def score(
    forest: Forest,
    seq: Sequence,
    i: int,
    depth: NDArray[np.floating],
    normals: NDArray[np.floating],
    *,
    samples: int = 4,
    max_range: float = MAX_DEPTH_M,
    max_checked: int | None = None,
    rays: RayFn | None = None,
    footprint: Footprint | None = None,
) -> TruthScore:
    """Score frame ``i``'s annotation (H×W metres, 0 = none; H×W×3 camera-frame normals) against the
    frame's ``depth_gt`` and ``normals_gt`` and ``samples``² points per pixel of ``forest``.

    Casting rays costs about 0.1 ms a pixel. With ``max_checked`` at most that many of the pixels that
    miss at their centre are checked over their square (a fixed random sample), and the shares estimated
    from them: for an answer while a person tunes γ, rather than for a benchmark. ``rays``: the camera's
    true rays where the pose in the dataset is not the true one (the field preset: :meth:`World.truth_rays`),
    ``forest`` then being the scene as that frame saw it. ``footprint``: where the rays' depths come from
    instead of casting them now (a cache of them; they are the same for every annotation of the frame)."""
    gt, ngt = seq.load_depth_gt(i), seq.load_normals_gt(i)
    annotated = depth > 0
    n = int(annotated.sum())
    if n == 0:
        return TruthScore(density=0.0, inlier=None, leak=None, centre=None, normal_deg=None)
    at_centre = annotated & (gt > 0) & (np.abs(depth - gt) < INLIER * gt)
    # The others get the surfaces over their whole square (agreeing at the centre already counts).
    rows, cols = np.nonzero(annotated & ~at_centre)
    missed = rows.size
    if max_checked is not None and missed > max_checked:
        pick = np.sort(np.random.default_rng(0).choice(missed, max_checked, replace=False))
        rows, cols = rows[pick], cols[pick]
    if seq.camera is None:
        raise ValueError(f"{seq.name}: no camera model to cast the truth's rays with")
    if footprint is None:
        camera, T = seq.camera, seq.frames[i].T_world_cam

        def footprint(r: NDArray[np.intp], c: NDArray[np.intp]) -> NDArray[np.float64]:
            return footprint_depths(
                forest, camera, T, np.stack([c, r], axis=1), samples=samples, max_range=max_range, rays=rays
            )

    fp = footprint(rows, cols)
    d, g = depth[rows, cols].astype(np.float64), gt[rows, cols]
    seen = np.isfinite(fp)
    covered = np.any(seen & (np.abs(d[:, None] - fp) < INLIER * fp), axis=1)
    behind_all = np.all(~seen | (d[:, None] > (1 + LEAK) * fp), axis=1) & ((g == 0) | (d > (1 + LEAK) * g))
    leak = behind_all & (seen.any(axis=1) | (g > 0))
    both = annotated & (np.linalg.norm(ngt, axis=-1) > 0)
    cos = np.clip(np.sum(normals[both] * ngt[both], axis=-1), -1, 1)
    per_checked = missed / max(1, rows.size)  # 1 unless sampled
    return TruthScore(
        density=n / depth.size,
        inlier=(int(at_centre.sum()) + per_checked * int(covered.sum())) / n,
        leak=per_checked * int(leak.sum()) / n,
        centre=int(at_centre.sum()) / n,
        normal_deg=float(np.degrees(np.median(np.arccos(cos)))) if both.any() else None,
    )


class ForestScorer:
    """The :class:`~wildcross_viewer.annotate.truth.TruthScorer` of a synthetic dataset: each request
    checks at most ``checked`` pixels over their square, and the shares are estimated from them."""

    def __init__(
        self,
        forest: Forest,
        checked: int = CHECKED,
        world: World | None = None,
        cache_bytes: int = FOOTPRINT_CACHE_BYTES,
    ):
        self.forest = forest
        self.checked = checked
        self.world = world  # a field world: each frame's own scene and rays
        # Per frame, the rays cast so far: a pixel's are cast once, however many annotations are scored.
        self.cast: ByteLRU[tuple[str, int, bytes], _CastRays] = ByteLRU(cache_bytes, lambda c: c.nbytes)

    def has_truth(self, seq: Sequence, i: int) -> bool:
        return seq.has_file("depth_gt", i) and seq.has_file("normals_gt", i)

    def score(self, seq: Sequence, i: int, depth: NDArray[np.floating], normals: NDArray[np.floating]) -> TruthScore:
        forest, rays = truth_of(self.world, seq, i) if self.world is not None else (self.forest, None)
        camera, T = seq.camera, seq.frames[i].T_world_cam
        if camera is None:
            raise ValueError(f"{seq.name}: no camera model to cast the truth's rays with")
        key = (str(seq.path), i, T.tobytes())

        def footprint(rows: NDArray[np.intp], cols: NDArray[np.intp]) -> NDArray[np.float64]:
            known = self.cast.get(key) or _CastRays.none(depth.shape)
            new = known.slot[rows, cols] < 0
            if new.any():
                cast = footprint_depths(forest, camera, T, np.stack([cols[new], rows[new]], axis=1), rays=rays)
                known = self.cast.put(key, known.adding(rows[new], cols[new], cast))
            return known.values[known.slot[rows, cols]]

        return score(forest, seq, i, depth, normals, max_checked=self.checked, rays=rays, footprint=footprint)


class _CastRays:
    """One frame's cast rays: ``slot`` (H×W) is each pixel's row in ``values``, −1 where not cast yet.
    Never changed in place (a new one is made with more rows), so threads can share it."""

    def __init__(self, slot: NDArray[np.int32], values: NDArray[np.float64]):
        self.slot, self.values = slot, values

    @classmethod
    def none(cls, shape: tuple[int, ...]) -> _CastRays:
        return cls(np.full(shape[:2], -1, np.int32), np.empty((0, 0)))

    @property
    def nbytes(self) -> int:
        return int(self.slot.nbytes + self.values.nbytes)

    def adding(self, rows: NDArray[np.intp], cols: NDArray[np.intp], values: NDArray[np.float64]) -> _CastRays:
        slot = self.slot.copy()
        slot[rows, cols] = np.arange(len(self.values), len(self.values) + len(values), dtype=np.int32)
        return _CastRays(slot, np.concatenate([self.values, values]) if len(self.values) else values)


def truth_of(world: World, seq: Sequence, i: int) -> tuple[Forest, RayFn | None]:
    """The scene and rays frame ``i`` of ``seq`` saw, by its stamp (a clean world: the forest, no rays)."""
    plan = world.plans.get(seq.name)
    if world.spec.field is None or plan is None:
        return world.forest, None
    stamp = seq.frames[i].stamp
    k = int(np.argmin(np.abs(plan.frame_times - float(stamp))))
    if plan.stamp(plan.frame_times[k]) != stamp:
        raise ValueError(f"{seq.name} frame {i} ({stamp}) is not a frame of the world it was made from")
    return world.truth_rays(seq.name, k)


def scorer_for(root: Path) -> ForestScorer | None:
    """The truth scorer of a synthetic dataset (one with its ``sample.json``), None for other data."""
    forest = forest_of(root)
    if forest is None:
        return None
    world = world_of(root)
    return ForestScorer(forest, world=world if world is not None and world.spec.field is not None else None)


def forest_of(root: Path) -> Forest | None:
    """The analytic forest a synthetic dataset was made from (its ``sample.json``), None for other data."""
    world = world_of(root)
    return None if world is None else world.forest


def world_of(root: Path) -> World | None:
    """The world a synthetic dataset was made from (its ``sample.json``), None for other data."""
    try:
        st = (Path(root) / "sample.json").stat()
    except OSError:
        return None
    return _world(Path(root), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=4)
def _world(root: Path, size: int, mtime_ns: int) -> World | None:  # keyed by the file's version too
    try:
        return World(spec_of(root))
    except (ValueError, TypeError, KeyError):  # a sample.json from another generator: no truth to cast
        return None

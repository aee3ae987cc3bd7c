"""GHPR, fast, for making images: the paper's method (generalised hidden point removal, Katz & Tal 2015,
with the exponential inversion kernel), computed on the pixel footprint.

1. Thin to the pixel footprint: in each ``cell``×``cell`` pixel block keep the nearest candidate only.
   The nearest points are the occluders, so occlusion survives; what goes are points behind them in the
   same block, which the image could not show anyway. Unless ``cell`` is given it is the smallest of 1–4
   pixels that leaves at most ``hull_budget`` points for the hull: one-pixel blocks reproduce the
   straightforward operator's images (IoU ≥ 0.97), larger ones bound the time on dense maps.
2. GHPR (the exact operator) on those representatives, in vertical strips, two per thread on ``workers``
   threads (scipy's qhull releases the GIL, and smaller hulls cost less per point). A strip overlaps its
   neighbours by several GHPR occlusion scales (:func:`~..visibility.ghpr_scale_px`) and decides only for
   its own columns, so strip edges change nothing.
3. A candidate is visible when its block's representative is, and it lies on the same surface: within
   ``same_surface`` (relative) of the representative's distance.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numpy.typing import NDArray

from ..visibility import check_gamma, ghpr_scale_px, ghpr_transform, hull_vertices, nearest_mask
from . import BoolArray, Candidates, VisibilityMethod, register


def visible_ghpr(
    points: NDArray[np.floating],
    pixels: NDArray[np.int64],
    shape: tuple[int, int],
    gamma: float,
    *,
    focal: float,
    distance: NDArray[np.floating] | None = None,
    cell: int | None = None,
    hull_budget: int = 80_000,
    same_surface: float = 0.03,
    workers: int = 2,
) -> BoolArray:
    """The visible candidates (see the module's docstring for how)."""
    check_gamma(gamma)
    n = points.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    h, w = shape
    if distance is None:
        distance = np.sqrt(np.einsum("ij,ij->i", points, points))
    size = cell or _block_size(pixels, shape, hull_budget)
    cols, rows = -(-w // size), -(-h // size)
    block = (pixels[:, 1] // size) * cols + pixels[:, 0] // size
    reps = np.flatnonzero(nearest_mask(block, distance, rows * cols))
    q = ghpr_transform(points[reps].astype(np.float64), gamma)
    rep_visible = np.zeros(reps.size, dtype=bool)
    margin = 4.0 * ghpr_scale_px(gamma, focal, depth_ratio=4.0) + size
    u = pixels[reps, 0]
    strips = 2 * max(1, workers)
    bounds = np.linspace(0, w, strips + 1)

    def strip(k: int) -> None:
        lo, hi = bounds[k], bounds[k + 1]
        take = np.flatnonzero((u >= lo - margin) & (u < hi + margin))
        vis = hull_vertices(q[take])
        own = (u[take] >= lo) & (u[take] < hi)
        rep_visible[take[own]] = vis[own]

    with ThreadPoolExecutor(max(1, workers)) as pool:
        list(pool.map(strip, range(strips)))
    # Which representative stands for each block, then each candidate's verdict from its block's.
    block_rep = np.full(rows * cols, -1, dtype=np.int64)
    block_rep[block[reps]] = np.arange(reps.size)
    mine = block_rep[block]
    return np.asarray(rep_visible[mine] & (distance <= distance[reps][mine] * (1.0 + same_surface)))


def _block_size(pixels: NDArray[np.int64], shape: tuple[int, int], budget: int) -> int:
    """The smallest block of 1–4 pixels with at most ``budget`` occupied blocks (one representative each)."""
    h, w = shape
    occupied = np.zeros((h + 4, w + 4), dtype=bool)  # padded so every block size tiles it
    occupied[pixels[:, 1], pixels[:, 0]] = True
    for size in (1, 2, 3):
        hh, ww = -(-h // size) * size, -(-w // size) * size
        blocks = occupied[:hh, :ww].reshape(hh // size, size, ww // size, size).any(axis=(1, 3))
        if np.count_nonzero(blocks) <= budget:
            return size
    return 4


def _run(c: Candidates) -> BoolArray:
    return visible_ghpr(c.points, c.pixels, c.shape, c.gamma, focal=c.focal, distance=c.distance, workers=c.threads)


register(
    VisibilityMethod(
        "ghpr",
        "GHPR",
        "generalised hidden point removal on the pixel footprint (the paper's method, fast)",
        _run,
        ("gamma",),
        order=10,
    )
)

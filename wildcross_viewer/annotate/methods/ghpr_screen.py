"""GHPR's hull test done on the image: a morphological opening of the depth image, no convex hull.

Why it is the same test: GHPR's visible points are the vertices of the convex hull of F(P) and the camera
(:mod:`..visibility`). A face of that hull that misses the camera lies in a plane ``a·F(p) = 1``; write a
point by its image position ``x`` (normalised, ``(x, 1)`` along its ray) and ``w = |(x, 1)|·(r/R)^-γ``,
and that plane is ``w = a·(x, 1)``, affine in x. So the vertices are the points on the lower convex hull
of the height field ``w(x)``. Near the optical axis ``|(x, 1)| ≈ 1 + |x|²/2``, so ``w ≈ g(x) + |x|²/2``
with ``g = (r/R)^-γ``, and by Legendre–Fenchel duality a point lies on the lower hull of ``g + |x|²/2``
exactly when g there equals its morphological opening by the paraboloid ``|Δx|²/2`` (an erosion then a
dilation: the highest paraboloid from below that touches it). Far points in a gap narrower than GHPR's
occlusion scale (:func:`~..visibility.ghpr_scale_px`) stick up above the opening: they are hidden.

How it is computed:

1. A z-buffer of ``cell``×``cell`` pixel blocks: each block's nearest distance (one scatter-min).
   ``cell`` is the smallest of 1–4 that leaves at most ``grid_budget`` blocks, and at most
   1/``cells_per_scale`` of GHPR's occlusion scale; the paraboloid is scaled to blocks.
2. The opening of g, the paraboloid separated into rows and columns. A parabola wider than g's range
   cannot win, so each 1-D pass is K shifted minima (or maxima) with K = √(range) blocks: work in
   proportion to the pixels, no hull, no sorting. Off the axis a pixel spans less angle (the image is a
   plane, GHPR's kernel a sphere), so the paraboloid is weighted by ``(1 + u²)⁻²`` along rows and
   ``(1 + v²)⁻²`` along columns (u, v normalised; the cross term left out): the occlusion scale is GHPR's
   in angle everywhere, as many pixels as GHPR's near the image's edge. The grid is padded by K so that
   the border's points have the supporting paraboloids from outside the image that GHPR's hull gives.
3. A block is visible when g there is within ``tolerance`` of the opening (the paraboloids' centres sit
   on the block grid, and each block holds its nearest point wherever in the block it lies: on a steep
   surface that is up to a block² of height), but never more than the height of a ``same_surface`` step
   in depth; a candidate is visible when its block is and it lies within ``same_surface`` (relative) of
   the block's nearest distance, as in :mod:`.ghpr`.

Only pixels and distances are read, every step is elementwise or a scatter in a fixed order, and none is
threaded, so the output does not depend on the thread count.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..visibility import check_gamma, ghpr_scale_px
from . import BoolArray, Candidates, VisibilityMethod, register


def visible_ghpr_screen(
    pixels: NDArray[np.int64],
    distance: NDArray[np.floating],
    shape: tuple[int, int],
    gamma: float,
    *,
    focal: float,
    cell: int | None = None,
    grid_budget: int = 250_000,
    cells_per_scale: float = 3.5,
    same_surface: float = 0.03,
    tolerance: float = 1.0,
) -> BoolArray:
    """The visible candidates (see the module's docstring for how). ``pixels`` N×2 (column, row) inside
    ``shape``; ``distance`` N metres from the camera centre."""
    check_gamma(gamma)
    if distance.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    h, w = shape
    size = cell or _block_size(shape, focal, gamma, grid_budget, cells_per_scale)
    rows, cols = -(-h // size), -(-w // size)
    shift = {1: 0, 2: 1, 4: 2}.get(size)  # a shift is several times faster than integer division
    u, v = (pixels[:, c] >> shift if shift is not None else pixels[:, c] // size for c in (0, 1))
    key = np.add(np.multiply(v, cols, out=v), u, out=v)  # v·cols + u in place: candidates are many
    nearest = np.full(rows * cols, np.inf, dtype=distance.dtype)
    np.minimum.at(nearest, key, distance)
    occupied = np.flatnonzero(np.isfinite(nearest))
    r = nearest[occupied].astype(np.float64)
    # g scaled so that the paraboloid is |Δ|² in blocks on the axis: 2 (f/size)² · ((r/R)^-γ − 1) ≤ 0.
    g = 2.0 * (focal / size) ** 2 * np.expm1(-gamma * np.log(r / r.max()))
    reach = math.sqrt(max(float(g.max() - g.min()), 1.0))  # blocks, on the axis
    # Angle per pixel falls off the axis (the image is a plane, GHPR's kernel a sphere): the paraboloid's
    # weight along a row is (1 + u²)⁻² at normalised column u, along a column (1 + v²)⁻² (cross terms left
    # out), so the occlusion scale is GHPR's in angle everywhere. It reaches further where the weight is low.
    wu, wv = (_weights(n, size, focal) for n in (w, h))
    ku, kv = math.ceil(reach / math.sqrt(wu.min())), math.ceil(reach / math.sqrt(wv.min()))
    iy, ix = occupied // cols + kv, occupied % cols + ku  # padded: room for the border's paraboloids
    height = np.full((rows + 2 * kv, cols + 2 * ku), np.inf, dtype=np.float32)
    height[iy, ix] = g
    wu, wv = (_weights(n, size, focal, pad) for n, pad in ((w, ku), (h, kv)))
    eroded = _parabolic(_parabolic(height, ku, 1, wu, np.minimum), kv, 0, wv, np.minimum)
    eroded[np.isinf(eroded)] = -np.inf  # no point within reach: no paraboloid there
    opened = _parabolic(_parabolic(eroded, ku, 1, wu, np.maximum), kv, 0, wv, np.maximum)
    visible = np.zeros(rows * cols, dtype=bool)
    # At most the height of a ``same_surface`` step in depth: at a small |γ| a block² is a large one.
    slack = min(tolerance, 2.0 * (focal / size) ** 2 * -gamma * math.log1p(same_surface))
    visible[occupied] = g <= opened[iy, ix] + slack
    limit = np.where(visible, nearest * distance.dtype.type(1.0 + same_surface), -np.inf).astype(distance.dtype)
    return np.asarray(np.take(limit, key, mode="wrap") >= distance)  # keys are valid: "wrap" skips the check


def _block_size(shape: tuple[int, int], focal: float, gamma: float, budget: int, per_scale: float) -> int:
    """The smallest block of 1–4 pixels with at most ``budget`` blocks in the image, but no larger than
    1/``per_scale`` of GHPR's occlusion scale (for twice the distance): coarser blocks blur it."""
    h, w = shape
    size = next((s for s in (1, 2, 3) if -(-h // s) * -(-w // s) <= budget), 4)
    return max(1, min(size, int(ghpr_scale_px(gamma, focal) / per_scale)))


def _weights(n: int, size: int, focal: float, pad: int = 0) -> NDArray[np.float64]:
    """(1 + t²)⁻² at the centres of ``n`` pixels' blocks (and ``pad`` blocks beyond each end), t the
    normalised image coordinate (the principal point taken at the image's centre)."""
    t = ((np.arange(-pad, -(-n // size) + pad) + 0.5) * size - 0.5 - (n - 1) / 2) / focal
    return np.asarray((1.0 + t * t) ** -2.0)


def _parabolic(
    a: NDArray[np.float32], k: int, axis: int, weight: NDArray[np.float64], pick: np.ufunc
) -> NDArray[np.float32]:
    """Erosion (``np.minimum``: min over |j| ≤ k of a shifted by j along ``axis``, plus weight·j²) or
    dilation (``np.maximum``: max, minus weight·j²), the weight taken at the output's position."""
    out = a.copy()
    n = a.shape[axis]
    sign = 1.0 if pick is np.minimum else -1.0
    along = (1, -1) if axis == 1 else (-1, 1)

    def part(lo: int, hi: int) -> tuple[slice, ...]:
        return (slice(None), slice(lo, hi)) if axis == 1 else (slice(lo, hi), slice(None))

    for j in range(1, min(k, n - 1) + 1):
        cost = (sign * j * j * weight).astype(np.float32).reshape(along)
        if 2 * j > n:  # no position has both neighbours at ±j
            near, far = part(0, n - j), part(j, n)
            pick(out[near], a[far] + cost[near], out=out[near])
            pick(out[far], a[near] + cost[far], out=out[far])
            continue
        # Both neighbours at ±j get the same cost, and rounding is monotonic, so pick(a[i+j] + c, a[i−j] + c)
        # is pick(a[i+j], a[i−j]) + c to the bit: three passes instead of four, then the two ends.
        mid = part(j, n - j)
        both = pick(a[part(2 * j, n)], a[part(0, n - 2 * j)])
        both += cost[mid]
        pick(out[mid], both, out=out[mid])
        for at, src in ((part(0, j), part(j, 2 * j)), (part(n - j, n), part(n - 2 * j, n - j))):
            pick(out[at], a[src] + cost[at], out=out[at])
    return out


def _run(c: Candidates) -> BoolArray:
    return visible_ghpr_screen(c.pixels, c.distance, c.shape, c.gamma, focal=c.focal)


register(
    VisibilityMethod(
        "ghpr_screen",
        "GHPR (screen space)",
        "GHPR's hull test as a morphological opening of the depth image: no convex hull, about z-buffer cost",
        _run,
        ("gamma",),
        order=25,
    )
)

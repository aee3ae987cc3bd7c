"""Geometry the visibility methods share (the methods themselves are in :mod:`.methods`).

The generalised hidden point removal operator (Katz & Tal 2015) with the exponential inversion kernel,
the paper's method: ``F(p) = p/|p| · (|p|/max|p|)^γ`` with γ < 0; the visible points are the vertices of
the convex hull of F(P) ∪ {camera}.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

BoolArray = NDArray[np.bool_]


def nearest_per_pixel(pixels: NDArray[np.int64], distance: NDArray[np.floating], shape: tuple[int, int]) -> BoolArray:
    """True for the nearest point of each pixel (of equals, the first)."""
    return nearest_mask(pixels[:, 1] * shape[1] + pixels[:, 0], distance, shape[0] * shape[1])


def nearest_mask(key: NDArray[np.int64], distance: NDArray[np.floating], size: int) -> BoolArray:
    """True for the nearest point of each cell (``key``: each point's, of ``size``; of equals, the first)."""
    mask = np.zeros(key.size, dtype=bool)
    mask[nearest_of(key, distance, size)[1]] = True
    return mask


_NONE = np.iinfo(np.int64).max


def nearest_of(
    key: NDArray[np.int64], distance: NDArray[np.floating], size: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The nearest point of each cell (of ``size``) that points fall in (``key``: each point's; of equals,
    the first): (its cell, its position), in the points' order."""
    n = key.size
    if distance.dtype == np.float32 and 0 < n < 2**31 and np.little_endian and distance.min() > 0:
        # One scatter-min of the distance's bits above the position: positive floats order as their bits
        # do, so each cell's least packed value is its nearest point, and of equals the first.
        packed = np.empty(n, np.int64)
        halves = packed.view(np.int32).reshape(n, 2)  # (low, high) words
        halves[:, 0] = np.arange(n, dtype=np.int32)
        halves[:, 1] = distance.view(np.int32)
        best = np.full(size, _NONE)
        np.minimum.at(best, key, packed)
        win = np.flatnonzero(np.take(best, key, mode="wrap") == packed)  # valid keys: "wrap" skips the check
    else:
        # Any other distances (float64, zero, NaN, which no cell then takes): a scatter-min of them, then
        # the first point at each cell's minimum.
        nearest = np.full(size, np.inf, dtype=distance.dtype)
        np.minimum.at(nearest, key, distance)  # a scatter-min: ~10× faster than sorting
        cand = np.flatnonzero(distance == nearest[key])
        first = np.full(size, -1, dtype=np.int64)
        first[key[cand[::-1]]] = cand[::-1]  # later writes win, so reversed order leaves the first of equals
        win = cand[first[key[cand]] == cand]
    return np.take(key, win, mode="wrap"), win


def ghpr_transform(points: NDArray[np.floating], gamma: float) -> NDArray[np.float64]:
    """The exponential inversion kernel: ``p/|p| · (|p|/max|p|)^γ`` (γ < 0: nearer points go further out)."""
    r = np.linalg.norm(points, axis=1)
    scale = np.power(r / r.max(), gamma) / np.maximum(r, 1e-12)
    return np.asarray(points * scale[:, None], dtype=np.float64)


def hull_vertices(q: NDArray[np.float64]) -> BoolArray:
    """Which rows of q are vertices of the convex hull of q and the origin."""
    from scipy.spatial import ConvexHull, QhullError

    mask = np.zeros(q.shape[0], dtype=bool)
    if q.shape[0] < 4:
        mask[:] = True
        return mask
    try:
        hull = ConvexHull(np.vstack([q, np.zeros((1, 3))]))
    except QhullError:  # all points in a plane through the camera: nothing hides anything
        mask[:] = True
        return mask
    v = hull.vertices
    mask[v[v < q.shape[0]]] = True
    return mask


# γ's range, in one place (the command line, the API, both pages' controls read it). Occlusion acts within
# sqrt(2|γ| ln 2) radians (see ghpr_scale_px): at −1 that is 68° of view, wider than any neighbourhood a
# surface can meaningfully hide; at −1e-6, 0.07°, a fraction of a pixel of any camera. The default γ of a
# small image lies well inside (−0.14 at 32 pixels wide, −3.8e-3 at 192).
GAMMA_RANGE = (-1.0, -1e-6)


def check_gamma(gamma: float) -> None:
    lo, hi = GAMMA_RANGE
    if not (math.isfinite(gamma) and lo <= gamma <= hi):
        raise ValueError(
            f"GHPR's γ must be between {lo:g} and {hi:g} (< 0: the exponential inversion kernel), got {gamma}"
        )


def gamma_for_scale(scale_px: float, focal: float, depth_ratio: float = 2.0) -> float:
    """The γ whose occlusion scale (:func:`ghpr_scale_px`) is ``scale_px`` pixels at this focal length."""
    return -((scale_px / focal) ** 2) / (2.0 * math.log(depth_ratio))


def ghpr_scale_px(gamma: float, focal: float, depth_ratio: float = 2.0) -> float:
    """Pixels over which GHPR lets a nearer surface hide a farther one ``depth_ratio`` times as far.

    The kernel puts points near the unit sphere, nearer ones out by ``|γ|·ln(ratio)``; the sphere bends
    away by ``θ²/2`` at angle θ, so occlusion acts within ``θ = sqrt(2|γ| ln ratio)`` radians.
    """
    return focal * math.sqrt(2.0 * abs(gamma) * math.log(depth_ratio))


def backface_mask(
    points: NDArray[np.floating],
    normals: NDArray[np.floating],
    min_cos: float = 0.0,
    distance: NDArray[np.floating] | None = None,
) -> BoolArray:
    """Points whose normal faces the camera at the origin: ``n · (0 − p)/|p| > min_cos``."""
    if distance is None:
        distance = np.sqrt(np.einsum("ij,ij->i", points, points))
    return np.asarray(-np.einsum("ij,ij->i", normals, points) > min_cos * distance)

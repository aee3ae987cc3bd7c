"""Visible points to images: each pixel takes its nearest visible point.

Depth is the point's distance from the camera centre (metres along the pixel's ray, the WildCross
definition), 0 where no point lands; normals are the points' normals in the camera frame, facing the
camera, 0 where none.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .visibility import nearest_of


def to_images(
    pixels: NDArray[np.int64],
    distance: NDArray[np.floating],
    normals_cam: NDArray[np.floating] | None,
    shape: tuple[int, int],
    which: NDArray[np.int64] | None = None,
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """(H×W float32 depth, H×W×3 float32 normals) from points' pixels (N×2 as u, v), distances and normals;
    of just the points at the positions ``which`` (increasing) when given, without copying them out."""
    at, src = nearest_points(pixels, distance, shape, which)
    columns = None
    if normals_cam is not None:  # "wrap": the positions are valid, so taken without the check
        columns = np.stack([np.take(normals_cam[:, c], src, mode="wrap") for c in range(3)])
    return images_of(at, np.take(distance, src, mode="wrap"), columns, shape)


def nearest_points(
    pixels: NDArray[np.int64], distance: NDArray[np.floating], shape: tuple[int, int], which: NDArray[np.int64] | None
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each pixel that points land in (its flat index) with the position of its nearest point (of equals,
    the first), in the points' order: of all points, or of those at the increasing positions ``which``."""
    w = shape[1]
    if which is None:
        key, dist = pixels[:, 1] * w + pixels[:, 0], distance
    else:  # "wrap": the positions are valid, so taken without the check
        u, v = (np.take(pixels[:, c], which, mode="wrap") for c in (0, 1))
        key, dist = np.add(np.multiply(v, w, out=v), u, out=v), np.take(distance, which, mode="wrap")
    if key.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    at, win = nearest_of(key, dist, shape[0] * w)  # in the points' order: a cut's map rows stay ascending
    return at, win if which is None else np.take(which, win, mode="wrap")


def images_of(
    at: NDArray[np.int64],
    depth: NDArray[np.floating],
    normals: NDArray[np.floating] | None,
    shape: tuple[int, int],
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The H×W depth and H×W×3 normal images with the pixels ``at`` (flat indices) set to ``depth`` and
    to the 3×len rows ``normals`` (x, y, z), 0 elsewhere."""
    h, w = shape
    depth_image = np.zeros(h * w, dtype=np.float32)
    normal_image = np.zeros((h * w, 3), dtype=np.float32)
    depth_image[at] = depth
    if normals is not None:
        for c in range(3):  # a coordinate at a time: several times faster than whole rows
            normal_image[:, c][at] = normals[c]
    return depth_image.reshape(h, w), normal_image.reshape(h, w, 3)


def pixels_of(uv: NDArray[np.floating]) -> NDArray[np.int64]:
    """The pixel (column, row) a projected point lands in: pixel centres sit at integer coordinates."""
    return np.floor(uv + 0.5).astype(np.int64)


def pixels_in(uv: NDArray[np.float32], shape: tuple[int, int]) -> NDArray[np.int64]:
    """:func:`pixels_of`, clipped into an image of ``shape``, as an N×2 view of column and row rows (what
    the methods read): each coordinate rounded and clipped while a float, then converted once."""
    out = np.empty((2, uv.shape[0]), np.int64)
    for c, top in ((0, shape[1] - 1), (1, shape[0] - 1)):
        f = np.add(uv[:, c], 0.5)
        np.clip(np.floor(f, out=f), 0, top, out=f)  # whole numbers: clipped as floats, as they would be as ints
        out[c] = f
    return out.T

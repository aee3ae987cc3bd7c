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
    h, w = shape
    depth = np.zeros(h * w, dtype=np.float32)
    normals = np.zeros((h * w, 3), dtype=np.float32)
    # Every position taken below is valid by construction: mode="wrap" takes it without the check.
    if which is None:
        key, dist = pixels[:, 1] * w + pixels[:, 0], distance
    else:
        u, v = (np.take(pixels[:, c], which, mode="wrap") for c in (0, 1))
        key, dist = np.add(np.multiply(v, w, out=v), u, out=v), np.take(distance, which, mode="wrap")
    if key.size > 0:
        at, win = nearest_of(key, dist, h * w)  # one winner per pixel
        depth[at] = np.take(dist, win, mode="wrap")
        if normals_cam is not None:
            src = win if which is None else np.take(which, win, mode="wrap")
            for c in range(3):  # a coordinate at a time: several times faster than whole rows
                normals[:, c][at] = np.take(normals_cam[:, c], src, mode="wrap")
    return depth.reshape(h, w), normals.reshape(h, w, 3)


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

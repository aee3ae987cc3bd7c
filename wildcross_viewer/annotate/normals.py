"""Normals of a global map, tile by tile, each tile's computed once and kept beside the map.

Each point's normal is the eigenvector of the smallest eigenvalue of its neighbourhood's covariance
(Open3D's hybrid search: within ``radius`` metres, at most ``max_nn`` neighbours), oriented toward the
sensor position that observed the point. A tile is computed with a ``radius`` margin from its eight
neighbours, so its normals are those of the whole map, and memory stays bounded by a few tiles.

``index`` computes every tile's normals ahead (a work unit per tile); without it, a request computes
just the tiles its camera's frustum touches, the first time it needs them: no request waits for the
whole map. A tile's file is named by a hash of its own and its neighbours' contents and the
parameters, so a changed tile makes new normals for itself and its neighbours only.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from ..cluster import atomic_save_npy, worker_cached
from ..dataset.global_map import GlobalMap, Runner, tile_runs
from ..dataset.sequence import Sequence

NORMALS_DTYPE = np.float32


def _around(gmap: GlobalMap, k: int) -> list[int]:
    """Tile ``k`` first, then its neighbours that hold points."""
    ix, iy = int(gmap.tiles["ix"][k]), int(gmap.tiles["iy"][k])
    out = [k]
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            j = gmap.tile_of(ix + dx, iy + dy)
            if j is not None and j != k:
                out.append(j)
    return out


def normals_path(gmap: GlobalMap, k: int, radius: float = 0.5, max_nn: int = 30) -> Path:
    """Where tile ``k``'s normals are kept."""
    keys = [gmap.tile_keys[j] for j in _around(gmap, k)]
    h = hashlib.sha256(f"{radius!r}|{max_nn}|{'|'.join(keys)}".encode()).hexdigest()[:16]
    return gmap.folder / "normals" / f"{int(gmap.tiles['ix'][k])}_{int(gmap.tiles['iy'][k])}-{h}.npy"


def _compute(gmap: GlobalMap, k: int, radius: float, max_nn: int, *, cache: bool = True) -> NDArray[np.float32]:
    import open3d as o3d

    size = gmap.tile_size
    ix, iy = int(gmap.tiles["ix"][k]), int(gmap.tiles["iy"][k])
    cut = gmap.read_tiles(_around(gmap, k), cache=cache)
    own = int(gmap.tiles["count"][k])  # tile k's rows come first
    lo = np.array([ix, iy]) * size - radius - gmap.voxel
    hi = lo + size + 2 * (radius + gmap.voxel)
    keep = np.all((cut.points[:, :2] >= lo) & (cut.points[:, :2] <= hi), axis=1)
    keep[:own] = True
    pts, view = cut.points[keep], cut.viewpoints[:own]
    centre = pts[:own].mean(axis=0)  # Open3D works in float64, but nearer zero is kinder to the eigen-solver
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts - centre))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=radius, max_nn=max_nn))
    n = np.asarray(pcd.normals)[:own]
    to_sensor = view - pts[:own]
    to_sensor /= np.maximum(np.linalg.norm(to_sensor, axis=1, keepdims=True), 1e-9)
    degenerate = ~np.isfinite(n).all(axis=1) | (np.linalg.norm(n, axis=1) < 0.5)
    n[degenerate] = to_sensor[degenerate]
    n *= np.where(np.sum(n * to_sensor, axis=1) < 0, -1.0, 1.0)[:, None]
    return n.astype(NORMALS_DTYPE)


def _read_or_compute(gmap: GlobalMap, k: int, radius: float, max_nn: int) -> NDArray[np.float32]:
    path = normals_path(gmap, k, radius, max_nn)
    if path.is_file():
        return np.load(path)
    n = _compute(gmap, k, radius, max_nn)
    atomic_save_npy(path, n)  # another process computing the same tile writes the same bytes
    return n


def tile_normals(gmap: GlobalMap, k: int, *, radius: float = 0.5, max_nn: int = 30) -> NDArray[np.float32]:
    """Tile ``k``'s normals (count×3 float32): from its file, else computed now and written."""
    name = normals_path(gmap, k, radius, max_nn).name
    return gmap.remember(("normals", name), lambda: _read_or_compute(gmap, k, radius, max_nn))


def tile_normal_columns(gmap: GlobalMap, k: int, *, radius: float = 0.5, max_nn: int = 30) -> NDArray[np.float32]:
    """Tile ``k``'s normals as 3×count float32 rows of x, y and z, kept apart from :func:`tile_normals`:
    what the frustum cut's back-face culling reads, a coordinate at a time."""
    name = normals_path(gmap, k, radius, max_nn).name
    return gmap.remember(
        ("normal columns", name), lambda: np.ascontiguousarray(_read_or_compute(gmap, k, radius, max_nn).T)
    )


def normals_of(
    gmap: GlobalMap, rows: NDArray[np.int64], *, radius: float = 0.5, max_nn: int = 30
) -> NDArray[np.float32]:
    """The normals (len×3 float32) of the map rows ``rows``, computing only the tiles they lie in."""
    rows = np.asarray(rows, dtype=np.int64)
    out = np.zeros((rows.size, 3), np.float32)
    starts = gmap.tiles["start"]
    for k, at in tile_runs(starts, len(gmap), rows):
        out[at] = np.take(tile_normals(gmap, k, radius=radius, max_nn=max_nn), rows[at] - starts[k], axis=0)
    return out


def normal_columns_of(
    gmap: GlobalMap, rows: NDArray[np.int64], *, radius: float = 0.5, max_nn: int = 30
) -> NDArray[np.float32]:
    """The normals of the map rows ``rows`` as 3×len float32 rows of x, y and z, from
    :func:`tile_normal_columns` (what the frustum cut read already)."""
    rows = np.asarray(rows, dtype=np.int64)
    out = np.empty((3, rows.size), np.float32)
    starts = gmap.tiles["start"]
    for k, at in tile_runs(starts, len(gmap), rows):
        cols = tile_normal_columns(gmap, k, radius=radius, max_nn=max_nn)
        out[:, at] = np.take(cols, rows[at] - starts[k], axis=1, mode="wrap")  # within the tile
    return out


def missing_tiles(gmap: GlobalMap, *, radius: float = 0.5, max_nn: int = 30) -> list[int]:
    """The tiles whose normals are not on disk yet."""
    return [k for k in range(len(gmap.tiles)) if not normals_path(gmap, k, radius, max_nn).is_file()]


def normals_unit(folder: str, map_key: str, k: int, radius: float, max_nn: int) -> int:
    """Work unit (``index``): tile ``k`` of the map in ``folder`` (as of ``map_key``) gets its normals
    file. Returns its points."""
    gmap = worker_cached(("map", folder, map_key), lambda: GlobalMap(Path(folder)))
    path = normals_path(gmap, k, radius, max_nn)
    if not path.is_file():  # tiles read, not kept: a worker's memory stays that of one neighbourhood
        atomic_save_npy(path, _compute(gmap, k, radius, max_nn, cache=False))
    return int(gmap.tiles["count"][k])


def map_normals(
    gmap: GlobalMap, *, radius: float = 0.5, max_nn: int = 30, progress: bool = False
) -> NDArray[np.float32]:
    """N×3 float32 normals of the whole map, in row order (every tile computed if need be). Loads the
    whole map's normals: for small maps and benchmarks; requests use :func:`normals_of`."""
    parts = [
        tile_normals(gmap, k, radius=radius, max_nn=max_nn)
        for k in tqdm(range(len(gmap.tiles)), desc="map normals", unit="tile", disable=not progress)
    ]
    return np.concatenate(parts) if parts else np.zeros((0, 3), np.float32)


def prepare_map(
    seq: Sequence,
    voxel: float = 0.1,
    *,
    radius: float = 0.5,
    max_nn: int = 30,
    run: Runner | None = None,
    progress: bool = False,
) -> GlobalMap:
    """A sequence's map with every tile's normals on disk, as ``index`` leaves it; the work units go
    through ``run`` (a process pool or Ray; by default here, one by one)."""
    gmap = seq.global_map(voxel, progress=progress, run=run)
    units = []
    for k in missing_tiles(gmap, radius=radius, max_nn=max_nn):
        t = gmap.tiles[k]
        args = (str(gmap.folder), gmap.key, k, radius, max_nn)
        units.append((f"{seq.name} normals {int(t['ix'])}_{int(t['iy'])}", normals_unit, args))
    if units:
        if run is not None:
            run(f"{seq.name}: normals", units)
        else:
            for _, fn, args in tqdm(units, desc=f"{seq.name}: normals", unit="tile", disable=not progress):
                fn(*args)
    # What the map's tiles no longer name (superseded by a changed tile, or other parameters) goes.
    keep = {normals_path(gmap, k, radius, max_nn).name for k in range(len(gmap.tiles))}
    for p in (gmap.folder / "normals").glob("*") if (gmap.folder / "normals").is_dir() else ():
        if p.name not in keep:
            p.unlink(missing_ok=True)
    return gmap

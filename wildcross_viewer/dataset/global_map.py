"""The global map: submaps accumulated by their poses, voxel-downsampled, in tiles, one file per tile.

WildCross ships no global map, so it is built: every submap is moved into the world frame with its pose,
its points fall into voxels (the map keeps each voxel's centroid, mean intensity and the sensor of its
closest observation), and the voxels into square tiles in x–y on a grid fixed in the world (tile
``(ix, iy)`` covers ``[ix·s, (ix+1)·s) × [iy·s, (iy+1)·s)``), so every map of an environment shares it.
A camera's neighbourhood is cut out by reading only the tiles it touches.

Built out of core in two passes that are both lists of independent work units (what ``index`` runs in a
process pool or on a Ray cluster): *spill* reads a chunk of consecutive submaps and writes its voxels,
tile by tile, to a spill folder; *reduce* merges one tile's spilled pieces into the tile's file. Sums are
kept in integers (0.1 mm units), so a voxel's centroid does not depend on how submaps were grouped into
chunks, on the order pieces arrive, or on which machine ran them: every way of building a map gives the
same bytes. Peak memory is one chunk (``CHUNK_BYTES`` of submap files) or one tile's pieces, whatever
the map's size.

On disk (docs/INDEX.md), a folder per map that stays put when inputs change: ``manifest.json`` (format
version, voxel, tile size, origin, the sources with their fingerprints and the tiles each touches, the
tiles with their input keys) and ``tiles/<ix>_<iy>-<key>.npy``. A tile's key hashes the fingerprints
(file, size, mtime, pose) of the submaps in it: a changed submap or pose makes new keys for the tiles it
touches and only those are rebuilt; a tile whose file exists is done, so a killed build resumes.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import socket
import threading
import time
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray
from tqdm import tqdm

from ..cluster import atomic_save_npy, atomic_write
from ..config import MAP_EXTENT_M
from ..lru import ByteLRU
from .calib import Camera
from .poses import invert, rotate_columns
from .problems import DatasetError

V = TypeVar("V")

FORMAT_VERSION = 2
_CUT_SLICE = 131_072  # points per step of a frustum cut: a few MB, in cache
DEFAULT_TILE_SIZE = 32.0  # metres; viser's float16 positions stay within 1 cm at ±16 m from a tile's centre
QUANTUM = 1e-4  # metres: positions are summed as integers of this unit (exact whatever the order)
INTENSITY_QUANTUM = 1.0 / 256
CHUNK_BYTES = 32 * 2**20  # submap file bytes one spill unit reads (2 M points of .bin)
# A voxel's key packs its tile (relative to the origin's) above its place in the tile and its height, so
# sorting by key groups voxels by tile too: 13 bits per tile axis (±4096 tiles, ±131 km at 32 m), 12 per
# axis within a tile (at most 4096 voxels a side), 13 for height (±4096 voxels, ±410 m at 0.1 m).
_TILE_BITS, _LOCAL_BITS, _Z_BITS = 13, 12, 13
_SHIFT_TY = _LOCAL_BITS * 2 + _Z_BITS
_SHIFT_TX = _SHIFT_TY + _TILE_BITS

TILE_DTYPE = np.dtype(
    [("ix", "<i4"), ("iy", "<i4"), ("start", "<i8"), ("count", "<i8"), ("zmin", "<f4"), ("zmax", "<f4")]
)
# A tile's file: each voxel's centroid relative to the map's origin, its mean intensity, and which of the
# tile's sources (its position in the tile's ``sources`` list in the manifest) saw it closest.
POINT_DTYPE = np.dtype([("xyz", "<f4", (3,)), ("intensity", "<f4"), ("sensor", "<u4")])
Loader = Callable[[Path], NDArray[np.float32]]
Runner = Callable[[str, list[tuple[str, Callable[..., Any], tuple[Any, ...]]]], dict[str, Any]]


@dataclass(frozen=True)
class MapSource:
    """One submap that goes into a map: its file and ``T_world_submap``."""

    path: Path
    T_world_submap: NDArray[np.float64]
    label: str  # how problems name it, e.g. "V-01/Clouds/1624.5.bin"


@dataclass
class MapCut:
    """Part of a map: world-frame points with what the map knows of each."""

    points: NDArray[np.float64]  # N×3 world
    intensity: NDArray[np.float32]
    viewpoints: NDArray[np.float64]  # N×3 world position of the sensor that observed each point
    index: NDArray[np.int64]  # each point's row in the whole map (to look up per-point caches such as normals)
    tiles_read: int

    def __len__(self) -> int:
        return int(self.points.shape[0])


@dataclass
class FrustumCut:
    """A camera's view of a map: its points' rows in the map, camera-frame coordinates (float32, OpenCV
    axes), pixel coordinates and distances from the camera centre. World coordinates on request.

    ``points_cam`` and ``uv`` are views of coordinate rows (3×N, 2×N), as the cut makes them: a coordinate
    at a time is what their readers mostly take. When the cut culled back faces, it holds only the points
    facing the camera, and ``in_view`` counts them all."""

    gmap: GlobalMap
    index: NDArray[np.int64]
    points_cam: NDArray[np.float32]
    uv: NDArray[np.float32]
    distance: NDArray[np.float32]
    tiles_read: int
    in_view: int = 0  # points in view, culled ones included
    cull_seconds: float = 0.0  # of the cut's time, what culling took

    def __len__(self) -> int:
        return int(self.index.shape[0])

    def world(self, which: NDArray[np.int64] | None = None) -> NDArray[np.float64]:
        """World coordinates (float64) of all points or of the positions ``which``."""
        return self.gmap.world_of(self.index if which is None else np.take(self.index, which))


@dataclass
class TileData:
    """One tile as read: points relative to the origin, intensity, and each point's sensor (global)."""

    rel: NDArray[np.float32]
    intensity: NDArray[np.float32]
    sensor: NDArray[np.int64]

    @property
    def nbytes(self) -> int:
        return int(self.rel.nbytes + self.intensity.nbytes + self.sensor.nbytes)


def tile_runs(
    starts: NDArray[np.int64], total: int, rows: NDArray[np.int64]
) -> Iterator[tuple[int, slice | NDArray[np.int64]]]:
    """For each tile that map rows ``rows`` fall in (tiles starting at rows ``starts``, ``total`` rows
    in all): the tile and where in ``rows`` its rows are, a slice when ``rows`` are sorted (as a cut's are)."""
    if np.all(rows[1:] >= rows[:-1]):
        bounds = np.asarray(np.searchsorted(rows, np.r_[starts, total]), dtype=np.int64)
        for k in np.flatnonzero(bounds[1:] > bounds[:-1]):
            yield int(k), slice(int(bounds[k]), int(bounds[k + 1]))
        return
    tile = np.searchsorted(starts, rows, side="right") - 1
    for k in np.unique(tile):
        yield int(k), np.flatnonzero(tile == k)


Memory = ByteLRU[Hashable, Any]  # what maps keep of what they read (anything with ``nbytes``)


def new_memory(max_bytes: int) -> Memory:
    """A bounded store for what maps read from disk: tiles, and what layers above make of them (normals)."""
    return ByteLRU(max_bytes, lambda v: int(v.nbytes))


@dataclass(frozen=True)
class MapStorage:
    """Where maps are built (``folder``, the cache) and what they keep in memory: one per opened dataset,
    made from its settings and shared by its sequences' maps."""

    folder: Path
    memory: Memory
    extent: float = MAP_EXTENT_M  # metres across from a map's origin; points beyond are left out


class GlobalMap:
    """A built map, read tile by tile from its folder; what it reads is kept in ``memory`` (bounded, and
    shared by the maps of one dataset: its owner's), or read again each time when there is none."""

    def __init__(self, folder: Path, memory: Memory | None = None):
        self.folder = Path(folder)
        self.memory = memory
        manifest = json.loads((self.folder / "manifest.json").read_text())
        if manifest.get("format_version") != FORMAT_VERSION:
            raise DatasetError(self.folder, f"map format {manifest.get('format_version')}, expected {FORMAT_VERSION}")
        self.meta = manifest
        self.voxel = float(manifest["voxel"])
        self.tile_size = float(manifest["tile_size"])
        self.origin = np.asarray(manifest["origin"], dtype=np.float64)
        self.key = str(manifest["key"])  # changes whenever any tile does
        rows = manifest["tiles"]
        counts = np.array([t["count"] for t in rows], dtype=np.int64)
        starts = np.r_[0, np.cumsum(counts)[:-1]] if len(rows) else np.zeros(0, np.int64)
        self.tiles = np.array(
            [(t["ix"], t["iy"], s, t["count"], t["zmin"], t["zmax"]) for t, s in zip(rows, starts, strict=True)],
            dtype=TILE_DTYPE,
        )
        self.tile_keys = [str(t["key"]) for t in rows]
        self._tile_sources = [np.asarray(t["sources"], dtype=np.int64) for t in rows]
        self.sensors = np.asarray([s["position"] for s in manifest["sources"]], dtype=np.float64).reshape(-1, 3)
        self._by_cell = {(int(t["ix"]), int(t["iy"])): k for k, t in enumerate(rows)}

    def __len__(self) -> int:
        return int(self.tiles["count"].sum())

    @property
    def skipped(self) -> list[str]:
        """Submaps left out of the map, each with the reason."""
        return list(self.meta.get("skipped", []))

    @property
    def bounds(self) -> NDArray[np.float64]:
        """2×3 world-frame min and max corner."""
        return np.asarray(self.meta["bounds"], dtype=np.float64)

    def tile_of(self, ix: int, iy: int) -> int | None:
        """The position in ``tiles`` of grid cell (ix, iy), None when the map has no points there."""
        return self._by_cell.get((ix, iy))

    def tile_path(self, k: int) -> Path:
        t = self.tiles[k]
        return self.folder / "tiles" / f"{int(t['ix'])}_{int(t['iy'])}-{self.tile_keys[k]}.npy"

    def tile(self, k: int, *, cache: bool = True) -> TileData:
        """Tile ``k``'s points (read once, then kept while the process's tile cache allows; work units
        read with ``cache=False``: their memory stays that of the tiles they read)."""

        def read() -> TileData:
            rec = np.load(self.tile_path(k))  # one read: faster than paging a memory map in
            local = np.asarray(rec["sensor"], dtype=np.int64)
            return TileData(
                np.ascontiguousarray(rec["xyz"]),
                np.ascontiguousarray(rec["intensity"]),
                self._tile_sources[k][local] if local.size else local,
            )

        key = ("tile", self.tile_keys[k])
        if not cache:
            kept = self.memory.get((str(self.folder), *key)) if self.memory is not None else None
            return kept if kept is not None else read()
        return self.remember(key, read)

    def tile_columns(self, k: int) -> NDArray[np.float32]:
        """Tile ``k``'s origin-relative points as 3×count float32 rows of x, y and z, kept beside the
        tile: the frustum cut reads a coordinate at a time, and rows are that without a strided copy."""
        return self.remember(
            ("columns", self.tile_keys[k]), lambda: np.ascontiguousarray(self.tile(k, cache=False).rel.T)
        )

    def world_of(self, rows: NDArray[np.int64]) -> NDArray[np.float64]:
        """N×3 world coordinates (float64) of the map rows ``rows``, reading only the tiles they lie in."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size and (rows.min() < 0 or rows.max() >= len(self)):
            raise IndexError(f"map rows must be within 0–{len(self) - 1}")
        out = np.empty((rows.size, 3))
        starts = self.tiles["start"]
        for k, at in tile_runs(starts, len(self), rows):
            cols, local = self.tile_columns(k), rows[at] - starts[k]  # within the tile: "wrap" skips the check
            for c in range(3):  # float32 + float64, as rel.astype(np.float64) + origin: a coordinate at a time
                got = np.take(cols[c], local, mode="wrap")
                if isinstance(at, slice):  # a run: straight into the output
                    np.add(got, self.origin[c], out=out[at, c], dtype=np.float64)
                else:
                    out[at, c] = np.add(got, self.origin[c], dtype=np.float64)
        return out

    def remember(self, key: tuple[str, ...], make: Callable[[], V]) -> V:
        """What ``make`` gives for ``key`` (e.g. a tile's normals), kept in this map's memory if it has one."""
        if self.memory is None:
            return make()
        return self.memory.get_or_make((str(self.folder), *key), make)

    def tile_boxes(self) -> NDArray[np.float64]:
        """T×2×3 world-frame axis-aligned boxes of the tiles (x–y from the grid, a voxel wider, since a
        voxel on the edge belongs to the tile of its corner; z from the points)."""
        t, s, v = self.tiles, self.tile_size, self.voxel
        lo = np.stack([t["ix"] * s - v, t["iy"] * s - v, t["zmin"] + self.origin[2]], axis=1)
        hi = np.stack([(t["ix"] + 1) * s + v, (t["iy"] + 1) * s + v, t["zmax"] + self.origin[2]], axis=1)
        return np.stack([lo, hi], axis=1)

    def read_tiles(self, tile_ids: ArrayLike, *, cache: bool = True) -> MapCut:
        """The points of the given tiles, reading only their files."""
        ids = np.atleast_1d(np.asarray(tile_ids, dtype=np.int64))
        if ids.size == 0:
            return MapCut(np.zeros((0, 3)), np.zeros(0, np.float32), np.zeros((0, 3)), np.zeros(0, np.int64), 0)
        data = [self.tile(int(k), cache=cache) for k in ids]
        rel = np.concatenate([d.rel for d in data])
        starts, counts = self.tiles["start"][ids], self.tiles["count"][ids]
        index = np.concatenate([np.arange(s, s + c, dtype=np.int64) for s, c in zip(starts, counts, strict=True)])
        sensor = np.concatenate([d.sensor for d in data])
        return MapCut(
            rel.astype(np.float64) + self.origin,
            np.concatenate([d.intensity for d in data]),
            self.sensors[sensor] if sensor.size else np.zeros((0, 3)),
            index,
            int(ids.size),
        )

    def all(self) -> MapCut:
        """The whole map (this does load everything)."""
        return self.read_tiles(np.arange(len(self.tiles)))

    def tiles_near(self, center: ArrayLike, radius: float) -> NDArray[np.int64]:
        """Tiles whose box comes within ``radius`` of ``center`` (world)."""
        boxes = self.tile_boxes()
        c = np.asarray(center, dtype=np.float64)
        nearest = np.clip(c, boxes[:, 0], boxes[:, 1])
        return np.flatnonzero(np.linalg.norm(nearest - c, axis=1) <= radius)

    def cut_radius(self, center: ArrayLike, radius: float) -> MapCut:
        """Points within ``radius`` metres of ``center`` (world), reading only the tiles involved."""
        cut = self.read_tiles(self.tiles_near(center, radius))
        keep = np.linalg.norm(cut.points - np.asarray(center, dtype=np.float64), axis=1) <= radius
        return MapCut(cut.points[keep], cut.intensity[keep], cut.viewpoints[keep], cut.index[keep], cut.tiles_read)

    def tiles_in_frustum(self, T_world_cam: ArrayLike, camera: Camera, max_range: float) -> NDArray[np.int64]:
        """Tiles whose box may hold a point the camera sees within ``max_range`` (conservative)."""
        T_world_cam = np.asarray(T_world_cam, dtype=np.float64)
        near = self.tiles_near(T_world_cam[:3, 3], max_range)
        if near.size == 0:
            return near
        boxes = self.tile_boxes()[near]
        corners = np.stack(
            [
                np.stack([boxes[:, i >> 2 & 1, 0], boxes[:, i >> 1 & 1, 1], boxes[:, i & 1, 2]], axis=1)
                for i in range(8)
            ],
            axis=1,
        )  # T×8×3
        T_cam_world = invert(T_world_cam)
        c = corners @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
        # Side planes through the camera centre, with normals pointing into the frustum.
        w, h = camera.width, camera.height
        x0, x1 = (-0.5 - camera.cx) / camera.fx, (w - 0.5 - camera.cx) / camera.fx
        y0, y1 = (-0.5 - camera.cy) / camera.fy, (h - 0.5 - camera.cy) / camera.fy
        planes = [
            np.array([1.0, 0.0, -x0]),  # x ≥ x0·z
            np.array([-1.0, 0.0, x1]),  # x ≤ x1·z
            np.array([0.0, 1.0, -y0]),
            np.array([0.0, -1.0, y1]),
            np.array([0.0, 0.0, 1.0]),  # in front
        ]
        inside = np.ones(len(near), dtype=bool)
        for n in planes:
            inside &= (c @ n).max(axis=1) > 0  # some corner on the inner side
        return near[inside]

    def cut_frustum(
        self,
        T_world_cam: ArrayLike,
        camera: Camera,
        max_range: float,
        *,
        margin: int = 0,
        facing: Callable[[int], NDArray[np.float32]] | None = None,
        min_cos: float = 0.0,
    ) -> FrustumCut:
        """Points in front of the camera, projecting inside the image (± ``margin`` pixels), within
        ``max_range`` metres of its centre; reads only the tiles the frustum touches. With ``facing``
        (tile ``k``'s world-frame normals as 3×count rows), only the points whose normal faces the camera,
        ``n · (0 − p)/|p| > min_cos`` in the camera frame (back-face culling, done here while the slice is
        in cache).

        This is on the path of every on-demand annotation, so it works on coordinate rows in float32 on
        the map's origin-relative points (exact to ~1e-5 m within a few kilometres of the origin), a
        slice at a time through buffers made once, and writes what it keeps straight into its output:
        each number is rounded as a plain evaluation of the formulas would round it, but no step copies
        or allocates more than it must."""
        T = np.asarray(T_world_cam, dtype=np.float64)
        ids = self.tiles_in_frustum(T, camera, max_range)
        R = T[:3, :3].T.astype(np.float32)  # R_cam_world
        offset = rotate_columns(R, (T[:3, 3] - self.origin).astype(np.float32)[:, None])[:, 0]
        cap = int(self.tiles["count"][ids].sum())  # an upper bound on what is kept
        index = np.empty(cap, np.int64)
        # A slice's rows: x, y, z, u, v, distance, the normal's x, y, z, two scratch rows. What is kept
        # of the first six goes to the output's rows in one take.
        step = min(_CUT_SLICE, max(cap, 1))
        work = np.empty((11, step), np.float32)
        xyz, (u, v, d), nrm, (tmp, t2) = work[:3], work[3:6], work[6:9], work[9:]
        out = np.empty((6, cap), np.float32)
        keep, also = np.empty(step, bool), np.empty(step, bool)
        bounds = ((u, -0.5 - margin, camera.width - 0.5 + margin), (v, -0.5 - margin, camera.height - 0.5 + margin))
        culling, kept, in_view = 0.0, 0, 0

        def rotate(cols: NDArray[np.float32], into: NDArray[np.float32], n: int) -> None:
            """``into[:, :n] = R @ cols``, term by term as :func:`rotate_columns` sums it."""
            for r in range(3):
                row = into[r, :n]
                np.multiply(cols[0], R[r, 0], out=row)
                row += np.multiply(cols[1], R[r, 1], out=tmp[:n])
                row += np.multiply(cols[2], R[r, 2], out=tmp[:n])

        with np.errstate(divide="ignore", invalid="ignore"):  # behind the camera: masked out below
            for k in ids:
                cols, start = self.tile_columns(int(k)), int(self.tiles["start"][k])
                tile_normals = facing(int(k)) if facing is not None else None
                for s in range(0, cols.shape[1], step):
                    n = min(step, cols.shape[1] - s)
                    rotate(cols[:, s : s + n], xyz, n)
                    x, y, z = xyz[0, :n], xyz[1, :n], xyz[2, :n]
                    x -= offset[0]
                    y -= offset[1]
                    z -= offset[2]
                    ku, kv, kd, t, m, m2 = u[:n], v[:n], d[:n], tmp[:n], keep[:n], also[:n]
                    np.divide(np.multiply(x, camera.fx, out=ku), z, out=ku)  # fx·x/z + cx
                    ku += camera.cx
                    np.divide(np.multiply(y, camera.fy, out=kv), z, out=kv)
                    kv += camera.cy
                    np.multiply(x, x, out=kd)  # √(x² + y² + z²)
                    kd += np.multiply(y, y, out=t)
                    kd += np.multiply(z, z, out=t)
                    np.sqrt(kd, out=kd)
                    np.greater(z, 1e-6, out=m)
                    m &= np.less_equal(kd, max_range, out=m2)
                    for a, lo, hi in bounds:
                        m &= np.greater_equal(a[:n], lo, out=m2)
                        m &= np.less(a[:n], hi, out=m2)
                    if tile_normals is not None:  # −(R n)·p > min_cos·|p|, the normal in the camera frame
                        c = time.perf_counter()
                        in_view += int(np.count_nonzero(m))
                        rotate(tile_normals[:, s : s + n], nrm, n)
                        dot = np.multiply(nrm[0, :n], x, out=t)
                        dot += np.multiply(nrm[1, :n], y, out=t2[:n])
                        dot += np.multiply(nrm[2, :n], z, out=t2[:n])
                        m &= np.greater(np.negative(dot, out=dot), np.multiply(kd, min_cos, out=t2[:n]), out=m2)
                        culling += time.perf_counter() - c
                    pos = np.flatnonzero(m)
                    end = kept + pos.size
                    np.add(pos, start + s, out=index[kept:end])
                    # The positions are valid, and "wrap" takes them as they are: "raise" would check
                    # each and, given out=, copy through a buffer.
                    np.take(work[:6], pos, axis=1, out=out[:, kept:end], mode="wrap")
                    kept = end
        out = out[:, :kept]
        return FrustumCut(
            self,
            index[:kept],
            out[:3].T,
            out[3:5].T,
            out[5],
            len(ids),
            in_view if facing is not None else kept,
            culling,
        )


# ----------------------------------------------------------------------------------------- keys
def fingerprint(src: MapSource) -> str:
    """What a source's contribution depends on: its file (path, size, mtime) and its pose."""
    h = hashlib.sha256()
    try:
        st = src.path.stat()
        h.update(f"{src.path.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode())
    except OSError:
        h.update(f"{src.path}|missing".encode())
    h.update(np.ascontiguousarray(src.T_world_submap, dtype=np.float64).tobytes())
    return h.hexdigest()[:20]


def _digest(*parts: object) -> str:
    return hashlib.sha256("|".join(map(str, parts)).encode()).hexdigest()[:16]


def map_folder(
    sources: Sequence[MapSource], voxel: float, tile_size: float, cache: Path, name: str, extent: float
) -> Path:
    """Where a map lives: named by what it is (its submap folders, voxel and tile size), not by their
    contents, so that a changed input updates it in place."""
    where = sorted({str(s.path.parent.resolve()) for s in sources})
    return cache / "maps" / f"{name}-{_digest(FORMAT_VERSION, voxel, tile_size, extent, *where)}"


def _units(voxel: float, tile_size: float) -> tuple[int, int]:
    vq, tq = round(voxel / QUANTUM), round(tile_size / QUANTUM)
    if vq < 1 or abs(vq * QUANTUM - voxel) > 1e-9 or abs(tq * QUANTUM - tile_size) > 1e-9:
        raise ValueError(f"voxel and tile size must be multiples of {QUANTUM} m, got {voxel} and {tile_size}")
    if tq % vq or tq // vq > 1 << _LOCAL_BITS:
        raise ValueError(
            f"the tile size ({tile_size} m) must be a multiple of the voxel ({voxel} m), at most 4096 of it"
        )
    return vq, tq


# ------------------------------------------------------------------------------------ the units
def _pack(v: NDArray[np.int64], per: int) -> NDArray[np.int64]:
    """Keys of voxel indices ``v`` (N×3, relative to the origin; ``per`` voxels to a tile's side)."""
    t = v[:, :2] // per
    local = v[:, :2] - t * per
    tb, zb = 1 << (_TILE_BITS - 1), 1 << (_Z_BITS - 1)
    if v.size and (t.min() < -tb or t.max() >= tb or v[:, 2].min() < -zb or v[:, 2].max() >= zb):
        raise ValueError(
            f"the map spans more than {2 * tb} tiles across or {2 * zb} voxels in height from its first submap"
        )
    return (
        ((t[:, 0] + tb) << _SHIFT_TX)
        | ((t[:, 1] + tb) << _SHIFT_TY)
        | (local[:, 0] << (_LOCAL_BITS + _Z_BITS))
        | (local[:, 1] << _Z_BITS)
        | (v[:, 2] + zb)
    )


def _unpack(key: NDArray[np.int64], per: int) -> NDArray[np.int64]:
    tm, lm, zm = (1 << _TILE_BITS) - 1, (1 << _LOCAL_BITS) - 1, (1 << _Z_BITS) - 1
    tb, zb = 1 << (_TILE_BITS - 1), 1 << (_Z_BITS - 1)
    tx, ty = ((key >> _SHIFT_TX) & tm) - tb, ((key >> _SHIFT_TY) & tm) - tb
    lx, ly = (key >> (_LOCAL_BITS + _Z_BITS)) & lm, (key >> _Z_BITS) & lm
    return np.stack([tx * per + lx, ty * per + ly, (key & zm) - zb], axis=1)


def _tile_code(key: NDArray[np.int64]) -> NDArray[np.int64]:
    """The tile part of voxel keys (non-decreasing along keys sorted)."""
    return key >> _SHIFT_TY


def _code_of_cells(cells: NDArray[np.int64], origin_tile: tuple[int, int]) -> NDArray[np.int64]:
    tb = 1 << (_TILE_BITS - 1)
    return ((cells[:, 0] - origin_tile[0] + tb) << _TILE_BITS) | (cells[:, 1] - origin_tile[1] + tb)


def _cells_of_codes(codes: NDArray[np.int64], origin_tile: tuple[int, int]) -> NDArray[np.int64]:
    tb, tm = 1 << (_TILE_BITS - 1), (1 << _TILE_BITS) - 1
    return np.stack([(codes >> _TILE_BITS) - tb + origin_tile[0], (codes & tm) - tb + origin_tile[1]], axis=1)


# Spilled voxels are rows of int64: packed voxel key, x, y, z sums within the voxel (QUANTUM units), count,
# intensity sum (INTENSITY_QUANTUM units), and the closest observation (its range's float32 bits above the
# source's global index: the smallest is the closest, ties to the lower source).
KEY, SX, SY, SZ, N, ISUM, CLOSEST = range(7)
_SPILL_COLUMNS = 7


_EMPTY = np.zeros((0, _SPILL_COLUMNS), np.int64)


def _merge_points(
    key: NDArray[np.int64], offsets: NDArray[np.int16], isum: NDArray[np.int32], closest: NDArray[np.int64]
) -> NDArray[np.int64]:
    """Points (one observation each, in narrow columns) merged into spill rows, one per voxel, sorted."""
    out = np.empty((0, _SPILL_COLUMNS), np.int64)
    if len(key) == 0:
        return out
    order = np.argsort(key, kind="stable")
    key = key[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    out = np.empty((first.size, _SPILL_COLUMNS), np.int64)
    out[:, KEY] = key[first]
    out[:, SX : SZ + 1] = np.add.reduceat(offsets[order], first, axis=0, dtype=np.int64)
    out[:, N] = np.diff(np.r_[first, key.size])
    out[:, ISUM] = np.add.reduceat(isum[order], first, dtype=np.int64)
    out[:, CLOSEST] = np.minimum.reduceat(closest[order], first)
    return out


def _merge(rec: NDArray[np.int64]) -> NDArray[np.int64]:
    """One row per voxel: sums and counts added, the closest observation kept. Integer sums and a total
    order make this independent of how ``rec`` was split or ordered."""
    if len(rec) < 2:
        return rec
    order = np.argsort(rec[:, KEY], kind="stable")
    rec = rec[order]
    key = rec[:, KEY]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    if first.size == len(rec):
        return rec
    out = np.add.reduceat(rec, first, axis=0)
    out[:, KEY] = key[first]
    out[:, CLOSEST] = np.minimum.reduceat(rec[:, CLOSEST], first)
    return out


def spill_chunk(
    folder: str,
    chunk: str,
    items: list[tuple[int, str, bytes, str]],
    origin_q: tuple[int, int, int],
    vq: int,
    tq: int,
    wanted: list[tuple[int, int]] | None,
    loader: Loader,
    extent: float,
) -> dict[str, Any]:
    """Spill unit: read the submaps ``items`` (global index, path, T_world_submap as bytes, label), and
    write their voxels tile by tile to ``spill/<chunk>/<ix>_<iy>.npy`` (only the ``wanted`` tiles, or
    all). Returns each submap's footprint (the tiles it touches) and raw point count, and the submaps
    that could not be read or lost points: non-finite ones, and those farther than ``extent`` metres
    across (or than the map's height range) from the map's origin, which no forest walk reaches. Done
    once: a finished chunk's folder holds ``done.json``."""
    out = Path(folder) / "spill" / chunk
    if (out / "done.json").is_file():
        return dict(json.loads((out / "done.json").read_text()))
    origin = np.asarray(origin_q, dtype=np.int64)
    origin_tile = (int(origin[0] // tq), int(origin[1] // tq))
    parts = []
    sources: dict[str, dict[str, Any]] = {}
    per = tq // vq
    cells_in = np.asarray(wanted, dtype=np.int64).reshape(-1, 2) if wanted is not None else None
    want = _code_of_cells(cells_in, origin_tile) if cells_in is not None else None
    scale = np.float64(1.0 / QUANTUM)
    tb, zb = 1 << (_TILE_BITS - 1), 1 << (_Z_BITS - 1)
    reach = min(extent / QUANTUM, (tb - 1) * tq)  # what keys can hold, and what is sane, whichever is less
    height = (zb - 1) * vq
    for k, path, T_bytes, label in items:
        T = np.frombuffer(T_bytes, dtype=np.float64).reshape(4, 4)
        try:
            cloud = loader(Path(path))
        except DatasetError as e:
            sources[str(k)] = {"tiles": [], "points": 0, "skipped": [f"{label}: {e}"]}
            continue
        finite = np.all(np.isfinite(cloud), axis=1)
        mine = []
        if not np.all(finite):
            mine.append(f"{label}: {int((~finite).sum())} non-finite point(s) dropped, rest kept")
            cloud = cloud[finite]
        x, y, z = cloud[:, 0], cloud[:, 1], cloud[:, 2]
        world = []  # origin-relative, in QUANTUM units
        for axis in range(3):  # column by column in float64: several times faster than an N×3 matmul
            R = T[axis, :3] * scale
            world.append(x * R[0] + y * R[1] + z * R[2] + (T[axis, 3] * scale - origin[axis]))
        inside = (np.abs(world[0]) <= reach) & (np.abs(world[1]) <= reach) & (np.abs(world[2]) <= height)
        if not np.all(inside):
            mine.append(
                f"{label}: {int((~inside).sum())} point(s) farther than {extent:g} m across or "
                f"{height * QUANTUM:g} m in height from the map's origin left out, rest kept"
            )
            cloud, world = cloud[inside], [w[inside] for w in world]
            x, y, z = cloud[:, 0], cloud[:, 1], cloud[:, 2]
        voxels, offsets = [], np.empty((len(cloud), 3), np.int16)
        for axis, w in enumerate(world):
            q = np.rint(w, out=w).astype(np.int64)
            v = q // vq
            offsets[:, axis] = q - v * vq  # within the voxel: small integers
            voxels.append(v)
        key = _pack(np.stack(voxels, axis=1), per)
        rng = np.sqrt(x * x + y * y + z * z, dtype=np.float32)
        raw = (
            key,
            offsets,
            np.rint(cloud[:, 3] * np.float64(1.0 / INTENSITY_QUANTUM)).astype(np.int32),
            (rng.view(np.uint32).astype(np.int64) << 32) | k,
        )
        codes = _tile_code(key)
        cells = _cells_of_codes(np.unique(codes), origin_tile)
        sources[str(k)] = {"tiles": cells.tolist(), "points": len(cloud), "skipped": mine}
        if want is not None:
            keep = np.isin(codes, want)
            raw = (raw[0][keep], raw[1][keep], raw[2][keep], raw[3][keep])
        parts.append(raw)
    if parts:
        merged = _merge_points(
            np.concatenate([p[0] for p in parts]),
            np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
            np.concatenate([p[3] for p in parts]),
        )
    else:
        merged = _EMPTY
    work = out.with_name(f".{chunk}.tmp-{socket.gethostname()}.{os.getpid()}.{threading.get_ident()}")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    pieces: list[list[int]] = []
    if len(merged):
        codes = _tile_code(merged[:, KEY])  # sorted by key, so by tile too
        cuts = np.flatnonzero(codes[1:] != codes[:-1]) + 1
        for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(codes)], strict=True):
            ix, iy = (int(c) for c in _cells_of_codes(codes[a : a + 1], origin_tile)[0])
            np.save(work / f"{ix}_{iy}.npy", merged[a:b])
            pieces.append([ix, iy])
    done = {"sources": sources, "pieces": pieces}
    (work / "done.json").write_text(json.dumps(done))
    try:
        os.rename(work, out)  # atomic: a chunk is spilled whole or not at all
    except OSError:
        shutil.rmtree(work, ignore_errors=True)  # another worker finished it first (same content)
        if not (out / "done.json").is_file():
            raise
    return done


def reduce_tile(
    folder: str, ix: int, iy: int, key: str, chunks: list[str], sources: list[int], vq: int, per: int
) -> dict[str, Any]:
    """Reduce unit: merge tile (ix, iy)'s pieces from the spilled ``chunks`` into ``tiles/<ix>_<iy>-<key>.npy``
    (``sources``: the global indices of the submaps in it, sorted). Returns its count and z range."""
    path = Path(folder) / "tiles" / f"{ix}_{iy}-{key}.npy"
    if path.is_file():
        rec = np.load(path, mmap_mode="r")
        z = rec["xyz"][:, 2]
        return {"count": len(rec), "zmin": float(z.min()), "zmax": float(z.max())}
    acc = np.zeros((0, _SPILL_COLUMNS), np.int64)
    batch: list[NDArray[np.void]] = []
    for c in chunks:  # merged a few pieces at a time: memory stays near the tile's own size
        batch.append(np.load(Path(folder) / "spill" / c / f"{ix}_{iy}.npy"))
        if len(batch) >= 8:
            acc = _merge(np.concatenate([acc, *batch]))
            batch = []
    acc = _merge(np.concatenate([acc, *batch]))
    out = np.empty(len(acc), dtype=POINT_DTYPE)
    n = acc[:, N]
    corner = _unpack(acc[:, KEY], per) * vq
    out["xyz"] = ((corner + acc[:, SX : SZ + 1] / n[:, None]) * QUANTUM).astype(np.float32)
    out["intensity"] = (acc[:, ISUM] / n * INTENSITY_QUANTUM).astype(np.float32)
    out["sensor"] = np.searchsorted(np.asarray(sources, dtype=np.int64), acc[:, CLOSEST] & 0xFFFFFFFF)
    atomic_save_npy(path, out)
    z = out["xyz"][:, 2]
    return {"count": len(out), "zmin": float(z.min()), "zmax": float(z.max())}


# ------------------------------------------------------------------------------------- the build
def _serial(desc: str, tasks: list[tuple[str, Callable[..., Any], tuple[Any, ...]]], progress: bool) -> dict[str, Any]:
    return {name: fn(*args) for name, fn, args in tqdm(tasks, desc=desc, disable=not progress, leave=False)}


def _chunks(items: list[tuple[int, MapSource]], budget: int) -> list[list[tuple[int, MapSource]]]:
    """Consecutive submaps, about ``budget`` file bytes each (neighbours overlap: fewer pieces)."""
    out: list[list[tuple[int, MapSource]]] = []
    size = budget
    for k, src in items:
        try:
            n = src.path.stat().st_size
        except OSError:
            n = 0
        if size + n > budget and (not out or out[-1]):
            out.append([])
            size = 0
        out[-1].append((k, src))
        size += n
    return [c for c in out if c]


def build_global_map(
    sources: Sequence[MapSource],
    *,
    voxel: float = 0.1,
    tile_size: float = DEFAULT_TILE_SIZE,
    cache_dir: Path,
    loader: Loader,
    memory: Memory | None = None,
    extent: float = MAP_EXTENT_M,
    progress: bool = False,
    name: str = "map",
    run: Runner | None = None,
    dataset: Path | None = None,
) -> GlobalMap:
    """The map of ``sources`` at ``voxel`` metres: as it is on disk when its inputs are unchanged, else
    built, rebuilding only the tiles a changed submap or pose touches.

    ``run(desc, tasks)`` runs a list of ``(name, function, args)`` work units and returns their results
    by name (``index`` hands one that uses a process pool or Ray); by default they run here, one by one.
    A submap that cannot be read is left out and listed in ``GlobalMap.skipped``; the rest still go in.
    """
    if voxel <= 0:
        raise ValueError(f"voxel must be positive, got {voxel}")
    vq, tq = _units(voxel, tile_size)
    folder = map_folder(sources, voxel, tile_size, Path(cache_dir), name, extent)
    fps = [fingerprint(s) for s in sources]
    prev: dict[str, Any] = {}
    with contextlib.suppress(OSError, ValueError):
        prev = json.loads((folder / "manifest.json").read_text())
    if prev.get("format_version") == FORMAT_VERSION and [s["fingerprint"] for s in prev["sources"]] == fps:
        return GlobalMap(folder, memory)  # nothing changed
    runner: Runner = run or (lambda desc, tasks: _serial(desc, tasks, progress))
    folder.mkdir(parents=True, exist_ok=True)
    known: dict[str, dict[str, Any]] = dict(prev["footprints"]) if prev.get("format_version") == FORMAT_VERSION else {}
    origin_q = tuple(prev["origin_q"]) if "origin_q" in prev else _origin(sources, tq)
    loader_fn = loader

    def spill(items: list[tuple[int, MapSource]], wanted: list[tuple[int, int]] | None) -> dict[str, Any]:
        tasks = []
        for chunk in _chunks(items, CHUNK_BYTES):
            cid = _digest(*(fps[k] for k, _ in chunk), wanted and sorted(wanted), vq, tq, origin_q)
            args = [(k, str(s.path), np.ascontiguousarray(s.T_world_submap, np.float64).tobytes(), s.label)
                    for k, s in chunk]  # fmt: skip
            tasks.append((cid, spill_chunk, (str(folder), cid, args, origin_q, vq, tq, wanted, loader_fn, extent)))
        return runner(f"{name}: spilling submaps", tasks) if tasks else {}

    # 1. Submaps never seen (all of them the first time): spill every tile they touch, learn where they fall.
    fresh = [(k, s) for k, s in enumerate(sources) if fps[k] not in known]
    chunk_pieces: dict[str, set[tuple[int, int]]] = {}
    for cid, done in spill(fresh, None).items():
        for k, info in done["sources"].items():
            known[fps[int(k)]] = info
        chunk_pieces[cid] = {(a, b) for a, b in done["pieces"]}

    # 2. Every tile's sources and key; the tiles without a file are to be made.
    in_tile: dict[tuple[int, int], list[int]] = {}
    for k in range(len(sources)):
        for a, b in known[fps[k]]["tiles"]:
            in_tile.setdefault((a, b), []).append(k)
    keys = {c: _digest(FORMAT_VERSION, vq, tq, origin_q, c, *(fps[k] for k in ks)) for c, ks in in_tile.items()}
    missing = sorted(c for c in in_tile if not (folder / "tiles" / f"{c[0]}_{c[1]}-{keys[c]}.npy").is_file())

    # 3. Submaps seen before that lie in a tile to be made: spill just those tiles.
    fresh_ids = {k for k, _ in fresh}
    again = sorted({k for c in missing for k in in_tile[c]} - fresh_ids)
    if again:
        for cid, done in spill([(k, sources[k]) for k in again], missing).items():
            chunk_pieces[cid] = {(a, b) for a, b in done["pieces"]}

    # 4. Reduce each tile to be made.
    tasks = []
    for c in missing:
        chunks = sorted(cid for cid, pieces in chunk_pieces.items() if c in pieces)
        args = (str(folder), c[0], c[1], keys[c], chunks, in_tile[c], vq, tq // vq)
        tasks.append((f"tile {c[0]}_{c[1]}", reduce_tile, args))
    made = runner(f"{name}: reducing tiles", tasks) if tasks else {}
    summaries = {}
    for c in sorted(in_tile):
        summaries[c] = made.get(f"tile {c[0]}_{c[1]}") or reduce_tile(
            str(folder), c[0], c[1], keys[c], [], in_tile[c], vq, tq // vq
        )  # an existing file: just its summary

    # 5. The manifest, then what it no longer names.
    origin = np.asarray(origin_q, dtype=np.float64) * QUANTUM
    tiles = [
        {"ix": c[0], "iy": c[1], "key": keys[c], "sources": in_tile[c], **summaries[c]}
        for c in sorted(in_tile)
        if summaries[c]["count"] > 0
    ]
    skipped = [line for f in fps for line in known[f].get("skipped", [])]
    if tiles:
        lo = np.min([[t["ix"] * tile_size, t["iy"] * tile_size, t["zmin"] + origin[2]] for t in tiles], axis=0)
        hi = np.max(
            [[(t["ix"] + 1) * tile_size, (t["iy"] + 1) * tile_size, t["zmax"] + origin[2]] for t in tiles], axis=0
        )
        bounds = [lo.tolist(), hi.tolist()]
    else:
        bounds = [origin.tolist(), origin.tolist()]
    manifest = {
        "format_version": FORMAT_VERSION,
        "name": name,
        "dataset": str(Path(dataset).resolve()) if dataset else None,  # whose map (wildcross-viewer cache)
        "voxel": voxel,
        "tile_size": tile_size,
        "origin_q": list(origin_q),
        "origin": origin.tolist(),
        "points": int(sum(t["count"] for t in tiles)),
        "raw_points": int(sum(known[f]["points"] for f in fps)),
        "submaps": len(sources),
        "bounds": bounds,
        "skipped": skipped,
        "key": _digest(*(t["key"] for t in tiles)),
        "sources": [
            {"label": s.label, "fingerprint": fps[k], "position": np.asarray(s.T_world_submap)[:3, 3].tolist()}
            for k, s in enumerate(sources)
        ],
        "footprints": {f: known[f] for f in fps},
        "tiles": tiles,
    }
    atomic_write(folder / "manifest.json", json.dumps(manifest).encode())
    shutil.rmtree(folder / "spill", ignore_errors=True)
    names = {f"{t['ix']}_{t['iy']}-{t['key']}.npy" for t in tiles}
    for p in (folder / "tiles").glob("*") if (folder / "tiles").is_dir() else ():
        if p.name not in names:
            p.unlink(missing_ok=True)  # a superseded tile, or a temporary a killed build left
    return GlobalMap(folder, memory)


def _origin(sources: Sequence[MapSource], tq: int) -> tuple[int, int, int]:
    """The map's origin, in QUANTUM units: the first submap's position, x and y down to a tile corner
    (so tiles are whole in origin-relative coordinates too), z to the metre. Kept for the map's life."""
    if not sources:
        return (0, 0, 0)
    p = np.asarray(sources[0].T_world_submap, dtype=np.float64)[:3, 3]
    q = np.rint(p / QUANTUM).astype(np.int64)
    return (int(q[0] // tq * tq), int(q[1] // tq * tq), round(p[2]) * round(1 / QUANTUM))

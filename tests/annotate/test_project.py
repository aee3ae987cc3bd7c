"""The on-demand path's shortcuts give what the plain computations give, to the bit: culling fused into
the frustum cut, each pixel's nearest point by a packed scatter-min, world coordinates by map rows."""

from __future__ import annotations

import numpy as np
import pytest

from wildcross_viewer.annotate.normals import normal_columns_of, normals_of, tile_normal_columns
from wildcross_viewer.annotate.project import pixels_in, pixels_of, to_images
from wildcross_viewer.annotate.visibility import backface_mask, nearest_of
from wildcross_viewer.dataset import open_dataset
from wildcross_viewer.dataset.poses import rotate_columns


def _plain_nearest(key, distance, size):
    """The first point at each cell's least distance, one point at a time: (cells, points), in the points' order."""
    best: dict[int, int] = {}
    for i, (k, d) in enumerate(zip(key.tolist(), distance.tolist(), strict=True)):
        if k not in best or d < distance[best[k]]:
            best[k] = i
    winners = np.array(sorted(best.values()), dtype=np.int64)  # in the points' order
    return key[winners], winners


@pytest.mark.parametrize("case", ["float32", "float64", "zero"])
def test_each_cell_s_nearest_point_and_the_first_of_equals(case):
    rng = np.random.default_rng(3)
    key = rng.integers(0, 50, 2000)
    distance = rng.choice(np.array([1.0, 2.5, 2.5000002, 7.0, 60.0], np.float32), 2000)  # many ties
    if case == "float64":
        distance = distance.astype(np.float64)
    elif case == "zero":  # not the packed path's positive floats
        distance[::97] = 0.0
    cells, winners = nearest_of(key, distance, 64)
    want_cells, want_winners = _plain_nearest(key, distance, 64)
    np.testing.assert_array_equal(cells, want_cells)
    np.testing.assert_array_equal(winners, want_winners)


@pytest.fixture(scope="module")
def seq(sample_root):
    return open_dataset(sample_root)["V-04"]


@pytest.mark.parametrize("min_cos", [0.0, 0.3])
def test_culling_in_the_cut_is_culling_after_it(seq, min_cos):
    gmap, cam = seq.global_map(0.1), seq.camera
    for i in (0, 17):
        T = seq.frames[i].T_world_cam
        cut = gmap.cut_frustum(T, cam, 60.0)
        culled = gmap.cut_frustum(T, cam, 60.0, facing=lambda k: tile_normal_columns(gmap, k), min_cos=min_cos)
        normals = rotate_columns(T[:3, :3].T, np.ascontiguousarray(normals_of(gmap, cut.index).T)).T
        keep = np.flatnonzero(backface_mask(cut.points_cam, normals, min_cos, cut.distance))
        assert culled.in_view == len(cut) > len(culled) == keep.size > 0
        np.testing.assert_array_equal(culled.index, cut.index[keep])
        for name, rows in (("points_cam", cut.points_cam), ("uv", cut.uv), ("distance", cut.distance)):
            assert getattr(culled, name).tobytes() == np.ascontiguousarray(rows[keep]).tobytes(), name
        assert culled.world().tobytes() == gmap.all().points[culled.index].tobytes()


def test_images_of_some_points_are_those_of_the_points_taken_out(seq):
    gmap, cam = seq.global_map(0.1), seq.camera
    shape = (cam.height, cam.width)
    T = seq.frames[0].T_world_cam
    cut = gmap.cut_frustum(T, cam, 60.0, facing=lambda k: tile_normal_columns(gmap, k))
    normals_cam = rotate_columns(T[:3, :3].T, normal_columns_of(gmap, cut.index)).T
    px = pixels_in(cut.uv, shape)
    np.testing.assert_array_equal(px, np.clip(pixels_of(cut.uv), 0, [cam.width - 1, cam.height - 1]))
    which = np.flatnonzero(np.random.default_rng(0).random(len(cut)) < 0.4)
    depth, normals = to_images(px, cut.distance, normals_cam, shape, which=which)
    plain = to_images(np.ascontiguousarray(px[which]), cut.distance[which], normals_cam[which], shape)
    assert depth.tobytes() == plain[0].tobytes() and normals.tobytes() == plain[1].tobytes()
    assert np.count_nonzero(depth) > 100


def test_world_coordinates_of_map_rows_in_any_order(seq):
    gmap = seq.global_map(0.1)
    everything = gmap.all().points
    rows = np.random.default_rng(1).integers(0, len(gmap), 500)
    for r in (np.sort(rows), rows):
        assert gmap.world_of(r).tobytes() == everything[r].tobytes()
    with pytest.raises(IndexError):
        gmap.world_of(np.array([len(gmap)]))

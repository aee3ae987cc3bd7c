"""Depth and normal annotation: map normals, visibility methods, the per-frame pipeline, bad input."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy.ndimage import maximum_filter, minimum_filter

from wildcross_viewer.annotate import AnnotationParams, OnDemand, annotate_frame, get_method, visibility_methods
from wildcross_viewer.annotate.methods import Candidates
from wildcross_viewer.annotate.normals import map_normals, normals_path
from wildcross_viewer.annotate.truth import TruthScore
from wildcross_viewer.dataset import GlobalMap, MapSource, build_global_map, open_dataset
from wildcross_viewer.dataset import io as wio
from wildcross_viewer.synth.fidelity import ForestScorer, score
from wildcross_viewer.synth.render import footprint_depths
from wildcross_viewer.synth.writer import World, spec_of


@pytest.fixture(scope="module")
def ds(sample_root):
    return open_dataset(sample_root)


def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1)))


@pytest.mark.slow
def test_map_normals_point_toward_the_sensor_and_are_cached(tmp_path):
    g = np.arange(-5, 5, 0.1)
    x, y = np.meshgrid(g, g)
    plane = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(4000, 3))
    sphere = d / np.linalg.norm(d, axis=1, keepdims=True) * 1.5 + (0, 0, 3.0)
    cloud = np.concatenate([plane, sphere])
    pts = np.concatenate([cloud, np.zeros((len(cloud), 1))], axis=1).astype("<f4")
    T = np.eye(4)
    T[:3, 3] = (6.0, 0.0, 8.0)  # the sensor sees the plane from above and the sphere from outside
    (tmp_path / "a.bin").write_bytes(pts.tobytes())
    gmap = build_global_map(
        [MapSource(tmp_path / "a.bin", T, "a")], voxel=0.01, cache_dir=tmp_path, loader=wio.load_cloud
    )
    normals = map_normals(gmap)
    assert all(normals_path(gmap, k).is_file() for k in range(len(gmap.tiles))), "kept beside the map, per tile"
    cut = gmap.all()
    n = np.asarray(normals)[cut.index]
    on_plane = np.abs(cut.points[:, 2] - 8.0) < 1e-3  # world z = 8 + local 0
    inner = on_plane & (np.abs(cut.points[:, 0] - 6) < 4) & (np.abs(cut.points[:, 1]) < 4)
    assert np.median(_angle_deg(n[inner], np.array([0, 0, 1.0]))) < 1.0
    centre = np.array([6.0, 0.0, 11.0])
    radial = cut.points[~on_plane] - centre
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    facing = np.sum((cut.viewpoints[~on_plane] - cut.points[~on_plane]) * radial, axis=1) > 0
    assert np.median(_angle_deg(n[~on_plane][facing], radial[facing])) < 5.0
    again = map_normals(GlobalMap(gmap.folder))
    np.testing.assert_array_equal(again, normals)


def _wall_with_a_hole_and_a_backdrop():
    """A wall 5 m away with a square hole (±0.8 m), a backdrop 15 m away, camera at the origin looking
    along +z. The wall's points are 2 px apart on screen, the backdrop's about one: sparse occluders."""
    g = np.arange(-3.0, 3.0, 0.05)
    x, y = np.meshgrid(g, g)
    wall = np.stack([x.ravel(), y.ravel(), np.full(x.size, 5.0)], axis=1)
    wall = wall[~((np.abs(wall[:, 0]) < 0.8) & (np.abs(wall[:, 1]) < 0.8))]
    g2 = np.arange(-6.0, 6.0, 0.1)
    x2, y2 = np.meshgrid(g2, g2)
    back = np.stack([x2.ravel(), y2.ravel(), np.full(x2.size, 15.0)], axis=1)
    pts = np.concatenate([wall, back])
    f, w, h = 200.0, 400, 400
    px = np.floor(pts[:, :2] / pts[:, 2:] * f + (w - 1) / 2 + 0.5).astype(np.int64)
    inside = np.all((px >= 0) & (px < w), axis=1)
    pts, px = pts[inside], px[inside]
    is_back = pts[:, 2] > 10
    # At 15 m the hole spans ±2.4 m: its middle half is well clear of the rim, as is the wall's
    # shadow beyond ±3.6 m (the edge of the frame is at ±15 m, the backdrop ends at ±6 m).
    ax = np.maximum(np.abs(pts[:, 0]), np.abs(pts[:, 1]))
    through = is_back & (ax < 1.2)
    behind = is_back & (ax > 3.6) & (ax < 5.5)
    return pts, px, (h, w), f, is_back, through, behind


def test_the_registry_lists_every_method_once_with_its_settings():
    known = visibility_methods()
    assert list(known)[:2] == ["ghpr", "ghpr_reference"], "the paper's method first"
    assert {"ghpr", "ghpr_reference", "hpr", "zbuffer", "naive"} <= set(known)
    assert "gamma" in known["ghpr"].settings and "gamma" not in known["naive"].settings
    with pytest.raises(ValueError, match="unknown visibility method 'magic'; choose one of ghpr"):
        get_method("magic")


@pytest.mark.parametrize("method", list(visibility_methods()))
def test_visibility_methods_on_a_wall_with_a_hole(method):
    pts, px, shape, f, is_back, through, behind = _wall_with_a_hole_and_a_backdrop()
    candidates = Candidates(pts, px, np.linalg.norm(pts, axis=1), shape, focal=f, gamma=-1e-3)
    vis = get_method(method).run(candidates)
    assert vis[through].mean() > 0.9, "the backdrop shows through the hole"
    assert vis[~is_back].mean() > 0.9, "the wall is seen"
    if method == "naive":
        assert vis[behind].all()
    elif method == "zbuffer":
        assert vis[behind].mean() > 0.5, "between the wall's points, the backdrop wins pixels: it leaks"
    else:
        assert vis[behind].mean() < 0.01, "the backdrop behind the wall is hidden"


def test_fast_ghpr_makes_the_reference_images(ds):
    seq = ds["V-01"]
    for i in (10, 30, 60):
        fast = annotate_frame(seq, i, method="ghpr", gamma=-3e-3)
        ref = annotate_frame(seq, i, method="ghpr_reference", gamma=-3e-3)
        a, b = fast.depth > 0, ref.depth > 0
        assert (a & b).sum() / (a | b).sum() > 0.95
        both = a & b
        assert np.mean(np.abs(fast.depth[both] - ref.depth[both]) < 1e-3) > 0.97


@pytest.fixture(scope="module")
def forest(sample_root):
    return World(spec_of(sample_root)).forest


@pytest.mark.slow
def test_footprint_depths_cover_the_pixel(ds, forest):
    seq = ds["V-01"]
    i = 20  # a frame with truth
    gt, T = seq.load_depth_gt(i), seq.frames[i].T_world_cam
    pixels = np.argwhere(np.ones_like(gt, dtype=bool))[:, ::-1]
    centre = footprint_depths(forest, seq.camera, T, pixels, samples=1)[:, 0].reshape(gt.shape)
    np.testing.assert_allclose(np.where(np.isfinite(centre), centre, 0), gt, atol=6e-4)  # depth_gt is in mm
    # The points are spread evenly around the centre: over smooth surfaces their mean depth is the centre's
    # (a grid shifted by 1/8 pixel would be 15× further off).
    g = np.where(gt > 0, gt, np.inf)
    smooth = (gt > 0) & (maximum_filter(np.where(gt > 0, gt, 1e9), 3) < 1.2 * minimum_filter(g, 3))
    rows, cols = np.nonzero(smooth)
    fp = footprint_depths(forest, seq.camera, T, np.stack([cols, rows], axis=1))
    rel = np.nanmean(np.where(np.isfinite(fp), fp, np.nan), axis=1) / gt[rows, cols] - 1
    assert rows.size > 5000 and np.nanmedian(np.abs(rel)) < 5e-4
    # Along a trunk's edge, the near pixel's square often holds what lies behind too: as often with the
    # far side to the left as to the right.
    far_right = (gt[:, :-1] > 0) & (gt[:, 1:] > 1.5 * gt[:, :-1])
    far_left = (gt[:, 1:] > 0) & (gt[:, :-1] > 1.5 * gt[:, 1:])
    for edge, near_side in ((far_right, 0), (far_left, 1)):
        rows, cols = np.nonzero(edge)
        fp = footprint_depths(forest, seq.camera, T, np.stack([cols + near_side, rows], axis=1))
        near, far = np.nanmin(np.where(np.isfinite(fp), fp, np.nan), axis=1), np.max(fp, axis=1)
        assert rows.size > 100 and 0.3 < np.mean(far > 1.3 * near) < 0.7


@pytest.mark.slow
def test_ghpr_removes_what_naive_projection_leaks(ds, forest):
    """The paper's Figure 5 in numbers: naive projection lets occluded points through; GHPR does not, and
    what it keeps is right (the target: inlier ≥ 97 %; bench/annotation_fidelity.py)."""
    rows = {"naive": [], "ghpr": []}
    for name in ("V-01", "V-03"):
        seq = ds[name]
        for i in range(0, len(seq.frames), 10):
            for m in rows:
                ann = annotate_frame(seq, i, method=m)
                rows[m].append(score(forest, seq, i, ann.depth, ann.normals))
    naive, ghpr = ({f: np.mean([getattr(r, f) for r in rows[m]]) for f in TruthScore.model_fields} for m in rows)
    assert naive["leak"] > 0.25, f"naive projection leaks {naive['leak']:.2f} of its pixels"
    assert ghpr["leak"] < naive["leak"] / 10
    assert ghpr["inlier"] > 0.97 and ghpr["inlier"] > naive["inlier"] + 0.2
    assert ghpr["density"] > 0.05, "GHPR keeps a useful share of the pixels"
    assert ghpr["normal_deg"] < 10
    # At pixel centres alone even right points miss at trunk edges: the footprint score is needed.
    assert ghpr["centre"] < ghpr["inlier"] - 0.03


def test_truth_score_from_a_sample_of_pixels(ds, forest):
    """The viewer checks at most a few thousand pixels over their square: the shares stay close."""
    seq = ds["V-01"]
    ann = annotate_frame(seq, 10, method="naive")  # many pixels miss at their centre
    full = score(forest, seq, 10, ann.depth, ann.normals)
    part = score(forest, seq, 10, ann.depth, ann.normals, max_checked=300)
    assert full.leak > 0.2 and full.inlier < 0.8
    assert abs(part.inlier - full.inlier) < 0.03 and abs(part.leak - full.leak) < 0.03
    assert part.centre == full.centre and part.density == full.density


def test_a_server_s_score_casts_each_pixel_s_rays_once(ds, forest):
    """Dragging γ scores many annotations of one frame: the rays a pixel needs are cast once and kept, and
    the scores are those made from freshly cast rays."""
    seq = ds["V-01"]
    scorer = ForestScorer(forest, checked=10**6)
    a, b = (annotate_frame(seq, 10, gamma=g) for g in (-0.002, -0.0025))
    assert scorer.score(seq, 10, a.depth, a.normals) == score(forest, seq, 10, a.depth, a.normals)
    once = scorer.cast.nbytes
    assert once > 0
    assert scorer.score(seq, 10, a.depth, a.normals) == score(forest, seq, 10, a.depth, a.normals)
    assert scorer.cast.nbytes == once, "the same annotation again: nothing cast again"
    assert scorer.score(seq, 10, b.depth, b.normals) == score(forest, seq, 10, b.depth, b.normals)
    assert once <= scorer.cast.nbytes < 1.5 * once, "a neighbouring γ: only the pixels it adds are cast"
    small = ForestScorer(forest, checked=10**6, cache_bytes=1)  # a bound below one frame's: nothing kept
    assert small.score(seq, 10, b.depth, b.normals) == score(forest, seq, 10, b.depth, b.normals)
    assert small.cast.nbytes == 0


def test_annotation_images_stats_and_cache(ds):
    seq = ds["V-02"]
    service = OnDemand()
    ann = service.annotate(seq, 5, AnnotationParams())
    assert ann.depth.shape == (144, 192) and ann.depth.dtype == np.float32
    assert ann.normals.shape == (144, 192, 3)
    annotated = ann.depth > 0
    assert ann.stats.pixels_annotated == annotated.sum() > 500
    np.testing.assert_allclose(np.linalg.norm(ann.normals[annotated], axis=-1), 1.0, atol=1e-4)
    assert np.all(ann.normals[~annotated] == 0)
    facing = np.sum(ann.normals[annotated] * seq.camera.pixel_rays()[annotated], axis=-1)
    assert np.mean(facing < 0) > 0.99, "normals face the camera"
    s = ann.stats
    assert s.points_in >= s.points_in - s.points_culled >= s.points_visible > 0
    assert set(s.seconds) >= {"map", "cut", "cull", "visibility", "project", "total"}
    assert s.gamma < 0 and ann.params.gamma is None, "γ came from the camera"
    assert ann.visible_points.shape == (s.points_visible, 3)
    assert service.annotate(seq, 5, AnnotationParams()) is ann, "the same frame and parameters come from the cache"
    assert service.annotate(seq, 5, AnnotationParams(gamma=-1e-2)) is not ann


def test_committed_depth_and_normals_are_the_pipelines(ds):
    seq = ds["V-04"]
    for i in (0, 17):
        ann = annotate_frame(seq, i)
        np.testing.assert_allclose(seq.load_depth(i), ann.depth, atol=6e-4)
        shipped = seq.load_normals(i)
        valid = ann.depth > 0
        assert np.array_equal(np.linalg.norm(shipped, axis=-1) > 0, valid)
        assert np.percentile(_angle_deg(shipped[valid], ann.normals[valid]), 99) < 1.5


def test_bad_input(ds):
    seq = ds["V-01"]
    with pytest.raises(ValueError, match=re.escape("γ must be between -1 and -1e-06")):
        annotate_frame(seq, 0, gamma=0.0)
    with pytest.raises(ValueError, match=re.escape("γ must be between -1 and -1e-06")):
        annotate_frame(seq, 0, gamma=0.5)
    for outside in (-5.0, -1e-30):  # once accepted silently: 69 and 7,661 pixels of nonsense
        with pytest.raises(ValueError, match="γ must be between"):
            annotate_frame(seq, 0, gamma=outside)
    with pytest.raises(ValueError, match="unknown visibility method 'magic'"):
        annotate_frame(seq, 0, method="magic")
    with pytest.raises(IndexError, match="frame 5000 out of range"):
        annotate_frame(seq, 5000)
    sheared = seq.frames[0].T_world_cam.copy()
    sheared[0, 1] += 0.3
    with pytest.raises(ValueError, match="not a rigid transform"):
        annotate_frame(seq, 0, T_world_cam=sheared)
    far = seq.frames[0].T_world_cam.copy()
    far[:3, 3] += (5000.0, 0, 0)
    empty = annotate_frame(seq, 0, T_world_cam=far)
    assert empty.empty and "no map points" in (empty.stats.reason or "")
    with pytest.raises(ValueError, match="max_range must be positive"):
        AnnotationParams(max_range=0)

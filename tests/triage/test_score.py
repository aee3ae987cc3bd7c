"""The scoring's rules on hand-made measurements: scales, the noisy-OR, reasons, relative measures."""

from __future__ import annotations

import math

import pytest

from wildcross_viewer.qa.records import FlagRecord, TriageRecord
from wildcross_viewer.triage.measure import FrameMeasures
from wildcross_viewer.triage.review import summarise
from wildcross_viewer.triage.score import TriageSettings, hill, score_sequence

CLEAN = dict(sharpness=-1.0, brightness=-0.7, clipped_high=0.0, clipped_low=0.0, density=0.1, ref_exact=0.0,
             ref_disagreement=0.0, ref_leak=0.0, ref_hole=0.0, ref_log_scale=0.0, ref_kept=1.0, nb_log_scale=0.0,
             nb_disagreement=0.01, edge_gain=0.02, edge_count=500, edge_offset_px=0.5, lidar_m=0.05, lidar_deg=0.3,
             path_m=0.1, path_deg=0.5, step_m=1.0, step_deg=1.0)  # fmt: skip


def _sequence(n: int = 9, **changes: dict[str, float]) -> list[FrameMeasures]:
    """``n`` clean frames; ``changes`` maps a frame index (as 'f4') to the measurements it has instead."""
    out = []
    for i in range(n):
        m = {**CLEAN, **changes.get(f"f{i}", {})}
        out.append(FrameMeasures(sequence="V-01", frame=i, stamp=f"{i}.0", t=float(i), **m))
    return out


def _scored(frames: list[FrameMeasures], **kw) -> dict[int | None, object]:
    return {f.frame: f for f in score_sequence(frames, TriageSettings(**kw))}


def test_hill_is_half_at_half_and_steep():
    assert hill(0.3, 0.3) == pytest.approx(0.5)
    assert hill(0.15, 0.3) == pytest.approx(1 / 17) and hill(0.6, 0.3) == pytest.approx(16 / 17)
    assert hill(None, 1) == hill(-1, 1) == hill(math.nan, 1) == 0


def test_clean_frames_score_low_and_one_sure_signal_is_enough():
    s = _scored(_sequence(f4={"lidar_m": 2.0}))
    assert max(s[i].score for i in range(9) if i != 4) < 0.1
    assert s[4].score >= 0.85 and s[4].reasons == ["pose_jump"]
    assert s[4].signals["camera_lidar"] == pytest.approx(0.9 * hill(2.0, 0.5), abs=1e-4)
    both = _scored(_sequence(f4={"lidar_m": 0.5, "path_m": 0.3 + 0.25 * 1.0}))[4]
    expected = 1 - (1 - 0.9 * 0.5) * (1 - 0.6 * 0.5)  # noisy-OR of two half-sure signals
    assert both.score == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize(
    ("ref", "reason"),
    [
        ({"ref_exact": 0.9, "ref_log_scale": math.log(1.1), "ref_disagreement": 0.9}, "wrong_scale"),
        ({"ref_exact": 0.6, "ref_leak": 0.25, "ref_disagreement": 0.6}, "occlusion_leak"),
        ({"ref_exact": 0.3, "ref_hole": 0.3, "ref_kept": 0.7}, "missing_structure"),
        ({"ref_exact": 0.9, "ref_leak": 0.2, "ref_hole": 0.2, "ref_kept": 0.3, "ref_disagreement": 0.5}, "misaligned"),
    ],
)
def test_the_ghpr_comparison_names_the_fault(ref, reason):
    f = _scored(_sequence(f4=ref))[4]
    assert f.reasons[0] == reason and f.score > 0.9


def test_a_disagreeing_depth_with_a_doubtful_pose_is_a_pose_jump():
    moved = {"ref_exact": 0.9, "ref_kept": 0.3, "ref_disagreement": 0.5}
    assert _scored(_sequence(f4=moved))[4].reasons == ["misaligned"]
    assert _scored(_sequence(f4={**moved, "lidar_deg": 3.0}))[4].reasons[0] == "pose_jump"


def test_image_measures_count_against_the_neighbours_only():
    dark = _scored(_sequence(**{f"f{i}": {"brightness": -2.0} for i in range(9)}))  # a dark sequence is no fault
    assert max(f.score for f in dark.values()) < 0.1
    one = _scored(_sequence(f4={"brightness": -0.7 - math.log(2)}))[4]  # one frame a stop darker
    assert one.reasons == ["bad_exposure"] and "1.0 stops darker" in one.summary
    blurred = _scored(_sequence(f4={"sharpness": -1.6}))[4]
    assert blurred.reasons == ["motion_blur"]


def test_the_ghpr_bar_rises_where_it_does_not_reproduce_the_shipped_depth():
    everywhere = {f"f{i}": {"ref_exact": 0.2, "ref_disagreement": 0.04} for i in range(9)}
    s = _scored(_sequence(**everywhere))
    assert max(f.signals["ghpr_disagreement"] for f in s.values()) < 0.1, "its usual disagreement is no fault"
    everywhere["f4"] = {"ref_exact": 0.3, "ref_disagreement": 0.2}
    assert _scored(_sequence(**everywhere))[4].signals["ghpr_disagreement"] > 0.9


def test_a_walker_s_usual_heading_wander_is_no_pose_jump_but_one_turn_beyond_it_is():
    # A handheld camera's heading wanders 5–10° off a smooth path between frames seconds apart: the
    # sequence's own wander sets the bar (2.5 × its median), not only the fixed 2° + 1° per degree of step.
    wander = {f"f{i}": {"path_deg": 5.0 + (i % 3) * 2.0, "step_deg": 5.0} for i in range(9)}
    s = _scored(_sequence(**wander))
    assert max(f.signals["trajectory"] for f in s.values()) < 0.1, "the usual wander fired"
    wander["f4"] = {"path_deg": 40.0, "step_deg": 5.0}
    jumped = _scored(_sequence(**wander))[4]
    assert jumped.signals["trajectory"] > 0.55 and jumped.reasons == ["pose_jump"]
    # Where the path is smooth the fixed bar holds: the same 9° is suspect there.
    assert _scored(_sequence(f4={"path_deg": 9.0}))[4].signals["trajectory"] > 0.5
    # A handful of frames set no bar of their own (a jump among them would hide itself).
    assert _scored(_sequence(n=2, f1={"path_deg": 12.0}))[1].signals["trajectory"] > 0.5


def test_edge_alignment_counts_against_the_neighbours_only():
    # Swaying crowns and the rolling shutter leave every frame's outlines a little off the image's edges:
    # only what a frame has beyond its neighbours is suspect.
    swaying = {f"f{i}": {"edge_gain": 0.25} for i in range(9)}
    assert max(f.signals["edge_alignment"] for f in _scored(_sequence(**swaying)).values()) < 0.05
    swaying["f4"] = {"edge_gain": 0.9, "edge_offset_px": 3.0}
    moved = _scored(_sequence(**swaying))[4]
    assert moved.signals["edge_alignment"] > 0.45 and moved.reasons == ["misaligned"]


def test_bad_files_score_one_with_their_reason():
    frames = _sequence()
    frames[2] = FrameMeasures(sequence="V-01", frame=2, stamp="2.0", status="no_depth", problems=["no depth"])
    frames.append(FrameMeasures(sequence="V-01", frame=None, stamp="99.0", status="no_pose", problems=["no row"]))
    s = _scored(frames)
    assert s[2].score == 1.0 and s[2].reasons == ["no_depth"] and s[2].signals["ghpr_disagreement"] is None
    assert s[None].score == 1.0 and s[None].reasons == ["no_pose"]


def _record(frame: int, score: float, signals: dict[str, float]) -> TriageRecord:
    return TriageRecord(dataset="d", sequence="V-01", frame=frame, stamp=f"{frame}.0", score=score, signals=signals,
                        reasons=[], measures_key="k", updated_at="")  # fmt: skip


def _decided(start: int, end: int, status: str) -> FlagRecord:
    return FlagRecord(id=f"{start}-{status}", sequence="V-01", frame_start=start, frame_end=end,
                      stamp_start="", stamp_end="", t_start=0, t_end=0, reason_code="other", note="", status=status,
                      source="triage", version=2, created_by=1, created_at="", updated_at="")  # fmt: skip


def test_summary_precision_and_recall_by_signal():
    rows = [_record(0, 0.9, {"blur": 0.9}), _record(1, 0.8, {"edge_alignment": 0.5}), _record(2, 0.2, {}),
            _record(3, 0.7, {"blur": 0.7}), _record(4, 0.1, {}), _record(5, 0.95, {"blur": 0.9})]  # fmt: skip
    flags = [_decided(0, 2, "confirmed"), _decided(3, 3, "rejected"), _decided(5, 5, "rejected"),
             _decided(5, 5, "confirmed"), _decided(4, 4, "open")]  # fmt: skip
    s = summarise(rows, flags, threshold=0.5)
    assert (s.decided, s.bad, s.fine) == (5, 4, 1), "a confirmed flag outweighs a rejected one; open ones are undecided"
    assert (s.overall.flagged, s.overall.true_positives) == (4, 3)
    assert s.overall.precision == pytest.approx(3 / 4) and s.overall.recall == pytest.approx(3 / 4)
    blur = next(b for b in s.by_signal if b.signal == "blur")
    assert (blur.flagged, blur.true_positives, blur.recall) == (3, 2, 0.5)

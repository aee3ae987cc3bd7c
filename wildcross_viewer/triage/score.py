"""From measurements to one suspect score per frame (0–1, higher = more suspect), the signals behind it and
the QA store's reason codes.

Each signal turns its measurements into a suspicion 0–1 with a fixed scale, ``hill(x, half) = x⁴ / (x⁴ +
half⁴)``: 0 at nothing, 0.06 at half its *half-suspect* value, ½ there, 0.94 at twice it: steep, so that
the everyday noise of several signals does not add up to a suspect. Fixed scales in physical or
relative units (metres, degrees, shares of pixels, log ratios) make scores comparable across sequences and
runs; where a measurement depends on the view (sharpness, brightness, how much depth a frame has, how well
neighbours overlap, how far outlines sit off the image's edges) it is taken relative to the median of the
neighbouring scored frames, and the trajectory's bar stands above the sequence's own heading wander. The
score is a weighted noisy-OR, ``1 − Π(1 − wᵢ·sᵢ)``: one signal that is sure is enough, and several that half agree
add up. :data:`SIGNALS` says what each measures and which fault it catches (docs/TRIAGE.md's table).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from .measure import FrameMeasures

# Reason codes of the QA store (qa/reasons.py) the signals give.
NO_DEPTH, UNREADABLE, NO_POSE = "no_depth", "unreadable", "no_pose"
STATUS_REASON = {"no_depth": NO_DEPTH, "unreadable": UNREADABLE, "no_pose": NO_POSE, "failed": "other"}


@dataclass(frozen=True)
class SignalInfo:
    name: str
    label: str
    measures: str
    catches: str
    cheap: bool = True


SIGNALS: dict[str, SignalInfo] = {
    s.name: s
    for s in (
        SignalInfo(
            "ghpr_disagreement",
            "shipped depth vs on-demand GHPR",
            "the shipped depth against the paper's pipeline run again on the same view: pixels whose depth differs "
            "(exactly, where the pipeline reproduces the shipped depth, else within 5 % over a 3×3 window), pixels "
            "behind every nearby surface of the annotation, annotated structure missing, and the median depth ratio",
            "occlusion leaks, holes, wrong scale, misalignment (extrinsic, time offset) and pose errors",
            cheap=False,
        ),
        SignalInfo(
            "neighbour_consistency",
            "neighbouring frames' depth",
            "the depth of the better-agreeing neighbouring frame carried into this view by the two poses: the "
            "median depth ratio, and the share of pixels that differ by more than 30 % (beyond what the "
            "neighbouring frames show)",
            "wrong scale, occlusion leaks, misalignment, pose errors",
        ),
        SignalInfo(
            "edge_alignment",
            "depth edges vs image edges",
            "how much more image edge the depth's outlines meet when shifted by up to 3 px (at ≤ 640 px wide) "
            "than where they are (Levinson & Thrun's edge objective), beyond the neighbouring frames'",
            "misalignment: extrinsic rotation or translation, camera–lidar time offset",
        ),
        SignalInfo(
            "camera_lidar",
            "camera vs lidar trajectory",
            "the camera pose against the lidar trajectory (a cubic through the submap poses) carried through the "
            "extrinsic, beyond the offset its neighbours have",
            "pose errors in the camera poses",
        ),
        SignalInfo(
            "trajectory",
            "trajectory smoothness",
            "the camera pose against a quadratic through its four nearest neighbours in time, relative to how "
            "far apart they are and to how much the sequence's heading wanders off such a path",
            "pose jumps",
        ),
        SignalInfo(
            "blur",
            "blur",
            "the image's sharpness (variance of the Laplacian over the mean squared gradient, "
            "so contrast does not count) against the neighbouring frames'",
            "motion blur",
        ),
        SignalInfo(
            "exposure",
            "exposure",
            "mean brightness and clipped pixels against the neighbouring frames'",
            "over- and under-exposure",
        ),
        SignalInfo(
            "depth_coverage",
            "depth coverage",
            "how many pixels have depth, against the neighbouring frames' (and below 0.1 % at all)",
            "holes, missing depth",
        ),
    )
}


class TriageSettings(BaseModel):
    """The weights and half-suspect values of the signals (docs/TRIAGE.md). Recorded in every run."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    threshold: float = Field(0.5, ge=0, le=1, description="a frame at or above this score is a suspect")
    neighbours: int = Field(3, ge=1, description="scored frames each side that relative measures compare with")
    weights: dict[str, float] = Field(
        default_factory=lambda: {
            "ghpr_disagreement": 1.0,
            "neighbour_consistency": 0.9,
            "edge_alignment": 0.6,
            "camera_lidar": 0.9,
            "trajectory": 0.6,
            "blur": 0.95,
            "exposure": 0.95,
            "depth_coverage": 0.7,
        }
    )
    # the measurement at which each signal is half suspect
    ref_reproduced: float = Field(0.02, description="median exact disagreement at which the pipeline reproduces")
    ref_exact: float = 0.04
    ref_disagreement: float = 0.05
    ref_baseline: float = Field(2.5, description="where it does not reproduce: half-suspect ≥ this × the median")
    ref_leak: float = 0.08
    ref_hole: float = 0.1
    ref_scale: float = 0.03
    nb_scale: float = 0.035
    nb_disagreement: float = 0.15
    edge_gain: float = 0.3
    edge_support: int = Field(150, description="depth-edge pixels below which edge alignment counts for less")
    lidar_m: float = 0.5
    lidar_deg: float = 3.0
    lidar_per_turn: float = Field(0.1, description="half-suspect grows by this share of the lidar track's turn")
    path_m: float = 0.3
    path_per_step: float = 0.25
    path_deg: float = 2.0
    path_deg_per_step: float = 1.0
    path_deg_baseline: float = Field(
        2.5, description="the turn off the path is half suspect at ≥ this × the sequence's median turn off it"
    )
    blur: float = 0.3
    exposure: float = 0.15
    clipped: float = 0.05
    coverage: float = 0.4
    too_sparse: float = 0.001


class FrameScore(BaseModel):
    """One frame's triage: the pinned JSON entry, with the reasons in words besides."""

    sequence: str
    frame: int | None
    stamp: str
    score: float = Field(ge=0, le=1, description="higher is more suspect")
    signals: dict[str, float | None] = Field(description="each signal's weighted suspicion 0–1; None: not measured")
    reasons: list[str] = Field(description="QA store reason codes, the strongest first")
    summary: str = Field("", description="the firing signals in words")


def hill(x: float | None, half: float) -> float:
    """0 at x ≤ 0, ½ at ``half``, → 1: ``x⁴ / (x⁴ + half⁴)``."""
    if x is None or not math.isfinite(x) or x <= 0:
        return 0.0
    r = (x / half) ** 4
    return r / (1.0 + r)


def _median_around(values: list[float | None], k: int) -> list[float | None]:
    """Per position, the median of the values up to ``k`` positions each side (not itself); None if none."""
    out: list[float | None] = []
    for i in range(len(values)):
        nb = [v for v in values[max(0, i - k) : i] + values[i + 1 : i + k + 1] if v is not None]
        out.append(float(np.median(nb)) if nb else None)
    return out


def _less(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


@dataclass
class _Part:
    """One way a signal can be suspicious, with the reason it gives and its words."""

    suspicion: float
    reason: str
    words: str
    specific: bool = True  # names the fault (a leak, a scale); a generic part only says "it differs"


@dataclass
class _Around:
    """What a frame's measurements are compared with: its sequence's settings, medians and neighbours."""

    st: TriageSettings
    base: dict[str, list[float | None]]  # per measurement, the median of the neighbouring scored frames'
    n: int  # the frame's position in the sequence's scored frames
    reproduced: bool  # the on-demand pipeline reproduces the sequence's shipped depth
    half_tolerant: float  # where it does not: the half-suspect of the tolerant disagreement
    path_deg_floor: float  # the trajectory's turn is half suspect at no less than this

    def less(self, value: float | None, name: str) -> float | None:
        """``value`` minus the neighbours' median of ``name`` (None when either is missing)."""
        return _less(value, self.base[name][self.n])


# Each signal: its parts for one frame, or None where it cannot be measured.
def _ghpr(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.ref_exact is None:
        return None
    st = a.st
    if a.reproduced:
        words = f"{m.ref_exact:.0%} of its depth pixels differ from an on-demand GHPR annotation"
        generic = _Part(hill(m.ref_exact, st.ref_exact), "misaligned", words)
    else:
        words = f"{m.ref_disagreement:.0%} of its depth pixels match no nearby depth of an on-demand GHPR annotation"
        generic = _Part(hill(m.ref_disagreement, a.half_tolerant), "misaligned", words)
    ratio = math.exp(m.ref_log_scale or 0.0)
    scale = _Part(hill(abs(m.ref_log_scale or 0.0), st.ref_scale), "wrong_scale", f"depth ×{ratio:.3f} of GHPR's")
    leak = _Part(
        hill(m.ref_leak, st.ref_leak),
        "occlusion_leak",
        f"{m.ref_leak:.0%} of its depth pixels lie behind a nearer surface (GHPR)",
    )
    hole = _Part(
        hill(m.ref_hole, st.ref_hole),
        "missing_structure",
        f"{m.ref_hole:.0%} of what GHPR annotates has no shipped depth",
    )
    # Which fault: pixels in place (the annotation's pixels mostly have shipped depth) at another depth are a
    # scale error or a leak; shipped pixels that all agree but too few, a hole; moved pixels (leaks and
    # holes at once along every outline), misalignment.
    in_place = (m.ref_kept if m.ref_kept is not None else 0.0) >= 0.8
    agreeing = (m.ref_disagreement or 0.0) < 0.1
    candidates = ((scale, in_place), (leak, in_place), (hole, agreeing))
    named = next((p for p, ok in candidates if ok and p.suspicion >= 0.5), None)
    for p in (generic, scale, leak, hole):
        p.specific = p is named
    return [generic, scale, leak, hole]


def _neighbours(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.nb_disagreement is None:
        return None
    excess = a.less(m.nb_disagreement, "nb_disagreement") or 0.0
    ratio = math.exp(m.nb_log_scale or 0.0)
    return [
        _Part(
            hill(abs(m.nb_log_scale or 0.0), a.st.nb_scale),
            "wrong_scale",
            f"depth ×{ratio:.3f} of the neighbouring frame's",
            specific=m.nb_disagreement < a.st.nb_disagreement,
        ),  # a scale, not pixels that differ
        _Part(
            hill(excess, a.st.nb_disagreement),
            "misaligned",
            f"{m.nb_disagreement:.0%} of its pixels disagree with the neighbouring frame's depth "
            f"({excess:+.0%} on its neighbours)",
            specific=False,
        ),
    ]


def _edges(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.edge_gain is None:  # measured when there was depth and an image: no outlines to align
        return [] if m.density is not None and m.sharpness is not None else None
    support = min(1.0, (m.edge_count or 0) / a.st.edge_support)
    excess = m.edge_gain - max(0.0, a.base["edge_gain"][a.n] or 0.0)
    words = (
        f"depth edges meet {m.edge_gain:.0%} more image edge {m.edge_offset_px:.1f} px away "
        f"({excess:+.0%} on its neighbours)"
    )
    return [_Part(support * hill(excess, a.st.edge_gain), "misaligned", words)]


def _camera_lidar(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.lidar_m is None or m.lidar_deg is None:
        return None
    loose = 1.0 + a.st.lidar_per_turn * (m.lidar_turn_deg or 0.0)  # less sure where it turns between samples
    return [
        _Part(hill(m.lidar_m, a.st.lidar_m * loose), "pose_jump", f"camera {m.lidar_m:.2f} m off the lidar trajectory"),
        _Part(
            hill(m.lidar_deg, a.st.lidar_deg * loose),
            "pose_jump",
            f"camera turned {m.lidar_deg:.1f}° from the lidar trajectory",
        ),
    ]


def _trajectory(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.path_m is None or m.path_deg is None:
        return None
    half_m = a.st.path_m + a.st.path_per_step * (m.step_m or 0.0)
    half_deg = max(a.path_deg_floor, a.st.path_deg + a.st.path_deg_per_step * (m.step_deg or 0.0))
    return [
        _Part(hill(m.path_m, half_m), "pose_jump", f"pose {m.path_m:.2f} m off the path through its neighbours"),
        _Part(hill(m.path_deg, half_deg), "pose_jump", f"pose turned {m.path_deg:.1f}° from its neighbours' path"),
    ]


def _blur(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.sharpness is None:
        return None
    drop = a.less(m.sharpness, "sharpness")
    if drop is None:
        return []
    drop = -drop
    return [_Part(hill(drop, a.st.blur), "motion_blur", f"{1 - math.exp(-drop):.0%} less sharp than its neighbours")]


def _exposure(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.brightness is None:
        return None
    parts = []
    shift = a.less(m.brightness, "brightness")
    if shift is not None:
        stops = shift / math.log(2)
        words = f"{abs(stops):.1f} stops {'brighter' if stops > 0 else 'darker'} than its neighbours"
        parts.append(_Part(hill(abs(shift), a.st.exposure), "bad_exposure", words))
    for name, colour in (("clipped_high", "white"), ("clipped_low", "black")):
        more = a.less(getattr(m, name), name)
        if more is not None:
            words = f"{getattr(m, name):.0%} of its pixels clipped to {colour}"
            parts.append(_Part(hill(more, a.st.clipped), "bad_exposure", words))
    return parts


def _coverage(m: FrameMeasures, a: _Around) -> list[_Part] | None:
    if m.density is None:
        return None
    drop = _less(a.base["log_density"][a.n], math.log(m.density) if m.density else None)
    return [
        _Part(
            hill(drop, a.st.coverage),
            "missing_structure",
            f"{1 - math.exp(-(drop or 0.0)):.0%} fewer depth pixels than its neighbours",
        ),
        _Part(
            hill(a.st.too_sparse - m.density, a.st.too_sparse / 2),
            "too_sparse",
            f"only {m.density:.2%} of its pixels have depth",
        ),
    ]


PARTS = {
    "ghpr_disagreement": _ghpr,
    "neighbour_consistency": _neighbours,
    "edge_alignment": _edges,
    "camera_lidar": _camera_lidar,
    "trajectory": _trajectory,
    "blur": _blur,
    "exposure": _exposure,
    "depth_coverage": _coverage,
}
MIN_FOR_BASELINE = 5  # frames of a sequence below which its own median sets no bar
RELATIVE = ("sharpness", "brightness", "clipped_high", "clipped_low", "nb_disagreement", "edge_gain")


def score_sequence(frames: list[FrameMeasures], settings: TriageSettings | None = None) -> list[FrameScore]:
    """Score one sequence's measured frames (any order; relative measures use the neighbours in frame order)."""
    st = settings or TriageSettings()
    posed = sorted((m for m in frames if m.frame is not None), key=lambda m: m.frame or 0)
    base = {name: _median_around([getattr(m, name) for m in posed], st.neighbours) for name in RELATIVE}
    base["log_density"] = _median_around([math.log(m.density) if m.density else None for m in posed], st.neighbours)
    exact = [m.ref_exact for m in posed if m.ref_exact is not None]
    # Where the pipeline does not reproduce the shipped depth (another map, other parameters), the tolerant
    # disagreement of clean frames is not 0: the bar stands above the sequence's typical value.
    tolerant = [m.ref_disagreement for m in posed if m.ref_disagreement is not None]
    reproduced = bool(exact) and float(np.median(exact)) <= st.ref_reproduced
    half_tolerant = max(st.ref_disagreement, st.ref_baseline * float(np.median(tolerant)) if tolerant else 0.0)
    # How much a walker's heading wanders off a smooth path between frames is the rig's and the walker's (a
    # handheld camera sways; frames seconds apart see it): the bar stands above the sequence's own.
    # A handful of frames say nothing about the sequence's wander (and one jump among them would set it).
    turns = [m.path_deg for m in posed if m.path_deg is not None]
    path_deg_floor = st.path_deg_baseline * float(np.median(turns)) if len(turns) >= MIN_FOR_BASELINE else 0.0
    out = []
    for n, m in enumerate(posed):
        around = _Around(st, base, n, reproduced, half_tolerant, path_deg_floor)
        out.append(_combine(m, {name: fn(m, around) for name, fn in PARTS.items()}, st))
    out += [_combine(m, dict.fromkeys(SIGNALS), st) for m in frames if m.frame is None]
    return out


def _combine(m: FrameMeasures, parts: dict[str, list[_Part] | None], st: TriageSettings) -> FrameScore:
    signals: dict[str, float | None] = {}
    top: dict[str, _Part] = {}
    keep = 1.0
    for name in SIGNALS:
        mine = parts.get(name)
        if mine is None:
            signals[name] = None
            continue
        best = max(mine, key=lambda p: p.suspicion, default=None)
        value = st.weights.get(name, 0.0) * (best.suspicion if best else 0.0)
        signals[name] = round(value, 4)
        keep *= 1.0 - value
        if best is not None:
            # the reason: a part that names the fault when it is sure enough, else the strongest
            named = max((p for p in mine if p.specific), key=lambda p: p.suspicion, default=None)
            top[name] = named if named is not None and named.suspicion >= 0.5 else best
    score = 1.0 - keep
    ranked = sorted(top, key=lambda n: signals[n] or 0.0, reverse=True)
    firing = [n for n in ranked if (signals[n] or 0.0) >= 0.35]
    if not firing and ranked and score >= st.threshold:
        firing = ranked[:1]
    pose = max(signals.get("camera_lidar") or 0.0, signals.get("trajectory") or 0.0) >= 0.3
    reasons: list[str] = []
    for n in firing:
        code = top[n].reason
        if code == "misaligned" and n in ("ghpr_disagreement", "neighbour_consistency") and pose:
            code = "pose_jump"  # the depth disagrees because the pose does
        if code not in reasons:
            reasons.append(code)
    words = [top[n].words for n in firing[:3]]
    if not words and ranked and (signals[ranked[0]] or 0.0) >= 0.05:
        words = [f"below the bar; the most: {top[ranked[0]].words}"]
    if m.status != "ok":
        score = 1.0
        reasons.insert(0, STATUS_REASON[m.status])
        words.insert(0, "; ".join(m.problems[:2]))
    return FrameScore(
        sequence=m.sequence,
        frame=m.frame,
        stamp=m.stamp,
        score=round(score, 4),
        signals=signals,
        reasons=reasons,
        summary="; ".join(words),
    )

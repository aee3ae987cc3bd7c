"""How well the triage finds faulty frames, and how fast it is.

    .venv/bin/python bench/triage.py [--trials 8] [--per-cell 2] [--workers 2] [--seed 0]
    .venv/bin/python bench/triage.py --preset field [--seeds 1,2,3] [--trials 2] [--per-cell 3]

With ``--preset field`` the same is measured on the field preset (docs/FIELD.md) at the detection limits:
see :func:`field_main`. Otherwise, on the committed sample:

Copies of the committed sample are made under the cache folder (``$WILDCROSS_CACHE/bench/triage/``), with
faults of every kind and size (wildcross_viewer/triage/faults.py) written into chosen frames' shipped
files: depth re-projected with the camera turned, moved or at a shifted time, naive projection (leaks),
a zeroed box (holes), scaled depth, a moved or turned row of the camera poses, a blurred or badly exposed
image. Faulty frames of one sequence are at least three frames apart. Each copy is triaged as the command
does (every signal, the on-demand GHPR comparison included), and then:

- per fault kind and size: ROC AUC of the score, faulty frames against every clean frame of the copies,
  and precision at k (in each copy, k = that cell's faulty frames ranked among them and the copy's clean
  frames; averaged over copies); the same with the cheap signals only; each signal's own AUC; and how
  often the frame's reasons name the fault;
- overall precision at k, k = all faulty frames of a copy, averaged over the copies;
- the clean sample's frames at or above the threshold, and why they fire;
- speed: the cheap signals per frame at the sample's 192×144 and at 2016×1512 (the sample's frames scaled
  up, depth kept at the sample's density), with and without decoding the files; the GHPR comparison per
  frame on the sample and on the dense bench scene (1280×720, 5 cm map) when it is there; and the
  core-hours a 100 K-frame sequence takes.
"""

from __future__ import annotations

import argparse
import math
import shutil
import statistics
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import cv2
import numpy as np
from _scenes import DENSE_VOXEL, dense_root

from wildcross_viewer.annotate import AnnotationParams, annotate_frame
from wildcross_viewer.config import Settings, bundled_sample
from wildcross_viewer.dataset import io, open_dataset
from wildcross_viewer.triage import signals
from wildcross_viewer.triage.faults import FAULTS, Fault, inject
from wildcross_viewer.triage.run import triage_dataset
from wildcross_viewer.triage.score import SIGNALS, TriageSettings

EXPECTED = {  # the reason codes that name each fault
    "extrinsic_rotation": {"misaligned"},
    "extrinsic_translation": {"misaligned"},
    "time_offset": {"misaligned"},
    "occlusion_leak": {"occlusion_leak"},
    "hole": {"missing_structure"},
    "scale": {"wrong_scale"},
    "pose_translation": {"pose_jump", "misaligned"},
    "pose_rotation": {"pose_jump", "misaligned"},
    "motion_blur": {"motion_blur"},
    "overexposure": {"bad_exposure"},
    "underexposure": {"bad_exposure"},
}
CHEAP = [name for name, s in SIGNALS.items() if s.cheap]


def auroc(pos: list[float], neg: list[float]) -> float:
    """P(a faulty frame scores above a clean one), ties counting half (Mann–Whitney)."""
    from scipy.stats import rankdata

    r = rankdata(np.concatenate([pos, neg]))
    return float((r[: len(pos)].sum() - len(pos) * (len(pos) + 1) / 2) / (len(pos) * len(neg)))


def precision_at_k(pos: list[float], neg: list[float]) -> float:
    """Of the k = len(pos) highest scores, the share that are faulty (ties broken against the faulty)."""
    ranked = sorted([(s, 0) for s in pos] + [(s, 1) for s in neg], key=lambda x: (-x[0], -x[1]))
    return sum(1 for _, clean in ranked[: len(pos)] if not clean) / len(pos)


def cheap_score(signal_values: dict[str, float | None]) -> float:
    keep = 1.0
    for name in CHEAP:
        keep *= 1.0 - (signal_values.get(name) or 0.0)
    return 1.0 - keep


def choose_faults(ds, rng: np.random.Generator, per_cell: int, seed: int) -> list[Fault]:
    """``per_cell`` frames for every kind and size, at least three frames apart within a sequence."""
    taken: dict[str, set[int]] = defaultdict(set)
    names = list(ds.sequences)
    out = []
    for kind, spec in FAULTS.items():
        for magnitude in spec.magnitudes:
            for _ in range(per_cell):
                for _attempt in range(1000):
                    name = names[rng.integers(len(names))]
                    i = int(rng.integers(len(ds.sequences[name].frames)))
                    if all(abs(i - j) >= 3 for j in taken[name]):
                        break
                else:
                    raise RuntimeError("no room for another fault: lower --per-cell")
                taken[name].add(i)
                out.append(Fault(kind, magnitude, name, i, seed))
    return out


def run_trial(base: Path, trial: int, per_cell: int, seed: int, workers: int, reference: AnnotationParams):
    folder = base / f"trial-{trial}"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(bundled_sample(), folder)
    ds = open_dataset(folder)
    faults = choose_faults(ds, np.random.default_rng([seed, trial]), per_cell, seed + trial)
    t = time.perf_counter()
    for name in ds.sequences:
        inject(ds.sequences[name], [f for f in faults if f.sequence == name])
    injected = time.perf_counter() - t
    result = triage_dataset(folder, workers=workers, reference=reference, progress=False)
    return faults, result, injected


def _decode(rgb_path: Path, depth_path: Path) -> None:
    """What a frame's cheap signals read: its RGB image, its depth and a neighbour's depth."""
    io.load_rgb(rgb_path), io.load_depth(depth_path), io.load_depth(depth_path)


def speed() -> dict[str, float]:
    """Seconds per frame of the cheap signals (and of decoding) at 192×144 and at 2016×1512."""
    ds = open_dataset(bundled_sample())
    seq = ds.sequences["V-01"]
    out: dict[str, float] = {}
    for label, scale in (("192x144", 1), ("2016x1512", 2016 / 192)):
        cam = seq.camera if scale == 1 else seq.camera.scaled_to(2016, 1512)
        times: dict[str, list[float]] = defaultdict(list)
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(1, 21):
                rgb, depth, other = seq.load_rgb(i), seq.load_depth(i), seq.load_depth(i + 1)
                if scale != 1:  # bigger images, depth at the sample's density (each point a block of pixels)
                    rgb = cv2.resize(rgb, (2016, 1512), interpolation=cv2.INTER_CUBIC)
                    depth = cv2.resize(depth, (2016, 1512), interpolation=cv2.INTER_NEAREST)
                    other = cv2.resize(other, (2016, 1512), interpolation=cv2.INTER_NEAREST)
                rp, dp = Path(tmp) / "rgb.png", Path(tmp) / "depth.png"
                io.write_rgb(rp, rgb)
                io.write_depth(dp, depth)
                T_i, T_j = seq.frames[i].T_world_cam, seq.frames[i + 1].T_world_cam
                for name, fn, fargs in (
                    ("decode", _decode, (rp, dp)),
                    ("image", signals.image_stats, (rgb,)),
                    ("edge_alignment", lambda a, b, f=cam.fx: signals.edge_alignment(a, b, focal=f), (rgb, depth)),
                    ("neighbour_consistency", signals.consistency, (cam, T_i, depth, T_j, other)),
                ):
                    t = time.perf_counter()
                    fn(*fargs)
                    times[name].append(time.perf_counter() - t)
        for name, v in times.items():
            out[f"{label} {name}"] = statistics.median(v)
        out[f"{label} cheap"] = sum(out[f"{label} {n}"] for n in ("image", "edge_alignment", "neighbour_consistency"))
    t = time.perf_counter()
    idx = list(range(len(seq.frames)))
    for _ in range(3):
        signals.pose_anomalies(seq, idx)
    out["pose"] = (time.perf_counter() - t) / (3 * len(idx))
    for label in ("192x144", "2016x1512"):
        out[f"{label} cheap"] += out["pose"]
    # GHPR per frame: the sample, and the dense scene when it has been generated
    params = AnnotationParams()
    annotate_frame(seq, 0, params=params, threads=1)  # map and normals cached
    t = time.perf_counter()
    for i in range(1, 21):
        annotate_frame(seq, i, params=params, threads=1)
    out["ghpr 192x144"] = (time.perf_counter() - t) / 20
    try:
        dense = open_dataset(dense_root()).sequences["V-01"]
        dparams = AnnotationParams(voxel=DENSE_VOXEL)
        annotate_frame(dense, 0, params=dparams, threads=1)
        t = time.perf_counter()
        for i in range(1, 4):
            annotate_frame(dense, i, params=dparams, threads=1)
        out["ghpr 1280x720 dense"] = (time.perf_counter() - t) / 3
    except Exception as e:  # the dense scene takes minutes to make; say so and go on
        print(f"(no dense-scene GHPR timing: {e})", file=sys.stderr)
    return out


def dense_edges() -> None:
    """Edge alignment alone where depth is dense enough for it: the dense scene (1280×720, 5 cm map), its
    GHPR depth against the same re-projected with the camera turned 0.5° and 2°."""
    from wildcross_viewer.dataset.poses import make_transform
    from wildcross_viewer.triage.faults import random_rotation

    seq = open_dataset(dense_root()).sequences["V-01"]
    params = AnnotationParams(voxel=DENSE_VOXEL)
    rng = np.random.default_rng(0)
    gains: dict[float, list[float]] = defaultdict(list)
    for i in range(len(seq.frames)):
        rgb, T = seq.load_rgb(i), seq.frames[i].T_world_cam
        for deg in (0.0, 0.5, 2.0):
            pose = T @ make_transform(random_rotation(rng, deg), np.zeros(3)) if deg else T
            depth = annotate_frame(seq, i, params=params, T_world_cam=pose, threads=2).depth
            ea = signals.edge_alignment(rgb, depth, focal=seq.camera.fx)
            gains[deg].append(ea.gain if ea else 0.0)
    print(
        f"\nedge alignment alone on the dense scene ({len(seq.frames)} frames of 1280×720 GHPR depth): "
        f"AUROC 0.5° {auroc(gains[0.5], gains[0.0]):.2f}, 2° {auroc(gains[2.0], gains[0.0]):.2f}; "
        f"gain median clean {statistics.median(gains[0.0]):.2f}, 2° {statistics.median(gains[2.0]):.2f}"
    )


# ------------------------------------------------------------------------------------------ the field
FIELD_CELLS = (  # the detection limits: Levinson & Thrun (RSS 2013) for the extrinsic, the rest the issue's
    ("extrinsic_rotation", 0.25),
    ("extrinsic_translation", 0.1),
    ("time_offset", 0.02),
    ("scale", 0.95),
    ("scale", 1.05),
    ("hole", math.sqrt(0.15)),  # a box of 15 % of the image's area
    ("pose_translation", 0.25),
    ("motion_blur", 0.01),  # light: 1 % of the width
)


def field_root(seed: int, workers: int) -> Path:
    """The field preset for ``seed``, made and annotated by the project's pipeline once (cached)."""
    from wildcross_viewer.annotate.batch import annotate_dataset
    from wildcross_viewer.synth.writer import SampleSpec, make_sample

    root = Settings().cache / "bench" / f"field-v1-seed{seed}"
    if not (root / "done").is_file():
        if root.exists():
            shutil.rmtree(root)
        t = time.perf_counter()
        make_sample(root, SampleSpec.field_preset(seed=seed), workers=workers, progress=sys.stderr.isatty())
        made = time.perf_counter() - t
        annotate_dataset(root, params=AnnotationParams(), workers=workers, progress=sys.stderr.isatty())
        print(
            f"(field preset seed {seed}: made in {made:.0f} s, annotated in {time.perf_counter() - t - made:.0f} s "
            f"on {workers} workers)",
            file=sys.stderr,
        )
        (root / "done").write_text("")
    return root


def choose_cells(ds, rng: np.random.Generator, cells, per_cell: int, seed: int) -> list[Fault]:
    """``per_cell`` frames for each (kind, size), at least three frames apart within a sequence, none at a
    sequence's ends (one neighbour only)."""
    taken: dict[str, set[int]] = defaultdict(set)
    names = list(ds.sequences)
    out = []
    for kind, magnitude in cells:
        for _ in range(per_cell):
            for _attempt in range(1000):
                name = names[rng.integers(len(names))]
                i = int(rng.integers(2, len(ds.sequences[name].frames) - 2))
                if all(abs(i - j) >= 3 for j in taken[name]):
                    break
            else:
                raise RuntimeError("no room for another fault: lower --per-cell")
            taken[name].add(i)
            out.append(Fault(kind, magnitude, name, i, seed))
    return out


def _cell_label(kind: str, magnitude: float) -> str:
    if kind == "hole":
        return f"{magnitude**2:.0%} area"
    if kind == "time_offset":
        return f"{1000 * magnitude:g} ms"
    if kind == "extrinsic_translation":
        return f"{100 * magnitude:g} cm"
    if kind == "motion_blur":
        return f"{magnitude:.0%} width"
    unit = FAULTS[kind].unit
    return f"{magnitude:g}{unit if unit in ('°', 'm', '×') else ''}"


def _quantile(ordered: list[float], p: float) -> float:
    return ordered[int(p * (len(ordered) - 1))]


def field_main(args: argparse.Namespace) -> None:
    """The triage on the field preset (docs/FIELD.md): per seed, the false-alarm rate at the threshold on the
    clean frames and their score distribution; then ``--trials`` copies with faults at the detection limits
    (FIELD_CELLS) in ``--per-cell`` frames each: AUROC per fault against the copies' clean frames, and
    precision@k (k = the cell's faulty frames of a copy, ranked among its clean ones). Settings tuned on a
    seed are to be reported on the others."""
    st = TriageSettings()
    reference = AnnotationParams(voxel=args.reference_voxel)
    seeds = [int(x) for x in args.seeds.split(",")]
    base = Settings().cache / "bench" / "triage-field"
    base.mkdir(parents=True, exist_ok=True)
    print(
        f"field preset, seeds {seeds}; threshold {st.threshold}; settings: the defaults (the trajectory's and edge "
        "alignment's bars relative to the sequence were tuned on seed 1: report the others)"
    )
    head = f"{'seed':>4s} {'fault':22s} {'size':>9s} {'n':>3s} {'AUROC':>6s} {'P@k':>5s} {'reason':>6s}  best signals"
    rows_out: list[str] = []
    for seed in seeds:
        root = field_root(seed, args.workers)
        t = time.perf_counter()
        clean = triage_dataset(root, workers=args.workers, reference=reference, progress=False)
        scores = sorted(f.score for f in clean.frames)
        alarms = [f for f in clean.frames if f.score >= st.threshold]

        print(
            f"\nseed {seed}: {len(scores)} clean frames triaged in "
            f"{time.perf_counter() - t:.0f} s; false alarms at {st.threshold}: {len(alarms)} "
            f"({len(alarms) / len(scores):.1%}, goal ≤ 1 %); scores median {statistics.median(scores):.2f}, "
            + ", ".join(f"{k}th {_quantile(scores, k / 100):.2f}" for k in (90, 95, 99))
            + f", max {scores[-1]:.2f}"
        )
        by_reason = Counter(f.reasons[0] if f.reasons else "-" for f in alarms)
        reasons = ", ".join(f"{r} {n}" for r, n in by_reason.most_common()) or "none"
        print(f"  false alarms by their first reason: {reasons}")
        for f in sorted(alarms, key=lambda f: -f.score)[:12]:
            print(f"  {f.sequence} frame {f.frame:3d}  {f.score:.2f}  {','.join(f.reasons)}: {f.summary}")
        pos: dict[tuple[str, float], list] = defaultdict(list)
        neg: list = []
        cell_p: dict[tuple[str, float], list[float]] = defaultdict(list)
        for trial in range(args.trials):
            folder = base / f"seed{seed}-trial{trial}"
            if folder.exists():
                shutil.rmtree(folder)
            shutil.copytree(root, folder)
            ds = open_dataset(folder)
            faults = choose_cells(ds, np.random.default_rng([seed, trial]), FIELD_CELLS, args.per_cell, seed + trial)
            for name in ds.sequences:
                inject(ds.sequences[name], [f for f in faults if f.sequence == name])
            result = triage_dataset(folder, workers=args.workers, reference=reference, progress=False)
            by_key = {(f.sequence, f.frame): f for f in result.frames}
            bad = {(f.sequence, f.frame): f for f in faults}
            trial_neg = [f.score for k, f in by_key.items() if k not in bad]
            for key, f in by_key.items():
                row = (f.score, f.signals, f.reasons)
                (pos[(bad[key].kind, bad[key].magnitude)] if key in bad else neg).append(row)
            for cell in FIELD_CELLS:
                mine = [by_key[(f.sequence, f.frame)].score for f in faults if (f.kind, f.magnitude) == cell]
                cell_p[cell].append(precision_at_k(mine, trial_neg))
            shutil.rmtree(folder)
        neg_s = [r[0] for r in neg]
        fa = sum(1 for x in neg_s if x >= st.threshold) / max(1, len(neg_s))
        print(f"  faults against {len(neg)} clean frames of {args.trials} copies; false alarms there {fa:.1%}")
        print("  " + head)
        for cell in FIELD_CELLS:
            kind, magnitude = cell
            rows = pos[cell]
            s = [r[0] for r in rows]
            auc = auroc(s, neg_s)
            alone = {
                name: auroc([r[1].get(name) or 0.0 for r in rows], [r[1].get(name) or 0.0 for r in neg])
                for name in SIGNALS
            }
            best = ", ".join(f"{n} {a:.2f}" for n, a in sorted(alone.items(), key=lambda x: -x[1])[:2])
            reason = sum(1 for r in rows if EXPECTED[kind] & set(r[2])) / max(1, len(rows))
            found = sum(1 for x in s if x >= st.threshold) / max(1, len(s))
            line = (
                f"{seed:4d} {kind:22s} {_cell_label(kind, magnitude):>9s} {len(rows):3d} {auc:6.3f} "
                f"{statistics.mean(cell_p[cell]):5.2f} {reason:6.0%}  {'ok' if auc >= 0.9 else 'below 0.9'}; "
                f"at or above {st.threshold}: {found:.0%}; {best}"
            )
            print("  " + line)
            rows_out.append(line)
    print("\nall seeds\n" + head + "\n" + "\n".join(rows_out))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=("sample", "field"), default="sample", help="the committed sample, or field")
    ap.add_argument(
        "--seeds", default="1,2,3", help="--preset field: seeds (tune settings on one, report on the others)"
    )
    ap.add_argument("--trials", type=int, default=None, help="copies with faults (default 8; 2 per seed in the field)")
    ap.add_argument("--per-cell", type=int, default=None, help="faulty frames per kind and size in each copy")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument(
        "--reference-voxel",
        type=float,
        default=0.1,
        help="map voxel of the on-demand GHPR comparison; the sample's depth was made at 0.1 m, so another "
        "value measures the triage when the comparison does not reproduce the shipped depth (as on real data)",
    )
    ap.add_argument("--dense-edges", action="store_true", help="edge alignment alone on the dense scene, too")
    args = ap.parse_args()
    if args.preset == "field":
        args.trials = 2 if args.trials is None else args.trials
        args.per_cell = 3 if args.per_cell is None else args.per_cell
        field_main(args)
        return
    args.trials = 8 if args.trials is None else args.trials
    args.per_cell = 2 if args.per_cell is None else args.per_cell
    reference = AnnotationParams(voxel=args.reference_voxel)
    st = TriageSettings()
    base = Settings().cache / "bench" / "triage"
    base.mkdir(parents=True, exist_ok=True)

    t = time.perf_counter()
    clean = triage_dataset(bundled_sample(), workers=args.workers, reference=reference, progress=False)
    print(f"GHPR comparison with a {args.reference_voxel:g} m map (the shipped depth: 0.1 m)")
    clean_s = time.perf_counter() - t
    alarms = [f for f in clean.frames if f.score >= st.threshold]
    print(
        f"clean sample: {len(clean.frames)} frames triaged in {clean_s:.1f} s; {len(alarms)} at or above the "
        f"threshold {st.threshold}"
    )
    for f in sorted(alarms, key=lambda f: -f.score):
        print(f"  {f.sequence} frame {f.frame:3d}  {f.score:.2f}  {','.join(f.reasons)}: {f.summary}")
    scores = sorted(f.score for f in clean.frames)
    print(
        f"  clean scores: median {statistics.median(scores):.2f}, 95th percentile "
        f"{scores[int(0.95 * (len(scores) - 1))]:.2f}, max {scores[-1]:.2f}"
    )

    pos: dict[tuple[str, float], list] = defaultdict(list)  # cell -> [(score, cheap, signals, reasons)]
    neg: list = []
    p_at_k = []
    cell_p: dict[tuple[str, float], list[tuple[float, float]]] = defaultdict(list)  # per copy: (all, cheap)
    for trial in range(args.trials):
        faults, result, injected = run_trial(base, trial, args.per_cell, args.seed, args.workers, reference)
        by_key = {(f.sequence, f.frame): f for f in result.frames}
        bad = {(f.sequence, f.frame): f for f in faults}
        for key, f in by_key.items():
            row = (f.score, cheap_score(f.signals), f.signals, f.reasons)
            if key in bad:
                pos[(bad[key].kind, bad[key].magnitude)].append(row)
            else:
                neg.append(row)
        trial_pos = [by_key[k].score for k in bad]
        trial_neg = [f.score for k, f in by_key.items() if k not in bad]
        p_at_k.append(precision_at_k(trial_pos, trial_neg))
        trial_neg_c = [cheap_score(f.signals) for k, f in by_key.items() if k not in bad]
        for cell in {(f.kind, f.magnitude) for f in faults}:
            mine = [by_key[(f.sequence, f.frame)] for f in faults if (f.kind, f.magnitude) == cell]
            cell_p[cell].append(
                (
                    precision_at_k([f.score for f in mine], trial_neg),
                    precision_at_k([cheap_score(f.signals) for f in mine], trial_neg_c),
                )
            )
        print(
            f"trial {trial}: {len(faults)} faults injected in {injected:.1f} s, triaged in "
            f"{result.timing_s['total']:.1f} s; precision@{len(faults)} {p_at_k[-1]:.3f}",
            file=sys.stderr,
        )

    neg_s = [r[0] for r in neg]
    neg_c = [r[1] for r in neg]
    print(
        f"\nfaults against {len(neg)} clean frames of {args.trials} copies ({args.per_cell} per cell per copy); "
        "target AUROC ≥ 0.95 at the larger size, ≥ 0.85 at the smaller"
    )
    head = f"{'fault':24s} {'size':>8s} {'n':>3s} {'AUROC':>6s} {'P@k':>5s} {'cheap':>6s} {'P@k':>5s} {'reason':>6s}  target  best signals (AUROC alone)"  # noqa: E501
    print(head)
    print("-" * len(head))
    met = True
    for kind, spec in FAULTS.items():
        for magnitude in spec.magnitudes:
            rows = pos[(kind, magnitude)]
            s = [r[0] for r in rows]
            c = [r[1] for r in rows]
            auc = auroc(s, neg_s)
            larger = magnitude == spec.magnitudes[-1] or kind == "scale"  # ×0.9 and ×1.1 are one size
            target = 0.95 if larger else 0.85
            met &= auc >= target
            alone = {
                name: auroc([r[2].get(name) or 0.0 for r in rows], [r[2].get(name) or 0.0 for r in neg])
                for name in SIGNALS
            }
            best = ", ".join(f"{n} {a:.2f}" for n, a in sorted(alone.items(), key=lambda x: -x[1])[:2])
            reason = sum(1 for r in rows if EXPECTED[kind] & set(r[3])) / len(rows)
            size = f"{magnitude:g}{spec.unit if spec.unit in ('°', 'm', 's', '×') else ''}"
            print(
                f"{kind:24s} {size:>8s} {len(rows):3d} {auc:6.3f} {precision_at_k(s, neg_s):5.2f} "
                f"{auroc(c, neg_c):6.3f} {precision_at_k(c, neg_c):5.2f} {reason:6.0%}  "
                f"{'≥0.95' if larger else '≥0.85'} {'ok' if auc >= target else 'MISSED'}  {best}"
            )
    overall = statistics.mean(p_at_k)
    print(
        f"\noverall precision@k (k = faulty frames of a copy), mean over copies: {overall:.3f} (target ≥ 0.9)"
        f"{'' if overall >= 0.9 else '  MISSED'}; AUROC targets {'all met' if met else 'NOT all met'}"
    )

    if args.dense_edges:
        dense_edges()
    if args.no_speed:
        return
    sp = speed()
    print("\nseconds per frame (medians of 20 frames; one core)")
    for k, v in sp.items():
        print(f"  {k:32s} {1000 * v:8.1f} ms")
    full = sp["2016x1512 cheap"] + sp["2016x1512 decode"]
    ghpr = sp.get("ghpr 1280x720 dense", sp["ghpr 192x144"])
    print(
        f"\n100 K frames at 2016×1512: cheap signals {100_000 * full / 3600:.1f} core-hours (decoding included); "
        f"with the GHPR comparison on every frame, {100_000 * (full + ghpr) / 3600:.0f} core-hours "
        f"(GHPR at {1000 * ghpr:.0f} ms a frame{' on the dense scene' if 'ghpr 1280x720 dense' in sp else ''}), "
        f"or {100_000 * (full + ghpr / 5) / 3600:.0f} with it on every 5th frame"
    )


if __name__ == "__main__":
    main()

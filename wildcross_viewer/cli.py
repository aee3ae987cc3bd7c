"""The ``wildcross-viewer`` command."""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from . import __version__
from .config import bundled_sample


def _duration(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def cmd_info(args: argparse.Namespace) -> int:
    from .dataset import DatasetError, open_dataset
    from .dataset.summary import summarize

    root = Path(args.root) if args.root else bundled_sample()
    started = time.perf_counter()
    try:
        ds = open_dataset(root, resolution=args.resolution)
    except DatasetError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    opened = time.perf_counter() - started
    voxel = None if args.no_map else args.voxel
    summaries = [
        summarize(seq, map_voxel=voxel, deep=args.deep, progress=not args.json and sys.stderr.isatty())
        for seq in ds.sequences.values()
    ]
    problems = list(ds.problems) + [p for s in summaries for p in s.problems]
    errors = [p for p in problems if p.severity == "error"]
    if args.json:
        doc = {
            "root": str(root),
            "open_seconds": round(opened, 4),
            "sequences": [s.as_dict() for s in summaries],
        }
        doc["dataset_problems"] = [str(p) for p in ds.problems]
        print(json.dumps(doc, indent=1))
        return 1 if errors else 0

    envs = ", ".join(f"{env}: {' '.join(names)}" for env, names in ds.environments.items())
    print(f"WildCross dataset at {root}: {len(ds)} sequence(s) ({envs}); opened in {opened * 1000:.0f} ms")
    header = (
        "sequence",
        "environment",
        "frames",
        "submaps",
        "image",
        "start",
        "end",
        "duration",
        "distance",
        "map points",
    )
    rows = []
    for s in summaries:
        rows.append(
            (
                s.name,
                s.environment or "-",
                str(s.frames),
                str(s.submaps),
                f"{s.image_size[0]}×{s.image_size[1]}" if s.image_size else "-",
                f"{s.time_start:.3f}" if s.time_start is not None else "-",
                f"{s.time_end:.3f}" if s.time_end is not None else "-",
                _duration(s.duration_s),
                f"{s.distance_m:.0f} m",
                f"{s.map_points:,}" if s.map_points is not None else "-",
            )
        )
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    for r in [header, *rows]:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())
    print()
    for s in summaries:
        r = s.camera_lidar_residual_m
        residual = f"median {r[0]:.3f} m, max {r[1]:.3f} m" if r else "not comparable"
        residual = f"camera vs lidar trajectory: {residual}"
        print(f"{s.name}: {'; '.join(s.notes)}; {residual}")
    print()
    if not problems:
        print("No problems found.")
    else:
        print(f"{len(errors)} error(s), {len(problems) - len(errors)} warning(s):")
        for p in problems:
            print(f"  [{p.severity}] {p}")
    return 1 if errors else 0


def _annotation_params(args: argparse.Namespace):
    from .annotate import AnnotationParams

    return AnnotationParams(method=args.method, gamma=args.gamma, max_range=args.max_range)


def _run_annotation(root: Path, args: argparse.Namespace, sequences=None) -> int:
    from .annotate.batch import annotate_dataset

    result = annotate_dataset(
        root,
        sequences=sequences,
        every=getattr(args, "every", 1),
        params=_annotation_params(args),
        workers=args.workers,
        overwrite=getattr(args, "overwrite", False),
    )
    for name, n in result.written.items():
        print(f"{name}: annotated {n} frame(s), {result.skipped.get(name, 0)} already done")
    for f in result.failed:
        print(f"  failed: {f}", file=sys.stderr)
    print(f"annotation took {result.seconds:.1f} s")
    return 1 if result.failed else 0


def cmd_annotate(args: argparse.Namespace) -> int:
    from .dataset import DatasetError

    try:
        return _run_annotation(Path(args.root), args, args.sequence)
    except (ValueError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


def cmd_make_sample(args: argparse.Namespace) -> int:
    from .synth.writer import SampleSpec, make_sample

    base = SampleSpec.dense() if args.preset == "dense" else SampleSpec()
    overrides = {
        k: v
        for k, v in {
            "seed": args.seed,
            "width": args.width,
            "height": args.height,
            "frame_interval": args.frame_interval,
            "submap_interval": args.submap_interval,
            "submap_voxel": args.submap_voxel,
            "submap_voxel_per_m": args.submap_voxel_per_m,
            "truth_every": args.truth_every,
            "laps": args.laps,
            "short_laps": args.short_laps,
            "perimeter": args.perimeter,
            "hfov_deg": args.hfov,
            "sequences": tuple(args.sequences.split(",")) if args.sequences else None,
        }.items()
        if v is not None
    }
    spec = SampleSpec(**{**base.__dict__, **overrides})
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.force:
        print(f"error: {out} is not empty (pass --force to write into it)", file=sys.stderr)
        return 2
    summary = make_sample(out, spec, workers=args.workers, progress=True)
    for name, s in summary["sequences"].items():
        print(f"{name}: {s['frames']} frames, {s['submaps']} submaps, {s['route_m']} m in {_duration(s['duration_s'])}")
    print(f"rendered and scanned in {summary['seconds']:.1f} s; annotating depth/ and normals/ with {args.method}")
    status = _run_annotation(out, args)
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(f"wrote {out} ({size / 1e6:.1f} MB)")
    return status


def _annotation_options(p: argparse.ArgumentParser) -> None:
    from .annotate.visibility import METHODS

    p.add_argument("--method", choices=METHODS, default="ghpr", help="visibility method (default ghpr)")
    p.add_argument("--gamma", type=float, help="GHPR kernel exponent, < 0 (default: from the camera's focal length)")
    p.add_argument("--max-range", type=float, default=60.0, help="metres (default 60, the benchmark's range)")


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from .api.app import create_app
    from .api.deps import Settings, is_loopback
    from .config import default_db_url
    from .dataset import open_dataset
    from .evaluation.runs import runs_dir
    from .qa import QAStore
    from .scene.viewer import SceneServer

    root = Path(args.root) if args.root else bundled_sample()
    settings = Settings(root=root, db_url=args.db or default_db_url(), host=args.host, public_read=args.public_read,
                        cors_origins=tuple(args.cors_origin or ()),
                        runs=Path(args.runs) if args.runs else runs_dir())  # fmt: skip
    store = QAStore(settings.db_url)
    scene = None
    if not args.no_3d:
        scene = SceneServer(
            open_dataset(root),
            api_url=f"http://127.0.0.1:{args.port}",  # "flag this frame" in 3D goes through the REST API
            reasons=lambda: [r["code"] for r in store.reasons()],
            budget=args.point_budget,
        )
    app = create_app(settings, store=store, scene=scene)
    print(f"dataset:  {root} ({len(app.state.ctx.dataset)} sequences)")
    print(f"database: {store.engine.url.render_as_string(hide_password=True)}")
    if not store.annotators() and is_loopback(args.host):
        _, token = store.add_annotator("admin", "admin")
        print(f"no annotators yet: made 'admin' (role admin). Its token, shown only now: {token}")
        print("  paste it into the page's token box; more: wildcross-viewer annotators add NAME --role annotator")
    if settings.reads_need_token:
        print("not a loopback address: reads need a token too (pass --public-read to open them)")
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "") else args.host
    print(f"runs:     {settings.runs} (the failure browser at /eval)")
    print(f"open http://{shown}:{args.port}/", flush=True)
    try:
        # No size cap on websocket messages either way: a scene update can be large.
        uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level, ws_max_size=2**31 - 1)
    finally:
        if scene is not None:
            scene.stop()
    return 0


def cmd_annotators(args: argparse.Namespace) -> int:
    from .config import default_db_url
    from .qa import QAError, QAStore

    store = QAStore(args.db or default_db_url())
    if args.action == "add":
        try:
            who, token = store.add_annotator(args.name, args.role)
        except QAError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(f"added {who['name']} ({who['role']}). Token, shown only now; only its hash is stored:")
        print(token)
    else:
        for a in store.annotators():
            print(f"{a['id']:4d}  {a['name']:24s} {a['role']:10s} {'' if a['active'] else '(revoked)'}")
    return 0


def cmd_describe(args: argparse.Namespace) -> int:
    from .dataset import open_dataset
    from .evaluation.describe import describe

    ds = open_dataset(args.root)
    unknown = [n for n in args.sequence or [] if n not in ds.sequences]
    if unknown:
        print(f"error: no sequence {', '.join(unknown)} in {args.root}", file=sys.stderr)
        return 2
    counts = describe(ds, args.method, Path(args.out), sequences=args.sequence, progress=True)
    for name, n in counts.items():
        print(f"{name}: {n} {args.method} descriptors -> {Path(args.out) / (name + '.npz')}")
    return 0


def _recall_table(results: list[dict]) -> None:
    """The paper's table, plus the reverse-revisit breakdown; with several rows, a last row pools them."""
    from .evaluation.protocol import breakdown

    ns = [n for n in (1, 5, 10, 25) if str(n) in results[0]["recall"]]
    print(f"{'query':>8} {'database':>8} {'queries':>8} {'counted':>8} " + " ".join(f"{'R@' + str(n):>7}" for n in ns)
          + "  | same direction R@1 (n)   reverse R@1 (n)")  # fmt: skip

    def cell(part: dict) -> str:
        v = part["recall@1"]
        return f"{'-' if v is None else f'{v:.2f}':>7} ({part['count']})"

    def row(query: str, database: str, queries: int, counted: int, recall: dict, b: dict) -> None:
        print(
            f"{query:>8} {database:>8} {queries:>8} {counted:>8} "
            + " ".join(f"{'-':>7}" if recall[str(n)] is None else f"{recall[str(n)]:7.2f}" for n in ns)
            + f"  | {cell(b['same_direction']):>20}   {cell(b['reverse']):>15}"
        )

    for r in results:
        row(r["query"], r["database"], r["queries"], r["counted"], r["recall"], r["breakdown"])
    if len(results) > 1:
        pooled = breakdown([q for r in results for q in r["per_query"]])
        queries, counted = sum(r["queries"] for r in results), sum(r["counted"] for r in results)
        row("average", "", queries, counted, _average(results), pooled)


TRANSFORM_CHOICE = {"yes": True, "no": False, "auto": "auto", None: None}  # --camera-transform


def cmd_eval(args: argparse.Namespace) -> int:
    from .dataset import DatasetError, open_dataset
    from .evaluation import protocol
    from .evaluation.descriptors import load_descriptors, load_ranking

    try:
        ds = open_dataset(args.root)
        if args.task == "depth":
            return _eval_depth(ds, args)
        queries = list(ds.sequences) if args.query == ["all"] else args.query
        unknown = [n for n in queries if n not in ds.sequences]
        if unknown:
            raise ValueError(f"no sequence {', '.join(unknown)} in {args.root} (it has {', '.join(ds.sequences)})")
        mode = "intra" if args.intra else "inter"
        s = protocol.Settings.benchmark(
            args.task, mode, threshold=args.threshold, window=args.window, min_database=args.min_database,
            n_max=args.n_max, every=args.every, skip_first=args.skip_first, reverse_deg=args.reverse_deg,
            camera_transform=TRANSFORM_CHOICE[getattr(args, "camera_transform", None)],
        )  # fmt: skip
        q_kind = "submap" if args.task == "lpr" else "frame"
        db_kind = "frame" if args.task == "vpr" else "submap"
        q_dir, db_dir = (
            Path(d) if d else None
            for d in (args.query_descriptors or args.descriptors, args.database_descriptors or args.descriptors)
        )
        ranking = load_ranking(Path(args.ranked)) if args.ranked else None
        if ranking is None and (q_dir is None or db_dir is None):
            raise ValueError(
                "give --descriptors DIR (or --query-descriptors and --database-descriptors), or --ranked FILE"
            )
        if ranking is not None:
            ranking.check_queries({x.stamp for n in queries for x in _items(ds.sequences[n], q_kind)})

        def load(name: str, kind: str, folder: Path | None, every: int, skip: int, transform: bool):
            seq = ds.sequences[name]
            known = {x.stamp for x in _items(seq, kind)}
            desc = load_descriptors(folder / f"{name}.npz", known) if folder else None
            return protocol.entries(seq, kind, desc, every=every, skip_first=skip, camera_transform=transform)

        results = []
        for query in queries:
            if mode == "intra":
                e = load(query, q_kind, q_dir, s.every, 0, False)
                results.append(protocol.evaluate_intra(e, s, ranking))
                continue
            env = ds.sequences[query].environment
            databases = args.database or [n for n in ds.environments.get(env or query, []) if n != query]
            unknown = [d for d in databases if d not in ds.sequences]
            if unknown or not databases:
                raise ValueError(f"no database sequence {', '.join(unknown) or '(none in the environment)'}")
            q = load(query, q_kind, q_dir, s.every, s.skip_first, s.camera_transform)
            for db_name in (d for d in databases if d != query):
                db = load(db_name, db_kind, db_dir, s.every if args.task == "vpr" else 1, 0, False)
                results.append(protocol.evaluate_inter(q, db, s, ranking))
    except (DatasetError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    label = {"vpr": "VPR", "lpr": "LPR", "cmpr": "CMPR"}[args.task]
    print(f"{label} {mode}-sequence recall (%), {results[0]['method'] or 'ranked lists'}, within {s.threshold:g} m")
    _recall_table(results)
    _keep(results, args, args.name)
    if args.json:
        doc = results[0] if len(results) == 1 else {"runs": results, "average": _average(results)}
        Path(args.json).write_text(json.dumps(doc, indent=1))
    return 0


def _items(seq, kind: str) -> list:
    return seq.frames if kind == "frame" else seq.submaps


def _average(results: list[dict]) -> dict[str, float | None]:
    """Mean recall over the runs that counted any query (as the paper's "Average" rows)."""
    scored = [r for r in results if r["counted"]]
    return {
        n: (round(sum(r["recall"][n] for r in scored) / len(scored), 4) if scored else None)
        for n in results[0]["recall"]
    }


def _eval_depth(ds, args: argparse.Namespace) -> int:
    from .evaluation.depth import METRICS, evaluate_depth

    unknown = [n for n in args.sequence or [] if n not in ds.sequences]
    if unknown:
        raise ValueError(f"no sequence {', '.join(unknown)}")
    if not Path(args.predictions).is_dir():
        raise ValueError(f"{args.predictions}: no such folder of predictions")
    r = evaluate_depth(
        ds, Path(args.predictions), sequences=args.sequence, protocol=args.protocol, truth=args.truth, progress=True
    )
    print(f"depth: {r['frames']} frame(s) of {', '.join(r['sequences'])} against {r['truth']}/ "
          f"(protocol {args.protocol}; {r['missing_predictions']} without a prediction)")  # fmt: skip
    print(f"skipped: {r['skipped']}")
    if r["errors"]:
        print(f"{len(r['errors'])} file(s) could not be read, first: {r['errors'][0]}", file=sys.stderr)
    if not r["frames"]:
        hint = " (the wildcross protocol skips each sequence's first 900 frames: try --protocol all)"
        print("no frame could be scored" + (hint if r["skipped"]["first_frames"] else ""), file=sys.stderr)
        return 1
    print("  ".join(f"{m:>8}" for m in METRICS))
    print("  ".join(f"{r['overall'][m]:8.3f}" for m in METRICS))
    t = r["temporal"]
    if t["flicker_abs_rel"] is not None:
        print(f"temporal consistency: AbsRel changes by {t['flicker_abs_rel']:.3f} and the scale (log) by "
              f"{t['flicker_scale']:.3f} from frame to frame, on average")  # fmt: skip
    _keep([r], args, args.name or Path(args.predictions).name)
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=1))
    return 0


def _run_options(t: argparse.ArgumentParser) -> None:
    """What every ``eval`` task shares: where its result goes."""
    t.add_argument("--json", help="write the result here")
    t.add_argument("--name", help="a label for the stored run (default: the method, or the predictions' folder)")
    t.add_argument("--runs", help="where runs are stored (default: the per-user runs folder)")
    t.add_argument("--no-store", action="store_true", help="do not keep the run for the failure browser")
    t.set_defaults(func=cmd_eval)


def _keep(results: list[dict], args: argparse.Namespace, name: str | None) -> None:
    """Mark each result with its dataset (the failure browser shows a dataset's own runs) and store it."""
    from .evaluation.runs import runs_dir, store_run

    folder = Path(args.runs) if args.runs else runs_dir()
    for r in results:
        r["dataset"] = str(Path(args.root).resolve())
        if not args.no_store:
            r["id"] = store_run(r, folder, name)
    if not args.no_store:
        print(f"stored {len(results)} run(s) in {folder} for the failure browser (serve --runs {folder})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wildcross-viewer", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="summarise a WildCross dataset and list what is missing or malformed")
    p.add_argument("root", nargs="?", help="dataset root (default: the bundled sample)")
    p.add_argument("--deep", action="store_true", help="decode every image and submap to find broken files")
    p.add_argument("--no-map", action="store_true", help="do not build the global maps (skips 'map points')")
    p.add_argument("--voxel", type=float, default=0.1, help="global map voxel size in metres (default 0.1)")
    p.add_argument("--resolution", choices=("auto", "full", "shrunk"), default="auto", help="images/ or images_shrunk/")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("serve", help="the web viewer and QA page (REST API, 2D page)")
    p.add_argument("root", nargs="?", help="dataset root (default: the bundled sample)")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--db", help="QA database URL: sqlite:///FILE (default: per-user) or postgresql+psycopg://…")
    p.add_argument("--public-read", action="store_true", help="on a non-loopback address, allow reads without a token")
    p.add_argument("--cors-origin", action="append", help="allow this browser origin (default: CORS closed)")
    p.add_argument("--no-3d", action="store_true", help="do not start the 3D view (viser)")
    p.add_argument("--runs", help="stored evaluation runs to browse at /eval (default: the per-user runs folder)")
    p.add_argument(
        "--point-budget", type=int, default=1_000_000, help="map points a browser gets at first (default 1 M)"
    )
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("annotators", help="who may write to the QA store")
    p.add_argument("action", choices=("add", "list"))
    p.add_argument("name", nargs="?", help="the annotator's name (for add)")
    p.add_argument("--role", choices=("annotator", "reviewer", "admin"), default="annotator")
    p.add_argument("--db", help="QA database URL (default: the per-user SQLite file serve uses)")
    p.set_defaults(func=cmd_annotators)

    p = sub.add_parser("make-sample", help="write a synthetic forest in the WildCross layout")
    p.add_argument("out", help="output folder")
    p.add_argument("--seed", type=int, help="random seed (default 7, the committed sample)")
    p.add_argument(
        "--preset",
        choices=("sample", "dense"),
        default="sample",
        help="sizes: the committed sample, or dense",
    )
    p.add_argument("--width", type=int, help="image width in pixels")
    p.add_argument("--height", type=int, help="image height in pixels")
    p.add_argument("--frame-interval", type=float, help="seconds between camera frames")
    p.add_argument("--submap-interval", type=float, help="seconds between lidar submaps")
    p.add_argument("--submap-voxel", type=float, help="keep one lidar point per voxel of at most this size (0: all)")
    p.add_argument("--submap-voxel-per-m", type=float, help="voxel size per metre of range (0: one size)")
    p.add_argument("--truth-every", type=int, help="write depth_gt/normals_gt for every n-th frame")
    p.add_argument("--laps", type=float, help="laps of the loop walked by sequence 01")
    p.add_argument("--short-laps", type=float, help="laps walked by sequences 02 and 04")
    p.add_argument("--perimeter", type=float, help="metres of the loop all routes share (default 350)")
    p.add_argument("--hfov", type=float, help="horizontal field of view in degrees (default 90)")
    p.add_argument("--sequences", help="which of 01,02,03,04 to write (default: all)")
    p.add_argument("--workers", type=int, help="processes (default: one per core)")
    p.add_argument("--force", action="store_true", help="write into a non-empty folder")
    _annotation_options(p)
    p.set_defaults(func=cmd_make_sample)

    p = sub.add_parser("describe", help="descriptor files from the baselines (Scan Context, VLAD)")
    p.add_argument("root", help="dataset root")
    p.add_argument("--method", choices=("scancontext", "vlad"), required=True,
                   help="scancontext: submaps, rotation invariant; vlad: images, dense RootSIFT")  # fmt: skip
    p.add_argument("--out", required=True, help="folder for <SEQ>.npz")
    p.add_argument("--sequence", action="append", help="only this sequence (repeatable)")
    p.set_defaults(func=cmd_describe)

    p = sub.add_parser("eval", help="recall by the WildCross protocol (vpr, lpr, cmpr) or depth metrics")
    tasks = p.add_subparsers(dest="task", required=True)
    for task, what in (("vpr", "images"), ("lpr", "submaps"), ("cmpr", "image queries, submap database")):
        t = tasks.add_parser(task, help=f"place recognition: {what}")
        t.add_argument("root")
        t.add_argument("--query", action="append", required=True,
                       help="query sequence, e.g. V-01 (repeatable; 'all': every sequence)")  # fmt: skip
        t.add_argument("--database", action="append", help="database sequence (repeatable; default: the others)")
        t.add_argument("--intra", action="store_true", help="the query sequence against its own past")
        t.add_argument("--descriptors", help="folder of <SEQ>.npz for queries and database")
        t.add_argument("--query-descriptors", help="folder of the queries' <SEQ>.npz (CMPR: image descriptors)")
        t.add_argument("--database-descriptors", help="folder of the database's <SEQ>.npz (CMPR: submap descriptors)")
        t.add_argument("--ranked", help="CSV of ranked results instead of descriptors")
        t.add_argument("--threshold", type=float, help="metres (default 25; LPR 3)")
        t.add_argument("--window", type=float, help="intra-sequence time window, seconds (default 600)")
        t.add_argument("--min-database", type=int, help="intra: a query counts if its database has more (default 25)")
        t.add_argument("--n-max", type=int, help="recall@1 … @N (default 25; CMPR 5)")
        t.add_argument("--every", type=int, help="use every n-th frame (default 5 for images, as the benchmark)")
        t.add_argument("--skip-first", type=int, help="queries skip the first n frames (default 0; CMPR 900)")
        t.add_argument("--reverse-deg", type=float, help="heading difference of a reverse revisit (default 90)")
        if task == "cmpr":
            t.add_argument("--camera-transform", choices=("auto", "yes", "no"),
                           help="move camera positions by the extrinsic as the benchmark does (default auto: "
                                "where that puts them on the lidar trajectory)")  # fmt: skip
        _run_options(t)
    t = tasks.add_parser("depth", help="depth prediction metrics")
    t.add_argument("root")
    t.add_argument("--predictions", required=True, help="folder of <stamp>.npy (metres) or .png (uint16 mm)")
    t.add_argument("--sequence", action="append", help="only this sequence (repeatable; default: all)")
    t.add_argument("--protocol", choices=("wildcross", "all"), default="wildcross",
                   help="wildcross: skip the first 900 frames and frames with < 10 valid pixels")  # fmt: skip
    t.add_argument("--truth", choices=("depth", "depth_gt"), default="depth", help="what to score against")
    _run_options(t)

    p = sub.add_parser("annotate", help="write depth/ and normals/ for whole sequences (GHPR by default)")
    p.add_argument("root", help="dataset root")
    p.add_argument("--sequence", action="append", help="only this sequence (repeatable; default: all)")
    p.add_argument("--every", type=int, default=1, help="annotate every n-th frame (default: all)")
    p.add_argument("--workers", type=int, help="processes (default: one per core)")
    p.add_argument("--overwrite", action="store_true", help="redo frames that already have both files")
    _annotation_options(p)
    p.set_defaults(func=cmd_annotate)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())

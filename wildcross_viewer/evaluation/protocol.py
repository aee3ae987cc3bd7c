"""Place-recognition recall by the WildCross benchmark's own rules (its evaluation scripts, followed
line by line; see the comments marked "benchmark:").

Intra-sequence (a sequence against its own past): a query counts only from ``window`` seconds after the
sequence's first entry; its database is every entry up to and including the first one whose time is
later than ``t − window``; it counts as a revisit only if that database holds more than ``min_database``
entries and one of them lies strictly within ``threshold``. Inter-sequence (a query sequence against a
database sequence): queries with no database entry within ``threshold`` are dropped. Nearest neighbours by
L2 over the descriptors; recall@N is the share (percent) of counted queries with a correct match, one
within ``threshold`` (inclusive), among the top N.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist
from tqdm import tqdm

from ..dataset import DatasetError, Frame, Sequence
from ..dataset.poses import yaw_of
from .descriptors import Descriptors, Ranking
from .results import Breakdown, QueryRecord, RecallAt, RecallRun, RecallSettings, Retrieved


@dataclass
class Entries:
    """What is retrieved among: frames or submaps of one sequence, in time order."""

    sequence: str
    kind: Literal["frame", "submap"]
    stamps: list[str]
    index: NDArray[np.int64]  # position in the sequence's frames or submaps
    times: NDArray[np.float64]
    positions: NDArray[np.float64]  # N×3 world
    headings: NDArray[np.float64]  # radians: the optical axis for frames, the travel direction for submaps
    vectors: NDArray[np.float32] = field(default_factory=lambda: np.zeros((0, 0), np.float32))
    method: str = ""
    source: str = ""  # the descriptor file, for error messages
    camera_transformed: bool = False  # positions were moved by the extrinsic
    inputs: list[str] = field(default_factory=list)  # what the sequence was read from, for the run's record

    def __len__(self) -> int:
        return len(self.stamps)


def travel_headings(positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """The direction of travel at each point of a path (central differences; one-sided at the ends)."""
    if len(positions) < 2:
        return np.zeros(len(positions))
    d = np.gradient(positions[:, :2], axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def entries(
    seq: Sequence,
    kind: Literal["frame", "submap"],
    descriptors: Descriptors | None,
    *,
    every: int = 1,
    skip_first: int = 0,
    camera_transform: bool | Literal["auto"] = False,
    inputs: list[str] | None = None,
) -> Entries:
    """The sequence's frames (or submaps) the protocol uses, with their descriptors; ``inputs`` says what
    the sequence was read from (kept in the run)."""
    transformed = False
    if kind == "frame":
        items = seq.frames[skip_first::every]
        T = np.array([f.T_world_cam for f in items]).reshape(-1, 4, 4)
        positions = T[:, :3, 3].copy()
        headings = yaw_of(T, axis=2)
        if camera_transform and seq.camera is not None:
            # benchmark (cross_modal dataloader_utils): coords = R_base_cam⁻¹ · coords + t_base_cam
            R, t = seq.camera.T_base_cam[:3, :3], seq.camera.T_base_cam[:3, 3]
            moved = positions @ R + t
            if camera_transform != "auto" or _nearer_the_lidar(seq, items, moved, positions):
                positions, transformed = moved, True
    else:
        items = seq.submaps[skip_first::every]
        T = np.array([s.T_world_submap for s in items]).reshape(-1, 4, 4)
        positions = T[:, :3, 3].copy()
        headings = travel_headings(positions)
    stamps = [x.stamp for x in items]
    if not stamps:
        available = len(seq.frames if kind == "frame" else seq.submaps)
        hint = f": it has {available}; try --skip-first 0" if skip_first else ""
        raise ValueError(
            f"{seq.name} has no {kind}s to evaluate after skipping its first {skip_first} and taking every "
            f"{every}{hint}"
        )
    vectors = np.zeros((len(stamps), 0), np.float32)
    method = source = ""
    if descriptors is not None:
        vectors = descriptors.vectors[descriptors.rows_for(stamps, f"{seq.name} {kind}s")]
        method, source = descriptors.method, str(descriptors.path)
    return Entries(
        seq.name,
        kind,
        stamps,
        np.array([x.index for x in items], dtype=np.int64),
        np.array([x.t for x in items], dtype=np.float64),
        positions,
        headings,
        vectors,
        method,
        source,
        transformed,
        list(inputs or []),
    )


def _nearer_the_lidar(
    seq: Sequence, frames: list[Frame], moved: NDArray[np.float64], as_is: NDArray[np.float64]
) -> bool:
    """Whether moving the camera positions by the extrinsic brings them nearer the lidar trajectory
    (median distance to the submap nearest in time); with no submaps, the benchmark's choice: yes."""
    if not seq.submaps or not frames:
        return True
    lidar = np.array([seq.submaps[seq.nearest_submap(f.t)].T_world_submap[:3, 3] for f in frames])
    return float(np.median(np.linalg.norm(moved - lidar, axis=1))) < float(
        np.median(np.linalg.norm(as_is - lidar, axis=1))
    )


def _angle_deg(a: NDArray[np.float64] | float, b: NDArray[np.float64] | float) -> NDArray[np.float64]:
    return np.abs(np.degrees((np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi))


def _coords(e: Entries, s: RecallSettings) -> NDArray[np.float64]:
    return e.positions[:, :2] if s.planar else e.positions


def _check_dims(q: Entries, db: Entries) -> None:
    if q.vectors.shape[1] != db.vectors.shape[1]:
        raise ValueError(
            f"descriptor sizes differ: {q.source or q.sequence} holds {q.vectors.shape[1]}-D vectors, "
            f"{db.source or db.sequence} {db.vectors.shape[1]}-D (from its first entry, {db.stamps[0]}, on)"
        )


def _ranked(ranking: Ranking, q_stamp: str, db: Entries, allowed: int | None) -> tuple[list[int], list[float]]:
    """A ranked list's entries for one query, as database positions (``allowed``: only the first so many)."""
    where = {(db.sequence, s): k for k, s in enumerate(db.stamps)}
    out, dists = [], []
    for seq, stamp, dist in ranking.lists.get(q_stamp, []):
        k = where.get((seq, stamp))
        if k is None:
            if seq == db.sequence:
                raise DatasetError(ranking.path, f"query {q_stamp}: database stamp {stamp} is not in {db.sequence}")
            continue  # another database sequence's entry
        if allowed is None or k < allowed:
            out.append(k)
            dists.append(dist)
    return out, dists


def _padded(rows: list[tuple[list[int], list[float]]], width: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Ranked lists of any length as two n × width arrays; -1 marks no entry."""
    order = np.full((len(rows), width), -1, dtype=np.int64)
    dists = np.full((len(rows), width), np.inf)
    for r, (o, d) in enumerate(rows):
        order[r, : len(o[:width])] = o[:width]
        dists[r, : len(d[:width])] = d[:width]
    return order, dists


def topk_stable(d: NDArray[np.float64], k: int) -> NDArray[np.int64]:
    """Positions of the k smallest values, smallest first, equal values in index order (as a stable
    sort would give) without sorting everything."""
    if len(d) <= k:
        return np.argsort(d, kind="stable")
    kth = d[np.argpartition(d, k - 1)[:k]].max()
    cand = np.flatnonzero(d <= kth)
    return cand[np.lexsort((cand, d[cand]))][:k]


SEARCH_CHUNK = 8192  # queries per faiss call: faster than one call for all (measured: bench/eval_scale.py)


def _nearest_neighbours(
    queries: NDArray[np.float32], base: NDArray[np.float32], k: int, progress: bool = False
) -> tuple[NDArray[np.float32], NDArray[np.int64]]:
    """Exact L2 top-k with faiss, as the benchmark; equal distances keep the earlier entry first."""
    import faiss

    index = faiss.IndexFlatL2(base.shape[1])
    index.add(np.ascontiguousarray(base))
    k = min(k, base.shape[0])
    d2 = np.empty((len(queries), k), dtype=np.float32)
    idx = np.empty((len(queries), k), dtype=np.int64)
    chunks = range(0, len(queries), SEARCH_CHUNK)
    for c in tqdm(chunks, desc="nearest neighbours", unit="chunk", disable=not progress or len(chunks) < 4):
        d2[c : c + SEARCH_CHUNK], idx[c : c + SEARCH_CHUNK] = index.search(
            np.ascontiguousarray(queries[c : c + SEARCH_CHUNK]), k
        )
    order = np.lexsort((idx, d2), axis=-1)
    d2, idx = np.take_along_axis(d2, order, -1), np.take_along_axis(idx, order, -1)
    return np.sqrt(np.maximum(d2, 0.0)), idx


def evaluate_inter(
    q: Entries, db: Entries, s: RecallSettings, ranking: Ranking | None = None, *, progress: bool = False
) -> RecallRun:
    """Query sequence against database sequence (benchmark: eval_inter_sequence.py)."""
    if ranking is None:
        _check_dims(q, db)
    qc, dc = _coords(q, s), _coords(db, s)
    nearest_d, nearest_k = cKDTree(dc).query(qc, k=1)
    ks = np.flatnonzero(nearest_d <= s.threshold)  # benchmark: positives are `row <= pos_thresh`; none: dropped
    started = time.perf_counter()
    if ranking is None:
        dists, order = _nearest_neighbours(q.vectors[ks], db.vectors, s.n_max, progress)
    else:
        order, dists = _padded([_ranked(ranking, q.stamps[k], db, None) for k in ks], s.n_max)
    searched = time.perf_counter()
    per_query, first = _records(q, ks, db, order, dists, nearest_k[ks], s)
    result = _result(s, q, db, len(q), per_query, first, len(ks))
    result.timing_s = {"search": round(searched - started, 3), "records": round(time.perf_counter() - searched, 3)}
    return result


def evaluate_intra(e: Entries, s: RecallSettings, ranking: Ranking | None = None, *, chunk: int = 256) -> RecallRun:
    """A sequence against its own past (benchmark: eval_intra_sequence.py, intra-sequence-wildcross.py)."""
    coords = _coords(e, s)
    t = e.times
    t0 = t[0]  # benchmark: time_start = timestamps[0]
    # benchmark: `if (q_timestamp - time_start - time_thresh) < 0: continue`
    queries = np.flatnonzero(~((t - t0 - s.window) < 0))
    # benchmark: tt = first index with timestamp > t_q − window; the database is [:tt + 1]. Only when no
    # entry lies within the window before the query (a gap in the recording) is tt the query itself; we
    # leave the query out of its own database there rather than count it as finding itself.
    tt = np.searchsorted(t, t[queries] - s.window, side="right")
    size = np.minimum(tt + 1, queries)
    per_query: list[QueryRecord] = []
    firsts = []
    for c0 in range(0, len(queries), chunk):
        qs, sizes = queries[c0 : c0 + chunk], size[c0 : c0 + chunk]
        reach = int(sizes.max())
        in_db = np.arange(reach)[None, :] < sizes[:, None]
        world_db = np.where(in_db, cdist(coords[qs], coords[:reach]), np.inf)
        # benchmark: revisit if any(dist < pos_thresh) and len(database) > 25
        revisit = np.flatnonzero((world_db < s.threshold).any(axis=1) & (sizes > s.min_database))
        if not revisit.size:
            continue
        if ranking is None:
            v, base = e.vectors[qs[revisit]], e.vectors[:reach]
            sq = (v**2).sum(1)[:, None] - 2 * v @ base.T + (base**2).sum(1)[None, :]
            feat = np.where(in_db[revisit], np.sqrt(np.maximum(sq, 0.0)), np.inf)
            # benchmark: torch.topk(…, 25, largest=False); equal distances: the earlier entry first
            tops = [topk_stable(f, s.n_max)[: int(n)] for f, n in zip(feat, sizes[revisit], strict=True)]
            rows = [(o.tolist(), f[o].tolist()) for o, f in zip(tops, feat, strict=True)]
        else:
            rows = [_ranked(ranking, e.stamps[k], e, int(n)) for k, n in zip(qs[revisit], sizes[revisit], strict=True)]
        order, dists = _padded(rows, s.n_max)
        records, first = _records(e, qs[revisit], e, order, dists, np.argmin(world_db[revisit], axis=1), s)
        per_query += records
        firsts.append(first)
    first = np.concatenate(firsts) if firsts else np.zeros(0, dtype=np.int64)
    return _result(s, e, e, len(queries), per_query, first, len(per_query))


def _records(
    q: Entries,
    ks: NDArray[np.int64],
    db: Entries,
    order: NDArray[np.int64],
    dists: NDArray[np.floating],
    nearest: NDArray[np.int64],
    s: RecallSettings,
) -> tuple[list[QueryRecord], NDArray[np.int64]]:
    """Each counted query's record for the failure browser, and the rank of its first correct match (0:
    none) — the benchmark's hit: a retrieved entry within the threshold (inclusive) among the top n."""
    present = order >= 0
    at = np.where(present, order, 0)
    qc, dc = _coords(q, s)[ks], _coords(db, s)
    metric = np.linalg.norm(dc[at] - qc[:, None, :], axis=-1)  # benchmark: `dist_seen_world[pidx] <= pos_thresh`
    correct = present & (metric <= s.threshold)
    first = np.where(correct.any(axis=1), correct.argmax(axis=1) + 1, 0)
    keep = min(s.keep, order.shape[1])
    heading = _angle_deg(q.headings[ks][:, None], db.headings[at[:, :keep]]).round(1).tolist()
    to_nearest = np.linalg.norm(qc - dc[nearest], axis=-1).round(3).tolist()
    nearest_heading = _angle_deg(q.headings[ks], db.headings[nearest]).round(1)
    gap = (q.times[ks][:, None] - db.times[at[:, :keep]]).round(2).tolist()
    metric_l, dists_l = metric[:, :keep].round(3).tolist(), np.asarray(dists)[:, :keep].round(5).tolist()
    correct_l, present_l, at_l, first_l = correct.tolist(), present.tolist(), at.tolist(), first.tolist()
    stamps, index = db.stamps, db.index.tolist()
    nearest_l = nearest.tolist()
    records = []
    for r, k in enumerate(ks.tolist()):
        retrieved = [
            Retrieved(
                c + 1,
                db.sequence,
                stamps[at_l[r][c]],
                index[at_l[r][c]],
                metric_l[r][c],
                dists_l[r][c],
                gap[r][c],
                heading[r][c],
                correct_l[r][c],
            )
            for c in range(keep)
            if present_l[r][c]
        ]
        records.append(
            QueryRecord(
                q.sequence,
                q.stamps[k],
                int(q.index[k]),
                float(q.times[k]),
                to_nearest[r],
                float(nearest_heading[r]),
                bool(nearest_heading[r] > s.reverse_deg),
                first_l[r] or None,
                retrieved,
                stamps[nearest_l[r]],
                index[nearest_l[r]],
            )
        )
    return records, first


def _recall(hits: NDArray[np.integer], counted: int) -> dict[str, float | None]:
    """Percent; None when no query counted (there is nothing to be right about)."""
    return {str(n + 1): (round(float(h / counted * 100.0), 4) if counted else None) for n, h in enumerate(hits)}


def breakdown(per_query: list[QueryRecord]) -> Breakdown:
    """Recall@1 and @5 and counts of same-direction and reverse revisits."""

    def part(reverse: bool) -> RecallAt:
        ranks = [q.first_correct_rank for q in per_query if q.reverse is reverse]

        def at(n: int) -> float | None:
            return round(100.0 * sum(r is not None and r <= n for r in ranks) / len(ranks), 2) if ranks else None

        return RecallAt(count=len(ranks), recall_at_1=at(1), recall_at_5=at(5))

    return Breakdown(same_direction=part(False), reverse=part(True))


def _result(
    s: RecallSettings,
    q: Entries,
    db: Entries,
    queries: int,
    per_query: list[QueryRecord],
    first: NDArray[np.int64],
    counted: int,
) -> RecallRun:
    first = np.asarray(first, dtype=np.int64)
    hits = np.cumsum(np.bincount(first[first > 0] - 1, minlength=s.n_max)[: s.n_max])
    return RecallRun.model_construct(  # built here from checked parts: no validation of 100 K records
        task=s.task,
        mode=s.mode,
        query=q.sequence,
        database=db.sequence,
        method=q.method or db.method,
        camera_transform_applied=q.camera_transformed if s.task == "cmpr" else None,
        recall=_recall(hits, counted),
        queries=int(queries),
        counted=int(counted),
        breakdown=breakdown(per_query),
        settings=s,
        inputs={q.sequence: q.inputs, db.sequence: db.inputs},
        timing_s=None,
        per_query=per_query,
        id=None,
        created=None,
        name=None,
        dataset=None,
    )

"""Throughput and latency of the served API with 8 concurrent clients on loopback.

    .venv/bin/python bench/api_load.py [--clients 8] [--requests 300] [--seconds 20] [--db URL]

Starts ``wildcross-viewer serve`` on the bundled sample (a real uvicorn process; SQLite by default) and
measures, bounded in count and time:
  - cached frame images: depth in the dataset's palette, each frame asked for once before (the server's
    cache holds the encoded PNG; no If-None-Match, so every reply carries the image);
  - the same images asked for the first time (decode, colour, encode);
  - flag writes: POSTs of new flags, each acknowledged only once committed (and synced) with its audit row.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests' server helper
from tests.utils.server import Server
from wildcross_viewer.config import bundled_sample
from wildcross_viewer.qa import QAStore


def load(url: str, clients: int, per_client: int, seconds: float, request) -> tuple[list[float], int, float]:
    """Run ``request(client, k, n)`` from ``clients`` threads; returns latencies, failures, wall time."""
    latencies: list[float] = []
    failures = 0
    lock = threading.Lock()
    deadline = time.monotonic() + seconds

    def run(k: int) -> None:
        nonlocal failures
        with httpx.Client(base_url=url, timeout=30) as client:
            for n in range(per_client):
                if time.monotonic() > deadline:
                    return
                t = time.perf_counter()
                ok = request(client, k, n)
                dt = time.perf_counter() - t
                with lock:
                    if ok:
                        latencies.append(dt)
                    else:
                        failures += 1

    threads = [threading.Thread(target=run, args=(k,)) for k in range(clients)]
    started = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return latencies, failures, time.perf_counter() - started


def report(label: str, latencies: list[float], failures: int, wall: float) -> None:
    if not latencies:
        print(f"{label}: no successful requests ({failures} failed)")
        return
    q = statistics.quantiles(latencies, n=100)
    print(
        f"{label}: {len(latencies)} ok, {failures} failed in {wall:.1f} s = {len(latencies) / wall:.0f}/s; "
        f"p50 {q[49] * 1000:.1f} ms, p95 {q[94] * 1000:.1f} ms, max {max(latencies) * 1000:.1f} ms"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=8)
    ap.add_argument("--requests", type=int, default=300, help="per client and kind")
    ap.add_argument("--seconds", type=float, default=20.0, help="at most, per kind")
    ap.add_argument("--db", help="QA database URL (default: a fresh SQLite file)")
    args = ap.parse_args()
    db = args.db or f"sqlite:///{Path(tempfile.mkdtemp()) / 'qa.sqlite3'}"
    store = QAStore(db)
    _, token = store.add_annotator(f"load-{uuid.uuid4().hex[:6]}", "annotator")
    store.close()
    root = bundled_sample()
    frames = 107  # V-01
    with Server(root, db) as server:
        print(f"server {server.url}, {args.clients} clients, database {db.split('://')[0]}")

        def first_time(client, k, n):
            i = (k * args.requests + n) % frames
            return client.get(f"/api/sequences/V-01/frames/{i}/depth?style=color&c={k}-{n}").status_code == 200

        report("frame image, first time  ", *load(server.url, args.clients, 12, args.seconds, first_time))

        for i in range(frames):  # warm: every frame once
            httpx.get(f"{server.url}/api/sequences/V-01/frames/{i}/depth?style=color", timeout=30)

        def cached(client, k, n):
            i = (k * 7 + n) % frames
            r = client.get(f"/api/sequences/V-01/frames/{i}/depth?style=color")
            return r.status_code == 200 and len(r.content) > 1000

        report("frame image, cached      ", *load(server.url, args.clients, args.requests, args.seconds, cached))

        headers = {"Authorization": f"Bearer {token}"}

        # Each write a frame and reason of its own: a second open flag with one reason is refused (409),
        # so the writes spread over every sequence's frames and stop before they run out.
        reasons = [r["code"] for r in httpx.get(f"{server.url}/api/reasons", timeout=30).json()]
        sequences = httpx.get(f"{server.url}/api/sequences", timeout=30).json()
        targets = [(s["name"], i, r) for r in reasons for s in sequences for i in range(s["frames"])]
        per_client = min(args.requests, len(targets) // args.clients)
        numbers = itertools.count()

        def write(client, k, n):
            sequence, frame, reason = targets[next(numbers)]
            body = {"id": str(uuid.uuid4()), "sequence": sequence, "frame_start": frame, "reason": reason}
            return client.post("/api/flags", json=body, headers=headers).status_code == 201

        report("flag write (acknowledged)", *load(server.url, args.clients, per_client, args.seconds, write))


if __name__ == "__main__":
    main()

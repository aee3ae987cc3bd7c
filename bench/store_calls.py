"""What the QA store's hot calls cost, per call, on SQLite and PostgreSQL: the calls every step of an
annotator's page makes (a token's lookup, the frame's flags, "looked, fine" in a job, a flag, a job's
frames).

    .venv/bin/python bench/store_calls.py [--db sqlite|URL] [--calls 400]

Prints per call the CPU milliseconds this process spent (what a server thread holds the interpreter
for) and the wall milliseconds (round trips to the database included), one thread, nothing else asked
of the store meanwhile. PostgreSQL: a fresh schema, dropped afterwards.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from _stores import fresh_store_url

from wildcross_viewer.qa import FlagInput, QAStore


def flag_on(frame: int) -> FlagInput:
    stamp, t = f"{1000 + frame}.000000000", 1000.0 + frame
    return FlagInput(str(uuid.uuid4()), "V-01", frame, frame, stamp, stamp, t, t, "other")


def measure(name: str, call: Callable[[int], object], calls: int) -> None:
    for k in range(calls, calls + 20):  # warm: connections made, statements compiled (each k once)
        call(k)
    cpu, wall = [], []
    for k in range(calls):
        c, w = time.process_time(), time.perf_counter()
        call(k)
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    # process_time ticks coarsely on some kernels: the mean over many calls, not a per-call median
    print(f"{name:<22} CPU {1000 * statistics.fmean(cpu):6.3f} ms   wall p50 {1000 * statistics.median(wall):6.3f} ms")


def run(url: str, calls: int) -> None:
    store = QAStore(url)
    try:
        token = store.add_annotator("a", "annotator")[1]
        lead = store.authenticate(store.add_annotator("lead", "reviewer")[1])
        who = store.authenticate(token)
        assert lead is not None and who is not None
        frames = [("V-01", k, f"{1000 + k}.000000000") for k in range(calls + 40)]
        job = store.create_job(lead, name="bench", kind="range", spec={}, frames=frames, assignees=["a"], lease_s=3600)
        for k in range(30):
            store.create_flag(who, flag_on(k))
        print(f"\n== {store.engine.url.render_as_string(hide_password=True)}, {calls} calls each")
        measure("authenticate", lambda k: store.authenticate(token), calls)
        measure("flags of a frame", lambda k: store.list_flags(sequence="V-01", frame=k % 30, limit=50), calls)
        measure("looked, fine", lambda k: store.mark_job_frame(who, job.id, "V-01", k + 20), calls)
        measure("job frames (40)", lambda k: store.job_frames(who, job.id, limit=40), calls)
        measure("create flag", lambda k: store.create_flag(who, flag_on(1000 + k)), calls)
    finally:
        store.close()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--db", default="sqlite", help="sqlite (a fresh file) or a postgresql+psycopg:// URL")
    ap.add_argument("--calls", type=int, default=400)
    args = ap.parse_args()
    with fresh_store_url(args.db) as url:
        run(url, args.calls)


if __name__ == "__main__":
    main()

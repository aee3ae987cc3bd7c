"""A team on one server: 50 annotators, each working a leased job, for a minute.

    .venv/bin/python bench/team_load.py [--db sqlite|URL] [--annotators 50] [--seconds 60] [--workload day|flat|both]
        [--lockstep] [--seed 0]

Starts ``wildcross-viewer serve`` on the bundled sample (a real uvicorn process, no 3D view) with the QA store
on a fresh SQLite file (``--db sqlite``, the default) or on PostgreSQL (``--db postgresql+psycopg://…``:
a fresh schema, dropped afterwards). A reviewer cuts one job per annotator (a range of a sequence's frames)
and assigns it. Each annotator then works their job as the page does:

- every frame shown: the four file panels (RGB, depth colour, overlay, normals: the page's images, not the
  on-demand annotation, which is bounded work of its own), the flags on that frame, and ``looked, fine``
  for the frame (``POST /api/jobs/{id}/fine``, which also renews the lease);
- every 10 s a flag on the frame instead (``POST /api/flags``);
- at the start, the job's frames and the sequence's frame list.

Workload ``day``: each annotator steps one frame a second (a person looking), the 50 opening their pages at
moments spread over the first second (seeded, ``--seed``), as people do: no two press a key in the same
millisecond for a minute. ``--lockstep`` starts them all at once, so that every second the 50 step within a
few milliseconds of each other (a burst of 250 requests, then nothing): the worst case, not a team's day.
Workload ``flat``: the same with no pause between requests (how much the server takes). A monitor asks
``/api/health`` twice a second.
Prints per request kind the count, p50 and p95 (ms), errors, requests/s, health p95, and checks that every
acknowledged flag and mark is in the store afterwards (0 lost).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import gc
import json
import os
import random
import statistics
import sys
import time
import uuid
from collections import defaultdict
from pathlib import Path

import sqlalchemy as sa

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests' server helper
from _stores import fresh_store_url

from tests.utils.server import Server
from wildcross_viewer.config import bundled_sample
from wildcross_viewer.dataset import open_dataset
from wildcross_viewer.qa import QAStore

try:
    from uvloop import run  # the server's event loop too: cheaper than asyncio's own
except ImportError:
    from asyncio import run

PANELS = ("rgb", "depth?style=color", "depth?style=overlay", "normals?style=color")
FLAG_EVERY_S = 10.0
TIMEOUT_S = 60.0
GOAL_S = 0.150  # every request kind's p95 a day


class NoAnswer(Exception):
    """The connection failed or closed before a whole answer came, or the answer took over TIMEOUT_S."""


class Answer:
    def __init__(self, status_code: int, content: bytes):
        self.status_code, self.content = status_code, content


class Client:
    """One person's browser: HTTP/1.1 with keep-alive on a few connections of its own, one request on each
    at a time. Written for this benchmark instead of httpx, which spent about as much CPU per request as
    the server took to answer it, on the same two cores."""

    def __init__(self, url: str, headers: dict[str, str] | None = None):
        host, port = url.removeprefix("http://").rsplit(":", 1)
        self.host, self.port = host, int(port)
        fields = {"Host": f"{host}:{port}", **(headers or {})}
        self.head = "".join(f"{k}: {v}\r\n" for k, v in fields.items())
        self.idle: list[tuple[asyncio.StreamReader, asyncio.StreamWriter]] = []

    async def get(self, path: str) -> Answer:
        return await self.request("GET", path)

    async def post(self, path: str, body: object) -> Answer:
        return await self.request("POST", path, json.dumps(body).encode())

    async def request(self, method: str, path: str, body: bytes | None = None) -> Answer:
        try:
            return await asyncio.wait_for(self._request(method, path, body), TIMEOUT_S)
        except (OSError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError) as e:
            raise NoAnswer(f"{method} {path}: {e!r}") from e

    async def _request(self, method: str, path: str, body: bytes | None) -> Answer:
        extra = "" if body is None else f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
        message = f"{method} {path} HTTP/1.1\r\n{self.head}{extra}\r\n".encode() + (body or b"")
        while self.idle:  # a kept connection the server may have closed meanwhile: then try the next
            reader, writer = self.idle.pop()
            writer.write(message)
            try:
                head = await reader.readuntil(b"\r\n\r\n")
            except (OSError, asyncio.IncompleteReadError):
                writer.close()
                continue  # nothing was answered on it: the request was never taken
            return await self._answer(reader, writer, head)
        reader, writer = await asyncio.open_connection(self.host, self.port)
        writer.write(message)
        return await self._answer(reader, writer, await reader.readuntil(b"\r\n\r\n"))

    async def _answer(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, head: bytes) -> Answer:
        lines = head.decode("latin-1").split("\r\n")
        status = int(lines[0].split(" ", 2)[1])
        fields = {k.strip().lower(): v.strip() for k, _, v in (line.partition(":") for line in lines[1:] if line)}
        if "content-length" in fields:
            content = await reader.readexactly(int(fields["content-length"]))
        elif fields.get("transfer-encoding") == "chunked":
            parts = []
            while size := int((await reader.readuntil(b"\r\n")).split(b";")[0], 16):
                parts.append(await reader.readexactly(size))
                await reader.readexactly(2)
            await reader.readuntil(b"\r\n")
            content = b"".join(parts)
        else:
            content = b"" if status in (204, 304) else await reader.read()
        if fields.get("connection", "").lower() == "close" or reader.at_eof():
            writer.close()
        else:
            self.idle.append((reader, writer))
        return Answer(status, content)

    async def close(self) -> None:
        for _, writer in self.idle:
            writer.close()
        self.idle.clear()


class Tally:
    def __init__(self) -> None:
        self.times: dict[str, list[float]] = defaultdict(list)
        self.errors: dict[str, int] = defaultdict(int)
        self.statuses: dict[str, dict[int, int]] = defaultdict(lambda: defaultdict(int))  # errors by status
        self.flags: list[str] = []  # acknowledged
        self.marks: set[tuple[int, str, int]] = set()
        self.t0 = time.perf_counter()
        self.slow_by_second: dict[int, int] = defaultdict(int)  # answers over the goal, by the second they were asked

    async def timed(self, kind: str, call) -> Answer | None:
        t = time.perf_counter()
        try:
            r = await call
        except NoAnswer:
            self.errors[kind] += 1
            self.statuses[kind][0] += 1  # no answer
            return None
        took = time.perf_counter() - t
        self.times[kind].append(took)
        if took > GOAL_S and kind != "health":  # health's own goal is 50 ms
            self.slow_by_second[int(t - self.t0)] += 1
        if r.status_code >= 400 and not (kind == "flag" and r.status_code == 409):  # 409: a duplicate, refused
            self.errors[kind] += 1
            self.statuses[kind][r.status_code] += 1
        return r


async def annotator(url: str, token: str, job: dict, frames: list[dict], tally: Tally, until: float, pause: float,
                    opens_at: float, flag_phase: float) -> None:  # fmt: skip
    c = Client(url, {"Authorization": f"Bearer {token}"})
    try:
        await asyncio.sleep(opens_at)  # when this person opens the page, after the first of them
        await work(c, job, frames, tally, until, pause, flag_phase)
    finally:
        await c.close()


async def work(c: Client, job: dict, frames: list[dict], tally: Tally, until: float, pause: float, flag_phase: float):
    seq = frames[0]["sequence"]
    await tally.timed("list frames", c.get(f"/api/sequences/{seq}/frames?offset=0&limit=10000"))
    await tally.timed("job frames", c.get(f"/api/jobs/{job['id']}/frames?limit=10000"))
    k, next_flag = 0, time.monotonic() + FLAG_EVERY_S * flag_phase
    while time.monotonic() < until:
        f = frames[k % len(frames)]
        base = f"/api/sequences/{f['sequence']}/frames/{f['frame']}"
        step = time.monotonic()
        on_frame = f"/api/flags?sequence={f['sequence']}&frame={f['frame']}&limit=50"
        await asyncio.gather(*(tally.timed("panel", c.get(f"{base}/{p}")) for p in PANELS),
                             tally.timed("frame flags", c.get(on_frame)))  # fmt: skip
        if time.monotonic() >= next_flag:
            next_flag += FLAG_EVERY_S
            fid = str(uuid.uuid4())
            body = {"id": fid, "sequence": f["sequence"], "frame_start": f["frame"], "reason": "other"}
            r = await tally.timed("flag", c.post("/api/flags", body))
            if r is not None and r.status_code == 201:
                tally.flags.append(fid)
        else:
            body = {"sequence": f["sequence"], "frame": f["frame"]}
            r = await tally.timed("fine", c.post(f"/api/jobs/{job['id']}/fine", body))
            if r is not None and r.status_code == 200:
                tally.marks.add((job["id"], f["sequence"], f["frame"]))
        k += 1
        if pause:
            await asyncio.sleep(max(0.0, pause - (time.monotonic() - step)))


async def monitor(url: str, tally: Tally, until: float) -> None:
    c = Client(url)
    try:
        while time.monotonic() < until:
            await tally.timed("health", c.get("/api/health"))
            await asyncio.sleep(0.5)
    finally:
        await c.close()


def pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    return statistics.quantiles(values, n=100, method="inclusive")[int(q) - 1] if len(values) > 1 else values[0]


def cpu_seconds(pid: int | None = None) -> float:
    """User plus system CPU time of this process (``pid`` None) or of process ``pid``."""
    if pid is None:
        return time.process_time()
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime


def waiting_seconds(pid: int) -> float:
    """How long the threads of process ``pid`` were ready to run but waited for a core (Linux's schedstat,
    summed over the threads alive now): what a machine busy with other work costs a server."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError, IndexError, ValueError):  # a thread that ended meanwhile
            total += int((task / "schedstat").read_text().split()[1])
    return total / 1e9


def run_workload(name: str, server: Server, tokens: list[str], jobs: list[dict], frames: dict[int, list[dict]],
                 seconds: float, pause: float, store: QAStore, opens: list[float],
                 flag_phases: list[float]) -> None:  # fmt: skip
    tally = Tally()
    until = time.monotonic() + seconds

    async def main() -> None:
        await asyncio.gather(monitor(server.url, tally, until),
                             *(annotator(server.url, t, j, frames[j["id"]], tally, until, pause, at, phase)
                               for t, j, at, phase in zip(tokens, jobs, opens, flag_phases, strict=True)))  # fmt: skip

    pid = server.proc.pid
    tally.t0 = time.perf_counter()
    started, client_cpu, server_cpu, server_wait = (
        time.perf_counter(),
        cpu_seconds(),
        cpu_seconds(pid),
        waiting_seconds(pid),
    )
    run(main())
    wall = time.perf_counter() - started
    client_cpu, server_cpu = cpu_seconds() - client_cpu, cpu_seconds(pid) - server_cpu
    server_wait = waiting_seconds(pid) - server_wait
    total = sum(len(v) for v in tally.times.values())
    arrivals = "all at once" if max(opens) == 0 else f"opening their pages over {max(opens):.2f} s"
    print(f"\n== workload {name}: {len(tokens)} annotators {arrivals}, {seconds:g} s, "
          f"{'one frame a second' if pause else 'no pauses'}; load average {os.getloadavg()[0]:.2f}")  # fmt: skip
    print(f"{'kind':<12} {'count':>7} {'p50 ms':>8} {'p95 ms':>8} {'errors':>7}  by status")
    for kind in sorted(tally.times):
        ms = [t * 1000 for t in tally.times[kind]]
        by = ", ".join(f"{code or 'none'}: {n}" for code, n in sorted(tally.statuses[kind].items()))
        print(f"{kind:<12} {len(ms):>7} {pct(ms, 50):>8.1f} {pct(ms, 95):>8.1f} {tally.errors[kind]:>7}  {by}")
    print(f"throughput {total / wall:.0f} requests/s; errors {sum(tally.errors.values())}")
    # Whether the slow answers came at the start (the pages opening, images made) or in a stall later.
    worst = sorted(tally.slow_by_second.items(), key=lambda kv: -kv[1])[:8]
    slow = sum(tally.slow_by_second.values())
    print(
        f"answers over {GOAL_S * 1000:.0f} ms: {slow} ({100 * slow / max(1, total):.1f} %); the 8 seconds with most "
        + (", ".join(f"{sec}: {n}" for sec, n in sorted(worst)) or "none")
    )
    # What bounds it on a shared machine: the load generator shares the cores with the server.
    print(f"CPU over {wall:.0f} s: server {server_cpu:.1f} s ({100 * server_cpu / wall:.0f} % of a core; its threads "
          f"ready to run waited {server_wait:.1f} s for a core), load generator {client_cpu:.1f} s "
          f"({100 * client_cpu / wall:.0f} %)")  # fmt: skip
    stored = {f.id for f in store.list_flags(limit=10**6)[0]}
    lost_flags = [f for f in tally.flags if f not in stored]
    with store.engine.connect() as conn:
        kept = set(conn.execute(sa.text("SELECT s.job_id, m.sequence, m.frame FROM job_marks m JOIN job_slots s "
                                        "ON s.id = m.slot_id WHERE m.flag_id = ''")))  # fmt: skip
    lost_marks = [m for m in tally.marks if m not in kept]
    print(
        f"acknowledged flags {len(tally.flags)}, lost {len(lost_flags)}; acknowledged marks {len(tally.marks)}, "
        f"lost {len(lost_marks)}"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--db", default="sqlite", help="sqlite (a fresh file) or a postgresql+psycopg:// URL")
    ap.add_argument("--annotators", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--workload", choices=("day", "flat", "both"), default="both")
    ap.add_argument("--frames-per-job", type=int, default=40)
    ap.add_argument(
        "--lockstep",
        action="store_true",
        help="the day's annotators open their pages at the same instant and step together (a burst a second)",
    )
    ap.add_argument("--seed", type=int, default=0, help="the day's moments of opening the page, spread over a second")
    args = ap.parse_args()

    with fresh_store_url(args.db) as url:
        root = bundled_sample()
        ds = open_dataset(root)
        store = QAStore(url)
        rev = store.authenticate(store.add_annotator("lead", "reviewer")[1])
        names = [f"a{k:02d}" for k in range(args.annotators)]
        tokens = [store.add_annotator(n, "annotator")[1] for n in names]
        seqs = list(ds.sequences.values())
        jobs, frames = [], {}
        for k, name in enumerate(names):
            seq = seqs[k % len(seqs)]
            start = (k * 7) % max(1, len(seq.frames) - args.frames_per_job)
            picked = [(seq.name, f.index, f.stamp) for f in seq.frames[start : start + args.frames_per_job]]
            job = store.create_job(rev, name=f"bench {k}", kind="range", spec={}, frames=picked,
                                   assignees=[name], lease_s=3600)  # fmt: skip
            jobs.append(job.model_dump())
            frames[job.id] = [{"sequence": s, "frame": i} for s, i, _ in picked]
        rng = random.Random(args.seed)
        day_opens = [0.0 if args.lockstep else rng.random() for _ in names]
        day_opens = [t - min(day_opens) for t in day_opens]
        flag_phases = [rng.random() for _ in names]  # where in its 10 s each one's first flag falls
        gc.collect()  # the load generator's own start-up heap out of its full collections, which would
        gc.freeze()  # otherwise pause all 50 annotators' clocks at once
        with Server(root, url, extra=["--no-3d"]) as server:
            if args.workload in ("day", "both"):
                run_workload("(a) a team's day", server, tokens, jobs, frames, args.seconds, 1.0, store,
                             day_opens, flag_phases)  # fmt: skip
            if args.workload in ("flat", "both"):
                run_workload("(b) no pauses", server, tokens, jobs, frames, args.seconds, 0.0, store,
                             [0.0] * len(names), flag_phases)  # fmt: skip
        store.close()


if __name__ == "__main__":
    main()

"""Nothing acknowledged is lost: the server is SIGKILLed in the middle of a burst of flag writes."""

from __future__ import annotations

import itertools
import threading
import time
import uuid

import httpx
import pytest

from tests.utils.patience import PATIENCE_S
from tests.utils.server import Server
from wildcross_viewer.qa import QAStore


@pytest.mark.slow
def test_acknowledged_flags_survive_a_sigkill(sample_root, tmp_path):
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    store = QAStore(db)
    _, token = store.add_annotator("burst", "annotator")
    headers = {"Authorization": f"Bearer {token}"}
    # Each write a frame and reason of its own: a second open flag with the same reason is refused (409).
    targets = [(i, r.code) for r in store.reasons() for i in range(107)]
    numbers = itertools.count()
    store.close()
    acknowledged: list[str] = []
    lock = threading.Lock()
    stop = threading.Event()

    server = Server(sample_root, db)

    def writer(k: int) -> None:
        with httpx.Client(base_url=server.url, headers=headers, timeout=PATIENCE_S) as client:
            while not stop.is_set():
                fid = str(uuid.uuid4())
                frame, reason = targets[next(numbers) % len(targets)]
                body = {"id": fid, "sequence": "V-01", "frame_start": frame, "reason": reason}
                try:
                    r = client.post("/api/flags", json=body)
                except httpx.HTTPError:
                    return  # the server is gone: this write was never acknowledged
                if r.status_code == 201:
                    with lock:
                        acknowledged.append(fid)

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    deadline = time.monotonic() + PATIENCE_S
    while len(acknowledged) < 150 and time.monotonic() < deadline:
        time.sleep(0.01)
    server.kill()  # mid-burst: writers are still sending
    stop.set()
    for t in threads:
        t.join()
    assert len(acknowledged) >= 150

    check = QAStore(db, migrate=False)
    assert check.integrity_check() == "ok"
    check.close()
    with Server(sample_root, db) as again, httpx.Client(base_url=again.url, timeout=PATIENCE_S) as client:
        stored: set[str] = set()
        offset = 0
        while True:
            page = client.get(f"/api/flags?limit=1000&offset={offset}").json()
            stored |= {f["id"] for f in page["flags"]}
            offset += len(page["flags"])
            if offset >= page["total"] or not page["flags"]:
                break
        missing = set(acknowledged) - stored
        assert not missing, f"{len(missing)} acknowledged flag(s) lost"
        created = client.get("/api/audit?limit=1000").json()
        assert len([e for e in created if e["action"] == "create"]) == min(len(stored), 1000), (
            "flag and audit row commit together"
        )


def _cut_connections(url: str, app: str) -> int:
    """End every server-side connection the store made (what a PostgreSQL restart does to them)."""
    import sqlalchemy as sa

    engine = sa.create_engine(url.split("?")[0])
    with engine.begin() as conn:
        ended = conn.execute(
            sa.text(
                "SELECT count(*) FILTER (WHERE pg_terminate_backend(pid)) FROM pg_stat_activity "
                "WHERE application_name = :app"
            ),
            {"app": app},
        ).scalar_one()
    engine.dispose()
    return int(ended)


@pytest.mark.parametrize("idle", [True, False], ids=["after-a-pause", "mid-burst"])
def test_a_store_on_postgresql_outlives_its_connections_being_cut(postgres_url, monkeypatch, idle):
    """After the database restarts, a store that was resting answers at once (its connections are
    checked before use after a pause); one in steady use fails at most one call, clearly, and then
    answers on new connections. Nothing stored is lost."""
    from wildcross_viewer.qa import FlagInput, Unavailable, core

    app = f"wcv-cut-{uuid.uuid4().hex[:8]}"
    store = QAStore(f"{postgres_url}&application_name={app}")
    try:
        _, token = store.add_annotator("ann", "annotator")
        who = store.authenticate(token)
        assert who is not None
        stamp = "1000.000000000"
        store.create_flag(who, FlagInput(str(uuid.uuid4()), "V-01", 3, 3, stamp, stamp, 1000.0, 1000.0, "other"))
        held = [store.engine.connect() for _ in range(3)]  # a server's pool holds several: all are cut
        for conn in held:
            conn.close()
        assert _cut_connections(postgres_url, app) >= 3
        # A pause longer than the window, or none at all (the connections were used just now).
        monkeypatch.setattr(core, "IDLE_BEFORE_PING_S", -1.0 if idle else 3600.0)
        failed = 0
        for _ in range(2):
            try:
                assert store.authenticate(token) == who
                assert store.list_flags(frame=3)[1] == 1
                break
            except Unavailable as e:
                assert "cannot be read" in str(e)
                failed += 1
        else:
            pytest.fail("the store did not answer on new connections after one failed call")
        assert failed <= (0 if idle else 1)
    finally:
        store.close()

"""The server tried as an attacker and a careless user would: foreign Host and Origin, huge bodies, null
fields, revoked tokens, a starved server, a vanished database, pairing codes in logs."""

from __future__ import annotations

import asyncio
import shutil
import socket
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest
import websockets

from tests.utils.patience import PATIENCE_S
from tests.utils.server import InProcessServer, Server, auth, local_client
from tests.utils.viser_client import PROTOCOL, camera_message, pair
from wildcross_viewer.cli import main
from wildcross_viewer.config import Settings
from wildcross_viewer.qa import QAStore
from wildcross_viewer.serve import build_app, stop


@pytest.fixture()
def token(app):
    return app.state.ctx.store.add_annotator("ann", "annotator")[1]


def _flag(client, token, **kw):
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 3, "reason": "other", **kw}
    r = client.post("/api/flags", json=body, headers=auth(token))
    assert r.status_code == 201, r.text
    return r.json()


# ---------------------------------------------------------------------------------------- item 2
@pytest.mark.parametrize("field", ["frame_start", "frame_end", "note", "reason", "status"])
def test_patching_a_field_with_null_is_422_not_500(client, token, field):
    flag = _flag(client, token)
    r = client.patch(f"/api/flags/{flag['id']}", json={"version": 1, field: None}, headers=auth(token))
    assert r.status_code == 422 and field in str(r.json()["detail"]), r.text
    assert client.get(f"/api/flags/{flag['id']}").json()["version"] == 1, "nothing changed"


# ---------------------------------------------------------------------------------------- item 3
def test_a_revoked_token_is_refused_at_once_and_its_history_stays(sample_root, tmp_path, capsys):
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    app = build_app(Settings(root=sample_root, db=db), with_3d=False)
    client = local_client(app)
    _, token = app.state.ctx.store.add_annotator("bob", "annotator")
    flag = _flag(client, token)
    assert client.get("/api/me", headers=auth(token)).status_code == 200
    panel = "/api/sequences/V-01/frames/1/depth?style=color"
    assert client.get(panel, headers=auth(token)).status_code == 200  # now kept by the server
    assert main(["annotators", "revoke", "bob", "--db", db]) == 0  # another process, as a person does it
    assert "revoked bob" in capsys.readouterr().out
    assert client.get("/api/me", headers=auth(token)).status_code == 401, "refused at once, not after a TTL"
    assert client.get(panel, headers=auth(token)).status_code == 401, "a kept image is no way around it"
    assert client.post("/api/flags", json={"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 1,
                                           "reason": "other"}, headers=auth(token)).status_code == 401  # fmt: skip
    log = client.get(f"/api/audit?entity_id={flag['id']}").json()
    assert log[-1]["action"] == "create" and log[-1]["actor"] == "bob", "the audit log keeps who it was"
    assert main(["annotators", "list", "--db", db]) == 0
    (bob,) = [line for line in capsys.readouterr().out.splitlines() if " bob " in line]
    assert bob.split()[-1] == "revoked"
    assert main(["annotators", "revoke", "nobody", "--db", db]) == 2
    assert "no annotator 'nobody'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------- item 6
@pytest.mark.parametrize("host", ["evil.example", "evil.example:8000", "attacker.localhost.evil"])
def test_a_foreign_host_header_is_refused(client, host):
    r = client.get("/api/sequences", headers={"Host": host})
    assert r.status_code == 400 and "Host" in r.json()["detail"]


@pytest.mark.parametrize("host", ["127.0.0.1:8000", "localhost:8000", "[::1]:8000", "10.1.2.3", "lab.example:8000"])
def test_own_names_and_addresses_are_served(sample_root, tmp_path, host):
    settings = Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'q.db'}", allowed_hosts=("lab.example",))
    client = local_client(build_app(settings, with_3d=False))
    assert client.get("/api/sequences", headers={"Host": host}).status_code == 200


# --------------------------------------------------------------------------------------- item 10
@pytest.mark.slow
def test_a_huge_body_is_refused_from_its_length_before_it_is_read(sample_root, tmp_path):
    """A 200 MB claim is answered 413 at once, before authentication, and the body is never sent."""
    with Server(sample_root, f"sqlite:///{tmp_path / 'qa.db'}", extra=["--no-3d"]) as server:
        host, port = server.url.removeprefix("http://").split(":")
        with socket.create_connection((host, int(port)), timeout=10) as s:
            s.sendall(b"POST /api/flags HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                      b"Content-Length: 209715200\r\n\r\n")  # fmt: skip
            reply = b""
            while b"bytes" not in reply:  # the answer's head and its JSON body may come in two pieces
                chunk = s.recv(4096)
                if not chunk:
                    break
                reply += chunk
        assert reply.startswith(b"HTTP/1.1 413") and b"over 65,536 bytes" in reply, reply


def test_a_chunked_body_is_cut_off_once_it_passes_the_cap(client, token):
    def chunks():
        for _ in range(64):
            yield b"x" * 65536  # 4 MB in all, with no Content-Length

    r = client.post("/api/flags", content=chunks(), headers={**auth(token), "Content-Type": "application/json"})
    assert r.status_code == 413


def test_unbounded_fields_have_caps(client, app):
    admin = app.state.ctx.store.add_annotator("adm", "admin")[1]
    long_filter = {"sequences": ["V-01" * 20], "reasons": []}
    assert client.post("/api/releases", json=long_filter, headers=auth(admin)).status_code == 422
    reason = {"code": "lens_flare", "label": "Lens flare", "description": "x" * 3000}
    assert client.post("/api/reasons", json=reason, headers=auth(admin)).status_code == 422


def test_a_nul_character_is_refused_by_name_on_either_store(sample_root, db_url):
    """PostgreSQL's text cannot hold NUL: a note, a name or a query with one was a 500 there. Refused up
    front on both stores, naming the field, and nothing is written."""
    app = build_app(Settings(root=sample_root, db=db_url), with_3d=False)
    client = local_client(app)
    store = app.state.ctx.store
    admin = store.add_annotator("adm", "admin")[1]
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 3, "reason": "other", "note": "a\x00b"}
    r = client.post("/api/flags", json=body, headers=auth(admin))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "note"], r.text
    assert "NUL" in r.json()["detail"][0]["msg"]
    job = {"name": "j", "sequence": "V-01", "frame_start": 0, "frame_end": 3, "assignees": ["a\x00"]}
    assert client.post("/api/jobs", json=job, headers=auth(admin)).status_code == 422
    r = client.get("/api/flags?sequence=V-01%00", headers=auth(admin))
    assert r.status_code == 400 and "NUL" in r.json()["detail"]
    assert store.list_flags()[1] == 0
    body["note"] = "fine"
    assert client.post("/api/flags", json=body, headers=auth(admin)).status_code == 201
    store.close()


def test_a_read_cookie_lets_pictures_read_where_reads_need_a_token_and_never_writes(sample_root, tmp_path):
    """<img> cannot send a token: the page asks for a cookie that GET and HEAD requests are read with.
    Only a token in the header gets one; it never writes; revoking the token ends it at once."""
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}", host="0.0.0.0"), with_3d=False)
    client, store = local_client(app), app.state.ctx.store
    token = store.add_annotator("ann", "annotator")[1]
    picture = "/api/sequences/V-01/frames/2/rgb"
    assert client.get(picture).status_code == 401, "reads need a token here"
    opened = client.put("/api/session", headers=auth(token))
    assert opened.status_code == 204
    cookie = opened.headers["set-cookie"].lower()
    assert "wcv-read=" in cookie and "httponly" in cookie and "samesite=strict" in cookie and "path=/api" in cookie
    assert client.get(picture).status_code == 200
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 3, "reason": "occlusion_leak"}
    assert client.post("/api/flags", json=body).status_code == 401, "a cookie never writes"
    assert client.put("/api/session").status_code == 401, "nor gets itself renewed"
    assert store.list_flags()[1] == 0
    store.revoke_annotator("ann")
    assert client.get(picture).status_code == 401, "revoked: read as nobody, at once"
    assert client.delete("/api/session").status_code == 204 and not client.cookies.get("wcv-read")
    store.close()


# --------------------------------------------------------------------------------------- item 12
def test_health_without_a_token_tells_the_status_only(sample_root, tmp_path):
    closed = local_client(build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'q.db'}", host="0.0.0.0"),
                                    with_3d=False))  # fmt: skip
    h = closed.get("/api/health")
    assert h.status_code == 200 and h.json() == {"status": "ok"}
    assert str(sample_root) not in h.text and "sqlite" not in h.text


# --------------------------------------------------------------------------------------- item 13
def test_writes_to_a_vanished_database_are_refused_not_lost(sample_root, tmp_path):
    folder = tmp_path / "db"
    folder.mkdir()
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{folder / 'qa.sqlite3'}"), with_3d=False)
    client = local_client(app)
    token = app.state.ctx.store.add_annotator("ann", "annotator")[1]
    _flag(client, token)
    shutil.rmtree(folder)  # someone cleans up the wrong folder while the server runs
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 4, "reason": "other"}
    r = client.post("/api/flags", json=body, headers=auth(token))
    assert r.status_code == 503 and "gone" in r.json()["detail"] and r.headers["retry-after"]
    h = client.get("/api/health").json()
    assert h["status"] == "degraded" and "gone" in h["problem"]


def test_writes_to_a_replaced_database_are_refused(sample_root, tmp_path):
    path = tmp_path / "qa.sqlite3"
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{path}"), with_3d=False)
    client = local_client(app)
    token = app.state.ctx.store.add_annotator("ann", "annotator")[1]
    other = tmp_path / "other.sqlite3"
    QAStore(f"sqlite:///{other}").close()
    other.replace(path)  # a restore from backup under a running server
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 4, "reason": "other"}
    r = client.post("/api/flags", json=body, headers=auth(token))
    assert r.status_code == 503 and "replaced" in r.json()["detail"]


# --------------------------------------------------------------------------------------- item 11
def test_expensive_requests_beyond_the_queue_get_503_and_health_still_answers(sample_root, tmp_path):
    settings = Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'q.db'}", work_threads=1, work_queue=0)
    app = build_app(settings, with_3d=False)
    with InProcessServer(app) as srv, ThreadPoolExecutor(24) as pool:
        base = f"{srv.url}/api/sequences/V-03/frames"
        urls = [f"{base}/{i}/annotation?method=ghpr_reference&gamma=-{0.001 + i / 1e4}" for i in range(24)]
        futures = [pool.submit(httpx.get, u, timeout=120) for u in urls]
        health = httpx.get(f"{srv.url}/api/health", timeout=30)
        codes = [f.result().status_code for f in futures]
        busy = next(f.result() for f in futures if f.result().status_code == 503)
    assert health.status_code == 200, "health never waits behind the work"
    assert set(codes) <= {200, 503} and 200 in codes and 503 in codes, codes
    assert busy.headers["retry-after"] == "1" and "busy" in busy.json()["detail"]


def test_the_shipped_images_are_served_while_the_work_pool_is_full(sample_root, tmp_path, monkeypatch):
    settings = Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'q.db'}", work_threads=1, work_queue=0)
    app = build_app(settings, with_3d=False)
    annotations, started, release = app.state.ctx.annotations, threading.Event(), threading.Event()
    annotate = annotations.annotate

    def held_annotation(*args, **kwargs):
        started.set()
        release.wait(PATIENCE_S)
        return annotate(*args, **kwargs)

    monkeypatch.setattr(annotations, "annotate", held_annotation)
    with InProcessServer(app) as srv, ThreadPoolExecutor(1) as pool:
        base = f"{srv.url}/api/sequences/V-01/frames"
        held = pool.submit(httpx.get, f"{base}/2/annotation", timeout=PATIENCE_S)
        assert started.wait(PATIENCE_S)
        try:
            refused = httpx.get(f"{base}/3/annotation", timeout=PATIENCE_S)
            shipped = ("rgb", "depth?style=color", "depth?style=overlay", "normals?style=color", "depth?style=raw")
            panels = [httpx.get(f"{base}/5/{p}", timeout=PATIENCE_S) for p in shipped]
        finally:
            release.set()
        assert held.result().status_code == 200
    assert refused.status_code == 503, "the pool for expensive work is full"
    assert [p.status_code for p in panels] == [200] * 5, "the page's images do not wait for it"
    assert all(p.headers["content-type"] == "image/png" and p.content for p in panels)


# ----------------------------------------------------------------------------------- items 5 and 7
@pytest.fixture()
def served(sample_root, tmp_path):
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}"))
    with InProcessServer(app) as srv:
        yield srv, app.state.ctx.scene
    stop(app)


def _connect(srv, path="/viser", **headers):
    url = srv.url.replace("http://", "ws://") + path
    return websockets.connect(url, subprotocols=[PROTOCOL], max_size=None, additional_headers=headers)


def test_a_websocket_from_another_sites_page_is_refused_before_the_upgrade(served):
    srv, _ = served

    async def attempt(origin):
        async with _connect(srv, Origin=origin) as ws:
            await ws.send(camera_message())
            return await asyncio.wait_for(ws.recv(), 20)

    with pytest.raises(websockets.InvalidStatus) as refused:
        asyncio.run(attempt("https://evil.example"))
    assert refused.value.response.status_code == 403
    assert asyncio.run(attempt(srv.url)), "the server's own page is let in"


def test_viser_s_own_port_gives_a_stranger_no_session(served):
    """A page that finds viser's private loopback port, bypassing the proxy, gets no scene."""
    _, scene = served
    before = len(scene.sessions)

    async def attempt():
        url = f"ws://127.0.0.1:{scene.port}"
        async with websockets.connect(url, subprotocols=[PROTOCOL], max_size=None) as ws:
            await ws.send(camera_message())
            with pytest.raises(websockets.ConnectionClosed):
                while True:
                    await asyncio.wait_for(ws.recv(), 10)

    asyncio.run(attempt())
    assert len(scene.sessions) == before, "no session was made for it"


@pytest.mark.slow
def test_a_pairing_code_alone_does_not_link_a_3d_view(served):
    """The code may leak (a URL); without the cookie set at pairing the view is not linked, and cannot
    flag as the token's holder."""
    srv, scene = served
    store = srv.app.state.ctx.store
    _, token = store.add_annotator("carla", "annotator")
    p = pair(srv.url, token)

    async def attach(**headers):
        async with _connect(srv, f"/viser/p/{p.code}", **headers) as ws:
            await ws.send(camera_message())
            await asyncio.wait_for(ws.recv(), 30)
            await asyncio.sleep(1.0)
            return [s for s in scene.sessions.values() if not s.closed]

    stolen = asyncio.run(attach())
    assert stolen and all(s.code is None for s in stolen), "the code alone pairs nothing"
    mine = asyncio.run(attach(**p.headers))
    assert any(s.code == p.code for s in mine), "with the cookie, it is the pair"


@pytest.mark.slow
def test_pairing_codes_are_capped_per_client_and_stay_out_of_the_log(sample_root, tmp_path):
    with Server(sample_root, f"sqlite:///{tmp_path / 'qa.db'}", extra=["--log-level", "info"]) as server:
        codes = [pair(server.url).code for _ in range(40)]
        assert httpx.get(f"{server.url}/viser/p/{codes[-1]}/").status_code == 200
        live = [c for c in codes if httpx.put(f"{server.url}/api/scene/{c}/selection",
                                              json={"sequence": "V-01", "frame": 1}).status_code == 200]  # fmt: skip
        time.sleep(0.5)
        log = Path(server.log.name).read_text()
    assert len(live) == 16 and live == codes[-16:], "a client holds its 16 newest codes"
    assert "/viser/p/<code>/" in log and "/api/scene/<code>/selection" in log, "requests are logged ..."
    assert not [c for c in codes if c in log], "... without their codes"


def test_pairing_lookups_stay_flat_as_codes_pile_up(served):
    _, scene = served
    for k in range(5000):  # from many addresses: the global cap holds
        scene.hub.new(None, f"10.0.{k // 250}.{k % 250}")
    assert len(scene.hub) <= 4096
    code, _ = scene.hub.new(None, "127.0.0.1")
    assert scene.hub.known(code)


def test_concurrent_websockets_are_capped(sample_root, tmp_path):
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'q.db'}", max_3d_clients=1))
    try:
        with InProcessServer(app) as srv:
            first = threading.Event()
            done = threading.Event()

            async def hold():
                async with _connect(srv) as ws:
                    await ws.send(camera_message())
                    await asyncio.wait_for(ws.recv(), 30)
                    first.set()
                    await asyncio.to_thread(done.wait, 30)

            holder = threading.Thread(target=lambda: asyncio.run(hold()))
            holder.start()
            assert first.wait(60)

            async def second():
                async with _connect(srv) as ws:
                    await asyncio.wait_for(ws.recv(), 10)

            with pytest.raises((websockets.InvalidStatus, websockets.ConnectionClosed)):
                asyncio.run(second())
            done.set()
            holder.join(30)
    finally:
        stop(app)

"""Revoking a token ends the 3D access it opened, on a server where reads need a token: the open 3D view
closes, its code and cookie open nothing any more (page, websocket, selection, events), even when the
token is revoked by another process (``annotators revoke``), as here."""

from __future__ import annotations

import asyncio
import threading
import time

import httpx
import pytest
import websockets

from tests.utils.patience import PATIENCE_S
from tests.utils.server import InProcessServer, auth
from tests.utils.viser_client import PROTOCOL, camera_message, decode, pair
from wildcross_viewer.config import Settings
from wildcross_viewer.qa import QAStore
from wildcross_viewer.scene.session import READY_NODE
from wildcross_viewer.serve import build_app, stop


@pytest.fixture()
def closed_server(sample_root, tmp_path):
    """Reads need a token (not a loopback address), reached on loopback by the tests."""
    db = f"sqlite:///{tmp_path / 'qa.db'}"
    app = build_app(Settings(root=sample_root, db=db, host="0.0.0.0"))
    with InProcessServer(app) as srv:
        yield srv, db
    stop(app)


async def _ready(ws) -> None:
    deadline = time.monotonic() + PATIENCE_S
    while True:
        for m in decode(await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))):
            if m.get("name") == READY_NODE and m["type"] == "SetPositionMessage":
                return


@pytest.mark.slow
def test_revoking_a_token_ends_the_3d_view_it_opened(closed_server):
    srv, db = closed_server
    store = srv.app.state.ctx.store
    _, token = store.add_annotator("dana", "annotator")
    p = pair(srv.url, token)
    url = srv.url.replace("http://", "ws://") + f"/viser/p/{p.code}"
    events: list[str] = []
    listening = threading.Event()

    def listen():
        with httpx.stream("GET", f"{srv.url}/api/scene/{p.code}/events", timeout=PATIENCE_S) as r:
            events.append(str(r.status_code))
            for line in r.iter_lines():
                listening.set()
                if line.startswith("event: "):
                    events.append(line[7:])

    listener = threading.Thread(target=listen, daemon=True)
    listener.start()
    assert listening.wait(PATIENCE_S)
    selection = f"{srv.url}/api/scene/{p.code}/selection"
    assert httpx.put(selection, json={"sequence": "V-01", "frame": 1}).status_code == 200

    async def run():
        async with websockets.connect(url, subprotocols=[PROTOCOL], max_size=None, additional_headers=p.headers) as ws:
            await ws.send(camera_message())
            await _ready(ws)
            other = QAStore(db)  # as `wildcross-viewer annotators revoke dana` does, from another process
            other.revoke_annotator("dana")
            other.close()
            with pytest.raises(websockets.ConnectionClosed) as ended:
                deadline = time.monotonic() + PATIENCE_S
                while True:  # the view streamed on after the revocation: now it closes
                    await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
            return ended.value.rcvd

    said = asyncio.run(run())
    assert said is not None and "revoked" in said.reason
    listener.join(PATIENCE_S)
    assert not listener.is_alive() and events[0] == "200" and events[-1] == "ended", "the events stream ends"

    async def again():  # the old code and cookie
        async with websockets.connect(url, subprotocols=[PROTOCOL], max_size=None, additional_headers=p.headers) as ws:
            await ws.send(camera_message())
            await asyncio.wait_for(ws.recv(), PATIENCE_S)

    with pytest.raises((websockets.InvalidStatus, websockets.ConnectionClosed)):
        asyncio.run(again())
    assert httpx.get(f"{srv.url}/viser/p/{p.code}/", headers=p.headers).status_code == 401
    assert httpx.put(selection, json={"sequence": "V-01", "frame": 2}).status_code in (401, 404)
    assert httpx.get(f"{srv.url}/api/scene/{p.code}/events", timeout=PATIENCE_S).status_code in (401, 404)
    assert httpx.post(f"{srv.url}/api/scene/pair", headers=auth(token)).status_code == 401, "and no new pairing"


def test_a_pairing_without_a_token_reads_nothing_where_reads_need_one(closed_server):
    """A page that forgets its token keeps no 3D access on such a server (else a holder about to be
    revoked could unbind the token and keep the view)."""
    srv, _ = closed_server
    _, token = srv.app.state.ctx.store.add_annotator("eve", "annotator")
    p = pair(srv.url, token)
    secret = httpx.post(f"{srv.url}/api/scene/pair", headers=auth(token)).json()  # a second pairing of hers
    forgot = httpx.put(f"{srv.url}/api/scene/{secret['code']}/token", headers={"X-WCV-Page": secret["page_secret"]})
    assert forgot.status_code == 200 and forgot.json()["name"] is None
    assert httpx.put(f"{srv.url}/api/scene/{secret['code']}/selection", json={"sequence": "V-01", "frame": 1}
                     ).status_code in (401, 404)  # fmt: skip
    assert (
        httpx.put(f"{srv.url}/api/scene/{p.code}/selection", json={"sequence": "V-01", "frame": 1}).status_code == 200
    )

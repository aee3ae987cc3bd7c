"""The 2D page's requests while its 3D view comes and goes (as when a page re-pairs): they never fail.

Two 500s were seen while the 3D view paired: ``KeyError: 'annotation'`` (the page's γ redrew a layer of a
view that had just closed and emptied its layers) and ``RuntimeError: dictionary changed size during
iteration`` (a selection walked the layers while the closing view emptied them). The page's requests now
only post work to the view's own thread, and a view's state is emptied under its lock."""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import Counter

import httpx
import pytest
import websockets

from tests.utils.patience import PATIENCE_S
from tests.utils.server import InProcessServer
from tests.utils.viser_client import PROTOCOL, camera_message, decode, pair
from wildcross_viewer.config import Settings
from wildcross_viewer.serve import build_app, stop


@pytest.fixture()
def served(sample_root, tmp_path):
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}"))
    with InProcessServer(app) as srv:
        yield srv, app.state.ctx.scene
    stop(app)


@pytest.mark.slow
def test_the_page_s_requests_never_fail_while_its_views_come_and_go(served, caplog):
    srv, scene = served
    p = pair(srv.url)
    url = srv.url.replace("http://", "ws://") + f"/viser/p/{p.code}"
    answers: Counter[int] = Counter()
    done = threading.Event()

    def page():  # what the 2D page sends as its frame and γ change
        with httpx.Client(base_url=srv.url, timeout=PATIENCE_S) as c:
            k = 0
            while not done.is_set():
                k += 1
                answers[
                    c.put(f"/api/scene/{p.code}/selection", json={"sequence": "V-01", "frame": k % 40}).status_code
                ] += 1
                body = {"method": "ghpr", "gamma": -(10 ** -(2 + (k % 30) / 10))}
                answers[c.put(f"/api/scene/{p.code}/annotation", json=body).status_code] += 1

    async def views():
        for k in range(8):  # each view closes at another point of its first updates
            async with websockets.connect(
                url, subprotocols=[PROTOCOL], max_size=None, additional_headers=p.headers
            ) as ws:
                await ws.send(camera_message())
                for _ in range(1 + 3 * k):
                    decode(await asyncio.wait_for(ws.recv(), PATIENCE_S))

    pages = [threading.Thread(target=page) for _ in range(2)]
    with caplog.at_level(logging.ERROR):
        for t in pages:
            t.start()
        try:
            asyncio.run(views())
        finally:
            done.set()
            for t in pages:
                t.join(PATIENCE_S)
    assert set(answers) == {200} and sum(answers.values()) > 16, dict(answers)
    deadline = time.monotonic() + PATIENCE_S
    while scene.sessions and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not scene.sessions, "every view that left is gone, however soon it left"
    failed = [r for r in caplog.records if r.levelno >= logging.ERROR and r.name.startswith("wildcross_viewer")]
    assert not failed, [r.getMessage() for r in failed]

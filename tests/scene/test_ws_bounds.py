"""The 3D websocket bounded end to end, as an attacker on loopback would try it: messages the view does not
use (an upload) and messages larger than any it sends close the socket before viser buffers them; a
click flood costs one update and ends with its sender; the cap on open views holds when they open at once,
and each app has its own."""

from __future__ import annotations

import asyncio
import contextlib
import threading
import time

import msgspec
import pytest
import websockets

from tests.utils.patience import PATIENCE_S
from tests.utils.server import InProcessServer, Server
from tests.utils.viser_client import PROTOCOL, camera_message, controls, decode, gui_update, node_click, owners, pair
from wildcross_viewer.config import Settings
from wildcross_viewer.scene.session import READY_NODE
from wildcross_viewer.serve import build_app, stop


async def _ready(ws) -> list[dict]:
    """Messages until the session's first complete update."""
    seen: list[dict] = []
    deadline = time.monotonic() + PATIENCE_S
    while True:
        for m in decode(await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))):
            seen.append(m)
            if m.get("name") == READY_NODE and m["type"] == "SetPositionMessage":
                return seen


async def _closed(ws) -> websockets.frames.Close | None:
    """Read until the server closes the socket; what it said."""
    with pytest.raises(websockets.ConnectionClosed) as closed:
        deadline = time.monotonic() + PATIENCE_S
        while True:
            await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
    return closed.value.rcvd


def _wait(what, timeout: float = PATIENCE_S) -> bool:
    deadline = time.monotonic() + timeout
    while not what():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


@pytest.fixture()
def served(sample_root, tmp_path):
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}"))
    with InProcessServer(app) as srv:
        yield srv, app.state.ctx.scene
    stop(app)


def _url(srv, code: str | None = None) -> str:
    return srv.url.replace("http://", "ws://") + (f"/viser/p/{code}" if code else "/viser")


def test_an_upload_closes_the_view_before_viser_buffers_it(served):
    """The scene has no upload control: a FileTransferStartUpload (for a real control's uuid) ends the
    socket, and none of its parts reaches viser (800 × 1 MB of them grew the server by 658 MB)."""
    srv, scene = served
    p = pair(srv.url)

    async def run():
        async with websockets.connect(_url(srv, p.code), subprotocols=[PROTOCOL], max_size=None,
                                      additional_headers=p.headers) as ws:  # fmt: skip
            await ws.send(camera_message())
            uid = controls(await _ready(ws))["map colour"]
            session = next(s for s in scene.sessions.values() if s.code == p.code)
            start = {"type": "FileTransferStartUpload", "source_component_uuid": uid, "transfer_uuid": "t1",
                     "filename": "a.bin", "mime_type": "application/octet-stream", "part_count": 4,
                     "size_bytes": 4 * 2**10}  # fmt: skip
            await ws.send(msgspec.msgpack.encode(start))
            part = {"type": "FileTransferPart", "source_component_uuid": uid, "transfer_uuid": "t1",
                    "part_index": 0, "content": b"x" * 2**10}  # fmt: skip
            with contextlib.suppress(websockets.ConnectionClosed):  # it may be closed by now
                await ws.send(msgspec.msgpack.encode(part))
            return await _closed(ws), session

    said, session = asyncio.run(run())
    assert said is not None and said.code == 1008 and "FileTransferStartUpload" in said.reason
    assert srv.app.state.bridges.refused == 1
    assert _wait(lambda: session.closed), "the view is gone with its socket"


def test_a_gui_update_of_anything_but_a_value_closes_the_view(served):
    """viser sets any attribute a GUI update names on the control's state (its callbacks too)."""
    srv, _ = served

    async def run():
        async with websockets.connect(_url(srv), subprotocols=[PROTOCOL], max_size=None) as ws:
            await ws.send(camera_message())
            uid = controls(await _ready(ws))["map colour"]
            hostile = {"type": "GuiUpdateMessage", "uuid": uid, "updates": {"update_cb": []}}
            await ws.send(msgspec.msgpack.encode(hostile))
            return await _closed(ws)

    said = asyncio.run(run())
    assert said is not None and said.code == 1008 and "value" in said.reason


@pytest.mark.slow
def test_a_message_larger_than_the_view_sends_is_refused_unread(sample_root, tmp_path):
    """One 300 MB message peaked the server at +870 MB: now anything over the cap is refused from its
    frame header by serve's uvicorn, never assembled (the bridge refuses it too)."""
    db = f"sqlite:///{tmp_path / 'qa.db'}"
    with Server(sample_root, db) as server:
        p = pair(server.url)
        pid = server.proc.pid

        def rss() -> float:
            with open(f"/proc/{pid}/status") as f:
                return next(int(line.split()[1]) * 1024 for line in f if line.startswith("VmRSS:"))

        async def run():
            async with websockets.connect(_url(server, p.code), subprotocols=[PROTOCOL], max_size=None,
                                          additional_headers=p.headers, write_limit=2**20) as ws:  # fmt: skip
                await ws.send(camera_message())
                await _ready(ws)
                before = rss()
                peak = [before]
                stop_sampling = threading.Event()

                def sample():
                    while not stop_sampling.is_set():
                        peak[0] = max(peak[0], rss())
                        time.sleep(0.005)

                sampler = threading.Thread(target=sample)
                sampler.start()
                big = gui_update("x", "x" * (64 * 2**20))
                try:
                    await ws.send(big)
                    said = await _closed(ws)
                except websockets.ConnectionClosed as e:
                    said = e.rcvd
                stop_sampling.set()
                sampler.join()
                return said, peak[0] - before

        said, grew = asyncio.run(run())
    assert said is not None and said.code == 1009, "refused as too big"
    assert grew < 16 * 2**20, f"a 64 MB message grew the server by {grew / 2**20:.0f} MB"


@pytest.mark.slow
def test_a_click_flood_costs_one_update_and_ends_with_its_sender(served):
    """Clicks on a trajectory's poses and on "next frame", as fast as a page can send them, then gone:
    the newest wins (a handful of updates, not one per click), and nothing of it runs after the view
    has left, so the next viewer is not kept waiting."""
    srv, scene = served
    p = pair(srv.url)
    clicks = 400

    async def run():
        async with websockets.connect(_url(srv, p.code), subprotocols=[PROTOCOL], max_size=None,
                                      additional_headers=p.headers) as ws:  # fmt: skip
            await ws.send(camera_message())
            messages = await _ready(ws)
            session = next(s for s in scene.sessions.values() if s.code == p.code)
            node = "/trajectories/V-01"
            owner, uid = owners(messages)[node], controls(messages)["next frame"]
            before = session.marks(READY_NODE)
            for k in range(clicks):
                await ws.send(node_click(node, owner, k % 50))
                await ws.send(gui_update(uid, True))
            return session, before

    session, before = asyncio.run(run())
    assert _wait(lambda: session.closed and not scene.sessions), "the view's state goes when it leaves"
    # What still ran after it left: none of the clicks; at most one update was under way.
    updates = session.marks(READY_NODE) - before
    assert updates <= 20, f"{2 * clicks} clicks made {updates} updates"

    async def next_viewer():
        async with websockets.connect(_url(srv), subprotocols=[PROTOCOL], max_size=None) as ws:
            await ws.send(camera_message())
            await _ready(ws)

    asyncio.run(next_viewer())  # served (a viewer kept behind the flood would wait out PATIENCE_S)


def test_more_messages_at_once_than_a_person_sends_close_the_view(served):
    """viser queues work for every message it reads, however many: past a burst the bridge stops."""
    from wildcross_viewer.api.viser_proxy import BURST

    srv, _ = served

    async def run():
        async with websockets.connect(_url(srv), subprotocols=[PROTOCOL], max_size=None) as ws:
            await ws.send(camera_message())
            uid = controls(await _ready(ws))["next frame"]
            with contextlib.suppress(websockets.ConnectionClosed):
                for _ in range(4 * BURST):  # what a page sends at once, however busy the machine
                    await ws.send(gui_update(uid, True))
            return await _closed(ws)

    said = asyncio.run(run())
    assert said is not None and said.code == 1008 and "at once" in said.reason
    assert srv.app.state.bridges.forwarded_up < 2 * BURST, "the rest never reached viser"


def test_views_opened_at_once_cannot_pass_the_cap(sample_root, tmp_path):
    """The count was checked before the upstream connect was awaited and raised after: 48 opened at
    once were all let in."""
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'q.db'}", max_3d_clients=3))
    try:
        with InProcessServer(app) as srv:

            async def one():
                try:
                    return await websockets.connect(_url(srv), subprotocols=[PROTOCOL], max_size=None,
                                                    open_timeout=PATIENCE_S)  # fmt: skip
                except (websockets.InvalidStatus, websockets.InvalidHandshake, websockets.ConnectionClosed):
                    return None

            async def run():
                opened = await asyncio.gather(*(one() for _ in range(24)))
                accepted = [w for w in opened if w is not None]
                for w in accepted:
                    await w.close()
                return len(accepted)

            assert asyncio.run(run()) == 3
            assert _wait(lambda: app.state.bridges.open == 0), "every place is given back"
    finally:
        stop(app)


@pytest.mark.slow
def test_each_app_has_its_own_cap(sample_root, tmp_path):
    """The count was a class attribute: one app's open views counted against another's cap."""
    apps = [build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / f'{k}.db'}", max_3d_clients=1))
            for k in range(2)]  # fmt: skip
    try:
        with InProcessServer(apps[0]) as a, InProcessServer(apps[1]) as b:

            async def run():
                async with websockets.connect(_url(a), subprotocols=[PROTOCOL], max_size=None) as first:
                    await first.send(camera_message())
                    await _ready(first)
                    async with websockets.connect(_url(b), subprotocols=[PROTOCOL], max_size=None) as second:
                        await second.send(camera_message())
                        await _ready(second)
                        return apps[0].state.bridges.open, apps[1].state.bridges.open

            assert asyncio.run(run()) == (1, 1)
    finally:
        for app in apps:
            stop(app)


def test_the_largest_message_the_view_sends_is_far_under_the_cap():
    """The cap leaves room for what viser's page sends: its camera, a click, a control's longest value."""
    from tests.utils.viser_client import camera_message as camera
    from wildcross_viewer.api.viser_proxy import refusal
    from wildcross_viewer.config import MAX_BROWSER_MESSAGE

    longest = gui_update("0" * 36, "V" * 255)  # a sequence named by the longest folder name
    click = node_click("/trajectories/" + "V" * 255, "o" * 32, 2**31 - 1)
    for m in (camera(16384, 16384), click, longest):
        assert len(m) * 8 < MAX_BROWSER_MESSAGE and refusal(m) is None
    assert refusal(b"x" * (MAX_BROWSER_MESSAGE + 1)) is not None

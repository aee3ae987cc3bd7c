"""A submap with points thrown far away costs those points only, and the 3D panel names its file."""

from __future__ import annotations

import asyncio
import shutil
import time

import numpy as np
import pytest
import websockets

from tests.utils.patience import PATIENCE_S
from tests.utils.server import InProcessServer
from tests.utils.viser_client import PROTOCOL, camera_message, decode, pair
from wildcross_viewer.config import Settings
from wildcross_viewer.scene.session import READY_NODE
from wildcross_viewer.serve import build_app, stop


@pytest.mark.slow
def test_the_panel_names_the_submap_the_map_left_points_of(sample_root, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(sample_root, root)
    broken = sorted((root / "V-01" / "Clouds").iterdir())[3]
    cloud = np.fromfile(broken, dtype="<f4").reshape(-1, 4)
    far = np.tile(np.array([[1e6, 0.0, 5.0, 1.0]], np.float32), (200, 1))
    np.concatenate([cloud, far]).astype("<f4").tofile(broken)
    app = build_app(Settings(root=root, db=f"sqlite:///{tmp_path / 'qa.db'}"))
    scene = app.state.ctx.scene
    try:
        with InProcessServer(app) as srv:
            p = pair(srv.url)
            url = srv.url.replace("http://", "ws://") + f"/viser/p/{p.code}"

            async def run():
                async with websockets.connect(url, subprotocols=[PROTOCOL], max_size=None,
                                              additional_headers=p.headers) as ws:  # fmt: skip
                    await ws.send(camera_message())
                    deadline = time.monotonic() + PATIENCE_S
                    messages = []
                    while not any(m.get("name") == READY_NODE and m["type"] == "SetPositionMessage" for m in messages):
                        messages += decode(await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic())))
                    session = next(s for s in scene.sessions.values() if s.code == p.code)
                    return messages, session.panel.g_map_note.content

            messages, note = asyncio.run(run())
    finally:
        stop(app)
    assert broken.name.replace(".", "\\.") in note and "200 point" in note, note
    assert any(m["type"] == "PointCloudMessage" and m["name"].startswith("/map/") for m in messages), "map shown"
    assert any(m["type"].startswith("Gui") and "left out" in str(m) for m in messages), "the note reaches the browser"

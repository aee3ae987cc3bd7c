"""The failure browser's API and its 3D lines: stored runs of the sample, queries worst first, depth frames,
submap thumbnails, and a query's retrievals drawn in a paired 3D view."""

from __future__ import annotations

import asyncio
import time

import cv2
import httpx
import numpy as np
import pytest
import websockets

from tests.utils.patience import PATIENCE_S
from tests.utils.server import InProcessServer, local_client
from tests.utils.viser_client import PROTOCOL, camera_message, decode, pair
from wildcross_viewer.api.app import create_app
from wildcross_viewer.config import Settings
from wildcross_viewer.dataset import open_dataset
from wildcross_viewer.scene.layers.retrieval import COLOURS as RETRIEVAL_COLOURS
from wildcross_viewer.scene.layers.retrieval import NEAREST as RETRIEVAL_NEAREST
from wildcross_viewer.scene.layers.retrieval import NODE as RETRIEVAL_NODE
from wildcross_viewer.scene.session import READY_NODE
from wildcross_viewer.serve import build_app, stop


@pytest.fixture()
def client(sample_root, evaluation_runs, tmp_path):
    folder, _ = evaluation_runs
    return local_client(create_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}", runs=folder)))


def test_runs_of_this_dataset_are_listed_without_their_detail(client, evaluation_runs):
    _, ids = evaluation_runs
    listed = client.get("/api/runs").json()
    assert {r["id"] for r in listed} == {v for k, v in ids.items() if k[2] != "X"}
    assert all("per_query" not in r and "per_frame" not in r for r in listed)
    assert {r["task"] for r in client.get("/api/runs?task=depth").json()} == {"depth"}
    assert {r["query"] for r in client.get("/api/runs?sequence=V-02").json()} == {"V-02"}


def test_queries_come_worst_first_and_filter(client, evaluation_runs):
    _, ids = evaluation_runs
    rid = ids[("lpr", "inter", "V-02")]
    run = client.get(f"/api/runs/{rid}").json()
    page = client.get(f"/api/runs/{rid}/queries?limit=1000").json()
    assert page["total"] == run["counted"] == len(page["items"])
    ranks = [q["first_correct_rank"] or 10**6 for q in page["items"]]
    assert ranks == sorted(ranks, reverse=True), "never found first, then found late, then early"
    failures = client.get(f"/api/runs/{rid}/queries?failures=true&limit=1000").json()
    assert failures["total"] == round(run["counted"] * (1 - run["recall"]["1"] / 100))
    assert all(q["first_correct_rank"] != 1 for q in failures["items"])
    reverse = client.get(f"/api/runs/{rid}/queries?reverse=true&limit=1000").json()
    assert reverse["total"] == run["breakdown"]["reverse"]["count"]
    first = page["items"][0]["retrieved"][0]
    assert {"distance_m", "descriptor_distance", "time_gap_s", "heading_diff_deg", "correct"} <= set(first)
    paged = client.get(f"/api/runs/{rid}/queries?offset=5&limit=5").json()["items"]
    assert [q["stamp"] for q in paged] == [q["stamp"] for q in page["items"][5:10]]


def test_depth_frames_along_the_timeline_and_worst_first(client, evaluation_runs):
    _, ids = evaluation_runs
    rid = ids[("depth", None, None)]
    frames = client.get(f"/api/runs/{rid}/frames").json()["items"]
    assert [f["index"] for f in frames] == list(range(12))
    worst = client.get(f"/api/runs/{rid}/frames?order=worst&limit=1").json()["items"]
    assert worst[0]["index"] == 7 and worst[0]["abs_rel"] == pytest.approx(0.5, abs=1e-4)
    assert client.get(f"/api/runs/{rid}/queries").status_code == 422  # a depth run has no queries
    assert client.get(f"/api/runs/{ids[('lpr', 'inter', 'V-02')]}/frames").status_code == 422


@pytest.mark.parametrize("bad", ["nope", "..%2F..%2Fetc%2Fpasswd", "a" * 200, "%00"])
def test_unknown_or_hostile_run_ids_are_404(client, bad):
    r = client.get(f"/api/runs/{bad}")
    assert r.status_code == 404, (bad, r.status_code)


def test_submap_thumbnail_is_a_picture_from_above(client):
    r = client.get("/api/sequences/V-01/submaps/5/topdown?size=128")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (128, 128, 3)
    lit = (img.max(axis=2) > 0).mean()
    assert 0.05 < lit < 0.95, f"{lit:.0%} of the picture has points"
    assert client.get("/api/sequences/V-01/submaps/99999/topdown").status_code == 404
    assert client.get("/api/sequences/V-01/submaps/5/topdown?size=5000").status_code == 422


def test_the_eval_page_is_served(client):
    r = client.get("/eval")
    assert r.status_code == 200 and "/static/eval.js" in r.text


@pytest.mark.slow
def test_a_query_is_drawn_in_the_paired_3d_view(sample_root, evaluation_runs, tmp_path):
    folder, ids = evaluation_runs
    rid = ids[("lpr", "inter", "V-02")]
    ds = open_dataset(sample_root)
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}", runs=folder), dataset=ds)
    scene = app.state.ctx.scene
    try:
        with InProcessServer(app) as srv:
            worst = httpx.get(f"{srv.url}/api/runs/{rid}/queries?limit=1").json()["items"][0]
            pairing = pair(srv.url)
            code = pairing.code
            body = {"run": rid, "stamp": worst["stamp"]}
            assert httpx.put(f"{srv.url}/api/scene/{code}/retrieval", json=body).json()["views"] == 0

            async def run() -> list[dict]:
                url = srv.url.replace("http://", "ws://") + f"/viser/p/{code}"
                headers = pairing.headers
                async with websockets.connect(
                    url, subprotocols=[PROTOCOL], max_size=None, additional_headers=headers
                ) as ws:
                    await ws.send(camera_message())
                    await _drain_until(ws, lambda m: m.get("name") == READY_NODE)
                    r = await asyncio.to_thread(httpx.put, f"{srv.url}/api/scene/{code}/retrieval", json=body)
                    assert r.status_code == 200 and r.json() == {"views": 1, "lines": len(worst["retrieved"])}
                    seen = await _drain_until(ws, lambda m: m.get("name") == RETRIEVAL_NODE)
                    view = next(s for s in scene.sessions.values() if s.code == code)
                    selected.append((view.sequence.name, view.index))
                    return seen

            selected: list[tuple[str, int]] = []

            messages = asyncio.run(run())
            bad = httpx.put(f"{srv.url}/api/scene/{code}/retrieval", json={"run": rid, "stamp": "0.0"})
            assert bad.status_code == 404 and "no counted query 0.0" in bad.json()["detail"]
    finally:
        stop(app)
    lines = next(m for m in messages if m.get("name") == RETRIEVAL_NODE)
    assert lines["type"] == "LineSegmentsMessage"
    colours = lines["props"]["colors"].reshape(-1, 2, 3)
    points = lines["props"]["points"].astype(np.float64).reshape(-1, 2, 3)
    n = len(worst["retrieved"])
    assert len(points) == n + 1 and tuple(colours[n, 0]) == RETRIEVAL_NEAREST, "and one to the true nearest place"
    nearest_m = np.linalg.norm(points[n, 1, :2] - points[n, 0, :2])
    assert abs(nearest_m - worst["nearest_positive_m"]) < 0.05, "as far as the card says"
    colours, points = colours[:n], points[:n]
    assert np.allclose(points[:, 0], points[0, 0], atol=0.05), "every line starts at the query"
    lengths = np.linalg.norm(points[:, 1, :2] - points[:, 0, :2], axis=1)  # LPR measures in x, y
    assert np.allclose(lengths, [r["distance_m"] for r in worst["retrieved"]], atol=0.05), "and ends at a retrieval"
    expected = [RETRIEVAL_COLOURS[r["correct"]] for r in worst["retrieved"]]
    assert [tuple(c[0]) for c in colours] == expected, "green for correct, red for wrong, in rank order"
    # the frame nearest the query submap became the 3D view's selection
    seq = ds.sequences["V-02"]
    assert selected == [("V-02", seq.nearest_frame(seq.submaps[worst["index"]].t))]


async def _drain_until(ws, wanted, timeout: float = PATIENCE_S) -> list[dict]:
    seen: list[dict] = []
    deadline = time.monotonic() + timeout
    while True:
        frame = await asyncio.wait_for(ws.recv(), max(0.1, deadline - time.monotonic()))
        for m in decode(frame, arrays=True):
            seen.append(m)
            if wanted(m):
                return seen

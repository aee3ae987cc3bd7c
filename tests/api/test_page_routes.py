"""The routes the QA page's annotator tools stand on: the pixel readout, the error view, the colour bar,
undo from the store, duplicate flags, the release preview, and the 3D pairing's shared settings."""

from __future__ import annotations

import uuid

import cv2
import numpy as np
import pytest

from tests.utils.server import InProcessServer, auth, local_client
from wildcross_viewer.config import Settings
from wildcross_viewer.dataset import open_dataset
from wildcross_viewer.render.images import ERROR_LEAK, ERROR_MISS, depth_palette, error_colour
from wildcross_viewer.serve import build_app, stop


@pytest.fixture()
def tokens(app):
    store = app.state.ctx.store
    return {role: store.add_annotator(f"{role}-1", role)[1] for role in ("annotator", "reviewer")}


@pytest.fixture(scope="module")
def seq(sample_root):
    return open_dataset(sample_root).sequences["V-01"]


def test_the_pixel_readout_reads_every_source(client, seq):
    depth, truth, normals = seq.load_depth(0), seq.load_depth_gt(0), seq.load_normals(0)
    v, u = (int(x[len(x) // 2]) for x in np.nonzero((depth > 0) & (truth > 0) & np.any(normals != 0, axis=-1)))
    r = client.get(f"/api/sequences/V-01/frames/0/pixel?u={u}&v={v}&method=ghpr")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["depth"]["shipped"] == pytest.approx(float(depth[v, u]))
    assert body["depth"]["truth"] == pytest.approx(float(truth[v, u]))
    assert body["normal"]["shipped"] == pytest.approx(normals[v, u].tolist(), abs=1e-4)
    raw = client.get("/api/sequences/V-01/frames/0/annotation?method=ghpr&style=raw").content
    made = cv2.imdecode(np.frombuffer(raw, np.uint8), cv2.IMREAD_UNCHANGED).astype(np.float64) / 1000
    vs, us = np.nonzero(made > 0)
    at = len(vs) // 3
    r = client.get(f"/api/sequences/V-01/frames/0/pixel?u={us[at]}&v={vs[at]}&method=ghpr").json()
    assert r["depth"]["on_demand"] == pytest.approx(made[vs[at], us[at]], abs=1e-3), "the picture's own value"
    empty = np.argwhere(depth == 0)[0]
    none = client.get(f"/api/sequences/V-01/frames/0/pixel?u={empty[1]}&v={empty[0]}").json()
    assert none["depth"]["shipped"] is None and none["depth"]["on_demand"] is None, "no method asked: none read"
    assert client.get("/api/sequences/V-01/frames/3/pixel?u=1&v=1").json()["depth"]["truth"] is None
    for bad, says in (("u=192&v=0", "outside the 192×144 image"), ("u=0&v=144", "outside the 192×144 image"),
                      ("u=-1&v=0", "u: Input should be greater than or equal to 0"),
                      ("u=a&v=0", "u: Input should be a valid integer"), ("v=3", "u: Field required"),
                      ("u=1&v=1&gamma=0.5", "gamma: Input should be less than or equal to -0.000001"),
                      ("u=1&v=1&gamma=-5", "gamma: Input should be greater than or equal to -1"),
                      ("u=1&v=1&method=nope", "nope")):  # fmt: skip
        r = client.get(f"/api/sequences/V-01/frames/0/pixel?{bad}")
        assert r.status_code == 422, (bad, r.text)
        detail = r.json()["detail"]
        text = detail if isinstance(detail, str) else "; ".join(f"{d['loc'][-1]}: {d['msg']}" for d in detail)
        assert says in text, (bad, text)


def test_the_error_view_colours_leaks_and_misses(client, seq):
    r = client.get("/api/sequences/V-01/frames/0/error?of=shipped")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    rgb = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    expected, figures = error_colour(seq.load_depth(0), seq.load_depth_gt(0))
    assert np.array_equal(rgb, expected)
    assert (rgb == ERROR_MISS).all(axis=-1).any()
    stats = client.get("/api/sequences/V-01/frames/0/error/stats?of=shipped").json()
    assert stats == pytest.approx(figures)
    assert client.get("/api/sequences/V-01/frames/0/error/stats?of=annotation&gamma=-0.003").status_code == 200
    r = client.get("/api/sequences/V-01/frames/3/error")
    assert r.status_code == 404 and "no exact depth" in r.json()["detail"]
    assert client.get("/api/sequences/V-01/frames/0/error?of=elsewhere").status_code == 422


def test_error_colour_by_hand():
    truth = np.array([[10.0, 10.0, 10.0, 10.0, 0.0, 70.0, 70.0]], np.float32)
    depth = np.array([[10.0, 12.0, 9.5, 0.0, 5.0, 70.5, 0.0]], np.float32)
    image, figures = error_colour(depth, truth)
    assert tuple(image[0, 5]) != ERROR_LEAK, "right beyond 60 m: no leak"
    assert tuple(image[0, 6]) == (0, 0, 0), "truth beyond 60 m left empty: no miss (annotations stop at 60 m)"
    assert tuple(image[0, 0]) == (200, 200, 200), "right: grey"
    assert tuple(image[0, 1]) == ERROR_LEAK, "20 % behind: a leak"
    assert image[0, 2, 2] > image[0, 2, 0], "5 % nearer: bluish"
    assert tuple(image[0, 3]) == ERROR_MISS, "truth, no depth: a miss"
    assert tuple(image[0, 4]) == ERROR_LEAK, "depth where the truth sees nothing: a leak"
    assert figures["leak"] == pytest.approx(2 / 5) and figures["miss"] == pytest.approx(1 / 4)


def test_the_colour_bar_is_the_palette(client):
    bar = cv2.imdecode(np.frombuffer(client.get("/api/palette/depth").content, np.uint8), cv2.IMREAD_COLOR)
    assert bar.shape == (12, 256, 3) and np.array_equal(bar[5, :, ::-1], depth_palette())
    assert client.get("/api/palette/depth?width=100000").status_code == 422
    v = client.get("/api/vocabulary").json()
    assert v["depth_max_m"] == 60 and set(v["error_colours"]) == {"nearer", "right", "farther", "leak", "miss"}


def test_undo_finds_your_newest_open_flag_and_duplicates_are_refused(client, tokens, app):
    me = client.get("/api/me", headers=auth(tokens["annotator"])).json()
    ids = []
    for frame in (1, 2):
        body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": frame, "reason": "other", "note": "n"}
        assert client.post("/api/flags", json=body, headers=auth(tokens["annotator"])).status_code == 201
        ids.append(body["id"])
    page = client.get(f"/api/flags?created_by={me['id']}&status=open&limit=1").json()
    assert [f["id"] for f in page["flags"]] == [ids[1]] and page["flags"][0]["created_by_name"] == "annotator-1"
    # The same frame and reason again: refused, naming the flag that is there; a retry of the same id is not.
    again = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 2, "reason": "other"}
    r = client.post("/api/flags", json=again, headers=auth(tokens["reviewer"]))
    assert r.status_code == 409 and "already has an open flag “Other”" in r.json()["detail"], r.text  # its label
    assert r.json()["current"]["id"] == ids[1]
    retry = {"id": ids[1], "sequence": "V-01", "frame_start": 2, "reason": "other", "note": "n"}
    assert client.post("/api/flags", json=retry, headers=auth(tokens["annotator"])).status_code == 200
    inside = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 2, "frame_end": 3, "reason": "other"}
    assert client.post("/api/flags", json=inside, headers=auth(tokens["annotator"])).status_code == 201, (
        "a range only partly covered is a flag of its own"
    )
    other_reason = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 2, "reason": "misaligned"}
    assert client.post("/api/flags", json=other_reason, headers=auth(tokens["annotator"])).status_code == 201
    assert client.get("/api/flags?sequence=V-01").json()["total"] == 4


def test_the_release_preview_counts_without_storing(client, tokens, app):
    assert client.get("/api/releases/preview").json() == {"count": 0}
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 3, "frame_end": 5, "reason": "other"}
    client.post("/api/flags", json=body, headers=auth(tokens["annotator"]))
    client.post(f"/api/flags/{body['id']}/reviews", json={"decision": "confirm"}, headers=auth(tokens["reviewer"]))
    assert client.get("/api/releases/preview?sequence=V-01").json() == {"count": 3}
    assert client.get("/api/releases/preview?sequence=V-02").json() == {"count": 0}
    assert client.get("/api/releases/preview?reason=other&reason=glare").json() == {"count": 3}
    assert app.state.ctx.store.releases() == []
    r = client.get("/api/releases/preview?sequence=" + "x" * 100)
    assert r.status_code == 422


@pytest.fixture()
def live(sample_root, tmp_path):
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.sqlite3'}"))
    store = app.state.ctx.store
    token = store.add_annotator("alice", "annotator")[1]
    with InProcessServer(app) as server:
        yield server, token, app.state.ctx.scene
    stop(app)


def test_the_pairing_takes_a_new_token_and_settings(live):
    import httpx

    server, token, scene = live
    r = httpx.post(f"{server.url}/api/scene/pair")
    code, page = r.json()["code"], {"X-WCV-Page": r.json()["page_secret"]}
    with httpx.Client(base_url=server.url, timeout=30) as c:
        r = c.put(f"/api/scene/{code}/token", headers={**auth(token), **page})
        assert r.status_code == 200 and r.json()["name"] == "alice" and scene.hub.token(code) == token
        assert c.put(f"/api/scene/{code}/token", headers=page).json()["name"] is None, "forgotten: reads only"
        assert scene.hub.token(code) is None, "the 3D view no longer flags as alice"
        assert c.put(f"/api/scene/{code}/token", headers={**auth("wrong"), **page}).status_code == 401
        # The code alone (it travels in URLs) cannot swap whose token the view flags with.
        for headers in ({}, {"X-WCV-Page": "guess"}):
            r = c.put(f"/api/scene/{code}/token", headers={**auth(token), **headers})
            assert r.status_code == 403 and "only the page that paired" in r.json()["detail"]
        assert scene.hub.token(code) is None
        assert c.put("/api/scene/unknown-code-123/token", headers=page).status_code == 404
        good = {"method": "ghpr", "gamma": -0.002}
        assert c.put(f"/api/scene/{code}/annotation", json=good).json() == {"views": 0}
        for bad in ({"method": "nope"}, {"method": "ghpr", "gamma": 0.5}, {"method": "x" * 100}, {"gamma": -1}):
            assert c.put(f"/api/scene/{code}/annotation", json=bad).status_code == 422, bad


def test_forgetting_works_where_reads_need_a_token(sample_root, tmp_path):
    """Served beyond loopback (reads need a token), forgetting the token still reaches the 3D view."""
    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.db'}", host="0.0.0.0"))
    try:
        token = app.state.ctx.store.add_annotator("alice", "annotator")[1]
        client = local_client(app)
        r = client.post("/api/scene/pair", headers=auth(token))
        code, page = r.json()["code"], {"X-WCV-Page": r.json()["page_secret"]}
        assert app.state.ctx.scene.hub.token(code) == token
        r = client.put(f"/api/scene/{code}/token", headers=page)
        assert r.status_code == 200 and r.json()["name"] is None
        assert app.state.ctx.scene.hub.token(code) is None
    finally:
        stop(app)


def test_the_first_visitor_waits_for_no_route_building(sample_root, tmp_path, monkeypatch):
    """FastAPI analyses each route's parameters and makes its schemas on the first request; ``serve`` does
    that before it gives out the address (``warm_routes``), so the first page load is as quick as the next."""
    from pydantic import TypeAdapter

    from wildcross_viewer.serve import warm_routes

    built: list[object] = []
    original = TypeAdapter.__init__

    def counting(self, *args, **kwargs):
        built.append(args[0] if args else kwargs.get("type"))
        original(self, *args, **kwargs)

    def first_requests(warm: bool) -> int:
        app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / f'qa-{warm}.sqlite3'}"), with_3d=False)
        if warm:
            warm_routes(app)
        built.clear()
        monkeypatch.setattr(TypeAdapter, "__init__", counting)
        with local_client(app) as client:
            for path in ("/", "/api/sequences", "/api/vocabulary", "/api/sequences/V-01/frames?limit=5"):
                assert client.get(path).status_code == 200, path
        monkeypatch.setattr(TypeAdapter, "__init__", original)
        return len(built)

    assert first_requests(warm=False) > 0, "FastAPI builds nothing on the first request: the warm-up is moot"
    assert first_requests(warm=True) == 0, "schemas made while answering the first requests"


def test_what_start_up_made_is_kept_out_of_the_collector_s_full_passes(sample_root, tmp_path):
    """``serve`` freezes its start-up heap: a full garbage collection, which the first burst of requests
    would otherwise set off, no longer walks the dataset's index, the schemas and the libraries (the 50
    first requests of a team waited 0.16–0.3 s for it)."""
    import gc

    from wildcross_viewer.serve import settle_heap, warm_routes

    app = build_app(Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'qa.sqlite3'}"), with_3d=False)
    warm_routes(app)
    walked = len(gc.get_objects())  # what a full pass walks now
    try:
        settle_heap()
        assert gc.get_freeze_count() > walked // 2
        assert len(gc.get_objects()) < walked // 20, "a full pass still walks what start-up made"
    finally:
        gc.unfreeze()

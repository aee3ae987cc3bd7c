"""Every route of the REST API through FastAPI's test client, on the committed sample."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import uuid

import cv2
import matplotlib as mpl
import matplotlib.colors as mcolors
import numpy as np
import pytest

from tests.utils.server import auth, local_client
from wildcross_viewer.api.app import create_app
from wildcross_viewer.config import Settings
from wildcross_viewer.dataset import open_dataset


def _png(data: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None
    return img


@pytest.fixture()
def tokens(app):
    store = app.state.ctx.store
    return {role: store.add_annotator(f"{role}-1", role)[1] for role in ("annotator", "reviewer", "admin")}


@pytest.fixture(scope="module")
def ds(sample_root):
    return open_dataset(sample_root)


def test_health_and_sequences(client, tokens, sample_root):
    assert client.get("/api/health").json() == {"status": "ok"}, "without a token: the status only"
    h = client.get("/api/health", headers=auth(tokens["annotator"])).json()
    assert h["status"] == "ok" and h["sequences"] == 4 and h["database"].startswith("sqlite")
    seqs = client.get("/api/sequences").json()
    assert [s["name"] for s in seqs] == ["V-01", "V-02", "V-03", "V-04"]
    v1 = client.get("/api/sequences/V-01").json()
    assert v1["frames"] == 107 and v1["camera"]["width"] == 192 and v1["has_depth"] and v1["problems"] == []


def test_frames_pages(client, ds):
    page = client.get("/api/sequences/V-02/frames?offset=10&limit=5").json()
    assert page["total"] == 47 and [f["index"] for f in page["frames"]] == [10, 11, 12, 13, 14]
    f = page["frames"][0]
    seq = ds["V-02"]
    assert f["stamp"] == seq.frames[10].stamp
    np.testing.assert_allclose(f["position"], seq.frames[10].T_world_cam[:3, 3])
    assert set(f["files"]) >= {"rgb", "depth", "normals"} and "depth_gt" in f["files"], "truth every 10th"
    assert "depth_gt" not in page["frames"][1]["files"]


def test_frame_pages_read_in_pieces_make_the_whole_list_kept_or_not(client, sample_root, tmp_path):
    whole = client.get("/api/sequences/V-01/frames?limit=10000").json()
    assert whole["total"] == len(whole["frames"]) == 107 and whole["offset"] == 0
    pieces = [client.get(f"/api/sequences/V-01/frames?offset={k}&limit=10").json() for k in range(0, 110, 10)]
    assert [f for p in pieces for f in p["frames"]] == whole["frames"]
    assert [p["offset"] for p in pieces] == list(range(0, 110, 10)) and {p["total"] for p in pieces} == {107}
    past = client.get("/api/sequences/V-01/frames?offset=500").json()
    assert past["frames"] == [] and past["total"] == 107 and past["offset"] == 500
    # A server with no room to keep frame lists makes each anew: the same answers.
    settings = Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'other.db'}", listing_cache_bytes=0)
    unkept = local_client(create_app(settings))
    assert unkept.get("/api/sequences/V-01/frames?limit=10000").json() == whole
    assert unkept.get("/api/sequences/V-01/frames?offset=30&limit=7").json() == pieces[3] | {
        "offset": 30,
        "frames": whole["frames"][30:37],
    }
    assert len(unkept.app.state.ctx.listings) == 0 and len(client.app.state.ctx.listings) == 1


def test_rgb_is_the_file_and_has_an_etag(client, ds):
    r = client.get("/api/sequences/V-01/frames/4/rgb")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    assert r.content == ds["V-01"].rgb_path(4).read_bytes()
    again = client.get("/api/sequences/V-01/frames/4/rgb", headers={"If-None-Match": r.headers["etag"]})
    assert again.status_code == 304 and again.content == b""
    small = client.get("/api/sequences/V-01/frames/4/rgb?format=jpeg&width=96")
    assert small.headers["content-type"] == "image/jpeg" and _png(small.content).shape == (72, 96, 3)


def test_depth_styles(client, ds):
    seq = ds["V-01"]
    raw = _png(client.get("/api/sequences/V-01/frames/6/depth?style=raw").content)
    assert raw.dtype == np.uint16
    np.testing.assert_allclose(raw / 1000.0, seq.load_depth(6), atol=1e-6)
    colour = _png(client.get("/api/sequences/V-01/frames/6/depth?style=color").content)[..., ::-1]
    d = seq.load_depth(6)
    cmap = mpl.colormaps.get_cmap("gist_ncar_r")  # what the dataset's visualise_depth_image.py does
    want = (cmap(mcolors.Normalize(vmin=0.0, vmax=60.0)(d))[..., :3] * 255).astype(np.uint8)
    want[d == 0] = 0
    np.testing.assert_array_equal(colour, want)
    overlay = _png(client.get("/api/sequences/V-01/frames/6/depth?style=overlay").content)[..., ::-1]
    rgb = seq.load_rgb(6)
    np.testing.assert_array_equal(overlay[d == 0], rgb[d == 0] // 2)
    truth = client.get("/api/sequences/V-01/frames/10/depth?style=raw&truth=true")
    assert truth.status_code == 200
    np.testing.assert_allclose(_png(truth.content) / 1000.0, seq.load_depth_gt(10), atol=1e-6)
    assert client.get("/api/sequences/V-01/frames/6/depth?truth=true").status_code == 404, "truth every 10th only"


def test_normals_styles(client, ds):
    raw = client.get("/api/sequences/V-03/frames/2/normals?style=raw")
    assert raw.content == ds["V-03"].path_of("normals", 2).read_bytes()
    colour = _png(client.get("/api/sequences/V-03/frames/2/normals").content)[..., ::-1]
    n = ds["V-03"].load_normals(2)
    valid = np.linalg.norm(n, axis=-1) > 0
    np.testing.assert_allclose(colour[valid] / 127.5 - 1, n[valid], atol=0.02)
    assert np.all(colour[~valid] == 0)


def test_on_demand_annotation_and_its_stats(client):
    r = client.get("/api/sequences/V-01/frames/10/annotation?method=ghpr&gamma=-0.003&style=raw")
    assert r.status_code == 200
    depth = _png(r.content)
    assert depth.dtype == np.uint16 and np.count_nonzero(depth) > 300
    stats = json.loads(r.headers["x-annotation-stats"])
    assert stats["gamma"] == -0.003 and stats["pixels_annotated"] == np.count_nonzero(depth)
    again = client.get("/api/sequences/V-01/frames/10/annotation/stats?method=ghpr&gamma=-0.003").json()
    assert again["pixels_annotated"] == stats["pixels_annotated"]
    naive = client.get("/api/sequences/V-01/frames/10/annotation/stats?method=naive").json()
    assert naive["pixels_annotated"] > stats["pixels_annotated"], "naive projection keeps the occluded points"
    # Frame 10 of the synthetic sample has truth: each annotation is scored against it.
    assert again["truth"]["inlier"] > 0.95 and again["truth"]["leak"] < 0.03
    assert naive["truth"]["leak"] > 5 * again["truth"]["leak"], "the truth score shows naive projection's leaks"
    assert again["truth"]["density"] == pytest.approx(stats["pixels_annotated"] / (144 * 192))
    assert "truth" not in stats, "the image's header carries the pipeline's stats only"
    no_truth = client.get("/api/sequences/V-01/frames/11/annotation/stats")
    assert no_truth.status_code == 200 and no_truth.json()["truth"] is None, "frame 11 has no truth"
    for style in ("color", "overlay", "normals"):
        assert _png(client.get(f"/api/sequences/V-01/frames/10/annotation?style={style}").content).shape == (
            144,
            192,
            3,
        )


def test_submaps(client, ds):
    listing = client.get("/api/sequences/V-04/submaps").json()
    assert len(listing) == 48
    np.testing.assert_allclose(listing[3]["T_world_submap"], ds["V-04"].submaps[3].T_world_submap)
    r = client.get("/api/sequences/V-04/submaps/3")
    pts = np.frombuffer(r.content, "<f4").reshape(-1, 4)
    assert int(r.headers["x-point-count"]) == len(pts)
    np.testing.assert_array_equal(pts, ds["V-04"].load_submap(3))


def test_reasons(client, tokens):
    reasons = client.get("/api/reasons").json()
    # keys 1–9, then the triage's reasons (no key), as the migrations made them
    assert [r["shortcut"] for r in reasons] == [*range(1, 10), None, None, None, None]
    body = {"code": "lens_flare", "label": "Lens flare"}
    assert client.post("/api/reasons", json=body, headers=auth(tokens["reviewer"])).status_code == 403
    assert client.post("/api/reasons", json=body, headers=auth(tokens["admin"])).status_code == 201
    assert "lens_flare" in [r["code"] for r in client.get("/api/reasons").json()]
    assert (
        client.post("/api/reasons", json={"code": "../x", "label": "x"}, headers=auth(tokens["admin"])).status_code
        == 422
    )


def test_flag_lifecycle(client, tokens):
    a, r = auth(tokens["annotator"]), auth(tokens["reviewer"])
    assert client.get("/api/me", headers=a).json()["role"] == "annotator"
    fid = str(uuid.uuid4())
    body = {"id": fid, "sequence": "V-01", "frame_start": 20, "frame_end": 22, "reason": "pose_jump", "note": "jump"}
    made = client.post("/api/flags", json=body, headers=a)
    assert made.status_code == 201
    flag = made.json()
    assert flag["stamp_start"] != flag["stamp_end"] and flag["version"] == 1 and flag["status"] == "open"
    retry = client.post("/api/flags", json=body, headers=a)
    assert retry.status_code == 200 and retry.json() == flag, "a retried POST is the same flag"
    other = client.post("/api/flags", json={**body, "frame_start": 1, "frame_end": 1}, headers=a)
    assert other.status_code == 409 and other.json()["current"]["frame_start"] == 20

    listed = client.get("/api/flags?sequence=V-01&frame=21").json()
    assert listed["total"] == 1 and listed["flags"][0]["id"] == fid
    assert client.get("/api/flags?status=confirmed").json()["total"] == 0

    moved = client.patch(f"/api/flags/{fid}", json={"version": 1, "frame_end": 25, "note": "longer"}, headers=a)
    assert moved.status_code == 200 and moved.json()["frame_end"] == 25 and moved.json()["version"] == 2
    stale = client.patch(f"/api/flags/{fid}", json={"version": 1, "note": "old"}, headers=a)
    assert stale.status_code == 409 and stale.json()["current"]["version"] == 2

    assert client.post(f"/api/flags/{fid}/reviews", json={"decision": "confirm"}, headers=a).status_code == 403
    rev = client.post(f"/api/flags/{fid}/reviews", json={"decision": "confirm", "comment": "agreed"}, headers=r)
    assert rev.status_code == 201 and rev.json()["flag"]["status"] == "confirmed"
    detail = client.get(f"/api/flags/{fid}").json()
    assert detail["reviews"][0]["comment"] == "agreed"
    log = client.get(f"/api/audit?entity_id={fid}").json()
    assert [e["action"] for e in log] == ["review", "refused", "update_rejected", "update", "create"]

    assert client.post("/api/releases", json={}, headers=a).status_code == 403
    made_rel = client.post("/api/releases", json={"sequences": ["V-01"]}, headers=r)
    assert made_rel.status_code == 201
    rel_id = made_rel.json()["id"]
    rel = client.get(f"/api/releases/{rel_id}").json()
    assert [f["index"] for f in rel["frames"]] == list(range(20, 26))
    canonical = json.dumps({"filter": rel["filter"], "frames": rel["frames"]}, sort_keys=True, separators=(",", ":"))
    assert hashlib.sha256(canonical.encode()).hexdigest() == rel["sha256"], "the checksum can be verified"
    rows = list(csv.DictReader(io.StringIO(client.get(f"/api/releases/{rel_id}?format=csv").text)))
    assert [int(x["index"]) for x in rows] == list(range(20, 26)) and rows[0]["reasons"] == "pose_jump"
    assert client.get("/api/releases").json()[0]["id"] == rel_id


def test_withdraw_is_an_annotator_status(client, tokens):
    a = auth(tokens["annotator"])
    fid = str(uuid.uuid4())
    client.post("/api/flags", json={"id": fid, "sequence": "V-02", "frame_start": 1, "reason": "other"}, headers=a)
    assert client.patch(f"/api/flags/{fid}", json={"version": 1, "status": "withdrawn"}, headers=a).status_code == 200
    assert client.patch(f"/api/flags/{fid}", json={"version": 2, "status": "confirmed"}, headers=a).status_code == 403


@pytest.mark.parametrize(
    "path",
    [
        "/api/sequences/V-99",
        "/api/sequences/V-99/frames",
        "/api/sequences/V-01/frames/107/rgb",
        "/api/sequences/V-01/frames/-1/depth",
        "/api/sequences/V-01/submaps/999",
        "/api/flags/not-a-flag",
        "/api/releases/12345",
    ],
)
def test_unknown_things_are_404_with_a_message(client, path):
    r = client.get(path)
    assert r.status_code == 404 and r.json()["detail"]


@pytest.mark.parametrize(
    "path",
    [
        "/api/sequences/..%2F..%2Fetc%2Fpasswd/frames",
        "/api/sequences/%2E%2E/frames/0/rgb",
        "/api/sequences/..%5C..%5Cwindows/frames/0/rgb",
        "/api/sequences/%2Fetc%2Fpasswd/frames/0/depth",
        "/api/sequences/V-01/frames/..%2F..%2F..%2Fpyproject.toml/rgb",
        "/api/sequences/V-01/frames/0/rgb?format=../../etc/passwd",
        "/api/sequences/V-01/frames/0/depth?style=/etc/passwd",
        "/api/releases/1?format=../../x",
        "/static/../pyproject.toml",
        "/static/%2e%2e/pyproject.toml",
        "/static/..%2Fpyproject.toml",
    ],
)
def test_path_traversal_reads_nothing_outside_the_dataset(client, path, monkeypatch, sample_root):
    import builtins
    from pathlib import Path

    opened = []
    real_open = builtins.open
    real_read = Path.read_bytes

    def spy_open(file, *args, **kwargs):
        opened.append(str(file))
        return real_open(file, *args, **kwargs)

    def spy_read(self):
        opened.append(str(self))
        return real_read(self)

    monkeypatch.setattr(builtins, "open", spy_open)
    monkeypatch.setattr(Path, "read_bytes", spy_read)
    r = client.get(path)
    assert 400 <= r.status_code < 500
    assert b"[tool.ruff]" not in r.content and b"root:" not in r.content
    root = str(sample_root.resolve())
    assert all(p.startswith(root) or "site-packages" in p for p in opened), opened


def test_malformed_bodies_are_422(client, tokens):
    a = auth(tokens["annotator"])
    good = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 1, "reason": "other"}
    for bad in (
        {**good, "id": "not-a-uuid"},
        {**good, "frame_start": -3},
        {**good, "frame_start": "three"},
        {**good, "extra": 1},
        {k: v for k, v in good.items() if k != "reason"},
        {**good, "frame_start": 500},
        {**good, "sequence": "V-99"},
        {**good, "frame_end": 0, "frame_start": 2},
    ):
        r = client.post("/api/flags", json=bad, headers=a)
        assert r.status_code == 422, (bad, r.text)
    assert (
        client.post("/api/flags", content=b"{not json", headers={**a, "Content-Type": "application/json"}).status_code
        == 422
    )
    unknown = client.post("/api/flags", json={**good, "reason": "gremlins"}, headers=a)
    assert unknown.status_code == 422 and "unknown reason 'gremlins'" in unknown.json()["detail"]
    assert client.patch(f"/api/flags/{good['id']}", json={"note": "no version"}, headers=a).status_code == 422
    assert client.get("/api/sequences/V-01/frames/1/annotation?gamma=0.5").status_code == 422
    assert client.get("/api/sequences/V-01/frames/1/annotation?method=magic").status_code == 422


def test_writes_need_a_token_and_the_right_role(client, tokens):
    body = {"id": str(uuid.uuid4()), "sequence": "V-01", "frame_start": 1, "reason": "other"}
    r = client.post("/api/flags", json=body)
    assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
    assert client.post("/api/flags", json=body, headers=auth("forged")).status_code == 401
    assert client.get("/api/me").status_code == 401
    assert client.post("/api/releases", json={}, headers=auth(tokens["annotator"])).status_code == 403


def test_reads_need_a_token_off_loopback_unless_public(sample_root, tmp_path):
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    closed = local_client(create_app(Settings(root=sample_root, db=db, host="0.0.0.0")))
    assert closed.get("/api/sequences").status_code == 401
    assert closed.get("/api/sequences/V-01/frames/0/rgb").status_code == 401
    assert closed.get("/api/flags").status_code == 401
    _, token = closed.app.state.ctx.store.add_annotator("a", "annotator")
    assert closed.get("/api/sequences", headers=auth(token)).status_code == 200
    public = local_client(create_app(Settings(root=sample_root, db=db, host="0.0.0.0", public_read=True)))
    assert public.get("/api/sequences").status_code == 200


def test_cors_is_closed_by_default(client, sample_root, tmp_path):
    pre = {"Origin": "https://evil.example", "Access-Control-Request-Method": "POST"}
    r = client.options("/api/flags", headers=pre)
    assert "access-control-allow-origin" not in r.headers
    assert (
        "access-control-allow-origin"
        not in client.get("/api/health", headers={"Origin": "https://evil.example"}).headers
    )
    opened = local_client(
        create_app(
            Settings(root=sample_root, db=f"sqlite:///{tmp_path / 'b.db'}", cors_origins=("https://lab.example",))
        )
    )
    ok = opened.options("/api/flags", headers={**pre, "Origin": "https://lab.example"})
    assert ok.headers["access-control-allow-origin"] == "https://lab.example"


def test_the_page_is_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "wildcross-viewer" in page.text
    assert client.get("/static/app.js").status_code == 200
    schema = client.get("/openapi.json").json()
    assert {
        "/api/flags",
        "/api/flags/{flag_id}",
        "/api/releases",
        "/api/sequences/{name}/frames/{i}/annotation",
    } <= set(schema["paths"])


def test_api_on_postgres(sample_root, postgres_url):
    app = create_app(Settings(root=sample_root, db=postgres_url))
    c = local_client(app)
    _, token = app.state.ctx.store.add_annotator("pg", "annotator")
    fid = str(uuid.uuid4())
    body = {"id": fid, "sequence": "V-03", "frame_start": 4, "reason": "misaligned"}
    assert c.post("/api/flags", json=body, headers=auth(token)).status_code == 201
    assert c.post("/api/flags", json=body, headers=auth(token)).status_code == 200
    assert c.patch(f"/api/flags/{fid}", json={"version": 1, "note": "x"}, headers=auth(token)).json()["version"] == 2
    assert c.get("/api/health", headers=auth(token)).json()["database"].startswith("postgresql")
    app.state.ctx.store.close()

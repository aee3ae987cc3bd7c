"""Work shared out, through the API as a team uses it, on SQLite and PostgreSQL: jobs cut by a reviewer (a
range, a sequence, the top suspects) and leased to annotators; frames marked fine or flagged; a quiet
holder's lease back in the pool; agreement (Cohen's κ) between two copies; progress; and a "fixed" recorded
with the frame's triage score and the variant's error stats."""

from __future__ import annotations

import shutil
import time
import uuid

import pytest

from tests.utils.server import auth, local_client
from wildcross_viewer.config import Settings
from wildcross_viewer.qa import TriageInput
from wildcross_viewer.serve import build_app
from wildcross_viewer.triage.run import dataset_key


@pytest.fixture()
def served(sample_root, db_url):
    app = build_app(Settings(root=sample_root, db=db_url), with_3d=False)
    store = app.state.ctx.store
    people = (("ann", "annotator"), ("bea", "annotator"), ("cy", "annotator"), ("rev", "reviewer"))
    tokens = {name: auth(store.add_annotator(name, role)[1]) for name, role in people}
    yield local_client(app), tokens, app
    store.close()


def _job(client, who, **body):
    r = client.post("/api/jobs", json=body, headers=who)
    assert r.status_code == 201, r.text
    return r.json()


def _flag(client, who, frame, reason="occlusion_leak", sequence="V-01"):
    body = {"id": str(uuid.uuid4()), "sequence": sequence, "frame_start": frame, "reason": reason}
    return client.post("/api/flags", json=body, headers=who)


def _frames(client, who, job_id):
    return client.get(f"/api/jobs/{job_id}/frames", headers=who).json()


def test_a_reviewer_cuts_a_job_and_its_annotator_works_through_it(served):
    client, t, _ = served
    job = _job(client, t["rev"], sequence="V-01", frame_start=2, frame_end=6, assignees=["ann"])
    assert job["frames"] == 5 and job["kind"] == "range" and job["name"] == "V-01 frames 2–6"
    assert [(s["seat"], s["holder"], s["seen"]) for s in job["slots"]] == [(1, "ann", 0)]
    assert client.post("/api/jobs", json={"sequence": "V-01"}, headers=t["ann"]).status_code == 403
    assert [j["id"] for j in client.get("/api/jobs?mine=true", headers=t["ann"]).json()] == [job["id"]]
    assert client.get("/api/jobs?mine=true", headers=t["bea"]).json() == []

    page = _frames(client, t["ann"], job["id"])
    assert page["seat"] == 1 and page["total"] == 5 and page["seen"] == 0
    assert [f["frame"] for f in page["frames"]] == [2, 3, 4, 5, 6] and {f["verdict"] for f in page["frames"]} == {None}
    fine = client.post(f"/api/jobs/{job['id']}/fine", json={"sequence": "V-01", "frame": 2}, headers=t["ann"])
    assert fine.status_code == 200 and fine.json()["seen"] == 1 and fine.json()["frames"][0]["verdict"] == "fine"
    flag = _flag(client, t["ann"], 3).json()  # flagged with the page's keys: seen in the job too
    page = _frames(client, t["ann"], job["id"])
    assert page["seen"] == 2 and page["frames"][1]["verdict"] == "flagged"
    assert page["frames"][1]["reasons"] == ["occlusion_leak"]
    withdrawn = client.patch(f"/api/flags/{flag['id']}", json={"version": 1, "status": "withdrawn"}, headers=t["ann"])
    assert withdrawn.status_code == 200
    page = _frames(client, t["ann"], job["id"])
    assert page["seen"] == 1 and page["frames"][1]["verdict"] is None, "an undone flag no longer counts"
    assert client.get(f"/api/jobs/{job['id']}").json()["slots"][0]["seen"] == 1

    outside = client.post(f"/api/jobs/{job['id']}/fine", json={"sequence": "V-01", "frame": 10}, headers=t["ann"])
    assert outside.status_code == 422 and "not one of job" in outside.json()["detail"]
    theirs = client.post(f"/api/jobs/{job['id']}/fine", json={"sequence": "V-01", "frame": 4}, headers=t["bea"])
    assert theirs.status_code == 409 and "hold no copy" in theirs.json()["detail"]
    assert client.post(f"/api/jobs/{job['id']}/lease", headers=t["bea"]).status_code == 409, "no copy is free"


def test_looked_fine_answers_what_the_jobs_frame_list_says_of_that_frame(served):
    client, t, _ = served
    job = _job(client, t["rev"], sequence="V-01", frame_start=2, frame_end=6, assignees=["ann"])
    flag = _flag(client, t["ann"], 3).json()

    def fine(frame):
        r = client.post(f"/api/jobs/{job['id']}/fine", json={"sequence": "V-01", "frame": frame}, headers=t["ann"])
        assert r.status_code == 200, r.text
        return r.json()

    said, listed = fine(3), _frames(client, t["ann"], job["id"])
    assert said["frames"] == [listed["frames"][1]] and said["offset"] == 1
    assert said["frames"][0]["verdict"] == "flagged" and said["frames"][0]["reasons"] == ["occlusion_leak"]
    assert said["seen"] == listed["seen"] == 1, "a frame flagged and marked fine is seen once"
    withdrawn = {"version": flag["version"], "status": "withdrawn"}
    assert client.patch(f"/api/flags/{flag['id']}", json=withdrawn, headers=t["ann"]).status_code == 200
    said, listed = fine(3), _frames(client, t["ann"], job["id"])
    assert said["frames"] == [listed["frames"][1]] and said["frames"][0]["verdict"] == "fine"
    assert said["frames"][0]["reasons"] == [] and fine(6)["seen"] == 2


def test_jobs_of_a_sequence_and_of_the_top_suspects_and_what_is_refused(served):
    client, t, app = served
    whole = _job(client, t["rev"], sequence="V-02")
    assert whole["frames"] == len(app.state.ctx.dataset.sequences["V-02"].frames) and whole["kind"] == "sequence"
    assert whole["slots"][0]["holder"] is None, "no assignee: in the pool"
    assert [j["id"] for j in client.get("/api/jobs?pool=true").json()] == [whole["id"]]
    seq = app.state.ctx.dataset.sequences["V-01"]
    scores = {4: 0.9, 7: 0.95, 9: 0.2, 12: 0.7}
    app.state.ctx.store.put_triage(dataset_key(app.state.ctx.dataset.root), "k", [
        TriageInput(sequence="V-01", frame=i, stamp=seq.frames[i].stamp, score=v, signals={"edge_alignment": v},
                    reasons=["misaligned"]) for i, v in scores.items()])  # fmt: skip
    top = _job(client, t["rev"], suspects=2, min_score=0.5, copies=2)
    assert top["kind"] == "suspects" and len(top["slots"]) == 2
    assert [f["frame"] for f in _frames(client, t["rev"], top["id"])["frames"]] == [7, 4], "worst first"

    bad = [
        ({}, 422, "which frames"),
        ({"sequence": "V-01", "frame_start": 5, "frame_end": 9999}, 422, "not in V-01"),
        ({"sequence": "V-09"}, 404, "no sequence"),
        ({"sequence": "V-01", "assignees": ["nobody"]}, 422, "no annotator 'nobody'"),
        ({"sequence": "V-01", "assignees": ["ann", "ann"]}, 422, "named twice"),
        ({"suspects": 3, "frame_start": 1}, 422, "not several"),
        ({"sequence": "V-01", "lease_s": 0}, 422, ""),
    ]
    for body, status, said in bad:
        r = client.post("/api/jobs", json=body, headers=t["rev"])
        assert r.status_code == status and said in str(r.json()["detail"]), (body, r.text)


def test_a_quiet_holder_loses_the_job_back_to_the_pool(served):
    client, t, _ = served
    job = _job(client, t["rev"], sequence="V-01", frame_start=0, frame_end=3, assignees=["ann"], lease_s=1)
    assert job["slots"][0]["holder"] == "ann" and job["slots"][0]["expires_at"]
    client.post(f"/api/jobs/{job['id']}/fine", json={"sequence": "V-01", "frame": 0}, headers=t["ann"])
    time.sleep(1.2)  # longer than the lease: ann has gone quiet
    now = client.get(f"/api/jobs/{job['id']}").json()
    assert now["slots"][0]["holder"] is None and now["slots"][0]["seen"] == 1, "back in the pool, marks kept"
    assert job["id"] in [j["id"] for j in client.get("/api/jobs?pool=true").json()]
    assert client.get("/api/jobs?mine=true", headers=t["ann"]).json() == []
    late = client.post(f"/api/jobs/{job['id']}/fine", json={"sequence": "V-01", "frame": 1}, headers=t["ann"])
    assert late.status_code == 409 and "lease ran out" in late.json()["detail"]
    taken = client.post(f"/api/jobs/{job['id']}/lease", headers=t["bea"])
    assert taken.status_code == 200 and taken.json()["slots"][0]["holder"] == "bea"
    log = client.get(f"/api/audit?entity_id={job['id']}").json()
    took = next(e for e in log if e["action"] == "take_job")
    assert took["actor"] == "bea" and took["before"]["holder"] is not None, "who lost it is in the log"

    held = _job(client, t["rev"], sequence="V-01", frame_start=0, frame_end=1, assignees=["cy"])
    assert client.post(f"/api/jobs/{held['id']}/lease", headers=t["ann"]).status_code == 409
    left = client.delete(f"/api/jobs/{held['id']}/lease", headers=t["cy"])
    assert left.status_code == 200 and left.json()["slots"][0]["holder"] is None, "given back"
    assert client.post(f"/api/jobs/{held['id']}/lease", headers=t["ann"]).json()["slots"][0]["holder"] == "ann"


def test_two_copies_give_agreement_and_kappa_per_reason(served):
    client, t, _ = served
    job = _job(client, t["rev"], sequence="V-03", frame_start=0, frame_end=9, assignees=["ann", "bea"])
    jid = job["id"]

    def fine(who, frames):
        for f in frames:
            r = client.post(f"/api/jobs/{jid}/fine", json={"sequence": "V-03", "frame": f}, headers=t[who])
            assert r.status_code == 200, r.text

    assert _flag(client, t["ann"], 0, sequence="V-03").status_code == 201
    assert _flag(client, t["ann"], 1, sequence="V-03").status_code == 201
    fine("ann", range(2, 10))
    second = _flag(client, t["bea"], 0, sequence="V-03")  # the same as ann's open flag: not stored twice…
    assert second.status_code == 409
    assert _frames(client, t["bea"], jid)["frames"][0]["verdict"] == "flagged", "…but bea's verdict is recorded"
    assert _flag(client, t["bea"], 2, reason="misaligned", sequence="V-03").status_code == 201
    fine("bea", [1, *range(3, 10)])

    a = client.get(f"/api/jobs/{jid}/agreement").json()
    assert a["jobs"] == [jid] and a["frames"] == 10 and a["agreed"] == 8 and a["share"] == pytest.approx(0.8)
    kappa = {k["reason"]: k for k in a["kappa"]}
    assert kappa["occlusion_leak"]["kappa"] == pytest.approx((0.9 - 0.74) / 0.26)
    assert kappa["occlusion_leak"]["both"] == 1 and kappa["occlusion_leak"]["either"] == 1
    assert kappa["misaligned"]["kappa"] == pytest.approx(0.0)
    assert [(d["frame"], d["said"]) for d in a["disagreements"]] == [
        (1, {"ann": ["occlusion_leak"], "bea": []}),
        (2, {"ann": [], "bea": ["misaligned"]}),
    ]
    assert client.get("/api/agreement").json()["frames"] == 10

    p = client.get("/api/progress").json()
    row = next(s for s in p["sequences"] if s["sequence"] == "V-03")
    assert row["seen"] == 10 and row["flagged"] == 3 and row["confirmed"] == 0
    assert row["seen_share"] == pytest.approx(10 / row["frames"])
    people = {x["annotator"]: x for x in p["annotators"]}
    assert people["ann"]["frames"] == 10 and people["ann"]["frames_per_hour"] > 0
    assert people["ann"]["agreement"] == pytest.approx(0.8) and people["ann"]["compared"] == 10
    assert p["timeline"]["bucket"] == "hour" and sum(p["timeline"]["reasons"]["occlusion_leak"]) == 2
    assert p["agreement"]["frames"] == 10


@pytest.fixture(scope="module")
def with_variant(sample_root, tmp_path_factory):
    """A copy of the sample whose V-04 has a variant ``fixB`` remaking frame 10 (which has exact depth)."""
    root = tmp_path_factory.mktemp("variant") / "sample"
    shutil.copytree(sample_root, root)
    from wildcross_viewer.dataset import open_dataset

    seq = open_dataset(root).sequences["V-04"]
    folder = root / "V-04" / "depth_fixB"
    folder.mkdir()
    shutil.copy(seq.path_of("depth", 10), folder / seq.path_of("depth", 10).name)
    return root


def test_fixed_is_recorded_with_the_triage_score_and_the_variants_error(with_variant, db_url):
    app = build_app(Settings(root=with_variant, db=db_url), with_3d=False)
    client, store = local_client(app), app.state.ctx.store
    ann, rev = (auth(store.add_annotator(n, r)[1]) for n, r in (("ann", "annotator"), ("rev", "reviewer")))
    seq = app.state.ctx.dataset.sequences["V-04"]
    assert seq.variants == ["fixB"]
    store.put_triage(dataset_key(with_variant), "k", [TriageInput(sequence="V-04", frame=10, stamp=seq.frames[10].stamp,
                     score=0.83, signals={"edge_alignment": 0.83}, reasons=["misaligned"])])  # fmt: skip
    flag = _flag(client, ann, 10, sequence="V-04").json()
    done = client.post(f"/api/flags/{flag['id']}/reviews", json={"decision": "fixed"}, headers=rev)
    assert done.status_code == 201, done.text
    (frame,) = done.json()["evidence"]["frames"]
    assert frame["frame"] == 10 and frame["triage"] == {"score": 0.83, "reasons": ["misaligned"]}
    error = frame["variants"]["fixB"]["error"]
    stats = client.get("/api/sequences/V-04/frames/10/error/stats?of=variant&variant=fixB").json()
    assert error["median_abs_rel"] == pytest.approx(stats["median_abs_rel"]) and error["leak"] == stats["leak"]
    assert frame["shipped_error"]["median_abs_rel"] == pytest.approx(stats["median_abs_rel"]), "the same file"
    assert client.get(f"/api/flags/{flag['id']}").json()["reviews"][0]["evidence"]["variants"] == ["fixB"]
    other = _flag(client, ann, 20, sequence="V-04").json()  # no variant there: the triage's score only, if any
    plain = client.post(f"/api/flags/{other['id']}/reviews", json={"decision": "fixed"}, headers=rev).json()
    assert plain["evidence"]["variants"] == [] and plain["evidence"]["frames"][0]["triage"] is None
    store.close()

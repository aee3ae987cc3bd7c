"""The QA page as an annotator and a reviewer use it, in Chromium at 1440×900 on the bundled sample:
what is on screen is one frame, failed requests say so beside their field, the keyboard works wherever
the focus is, and reviewers see only the actions a flag's state allows (items 1–4 of the page's issue);
then zoom, readout, the error view, the flags along the slider, keyboard review, duplicates and empty
releases, links and the favicon (5–9, 12). The 3D view's part (10) and the failure browser (11) are in
``test_qa_page_3d.py``."""

from __future__ import annotations

import json
import os
import re
import shutil
import time
import uuid
from dataclasses import dataclass
from urllib.parse import quote

import cv2
import httpx
import numpy as np
import pytest

from tests.utils.browser import wait_until
from tests.utils.server import Server
from wildcross_viewer.dataset import open_dataset
from wildcross_viewer.qa import QAStore
from wildcross_viewer.qa.lifecycle import RULES

VIEWPORT = {"width": 1440, "height": 900}
SHOT_DIR = "WILDCROSS_SCREENSHOTS"  # set to a folder to keep the screenshots the tests take


@dataclass
class Site:
    server: Server
    db: str
    tokens: dict[str, str]


@pytest.fixture()
def site(sample_root, tmp_path):
    """The sample served (no 3D view) with a QA database of its own: an annotator, two reviewers."""
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    store = QAStore(db)
    tokens = {name: store.add_annotator(name, role)[1] for name, role in
              (("ann", "annotator"), ("rev", "reviewer"), ("eve", "reviewer"))}  # fmt: skip
    store.close()
    with Server(sample_root, db, extra=["--no-3d"]) as server:
        yield Site(server, db, tokens)


VISIBLE_IMAGES = "[...document.querySelectorAll('#views figure:not([hidden]) img')]"


def open_page(browser, server, token: str | None = None, hash_: str = ""):
    page = browser.new_page(viewport=VIEWPORT)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(server.url + "/")
    if token:
        page.evaluate(f"localStorage.setItem('wcv-token', {token!r})")
    if token or hash_:
        page.goto(server.url + "/" + hash_)
        page.reload()
    wait_until(page, "/^frame \\d+ \\//.test(document.querySelector('#frame-label').textContent)")
    if token:
        wait_until(page, "!document.querySelector('#who').textContent.startsWith('not signed in')")
    page.errors = errors  # type: ignore[attr-defined]
    return page


# The page at rest: the frame asked for last is on screen, with its on-demand panel.
SETTLED = (
    "((l, a) => l.dataset.frame === l.dataset.target"
    " && a.dataset.state === 'shown' && a.dataset.frame === l.dataset.frame)"
    "(document.querySelector('#frame-label'), document.querySelector('#img-annotation'))"
)


def shown_frame(page) -> int:
    return int(page.get_attribute("#frame-label", "data-frame"))


def api(server, token: str | None = None) -> httpx.Client:
    return httpx.Client(base_url=server.url, timeout=30, headers={"Authorization": f"Bearer {token}"} if token else {})


def make_flag(client: httpx.Client, frame: int, reason: str = "other", sequence: str = "V-01", **kw) -> dict:
    body = {"id": str(uuid.uuid4()), "sequence": sequence, "frame_start": frame, "reason": reason, **kw}
    r = client.post("/api/flags", json=body)
    assert r.status_code == 201, r.text
    return r.json()


def keep_shot(page, name: str) -> None:
    folder = os.environ.get(SHOT_DIR)
    if folder:
        page.screenshot(path=f"{folder}/{name}.png", full_page=True)


# What every picture and the label say about themselves, every animation frame: the test reads the log.
RECORDER = """() => {
  window.__mixed = []; window.__seen = new Set(); window.__samples = 0;
  const look = () => {
    const label = document.querySelector('#frame-label');
    const want = [label.dataset.sequence, label.dataset.frame].join('/');
    window.__seen.add(want);
    window.__samples++;
    for (const img of document.querySelectorAll('#views figure:not([hidden]) img')) {
      const mine = [img.dataset.sequence, img.dataset.frame].join('/');
      const src = img.getAttribute('src') || '';
      const srcFrame = (src.match(/frames\\/(\\d+)\\//) || [])[1];
      // what is painted: a shown picture is decoded and is the one its src names (not the previous one)
      const painted = img.dataset.state !== 'shown'
        || (img.complete && img.naturalWidth > 0 && img.currentSrc.endsWith(src));
      if (mine !== want || (src && srcFrame !== img.dataset.frame) || !painted)
        window.__mixed.push({ label: want, img: img.id, mine, srcFrame, painted });
    }
    if (!window.__stopRecording) requestAnimationFrame(look);
  };
  requestAnimationFrame(look);
}"""


# ---------------------------------------------------------------------------------------------- 1
def test_playing_and_stepping_never_show_mixed_frames(browser, site):
    page = open_page(browser, site.server)
    page.evaluate(RECORDER)
    page.locator("#frame-label").click()
    page.keyboard.press(" ")  # play
    # It goes on by itself (as fast as the panels are ready: on a busy machine that takes longer).
    wait_until(page, "Number(document.querySelector('#frame-label').dataset.frame) >= 3")
    page.keyboard.press(" ")  # pause
    wait_until(page, "document.querySelector('#play').getAttribute('aria-label') === 'play'")
    wait_until(page, SETTLED)  # a step in flight when it paused lands first
    playing_to = shown_frame(page)
    for _ in range(8):  # stepping faster than the panels load
        page.keyboard.press("ArrowRight")
    wait_until(page, f"document.querySelector('#frame-label').dataset.frame === '{playing_to + 8}'")
    for _ in range(3):
        page.keyboard.press("ArrowLeft")
    wait_until(page, f"document.querySelector('#frame-label').dataset.frame === '{playing_to + 5}'")
    wait_until(page, "document.querySelector('#img-annotation').dataset.state === 'shown'")
    page.evaluate("window.__stopRecording = true")
    mixed = page.evaluate("window.__mixed.slice(0, 5)")
    seen = page.evaluate("window.__seen.size")
    samples = page.evaluate("window.__samples")
    # At least the frames it played (0–3) and the two it was stepped to: how many of the frames stepped
    # past show on the way depends on how fast the panels load.
    assert samples > 50 and seen >= 6, f"it played and stepped through frames ({seen} seen in {samples} samples)"
    assert not mixed, f"a panel showed another frame than the label: {mixed}"
    images = page.evaluate(f"{VISIBLE_IMAGES}.map(i => [i.id, i.dataset.frame, i.dataset.state])")
    assert {frame for _, frame, _ in images} == {str(playing_to + 5)}, images
    assert all(state in ("shown", "empty") for _, _, state in images), images
    assert not page.errors


# ---------------------------------------------------------------------------------------------- 2
def test_a_bad_gamma_is_said_beside_the_field_and_cleared_by_a_good_one(browser, site):
    page = open_page(browser, site.server)
    wait_until(page, "document.querySelector('#img-annotation').naturalWidth > 0")
    page.fill("#gamma", "0.5")
    page.press("#gamma", "Enter")
    wait_until(page, "document.querySelector('#gamma-error').textContent.includes('negative')")
    assert page.get_attribute("#img-annotation", "data-state") == "failed"
    assert "annotating" not in page.inner_text("#ann-stats"), "no 'annotating…' that never ends"
    for text in (page.inner_text("#status"), page.inner_text("#gamma-error")):
        assert "{" not in text and "422" not in text, f"no raw JSON: {text!r}"
    keep_shot(page, "gamma-error")
    page.fill("#gamma", "-0.003")
    page.press("#gamma", "Enter")
    wait_until(page, "document.querySelector('#img-annotation').dataset.state === 'shown'")
    wait_until(page, "document.querySelector('#gamma-error').textContent === ''")
    assert "γ -0.003" in page.inner_text("#ann-stats")
    # Every failed request says so beside what it is about: flagging without a token, a refused token.
    page.locator("#frame-label").click()
    page.keyboard.press("2")
    wait_until(page, "document.querySelector('#flag-error').textContent.includes('token')")
    page.fill("#token", "not-a-token")
    page.click("text=use token")
    wait_until(page, "document.querySelector('#token-error').textContent.includes('refused')")
    assert not page.errors


# ---------------------------------------------------------------------------------------------- 3
def test_shortcuts_work_whatever_has_the_focus_except_text_fields(browser, site):
    page = open_page(browser, site.server)
    page.click("#range-flag")  # focus on the range checkbox
    page.click("#range-flag")
    page.keyboard.press("ArrowRight")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '1'")
    page.focus("#frame")  # the slider: one frame per key, not the slider's own step on top
    page.keyboard.press("ArrowRight")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '2'")
    time.sleep(0.5)
    assert shown_frame(page) == 2
    page.click("#next")  # a button, then space: play (not the button's click too)
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '3'")
    page.keyboard.press(" ")
    wait_until(page, "document.querySelector('#play').getAttribute('aria-label') === 'pause'")
    page.keyboard.press(" ")
    wait_until(page, "document.querySelector('#play').getAttribute('aria-label') === 'play'")
    wait_until(page, SETTLED)  # the frame it paused on is shown (a step in flight may still land)
    page.focus("#method")  # a select
    page.keyboard.press("?")
    wait_until(page, "!document.querySelector('#keymap').hidden")
    keys = page.inner_text("#keymap-table")
    for expected in ("next frame", "play / pause", "next flagged frame", "confirm", "undo"):
        assert expected in keys
    page.keyboard.press("Escape")
    wait_until(page, "document.querySelector('#keymap').hidden")
    at = shown_frame(page)
    page.click("#note")  # typing a note keeps its keys
    page.keyboard.type("n 2 ?")
    assert page.input_value("#note") == "n 2 ?"
    assert shown_frame(page) == at and page.locator("#keymap").is_hidden()
    assert not page.errors


# ---------------------------------------------------------------------------------------------- 4
def test_reviewers_are_offered_only_what_each_state_allows(browser, site):
    ann, eve = api(site.server, site.tokens["ann"]), api(site.server, site.tokens["eve"])
    states = {}
    for k, state in enumerate(("open", "withdrawn", "confirmed", "rejected", "fixed")):
        f = make_flag(ann, 10 + k)
        if state == "withdrawn":
            assert ann.patch(f"/api/flags/{f['id']}", json={"version": 1, "status": "withdrawn"}).status_code == 200
        elif state != "open":
            decision = {"confirmed": "confirm", "rejected": "reject", "fixed": "fixed"}[state]
            assert eve.post(f"/api/flags/{f['id']}/reviews", json={"decision": decision}).status_code == 201
        states[10 + k] = state
    page = open_page(browser, site.server, site.tokens["rev"])
    wait_until(page, "document.querySelectorAll('#flags tbody tr').length === 5")
    for frame, state in states.items():  # each row found by what a person reads in it: its frame
        row = page.locator("#flags tbody tr").filter(has=page.locator("a", has_text=re.compile(f"^{frame}$")))
        offered = sorted(row.locator("td:last-child button").all_inner_texts())
        allowed = sorted(a for a, r in RULES.items() if state in r.from_states and "reviewer" in r.who)
        assert offered == allowed, f"{state}: offered {offered}, the life cycle allows {allowed}"
        assert state in row.inner_text(), "the state in words"
    # A button does what it says, and the row then offers what the new state allows.
    row = page.locator("#flags tbody tr").filter(has=page.locator("a", has_text=re.compile("^11$")))  # withdrawn
    row.locator("button", has_text="reopen").click()
    row.and_(page.locator("tr[data-status=open]")).wait_for()
    assert sorted(row.locator("td:last-child button").all_inner_texts()) == ["confirm", "fixed", "reject"]
    assert not page.errors
    # The maker sees only what an owner may do: withdraw their own open flags (editing is the API's).
    own = open_page(browser, site.server, site.tokens["ann"])
    wait_until(own, "document.querySelectorAll('#flags tbody tr').length === 5")
    offered = {r.locator("td:nth-child(3)").inner_text(): sorted(r.locator("td:last-child button").all_inner_texts())
               for r in own.locator("#flags tbody tr").all()}  # fmt: skip
    assert offered == {"10": ["withdraw"], "11": ["withdraw"], "12": [], "13": [], "14": []}, offered
    ann.close()
    eve.close()


# ---------------------------------------------------------------------------------------------- 5
def test_zoom_and_pan_are_linked_and_the_readout_reads_the_files(browser, site, sample_root):
    seq = open_dataset(sample_root).sequences["V-01"]
    depth, truth = seq.load_depth(0), seq.load_depth_gt(0)
    normals = seq.load_normals(0)
    vs, us = np.nonzero((depth > 0) & (truth > 0) & np.any(normals != 0, axis=-1))
    k = len(vs) // 2
    u, v = int(us[k]), int(vs[k])
    h, w = depth.shape
    page = open_page(browser, site.server)
    wait_until(page, "document.querySelector('#img-depth').dataset.state === 'shown'")
    box = page.locator("#img-depth").bounding_box()
    page.mouse.move(box["x"] + (u + 0.5) * box["width"] / w, box["y"] + (v + 0.5) * box["height"] / h)
    try:
        wait_until(page, f"(d => d.u === '{u}' && d.v === '{v}')(document.querySelector('#readout').dataset)")
    except TimeoutError:
        raise AssertionError(f"no readout of ({u}, {v}); it says {page.inner_text('#readout')!r}") from None
    text = page.inner_text("#readout")
    metres = re.findall(r"(shipped|on demand|truth) ([\d.]+) m", text)
    values = {k: float(x) for k, x in metres}
    assert values["shipped"] == pytest.approx(float(depth[v, u]), rel=1e-3), text
    assert values["truth"] == pytest.approx(float(truth[v, u]), rel=1e-3), text
    assert f"({normals[v, u][0]:.2f}, {normals[v, u][1]:.2f}, {normals[v, u][2]:.2f})" in text, text
    crosses = page.locator(".viewport .cross:not([hidden])")
    assert crosses.count() >= 5, "the pixel is marked on every panel"

    # The wheel zooms every panel about the cursor, a drag pans them all, a double-click resets.
    page.mouse.wheel(0, -600)
    wait_until(page, "Number(document.querySelector('#views').dataset.zoom) > 2")
    # Zoomed in, the readout is of the pixel under the cursor: the one the panels' transform puts there.
    x, y = box["x"] + 0.55 * box["width"], box["y"] + 0.45 * box["height"]
    page.mouse.move(x, y)
    tx, ty, scale = (
        float(n) for n in re.findall(r"-?[\d.]+", page.evaluate("document.querySelector('#img-depth').style.transform"))
    )
    want_u = int(((0.55 - tx / 100) / scale) * w)
    want_v = int(((0.45 - ty / 100) / scale) * h)
    wait_until(page, f"(d => d.u === '{want_u}' && d.v === '{want_v}')(document.querySelector('#readout').dataset)")
    transforms = page.evaluate(f"{VISIBLE_IMAGES}.map(i => i.style.transform)")
    assert len(set(transforms)) == 1 and "scale" in transforms[0], transforms
    page.mouse.down()
    page.mouse.move(box["x"] + 20, box["y"] + 20, steps=5)
    page.mouse.up()
    panned = page.evaluate(f"{VISIBLE_IMAGES}.map(i => i.style.transform)")
    assert len(set(panned)) == 1 and panned[0] != transforms[0], "panned together"
    # zoomed in, the point under the cursor still reads the same pixel
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.dblclick(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    wait_until(page, "Number(document.querySelector('#views').dataset.zoom) === 1")
    keep_shot(page, "readout")

    # The colour bar is the server's palette, 0 to 60 m.
    assert page.evaluate("document.querySelector('#colour-bar').naturalWidth") == 256
    ticks = page.locator("#colour-ticks span").all_inner_texts()
    assert ticks[0] == "0" and ticks[-1] == "60"
    png = httpx.get(site.server.url + "/api/palette/depth").content
    bar = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    from wildcross_viewer.render.images import depth_palette

    assert np.array_equal(bar[0, :, ::-1], depth_palette()), "the bar draws the palette's 256 levels"
    assert not page.errors


# ---------------------------------------------------------------------------------------------- 6
def canvas_colours(page, selector: str) -> dict[str, int]:
    """How many pixels of the picture are each of the error view's colours (read through a canvas)."""
    return page.evaluate(
        """(sel) => {
      const img = document.querySelector(sel);
      const c = document.createElement('canvas');
      c.width = img.naturalWidth; c.height = img.naturalHeight;
      const g = c.getContext('2d'); g.drawImage(img, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      const out = { leak: 0, miss: 0, other: 0 };
      for (let k = 0; k < d.length; k += 4) {
        if (d[k] === 255 && d[k + 1] === 0 && d[k + 2] === 255) out.leak++;
        else if (d[k] === 0 && d[k + 1] === 64 && d[k + 2] === 80) out.miss++;
        else if (d[k] + d[k + 1] + d[k + 2] > 0) out.other++;
      }
      return out;
    }""",
        selector,
    )


def test_the_error_view_and_where_the_truth_is(browser, site, sample_root):
    every = json.loads((sample_root / "sample.json").read_text())["spec"]["truth_every"]
    page = open_page(browser, site.server)
    wait_until(page, "document.querySelector('#img-error').dataset.state === 'shown'")
    counts = canvas_colours(page, "#img-error")
    assert counts["miss"] > 0 and counts["other"] > 0, counts
    assert page.get_attribute("#img-error", "data-frame") == "0"
    legend = page.inner_text("#error-legend")
    assert "leak" in legend and "miss" in legend and "nearer" in legend
    wait_until(page, "/leaks [\\d.]+ %/.test(document.querySelector('#error-stats').textContent)")
    # The shipped depth's error view, too.
    page.select_option("#error-of", "shipped")
    wait_until(page, "(document.querySelector('#img-error').getAttribute('src') || '').includes('of=shipped')")
    keep_shot(page, "error-view")
    # Where there is no truth, the panel says where there is.
    assert page.inner_text("#truth-every") == f"truth on every {every}th frame"
    page.locator("#frame-label").click()
    page.keyboard.press("ArrowRight")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '1'")
    for fig in ("#truth-fig", "#error-fig"):
        assert f"truth on every {every}th frame" in page.inner_text(f"{fig} .note")
    wait_until(page, "/points visible/.test(document.querySelector('#ann-stats').textContent)")
    assert f"no truth score here (truth on every {every}th frame)" in page.inner_text("#ann-stats")
    assert not page.errors


# ---------------------------------------------------------------------------------------------- 7
def test_flags_are_marked_on_the_slider_and_keys_jump_between_them(browser, site):
    ann, rev = api(site.server, site.tokens["ann"]), api(site.server, site.tokens["rev"])
    make_flag(ann, 5)
    confirmed = make_flag(ann, 20, reason="misaligned")
    assert rev.post(f"/api/flags/{confirmed['id']}/reviews", json={"decision": "confirm"}).status_code == 201
    make_flag(ann, 40, sequence="V-02")  # another sequence: not on this slider
    page = open_page(browser, site.server)
    wait_until(page, "document.querySelectorAll('#flag-marks .mark').length === 2")
    marks = page.evaluate(
        "[...document.querySelectorAll('#flag-marks .mark')]"
        ".map(m => [m.dataset.frame, m.dataset.status, getComputedStyle(m).backgroundColor])"
    )
    assert sorted((f, s) for f, s, _ in marks) == [("20", "confirmed"), ("5", "open")]
    assert len({c for _, _, c in marks}) == 2, "coloured by state"
    page.locator("#frame-label").click()
    for want in (5, 20):
        page.keyboard.press("n")
        wait_until(page, f"document.querySelector('#frame-label').dataset.frame === '{want}'")
    page.keyboard.press("p")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '5'")
    keep_shot(page, "marks")
    assert not page.errors
    ann.close()
    rev.close()


# ---------------------------------------------------------------------------------------------- 8
def test_reviewing_at_speed_with_the_keyboard_and_in_bulk(browser, site):
    ann = api(site.server, site.tokens["ann"])
    flags = [make_flag(ann, i, note=f"note {i}") for i in (3, 6, 9)]
    page = open_page(browser, site.server, site.tokens["rev"])
    wait_until(page, "document.querySelectorAll('#flags tbody tr').length === 3")
    first = page.locator("#flags tbody tr").first
    cells = first.locator("td").all_inner_texts()
    assert "ann" in cells, "who"
    assert any(re.search(r"just now|min ago", c) for c in cells), "when"
    assert "note 9" in cells, "the note (newest first)"
    page.locator("#frame-label").click()
    page.keyboard.press("j")  # the newest flag: frame 9
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '9'")
    page.keyboard.press("c")
    wait_until(page, f"document.querySelector('tr[data-flag=\"{flags[2]['id']}\"]').dataset.status === 'confirmed'")
    page.keyboard.press("j")
    page.keyboard.press("x")
    page.keyboard.press("j")
    page.keyboard.press("x")
    wait_until(page, "document.querySelector('#bulk-count').textContent === '2 selected'")
    page.keyboard.press("r")
    wait_until(page, "document.querySelectorAll('#flags tbody tr[data-status=rejected]').length === 2")
    colours = page.evaluate(
        "Object.fromEntries([...document.querySelectorAll('#flags .status')]"
        ".map(s => [s.textContent, getComputedStyle(s).color]))"
    )
    mark = page.evaluate("getComputedStyle(document.querySelector('.mark[data-status=confirmed]')).backgroundColor")
    assert colours["confirmed"] == mark, "one colour per state across the page"
    r, g, b = (int(x) for x in re.findall(r"\d+", colours["confirmed"])[:3])
    assert not (r > 180 and g < 130 and b < 130), f"confirmed is not red: {colours['confirmed']}"
    keep_shot(page, "review")
    assert not page.errors
    ann.close()


def test_undo_withdraws_your_newest_open_flag_even_after_a_reload(browser, site):
    page = open_page(browser, site.server, site.tokens["ann"], "#V-01/2")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '2'")
    page.locator("#frame-label").click()
    page.keyboard.press("2")
    wait_until(page, "document.querySelector('#frame-flags').textContent.includes('Misaligned')")
    make_flag(api(site.server, site.tokens["rev"]), 7)  # someone else's, newer: not mine to undo
    page.reload()
    wait_until(page, "document.querySelector('#frame-flags').textContent.includes('Misaligned')")
    page.locator("#frame-label").click()
    # A held key does not repeat a write: a repeated "u" withdraws nothing.
    page.evaluate("document.dispatchEvent(new KeyboardEvent('keydown', {key: 'u', repeat: true, bubbles: true}))")
    time.sleep(0.5)
    assert {f.status for f in QAStore(site.db, migrate=False).list_flags()[0]} == {"open"}
    page.keyboard.press("u")
    wait_until(page, "document.querySelector('#status').title.includes('withdrew your flag')")
    flags, _ = QAStore(site.db, migrate=False).list_flags()
    assert sorted((f.created_by_name, f.status) for f in flags) == [("ann", "withdrawn"), ("rev", "open")]
    assert not page.errors


# ---------------------------------------------------------------------------------------------- 9
def test_a_duplicate_flag_is_refused_and_an_empty_release_asked_about(browser, site):
    page = open_page(browser, site.server, site.tokens["rev"], "#V-01/4")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '4'")
    page.locator("#frame-label").click()
    page.keyboard.press("2")
    wait_until(page, "document.querySelector('#frame-flags').textContent.includes('Misaligned')")
    page.keyboard.press("2")
    wait_until(page, "document.querySelector('#flag-error').textContent.includes('already has an open flag')")
    store = QAStore(site.db, migrate=False)
    assert store.list_flags()[1] == 1, "no second flag"
    page.click("#release")
    wait_until(page, "!document.querySelector('#release-confirm').hidden")
    assert "0 frames" in page.inner_text("#release-confirm")
    page.click("#release-confirm >> text=cancel")
    assert store.releases() == []
    page.click("#release")
    page.click("#release-empty-yes")
    wait_until(page, "document.querySelector('#release-out').textContent.includes('0 frame(s)')")
    assert [r.count for r in store.releases()] == [0]
    store.close()
    assert not page.errors


# --------------------------------------------------------------------------------------------- 12
def _luminance(rgb: tuple[int, int, int]) -> float:
    def channel(c: int) -> float:
        c = c / 255
        return c / 12.92 if c <= 0.03928 else ((c + 0.055) / 1.055) ** 2.4

    r, g, b = (channel(c) for c in rgb)
    return 0.2126 * r + 0.7152 * g + 0.0722 * b


def test_links_are_readable_and_there_is_a_favicon(browser, site):
    page = open_page(browser, site.server)
    for selector in ("header a", "#scene-tab"):
        colour = page.evaluate(f"getComputedStyle(document.querySelector('{selector}')).color")
        background = page.evaluate("getComputedStyle(document.querySelector('header')).backgroundColor")
        fg = tuple(int(x) for x in re.findall(r"\d+", colour)[:3])
        bg = tuple(int(x) for x in re.findall(r"\d+", background)[:3])
        lighter, darker = sorted((_luminance(fg), _luminance(bg)), reverse=True)
        assert (lighter + 0.05) / (darker + 0.05) >= 4.5, f"{selector}: {colour} on {background}"
    icon = page.get_attribute("link[rel=icon]", "href")
    for path in (icon, "/favicon.ico"):
        r = httpx.get(site.server.url + path)
        assert r.status_code == 200 and r.headers["content-type"].startswith("image/svg+xml") and b"<svg" in r.content
    page.goto(site.server.url + "/eval")
    assert page.get_attribute("link[rel=icon]", "href") == icon
    assert not page.errors


def test_a_sequence_named_with_percent_signs_and_a_broken_address_load(browser, sample_root, tmp_path):
    root = tmp_path / "data"
    name = "V%2 b"  # a folder may be called anything: the address must carry it encoded
    shutil.copytree(sample_root / "V-02", root / name)
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    QAStore(db).close()
    with Server(root, db, extra=["--no-3d"]) as server:
        for hash_, want in ((f"#{quote(name, safe='')}/3", "3"), ("#%E0%A4%A/2", "0")):
            page = browser.new_page(viewport=VIEWPORT)
            errors: list[str] = []
            page.on("pageerror", lambda e, errors=errors: errors.append(str(e)))
            page.goto(server.url + "/" + hash_)
            wait_until(page, f"document.querySelector('#frame-label').dataset.frame === '{want}'")
            assert page.get_attribute("#frame-label", "data-sequence") == name
            page.locator("#frame-label").click()
            page.keyboard.press("ArrowRight")
            wait_until(page, f"document.querySelector('#frame-label').dataset.frame === '{int(want) + 1}'")
            assert page.evaluate("location.hash") == f"#{quote(name, safe='')}/{int(want) + 1}"
            assert not errors, errors
            page.close()

"""An hour on the QA page as an annotator and a reviewer, in Chromium at 1440×900 and 1024×768 on the bundled
sample: a refused token is no dead end, every flag action is on screen, keyboard review keeps the frame in
view, long notes neither widen nor push the page, the figures under a panel are of the frame on screen,
messages never move the panels; and the smaller things (a note for "Other", the duplicate's words, the audit's
words, a release previewed first, notes isolated, leaks alone in the error view)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from tests.browser.test_qa_page import api, keep_shot, make_flag, open_page
from tests.utils.browser import wait_until
from tests.utils.server import Server
from wildcross_viewer.qa import QAStore

SIZES = {"1440x900": {"width": 1440, "height": 900}, "1024x768": {"width": 1024, "height": 768}}
PANEL_TOPS = (
    "[...document.querySelectorAll('#views figure:not([hidden]) .viewport')].map(v => v.getBoundingClientRect().top)"
)
LABEL_READY = "/^frame \\d+ \\//.test(document.querySelector('#frame-label').textContent)"


@dataclass
class Site:
    server: Server
    db: str
    tokens: dict[str, str]


@pytest.fixture()
def site(sample_root, tmp_path):
    """The sample served (no 3D view) with a QA database of its own: an annotator, a reviewer, an admin."""
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    store = QAStore(db)
    tokens = {name: store.add_annotator(name, role)[1] for name, role in
              (("ann", "annotator"), ("rev", "reviewer"), ("ada", "admin"))}  # fmt: skip
    store.close()
    with Server(sample_root, db, extra=["--no-3d"]) as server:
        yield Site(server, db, tokens)


def new_page(browser, size="1440x900"):
    page = browser.new_page(viewport=SIZES[size])
    page.errors = []  # type: ignore[attr-defined]
    page.on("pageerror", lambda e: page.errors.append(str(e)))  # type: ignore[attr-defined]
    return page


def rect(page, selector: str) -> dict:
    return page.evaluate(f"(r => ({{x: r.x, y: r.y, w: r.width, h: r.height}}))"
                         f"(document.querySelector({selector!r}).getBoundingClientRect())")  # fmt: skip


# ---------------------------------------------------------------------------------------------- 1
def test_a_refused_token_reads_on_says_so_and_forget_recovers(browser, site):
    page = new_page(browser)
    page.goto(site.server.url + "/")
    page.evaluate("localStorage.setItem('wcv-token', 'mistyped-or-revoked')")
    page.reload()
    wait_until(page, LABEL_READY)  # the page loads: reads go on without the refused token
    assert page.locator("#sequence option").count() == 4 and page.locator("#method option").count() >= 2
    wait_until(page, "document.querySelector('#img-rgb').dataset.state === 'shown'")
    wait_until(page, "document.querySelector('#colour-bar').naturalWidth === 256")
    wait_until(page, "document.querySelector('#flags-more').textContent.includes('flag(s)')")
    said = page.inner_text("#token-error")
    assert "refused" in said and "reading without it" in said, said
    assert page.inner_text("#flags-error") == "", "reads do not fail"
    assert page.inner_text("#who").startswith("not signed in") or page.locator("#who").is_hidden()
    page.click("#forget")
    wait_until(page, "document.querySelector('#token-error').textContent === ''")
    assert page.inner_text("#who").startswith("not signed in")
    assert page.evaluate("localStorage.getItem('wcv-token')") is None

    # A token revoked while the page is open: the next read says so, and reading goes on.
    page.fill("#token", site.tokens["ann"])
    page.click("text=use token")
    wait_until(page, "document.querySelector('#who').textContent.includes('ann')")
    store = QAStore(site.db, migrate=False)
    store.revoke_annotator("ann")
    store.close()
    page.select_option("#f-status", "open")  # a read of the flags, with the now revoked token
    wait_until(page, "document.querySelector('#token-error').textContent.includes('refused')")
    wait_until(page, "document.querySelector('#flags-more').textContent.includes('flag(s)')")
    assert page.inner_text("#flags-error") == ""
    assert not page.errors, page.errors


def test_where_reads_need_a_token_a_good_one_recovers_the_page_at_once(browser, sample_root, tmp_path):
    db = f"sqlite:///{tmp_path / 'qa.sqlite3'}"
    store = QAStore(db)
    token = store.add_annotator("ann", "annotator")[1]
    store.close()
    with Server(sample_root, db, extra=["--no-3d", "--host", "0.0.0.0"]) as server:
        page = new_page(browser)
        page.goto(server.url + "/")
        page.evaluate("localStorage.setItem('wcv-token', 'mistyped')")
        page.reload()
        wait_until(page, "document.querySelector('#token-error').textContent.includes('refused')")
        wait_until(page, "document.querySelector('#status').title.includes('need a token')")
        page.fill("#token", token)
        page.click("text=use token")  # no reload: the page loads now
        wait_until(page, LABEL_READY)
        assert page.locator("#sequence option").count() == 4
        assert page.inner_text("#token-error") == ""
        # The pictures too (an <img> cannot send the token: they read through the cookie the token got).
        wait_until(page, "document.querySelector('#img-rgb').dataset.state === 'shown'")
        wait_until(page, "document.querySelector('#img-depth').dataset.state === 'shown'")
        page.click("#forget")
        page.reload()
        wait_until(page, "document.querySelector('#status').title.includes('need a token')")
        assert page.evaluate("document.querySelector('#img-rgb').dataset.state") != "shown"
        assert not page.errors, page.errors


# ---------------------------------------------------------------------------------------------- 2
@pytest.mark.parametrize("size", list(SIZES))
def test_every_flag_action_is_on_screen_without_sideways_scrolling(browser, site, size):
    ann, rev = api(site.server, site.tokens["ann"]), api(site.server, site.tokens["rev"])
    for k in range(6):
        f = make_flag(ann, 10 + k, note=f"note {k}: " + "the depth leaks through the trunk " * 6)
        if k % 3 == 1:
            assert rev.post(f"/api/flags/{f['id']}/reviews", json={"decision": "confirm"}).status_code == 201
    page = open_page(browser, site.server, site.tokens["ada"])  # an admin: the most actions per flag
    page.set_viewport_size(SIZES[size])
    wait_until(page, "document.querySelectorAll('#flags tbody tr').length === 6")
    page.click("#select-all")
    wait_until(page, "document.querySelectorAll('#bulk-actions button').length > 0")
    keep_shot(page, f"flags-{size}")
    width = page.evaluate("innerWidth")
    assert page.evaluate("document.documentElement.scrollWidth") <= width, "no sideways scrolling"
    aside = rect(page, "aside")
    assert page.evaluate("(a => a.scrollWidth <= a.clientWidth + 1)(document.querySelector('aside'))")
    buttons = page.evaluate(
        "[...document.querySelectorAll('#flags button, #bulk button')].map(b => {"
        " const r = b.getBoundingClientRect(); return {t: b.textContent, x: r.x, r: r.right, w: r.width}; })"
    )
    assert len(buttons) >= 6 * 2
    for b in buttons:
        assert b["w"] > 0 and b["x"] >= aside["x"] - 1 and b["r"] <= min(width, aside["x"] + aside["w"]) + 1, b
    cut = page.evaluate(
        "[...document.querySelectorAll('#flags tbody td:nth-child(7), #flags tbody td:nth-child(5)')]"
        ".filter(td => td.scrollWidth > td.clientWidth + 1).map(td => td.textContent)"
    )
    assert not cut, f"'when' and the state are not cut: {cut}"
    assert not page.errors, page.errors
    ann.close()
    rev.close()


# ---------------------------------------------------------------------------------------------- 3
IN_VIEW = """(() => {
  const row = document.querySelector('#flags tr.cursor').getBoundingClientRect();
  const box = document.querySelector('.table-scroll').getBoundingClientRect();
  return box.top - 1 <= row.top && row.bottom <= box.bottom + 1 && row.bottom <= innerHeight;
})()"""


def test_keyboard_review_keeps_the_frame_in_view(browser, site):
    ann = api(site.server, site.tokens["ann"])
    for i in range(36):
        make_flag(ann, i)
    page = open_page(browser, site.server, site.tokens["rev"])
    wait_until(page, "document.querySelectorAll('#flags tbody tr').length === 36")
    page.locator("#frame-label").click()
    height = page.evaluate("innerHeight")
    for k in range(30):  # newest first: frames 35, 34, …
        page.keyboard.press("j")
        wait_until(page, f"document.querySelector('#frame-label').dataset.frame === '{35 - k}'")
        assert page.evaluate("scrollY") == 0, "the page does not scroll"
        rgb = rect(page, "#img-rgb")
        assert rgb["y"] >= 0 and rgb["y"] + rgb["h"] <= height, f"the frame under review is in view: {rgb}"
        # The row is in view once what loads for the new frame (its flags, their history) has settled.
        wait_until(page, IN_VIEW)
    page.keyboard.press("c")
    wait_until(page, "document.querySelector('#flags tr.cursor').dataset.status === 'confirmed'")
    assert page.evaluate("scrollY") == 0
    assert not page.errors, page.errors
    ann.close()


# ---------------------------------------------------------------------------------------------- 4
def test_long_notes_are_clipped_with_more_and_counted(browser, site):
    ann = api(site.server, site.tokens["ann"])
    long_note = "x" * 3900  # one word: nothing to break it at
    make_flag(ann, 0, note=long_note)
    make_flag(ann, 0, reason="misaligned", note="short and sweet")
    page = open_page(browser, site.server, site.tokens["rev"])
    wait_until(page, "document.querySelectorAll('#flags tbody tr').length === 2")
    wait_until(page, "document.querySelectorAll('#frame-flags li[data-flag]').length === 2")
    assert page.evaluate("document.documentElement.scrollWidth") <= 1440
    assert page.evaluate("(a => a.scrollWidth <= a.clientWidth + 1)(document.querySelector('aside'))")
    item = page.locator("#frame-flags li[data-flag]").filter(has=page.locator("button.more"))
    assert item.count() == 1 and item.bounding_box()["height"] < 80, "one line and 'more'"
    flags_top = rect(page, "#flags")["y"] - rect(page, "aside")["y"]
    assert flags_top < 900, f"the table is not pushed down ({flags_top} px)"
    row = page.locator("#flags tbody tr").filter(has=page.locator("button.more"))
    assert row.bounding_box()["height"] < 90
    row.locator("button.more").click()
    wait_until(page, "document.querySelector('#flags .note-box.open') !== null")
    opened = page.locator("#flags .note-box.open .note-text")
    assert opened.inner_text() == long_note, "the whole note, opened in place"
    assert page.evaluate("document.documentElement.scrollWidth") <= 1440
    # The counter before the server's 4,000 limit, and the limit itself.
    page.fill("#note", "y" * 3990)
    wait_until(page, "document.querySelector('#note-count').textContent === '3990 / 4000'")
    page.focus("#note")
    page.keyboard.press("End")
    page.keyboard.type("z" * 20)
    assert len(page.input_value("#note")) == 4000
    assert page.inner_text("#note-count") == "4000 / 4000"
    keep_shot(page, "long-notes")
    assert not page.errors, page.errors
    ann.close()


# ---------------------------------------------------------------------------------------------- 5
CAPTIONS = """() => {
  window.__captions = []; window.__stopCaptions = false;
  const look = () => {
    const label = document.querySelector('#frame-label').dataset.frame;
    for (const id of ['ann-stats', 'error-stats']) {
      const c = document.getElementById(id);
      if (c.textContent.trim()) window.__captions.push({ id, label, frame: c.dataset.frame, text: c.textContent });
    }
    if (!window.__stopCaptions) requestAnimationFrame(look);
  };
  requestAnimationFrame(look);
}"""


def test_the_figures_under_a_panel_are_of_the_frame_on_screen(browser, site):
    page = open_page(browser, site.server)  # frame 0: it has the synthetic truth
    wait_until(page, "/vs truth: inlier/.test(document.querySelector('#ann-stats').textContent)")
    page.evaluate(CAPTIONS)
    page.locator("#frame-label").click()
    page.keyboard.press(" ")  # play: frames 1–9 have no truth
    wait_until(page, "Number(document.querySelector('#frame-label').dataset.frame) >= 4")
    page.keyboard.press(" ")
    wait_until(page, "document.querySelector('#play').getAttribute('aria-label') === 'play'")
    wait_until(page, "/points visible/.test(document.querySelector('#ann-stats').textContent)")
    page.evaluate("window.__stopCaptions = true")
    captions = page.evaluate("window.__captions")
    stale = [c for c in captions if "vs truth" in c["text"] and int(c["label"]) % 10 != 0]
    assert not stale, f"figures of a frame with truth under a frame without: {stale[:3]}"
    figures = [c for c in captions if any(w in c["text"] for w in ("points visible", "leaks "))]
    other = [c for c in figures if c["frame"] != c["label"]]
    assert figures and not other, f"figures of another frame than the label's: {other[:3]}"
    assert page.get_attribute("#ann-stats", "data-frame") == page.get_attribute("#frame-label", "data-frame")
    assert not page.errors, page.errors


# --------------------------------------------------------------------------------------------- 10
@pytest.mark.parametrize("size", list(SIZES))
def test_messages_have_a_fixed_place_that_never_moves_the_panels(browser, site, size):
    page = new_page(browser, size)
    page.goto(site.server.url + "/")
    wait_until(page, LABEL_READY)
    wait_until(page, "document.querySelector('#img-rgb').dataset.state === 'shown'")
    wait_until(page, "document.querySelector('#img-annotation').dataset.state === 'shown'")
    header = rect(page, "header")
    assert header["h"] <= 48, f"the header is one line: {header}"
    tops = page.evaluate("[...document.querySelectorAll('header > *')].filter(e => e.offsetParent)"
                         ".map(e => e.getBoundingClientRect().top)")  # fmt: skip
    assert max(tops) - min(tops) < 12, f"one line: {tops}"
    panels = page.evaluate(PANEL_TOPS)
    height = page.evaluate("innerHeight")
    full = page.evaluate(
        "[...document.querySelectorAll('#views figure:not([hidden])')]"
        ".filter(f => { const r = f.getBoundingClientRect(); return r.top >= 0 && r.bottom <= innerHeight; }).length"
    )
    assert full >= 4, f"{full} panels fully in view at {size}"
    keep_shot(page, f"layout-{size}")
    # Messages: a long one in the status line, a refused token beside its box.
    page.locator("#frame-label").click()
    page.keyboard.press("n")
    wait_until(page, "document.querySelector('#status').title.includes('no flagged frame')")
    page.fill("#token", "not-a-token-" + "x" * 40)
    page.click("text=use token")
    wait_until(page, "document.querySelector('#token-error').textContent.includes('refused')")
    page.evaluate("document.getElementById('status').textContent = 'a message ' + 'that goes on '.repeat(30)")
    after = page.evaluate(PANEL_TOPS)
    assert after == panels, "the panels did not move"
    assert rect(page, "header")["h"] == header["h"]
    assert page.evaluate("document.documentElement.scrollWidth") <= SIZES[size]["width"]
    keep_shot(page, f"messages-{size}")
    # A passing message goes away by itself (an error stays until something else is said).
    page.locator("#frame-label").click()
    page.keyboard.press("p")
    wait_until(page, "document.querySelector('#status').title.includes('no flagged frame before')")
    wait_until(page, "document.querySelector('#status').textContent === ''", timeout=60)
    assert height == page.evaluate("innerHeight") and not page.errors, page.errors


# ------------------------------------------------------------------------------------------- also
def test_other_needs_a_note_and_duplicates_and_withdrawals_are_said_in_words(browser, site):
    page = open_page(browser, site.server, site.tokens["ann"], "#V-01/3")
    wait_until(page, "document.querySelector('#frame-label').dataset.frame === '3'")
    page.locator("#frame-label").click()
    page.keyboard.press("9")  # Other, with no note
    wait_until(page, "document.querySelector('#flag-error').textContent.includes('needs a note')")
    store = QAStore(site.db, migrate=False)
    assert store.list_flags()[1] == 0, "not flagged"
    page.fill("#note", "the trunk's depth is doubled")
    page.locator("#frame-label").click()
    page.keyboard.press("9")
    wait_until(page, "document.querySelector('#frame-flags').textContent.includes('Other')")
    page.keyboard.press("1")
    wait_until(page, "document.querySelector('#frame-flags').textContent.includes('Occlusion leak')")
    page.keyboard.press("1")  # a duplicate: said with the reason's label
    wait_until(page, "document.querySelector('#flag-error').textContent.includes('already has an open flag')")
    said = page.inner_text("#flag-error")
    assert "Occlusion leak" in said and "occlusion_leak" not in said, said
    page.keyboard.press("u")  # undo: the history says "withdraw"
    wait_until(page, "document.querySelector('#frame-flags .st-withdrawn') !== null")
    wait_until(page, "/: withdraw/.test(document.querySelector('#frame-flags').textContent)")
    assert "update" not in page.inner_text("#frame-flags")
    store.close()
    assert not page.errors, page.errors


def test_a_release_is_previewed_before_it_is_made(browser, site):
    ann, rev = api(site.server, site.tokens["ann"]), api(site.server, site.tokens["rev"])
    for frame in (4, 8):
        f = make_flag(ann, frame, reason="misaligned")
        assert rev.post(f"/api/flags/{f['id']}/reviews", json={"decision": "confirm"}).status_code == 201
    page = open_page(browser, site.server, site.tokens["rev"])
    page.click("#release")
    wait_until(page, "!document.querySelector('#release-confirm').hidden")
    preview = page.inner_text("#release-confirm")
    assert "2 frame(s)" in preview and "frame 4" in preview and "frame 8" in preview, preview
    store = QAStore(site.db, migrate=False)
    assert store.releases() == [], "nothing made yet"
    page.click("#release-yes")
    wait_until(page, "document.querySelector('#release-out').textContent.includes('2 frame(s)')")
    assert [r.count for r in store.releases()] == [2]
    store.close()
    assert not page.errors, page.errors
    ann.close()
    rev.close()


def test_notes_are_isolated_from_the_text_around_them(browser, site):
    ann = api(site.server, site.tokens["ann"])
    make_flag(ann, 0, note="\u202eevil right-to-left override")
    page = open_page(browser, site.server)
    wait_until(page, "document.querySelectorAll('#flags tbody tr').length === 1")
    wait_until(page, "document.querySelectorAll('#frame-flags li[data-flag]').length === 1")
    for where in ("#flags tbody", "#frame-flags"):
        bidi = page.evaluate(
            f"(n => n && getComputedStyle(n).unicodeBidi)(document.querySelector('{where} .note-text'))"
        )
        assert bidi in ("isolate", "isolate-override", "plaintext"), f"{where}: {bidi}"
    assert not page.errors, page.errors
    ann.close()


def _colour_counts(png: bytes) -> dict[str, int]:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)
    near = lambda c: int((np.abs(img - np.array(c)).sum(axis=-1) < 40).sum())  # noqa: E731
    return {"miss": near((0, 64, 80)), "leak": near((255, 0, 255))}


def test_the_error_view_can_show_the_leaks_alone(browser, site):
    page = open_page(browser, site.server)
    page.select_option("#error-of", "shipped")
    wait_until(page, "(document.querySelector('#img-error').getAttribute('src') || '').includes('of=shipped')")
    wait_until(page, "document.querySelector('#img-error').dataset.state === 'shown'")
    before = _colour_counts(page.locator("#img-error").screenshot())
    assert before["miss"] > 0, before
    page.check("#leaks-only")
    page.evaluate("new Promise(done => requestAnimationFrame(() => requestAnimationFrame(done)))")  # painted
    after = _colour_counts(page.locator("#img-error").screenshot())
    assert after["miss"] == 0 and after["leak"] >= 0.9 * before["leak"], (before, after)
    keep_shot(page, "leaks-only")
    assert not page.errors, page.errors

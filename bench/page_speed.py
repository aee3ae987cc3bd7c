"""How fast the QA page is for a person, in Chromium on loopback with the 3D view live, on the sample.

    .venv/bin/python bench/page_speed.py [--steps 40] [--play-seconds 6] [--moves 40] [--no-3d]

Starts ``wildcross-viewer serve`` on the bundled sample (with its 3D view unless --no-3d) and drives Debian's
Chromium (software WebGL) at 1440×900. Prints:
  - first paint of ``/``: the browser's first contentful paint, and the first frame's panels on screen
    (target ≤ 1 s), in a fresh context (empty cache) of a browser already running, and in the first page of
    the just-started browser;
  - scrub: from each move of the dragged slider to the first paint where the preview under it shows that
    frame's label and both thumbnails (target p95 ≤ 50 ms), and how many full panels loaded meanwhile;
  - step: from the arrow key to the first paint where every visible panel shows the new frame (they are
    swapped together with the frame label), over frames never shown before; p50 and p95 (target ≤ 100 ms);
  - on-demand annotation of that new frame: from the same key to its picture on screen (target p95 ≤ 600
    ms);
  - play: frames shown per second while playing (target ≥ 5), and whether any panel disagreed with the
    label meanwhile;
  - γ drag: from each move of the γ slider to the first paint of an on-demand picture asked for at or after
    it (target p95 ≤ 250 ms), the wishes asked and sent (latest wins: stale ones are dropped unsent), and
    whether every caption shown was of the frame on screen and of the γ of the picture above it;
  - first load: the bytes that come over the wire for ``/`` (the 3D view's page and files included, as
    sent: compressed) and for ``/eval``.
Timing is taken in the page (performance.now()); the machine is shared, so run it twice.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the tests' helpers
from tests.utils.browser import CHROMIUM, WEBGL_FLAGS, wait_until
from tests.utils.server import Server
from wildcross_viewer.config import bundled_sample

# In the page: the time of each arrow key, and the first animation frame on which the label (and so every
# panel, swapped in the same task) shows the frame asked for, and the annotation's picture.
PROBE = """() => {
  window.__steps = [];
  document.addEventListener('keydown', (e) => {
    if (e.key !== 'ArrowRight') return;
    const want = String(Number(document.querySelector('#frame-label').dataset.frame) + 1);
    const step = { want, t0: performance.now(), shown: null, annotated: null };
    window.__steps.push(step);
    const look = () => {
      const now = performance.now();
      const label = document.querySelector('#frame-label'), ann = document.querySelector('#img-annotation');
      if (step.shown === null && label.dataset.frame === want) step.shown = now - step.t0;
      if (step.annotated === null && ann.dataset.frame === want && ann.dataset.state === 'shown')
        step.annotated = now - step.t0;
      if ((step.shown === null || step.annotated === null) && now - step.t0 < 10000) requestAnimationFrame(look);
    };
    requestAnimationFrame(look);
  }, true);
}"""

# Each move of the dragged frame slider: when the preview shows that frame's label and both thumbnails.
SCRUB = """() => {
  window.__scrub = [];
  document.querySelector('#frame').addEventListener('input', (e) => {
    const want = e.target.value, t0 = performance.now();
    const item = { want, ms: null };
    window.__scrub.push(item);
    const look = () => {
      const b = document.querySelector('#scrub-preview');
      const ok = b.dataset.frame === want
        && [...b.querySelectorAll('canvas')].every(c => c.dataset.frame === want && c.dataset.state === 'shown');
      if (ok) item.ms = performance.now() - t0;
      else if (performance.now() - t0 < 10000) requestAnimationFrame(look);
    };
    requestAnimationFrame(look);
  }, true);
}"""

# Each move of the γ slider: when an on-demand picture asked for at or after it is on screen; and what every
# caption said about itself meanwhile.
GAMMA = r"""() => {
  window.__gamma = []; window.__captionsOff = 0; window.__captionsSeen = 0;
  document.querySelector('#gamma-slider').addEventListener('input', () => {
    const asked = window.__onDemand.asked + 1, t0 = performance.now();  // this move's wish is the next one
    const item = { asked, ms: null };
    window.__gamma.push(item);
    const look = () => {
      const img = document.querySelector('#img-annotation');
      if (img.dataset.state === 'shown' && Number(img.dataset.asked) >= asked) item.ms = performance.now() - t0;
      else if (performance.now() - t0 < 10000) requestAnimationFrame(look);
    };
    requestAnimationFrame(look);
  }, true);
  const watch = () => {
    const label = document.querySelector('#frame-label').dataset.frame;
    const cap = document.querySelector('#ann-stats'), img = document.querySelector('#img-annotation');
    const g = (cap.textContent.match(/γ (-[\d.e-]+)/) || [])[1];
    const src = (img.getAttribute('src') || '').match(/gamma=(-[\d.e-]+)/);
    if (g) {
      window.__captionsSeen++;
      const same = !src || Math.abs(Number(g) / Number(src[1]) - 1) < 0.06;
      if (cap.dataset.frame !== label || !same) window.__captionsOff++;
    }
    if (!window.__stopGamma) requestAnimationFrame(watch);
  };
  requestAnimationFrame(watch);
}"""

# Gaps between the page's animation frames: a frame the browser takes long to make (the 3D view's redraw
# in software WebGL shares the page's renderer) delays everything the page shows.
FRAMES = """() => {
  window.__frames = [];
  const tick = (now) => { window.__frames.push(now); if (!window.__stopFrames) requestAnimationFrame(tick); };
  requestAnimationFrame(tick);
}"""

MIXED = """() => {
  window.__mixed = 0;
  const look = () => {
    const label = document.querySelector('#frame-label').dataset.frame;
    for (const img of document.querySelectorAll('#views figure:not([hidden]) img'))
      if (img.dataset.frame !== label) window.__mixed++;
    if (!window.__stopMixed) requestAnimationFrame(look);
  };
  requestAnimationFrame(look);
}"""


def pct(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100, method="inclusive")[q - 1] if len(values) > 1 else values[0]


def first_load(browser, url: str, ready: str) -> tuple[int, int, dict[str, int]]:
    """Bytes received (bodies as sent, and headers) while ``url`` loads until ``ready`` holds, by kind."""
    page = browser.new_page(viewport={"width": 1440, "height": 900})
    responses = []
    page.on("requestfinished", lambda request: responses.append(request))
    page.goto(url)
    wait_until(page, ready, timeout=180)
    time.sleep(2.0)  # the last files of the 3D view
    total, by_kind = 0, {}
    for request in responses:
        sizes = request.sizes()
        n = sizes["responseBodySize"] + sizes["responseHeadersSize"]
        total += n
        kind = "3D view" if "/viser/" in request.url else "page and API"
        by_kind[kind] = by_kind.get(kind, 0) + n
    page.close()
    return total, len(responses), by_kind


def first_paint(browser, url: str) -> tuple[float, float]:
    """The first contentful paint of ``url`` and the first frame's panels on screen, ms from navigation, in
    a fresh browser context (nothing cached, a new connection) of a browser already running."""
    context = browser.new_context(viewport={"width": 1440, "height": 900})
    page = context.new_page()
    page.goto(url)
    wait_until(page, "performance.getEntriesByName('wcv-first-frame').length > 0", timeout=180)
    # The paint entry is delivered once the frame is presented, which can be after the mark above.
    contentful = "performance.getEntriesByType('paint').find(e => e.name === 'first-contentful-paint')"
    wait_until(page, f"Boolean({contentful})", timeout=60)
    fcp = page.evaluate(f"{contentful}.startTime")
    frame = page.evaluate("performance.getEntriesByName('wcv-first-frame')[0].startTime")
    context.close()
    return fcp, frame


def drag(page, selector: str, start: float, end: float, moves: int, settle) -> None:
    """Press on ``selector`` (a range input) at fraction ``start`` of its width, move to ``end`` in ``moves``
    moves (``settle(k)`` after each), release."""
    box = page.locator(selector).bounding_box()
    y = box["y"] + box["height"] / 2
    at = lambda f: box["x"] + 8 + f * (box["width"] - 16)  # noqa: E731 (the thumb travels the track less itself)
    page.mouse.move(at(start), y)
    page.mouse.down()
    for k in range(1, moves + 1):
        page.mouse.move(at(start + (end - start) * k / moves), y)
        settle(k)
    page.mouse.up()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--play-seconds", type=float, default=6.0)
    ap.add_argument("--moves", type=int, default=40, help="slider moves per drag (scrub, γ)")
    ap.add_argument("--no-3d", action="store_true", help="serve without the 3D view")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    root = bundled_sample()
    extra = ["--no-3d"] if args.no_3d else []
    with tempfile.TemporaryDirectory() as tmp, Server(root, f"sqlite:///{tmp}/qa.sqlite3", extra=extra) as server, \
            sync_playwright() as p:  # fmt: skip
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=WEBGL_FLAGS)
        connected = (
            "document.querySelector('#img-annotation').dataset.state === 'shown'"
            if args.no_3d
            else "document.querySelector('#scene-status').textContent.startsWith('connected')"
        )
        # The first page of a just-started browser also waits for its GPU process and first compositor
        # frame; a person's browser is running already: the target is the second.
        cold, _ = first_paint(browser, server.url + "/")
        fcp, frame = first_paint(browser, server.url + "/")
        print(f"first paint of /     {fcp:6.0f} ms (first contentful paint); first frame's panels {frame:6.0f} ms"
              f"  (target ≤ 1000 ms); in a just-started browser {cold:6.0f} ms")  # fmt: skip
        total, count, kinds = first_load(browser, server.url + "/", connected)
        print(f"first load of /      {total / 1024:8.1f} KiB in {count} responses "
              f"({', '.join(f'{k} {v / 1024:.1f} KiB' for k, v in kinds.items())})")  # fmt: skip
        total, count, _ = first_load(
            browser, server.url + "/eval", "document.querySelectorAll('#runs tbody tr').length >= 0"
        )
        print(f"first load of /eval  {total / 1024:8.1f} KiB in {count} responses")

        page = browser.new_page(viewport={"width": 1440, "height": 900})
        page.goto(server.url + "/")
        wait_until(page, connected, timeout=180)
        wait_until(page, "document.querySelector('#img-annotation').dataset.state === 'shown'", timeout=60)
        # Scrubbing: the sheets are made (and fetched) once; then every move's preview is timed.
        sheets = "performance.getEntriesByType('resource').filter(e => /thumbs\\/(rgb|depth)\\//.test(e.name)).length"
        wait_until(page, f"{sheets} >= 4", timeout=60)
        panels = "performance.getEntriesByType('resource').filter(e => /frames\\/\\d+\\/rgb/.test(e.name)).length"
        page.evaluate(SCRUB)
        loads_before = page.evaluate(panels)
        painted = "new Promise(done => requestAnimationFrame(() => done()))"  # a hand's drag: one move a frame
        drag(page, "#frame", 0.9, 0.05, args.moves, lambda k: page.evaluate(painted))  # the steps go on from there
        wait_until(page, "window.__scrub.length > 0 && window.__scrub.every(s => s.ms !== null)", timeout=30)
        scrub = [s["ms"] for s in page.evaluate("window.__scrub")]
        rested = page.evaluate(panels) - loads_before
        print(f"scrub (move → label+thumbnail) p50 {statistics.median(scrub):6.1f} ms  p95 {pct(scrub, 95):6.1f} ms"
              f"  (target p95 ≤ 50 ms; {len(scrub)} moves; full RGB panels loaded meanwhile: {rested})")  # fmt: skip
        wait_until(page, "document.querySelector('#img-annotation').dataset.state === 'shown'", timeout=60)
        page.evaluate(PROBE)
        page.evaluate(FRAMES)
        page.locator("#frame-label").click()
        for k in range(args.steps):
            page.keyboard.press("ArrowRight")
            wait_until(page, f"(s => s && s.annotated !== null)(window.__steps[{k}])", timeout=30)
            time.sleep(0.1)
        page.evaluate("window.__stopFrames = true")
        ticks = page.evaluate("window.__frames")
        gaps = [b - a for a, b in itertools.pairwise(ticks)]
        long = [g for g in gaps if g > 50]
        steps = page.evaluate("window.__steps")
        shown = [s["shown"] for s in steps]
        annotated = [s["annotated"] for s in steps]
        print(f"step (new frame, all panels)  p50 {statistics.median(shown):6.1f} ms  p95 {pct(shown, 95):6.1f} ms"
              f"  (target p95 ≤ 100 ms; {len(shown)} steps)")  # fmt: skip
        print(f"on-demand annotation          p50 {statistics.median(annotated):6.1f} ms"
              f"  p95 {pct(annotated, 95):6.1f} ms  (target p95 ≤ 600 ms)")  # fmt: skip
        print(f"page frames during the steps  {len(gaps)} frames, {len(long)} longer than 50 ms"
              + (f" (median of those {statistics.median(long):.0f} ms: what the browser spent making one)" if long
                 else ""))  # fmt: skip

        start = int(page.get_attribute("#frame-label", "data-frame"))
        page.evaluate(MIXED)
        t0 = time.monotonic()
        page.keyboard.press(" ")
        time.sleep(args.play_seconds)
        page.keyboard.press(" ")
        seconds = time.monotonic() - t0
        wait_until(page, "document.querySelector('#play').getAttribute('aria-label') === 'play'")
        end = int(page.get_attribute("#frame-label", "data-frame"))
        page.evaluate("window.__stopMixed = true")
        print(f"play                          {(end - start) / seconds:6.1f} frames/s over {end - start} frames"
              f"  (target ≥ 5; page says {page.inner_text('#play-rate')!r}); panels off the label's frame: "
              f"{page.evaluate('window.__mixed')}")  # fmt: skip

        # γ dragged over a frame with truth (its figures include the truth score).
        page.evaluate("location.hash = '#V-01/20'")
        wait_until(page, "document.querySelector('#frame-label').dataset.frame === '20'")
        wait_until(page, "document.querySelector('#img-annotation').dataset.state === 'shown'", timeout=60)
        page.evaluate(GAMMA)
        asked0, sent0 = page.evaluate("[window.__onDemand.asked, window.__onDemand.sent]")
        drag(page, "#gamma-slider", 0.55, 0.25, args.moves, lambda k: time.sleep(0.02))
        wait_until(page, "window.__gamma.length > 0 && window.__gamma.at(-1).ms !== null", timeout=60)
        time.sleep(0.3)
        page.evaluate("window.__stopGamma = true")
        items = page.evaluate("window.__gamma")
        done = [g["ms"] for g in items if g["ms"] is not None]
        asked, sent = page.evaluate("[window.__onDemand.asked, window.__onDemand.sent]")
        off, seen = page.evaluate("[window.__captionsOff, window.__captionsSeen]")
        print(f"γ drag → on-demand panel      p50 {statistics.median(done):6.1f} ms  p95 {pct(done, 95):6.1f} ms"
              f"  (target p95 ≤ 250 ms; {len(items)} moves: {asked - asked0} asked, {sent - sent0} sent, the rest"
              f" dropped unsent; captions of another frame or γ: {off} of {seen} looks)")  # fmt: skip
        browser.close()


if __name__ == "__main__":
    main()

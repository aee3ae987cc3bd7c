// @ts-check
// The 2D depth-QA page: step through a sequence's frames, compare RGB with depth and normals (shipped, made
// on demand, and the truth where there is one), read out pixels, flag bad frames, review flags and export
// releases. Everything goes through the REST API; the 3D view beside it is paired with this tab.

import { $, api, el, fieldError, frameHash, parseFrameHash, report, setStatus, sig, vocabulary } from "./common.js";
import { FrameSet, applyView, crosshair, loadImage, pictureFraction, preload, resetView, setPicture, wireZoom } from "./frames.js";
import {
  cursorStep, decideByKey, drawMarks, flag, flaggedFrame, initFlags, loadMarks, markCurrent, marksSummary, refreshAll,
  refreshFrameFlags, renderFlags, toggleSelected, undo,
} from "./flags.js";
import { jobStep, mountJobs } from "./jobs.js";
import { listen, listenInFrame, shortcut } from "./keys.js";
import { pairScene, shareToken as handTokenOver, unpair } from "./pairing.js";
import { Seen, mountScrub } from "./scrub.js";
import { mountSignin } from "./signin.js";
import { fineCurrent, flagCurrent, mountTriage, step as stepSuspect } from "./triage.js";

const PLAY_MIN_MS = 100; // play no faster than 10 frames/s, and never faster than the panels are ready
const ON_DEMAND_DELAY_MS = 30; // a held arrow key does not queue an annotation per frame passed

const state = {
  me: null,
  sequences: [],
  seq: null,
  frames: [],
  target: 0, // the frame asked for (of state.seq, whose frames are state.frames)
  view: null, // what is on screen: {seq, frames, i}; set only when a frame's panels are swapped in
  reasons: [],
  vocabulary: null, // the server's names: methods, flag states, decisions, colours
  playing: false,
  scene: null, // {code, events, connected}: this tab's pair with its 3D view
  loaded: false, // the vocabulary, reasons and sequences are read (else a new token tries again)
  seen: null, // the frames of this sequence this browser has shown (scrub.js)
};
const frameSet = new FrameSet();
const enc = encodeURIComponent;

// ------------------------------------------------------------------------------------------ identity
// After any change of token (given, forgotten, refused on the way): the flags and actions it may see, the
// 3D view's holder, and, if the page could not load before (a refused token kept from an earlier visit,
// a server that needs one), the whole page now.
const refreshMe = mountSignin(async (me) => {
  state.me = me;
  if (!state.loaded) return start();
  await Promise.all([renderFlags(), refreshFrameFlags()]);
  await shareToken();
  if (me) setStatus(`signed in as ${me.name}`, "ok");
  else setStatus("reading without a token: paste one to flag");
});

// -------------------------------------------------------------------------------------- sequences
async function loadSequences() {
  state.sequences = await api("/api/sequences");
  const pick = $("sequence");
  pick.replaceChildren();
  $("f-sequence").replaceChildren(new Option("all", ""));
  for (const s of state.sequences) {
    pick.add(new Option(`${s.name} (${s.frames} frames)`, s.name));
    $("f-sequence").add(new Option(s.name, s.name));
  }
  const wanted = parseFrameHash();
  const start = state.sequences.find((s) => s.name === wanted?.sequence) ? wanted.sequence : state.sequences[0]?.name;
  if (start) await selectSequence(start, start === wanted?.sequence ? wanted.frame : 0);
}

async function selectSequence(name, frame = 0, options = {}) {
  const seq = state.sequences.find((s) => s.name === name);
  if (!seq) return false;
  const frames = [];
  for (let offset = 0; ; offset += 10000) {
    const page = await api(`/api/sequences/${enc(name)}/frames?offset=${offset}&limit=10000`);
    frames.push(...page.frames);
    if (frames.length >= page.total || page.frames.length === 0) break;
  }
  state.seq = seq;
  state.frames = frames;
  state.seen = new Seen(`${location.host}|${name}`);
  scrub.setSequence(seq, frames, frame);
  showProgress();
  gammaToSlider(); // the automatic γ is the sequence's
  $("sequence").value = name;
  $("frame").max = Math.max(0, frames.length - 1);
  if (seq.camera) $("views").style.setProperty("--aspect", `${seq.camera.width} / ${seq.camera.height}`);
  $("truth-fig").hidden = !seq.has_truth;
  $("error-fig").hidden = !seq.has_truth;
  $("truth-every").textContent = truthEvery(frames);
  resetView();
  drawMarks(); // none until this sequence's are read: never another sequence's
  loadMarks();
  return showFrame(Math.min(frame, frames.length - 1), options);
}

const ordinal = (n) => `${n}${[11, 12, 13].includes(n % 100) ? "th" : ({ 1: "st", 2: "nd", 3: "rd" }[n % 10] ?? "th")}`;

// Where the sequence has its exact truth, in words ("truth on every 10th frame").
function truthEvery(frames) {
  const have = frames.filter((f) => f.files.includes("depth_gt")).map((f) => f.index);
  if (!have.length) return "no truth in this sequence";
  if (have.length === frames.length) return "truth on every frame";
  const steps = new Set(have.slice(1).map((x, k) => x - have[k]));
  if (steps.size === 1 && have.length > 1) return `truth on every ${ordinal([...steps][0])} frame`;
  return `truth on ${have.length} of ${frames.length} frames`;
}

// -------------------------------------------------------------------------------------- the panels
function frameUrl(seq, kind, i, query = "") {
  return `/api/sequences/${enc(seq.name)}/frames/${i}/${kind}${query}`;
}

// The on-demand settings as a query, or {error} when γ is not one. γ's range is the server's
// (/api/vocabulary's gamma_range), the one the 3D view's slider has too.
function annotationQuery() {
  const method = $("method").value;
  const q = new URLSearchParams({ method });
  const text = $("gamma").value.trim();
  if (text && usesGamma(method)) {
    const gamma = Number(text);
    const [lo, hi] = state.vocabulary.gamma_range;
    if (!Number.isFinite(gamma) || gamma >= 0) return { error: `γ must be a negative number such as -0.0003 (empty: automatic), not "${text}"` };
    if (gamma < lo || gamma > hi) return { error: `γ must be a negative number from ${lo} to ${hi} (empty: automatic), not ${text}` };
    q.set("gamma", String(gamma));
  }
  return { q };
}

// The γ slider is log10 |γ| over the same range as the 3D view's; it shows what the box says (or, while
// the box is empty, the automatic γ of this sequence).
function gammaToSlider() {
  const text = $("gamma").value.trim();
  const auto = state.seq ? state.vocabulary.default_gamma[state.seq.name] : null;
  const gamma = text && Number.isFinite(Number(text)) && Number(text) < 0 ? Number(text) : auto;
  if (gamma) $("gamma-slider").value = String(Math.log10(-gamma));
  $("gamma-slider").disabled = $("gamma").disabled;
}

const gammaText = (gamma) => String(Number(gamma.toPrecision(3)));

function gammaValue() {
  const text = $("gamma").value.trim();
  return text && usesGamma($("method").value) ? Number(text) : null;
}

function usesGamma(method) {
  return state.vocabulary.methods.find((m) => m.name === method)?.settings.includes("gamma") ?? false;
}

const errorOfAnnotation = () => $("error-of").value === "annotation";

// The frame's panels that show files (swapped together) and the on-demand ones (filled when made).
function framePanels(seq, frames, i) {
  const has = new Set(frames[i].files);
  const url = (kind, query = "") => frameUrl(seq, kind, i, query);
  const truthText = `no exact depth for this frame (${truthEvery(frames)})`;
  const panels = [
    { img: $("img-rgb"), url: has.has("rgb") ? url("rgb") : null, missing: "no image for this frame" },
    { img: $("img-depth"), url: has.has("depth") ? url("depth", "?style=color") : null, missing: "no depth for this frame" },
    { img: $("img-overlay"), url: has.has("depth") ? url("depth", "?style=overlay") : null, missing: "no depth for this frame" },
    { img: $("img-normals"), url: has.has("normals") ? url("normals", "?style=color") : null, missing: "no normals for this frame" },
  ];
  const pending = [$("img-annotation")];
  if (seq.has_truth) {
    panels.push({ img: $("img-truth"), url: has.has("depth_gt") ? url("depth", "?style=color&truth=true") : null, missing: truthText });
    if (!has.has("depth_gt")) panels.push({ img: $("img-error"), url: null, missing: truthText });
    else if (errorOfAnnotation()) pending.push($("img-error"));
    else panels.push({ img: $("img-error"), url: has.has("depth") ? url("error", "?of=shipped") : null, missing: "no shipped depth for this frame" });
  }
  return { panels, pending };
}

// A caption with the frame it is about: a figure under a panel is of the frame on screen, or blank.
function caption(id, text, seq, i) {
  const node = $(id);
  node.textContent = text;
  node.title = text;
  node.dataset.sequence = seq.name;
  node.dataset.frame = String(i);
}

async function showFrame(i, { fromScene = false } = {}) {
  if (!state.frames.length) return false;
  const seq = state.seq, frames = state.frames;
  i = Math.max(0, Math.min(i, frames.length - 1));
  state.target = i;
  $("frame-label").dataset.target = String(i); // the frame asked for; data-frame: the one on screen
  scrub.cancel();
  $("frame").value = i;
  const { panels, pending } = framePanels(seq, frames, i);
  const waiting = state.playing ? "on-demand depth is made when playback stops" : "annotating…";
  const shown = await frameSet.show(seq.name, i, panels, pending, waiting, () => {
    const f = frames[i];
    state.view = { seq, frames, i };
    const label = $("frame-label");
    label.textContent = `frame ${i} / ${frames.length - 1} · t = ${f.stamp}`;
    label.dataset.sequence = seq.name;
    label.dataset.frame = String(i);
    $("frame-info").textContent = `${seq.name} frame ${i}: x ${f.position.map((v) => v.toFixed(1)).join(", ")} m`;
    if (!$("range-flag").checked) $("range-start").value = i;
    history.replaceState(null, "", frameHash(seq.name, i));
    // this frame's figures follow its pictures; none are made while playing
    caption("ann-stats", state.playing ? "" : "annotating…", seq, i);
    caption("error-stats", "", seq, i);
    if (state.seen.add(i)) showProgress();
    if (!performance.getEntriesByName("wcv-first-frame").length) performance.mark("wcv-first-frame");
  });
  if (!shown) return false;
  if (!fromScene) sendSelection();
  markCurrent();
  if (!state.playing) {
    scheduleOnDemand();
    refreshFrameFlags();
    if (!errorOfAnnotation()) showErrorStats("shipped");
  }
  const next = Math.min(frames.length - 1, i + 1);
  preload(framePanels(seq, frames, next).panels.map((p) => p.url));
  return true;
}

// The progress line: frames of this sequence seen in this browser, and those its flags cover.
function showProgress() {
  if (!state.seq || !state.seen) return;
  const n = state.frames.length;
  const covered = marksSummary();
  const parts = [`seen ${state.seen.frames.size} / ${n}`];
  if (covered) parts.push(`flagged ${covered.flagged}`, `reviewed ${covered.reviewed}`);
  $("review-progress").textContent = parts.join(" · ");
}
document.addEventListener("wcv-marks-changed", showProgress);

// ---------------------------------------------------------------------------------- on demand
// The on-demand panels (the annotation, and the error view of it) follow the frame on screen and the
// settings, latest wins: one request at a time, and while it is out only the newest wish waits (the
// ones it replaced are never sent). A picture and its figures are shown together, and only while their
// frame is on screen; while γ is dragged each shows the γ it was made with.
const live = { busy: false, next: null, timer: null, asked: 0, sent: 0 };
/** @type {any} */ (window).__onDemand = live; // read by bench/page_speed.py

function scheduleOnDemand(delay = ON_DEMAND_DELAY_MS) {
  clearTimeout(onDemandTimer);
  onDemandTimer = setTimeout(() => wantOnDemand(), delay);
}
let onDemandTimer = null;

function wantOnDemand() {
  clearTimeout(onDemandTimer);
  if (!state.view || state.playing) return;
  live.asked++;
  live.next = { ...state.view, query: annotationQuery(), style: $("ann-style").value, errorOf: errorOfAnnotation(),
                asked: live.asked };
  if (!live.busy) pump().catch(report);
}

async function pump() {
  live.busy = true;
  try {
    while (live.next) {
      const want = live.next;
      live.next = null;
      if (!onScreen(want)) continue; // the frame moved on before it was sent
      live.sent++;
      await makeOnDemand(want);
    }
  } finally {
    live.busy = false;
  }
}

const onScreen = (w) => Boolean(state.view && state.view.seq === w.seq && state.view.i === w.i && !state.playing);

async function makeOnDemand(want) {
  const { seq, frames, i } = want;
  const f = frames[i];
  const img = $("img-annotation");
  const errorImg = $("img-error");
  const withError = seq.has_truth && f.files.includes("depth_gt") && want.errorOf;
  const { q, error } = want.query;
  if (error) {
    fieldError("gamma-error", error);
    frameSet.failed(img, seq.name, i, "not annotated: see γ");
    if (withError) frameSet.failed(errorImg, seq.name, i, "not annotated: see γ");
    caption("ann-stats", "not annotated", seq, i);
    return;
  }
  // The picture and its figures are asked for together: the server makes the annotation once for both.
  const style = new URLSearchParams(q);
  style.set("style", want.style);
  const url = frameUrl(seq, "annotation", i, `?${style}`);
  const stale = () => !onScreen(want);
  const jobs = [loadImage(url, stale), annotationStats(seq, frames, i, q, stale)];
  let errorUrl = null;
  if (withError) {
    const eq = new URLSearchParams(q);
    eq.set("of", "annotation");
    errorUrl = frameUrl(seq, "error", i, `?${eq}`);
    jobs.push(loadImage(errorUrl, stale), errorFigures("annotation", q, seq, frames, i));
  }
  const [picture, figures, errorPicture, errorText] = /** @type {any[]} */ (await Promise.allSettled(jobs));
  if (stale()) return;
  if (picture.status === "rejected") {
    const message = picture.reason.message;
    const aboutGamma = /gamma|γ/i.test(message);
    fieldError("gamma-error", aboutGamma ? message : "");
    frameSet.failed(img, seq.name, i, `not annotated: ${aboutGamma ? "see γ" : message}`);
    caption("ann-stats", `annotation failed: ${message}`, seq, i);
  } else {
    fieldError("gamma-error", ""); // the next good request clears it
    setPicture(img, url);
    img.dataset.state = "shown";
    img.dataset.asked = String(want.asked);
    caption("ann-stats", figures.value ?? "", seq, i);
  }
  if (withError && errorOfAnnotation()) { // (switched to the shipped depth's error meanwhile: not ours to fill)
    if (errorPicture.status === "fulfilled") {
      setPicture(errorImg, errorUrl);
      errorImg.dataset.state = "shown";
    } else frameSet.failed(errorImg, seq.name, i, errorPicture.reason.message);
    caption("error-stats", errorText.value ?? "", seq, i);
  }
}

// The annotation's figures in words (or why there are none); a busy server is asked again as it said.
async function annotationStats(seq, frames, i, q, stale) {
  for (let attempt = 0; ; attempt++) {
    try {
      const stats = await api(frameUrl(seq, "annotation/stats", i, `?${q}`));
      return statsText(stats, seq, frames, i);
    } catch (err) {
      if (err.status !== 503 || attempt >= 4 || stale()) return `no figures: ${err.message}`;
      await new Promise((done) => setTimeout(done, 500 * (attempt + 1)));
    }
  }
}

function statsText(s, seq, frames, i) {
  const ms = Math.round(1000 * (s.seconds?.total ?? 0));
  const pct = (x) => (x == null ? "–" : `${(100 * x).toFixed(1)} %`);
  const truth = s.truth
    ? ` · vs truth: inlier ${pct(s.truth.inlier)}, leak ${pct(s.truth.leak)}`
    : seq.has_truth && !frames[i].files.includes("depth_gt") ? ` · no truth score here (${truthEvery(frames)})` : "";
  return `${s.pixels_annotated} px · ${s.points_visible}/${s.points_in ?? 0} points visible · γ ${Number(s.gamma).toPrecision(2)} · ${ms} ms${truth}`;
}

// The error view's figures for frame i, in words ("" where it has no truth).
async function errorFigures(of, q, seq, frames, i) {
  if (!seq.has_truth || !frames[i].files.includes("depth_gt")) return "";
  const query = new URLSearchParams(q);
  query.set("of", of);
  try {
    const s = await api(frameUrl(seq, "error/stats", i, `?${query}`));
    const pct = (x) => (x == null ? "–" : `${sig(100 * x, 2)} %`);
    return `leaks ${pct(s.leak)} of the annotated pixels · misses ${pct(s.miss)} of the truth's surface · median |error| ${pct(s.median_abs_rel)}`;
  } catch (err) {
    return `no figures: ${err.message}`;
  }
}

// The shipped depth's error figures, shown when they arrive if their frame is still on screen.
async function showErrorStats(of) {
  const { seq, frames, i } = state.view;
  const text = await errorFigures(of, new URLSearchParams(), seq, frames, i);
  if (state.view.seq === seq && state.view.i === i && !errorOfAnnotation()) caption("error-stats", text, seq, i);
}

for (const id of ["method", "ann-style", "gamma"]) {
  $(id).addEventListener("change", () => {
    $("gamma").disabled = !usesGamma($("method").value);
    gammaToSlider();
    if (id !== "ann-style") shareAnnotation();
    wantOnDemand();
  });
}
// Dragging γ: the box follows at once, the picture as fast as the server makes it (latest wins), and
// the 3D view gets the setting where the drag ends.
$("gamma-slider").addEventListener("input", () => {
  $("gamma").value = gammaText(-(10 ** Number($("gamma-slider").value)));
  wantOnDemand();
});
$("gamma-slider").addEventListener("change", () => shareAnnotation());
$("error-of").addEventListener("change", () => { if (state.view) showFrame(state.view.i); });
$("leaks-only").addEventListener("change", (e) => $("img-error").classList.toggle("leaks-only", e.target.checked));

// ---------------------------------------------------------------------------------- readout
let readoutWanted = null;
let readoutBusy = false;

function onPoint(e, viewport) {
  if (!state.view || !state.view.seq.camera) return;
  const { width, height } = state.view.seq.camera;
  const at = e ? pictureFraction(e, viewport) : null;
  if (!at) {
    crosshair(null);
    return;
  }
  const u = Math.min(width - 1, Math.floor(at.px * width));
  const v = Math.min(height - 1, Math.floor(at.py * height));
  crosshair(u, v, width, height);
  readoutWanted = { u, v, seq: state.view.seq, i: state.view.i };
  if (!readoutBusy) readNext();
}

async function readNext() {
  readoutBusy = true;
  try {
    while (readoutWanted) {
      const { u, v, seq, i } = readoutWanted;
      readoutWanted = null;
      const q = new URLSearchParams({ u, v });
      const { q: ann } = annotationQuery();
      if (ann && !state.playing) for (const [k, val] of ann) q.set(k, val); // while playing: the files only
      try {
        const r = await api(frameUrl(seq, "pixel", i, `?${q}`));
        showReadout(r, seq, i);
      } catch (err) {
        if (err.status === 503) { // busy: the same pixel again in a moment, unless the pointer moved on
          await new Promise((done) => setTimeout(done, 300));
          readoutWanted ??= { u, v, seq, i };
          continue;
        }
        $("readout").textContent = `pixel (${u}, ${v}): ${err.message}`;
      }
    }
  } finally {
    readoutBusy = false;
  }
}

function showReadout(r, seq, i) {
  const m = (x) => (x == null ? "–" : `${sig(x, 4)} m`);
  const n = (x) => (x == null ? "–" : `(${x.map((c) => c.toFixed(2)).join(", ")})`);
  const box = $("readout");
  const parts = [`${seq.name} ${i} · pixel (${r.u}, ${r.v})`, `depth: shipped ${m(r.depth.shipped)} · on demand ${m(r.depth.on_demand)}`];
  if (seq.has_truth) parts[1] += ` · truth ${m(r.depth.truth)}`;
  parts.push(`normal: shipped ${n(r.normal.shipped)} · on demand ${n(r.normal.on_demand)}${seq.has_truth ? ` · truth ${n(r.normal.truth)}` : ""}`);
  box.textContent = parts.join("  |  ");
  box.classList.remove("muted");
  Object.assign(box.dataset, { u: r.u, v: r.v, frame: i, sequence: seq.name });
}

// ------------------------------------------------------------------------------------- playback
function step(delta) {
  if (state.playing) togglePlay();
  if (jobStep(delta)) return; // working a job: its frames only
  showFrame(state.target + delta).catch(report);
}

let playGeneration = 0; // each play has its own loop: a pause and a quick play again never run two

async function togglePlay() {
  if (state.playing) {
    stopPlaying();
    return;
  }
  const mine = ++playGeneration;
  state.playing = true;
  $("play").textContent = "❚❚";
  $("play").setAttribute("aria-label", "pause");
  const t0 = performance.now();
  let count = 0;
  try {
    while (mine === playGeneration && state.target < state.frames.length - 1) {
      const start = performance.now();
      if (await showFrame(state.target + 1)) count++;
      const spent = performance.now() - start;
      if (spent < PLAY_MIN_MS) await new Promise((done) => setTimeout(done, PLAY_MIN_MS - spent));
      if (mine === playGeneration) $("play-rate").textContent = `${(count / ((performance.now() - t0) / 1000)).toFixed(1)} frames/s`;
    }
  } catch (err) {
    report(err);
  }
  if (mine === playGeneration) stopPlaying(); // it reached the last frame
}

function stopPlaying(show = true) {
  playGeneration++;
  state.playing = false;
  $("play").textContent = "▶";
  $("play").setAttribute("aria-label", "play");
  if ($("play-rate").textContent && !$("play-rate").textContent.endsWith("(last play)")) $("play-rate").textContent += " (last play)";
  if (show) showFrame(state.target).catch(report); // the frame it stopped on gets its on-demand depth and flags
}

$("sequence").addEventListener("change", (e) => selectSequence(e.target.value).catch(report));
// The slider: its preview follows the pointer at once; the frame's panels load when it rests.
const scrub = mountScrub({ slider: $("frame"), box: $("scrub-preview"), busy: () => state.playing, onRest: (i) => {
  if (state.playing) stopPlaying(false);
  showFrame(i).catch(report);
} });
$("prev").addEventListener("click", () => step(-1));
$("next").addEventListener("click", () => step(1));
$("play").addEventListener("click", () => togglePlay());

// --------------------------------------------------------------------------------------- 3D view
// The 3D view (pairing.js): frames picked here are sent to it, frames picked there arrive as events; the
// method and γ are one setting for both; a new token is handed over without reloading it.
async function connectScene() {
  unpair(state.scene);
  state.scene = null;
  let scene;
  try {
    scene = await pairScene({ on: {
      connected: () => { sendSelection(); shareAnnotation(); },
      select: (data) => followScene(data).catch(report),
      annotation: (data) => fromSceneAnnotation(data),
      flagged: () => refreshAll().catch(report),
    } });
  } catch (err) {
    return report(err);
  }
  if (!scene) return; // served without the 3D view
  state.scene = Object.assign(scene, { sending: false, again: false });
  $("view3d").hidden = false;
  $("scene-tab").href = scene.url;
}

// One selection request at a time; while one is out, only the newest frame is sent after it.
async function sendSelection() {
  const scene = state.scene;
  if (!scene || !state.view) return;
  if (scene.sending) {
    scene.again = true;
    return;
  }
  scene.sending = true;
  try {
    do {
      scene.again = false;
      const { seq, i } = state.view;
      await api(`/api/scene/${scene.code}/selection`, { method: "PUT", body: { sequence: seq.name, frame: i } });
    } while (scene.again);
  } catch (err) {
    $("scene-status").textContent = `not following: ${err.message}`;
  } finally {
    scene.sending = false;
  }
}

async function followScene({ sequence, frame }) {
  if (state.seq && sequence === state.seq.name) await showFrame(frame, { fromScene: true });
  else await selectSequence(sequence, frame, { fromScene: true });
}

function shareAnnotation() {
  if (!state.scene?.connected) return;
  const { error } = annotationQuery();
  if (error) return;
  api(`/api/scene/${state.scene.code}/annotation`, { method: "PUT", body: { method: $("method").value, gamma: gammaValue() } })
    .catch((err) => { $("scene-status").textContent = `3D settings not shared: ${err.message}`; });
}

// The 3D view's method and γ (its slider moved): the page shows the same value in its box and slider,
// and remakes its on-demand panel (latest wins, as when dragging here).
function fromSceneAnnotation({ method, gamma }) {
  $("method").value = method;
  $("gamma").value = gamma === null || gamma === undefined ? "" : gammaText(gamma);
  $("gamma").disabled = !usesGamma(method);
  gammaToSlider();
  wantOnDemand();
}

// The token changed: the 3D view flags as the new holder, or as nobody when this page has no good token.
async function shareToken() {
  if (!state.scene) return connectScene();
  if (!(await handTokenOver(state.scene, Boolean(state.me)))) return connectScene(); // the code expired
}

// -------------------------------------------------------------------------------------- reasons
async function loadReasons() {
  state.reasons = await api("/api/reasons");
  const box = $("reasons");
  box.replaceChildren();
  for (const r of state.reasons) {
    box.append(el("button", { title: r.description, "data-reason": r.code, onclick: () => flag(r.code) },
      `${r.shortcut ?? ""} ${r.label}`.trim()));
    $("f-reason").add(new Option(r.label, r.code));
  }
}

// ----------------------------------------------------------------------------------- vocabulary
async function loadVocabulary() {
  state.vocabulary = await vocabulary();
  const v = state.vocabulary;
  const pick = $("method");
  for (const m of v.methods) {
    const option = new Option(m.label, m.name);
    option.title = m.description;
    pick.add(option);
  }
  pick.value = v.default_method;
  for (const s of v.statuses) $("f-status").add(new Option(s, s));
  $("gamma").disabled = !usesGamma(pick.value);
  const [lo, hi] = v.gamma_range; // the slider is log10 |γ|, as the 3D view's
  Object.assign($("gamma-slider"), { min: String(Math.log10(-hi)), max: String(Math.log10(-lo)) });
  // The colour bar, from the palette the server draws with.
  $("depth-max").textContent = String(v.depth_max_m);
  $("colour-bar").src = "/api/palette/depth?width=256&height=12";
  const ticks = [];
  for (let m = 0; m <= v.depth_max_m; m += 10) {
    ticks.push(el("span", { style: { left: `${(m / v.depth_max_m) * 100}%` } }, `${m}`));
  }
  $("colour-ticks").replaceChildren(...ticks);
  const c = v.error_colours, span = `${Math.round(v.error_span * 100)} %`;
  const swatch = (colour, text) => el("span", { class: "swatch" }, el("i", { style: { background: colour } }), text);
  $("error-legend").replaceChildren(
    swatch(c.nearer, `nearer (−${span})`), swatch(c.right, "right"), swatch(c.farther, `farther (+${span})`),
    swatch(c.leak, `leak (> ${span} behind)`), swatch(c.miss, "miss (truth, no depth)"));
}

// ---------------------------------------------------------------------------------------- keyboard
// Held down, only the keys that move repeat; one that writes acts once per press.
const REPEATS = true;
shortcut(["ArrowRight"], "→", "next frame", () => step(1), REPEATS);
shortcut(["ArrowLeft"], "←", "previous frame", () => step(-1), REPEATS);
shortcut([" "], "space", "play / pause", () => { togglePlay(); });
shortcut(["n"], "n", "next flagged frame", () => jumpFlagged(1), REPEATS);
shortcut(["p"], "p", "previous flagged frame", () => jumpFlagged(-1), REPEATS);
shortcut(["1", "2", "3", "4", "5", "6", "7", "8", "9"], "1–9", "flag this frame with the reason of that number", (e) => {
  const r = state.reasons.find((x) => x.shortcut === Number(e.key));
  if (!r) return false;
  flag(r.code);
});
shortcut(["u", "Ctrl+z"], "u", "undo: withdraw your newest open flag", () => { undo(); });
shortcut(["j"], "j", "next flag in the table (and its frame)", () => cursorStep(1), REPEATS);
shortcut(["k"], "k", "previous flag in the table", () => cursorStep(-1), REPEATS);
shortcut(["x"], "x", "select the table's current flag", () => toggleSelected());
shortcut(["c"], "c", "confirm the selected flags (or the current one)", () => { decideByKey("confirm"); });
shortcut(["r"], "r", "reject them", () => { decideByKey("reject"); });
shortcut(["f"], "f", "mark them fixed", () => { decideByKey("fixed"); });
shortcut(["0"], "0", "reset zoom and pan", () => resetView());
shortcut(["]"], "]", "next suspect (triage)", () => stepSuspect(1), REPEATS);
shortcut(["["], "[", "previous suspect", () => stepSuspect(-1), REPEATS);
shortcut(["b"], "b", "flag the suspect (bad)", () => { flagCurrent(); });
shortcut(["g"], "g", "the suspect looks fine", () => { fineCurrent(); });
listen();
listenInFrame($("scene"));

function jumpFlagged(delta) {
  const i = flaggedFrame(delta);
  if (i === null) setStatus(delta > 0 ? "no flagged frame after this one" : "no flagged frame before this one");
  else showFrame(i).catch(report);
}

window.addEventListener("hashchange", () => {
  const wanted = parseFrameHash();
  if (!wanted) return;
  if (state.seq && wanted.sequence === state.seq.name) showFrame(wanted.frame).catch(report);
  else if (state.sequences.some((s) => s.name === wanted.sequence)) selectSequence(wanted.sequence, wanted.frame).catch(report);
});
window.addEventListener("resize", applyView);
document.addEventListener("wcv-flags-changed", () => refreshAll().catch(report)); // flagged from the triage

// --------------------------------------------------------------------------------------------- start
initFlags({
  who: () => state.me,
  view: () => state.view,
  sequence: () => (state.seq ? { name: state.seq.name, frames: state.frames.length } : null),
  reasons: () => state.reasons,
  vocabulary: () => state.vocabulary,
  goTo: (sequence, frame) => {
    const go = state.seq && sequence === state.seq.name ? showFrame(frame) : selectSequence(sequence, frame);
    go.catch(report);
  },
});
wireZoom(onPoint);

// Everything the page reads to start; run again after a new token when it could not finish before.
let starting = null;
function start() {
  starting ??= (async () => {
    try {
      setStatus("loading…");
      // Together (a refused token is found by whichever asks first; the others then read without it).
      const [me] = await Promise.all([refreshMe(), state.vocabulary ? null : loadVocabulary(),
                                      state.reasons.length ? null : loadReasons()]);
      state.me = me;
      await loadSequences();
      state.loaded = true;
      await renderFlags();
      mountTriage($("triage"), $("triage-strip")).catch(report); // the suspects queue and score strip
      mountJobs($("jobs")).catch(report); // my jobs, and cutting them
      await connectScene();
      if ($("status").textContent === "loading…") // unless something newer was said meanwhile
        setStatus(state.me ? `ready, signed in as ${state.me.name}` : "ready (reads only: paste a token to flag)");
    } catch (err) {
      report(err);
    } finally {
      starting = null;
    }
  })();
  return starting;
}
start();

// The failure browser: stored evaluation runs, recall@N curves, the inter-sequence recall@1 matrix, each
// run's queries worst first beside their retrievals (and as lines in the 3D view), and for depth runs the
// per-frame error along the timeline with a button that flags a frame into the QA store.

import { $, api, el, formatDuration, report, session, setStatus, sig, svg, uuid, vocabulary } from "./common.js";

const state = {
  runs: [], // summaries of this dataset's runs
  run: null, // the open run's summary
  offset: 0,
  frames: [], // the open depth run's frames
  scene: null, // {code, events, connected, pending}: this tab's pair with its 3D view
};
const PAGE = 20;
// From /api/vocabulary: task → its label, and what a recall task's queries and database are.
const TASKS = {};
const KINDS = {};
let METRICS = [];

const pct = (v) => (v === null || v === undefined ? "–" : v.toFixed(1));
const enc = encodeURIComponent;

// ------------------------------------------------------------------------------------------ identity
async function refreshMe() {
  let me = null;
  if (session.token) {
    try {
      me = await api("/api/me");
    } catch (err) {
      report(new Error(`token refused (${err.message})`));
    }
  }
  $("who").textContent = me ? `${me.name} (${me.role})` : "not signed in: reads only";
}

$("token-form").addEventListener("submit", async (e) => {
  e.preventDefault();
  session.token = $("token").value.trim();
  $("token").value = "";
  await refreshMe();
});

// ---------------------------------------------------------------------------------------------- runs
function filtered() {
  const task = $("f-task").value, mode = $("f-mode").value, seq = $("f-seq").value;
  return state.runs.filter((r) => (!task || r.task === task) && (!mode || r.mode === mode)
    && (!seq || [r.query, r.database, ...(r.sequences || [])].includes(seq)));
}

function breakdownCell(part) {
  return part ? `${pct(part["recall@1"])} (${part.count})` : "";
}

function renderRuns() {
  const body = $("runs").querySelector("tbody");
  body.replaceChildren();
  const runs = filtered();
  $("runs-empty").hidden = state.runs.length > 0;
  for (const r of runs) {
    const depth = r.task === "depth";
    const row = el("tr", { "data-run": r.id, onclick: () => openRun(r.id) },
      el("td", {}, (r.created || "").slice(0, 16).replace("T", " ")),
      el("td", {}, `${TASKS[r.task]}${r.mode ? " " + r.mode : ""}`),
      el("td", {}, depth ? (r.sequences || []).join(", ") : `${r.query} → ${r.database}`),
      el("td", {}, r.name || r.method || ""),
      el("td", {}, String(depth ? r.frames : r.counted)),
      el("td", {}, depth ? `δ1 ${r.overall.d1?.toFixed(3) ?? "–"}` : pct(r.recall["1"])),
      el("td", {}, depth ? `AbsRel ${r.overall.abs_rel?.toFixed(3) ?? "–"}` : pct(r.recall["5"])),
      el("td", {}, depth ? "" : breakdownCell(r.breakdown?.same_direction)),
      el("td", {}, depth ? "" : breakdownCell(r.breakdown?.reverse)));
    if (state.run && state.run.id === r.id) row.classList.add("current");
    body.append(row);
  }
  renderCurves(runs);
  renderMatrix();
}

// Recall@N averaged over each method's runs (those that counted any query) among the listed ones.
function renderCurves(runs) {
  const chart = $("curves");
  const recall = runs.filter((r) => r.task !== "depth" && r.counted > 0);
  const byMethod = new Map();
  for (const r of recall) {
    const key = `${r.name || r.method} · ${TASKS[r.task]} ${r.mode}`;
    if (!byMethod.has(key)) byMethod.set(key, []);
    byMethod.get(key).push(r);
  }
  $("curve-what").textContent = recall.length ? `(${recall.length} runs listed)` : "(no recall runs listed)";
  const W = 400, H = 300, L = 40, B = 30, T = 10, R = 10;
  const legend = [];
  const x = (n, nMax) => L + ((n - 1) / Math.max(1, nMax - 1)) * (W - L - R);
  const y = (v) => T + (1 - v / 100) * (H - T - B);
  const parts = [];
  for (const v of [0, 25, 50, 75, 100]) {
    parts.push(svg("line", { x1: L, x2: W - R, y1: y(v), y2: y(v), stroke: "#333" }),
      svg("text", { x: L - 6, y: y(v) + 4, "text-anchor": "end" }, String(v)));
  }
  const colours = ["#5fb3ff", "#ff9f43", "#6bd98b", "#ff6b6b", "#c792ea", "#ffd166", "#4dd0e1"];
  let k = 0;
  let nMaxAll = 1;
  for (const [key, rs] of byMethod) {
    const nMax = Object.keys(rs[0].recall).length;
    nMaxAll = Math.max(nMaxAll, nMax);
    const mean = [];
    for (let n = 1; n <= nMax; n++) {
      const vals = rs.map((r) => r.recall[String(n)]).filter((v) => v !== null && v !== undefined);
      mean.push(vals.reduce((a, b) => a + b, 0) / Math.max(1, vals.length));
    }
    const colour = colours[k % colours.length];
    parts.push(svg("polyline", { fill: "none", stroke: colour, "stroke-width": 2,
      points: mean.map((v, i) => `${x(i + 1, nMax)},${y(v)}`).join(" ") }, svg("title", {}, key)));
    // The legend is HTML beside the plot: it wraps, so no name is ever cut off.
    legend.push(el("li", {}, el("i", { style: { background: colour } }), `${key} (${rs.length} run${rs.length === 1 ? "" : "s"})`));
    k++;
  }
  for (const n of [1, 5, 10, 15, 20, 25].filter((n) => n <= nMaxAll)) {
    parts.push(svg("text", { x: x(n, nMaxAll), y: H - B + 16, "text-anchor": "middle" }, String(n)));
  }
  parts.push(svg("text", { x: (L + W - R) / 2, y: H - 2, "text-anchor": "middle" }, "N"),
    svg("text", { x: 12, y: T + 10 }, "%"));
  chart.replaceChildren(...parts);
  $("curve-legend").replaceChildren(...legend);
}

// One table per task: the newest inter run of each (query, database) pair for the chosen method.
function renderMatrix() {
  const inter = state.runs.filter((r) => r.mode === "inter" && r.counted > 0);
  const pick = $("matrix-method");
  const methods = [...new Set(inter.map((r) => `${TASKS[r.task]} · ${r.name || r.method}`))];
  const current = pick.value;
  pick.replaceChildren();
  for (const m of methods) pick.add(new Option(m, m));
  if (methods.includes(current)) pick.value = current;
  const box = $("matrix");
  box.replaceChildren();
  if (!methods.length) {
    box.append(el("p", { class: "muted" }, "no inter-sequence runs yet"));
    return;
  }
  const runs = inter.filter((r) => `${TASKS[r.task]} · ${r.name || r.method}` === pick.value);
  const cell = new Map();
  for (const r of runs) if (!cell.has(`${r.query}|${r.database}`)) cell.set(`${r.query}|${r.database}`, r);
  const queries = [...new Set(runs.map((r) => r.query))].sort();
  const dbs = [...new Set(runs.map((r) => r.database))].sort();
  const table = el("table", { class: "matrix" },
    el("tr", {}, el("th", {}, "query ↓ database →"), ...dbs.map((d) => el("th", {}, d))));
  for (const q of queries) {
    const row = el("tr", {}, el("th", {}, q));
    for (const d of dbs) {
      const r = cell.get(`${q}|${d}`);
      if (!r) { row.append(el("td", {}, "")); continue; }
      const v = r.recall["1"];
      const hue = Math.round((v / 100) * 120); // red 0 % … green 100 %
      row.append(el("td", { style: { background: `hsl(${hue},65%,55%)` }, title: `${r.counted} counted · reverse R@1 ${pct(r.breakdown?.reverse?.["recall@1"])}`, onclick: () => openRun(r.id) }, pct(v)));
    }
    table.append(row);
  }
  box.append(table);
}

for (const id of ["f-task", "f-mode", "f-seq"]) $(id).addEventListener("change", renderRuns);
$("matrix-method").addEventListener("change", renderMatrix);

// ------------------------------------------------------------------------------------- one run
async function openRun(id) {
  try {
    setStatus("loading the run…");
    state.run = await api(`/api/runs/${enc(id)}`);
    history.replaceState(null, "", `#run=${enc(id)}`);
    const r = state.run;
    $("run-panel").hidden = false;
    $("run-title").textContent = r.task === "depth"
      ? `depth · ${r.name} · ${r.sequences.join(", ")} against ${r.truth}/`
      : `${TASKS[r.task]} ${r.mode} · ${r.query} → ${r.database} · ${r.name || r.method}`;
    $("recall-view").hidden = r.task === "depth";
    $("run-empty").hidden = true;
    $("depth-view").hidden = r.task !== "depth";
    renderRuns();
    if (r.task === "depth") await showDepth();
    else await showQueries(true);
    setStatus("");
  } catch (err) {
    report(err);
  }
}

function settingsText(s) {
  return `within ${s.threshold} m${s.planar ? " (x, y)" : ""}${s.mode === "intra" ? `, window ${s.window} s, database > ${s.min_database}` : ""}, every ${s.every}, reverse above ${s.reverse_deg}°`;
}

// Why a run counted no query, in words: the page must not just show an empty list.
function emptyRunText(r) {
  const s = r.settings;
  if (r.queries === 0) {
    return `This run has no queries: ${r.query} gave none${s.skip_first ? ` after skipping its first ${s.skip_first} frames (--skip-first)` : ""}${s.every > 1 ? `, taking every ${s.every}th` : ""}.`;
  }
  const within = `within ${s.threshold} m${s.planar ? " (x, y)" : ""}`;
  const intra = s.mode === "intra" ? ` that is more than ${s.window} s older and with more than ${s.min_database} entries before it` : "";
  return `No query was counted, so there is nothing to rank: of ${r.queries} queries none has a true place ${within} in ${r.database}${intra}. `
    + "The benchmark leaves such queries out. Different places, or a mode or threshold that does not fit these sequences, give this.";
}

async function showQueries(reset) {
  const r = state.run;
  if (reset) {
    state.offset = 0;
    $("queries").replaceChildren();
    const b = r.breakdown;
    $("run-summary").textContent = `${r.counted} of ${r.queries} queries counted · R@1 ${pct(r.recall["1"])} % · R@5 ${pct(r.recall["5"])} % · same direction R@1 ${pct(b.same_direction["recall@1"])} (${b.same_direction.count}) · reverse R@1 ${pct(b.reverse["recall@1"])} (${b.reverse.count}) · ${settingsText(r.settings)}`;
  }
  const q = `failures=${$("f-failures").checked}&reverse=${$("f-reverse").checked}&offset=${state.offset}&limit=${PAGE}`;
  const page = await api(`/api/runs/${enc(r.id)}/queries?${q}`);
  $("run-empty").hidden = r.counted > 0;
  $("run-empty").textContent = r.counted > 0 ? "" : emptyRunText(r);
  $("q-count").textContent = page.total
    ? `${page.total} queries, worst first`
    : r.counted > 0 ? "no query matches these filters (failures: not right at rank 1)" : "";
  for (const item of page.items) $("queries").append(queryCard(item));
  state.offset += page.items.length;
  $("q-more").hidden = state.offset >= page.total;
}

function thumbUrl(kind, sequence, index) {
  return kind === "frame"
    ? `/api/sequences/${enc(sequence)}/frames/${index}/rgb?format=jpeg&width=160`
    : `/api/sequences/${enc(sequence)}/submaps/${index}/topdown?size=160`;
}

const metres = (x) => `${sig(x, 3)} m`;
const degrees = (x) => `${Math.round(x)}°`;

function queryCard(item) {
  const [qKind, dbKind] = KINDS[state.run.task];
  const rank = item.first_correct_rank;
  const head = el("div", { class: "head" },
    `${item.sequence} ${qKind} ${item.index} · t ${item.t.toFixed(1)} s · first correct rank: ${rank ?? "none in the top " + state.run.settings.n_max}`
    + ` · nearest true place ${metres(item.nearest_positive_m)}, heading ${degrees(item.heading_diff_deg)}${item.reverse ? " (reverse revisit)" : ""} `,
    el("button", { onclick: () => showIn3d(item) }, "show in 3D"));
  const card = el("div", { class: "query", "data-stamp": item.stamp }, head,
    el("figure", { class: "thumb query-thumb" }, el("img", { src: thumbUrl(qKind, item.sequence, item.index), alt: "query", loading: "lazy" }),
      el("figcaption", {}, "query")));
  for (const x of item.retrieved) {
    card.append(el("figure", { class: `thumb ${x.correct ? "correct" : "wrong"}`, "data-rank": x.rank },
      el("img", { src: thumbUrl(dbKind, x.sequence, x.index), alt: `retrieval ${x.rank}`, loading: "lazy" }),
      el("figcaption", {}, `#${x.rank} ${x.sequence} ${dbKind} ${x.index}`, el("br"),
        `${metres(x.distance_m)} away · descriptor ${sig(x.descriptor_distance, 3)}`, el("br"),
        `Δt ${formatDuration(x.time_gap_s)} · heading ${degrees(x.heading_diff_deg)}`)));
  }
  if (item.nearest_index !== null && item.nearest_index !== undefined) {
    const db = state.run.database; // one sequence: the one the nearest place was looked for in
    card.append(el("figure", { class: "thumb nearest-thumb", "data-nearest": item.nearest_index },
      el("img", { src: thumbUrl(dbKind, db, item.nearest_index), alt: "the true nearest place", loading: "lazy" }),
      el("figcaption", {}, `true nearest place: ${db} ${dbKind} ${item.nearest_index}`, el("br"),
        `${metres(item.nearest_positive_m)} away · heading ${degrees(item.heading_diff_deg)}`)));
  }
  return card;
}

$("f-failures").addEventListener("change", () => showQueries(true).catch(report));
$("f-reverse").addEventListener("change", () => showQueries(true).catch(report));
$("q-more").addEventListener("click", () => showQueries(false).catch(report));

// ------------------------------------------------------------------------------------------ 3D lines
async function showIn3d(item) {
  try {
    if (!state.scene) {
      const pairing = await api("/api/scene/pair", { method: "POST" });
      const events = new EventSource(`/api/scene/${pairing.code}/events`);
      state.scene = { code: pairing.code, events, connected: false, pending: null };
      events.addEventListener("connected", () => {
        state.scene.connected = true;
        $("scene-status").textContent = "connected";
        if (state.scene.pending) sendRetrieval(state.scene.pending);
      });
      $("view3d").hidden = false;
      $("run-body").classList.add("with-3d");
      $("scene").src = pairing.url;
    }
    if (state.scene.connected) await sendRetrieval(item);
    else state.scene.pending = item;
  } catch (err) {
    report(err.status === 404 ? new Error("the 3D view is not running on this server") : err);
  }
}

async function sendRetrieval(item) {
  state.scene.pending = null;
  const out = await api(`/api/scene/${state.scene.code}/retrieval`, { method: "PUT", body: { run: state.run.id, stamp: item.stamp } });
  setStatus(`3D: ${out.lines} lines from ${item.sequence} ${item.index}`, "ok");
}

// ------------------------------------------------------------------------------------------- depth

async function showDepth() {
  const r = state.run;
  const t = r.temporal;
  $("run-summary").textContent = `${r.frames} frames scored · ${r.missing_predictions} without a prediction · protocol ${r.settings.protocol}`
    + (t.flicker_abs_rel !== null ? ` · frame-to-frame change of AbsRel ${t.flicker_abs_rel.toFixed(3)}, of scale (log) ${t.flicker_scale.toFixed(3)}` : "");
  $("depth-overall").replaceChildren(el("tr", {}, ...METRICS.map((m) => el("th", {}, m))),
    el("tr", {}, ...METRICS.map((m) => el("td", {}, r.overall[m]?.toFixed(3) ?? "–"))));
  const page = await api(`/api/runs/${enc(r.id)}/frames`);
  state.frames = page.items;
  renderTimeline();
  const worst = [...state.frames].sort((a, b) => b.abs_rel - a.abs_rel).slice(0, 10);
  const body = $("worst").querySelector("tbody");
  body.replaceChildren();
  for (const f of worst) {
    body.append(el("tr", {}, el("td", {}, f.sequence), el("td", {}, String(f.index)), el("td", {}, f.abs_rel.toFixed(3)),
      el("td", {}, f.d1.toFixed(3)), el("td", {}, f.rmse.toFixed(2)),
      el("td", {}, el("button", { onclick: () => showDepthFrame(f) }, "look"), " ",
        el("button", { class: "flag", onclick: () => flagFrame(f) }, "flag"))));
  }
  const reasons = await api("/api/reasons").catch(() => []);
  $("flag-reason").replaceChildren();
  for (const x of reasons) $("flag-reason").add(new Option(x.label || x.code, x.code));
}

// One row per sequence: AbsRel over the frame index.
function renderTimeline() {
  const chart = $("timeline");
  const bySeq = new Map();
  for (const f of state.frames) {
    if (!bySeq.has(f.sequence)) bySeq.set(f.sequence, []);
    bySeq.get(f.sequence).push(f);
  }
  const rows = [...bySeq.keys()];
  const W = 1000, rowH = 60, L = 60;
  chart.setAttribute("viewBox", `0 0 ${W} ${Math.max(1, rows.length) * rowH + 10}`);
  const top = Math.max(0.05, ...state.frames.map((f) => f.abs_rel));
  const parts = [];
  rows.forEach((name, k) => {
    const fs = bySeq.get(name);
    const last = Math.max(1, fs[fs.length - 1].index);
    const y0 = 10 + k * rowH, y = (v) => y0 + rowH - 12 - (v / top) * (rowH - 18);
    const x = (i) => L + (i / last) * (W - L - 10);
    parts.push(svg("text", { x: 4, y: y0 + rowH / 2 }, name), svg("line", { x1: L, x2: W - 10, y1: y(0), y2: y(0), stroke: "#333" }),
      svg("polyline", { fill: "none", stroke: "#5fb3ff", points: fs.map((f) => `${x(f.index)},${y(f.abs_rel)}`).join(" ") }));
    for (const f of fs) {
      parts.push(svg("circle", { cx: x(f.index), cy: y(f.abs_rel), r: 3, fill: "#ff9f43", "data-seq": name, "data-index": f.index },
        svg("title", {}, `${name} ${f.index}: AbsRel ${f.abs_rel.toFixed(3)}`)));
    }
  });
  parts.push(svg("text", { x: W - 10, y: 12, "text-anchor": "end" }, `AbsRel up to ${top.toFixed(2)}`));
  chart.replaceChildren(...parts);
}

$("timeline").addEventListener("click", (e) => {
  const c = e.target.closest("circle");
  if (!c) return;
  const f = state.frames.find((x) => x.sequence === c.dataset.seq && x.index === Number(c.dataset.index));
  if (f) showDepthFrame(f);
});

function showDepthFrame(f) {
  const base = `/api/sequences/${enc(f.sequence)}/frames/${f.index}`;
  $("depth-frame").replaceChildren(
    el("figure", { class: "thumb" }, el("img", { src: `${base}/rgb?format=jpeg&width=160`, alt: "RGB" }), el("figcaption", {}, `${f.sequence} frame ${f.index}`)),
    el("figure", { class: "thumb" }, el("img", { src: `${base}/depth?format=jpeg&width=160`, alt: "truth depth" }), el("figcaption", {}, "depth (truth)")),
    el("div", {}, ...METRICS.map((m) => el("div", {}, `${m} ${f[m].toFixed(3)}`)),
      el("button", { class: "flag", onclick: () => flagFrame(f) }, "flag this frame"), " ",
      el("a", { href: `/#${enc(f.sequence)}/${f.index}` }, "open in the QA page")));
}

async function flagFrame(f) {
  if (!session.token) {
    report(new Error("flagging needs a token: enter one above"));
    return;
  }
  try {
    const reason = $("flag-reason").value || "other";
    const note = `depth evaluation ${state.run.name || state.run.id}: AbsRel ${f.abs_rel.toFixed(3)}, δ1 ${f.d1.toFixed(3)}, RMSE ${f.rmse.toFixed(2)} m`;
    await api("/api/flags", { method: "POST", body: { id: uuid(), sequence: f.sequence, frame_start: f.index, reason, note, source: "depth-eval" } });
    setStatus(`flagged ${f.sequence} frame ${f.index} (${reason})`, "ok");
  } catch (err) {
    report(err);
  }
}

// -------------------------------------------------------------------------------------------- start
async function start() {
  try {
    const v = await vocabulary();
    for (const t of v.tasks) {
      TASKS[t.name] = t.label;
      if (t.query_kind) KINDS[t.name] = [t.query_kind, t.database_kind];
    }
    METRICS = v.depth_metrics;
    for (const t of v.tasks) $("f-task").add(new Option(t.label, t.name));
    for (const m of v.modes) $("f-mode").add(new Option(m, m));
  } catch (err) {
    return report(err);
  }
  await refreshMe();
  try {
    setStatus("loading runs…");
    const [runs, sequences] = await Promise.all([api("/api/runs"), api("/api/sequences")]);
    state.runs = runs;
    for (const s of sequences) $("f-seq").add(new Option(s.name, s.name));
    renderRuns();
    setStatus(`${runs.length} runs`);
    const wanted = new URLSearchParams(location.hash.slice(1)).get("run");
    if (wanted) await openRun(wanted);
  } catch (err) {
    report(err);
  }
}

start();

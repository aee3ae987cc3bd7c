// Flags on the QA page: making them (one frame or a range; a duplicate is refused by the server and
// said here), undo (the withdrawal of your own newest open flag, found in the store, so it survives a
// reload), the flags table with keyboard review and bulk decisions, the flags drawn along the slider,
// and releases (an empty one is asked about first).

import { $, api, el, fieldError, setStatus, uuid } from "./common.js";

let ctx = null; // {state, selectSequence, showFrame}: what the page gives this module
const HISTORIES = 10; // audit histories read per frame shown

export function initFlags(pageContext) {
  ctx = pageContext;
}

const st = () => ctx.state;
const reasonLabel = (code) => st().reasons.find((r) => r.code === code)?.label ?? code;
const framesText = (f) => (f.frame_start === f.frame_end ? `${f.frame_start}` : `${f.frame_start}–${f.frame_end}`);

// The actions the life cycle (from /api/vocabulary) allows this person on this flag now.
export function allowedActions(flag) {
  const { me, vocabulary } = st();
  if (!me) return [];
  const rank = { annotator: 0, reviewer: 1, admin: 2 }[me.role] ?? -1;
  return vocabulary.lifecycle.filter((rule) => rule.from_states.includes(flag.status) && (
    (rule.who.includes("owner") && flag.created_by === me.id)
    || (rule.who.includes("reviewer") && rank >= 1) || (rule.who.includes("admin") && rank >= 2)
  )).map((rule) => rule.action);
}

// Whether flag ``f`` covers the frame on screen (``view``: {seq, i}).
const covers = (f, view) => Boolean(view && f.sequence === view.seq.name && f.frame_start <= view.i && view.i <= f.frame_end);

function statusBadge(status) {
  return el("span", { class: `status st-${status}`, "data-status": status }, status);
}

// ------------------------------------------------------------------------------------------ create
export async function flag(reasonCode) {
  const s = st();
  fieldError("flag-error", "");
  if (!s.me) return fieldError("flag-error", "flagging needs a token: paste yours above");
  const reason = s.reasons.find((r) => r.code === reasonCode);
  if (!s.view) return;
  const { seq, i } = s.view; // the frame on screen, whatever is loading
  const from = $("range-flag").checked ? Math.max(0, Number($("range-start").value) || 0) : i;
  const start = Math.min(from, i), end = Math.max(from, i); // a range either way from the start frame
  const what = `${seq.name} frame${start === end ? ` ${start}` : `s ${start}–${end}`}`;
  const body = { id: uuid(), sequence: seq.name, frame_start: start, frame_end: end, reason: reasonCode,
                 note: $("note").value };
  setStatus(`flagging ${what}…`);
  for (let attempt = 0; ; attempt++) { // the id makes a retry safe: the server stores it once
    try {
      await api("/api/flags", { method: "POST", body });
      break;
    } catch (err) {
      if (err.status || attempt >= 2) {
        fieldError("flag-error", err.status === 409 && err.current ? err.message : `not flagged: ${err.message}`);
        setStatus("");
        return;
      }
      await new Promise((done) => setTimeout(done, 300 * (attempt + 1)));
    }
  }
  $("note").value = "";
  setStatus(`flagged ${what}: ${reason?.label ?? reasonCode} (u to undo)`, "ok");
  await refreshAll();
}

// The newest open flag of yours, withdrawn: found in the store, so undo works after a reload too.
export async function undo() {
  const s = st();
  fieldError("flag-error", "");
  if (!s.me) return fieldError("flag-error", "undo needs your token");
  try {
    const page = await api(`/api/flags?created_by=${s.me.id}&status=open&limit=1`);
    const last = page.flags[0];
    if (!last) {
      setStatus("nothing to undo: you have no open flag");
      return;
    }
    await api(`/api/flags/${last.id}`, { method: "PATCH", body: { version: last.version, status: "withdrawn" } });
    setStatus(`withdrew your flag "${reasonLabel(last.reason_code)}" on ${last.sequence} frame ${framesText(last)}`, "ok");
  } catch (err) {
    fieldError("flag-error", `undo failed: ${err.message}`);
  }
  await refreshAll();
}

export async function refreshAll() {
  await Promise.all([refreshFrameFlags(), renderFlags(), loadMarks()]);
}

// ----------------------------------------------------------------------------- this frame's flags
export async function refreshFrameFlags() {
  const s = st();
  if (!s.view) return;
  const seq = s.view.seq.name, i = s.view.i;
  let page;
  try {
    page = await api(`/api/flags?sequence=${encodeURIComponent(seq)}&frame=${i}&limit=50`);
  } catch (err) {
    return fieldError("flags-error", `could not read this frame's flags: ${err.message}`);
  }
  if (seq !== s.view.seq.name || i !== s.view.i) return;
  const list = $("frame-flags");
  list.replaceChildren();
  if (!page.flags.length) list.append(el("li", { class: "muted" }, "none"));
  for (const [k, f] of page.flags.entries()) {
    const span = f.frame_start === f.frame_end ? "" : ` (frames ${framesText(f)})`;
    const hist = el("div", { class: "history" });
    list.append(el("li", { "data-flag": f.id }, statusBadge(f.status), ` ${reasonLabel(f.reason_code)}${span}`,
      el("span", { class: "muted" }, ` · ${f.created_by_name ?? "?"}`), f.note ? ` — ${f.note}` : null, hist));
    if (k >= HISTORIES) continue; // the newest flags' histories only: a frame with many costs no more
    api(`/api/audit?entity_id=${f.id}&limit=20`).then((entries) => {
      hist.textContent = entries
        .map((e) => `${when(e.at)} ${e.actor ?? "?"}: ${e.action}${e.after?.decision ? ` (${e.after.decision})` : ""}`)
        .join(" · ");
    }).catch(() => {});
  }
}

function when(iso) {
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  const pad = (x) => String(x).padStart(2, "0");
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ${pad(d.getHours())}:${pad(d.getMinutes())}`;
}

function ago(iso) {
  const s = (Date.now() - new Date(iso).getTime()) / 1000;
  if (!Number.isFinite(s)) return "";
  if (s < 90) return "just now";
  if (s < 5400) return `${Math.round(s / 60)} min ago`;
  if (s < 129600) return `${Math.round(s / 3600)} h ago`;
  return `${Math.round(s / 86400)} days ago`;
}

// -------------------------------------------------------------------------------------- the table
const table = { flags: [], cursor: -1, selected: new Set() };

function filters() {
  return { sequence: $("f-sequence").value, status: $("f-status").value, reason: $("f-reason").value };
}

export async function renderFlags() {
  const s = st();
  if (!s.reasons.length || !s.vocabulary) return;
  const q = new URLSearchParams({ limit: "200" });
  for (const [k, v] of Object.entries(filters())) if (v) q.set(k, v);
  let page;
  try {
    page = await api(`/api/flags?${q}`);
    fieldError("flags-error", "");
  } catch (err) {
    return fieldError("flags-error", `could not list the flags: ${err.message}`);
  }
  const cursorId = table.flags[table.cursor]?.id;
  table.flags = page.flags;
  table.cursor = cursorId ? table.flags.findIndex((f) => f.id === cursorId) : -1;
  const listed = new Set(table.flags.map((f) => f.id));
  for (const id of [...table.selected]) if (!listed.has(id)) table.selected.delete(id);
  const tbody = $("flags").querySelector("tbody");
  tbody.replaceChildren(...table.flags.map((f, k) => flagRow(f, k)));
  $("flags-more").textContent = page.total > page.flags.length ? `${page.flags.length} of ${page.total} shown` : `${page.total} flag(s)`;
  showBulk();
}

// The rows covering the shown frame, marked without asking the server again.
export function markCurrent() {
  const s = st();
  for (const row of $("flags").querySelectorAll("tbody tr")) {
    const f = table.flags.find((x) => x.id === row.dataset.flag);
    row.classList.toggle("current", Boolean(f && covers(f, s.view)));
  }
}

function flagRow(f, k) {
  const s = st();
  const current = covers(f, s.view);
  const link = el("a", { href: `#${encodeURIComponent(f.sequence)}/${f.frame_start}`, onclick: (e) => {
    e.preventDefault();
    moveCursor(k);
  } }, framesText(f));
  const box = el("input", { type: "checkbox", "aria-label": "select", checked: table.selected.has(f.id) || null,
    onchange: (e) => { if (e.target.checked) table.selected.add(f.id); else table.selected.delete(f.id); showBulk(); } });
  const actions = el("td", { class: "actions" }, ...allowedActions(f).filter((a) => a !== "edit").map((action) =>
    el("button", { "data-action": action, onclick: () => decide([f], action) }, action)));
  const classes = [current ? "current" : "", k === table.cursor ? "cursor" : ""].filter(Boolean).join(" ");
  return el("tr", { class: classes || null, "data-flag": f.id, "data-status": f.status },
    el("td", {}, box), el("td", {}, f.sequence), el("td", {}, link), el("td", {}, reasonLabel(f.reason_code)),
    el("td", {}, statusBadge(f.status)), el("td", {}, f.created_by_name ?? "?"),
    el("td", { title: when(f.created_at) }, ago(f.created_at) || when(f.created_at)),
    el("td", { class: "note-cell", title: f.note }, f.note), actions);
}

function showBulk() {
  const n = table.selected.size;
  $("bulk-count").textContent = n ? `${n} selected` : "none selected";
  $("select-all").checked = n > 0 && n === table.flags.length;
  const chosen = table.flags.filter((f) => table.selected.has(f.id));
  const possible = [...new Set(chosen.flatMap(allowedActions))].filter((a) => a !== "edit");
  $("bulk-actions").replaceChildren(...possible.map((action) => {
    const able = chosen.filter((f) => allowedActions(f).includes(action));
    return el("button", { "data-bulk": action, onclick: () => decide(able, action) }, `${action} ${able.length}`);
  }));
}

$("select-all").addEventListener("change", (e) => {
  table.selected = new Set(e.target.checked ? table.flags.map((f) => f.id) : []);
  for (const box of $("flags").querySelectorAll("tbody input[type=checkbox]")) box.checked = e.target.checked;
  showBulk();
});

// Take ``action`` on each flag; the life cycle decides (a refusal is said, the rest go on).
export async function decide(flags, action) {
  const { vocabulary } = st();
  fieldError("flags-error", "");
  let done = 0;
  const refused = [];
  for (const f of flags) {
    try {
      if (vocabulary.decisions.includes(action)) {
        await api(`/api/flags/${f.id}/reviews`, { method: "POST", body: { decision: action } });
      } else {
        const rule = vocabulary.lifecycle.find((r) => r.action === action);
        const current = await api(`/api/flags/${f.id}`);
        const body = rule.to ? { version: current.version, status: rule.to } : { version: current.version };
        await api(`/api/flags/${f.id}`, { method: "PATCH", body });
      }
      done++;
    } catch (err) {
      refused.push(`${f.sequence} ${framesText(f)}: ${err.message}`);
    }
  }
  for (const f of flags) table.selected.delete(f.id);
  if (refused.length) fieldError("flags-error", `${action} refused for ${refused.length}: ${refused.join("; ")}`);
  setStatus(`${action}: ${done} flag(s)`, done ? "ok" : "");
  await refreshAll();
}

// Keyboard review: j/k move the cursor (and the page to its frame), c/r/f decide on the selected flags,
// or on the cursor's when none is selected; x selects the cursor's.
export function moveCursor(k) {
  if (!table.flags.length) return;
  table.cursor = Math.max(0, Math.min(table.flags.length - 1, k));
  const f = table.flags[table.cursor];
  for (const [n, row] of [...$("flags").querySelectorAll("tbody tr")].entries()) {
    row.classList.toggle("cursor", n === table.cursor);
    if (n === table.cursor) row.scrollIntoView({ block: "nearest" });
  }
  if (ctx.state.seq && f.sequence === ctx.state.seq.name) ctx.showFrame(f.frame_start);
  else ctx.selectSequence(f.sequence, f.frame_start);
}

export function cursorStep(delta) {
  moveCursor(table.cursor < 0 ? 0 : table.cursor + delta);
}

export function decideByKey(action) {
  const chosen = table.selected.size ? table.flags.filter((f) => table.selected.has(f.id)) : [table.flags[table.cursor]].filter(Boolean);
  if (!chosen.length) return fieldError("flags-error", `${action}: move to a flag first (j / k) or select some`);
  const able = chosen.filter((f) => allowedActions(f).includes(action));
  if (!able.length) {
    const f = chosen[0];
    return fieldError("flags-error", `${action} is not possible on ${chosen.length > 1 ? "these flags" : `a ${f.status} flag`}${st().me ? "" : " without a token"}`);
  }
  return decide(able, action);
}

export function toggleSelected() {
  const f = table.flags[table.cursor];
  if (!f) return;
  if (table.selected.has(f.id)) table.selected.delete(f.id);
  else table.selected.add(f.id);
  const box = $("flags").querySelector(`tbody tr[data-flag="${f.id}"] input[type=checkbox]`);
  if (box) box.checked = table.selected.has(f.id);
  showBulk();
}

for (const id of ["f-sequence", "f-status", "f-reason"]) $(id).addEventListener("change", () => renderFlags());

// ----------------------------------------------------------------------------- marks on the slider
const marks = { sequence: null, flags: [] };

export async function loadMarks() {
  const s = st();
  if (!s.seq) return;
  const name = s.seq.name;
  const flags = [];
  try {
    for (let offset = 0; offset < 20000; offset += 1000) {
      const page = await api(`/api/flags?sequence=${encodeURIComponent(name)}&limit=1000&offset=${offset}`);
      flags.push(...page.flags);
      if (flags.length >= page.total || !page.flags.length) break;
    }
  } catch (err) {
    return fieldError("flags-error", `could not read the flags for the slider: ${err.message}`);
  }
  if (!s.seq || s.seq.name !== name) return;
  marks.sequence = name;
  marks.flags = flags.filter((f) => f.status !== "withdrawn");
  drawMarks();
}

export function drawMarks() {
  const s = st();
  const box = $("flag-marks");
  const last = Math.max(1, s.frames.length - 1);
  const mine = s.seq && marks.sequence === s.seq.name ? marks.flags : []; // never another sequence's
  box.replaceChildren(...mine.map((f) => el("span", {
    class: `mark st-${f.status}`, "data-status": f.status, "data-frame": f.frame_start, "data-end": f.frame_end,
    title: `${reasonLabel(f.reason_code)} · ${f.status} · frame ${framesText(f)}`,
    style: { left: `${(f.frame_start / last) * 100}%`, width: `max(3px, ${((f.frame_end - f.frame_start) / last) * 100}%)` },
  })));
}

// The next (or previous) frame that starts a flag, after (before) the shown one.
export function flaggedFrame(delta) {
  const s = st();
  const mine = s.seq && marks.sequence === s.seq.name ? marks.flags : [];
  const starts = [...new Set(mine.map((f) => f.frame_start))].sort((a, b) => a - b);
  const at = s.view ? s.view.i : 0;
  const pick = delta > 0 ? starts.find((i) => i > at) : starts.reverse().find((i) => i < at);
  return pick ?? null;
}

// -------------------------------------------------------------------------------------- releases
async function makeRelease(body) {
  try {
    const rel = await api("/api/releases", { method: "POST", body });
    $("release-out").replaceChildren(
      el("p", {}, `release ${rel.id}: ${rel.count} frame(s)`, el("br"), "sha256 ", el("code", {}, rel.sha256)),
      ...["json", "csv"].map((format) => el("button", { onclick: () => download(rel.id, format) }, `download ${format}`)));
    setStatus(`made release ${rel.id}`, "ok");
  } catch (err) {
    $("release-out").replaceChildren(el("p", { class: "field-error" }, `no release: ${err.message}`));
  }
}

$("release").addEventListener("click", async () => {
  const f = filters();
  const body = { sequences: f.sequence ? [f.sequence] : [], reasons: f.reason ? [f.reason] : [] };
  const q = new URLSearchParams();
  for (const x of body.sequences) q.append("sequence", x);
  for (const x of body.reasons) q.append("reason", x);
  const confirmBox = $("release-confirm");
  try {
    const preview = await api(`/api/releases/preview?${q}`);
    if (preview.count > 0) {
      confirmBox.hidden = true;
      return makeRelease(body);
    }
  } catch (err) {
    return $("release-out").replaceChildren(el("p", { class: "field-error" }, `no release: ${err.message}`));
  }
  confirmBox.replaceChildren(
    el("p", {}, "No confirmed frame matches these filters: the release would list 0 frames. Make it anyway?"),
    el("button", { id: "release-empty-yes", onclick: () => { confirmBox.hidden = true; makeRelease(body); } }, "make the empty release"),
    " ", el("button", { onclick: () => { confirmBox.hidden = true; } }, "cancel"));
  confirmBox.hidden = false;
});

async function download(id, format) {
  try {
    const response = await api(`/api/releases/${id}?format=${format}`, { raw: true });
    const url = URL.createObjectURL(await response.blob());
    const a = Object.assign(document.createElement("a"), { href: url, download: `wildcross-release-${id}.${format}` });
    a.click();
    URL.revokeObjectURL(url);
  } catch (err) {
    $("release-out").append(el("p", { class: "field-error" }, `download failed: ${err.message}`));
  }
}

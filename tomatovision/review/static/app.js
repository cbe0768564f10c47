// tomatovision review page: plain JS, no external resources (the page works offline).
"use strict";

const $ = (s) => document.querySelector(s);
const S = {
  info: null, frames: [], cur: null, frame: null, sel: -1, mode: "review", layer: "gt", version: null,
  queue: Promise.resolve(),
};
const KEYS = {
  approach: { l: "left", f: "front", r: "right", b: "blocked" },
  category: { "1": "I", "2": "II", "3": "III" },
  ripeness: { g: "green", o: "orange", e: "red" },
};
const SHORT = { left: "L", front: "F", right: "R", blocked: "B", green: "g", orange: "o", red: "r" };

function setState(s) { document.body.dataset.state = s; }

function status(msg, error) {
  const el = $("#status");
  el.textContent = msg;
  el.classList.toggle("error", !!error);
}

async function api(method, url, body) {
  const opt = { method, headers: {} };
  if (body !== undefined) {
    opt.headers["Content-Type"] = "application/json";
    opt.body = JSON.stringify(body);
  }
  const r = await fetch(url, opt);
  let data = null;
  try { data = await r.json(); } catch (e) { /* not json */ }
  if (!r.ok) {
    const d = data && data.detail;
    const err = new Error(d ? (typeof d === "string" ? d : JSON.stringify(d)) : `${r.status} ${r.statusText}`);
    err.status = r.status;
    throw err;
  }
  return data;
}

let pending = 0;
let failed = false;
function enqueue(fn) {  // writes go one after the other, each with the version the previous one returned
  if (pending === 0) failed = false;
  pending++;
  setState("saving");
  S.queue = S.queue.then(fn).catch(onError).finally(() => {
    pending--;
    if (pending === 0) setState(failed ? "error" : "saved");  // "saved": every queued write is done
  });
  return S.queue;
}

function onError(e) {
  failed = true;
  setState("error");
  if (e.status === 409) {
    $("#banner-text").textContent = "Not saved: " + e.message;
    $("#banner").hidden = false;
    status("annotations.json changed elsewhere: reload", true);
  } else {
    status(e.message, true);
  }
}

// --- hash state ----------------------------------------------------------------------------------------
function readHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  return { frame: h.get("frame"), fruit: h.get("fruit"), mode: h.get("mode"), layer: h.get("layer") };
}

function writeHash() {
  const f = selFruit();
  const h = new URLSearchParams();
  if (S.cur !== null) h.set("frame", S.cur);
  if (f) h.set("fruit", f.ann_id);
  h.set("mode", S.mode);
  h.set("layer", S.layer);
  history.replaceState(null, "", "#" + h.toString());
}

// --- info, filters, list -------------------------------------------------------------------------------
function fillSelect(sel, values) {
  for (const v of values) {
    const o = document.createElement("option");
    o.value = v; o.textContent = v;
    sel.appendChild(o);
  }
}

async function loadInfo() {
  S.info = await api("GET", "/api/info");
  S.version = S.info.version;
  $("#dsname").textContent = `${S.info.name}: ${S.info.n_images} frames`;
  $("#labeller").textContent = S.info.writable ? `labeller: ${S.info.labeller}` : "read-only: labelling off";
  if ($("#f-split").options.length === 1) {
    fillSelect($("#f-split"), S.info.splits);
    fillSelect($("#f-class"), S.info.classes);
    fillSelect($("#f-ripeness"), S.info.ripeness);
  }
  const hasPred = !!S.info.predictions;
  $("#f-error-wrap").hidden = !hasPred;
  $("#layer").querySelector('option[value="pred"]').disabled = !hasPred;
  if (!hasPred && S.layer === "pred") S.layer = "gt";
  $("#layer").value = S.layer;
}

function filterQuery() {
  const q = new URLSearchParams();
  const put = (k, v) => { if (v) q.set(k, v); };
  put("split", $("#f-split").value);
  put("class", $("#f-class").value);
  put("ripeness", $("#f-ripeness").value);
  if (S.info && S.info.predictions) put("error", $("#f-error").value);
  if ($("#f-unlabelled").checked) q.set("unlabelled", "true");
  return q.toString();
}

async function loadList() {
  const r = await api("GET", "/api/frames?" + filterQuery());
  S.frames = r.frames;
  $("#count").textContent = `${r.frames.length} of ${r.total} frames`;
  const ol = $("#frames");
  ol.textContent = "";
  for (const f of r.frames) {
    const li = document.createElement("li");
    li.dataset.id = f.image_id;
    const name = document.createElement("span");
    name.textContent = `${f.file_name.split("/").pop()} ${f.split || ""}`;
    const info = document.createElement("span");
    info.textContent = `${f.n_labelled}/${f.n_fruits}`;
    info.title = "fruits labelled by a person / fruits";
    if (f.misses !== null && (f.misses || f.false_positives)) {
      const e = document.createElement("span");
      e.className = "err";
      e.textContent = ` ${f.misses}m ${f.false_positives}fp`;
      e.title = "missed ground truth, false positives";
      info.appendChild(e);
    }
    li.append(name, info);
    li.addEventListener("click", () => openFrame(f.image_id));
    ol.appendChild(li);
  }
  markCurrent();
}

function markCurrent() {
  for (const li of document.querySelectorAll("#frames li")) {
    li.classList.toggle("cur", Number(li.dataset.id) === S.cur);
  }
}

function stepFrame(d) {
  if (!S.frames.length) return;
  const idx = S.frame ? S.frame.index : -1;
  let next;
  if (d > 0) next = S.frames.find((f) => f.index > idx) || S.frames[0];
  else next = [...S.frames].reverse().find((f) => f.index < idx) || S.frames[S.frames.length - 1];
  openFrame(next.image_id);
}

// --- one frame -----------------------------------------------------------------------------------------
function imageUrl() { return `/api/frames/${S.cur}/image.png?layer=${S.layer}`; }

async function openFrame(id, annId) {
  setState("loading");
  const d = await api("GET", `/api/frames/${id}`);
  S.cur = d.image_id;
  S.frame = d;
  S.version = d.version;
  const img = $("#rgb");
  const loaded = new Promise((res) => { img.onload = res; img.onerror = res; });
  img.src = imageUrl();
  $("#depth").src = `/api/frames/${id}/depth.png`;
  $("#depth").parentElement.hidden = !d.has_depth;
  let sel = -1;
  if (annId !== undefined && annId !== null) sel = d.fruits.findIndex((f) => f.ann_id === Number(annId));
  if (sel < 0 && S.mode === "label" && d.fruits.length) sel = 0;
  S.sel = sel;
  renderFrame();
  markCurrent();
  await loaded;
  drawOverlay();
  setState("ready");
}

function selFruit() { return S.frame && S.sel >= 0 ? S.frame.fruits[S.sel] : null; }

function select(i) {
  if (!S.frame) return;
  S.sel = i;
  renderFrame();
  drawOverlay();
}

function selectAnn(annId) {
  if (!S.frame) return;
  select(S.frame.fruits.findIndex((f) => f.ann_id === annId));
}

function stepFruit(d) {
  if (!S.frame || !S.frame.fruits.length) return;
  const n = S.frame.fruits.length;
  select(S.sel < 0 ? (d > 0 ? 0 : n - 1) : (S.sel + d + n) % n);
}

function cell(tr, text, cls) {
  const td = document.createElement("td");
  td.textContent = text === null || text === undefined ? "—" : text;
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

function renderFrame() {
  const d = S.frame;
  d.n_labelled = d.fruits.filter((f) => f.human && f.human.approach && f.human.category && f.human.ripeness).length;
  $("#title").textContent = `image ${d.image_id} — ${d.file_name} — split ${d.split || "none"} — ` +
    `${d.n_fruits} fruits, ${d.n_labelled} labelled by a person`;
  const tb = $("#fruits tbody");
  tb.textContent = "";
  d.fruits.forEach((f, i) => {
    const tr = document.createElement("tr");
    tr.dataset.ann = f.ann_id;
    if (i === S.sel) tr.className = "sel";
    const g = f.geometry || {};
    const h = f.human || {};
    cell(tr, i + 1);
    cell(tr, f.ann_id);
    cell(tr, f.fruit_id);
    cell(tr, f.ripeness);
    cell(tr, g.approach);
    cell(tr, g.category);
    cell(tr, g.visible_fraction === undefined ? null : g.visible_fraction.toFixed(2));
    cell(tr, g.distance_m === undefined ? null : g.distance_m.toFixed(3) + " m");
    cell(tr, h.approach, "human h-approach");
    cell(tr, h.category, "human h-category");
    cell(tr, h.ripeness, "human h-ripeness");
    const m = f.match;
    if (!m) cell(tr, null);
    else if (m.status === "matched") cell(tr, `matched ${m.score.toFixed(2)}, IoU ${m.iou.toFixed(2)}`, "matched");
    else cell(tr, "missed", "missed");
    tr.addEventListener("click", () => select(i));
    tb.appendChild(tr);
  });
  const fps = d.false_positives_list || [];
  const other = d.missed_other || [];
  $("#fps").textContent = (fps.length ? `False positives: ${fps.map((p) => `${p.class} ${p.score}`).join(", ")}. ` : "") +
    (other.length ? `Missed (other classes): ${other.map((o) => `${o.class} ${o.ann_id}`).join(", ")}.` : "");
  const f = selFruit();
  const cur = $("#current");
  if (!f) {
    cur.textContent = d.fruits.length ? "No fruit selected: click on a fruit, or press n (label mode)." :
      "This frame has no fruit.";
  } else {
    const who = f.human ? ` — labelled by ${f.human.labeller} at ${f.human.time}` : " — not labelled by a person yet";
    cur.textContent = `Fruit ${S.sel + 1} of ${d.fruits.length}: annotation ${f.ann_id}` +
      (f.fruit_id !== null && f.fruit_id !== undefined ? ` (fruit ${f.fruit_id})` : "") + who;
  }
  for (const div of document.querySelectorAll(".choice")) {
    const field = div.dataset.field;
    const v = f && f.human ? f.human[field] : null;
    for (const b of div.querySelectorAll("button")) b.classList.toggle("on", b.dataset.v === v);
  }
  legend();
  writeHash();
}

function legend() {
  const el = $("#legend");
  el.textContent = "";
  const items = S.layer === "pred"
    ? [["#28d23c", "matched prediction (score, IoU)"], ["#ffaa00", "false positive"], ["#ff00ff", "missed"]]
    : S.layer === "gt"
      ? [["#e6194b", "fruit"], ["#3cdc4b", "peduncle"], ["#ffe119", "main stem"], ["#f58230", "calyx"],
        ["#46f0f0", "leaf"]]
      : [];
  for (const [c, t] of items) {
    const sw = document.createElement("span");
    sw.style.background = c;
    el.append(sw, t);
  }
  if (S.layer === "gt") el.append("  — 3-D approach: ring front, arrow from the side, red X blocked");
  el.append("  — selected fruit: cyan box; person's labels in yellow");
}

function drawOverlay() {
  const d = S.frame;
  const cv = $("#overlay");
  if (!d) return;
  cv.width = d.width;
  cv.height = d.height;
  const ctx = cv.getContext("2d");
  ctx.clearRect(0, 0, cv.width, cv.height);
  const fs = Math.max(10, Math.round(d.height / 40));
  ctx.font = `bold ${fs}px sans-serif`;
  d.fruits.forEach((f) => {
    if (!f.human) return;
    const h = f.human;
    const t = [SHORT[h.approach] || "?", h.category || "?", SHORT[h.ripeness] || "?"].join(" ");
    const [x, y, , bh] = f.bbox;
    const w = ctx.measureText(t).width + 6;
    const ty = Math.min(y + bh + 2, d.height - fs - 4);
    ctx.fillStyle = "rgba(255, 230, 0, 0.9)";
    ctx.fillRect(x, ty, w, fs + 4);
    ctx.fillStyle = "#000";
    ctx.fillText(t, x + 3, ty + fs);
  });
  const f = selFruit();
  if (f) {
    const [x, y, w, h] = f.bbox;
    ctx.lineWidth = Math.max(2, d.height / 160);
    ctx.strokeStyle = "#00e5ff";
    ctx.strokeRect(x - 3, y - 3, w + 6, h + 6);
  }
}

// --- labelling -----------------------------------------------------------------------------------------
function applyLabel(imageId, annId, label) {
  if (!S.frame || S.cur !== imageId) return;
  const f = S.frame.fruits.find((x) => x.ann_id === annId);
  if (f) f.human = label;
  renderFrame();
  drawOverlay();
}

function setField(field, value) {
  if (!S.info || !S.info.writable) { status("annotations.json is not writable: labelling is off", true); return; }
  if (!selFruit()) stepFruit(1);
  const f = selFruit();
  if (!f) { status("this frame has no fruit to label", true); return; }
  const imageId = S.cur;
  const annId = f.ann_id;
  enqueue(async () => {
    const r = await api("PUT", `/api/frames/${imageId}/fruits/${annId}/label`, { [field]: value, version: S.version });
    S.version = r.version;
    applyLabel(imageId, annId, r.human_label);
    status(`saved: annotation ${annId} ${field} = ${value}`);
    refreshCounts();
  });
}

function undo() {
  enqueue(async () => {
    const r = await api("POST", "/api/undo", { version: S.version });
    S.version = r.version;
    if (r.image_id !== S.cur) await openFrame(r.image_id, r.ann_id);
    else { applyLabel(r.image_id, r.ann_id, r.human_label); selectAnn(r.ann_id); }
    status(`undone: annotation ${r.ann_id} (${r.undo_depth} more to undo)`);
    refreshCounts();
  });
}

let countTimer = null;
function refreshCounts() {  // the list's labelled counts, at most every half second
  clearTimeout(countTimer);
  countTimer = setTimeout(() => loadList().catch(onError), 500);
}

async function reloadAll() {
  const info = await api("POST", "/api/reload", {});
  S.version = info.version;
  $("#banner").hidden = true;
  status("reloaded annotations.json from disk");
  const f = selFruit();
  await loadInfo();
  await loadList();
  if (S.cur !== null) await openFrame(S.cur, f ? f.ann_id : undefined);
}

function setMode(m) {
  S.mode = m;
  document.body.classList.toggle("label", m === "label");
  document.body.classList.toggle("review", m !== "label");
  for (const b of document.querySelectorAll("button.mode")) b.classList.toggle("on", b.dataset.mode === m);
  if (m === "label" && S.frame && S.sel < 0 && S.frame.fruits.length) select(0);
  else if (S.frame) renderFrame();
  else writeHash();
}

// --- events --------------------------------------------------------------------------------------------
function onKey(e) {
  if (e.target.closest && e.target.closest("input, select, textarea")) return;
  if (e.altKey || e.metaKey) return;
  const k = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  if (e.ctrlKey) {
    if (k === "z" && S.mode === "label") { e.preventDefault(); undo(); }
    return;
  }
  if (k === "m") { setMode(S.mode === "label" ? "review" : "label"); return; }
  if (k === "]" || k === "ArrowRight") { e.preventDefault(); stepFrame(1); return; }
  if (k === "[" || k === "ArrowLeft") { e.preventDefault(); stepFrame(-1); return; }
  if (S.mode !== "label") return;
  if (k === "n" || (k === " " && !e.shiftKey)) { e.preventDefault(); stepFruit(1); return; }
  if (k === "p" || (k === " " && e.shiftKey)) { e.preventDefault(); stepFruit(-1); return; }
  if (k === "u") { e.preventDefault(); undo(); return; }
  for (const [field, map] of Object.entries(KEYS)) {
    if (map[k] !== undefined) { e.preventDefault(); setField(field, map[k]); return; }
  }
}

async function onImageClick(e) {
  if (!S.frame) return;
  const img = $("#rgb");
  const x = e.offsetX * S.frame.width / img.clientWidth;
  const y = e.offsetY * S.frame.height / img.clientHeight;
  try {
    const r = await api("GET", `/api/frames/${S.cur}/at?x=${x.toFixed(1)}&y=${y.toFixed(1)}`);
    if (r.ann_id !== null) selectAnn(r.ann_id);
  } catch (err) { onError(err); }
}

function wire() {
  document.addEventListener("keydown", onKey);
  $("#rgb").addEventListener("click", onImageClick);
  $("#reload").addEventListener("click", () => reloadAll().catch(onError));
  for (const b of document.querySelectorAll("button.mode")) {
    b.addEventListener("click", () => { setMode(b.dataset.mode); b.blur(); });
  }
  for (const div of document.querySelectorAll(".choice")) {
    for (const b of div.querySelectorAll("button")) {
      b.addEventListener("click", () => {
        b.blur();
        if (S.mode !== "label") { status("switch to Label mode (m) to label", true); return; }
        setField(div.dataset.field, b.dataset.v);
      });
    }
  }
  $("#layer").addEventListener("change", () => {
    S.layer = $("#layer").value;
    $("#layer").blur();
    if (S.cur !== null) {
      $("#rgb").src = imageUrl();
      renderFrame();
    }
  });
  for (const id of ["#f-split", "#f-class", "#f-ripeness", "#f-error", "#f-unlabelled"]) {
    $(id).addEventListener("change", () => { $(id).blur(); loadList().catch(onError); });
  }
}

async function start() {
  setState("loading");
  wire();
  const h = readHash();
  if (h.layer) S.layer = h.layer;
  await loadInfo();
  setMode(h.mode === "label" ? "label" : "review");
  await loadList();
  const first = h.frame !== null ? Number(h.frame) : (S.frames.length ? S.frames[0].image_id : null);
  if (first !== null) await openFrame(first, h.fruit);
  else setState("ready");
  if (!S.info.writable) status("annotations.json is read-only here: review only");
}

start().catch(onError);

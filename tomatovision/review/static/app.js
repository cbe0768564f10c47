// tomatovision review page: plain JS, no external resources (the page works offline).
"use strict";

const $ = (s) => document.querySelector(s);
const S = {
  info: null, frames: [], cur: null, frame: null, sel: -1, mode: "review", layer: "gt", version: null,
  queue: Promise.resolve(),
  thr: null, csel: null, masks: {}, edit: null, depth: null, view: { z: 1, tx: 0, ty: 0 }, cursor: null,
};
const CAND_COLOUR = [0, 180, 255];  // a predicted fruit to accept or reject (RGB)
const EDIT_COLOUR = [255, 0, 200];  // the mask being corrected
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
  return { frame: h.get("frame"), fruit: h.get("fruit"), mode: h.get("mode"), layer: h.get("layer"),
    thr: h.get("thr") };
}

function writeHash() {
  const f = selFruit();
  const h = new URLSearchParams();
  if (S.cur !== null) h.set("frame", S.cur);
  if (f) h.set("fruit", f.ann_id);
  h.set("mode", S.mode);
  h.set("layer", S.layer);
  if (S.info && S.info.predictions && S.thr !== null) h.set("thr", S.thr.toFixed(2));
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
  $("#thr-wrap").hidden = !hasPred;
  $("#pred-filters").hidden = !hasPred;
  $("#predpanel").hidden = !hasPred;
  if (hasPred && S.thr === null) S.thr = S.info.predictions.score_threshold;
  if (hasPred) { $("#thr").value = S.thr; $("#thr-val").textContent = S.thr.toFixed(2); }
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
  if (S.info && S.info.predictions) {
    put("error", $("#f-error").value);
    if ($("#f-sort").value !== "index") q.set("sort", $("#f-sort").value);
    if ($("#f-candidates").checked) q.set("candidates", "true");
  }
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
    if (f.candidate_scores && f.candidate_scores.length) {
      const c = document.createElement("span");
      c.className = "cand";
      c.dataset.scores = JSON.stringify(f.candidate_scores);
      info.appendChild(c);
    }
    li.append(name, info);
    li.addEventListener("click", () => openFrame(f.image_id));
    ol.appendChild(li);
  }
  candCounts();
  markCurrent();
}

function candCounts() {  // "3p": predicted fruits at or above the slider's score, per frame in the list
  for (const c of document.querySelectorAll("#frames .cand")) {
    const n = JSON.parse(c.dataset.scores).filter((s) => s >= S.thr).length;
    c.textContent = n ? ` ${n}p` : "";
    c.title = "predicted fruits to accept or reject (at or above the score threshold)";
  }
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
  const sameFrame = S.cur === d.image_id;
  S.cur = d.image_id;
  S.frame = d;
  S.version = d.version;
  S.edit = null;
  S.masks = {};
  for (const c of d.candidates || []) if (c.mask) S.masks[c.key] = decodeRuns(c.mask);
  const live = visibleCands();
  if (!live.some((c) => c.key === S.csel)) S.csel = live.length ? live[0].key : null;
  if (!sameFrame) S.depth = null;
  loadDepth(d);
  const img = $("#rgb");
  const loaded = new Promise((res) => { img.onload = res; img.onerror = res; });
  img.src = imageUrl();
  $("#depth").src = `/api/frames/${id}/depth.png`;
  $("#depthwrap").hidden = !d.has_depth;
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
    cell(tr, f.label_source || "dataset", "source");
    const est = f.estimated;
    if (!f.geometry && est) {  // accepted from a prediction: the estimators' output, marked as estimated
      tr.children[4].textContent = est.approach ? `${est.approach} (est.)` : "— (est.)";
      tr.children[4].title = est.reasons && est.reasons.approach ? est.reasons.approach : "estimated from the depth";
      tr.children[7].textContent = est.center_m ? `${est.center_m[2].toFixed(3)} m (est.)` : "—";
    }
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
      const nc = visibleCands().length;
    cur.textContent = d.fruits.length ? "No fruit selected: click on a fruit, or press n (label mode)." :
      nc ? `This frame has no labelled fruit yet: ${nc} predicted fruit${nc > 1 ? "s" : ""} to accept, ` +
        "correct or reject (blue)." : "This frame has no fruit.";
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
  renderCands();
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
  if (S.info && S.info.predictions) {
    const sw = document.createElement("span");
    sw.style.background = "rgb(0,180,255)";
    el.append(sw, "predicted fruit to accept / reject");
  }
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
  drawCands(ctx, fs);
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
    if (r.kind && r.kind !== "label") {  // an accepted or rejected prediction: offered again
      S.csel = r.key;
      await openFrame(r.image_id);
      status(`undone: ${r.kind} of prediction ${r.key} (${r.undo_depth} more to undo)`);
      refreshCounts();
      return;
    }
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

// --- predictions: accept, correct, reject ------------------------------------------------------------
function decodeRuns(m) {  // {size: [h, w], counts: column-major runs, zeros first} -> row-major Uint8Array
  const [h, w] = m.size;
  const out = new Uint8Array(h * w);
  let k = 0;
  m.counts.forEach((n, i) => {
    if (i % 2) for (let j = k; j < k + n; j++) out[(j % h) * w + Math.floor(j / h)] = 1;
    k += n;
  });
  return out;
}

function encodeRuns(mask, h, w) {  // the inverse: what the server takes as a corrected mask
  const counts = [];
  let cur = 0, run = 0;
  for (let x = 0; x < w; x++) {
    for (let y = 0; y < h; y++) {
      const v = mask[y * w + x];
      if (v !== cur) { counts.push(run); run = 0; cur = v; }
      run++;
    }
  }
  counts.push(run);
  return { size: [h, w], counts };
}

function visibleCands() {
  if (!S.frame || !S.frame.candidates) return [];
  return S.frame.candidates.filter((c) => c.status === "candidate" && c.score >= S.thr);
}

function selCand() { return visibleCands().find((c) => c.key === S.csel) || null; }

function renderCands() {
  const d = S.frame;
  if (!d || !S.info || !S.info.predictions) return;
  const all = (d.candidates || []).filter((c) => c.status === "candidate");
  const vis = visibleCands();
  const done = (d.candidates || []).filter((c) => c.status !== "candidate");
  const n = (st) => done.filter((c) => c.status === st).length;
  $("#pred-count").textContent = `${vis.length} to label` + (all.length > vis.length ?
    ` (${all.length - vis.length} below the score threshold)` : "") +
    `; ${n("accepted")} accepted, ${n("rejected")} rejected, ${n("labelled")} already labelled` +
    (d.predicted === false ? " (the model has not run on this frame)" : "");
  const tb = $("#cands tbody");
  tb.textContent = "";
  vis.forEach((c, i) => {
    const tr = document.createElement("tr");
    tr.dataset.key = c.key;
    if (c.key === S.csel) tr.className = "sel";
    cell(tr, i + 1);
    cell(tr, c.score.toFixed(2));
    cell(tr, c.area);
    cell(tr, c.bbox.map((b) => Math.round(b)).join(", "));
    const td = cell(tr, "");
    for (const [cls, text, fn] of [["accept", "Accept", acceptCand], ["correct", "Correct", startEdit],
      ["reject", "Reject", rejectCand]]) {
      const b = document.createElement("button");
      b.className = cls; b.textContent = text;
      b.addEventListener("click", (e) => { e.stopPropagation(); b.blur(); S.csel = c.key; fn(); });
      td.appendChild(b);
    }
    tr.addEventListener("click", () => selectCand(c.key));
    tb.appendChild(tr);
  });
}

function selectCand(key) {
  if (S.edit) return;
  S.csel = key;
  renderFrame();
  drawOverlay();
}

function nextCandAfter(key) {  // the candidate to select once `key` is gone
  const vis = visibleCands();
  const i = vis.findIndex((c) => c.key === key);
  const rest = vis.filter((c) => c.key !== key);
  return rest.length ? rest[Math.min(Math.max(i, 0), rest.length - 1)].key : null;
}

function writable() {
  if (!S.info || !S.info.writable) { status("annotations.json is not writable: labelling is off", true); return false; }
  return true;
}

function acceptCand(mask) {
  const c = selCand();
  if (!c || !writable()) { if (!c) status("no predicted fruit selected", true); return; }
  const imageId = S.cur, key = c.key;
  const body = { version: S.version };
  if (mask) body.mask = encodeRuns(mask, S.frame.height, S.frame.width);
  S.csel = nextCandAfter(key);
  return enqueue(async () => {
    const r = await api("POST", `/api/frames/${imageId}/predictions/${key}/accept`, body);
    S.version = r.version;
    S.edit = null;
    const f = selFruit();
    if (S.cur === imageId) await openFrame(imageId, f ? f.ann_id : undefined);
    const a = r.annotation;
    status(`saved: prediction ${key} is fruit annotation ${r.ann_id} (${a.label_source}` +
      (a.estimated_3d && a.estimated_3d.approach ? `, estimated approach ${a.estimated_3d.approach}` : "") + ")");
    refreshCounts();
  });
}

function rejectCand() {
  const c = selCand();
  if (!c || !writable()) { if (!c) status("no predicted fruit selected", true); return; }
  const imageId = S.cur, key = c.key;
  S.csel = nextCandAfter(key);
  return enqueue(async () => {
    const r = await api("POST", `/api/frames/${imageId}/predictions/${key}/reject`, { version: S.version });
    S.version = r.version;
    if (S.cur === imageId) await openFrame(imageId);
    status(`rejected: prediction ${key} (recorded; u undoes it)`);
    refreshCounts();
  });
}

function startEdit() {
  const c = selCand();
  if (!c || !writable()) { if (!c) status("no predicted fruit selected", true); return; }
  S.edit = { key: c.key, mask: S.masks[c.key].slice(), tool: "paint", poly: [] };
  $("#edit-what").textContent = `prediction ${c.key} (score ${c.score.toFixed(2)})`;
  $("#editbar").hidden = false;
  setTool("paint");
  status("correcting: brush paint / erase, polygon add / cut; Enter saves, Esc cancels");
  drawOverlay();
}

function endEdit(save) {
  if (!S.edit) return;
  const e = S.edit;
  $("#editbar").hidden = true;
  if (save) {
    if (!e.mask.some((v) => v)) { status("the corrected mask is empty: paint the fruit, or reject it", true);
      $("#editbar").hidden = false; return; }
    S.csel = e.key;
    acceptCand(e.mask);
  } else {
    S.edit = null;
    status("correction cancelled");
  }
  drawOverlay();
}

function setTool(t) {
  if (!S.edit) return;
  S.edit.tool = t;
  S.edit.poly = [];
  for (const b of document.querySelectorAll("#editbar .tool")) b.classList.toggle("on", b.dataset.tool === t);
  drawOverlay();
}

function brushAt(x, y) {
  const e = S.edit, d = S.frame;
  const r = Number($("#brush-radius").value);
  const v = e.tool === "paint" ? 1 : 0;
  for (let yy = Math.max(0, Math.floor(y - r)); yy <= Math.min(d.height - 1, Math.ceil(y + r)); yy++) {
    for (let xx = Math.max(0, Math.floor(x - r)); xx <= Math.min(d.width - 1, Math.ceil(x + r)); xx++) {
      if ((xx + 0.5 - x) ** 2 + (yy + 0.5 - y) ** 2 <= r * r) e.mask[yy * d.width + xx] = v;
    }
  }
}

function closePolygon() {
  const e = S.edit;
  if (!e || e.poly.length < 3) { status("a polygon needs 3 points or more", true); return; }
  const d = S.frame;
  const cv = document.createElement("canvas");
  cv.width = d.width; cv.height = d.height;
  const ctx = cv.getContext("2d");
  ctx.beginPath();
  e.poly.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
  ctx.closePath();
  ctx.fill();
  const px = ctx.getImageData(0, 0, d.width, d.height).data;
  const v = e.tool === "poly-add" ? 1 : 0;
  for (let i = 0; i < d.width * d.height; i++) if (px[4 * i + 3] >= 128) e.mask[i] = v;
  e.poly = [];
  drawOverlay();
}

const tintCache = new WeakMap();
function tinted(mask, rgb, alpha) {  // a canvas with the mask in one colour (cached per mask array)
  const d = S.frame;
  let cv = tintCache.get(mask);
  const tag = `${rgb.join()},${alpha}`;
  if (cv && cv.tag === tag) return cv;
  cv = document.createElement("canvas");
  cv.width = d.width; cv.height = d.height;
  cv.tag = tag;
  const ctx = cv.getContext("2d");
  const img = ctx.createImageData(d.width, d.height);
  for (let i = 0; i < mask.length; i++) {
    if (!mask[i]) continue;
    img.data[4 * i] = rgb[0]; img.data[4 * i + 1] = rgb[1]; img.data[4 * i + 2] = rgb[2]; img.data[4 * i + 3] = alpha;
  }
  ctx.putImageData(img, 0, 0);
  if (mask !== (S.edit && S.edit.mask)) tintCache.set(mask, cv);
  return cv;
}

function drawCands(ctx, fs) {
  const d = S.frame;
  const lw = Math.max(2, d.height / 200);
  if (!S.edit) {
    for (const c of visibleCands()) {
      const m = S.masks[c.key];
      if (m) ctx.drawImage(tinted(m, CAND_COLOUR, c.key === S.csel ? 150 : 90), 0, 0);
      const [x, y, w, h] = c.bbox;
      ctx.lineWidth = c.key === S.csel ? 2 * lw : lw;
      ctx.strokeStyle = c.key === S.csel ? "#ffffff" : "rgb(0,180,255)";
      ctx.strokeRect(x, y, w, h);
      ctx.fillStyle = "rgb(0,180,255)";
      ctx.fillText(c.score.toFixed(2), x, Math.max(fs, y - 3));
    }
    return;
  }
  const e = S.edit;
  ctx.setLineDash([4 * lw, 3 * lw]);  // the other predicted fruits: dashed boxes
  ctx.lineWidth = lw;
  ctx.strokeStyle = "rgb(0,180,255)";
  for (const c of visibleCands()) if (c.key !== e.key) ctx.strokeRect(...c.bbox);
  ctx.setLineDash([]);
  ctx.drawImage(tinted(e.mask, EDIT_COLOUR, 140), 0, 0);
  ctx.lineWidth = lw;
  ctx.strokeStyle = "#ffff00";
  if (e.poly.length) {
    ctx.beginPath();
    e.poly.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    if (S.cursor) ctx.lineTo(S.cursor[0], S.cursor[1]);
    ctx.stroke();
    for (const [x, y] of e.poly) ctx.fillRect(x - lw, y - lw, 2 * lw, 2 * lw);
  }
  if (S.cursor && (e.tool === "paint" || e.tool === "erase")) {
    ctx.beginPath();
    ctx.arc(S.cursor[0], S.cursor[1], Number($("#brush-radius").value), 0, 2 * Math.PI);
    ctx.stroke();
  }
}

function candAt(x, y) {  // the smallest visible predicted fruit whose mask holds the pixel
  const d = S.frame;
  const u = Math.floor(x), v = Math.floor(y);
  if (u < 0 || v < 0 || u >= d.width || v >= d.height) return null;
  const hits = visibleCands().filter((c) => S.masks[c.key] && S.masks[c.key][v * d.width + u]);
  hits.sort((a, b) => a.area - b.area);
  return hits.length ? hits[0].key : null;
}

// --- zoom, pan, depth readout --------------------------------------------------------------------------
function applyView() {
  const t = `translate(${S.view.tx}px, ${S.view.ty}px) scale(${S.view.z})`;
  $("#rgbstage").style.transform = t;
  $("#depthstage").style.transform = t;
  $("#zoom-val").textContent = `${Math.round(S.view.z * 100)}%`;
}

function resetView() { S.view = { z: 1, tx: 0, ty: 0 }; applyView(); }

function onWheel(e) {
  e.preventDefault();
  const r = e.currentTarget.getBoundingClientRect();
  const mx = e.clientX - r.left, my = e.clientY - r.top;
  const z = Math.min(16, Math.max(1, S.view.z * Math.exp(-e.deltaY * 0.0015)));
  const k = z / S.view.z;
  S.view.tx = mx - (mx - S.view.tx) * k;
  S.view.ty = my - (my - S.view.ty) * k;
  S.view.z = z;
  if (z === 1) { S.view.tx = 0; S.view.ty = 0; }
  applyView();
}

function pixelOf(e) {  // image pixel coordinates of a mouse event over either view (zoom and pan included)
  const img = e.currentTarget.id === "depthwrap" ? $("#depth") : $("#rgb");
  const r = img.getBoundingClientRect();
  if (!S.frame || !r.width) return null;
  return [(e.clientX - r.left) * S.frame.width / r.width, (e.clientY - r.top) * S.frame.height / r.height];
}

async function loadDepth(d) {
  $("#depthbar").hidden = !d.depth_range;
  if (d.depth_range) {
    $("#depth-near").textContent = `${d.depth_range[0].toFixed(2)} m`;
    $("#depth-far").textContent = `${d.depth_range[1].toFixed(2)} m`;
  }
  if (!d.has_depth) { S.depth = null; return; }
  const id = d.image_id;
  const r = await fetch(`/api/frames/${id}/depth.bin`);
  if (r.ok && S.cur === id) S.depth = new Uint16Array(await r.arrayBuffer());
}

function readDepth(p) {
  const el = $("#depth-read");
  if (!p || !S.frame) { el.textContent = "under the cursor: —"; return; }
  const u = Math.floor(p[0]), v = Math.floor(p[1]);
  if (u < 0 || v < 0 || u >= S.frame.width || v >= S.frame.height) { el.textContent = "under the cursor: —"; return; }
  const mm = S.depth ? S.depth[v * S.frame.width + u] : 0;
  el.textContent = `(${u}, ${v}): ` + (!S.depth ? "no depth" : mm ? `${(mm / 1000).toFixed(3)} m` : "no reading");
}

let drag = null;
function onDown(e) {
  const p = pixelOf(e);
  if (!p) return;
  const editing = S.edit && e.currentTarget.id === "rgbwrap" && e.button === 0;
  if (editing && (S.edit.tool === "paint" || S.edit.tool === "erase")) {
    drag = { paint: true };
    brushAt(p[0], p[1]);
    drawOverlay();
  } else {
    drag = { x: e.clientX, y: e.clientY, tx: S.view.tx, ty: S.view.ty, moved: false, editing };
  }
  e.currentTarget.setPointerCapture(e.pointerId);
  e.preventDefault();
}

function onMove(e) {
  const p = pixelOf(e);
  readDepth(p);
  if (S.edit && e.currentTarget.id === "rgbwrap") { S.cursor = p; }
  if (drag && drag.paint) { if (p) brushAt(p[0], p[1]); drawOverlay(); return; }
  if (drag) {
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 4) drag.moved = true;
    if (drag.moved && S.view.z > 1) {
      S.view.tx = drag.tx + dx; S.view.ty = drag.ty + dy;
      e.currentTarget.classList.add("panning");
      applyView();
    }
  }
  if (S.edit) drawOverlay();
}

function onUp(e) {
  const d = drag;
  drag = null;
  e.currentTarget.classList.remove("panning");
  if (!d || d.paint || d.moved) return;
  const p = pixelOf(e);
  if (!p) return;
  if (d.editing) {  // a polygon point
    if (S.edit.tool === "poly-add" || S.edit.tool === "poly-cut") { S.edit.poly.push(p); drawOverlay(); }
    return;
  }
  if (e.currentTarget.id === "rgbwrap") onImageClick(p);
}

async function onImageClick(p) {
  if (!S.frame || S.edit) return;
  const key = candAt(p[0], p[1]);
  if (key) { selectCand(key); return; }
  try {
    const r = await api("GET", `/api/frames/${S.cur}/at?x=${p[0].toFixed(1)}&y=${p[1].toFixed(1)}`);
    if (r.ann_id !== null) selectAnn(r.ann_id);
  } catch (err) { onError(err); }
}

// --- events --------------------------------------------------------------------------------------------
function onKey(e) {
  if (e.target.closest && e.target.closest("input, select, textarea")) return;
  if (e.altKey || e.metaKey) return;
  const k = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  if (S.edit) {  // correcting a mask: only these keys
    if (k === "Enter") { e.preventDefault(); if (S.edit.poly.length >= 3) closePolygon(); else endEdit(true); }
    else if (k === "Escape") {
      e.preventDefault();
      if (S.edit.poly.length) { S.edit.poly = []; drawOverlay(); } else endEdit(false);
    }
    else if (k === "-") setRadius(-1);
    else if (k === "=" || k === "+") setRadius(1);
    return;
  }
  if (e.ctrlKey) {
    if (k === "z") { e.preventDefault(); undo(); }
    return;
  }
  if (k === "m") { setMode(S.mode === "label" ? "review" : "label"); return; }
  if (k === "]" || k === "ArrowRight") { e.preventDefault(); stepFrame(1); return; }
  if (k === "[" || k === "ArrowLeft") { e.preventDefault(); stepFrame(-1); return; }
  if (k === "u") { e.preventDefault(); undo(); return; }
  if (S.info && S.info.predictions) {
    if (k === "a") { e.preventDefault(); acceptCand(); return; }
    if (k === "x") { e.preventDefault(); rejectCand(); return; }
    if (k === "c") { e.preventDefault(); startEdit(); return; }
  }
  if (S.mode !== "label") return;
  if (k === "n" || (k === " " && !e.shiftKey)) { e.preventDefault(); stepFruit(1); return; }
  if (k === "p" || (k === " " && e.shiftKey)) { e.preventDefault(); stepFruit(-1); return; }
  for (const [field, map] of Object.entries(KEYS)) {
    if (map[k] !== undefined) { e.preventDefault(); setField(field, map[k]); return; }
  }
}

function setRadius(d) {
  const el = $("#brush-radius");
  el.value = Math.min(40, Math.max(1, Number(el.value) + d));
  $("#brush-val").textContent = el.value;
  drawOverlay();
}

function wire() {
  document.addEventListener("keydown", onKey);
  for (const id of ["#rgbwrap", "#depthwrap"]) {
    const el = $(id);
    el.addEventListener("wheel", onWheel, { passive: false });
    el.addEventListener("pointerdown", onDown);
    el.addEventListener("pointermove", onMove);
    el.addEventListener("pointerup", onUp);
    el.addEventListener("pointerleave", () => { S.cursor = null; readDepth(null); if (S.edit) drawOverlay(); });
    el.addEventListener("contextmenu", (e) => e.preventDefault());
  }
  $("#rgbwrap").addEventListener("dblclick", () => { if (S.edit && S.edit.poly.length >= 3) closePolygon(); });
  $("#zoom-reset").addEventListener("click", () => { resetView(); $("#zoom-reset").blur(); });
  $("#thr").addEventListener("input", () => {
    S.thr = Number($("#thr").value);
    $("#thr-val").textContent = S.thr.toFixed(2);
    if (S.frame) {
      if (!selCand()) { const v = visibleCands(); S.csel = v.length ? v[0].key : null; }
      renderFrame();
      drawOverlay();
    }
    candCounts();
  });
  for (const b of document.querySelectorAll("#editbar .tool")) {
    b.addEventListener("click", () => { setTool(b.dataset.tool); b.blur(); });
  }
  $("#brush-radius").addEventListener("input", () => { $("#brush-val").textContent = $("#brush-radius").value; });
  $("#poly-close").addEventListener("click", () => { closePolygon(); $("#poly-close").blur(); });
  $("#edit-save").addEventListener("click", () => { $("#edit-save").blur(); endEdit(true); });
  $("#edit-cancel").addEventListener("click", () => { $("#edit-cancel").blur(); endEdit(false); });
  window.addEventListener("hashchange", () => {  // a link from the report: #frame=<image_id>
    const h = readHash();
    if (h.frame !== null && Number(h.frame) !== S.cur) openFrame(Number(h.frame), h.fruit).catch(onError);
  });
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
  for (const id of ["#f-split", "#f-class", "#f-ripeness", "#f-error", "#f-unlabelled", "#f-candidates", "#f-sort"]) {
    $(id).addEventListener("change", () => { $(id).blur(); loadList().catch(onError); });
  }
}

async function start() {
  setState("loading");
  wire();
  const h = readHash();
  if (h.layer) S.layer = h.layer;
  if (h.thr !== null && !Number.isNaN(Number(h.thr))) S.thr = Number(h.thr);
  await loadInfo();
  setMode(h.mode === "label" ? "label" : "review");
  await loadList();
  const first = h.frame !== null ? Number(h.frame) : (S.frames.length ? S.frames[0].image_id : null);
  if (first !== null) await openFrame(first, h.fruit);
  else setState("ready");
  if (!S.info.writable) status("annotations.json is read-only here: review only");
}

start().catch(onError);

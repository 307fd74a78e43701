// prefnav: the page a person answers preference queries in (no build step; plain DOM + canvas + SVG).
"use strict";

const TOKEN = new URLSearchParams(location.search).get("token") || "";
const $ = (sel, root = document) => root.querySelector(sel);

const Player = window.prefnavPlayer;  // player.js, loaded first
const prefnav = (window.prefnav = {
  player: Player.player,  // the clip player's state (tests read it)
  state: null,      // the last /api/state the page shows
  busy: false,      // a request is in flight: answers and undo are ignored
  timings: [],      // answer-to-next-query round trips, ms (click -> new query painted)
  breakdown: [],    // the same split: request + response (server_ms), images + paint (display_ms)
  shownAt: 0,       // performance.now() when the current query was painted
  shownQuery: null, // the query id shownAt belongs to (null while a query is loading)
  ready: false,     // true once a state is displayed (tests wait on it)
});

// ------------------------------------------------------------------ requests
async function api(path, body) {
  const opts = body === undefined ? { cache: "no-store" } : {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Prefnav-Token": TOKEN },
    body: JSON.stringify(body),
  };
  const r = await fetch(path, opts);
  let data = null;
  try { data = await r.json(); } catch (e) { data = { detail: `${r.status} ${r.statusText}` }; }
  return { ok: r.ok, status: r.status, data };
}

let sayTimer = 0;
function say(text, kind = "info") {
  const m = $("#message");
  m.textContent = text;
  m.className = `banner ${kind}`;
  m.hidden = !text;
  clearTimeout(sayTimer);
  if (kind === "info") sayTimer = setTimeout(() => { m.hidden = true; }, 4000);  // errors stay
}

// ------------------------------------------------------------------ rendering the state
function fmt(v, digits = 1) { return v === null || v === undefined ? "—" : Number(v).toFixed(digits); }

function fillSummary(article, traj) {
  const s = traj.summary;  // the policy kind is not shown: it could sway the answer
  const ul = $(".summary", article);
  ul.replaceChildren();
  const outcome = { success: "reached the goal", collision: "collided", long_time: "ran out of time",
    timeout: "stood still too long" }[s.outcome] || "—";
  const facts = [
    ["Ending", outcome, s.outcome === "success" ? "good" : "bad"],
    ["Reached goal", s.reached_goal === null ? "—" : (s.reached_goal ? "yes" : "no"), s.reached_goal ? "good" : "bad"],
    ["Collision", s.collision === null ? "—" : (s.collision ? "yes" : "no"), s.collision ? "bad" : "good"],
    ["Time", s.time_s === null ? "—" : `${fmt(s.time_s)} s`, ""],
    ["Mean speed", s.mean_speed_kmh === null ? "—" : `${fmt(s.mean_speed_kmh, 0)} km/h`, ""],
    ["Closest to goal", s.closest_to_goal_m === null ? "—" : `${fmt(s.closest_to_goal_m)} m`, ""],
  ];
  for (const [label, value, cls] of facts) {
    const li = document.createElement("li");
    li.innerHTML = `<span class="label"></span><span class="value"></span>`;
    li.firstChild.textContent = label;
    li.lastChild.textContent = value;
    if (value !== "—" && cls) li.lastChild.classList.add(cls);
    ul.appendChild(li);
  }
  const table = $(".features table", article);
  table.replaceChildren();
  for (const [name, v] of Object.entries(s.features)) {
    const tr = table.insertRow();
    tr.insertCell().textContent = name.replace(/_/g, " ");
    tr.insertCell().textContent = Number(v).toFixed(2);
  }
}

function stoppedEarly(st) { return st.stopped_because === "target"; }

function plural(n, word) { return `${n} ${n === 1 ? word : `${word.replace(/y$/, "ie")}s`}`; }

function cosineText(st) { return `expected cosine ${fmt(st.expected_cosine, 2)} of target ${st.stop_at}`; }

function progressText(st) {
  const i = Math.min(st.n_answered + 1, st.n_queries);
  if (!st.done) return st.stop_at == null ? `Query ${i} of ${st.n_queries}` : `Query ${i} of up to ${st.n_queries}`;
  if (stoppedEarly(st)) return `Done after ${plural(st.n_answered, "query")}: the weights are determined`;
  return st.stop_at == null ? `All ${st.n_queries} queries answered` : `All ${st.n_queries} queries answered (the budget)`;
}

function showProgress(st) {
  $("#progress-text").textContent = progressText(st);
  const detail = $("#progress-detail");
  detail.hidden = st.stop_at == null || st.done;
  detail.textContent = `stops when the weights are determined (${cosineText(st)})`;
  $("#progress-bar").style.width = `${st.done ? 100 : (100 * st.n_answered) / Math.max(1, st.n_queries)}%`;
}

function doneText(st) {
  const rest = "The weights below are the reward the car will learn from; weights.json is also in the run folder.";
  if (stoppedEarly(st)) {
    return `The weights are determined after ${st.n_answered} of up to ${plural(st.n_queries, "query")} ` +
      `(${cosineText(st)}), so the study stopped early. ${rest}`;
  }
  if (st.stop_at != null) {
    return `You answered all ${st.n_queries} queries, the budget of this study; the weights were not fully ` +
      `determined by then (${cosineText(st)}). ${rest}`;
  }
  return `You answered all ${st.n_queries} queries. ${rest}`;
}

function drawChart(svg, est, nAnswered) {
  svg.replaceChildren();
  $("#chart-empty").hidden = Boolean(est && nAnswered > 0);
  svg.style.display = est && nAnswered > 0 ? "" : "none";
  if (!est || nAnswered === 0) return;  // before any answer the mean direction is noise: show nothing
  const ns = "http://www.w3.org/2000/svg";
  const rowH = 26, labelW = 110, width = 580, plotW = width - labelW - 110, top = 18;
  const height = top + rowH * est.names.length + 6;
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);
  svg.setAttribute("width", width);
  svg.setAttribute("height", height);
  const x = (v) => labelW + ((Math.max(-1, Math.min(1, v)) + 1) / 2) * plotW;
  const el = (tag, attrs, text) => {
    const e = document.createElementNS(ns, tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    svg.appendChild(e);
    return e;
  };
  for (const v of [-1, -0.5, 0, 0.5, 1]) {
    el("line", { x1: x(v), x2: x(v), y1: top - 4, y2: height - 4, class: v === 0 ? "axis zero" : "axis" });
    el("text", { x: x(v), y: top - 7, class: "tick" }, String(v));
  }
  est.names.forEach((name, j) => {
    const m = est.mean[j], s = est.std[j], y = top + j * rowH + 4, h = rowH - 10;
    el("text", { x: labelW - 8, y: y + h / 2 + 4, class: "name" }, name.replace(/_/g, " "));
    el("rect", { x: Math.min(x(0), x(m)), y, width: Math.max(1, Math.abs(x(m) - x(0))), height: h,
      class: m >= 0 ? "bar pos" : "bar neg" });
    el("line", { x1: x(m - s), x2: x(m + s), y1: y + h / 2, y2: y + h / 2, class: "err" });
    el("line", { x1: x(m - s), x2: x(m - s), y1: y + 3, y2: y + h - 3, class: "err" });
    el("line", { x1: x(m + s), x2: x(m + s), y1: y + 3, y2: y + h - 3, class: "err" });
    el("text", { x: width - 4, y: y + h / 2 + 4, class: "value" }, `${m >= 0 ? "+" : "−"}${Math.abs(m).toFixed(2)} ± ${s.toFixed(2)}`);
  });
}

// What one raw unit of each driving feature is, for the raw-weight column (a reward per that unit).
const RAW_UNITS = {
  success: "per arrival", collision: "per crash unit (a crash is −3)", long_time: "per step-limit ending",
  timeout: "per timeout", potential: "per metre toward the goal", velocity: "per km/h·step outside 25–50 km/h",
};

function rawText(w, j, name) {
  const v = w.w_raw[j];
  if (v === undefined) return "—";
  if ((w.reference_features || []).includes(name)) return "0 (reference ending)";
  const unit = RAW_UNITS[name] ? ` ${RAW_UNITS[name]}` : "";
  return `${v === 0 ? "0" : Number(v).toPrecision(3)}${unit}`;  // significant digits: velocity is ≈ 1e-5
}

function fillWeightsTable(w) {
  const table = $("#weights-table");
  table.replaceChildren();
  const head = table.createTHead().insertRow();
  for (const h of ["feature", "weight (scaled, unit length)", "± std", "weight (raw units, for the reward)"]) {
    const th = document.createElement("th");
    th.textContent = h;
    head.appendChild(th);
  }
  const body = table.createTBody();
  (w.feature_names || []).forEach((name, j) => {
    const tr = body.insertRow();
    tr.insertCell().textContent = name.replace(/_/g, " ");
    for (const v of [w.w_scaled[j], w.w_scaled_std[j]]) {
      tr.insertCell().textContent = v === undefined ? "—" : Number(v).toFixed(4);
    }
    tr.insertCell().textContent = rawText(w, j, name);
  });
}

async function render(st) {
  prefnav.state = st;
  prefnav.shownQuery = null;
  Player.setFastForward(st.fast_forward);
  showProgress(st);
  drawChart($("#chart"), st.estimate, st.n_answered);
  $("#chart-title").textContent = st.done ? "Final weights" : "What your answers say so far";
  $("#answer-same").hidden = !st.weak;
  $("#undo").disabled = st.n_answered === 0;
  $("#study").hidden = st.done;
  $("#done").hidden = !st.done;
  document.body.dataset.queryId = st.query ? String(st.query.id) : "";
  if (st.done) {
    Player.clear();
    const text = JSON.stringify(st.weights, null, 2);
    $("#weights-json").textContent = text;
    fillWeightsTable(st.weights);
    $("#download").href = URL.createObjectURL(new Blob([text + "\n"], { type: "application/json" }));
    $("#done-text").textContent = doneText(st);
  } else {
    for (const [side, traj] of [["a", st.query.trajectories[0]], ["b", st.query.trajectories[1]]]) {
      const article = $(`#traj-${side}`);
      fillSummary(article, traj);
      $(".features", article).open = Object.keys(traj.media.views || {}).length === 0;
    }
    await Player.show(st.query);
  }
  await new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(resolve)));
  prefnav.shownAt = performance.now();
  prefnav.shownQuery = st.query ? st.query.id : null;
  prefnav.ready = true;
  document.body.dataset.answered = String(st.n_answered);
}

async function refresh() {
  const r = await api("api/state");
  if (r.ok) {
    await render(r.data);
    if (!r.data.done) setTimeout(() => prefetchAll(r.data.n_trajectories), 300);
  } else say(`Could not load the study: ${r.data.detail}`, "error");
}

// Prefetch every trajectory's frames into the HTTP cache, one at a time, so that whichever query comes next
// shows without waiting for the network (the set is small and the server is local).
let prefetching = false;
async function prefetchAll(n) {
  if (prefetching) return;
  prefetching = true;
  for (let i = 0; i < n; i++) {
    try {
      const r = await fetch(`api/media/${i}`);
      if (!r.ok) continue;
      const m = await r.json();
      for (const v of Object.values(m.views || {})) await fetch(v.url);
    } catch (e) { /* prefetching is best effort */ }
  }
}

// ------------------------------------------------------------------ answering
// Seconds from query qid's drives shown (frames loaded, playing, painted) to now; null where not measured.
function measuredSeconds(qid, now) {
  if (prefnav.shownQuery !== qid) return null;
  const s = Math.round(now - prefnav.shownAt) / 1000;
  return Number.isFinite(s) && s >= 0 && s < 86400 ? s : null;
}

function setBusy(b) {
  prefnav.busy = b;
  document.body.classList.toggle("busy", b);
  for (const btn of document.querySelectorAll("button.answer, #undo")) btn.disabled = b || (btn.id === "undo" && prefnav.state && prefnav.state.n_answered === 0);
}

async function answer(value) {
  const st = prefnav.state;
  if (prefnav.busy || !st || !st.query || (value === 0 && !st.weak)) return;
  const t0 = performance.now();
  const decision = t0 - prefnav.shownAt;
  const qid = st.query.id;
  const body = { query_id: qid, answer: value };
  const seconds = measuredSeconds(qid, t0);
  if (seconds !== null) body.seconds = seconds;
  setBusy(true);
  try {
    const r = await api("api/answer", body);
    const tServer = performance.now();
    if (!r.ok) {
      say(r.data.detail, "error");
      if (r.status === 409) await refresh();
      return;
    }
    await render(r.data);
    const ms = performance.now() - t0;
    prefnav.timings.push(ms);
    prefnav.breakdown.push({ server_ms: tServer - t0, display_ms: performance.now() - tServer });
    console.log(`prefnav: query ${qid} answered; next query shown after ${ms.toFixed(1)} ms`);
    const choice = value === 1 ? "A" : value === -1 ? "B" : "about the same";
    say(`Recorded “${choice}” for query ${st.n_answered + 1}. Press U to undo.`, "info");
    api("api/timing", { query_id: qid, roundtrip_ms: ms, decision_ms: decision }).catch(() => {});
  } catch (e) {
    say(`The server did not answer (${e.message}); your answer may not be recorded. Reload the page.`, "error");
  } finally {
    setBusy(false);
  }
}

async function undo() {
  const st = prefnav.state;
  if (prefnav.busy || !st || st.n_answered === 0) return;
  setBusy(true);
  try {
    const r = await api("api/undo", { query_id: st.query ? st.query.id : null });
    if (!r.ok) {
      say(r.data.detail, "error");
      if (r.status === 409) await refresh();
      return;
    }
    await render(r.data);
    say("Undone: the last answer was taken back; answer this query again.", "info");
  } catch (e) {
    say(`The server did not answer (${e.message}). Reload the page.`, "error");
  } finally {
    setBusy(false);
  }
}

// ------------------------------------------------------------------ wiring
for (const btn of document.querySelectorAll("button.answer")) {
  btn.addEventListener("click", () => answer(Number(btn.dataset.answer)));
}
$("#undo").addEventListener("click", undo);

document.addEventListener("keydown", (e) => {
  if (e.ctrlKey || e.metaKey || e.altKey || e.repeat) return;
  // a form control with focus (the timeline slider, the speed select) owns its keys: they never answer
  const t = e.target;
  if (t instanceof HTMLSelectElement || t instanceof HTMLInputElement || t instanceof HTMLTextAreaElement) return;
  const k = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  const action = {
    ArrowLeft: () => answer(1), a: () => answer(1),
    ArrowRight: () => answer(-1), b: () => answer(-1),
    "=": () => answer(0), s: () => answer(0),
    u: undo, Backspace: undo,
    r: () => Player.replay(),
  }[k];
  if (action) { e.preventDefault(); action(); }
});

$("#token-warning").hidden = Boolean(TOKEN);
refresh();

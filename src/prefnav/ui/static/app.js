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
const SLOW_MS = 300;  // a write that takes longer shows the busy indicator

async function api(path, body) {
  // the token goes with every request: in a study of several people it says whose page this is
  const opts = body === undefined ? { cache: "no-store", headers: { "X-Prefnav-Token": TOKEN } } : {
    method: "POST",
    headers: { "Content-Type": "application/json", "X-Prefnav-Token": TOKEN },
    body: JSON.stringify(body),
  };
  const slow = body === undefined ? 0 : setTimeout(() => {
    $("#busy").hidden = false;
    prefnav.busyShown = (prefnav.busyShown || 0) + 1;  // how often a write took longer than SLOW_MS
  }, SLOW_MS);
  try {
    const r = await fetch(path, opts);
    let data = null;
    try { data = await r.json(); } catch (e) { data = { detail: `${r.status} ${r.statusText}` }; }
    return { ok: r.ok, status: r.status, data };
  } finally {
    clearTimeout(slow);
    $("#busy").hidden = true;
  }
}

let sayTimer = 0;
function say(text, kind = "info") {
  const m = $("#message");
  m.textContent = text;
  m.className = kind;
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
  if (st.participant) {  // a study of several people: this person's own count beside the study's
    const own = `You answered ${plural(st.n_answered_by_you, "query")}`;
    if (!st.done) return `${own} · the study has ${st.n_answered} of ${st.stop_at == null ? "" : "up to "}${st.n_queries}`;
    return `${own} · the study is complete${stoppedEarly(st) ? ": the weights are determined" : ""}`;
  }
  const i = Math.min(st.n_answered + 1, st.n_queries);
  if (!st.done) return st.stop_at == null ? `Query ${i} of ${st.n_queries}` : `Query ${i} of up to ${st.n_queries}`;
  if (stoppedEarly(st)) return `Done after ${plural(st.n_answered, "query")}: the weights are determined`;
  return st.stop_at == null ? `All ${st.n_queries} queries answered` : `All ${st.n_queries} queries answered (the budget)`;
}

function showProgress(st) {
  $("#progress-text").textContent = progressText(st);
  $("#progress-bar").style.width = `${st.done ? 100 : (100 * st.n_answered) / Math.max(1, st.n_queries)}%`;
}

// The stopping rule's state in words: how far it is, or that it holds.
function ruleText(st) {
  const t = st.trust;
  if (!t) return "";
  const cos = `expected cosine ${fmt(t.expected_cosine, 2)}`;
  if (t.stop_at == null) {
    const left = st.n_queries - st.n_answered;
    return st.done ? `All ${st.n_queries} answers given (${cos}).`
      : `A fixed count of ${st.n_queries} answers: ${plural(left, "more answer")} to go (${cos}).`;
  }
  if (st.continued && !st.done) return `Enough answers already (${cos}, target ${t.stop_at}); you chose to go on — ` +
    "finish whenever you like.";
  if (t.target_met || st.stopped_because === "target") return `Enough: the weights are determined (${cos} ≥ ${t.stop_at}).`;
  if (st.done) return `The budget of ${st.n_queries} answers is spent (${cos}, short of the target ${t.stop_at}).`;
  if (st.n_answered === 0) return `The study stops once the weights are determined (${cos} reaches ${t.stop_at}), ` +
    `or after ${st.n_queries} answers.`;
  const more = t.more_answers == null ? "a few more answers" : `about ${plural(t.more_answers, "more answer")}`;
  return `${more[0].toUpperCase()}${more.slice(1)} until the weights are determined (${cos} of ${t.stop_at}).`;
}

function signText(w) {
  if (w.reference) return "0 (reference)";
  return w.mean >= 0 ? "+ positive" : "− negative";
}

function noteText(w) {
  return `A weight's sign says whether the feature counts as it reads: ${w.name.replace(/_/g, " ")} is ${w.note}.`;
}

function fillTrust(st) {
  const t = st.trust;
  $("#trust").hidden = !t;
  if (!t) return;
  $("#trust-rule").textContent = ruleText(st);
  const table = $("#trust-signs");
  table.replaceChildren();
  const head = table.createTHead().insertRow();
  for (const h of ["weight", "sign", "sign certainty"]) {
    const th = document.createElement("th");
    th.textContent = h;
    head.appendChild(th);
  }
  const body = table.createTBody();
  for (const w of t.weights) {
    const tr = body.insertRow();
    tr.title = w.note || "";
    tr.addEventListener("click", () => { if (w.note) $("#trust-note").textContent = noteText(w); });
    tr.insertCell().textContent = w.name.replace(/_/g, " ");
    tr.insertCell().textContent = st.n_answered === 0 ? "—" : signText(w);
    const cell = tr.insertCell();
    if (w.reference) {
      cell.textContent = "the other endings are measured against it";
      cell.className = "muted";
    } else {
      const p = st.n_answered === 0 ? 0.5 : w.sign_probability;
      cell.innerHTML = '<span class="meter"><span></span></span> <span class="pct"></span>';
      cell.firstChild.firstChild.style.width = `${Math.round(200 * (p - 0.5))}%`;  // 0.5 (a coin) .. 1 (certain)
      cell.lastChild.textContent = st.n_answered === 0 ? "—" :
        `${Math.round(100 * p)}%${w.determined ? " ✓ determined" : ""}`;
      if (w.determined) tr.classList.add("determined");
    }
  }
  const noted = t.weights.find((w) => w.name === "collision" && w.note) || t.weights.find((w) => w.note);
  $("#trust-note").textContent = noted ? `${noteText(noted)} Tap a row for its feature.` : "";
  $("#finish-now").hidden = !st.can_finish;
}

function doneText(st) {
  const rest = "The weights below are the reward the car will learn from; weights.json is also in the run folder.";
  if (st.stopped_because === "person") {
    return `You finished after ${plural(st.n_answered, "answer")}, going on past the point where the weights were ` +
      `determined (${cosineText(st)}). ${rest}`;
  }
  if (st.stopped_because === "exhausted") {
    return `Every remaining pair was skipped, so there is nothing left to ask (${cosineText(st)}). ${rest}`;
  }
  if (stoppedEarly(st)) {
    return `Enough: the weights are determined after ${st.n_answered} of up to ${plural(st.n_queries, "query")} ` +
      `(${cosineText(st)}). Finish, or continue answering if you like. ${rest}`;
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
  svg.setAttribute("viewBox", `0 0 ${width} ${height}`);  // scales to its box: CSS width 100%, max 580 px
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

// Under the chart: the inferred person model's sentence (after the first answer: before it the prior speaks) and the
// attention checks' count; both stay hidden for a fixed-model study without checks.
function fillPerson(est, nAnswered) {
  const person = est && nAnswered > 0 ? est.person : null;
  $("#person-line").hidden = !person;
  $("#person-line").textContent = person ? person.line : "";
  const c = est ? est.attention_checks : null;
  const line = $("#attention-line");
  line.hidden = !c || !c.answered;  // none answered yet: nothing to count
  line.textContent = c && c.answered ? `attention checks: ${c.passed} of ${c.answered} passed` : "";
  line.classList.toggle("warning", Boolean(c && c.failed > 0));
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

function canUndo(st) { return Boolean(st) && !st.closed && st.n_answered + (st.n_skipped || 0) > 0; }

function showInstructions(st) {
  const show = !st.instructions_seen && !st.done && !prefnav.instructionsDismissed;
  $("#instructions").hidden = !show;
  return show;
}

async function render(st) {
  prefnav.state = st;
  prefnav.shownQuery = null;
  Player.setFastForward(st.fast_forward);
  showProgress(st);
  fillTrust(st);
  drawChart($("#chart"), st.estimate, st.n_answered);
  fillPerson(st.estimate, st.n_answered);
  $("#chart-title").textContent = st.done ? "Final weights" : "What your answers say so far";
  $("#answer-same").hidden = !st.weak;
  $("#undo").disabled = !canUndo(st);
  $("#undo").hidden = Boolean(st.closed);
  const instructions = showInstructions(st);
  $("#study").hidden = st.done || instructions;
  $("#done").hidden = !st.done;
  (st.done ? $("#done") : $("#answer-bar")).prepend($("#message"));  // messages sit where the person looks
  // a closed loop says what it is doing (a policy training on the answers so far, new drives joining the pool)
  $("#loop-notice").hidden = !st.notice;
  $("#loop-notice").textContent = st.notice ? st.notice.text : "";
  document.body.dataset.queryId = st.query ? String(st.query.id) : "";
  document.body.classList.toggle("closed", Boolean(st.closed));
  if (st.done) {
    Player.clear();
    const text = JSON.stringify(st.weights, null, 2);
    $("#weights-json").textContent = text;
    fillWeightsTable(st.weights);
    $("#download").href = URL.createObjectURL(new Blob([text + "\n"], { type: "application/json" }));
    $("#done-title").textContent = st.stopped_because === "target" && !st.closed ? "Enough answers — thank you!"
      : "Study complete — thank you!";
    $("#done-text").textContent = doneText(st);
    $("#continue").hidden = !st.can_continue;
    $("#finish").hidden = Boolean(st.closed) || Boolean(st.notice);  // a loop ends the study itself
    $("#closed-text").hidden = !st.closed;
    $("#closed-text").textContent = st.closed ? `Finished: the server has stopped and weights.json is saved in ` +
      `${st.run_dir || "the run folder"}. You can close this tab; \`prefnav serve --session ` +
      `${st.run_dir || "RUN"}\` reopens the study.` : "";
  } else if (instructions) {
    Player.clear();
  } else {
    for (const [side, traj] of [["a", st.query.trajectories[0]], ["b", st.query.trajectories[1]]]) {
      const article = $(`#traj-${side}`);
      fillSummary(article, traj);
      const animated = Object.keys(traj.media.views || {}).length > 0 || Boolean(traj.media.track);
      $(".features", article).open = !animated;  // nothing to watch: the facts are what there is
    }
    await Player.show(st.query, st.town);
  }
  await new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(resolve)));
  prefnav.shownAt = performance.now();
  prefnav.shownQuery = st.query ? st.query.id : null;
  prefnav.ready = true;
  document.body.dataset.answered = String(st.n_answered);
  // a done page of a loop looks again until the loop is over: a round's drives may reopen the study
  clearTimeout(prefnav.loopTimer);
  if (st.done && st.notice && !st.notice.over) prefnav.loopTimer = setTimeout(refresh, 3000);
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
  for (const btn of document.querySelectorAll("button.answer, #undo, #finish, #continue, #finish-now")) {
    btn.disabled = b || (btn.id === "undo" && !canUndo(prefnav.state));
  }
}

// value: 1 (A), -1 (B), 0 (about the same, weak studies) or "skip" (can't tell).
async function answer(value) {
  const st = prefnav.state;
  if (prefnav.busy || !st || !st.query || (value === 0 && !st.weak) || !$("#study").offsetParent) return;
  const t0 = performance.now();
  const decision = t0 - prefnav.shownAt;
  const qid = st.query.id;
  const skip = value === "skip";
  const body = skip ? { query_id: qid } : { query_id: qid, answer: value };
  const seconds = measuredSeconds(qid, t0);
  if (seconds !== null) body.seconds = seconds;
  setBusy(true);
  try {
    const r = await api(skip ? "api/skip" : "api/answer", body);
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
    const choice = value === 1 ? "A" : value === -1 ? "B" : value === 0 ? "about the same" : "can't tell";
    say(skip ? "Skipped: that pair will not be asked again. Press U to undo." :
      `Recorded “${choice}” for ${st.participant ? "your " : ""}query ${(st.participant ? st.n_answered_by_you : st.n_answered) + 1}. Press U to undo.`, "info");
    api("api/timing", { query_id: qid, roundtrip_ms: ms, decision_ms: decision }).catch(() => {});
  } catch (e) {
    say(`The server did not answer (${e.message}); your answer may not be recorded. Reload the page.`, "error");
  } finally {
    setBusy(false);
  }
}

// A state-changing request that names the query the page shows (null on the done page); 409: the tab was stale.
async function act(path, done) {
  const st = prefnav.state;
  if (prefnav.busy || !st) return;
  setBusy(true);
  try {
    const r = await api(path, { query_id: st.query ? st.query.id : null });
    if (!r.ok) {
      say(r.data.detail, "error");
      if (r.status === 409) await refresh();
      return;
    }
    await render(r.data);
    if (done) say(done, "info");
  } catch (e) {
    say(`The server did not answer (${e.message}). If it was stopped, run \`prefnav serve --session ` +
      `${st.run_dir || "RUN"}\` and reload this page: nothing you answered is lost.`, "error");
  } finally {
    setBusy(false);
  }
}

function undo() {
  if (!canUndo(prefnav.state)) return;
  return act("api/undo", "Undone: the last answer was taken back; answer this query again.");
}

async function dismissInstructions() {
  prefnav.instructionsDismissed = true;
  api("api/page", { instructions_seen: true }).catch(() => {});  // remembered for the study; best effort
  if (prefnav.state) await render(prefnav.state);
}

// ------------------------------------------------------------------ wiring
for (const btn of document.querySelectorAll("button.answer")) {
  btn.addEventListener("click", () => {
    btn.blur();
    answer(btn.dataset.answer === "skip" ? "skip" : Number(btn.dataset.answer));
  });
}
$("#undo").addEventListener("click", undo);
$("#finish").addEventListener("click", () => act("api/finish"));
$("#finish-now").addEventListener("click", () => act("api/finish"));
$("#continue").addEventListener("click", () => act("api/continue", "Going on: answer as many more as you like, " +
  "then press Finish now."));
$("#instructions-ok").addEventListener("click", dismissInstructions);

document.addEventListener("keydown", (e) => {
  if (e.ctrlKey || e.metaKey || e.altKey || e.repeat) return;
  // a form control with focus (the timeline slider, the speed select) owns its keys: they never answer
  const t = e.target;
  if (t instanceof HTMLSelectElement || t instanceof HTMLInputElement || t instanceof HTMLTextAreaElement) return;
  const k = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  if (!$("#instructions").hidden) {  // the card first: Enter dismisses it, nothing answers
    if (k === "Enter" || k === "Escape") { e.preventDefault(); dismissInstructions(); }
    return;
  }
  if (t instanceof HTMLButtonElement && (k === " " || k === "Enter")) return;  // a focused button owns them
  const action = {
    ArrowLeft: () => answer(1), a: () => answer(1),
    ArrowRight: () => answer(-1), b: () => answer(-1),
    "=": () => answer(0), s: () => answer(0),
    c: () => answer("skip"),
    u: undo, Backspace: undo,
    r: () => Player.replay(),
    " ": () => Player.togglePause(),
  }[k];
  if (action) { e.preventDefault(); action(); }
});

$("#token-warning").hidden = Boolean(TOKEN);
refresh();

// prefnav: the researcher's page of a study of several people (GET api/researcher every few seconds).
"use strict";

const TOKEN = new URLSearchParams(location.search).get("token") || "";
const REFRESH_MS = 3000;
const $ = (sel) => document.querySelector(sel);
window.prefnavResearcher = { status: null, refreshes: 0 };  // tests read it

function num(v, digits = 2) { return v === null || v === undefined ? "—" : Number(v).toFixed(digits); }

function cell(text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

function render(s) {
  $("#progress").textContent = `${s.n_answered} of ${s.n_queries} answers` +
    (s.done ? ` · complete (${s.stopped_because})` : "") +
    (s.more_answers !== null && !s.done ? ` · about ${s.more_answers} more` : "");
  const w = s.pooled.names.map((n, i) => `${n} ${num(s.pooled.mean[i])}`).join(", ");
  $("#pooled").textContent = `Pooled reward (${s.n_pooled} answers${s.excluded.length ? `, without ${s.excluded.join(", ")}` : ""}; ` +
    `expected cosine ${num(s.expected_cosine, 3)}): ${w}`;
  $("#line").textContent = s.line;
  $("#line").className = s.flagged.length ? "warn" : "";
  const body = $("#people tbody");
  body.replaceChildren();
  for (const p of s.participants) {
    const tr = document.createElement("tr");
    tr.dataset.name = p.name;
    if (p.flags.length) tr.className = "flagged";
    const checks = p.attention_checks ? `${p.attention_checks.passed} of ${p.attention_checks.answered}` : "—";
    const beta = p.beta === null ? "—" : `${num(p.beta)} (${num(p.beta_90[0])}–${num(p.beta_90[1])})`;
    const a = p.agreement;
    const cos = a.cosine === null ? "—" : `${num(a.cosine)} (${num(a.cosine_90[0])}–${num(a.cosine_90[1])})`;
    tr.append(cell(p.name + (p.active ? "" : " (revoked)")), cell(String(p.n_answered)), cell(String(p.n_skipped)),
      cell(num(p.seconds_median, 1)), cell(checks), cell(beta), cell(p.lapse === null ? "—" : `${num(100 * p.lapse, 0)}%`),
      cell(num(a.p_shared)), cell(cos), cell(p.flags.join(", ") || "—", p.flags.length ? "flag" : ""),
      cell(p.active ? "active" : "revoked"));
    body.append(tr);
  }
  $("#updated").textContent = `Updated ${new Date().toLocaleTimeString()}` +
    (s.up_to_date ? "." : "; newer answers are being counted.");
}

async function refresh() {
  try {
    const r = await fetch("api/researcher", { cache: "no-store", headers: { "X-Prefnav-Token": TOKEN } });
    const data = await r.json();
    if (!r.ok) { $("#line").textContent = data.detail || `${r.status}`; $("#line").className = "warn"; return; }
    window.prefnavResearcher.status = data;
    window.prefnavResearcher.refreshes += 1;
    render(data);
  } catch (e) {
    $("#line").textContent = `The server does not answer (${e}); retrying.`;
  } finally {
    setTimeout(refresh, REFRESH_MS);
  }
}
refresh();

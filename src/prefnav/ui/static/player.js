// prefnav: the clip player: both drives of a query on one clock (top-down and camera views), its controls.
// The page (app.js) calls window.prefnavPlayer.show(query) and reads window.prefnavPlayer.player.
"use strict";

(() => {
const $ = (sel, root = document) => root.querySelector(sel);

// ------------------------------------------------------------------ images (sprite sheets), a few kept decoded
const images = new Map();  // url -> Promise<HTMLImageElement>, most recent last
const KEEP_IMAGES = 8;     // a sprite sheet decodes to tens of MB: keep the current and the last few only
function loadImage(url) {
  if (images.has(url)) {
    const p = images.get(url);
    images.delete(url);
    images.set(url, p);
    return p;
  }
  const p = new Promise((resolve, reject) => {
    const img = new Image();
    img.onload = () => resolve(img);
    img.onerror = () => { images.delete(url); reject(new Error(`could not load ${url}`)); };
    img.src = url;
  });
  images.set(url, p);
  while (images.size > KEEP_IMAGES) images.delete(images.keys().next().value);
  return p;
}

// ------------------------------------------------------------------ synchronised player
// One clock for both drives: `speed` simulated seconds per second, `speed × fastForward` while every drive
// crawls or has ended (the time model of querying.human_time; the server sends each drive's crawl_s intervals).
const player = {
  start: 0, offset: 0, paused: false, speed: 2, fastForward: 1, raf: 0, panels: [],
  endedAt: 0,       // performance.now() when the clock reached the end (0: not yet)
  ffShown: false,   // whether this play has fast-forwarded
};

function panelEnd(p) { return p.media.duration_s || p.media.n_frames * p.media.frame_dt_s || 0; }

function duration() { return Math.max(0.1, ...player.panels.map(panelEnd)); }

function hasViews(p) { return Object.keys(p.media.views || {}).length > 0; }

// Whether the clock fast-forwards at simulated time t: every drive is in a crawl interval or past its end.
function crawling(t) {
  return player.fastForward > 1 && player.panels.some(hasViews) && player.panels.every((p) =>
    t >= panelEnd(p) || (p.media.crawl_s || []).some(([t0, t1]) => t0 <= t && t < t1));
}

// The first time after t where crawling(t) may change: a crawl interval's start or end, or a drive's end.
function nextChange(t) {
  let next = duration();
  for (const p of player.panels) {
    for (const v of [panelEnd(p), ...(p.media.crawl_s || []).flat()]) if (v > t && v < next) next = v;
  }
  return next;
}

// The simulated time `wall` seconds after t, the clock running piecewise at its normal or fast-forward rate.
function advance(t, wall) {
  const total = duration();
  while (wall > 0 && t < total) {
    const rate = player.speed * (crawling(t) ? player.fastForward : 1);
    const next = nextChange(t);
    if (wall * rate < next - t) return t + wall * rate;
    wall -= (next - t) / rate;
    t = next;
  }
  return Math.min(t, total);
}

function drawPanel(panel, t) {
  for (const [name, view] of Object.entries(panel.media.views || {})) {
    const img = panel.images[name];
    const canvas = panel.canvases[name];
    if (!img || !canvas) continue;
    const dt = panel.media.duration_s / view.n || panel.media.frame_dt_s || 0.1;
    const k = Math.max(0, Math.min(view.n - 1, Math.floor(t / dt)));
    const sx = (k % view.cols) * view.w, sy = Math.floor(k / view.cols) * view.h;
    const ctx = canvas.getContext("2d");
    ctx.imageSmoothingEnabled = view.w >= canvas.width / 2;
    const s = Math.min(canvas.width / view.w, canvas.height / view.h);
    const w = view.w * s, h = view.h * s;
    ctx.fillStyle = "#f4f4f0";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    ctx.drawImage(img, sx, sy, view.w, view.h, (canvas.width - w) / 2, (canvas.height - h) / 2, w, h);
  }
}

function currentTime() {
  if (player.paused) return player.offset;
  return advance(player.offset, (performance.now() - player.start) / 1000);
}

function showFastForward(on) {
  const el = $("#fast-forward");
  if (el.hidden === on) el.hidden = !on;
  player.ffShown = player.ffShown || on;
}

function tick() {
  const total = duration();
  let t = currentTime();
  if (t >= total) {
    if (!player.paused && !player.endedAt) player.endedAt = performance.now();
    t = total; player.paused = true; player.offset = total;
  }
  showFastForward(!player.paused && crawling(t));
  for (const p of player.panels) drawPanel(p, t);
  $("#clock").textContent = `${t.toFixed(1)} / ${total.toFixed(1)} s`;
  $("#scrub").value = String(Math.round((t / total) * 1000));
  player.raf = player.paused ? 0 : requestAnimationFrame(tick);
}

function play(from = 0) {
  player.offset = from;
  player.start = performance.now();
  player.paused = false;
  player.endedAt = 0;
  player.ffShown = false;
  if (!player.raf) player.raf = requestAnimationFrame(tick);
}

function seek(frac) {
  player.paused = true;
  player.offset = frac * duration();
  if (player.raf) cancelAnimationFrame(player.raf);
  player.raf = 0;
  tick();
}



// Show query q's two drives (q.trajectories: [A, B], each with .media) and start playing both from 0; resolves
// once both drives' frames are loaded and the first frame is painted.
async function show(q) {
  const panels = [];
  for (const [side, traj] of [["a", q.trajectories[0]], ["b", q.trajectories[1]]]) {
    const article = $(`#traj-${side}`);
    const views = traj.media.views || {};
    const panel = { side, media: traj.media, images: {}, canvases: {} };
    for (const name of ["topdown", "camera"]) {
      const canvas = $(`canvas.${name}`, article);
      canvas.parentElement.hidden = !views[name];
      if (views[name]) panel.canvases[name] = canvas;
    }
    $(".no-media", article).hidden = Object.keys(views).length > 0;
    panels.push(panel);
  }
  // Both drives' frames must be loaded before the query is shown, so that they start in sync.
  await Promise.all(panels.flatMap((p) => Object.entries(p.media.views || {}).map(async ([name, v]) => {
    try {
      const img = await loadImage(v.url);
      if (img.decode) await img.decode();  // decode off the main thread before the first draw
      p.images[name] = img;
    } catch (e) { console.warn(e.message); }
  })));
  player.panels = panels;
  for (const p of panels) drawPanel(p, 0);
  play(0);
}

function clear() {
  player.panels = [];
  player.paused = true;
  if (player.raf) cancelAnimationFrame(player.raf);
  player.raf = 0;
}

function setFastForward(factor) {
  player.fastForward = factor || 1;
  $("#fast-forward").textContent = `▶▶ fast-forward ${player.fastForward}×: both cars stand still or crawl`;
}

function togglePause() {
  if (player.paused) play(currentTime() >= duration() ? 0 : currentTime());
  else { player.offset = currentTime(); player.paused = true; }
}

// ------------------------------------------------------------------ controls
$("#replay").addEventListener("click", () => play(0));
$("#speed").addEventListener("change", (e) => {
  const t = currentTime();
  player.speed = Number(e.target.value);
  if (!player.paused) play(t);
  e.target.blur();
});
$("#scrub").addEventListener("input", (e) => seek(Number(e.target.value) / 1000));

window.prefnavPlayer = { player, show, clear, play, seek, replay: () => play(0), togglePause, setFastForward };
})();

// prefnav: the clip player: both drives of a query on one clock (top-down and camera views), its controls.
// The page (app.js) calls window.prefnavPlayer.show(query) and reads window.prefnavPlayer.player.
// The top-down view is drawn every animation frame from each drive's track (media.track: poses per step), zoomed
// to the two drives' area (the same crop for A and B), over the town's background (state.town) or a plain ground.
"use strict";

(() => {
const $ = (sel, root = document) => root.querySelector(sel);

const COLOR = { a: "#2563eb", b: "#c2410c" };  // the page's colours of drive A and B
const START_COLOR = "#16a34a", GOAL_COLOR = "#dc2626", GROUND = "#eef0ea";
const MIN_SPAN_M = 40;       // the view shows at least this many metres across
const MARGIN_M = 6;          // around the drives' bounds (or 8 % of their span, whichever is more)
const STILL_KMH = 0.5;       // a stretch where every car is below this is "standing still", else "crawling"
const CAR_LEN_M = 4.6;       // the arrow is the car's length, kept within CAR_PX on screen
const CAR_PX = [15, 26];
const END = {                // how a drive ended: label (at its end time), marker colour
  success: [(t) => `reached the goal at ${t} s`, "#15803d"],
  collision: [(t) => `crashed at ${t} s`, "#b91c1c"],
  timeout: [(t) => `stood still — timed out at ${t} s`, "#6b7280"],
  long_time: [(t) => `out of time at ${t} s`, "#b45309"],
  "": [(t) => `ended at ${t} s`, "#6b7280"],
};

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

async function decoded(url) {
  const img = await loadImage(url);
  if (img.decode) await img.decode();  // decode off the main thread before the first draw
  return img;
}

// ------------------------------------------------------------------ synchronised player
// One clock for both drives: `speed` simulated seconds per second, `speed × fastForward` while every drive
// crawls or has ended (the time model of querying.human_time; the server sends each drive's crawl_s intervals).
const player = {
  start: 0, offset: 0, paused: false, speed: 2, fastForward: 1, raf: 0, panels: [],
  endedAt: 0,       // performance.now() when the clock reached the end (0: not yet)
  ffShown: false,   // whether this play has fast-forwarded
  solo: null,       // "a" or "b": that drive replays alone while the other shows its end; null: both play
  view: null,       // {x0, y0, x1, y1} metres: the top-down crop, the same for both drives (null: no track)
  town: null,       // {info, img}: the town's background (state.town), when the set names a town
  drawn: 0,         // top-down frames drawn at a new clock time this play (frames per second = drawn / wall s)
  t: 0,             // the clock's simulated time last drawn
};

function panelEnd(p) { return p.media.duration_s || p.media.n_frames * p.media.frame_dt_s || 0; }

function active() { return player.solo ? player.panels.filter((p) => p.side === player.solo) : player.panels; }

function duration() { return Math.max(0.1, ...active().map(panelEnd)); }

function hasMedia(p) { return Boolean(p.track) || Object.keys(p.media.views || {}).length > 0; }

// Whether the clock fast-forwards at simulated time t: every drive is in a crawl interval or past its end.
function crawling(t) {
  return player.fastForward > 1 && active().some(hasMedia) && active().every((p) =>
    t >= panelEnd(p) || (p.media.crawl_s || []).some(([t0, t1]) => t0 <= t && t < t1));
}

// The first time after t where crawling(t) may change: a crawl interval's start or end, or a drive's end.
function nextChange(t) {
  let next = duration();
  for (const p of active()) {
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

// Where the fast-forward stretch that contains t ends, and whether every car stands still all along it.
function stretch(t) {
  let t1 = t;
  const total = duration();
  while (t1 < total && crawling(t1)) t1 = nextChange(t1);
  const still = active().every((p) => {
    const tr = p.track;
    if (t >= panelEnd(p)) return true;  // an ended drive stands still
    if (!tr || !tr.v) return false;
    for (let k = Math.max(0, index(tr, t)); k < tr.n && tr.t[k] < t1; k++) if (tr.v[k] >= STILL_KMH) return false;
    return true;
  });
  return { t1, still };
}

// ------------------------------------------------------------------ tracks
function prepareTrack(m) {
  const tr = m.track;
  if (!tr || !tr.t_s || !tr.t_s.length) return null;
  return { t: tr.t_s, x: tr.x_m, y: tr.y_m, yaw: tr.yaw_rad, v: tr.speed_kmh || null, n: tr.t_s.length };
}

// The last k with tr.t[k] <= t (-1 before the first pose).
function index(tr, t) {
  let lo = 0, hi = tr.n - 1;
  if (t < tr.t[0]) return -1;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (tr.t[mid] <= t) lo = mid; else hi = mid - 1;
  }
  return lo;
}

// The pose at time t, linearly interpolated between steps (held before the first and after the last).
function poseAt(tr, t) {
  const k = index(tr, t);
  if (k < 0) return { k: 0, x: tr.x[0], y: tr.y[0], yaw: tr.yaw[0] };
  if (k >= tr.n - 1) return { k, x: tr.x[k], y: tr.y[k], yaw: tr.yaw[k] };
  const f = (t - tr.t[k]) / Math.max(1e-9, tr.t[k + 1] - tr.t[k]);
  let dyaw = tr.yaw[k + 1] - tr.yaw[k];
  dyaw -= 2 * Math.PI * Math.round(dyaw / (2 * Math.PI));  // the short way round
  return { k, x: tr.x[k] + f * (tr.x[k + 1] - tr.x[k]), y: tr.y[k] + f * (tr.y[k + 1] - tr.y[k]),
    yaw: tr.yaw[k] + f * dyaw };
}

// The crop both drives share: their bounds with a margin, at least MIN_SPAN_M, square, inside the town if it fits.
function computeView(panels, town) {
  const b = panels.filter((p) => p.track && p.media.bounds_m).map((p) => p.media.bounds_m);
  if (!b.length) return null;
  const bx0 = Math.min(...b.map((v) => v[0])), by0 = Math.min(...b.map((v) => v[1]));
  const bx1 = Math.max(...b.map((v) => v[2])), by1 = Math.max(...b.map((v) => v[3]));
  const big = Math.max(bx1 - bx0, by1 - by0);
  const span = Math.max(MIN_SPAN_M, big + 2 * Math.max(MARGIN_M, 0.08 * big));
  const cx = (bx0 + bx1) / 2, cy = (by0 + by1) / 2;
  let [x0, x1, y0, y1] = [cx - span / 2, cx + span / 2, cy - span / 2, cy + span / 2];
  if (town) {  // slide the crop back over the town where it fits, never uncovering the drives
    const [ex, ey] = town.extent_m;
    const slide = (lo, hi, blo, bhi, ext) => {
      if (hi - lo > ext) return 0;
      if (lo < 0 && blo >= 0) return Math.min(-lo, blo - lo);
      if (hi > ext && bhi <= ext) return -Math.min(hi - ext, hi - bhi);
      return 0;
    };
    const dx = slide(x0, x1, bx0, bx1, ex), dy = slide(y0, y1, by0, by1, ey);
    x0 += dx; x1 += dx; y0 += dy; y1 += dy;
  }
  return { x0, y0, x1, y1 };
}

// ------------------------------------------------------------------ drawing
// Size the canvas's backing store to its CSS size × devicePixelRatio; returns [css width, css height, dpr].
function fitCanvas(canvas) {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (!w || !h) return null;
  const dpr = window.devicePixelRatio || 1;
  const bw = Math.round(w * dpr), bh = Math.round(h * dpr);
  if (canvas.width !== bw || canvas.height !== bh) { canvas.width = bw; canvas.height = bh; }
  return [w, h, bw / w];
}

function niceLength(m) {
  for (const v of [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000]) if (v >= m) return v;
  return 1000;
}

function drawArrow(ctx, x, y, heading, len, fill) {
  const c = Math.cos(heading), s = Math.sin(heading);
  const pts = [[0.6, 0], [-0.4, 0.34], [-0.18, 0], [-0.4, -0.34]];
  ctx.beginPath();
  pts.forEach(([u, v], k) => {
    const px = x + len * (u * c - v * s), py = y + len * (u * s + v * c);
    if (k) ctx.lineTo(px, py); else ctx.moveTo(px, py);
  });
  ctx.closePath();
  ctx.lineJoin = "round";
  ctx.lineWidth = 2.5;
  ctx.strokeStyle = "#ffffff";
  ctx.stroke();
  ctx.fillStyle = fill;
  ctx.fill();
}

function drawEndMarker(ctx, x, y, kind, r) {
  const color = (END[kind] || END[""])[1];
  ctx.lineWidth = 3;
  ctx.strokeStyle = "#ffffff";
  ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke();
  ctx.lineWidth = 2;
  ctx.strokeStyle = color;
  ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke();
  // a badge up and to the right: ✕ crash, ✓ goal, ‖ stood still, clock hands out of time
  const bx = x + r * 0.8, by = y - r * 0.8, br = 6.5;
  ctx.fillStyle = color;
  ctx.beginPath(); ctx.arc(bx, by, br, 0, 2 * Math.PI); ctx.fill();
  ctx.strokeStyle = "#ffffff"; ctx.lineWidth = 1.8; ctx.lineCap = "round";
  ctx.beginPath();
  if (kind === "collision") {
    ctx.moveTo(bx - 3, by - 3); ctx.lineTo(bx + 3, by + 3); ctx.moveTo(bx + 3, by - 3); ctx.lineTo(bx - 3, by + 3);
  } else if (kind === "success") {
    ctx.moveTo(bx - 3.2, by); ctx.lineTo(bx - 1, by + 2.6); ctx.lineTo(bx + 3.4, by - 2.6);
  } else if (kind === "long_time") {
    ctx.moveTo(bx, by - 3.6); ctx.lineTo(bx, by); ctx.lineTo(bx + 2.8, by + 1.4);
  } else {
    ctx.moveTo(bx - 1.6, by - 3); ctx.lineTo(bx - 1.6, by + 3); ctx.moveTo(bx + 1.6, by - 3); ctx.lineTo(bx + 1.6, by + 3);
  }
  ctx.stroke();
  ctx.lineCap = "butt";
}

// The top-down view of panel p at its own time tp, from its track.
function drawTrack(p, tp, ended) {
  const canvas = p.canvases.topdown;
  const size = canvas && player.view ? fitCanvas(canvas) : null;
  if (!size) return;
  const [w, h, k] = size;
  const ctx = canvas.getContext("2d");
  ctx.setTransform(k, 0, 0, k, 0, 0);
  // the square view, widened to the canvas's aspect about its centre
  const v = player.view;
  const s = Math.min(w / (v.x1 - v.x0), h / (v.y1 - v.y0));  // CSS px per metre
  const cx = (v.x0 + v.x1) / 2, cy = (v.y0 + v.y1) / 2;
  const X = (x) => w / 2 + (x - cx) * s, Y = (y) => h / 2 - (y - cy) * s;
  p.pxPerM = s;
  ctx.fillStyle = GROUND;
  ctx.fillRect(0, 0, w, h);
  const town = player.town;
  if (town && town.img) {  // the crop of the town's background (clipped to the image)
    const ppm = town.info.px_per_m, ey = town.info.extent_m[1];
    const wx0 = cx - w / 2 / s, wy1 = cy + h / 2 / s;  // world at the canvas's top left
    let sx = wx0 * ppm, sy = (ey - wy1) * ppm, sw = (w / s) * ppm, sh = (h / s) * ppm;
    let dx = 0, dy = 0, dw = w, dh = h;
    const f = w / sw;  // CSS px per image px
    if (sx < 0) { dx -= sx * f; dw += sx * f; sw += sx; sx = 0; }
    if (sy < 0) { dy -= sy * f; dh += sy * f; sh += sy; sy = 0; }
    if (sx + sw > town.img.width) { const cut = sx + sw - town.img.width; sw -= cut; dw -= cut * f; }
    if (sy + sh > town.img.height) { const cut = sy + sh - town.img.height; sh -= cut; dh -= cut * f; }
    ctx.imageSmoothingEnabled = true;
    if (sw > 0 && sh > 0) ctx.drawImage(town.img, sx, sy, sw, sh, dx, dy, dw, dh);
  } else {  // a plain ground with a 10-m grid
    const step = Math.max(10, niceLength(40 / s));
    ctx.strokeStyle = "rgba(0, 0, 0, 0.06)";
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let x = Math.ceil((cx - w / 2 / s) / step) * step; X(x) < w; x += step) { ctx.moveTo(X(x), 0); ctx.lineTo(X(x), h); }
    for (let y = Math.ceil((cy - h / 2 / s) / step) * step; Y(y) > 0; y += step) { ctx.moveTo(0, Y(y)); ctx.lineTo(w, Y(y)); }
    ctx.stroke();
  }
  const tr = p.track, pose = poseAt(tr, tp);
  p.pose = { x_m: pose.x, y_m: pose.y, yaw_rad: pose.yaw };
  // the path so far: a white casing, then the drive's colour, lighter
  if (pose.k > 0 || tp > tr.t[0]) {
    ctx.beginPath();
    ctx.moveTo(X(tr.x[0]), Y(tr.y[0]));
    for (let j = 1; j <= pose.k; j++) ctx.lineTo(X(tr.x[j]), Y(tr.y[j]));
    ctx.lineTo(X(pose.x), Y(pose.y));
    ctx.lineJoin = "round"; ctx.lineCap = "round";
    ctx.strokeStyle = "rgba(255, 255, 255, 0.85)"; ctx.lineWidth = 6; ctx.stroke();
    ctx.strokeStyle = p.pathColor; ctx.lineWidth = 3; ctx.stroke();
    ctx.lineCap = "butt";
  }
  // start ● and goal ⚑
  const st = p.media.start_m, goal = p.media.goal_m;
  if (st) {
    ctx.beginPath(); ctx.arc(X(st[0]), Y(st[1]), 5.5, 0, 2 * Math.PI);
    ctx.fillStyle = START_COLOR; ctx.fill(); ctx.lineWidth = 2; ctx.strokeStyle = "#ffffff"; ctx.stroke();
  }
  if (goal) {
    const gx = X(goal[0]), gy = Y(goal[1]);
    ctx.lineWidth = 4; ctx.strokeStyle = "#ffffff";
    ctx.beginPath(); ctx.moveTo(gx, gy + 1); ctx.lineTo(gx, gy - 16); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(gx, gy - 16); ctx.lineTo(gx + 12, gy - 12); ctx.lineTo(gx, gy - 8); ctx.closePath();
    ctx.lineWidth = 2; ctx.stroke();
    ctx.fillStyle = GOAL_COLOR; ctx.fill();
    ctx.lineWidth = 2; ctx.strokeStyle = "#1f2937";
    ctx.beginPath(); ctx.moveTo(gx, gy + 1); ctx.lineTo(gx, gy - 16); ctx.stroke();
    ctx.beginPath(); ctx.arc(gx, gy, 2.5, 0, 2 * Math.PI); ctx.fillStyle = "#1f2937"; ctx.fill();
  }
  // the car: an arrow in the drive's colour (y up in the world, down on the canvas)
  const len = Math.min(CAR_PX[1], Math.max(CAR_PX[0], CAR_LEN_M * s));
  const px = X(pose.x), py = Y(pose.y);
  p.carPx = { x: px, y: py };
  drawArrow(ctx, px, py, -pose.yaw, len, COLOR[p.side]);
  if (ended) drawEndMarker(ctx, X(p.media.ending.x_m), Y(p.media.ending.y_m), p.media.ending.kind, len * 0.85);
  // a scale bar, bottom left
  const bar = niceLength(w / 5 / s), barPx = bar * s;
  ctx.fillStyle = "rgba(255, 255, 255, 0.8)";
  ctx.fillRect(4, h - 18, barPx + 36, 14);
  ctx.fillStyle = "#1f2937";
  ctx.fillRect(8, h - 12, barPx, 3);
  ctx.font = "10px system-ui, sans-serif";
  ctx.textBaseline = "middle";
  ctx.fillText(`${bar} m`, barPx + 11, h - 11);
}

// A sprite-sheet view (the camera; the top-down view of a manifest without a track) at time tp.
function drawSprite(p, name, tp) {
  const view = p.media.views[name], img = p.images[name], canvas = p.canvases[name];
  const size = img && canvas ? fitCanvas(canvas) : null;
  if (!size) return;
  const dt = p.media.duration_s / view.n || p.media.frame_dt_s || 0.1;
  const k = Math.max(0, Math.min(view.n - 1, Math.floor(tp / dt)));
  const sx = (k % view.cols) * view.w, sy = Math.floor(k / view.cols) * view.h;
  const ctx = canvas.getContext("2d");
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.imageSmoothingEnabled = view.w >= canvas.width / 2;
  const s = Math.min(canvas.width / view.w, canvas.height / view.h);
  const w = view.w * s, h = view.h * s;
  ctx.fillStyle = "#f4f4f0";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.drawImage(img, sx, sy, view.w, view.h, (canvas.width - w) / 2, (canvas.height - h) / 2, w, h);
}

// Panel p at clock time t: its own time stops at its end (and, while the other drive replays alone, stays there).
function drawPanel(p, t) {
  const end = panelEnd(p);
  const tp = player.solo && player.solo !== p.side ? end : Math.min(t, end);
  const ended = hasMedia(p) && tp >= end && (t > 0 || end === 0 || Boolean(player.solo));
  p.t = tp;
  p.ended = ended;
  if (p.track) drawTrack(p, tp, ended);
  for (const name of Object.keys(p.media.views || {})) {
    if (!(name === "topdown" && p.track)) drawSprite(p, name, tp);
  }
  if (p.label && p.label.hidden === ended) p.label.hidden = !ended;
  if (p.box) p.box.classList.toggle("ended", ended);
}

function currentTime() {
  if (player.paused) return player.offset;
  return advance(player.offset, (performance.now() - player.start) / 1000);
}

let ffKey = "";
function showFastForward(on, t) {
  const el = $("#fast-forward");
  if (el.hidden === on) el.hidden = !on;
  player.ffShown = player.ffShown || on;
  if (!on) { ffKey = ""; return; }
  const { t1, still } = stretch(t);
  const left = Math.max(1, Math.ceil(t1 - t - 1e-6));
  const who = player.solo ? "the car stands still or crawls" : "both cars stand still or crawl";
  const key = `${left}|${still}|${who}`;
  if (key === ffKey) return;
  ffKey = key;
  el.replaceChildren();
  const b = document.createElement("b");
  b.textContent = `⏩ ${left} s ${still ? "standing still" : "crawling"}`;
  const small = document.createElement("small");
  small.textContent = ` ${player.fastForward}× faster while ${who}`;
  el.append(b, small);
}

function syncPauseButton() {
  const btn = $("#pause");
  const state = player.paused ? "paused" : "playing";
  if (btn && btn.dataset.state !== state) {
    btn.dataset.state = state;
    $(".label", btn).textContent = player.paused ? "Play" : "Pause";
  }
}

function draw(t) {
  if (t !== player.t || !player.drawn) player.drawn += 1;
  player.t = t;
  for (const p of player.panels) drawPanel(p, t);
  const total = duration();
  $("#clock").textContent = `${t.toFixed(1)} / ${total.toFixed(1)} s`;
  $("#scrub").value = String(Math.round((t / total) * 1000));
  syncPauseButton();
}

function tick() {
  const total = duration();
  let t = currentTime();
  if (t >= total) {
    if (!player.paused && !player.endedAt) player.endedAt = performance.now();
    t = total; player.paused = true; player.offset = total;
  }
  showFastForward(!player.paused && crawling(t), t);
  draw(t);
  player.raf = player.paused ? 0 : requestAnimationFrame(tick);
}

// Run the clock from simulated time `from`; a fresh play (not a resume) counts its frames and fast-forward anew.
function run(from, fresh) {
  player.offset = from;
  player.start = performance.now();
  player.paused = false;
  player.endedAt = 0;
  if (fresh) { player.ffShown = false; player.drawn = 0; }
  if (!player.raf) player.raf = requestAnimationFrame(tick);
  syncPauseButton();
}

function play(from = 0) { run(from, true); }

function stop() {
  if (player.raf) cancelAnimationFrame(player.raf);
  player.raf = 0;
}

function seek(frac) {
  player.paused = true;
  player.offset = Math.max(0, Math.min(1, frac)) * duration();
  stop();
  tick();
}

// Replay both drives from their start (the R key).
function replay() {
  player.solo = null;
  play(0);
}

// Replay drive `side` ("a" or "b") alone from its start; the other shows its final state meanwhile.
function replayOne(side) {
  const p = player.panels.find((q) => q.side === side);
  if (!p || !hasMedia(p)) return;
  player.solo = side;
  play(0);
}

function pause() {
  if (player.paused) return;
  player.offset = currentTime();
  player.paused = true;
  stop();
  tick();  // paint the paused state (button label, indicator off)
}

function togglePause() {
  if (!player.paused) { pause(); return; }
  const t = currentTime();
  if (t >= duration()) play(0); else run(t, false);
}

// The page's elements of drive `side`, and which views it has.
function bindPanel(side, traj) {
  const article = $(`#traj-${side}`);
  const media = traj.media;
  const views = media.views || {};
  const panel = {
    side, media, images: {}, canvases: {}, track: prepareTrack(media), t: 0, ended: false, pose: null,
    carPx: null, pxPerM: 0, pathColor: side === "a" ? "rgba(37, 99, 235, 0.55)" : "rgba(194, 65, 12, 0.55)",
    label: $(".end-label", article), box: $(".views", article),
  };
  for (const name of ["topdown", "camera"]) {
    const canvas = $(`canvas.${name}`, article);
    const shown = Boolean(views[name]) || (name === "topdown" && Boolean(panel.track));
    canvas.closest("figure").hidden = !shown;
    if (shown) panel.canvases[name] = canvas;
  }
  const kind = panel.track ? media.ending.kind || "" : "";
  if (panel.label) {
    panel.label.textContent = (END[kind] || END[""])[0](panelEnd(panel).toFixed(1));
    panel.label.dataset.kind = kind;
    panel.label.hidden = true;
  }
  $(".no-media", article).hidden = hasMedia(panel);
  const btn = $(`#replay-${side}`);
  if (btn) btn.disabled = !hasMedia(panel);
  return panel;
}

async function loadTown(info) {
  if (!info || !info.url) return null;
  if (player.town && player.town.info.url === info.url) return player.town;
  try {
    return { info, img: await decoded(info.url) };
  } catch (e) {
    console.warn(e.message);  // the page still draws the paths, on a plain ground
    return { info, img: null };
  }
}

// Show query q's two drives (q.trajectories: [A, B], each with .media) and start playing both from 0; resolves
// once both drives' frames (and the town's background) are loaded and the first frame is painted. `town` is the
// state's town (state.town), read from window.prefnav.state when not given.
async function show(q, town = (window.prefnav && window.prefnav.state || {}).town) {
  stop();
  const panels = [bindPanel("a", q.trajectories[0]), bindPanel("b", q.trajectories[1])];
  const anyTrack = panels.some((p) => p.track);
  // Both drives' frames must be loaded before the query is shown, so that they start in sync.
  const [townImg] = await Promise.all([
    anyTrack ? loadTown(town) : Promise.resolve(null),
    ...panels.flatMap((p) => Object.entries(p.media.views || {}).map(async ([name, v]) => {
      if (name === "topdown" && p.track) return;
      try { p.images[name] = await decoded(v.url); } catch (e) { console.warn(e.message); }
    })),
  ]);
  player.town = townImg || (anyTrack ? null : player.town);
  player.panels = panels;
  player.solo = null;
  player.view = computeView(panels, player.town && player.town.img ? player.town.info : null);
  player.t = 0;
  for (const p of panels) drawPanel(p, 0);
  play(0);
}

function clear() {
  player.panels = [];
  player.paused = true;
  player.solo = null;
  stop();
}

function setFastForward(factor) {
  player.fastForward = factor || 1;
}

// ------------------------------------------------------------------ controls
// Buttons give the focus back at once, so that a key press (Space, R, A, B) never lands on them.
function onClick(sel, f) {
  const el = $(sel);
  if (el) el.addEventListener("click", (e) => { f(); e.currentTarget.blur(); });
}
onClick("#replay", replay);
onClick("#replay-a", () => replayOne("a"));
onClick("#replay-b", () => replayOne("b"));
onClick("#pause", togglePause);
$("#speed").addEventListener("change", (e) => {
  const t = currentTime();
  player.speed = Number(e.target.value);
  if (!player.paused) run(t, false);
  e.target.blur();
});
$("#scrub").addEventListener("input", (e) => seek(Number(e.target.value) / 1000));
// Redraw a paused view when its canvas changes size (rotation, window resize); a playing one redraws anyway.
if (window.ResizeObserver) {
  const ro = new ResizeObserver(() => { if (player.paused && player.panels.length) draw(player.t); });
  for (const c of document.querySelectorAll("canvas.topdown, canvas.camera")) ro.observe(c);
}

window.prefnavPlayer = {
  player, show, clear, play, seek, replay, togglePause, setFastForward,
  replayOne, pause, currentTime,
};
})();

// drogue verify: click the drogue vents on sampled frames. Every click goes to the server at once and is
// journaled there; this page keeps no state of its own that matters.
"use strict";

const COLOURS = ["#4fc3f7", "#ef5350", "#66bb6a", "#ab47bc"];
const state = {
  session: null, index: 0, chute: 0, kind: "vent", view: "undistorted", hide: false,
  image: new Image(), frame: null, scale: 1, ox: 0, oy: 0, drag: null, mouse: null,
  client: Math.random().toString(36).slice(2, 10),
};
const canvas = document.getElementById("canvas");
const ctx = canvas.getContext("2d");
const loupe = document.getElementById("loupe");
const lctx = loupe.getContext("2d");

// image pixels <-> canvas pixels: pixel (u, v) (OpenCV: its centre at integer coordinates) is drawn centred at
// (ox + (u + 0.5) * scale, oy + (v + 0.5) * scale)
function toImage(x, y) { return [(x - state.ox) / state.scale - 0.5, (y - state.oy) / state.scale - 0.5]; }
function toCanvas(u, v) { return [state.ox + (u + 0.5) * state.scale, state.oy + (v + 0.5) * state.scale]; }
// for tests: where on the page an image pixel is, and the current transform
window.drogueView = () => ({ scale: state.scale, ox: state.ox, oy: state.oy, frame: currentFrame(), view: state.view });
window.imageToClient = (u, v) => {
  const [x, y] = toCanvas(u, v); const r = canvas.getBoundingClientRect(); return [r.left + x, r.top + y];
};

function message(text, kind = "info") {
  const m = document.getElementById("message");
  m.textContent = text; m.className = text ? kind : "";
}
function currentFrame() { return state.session ? state.session.frames[state.index] : null; }

async function api(path, body) {
  const response = await fetch(path, body === undefined ? {} :
    { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  const data = await response.json();
  if (!response.ok) throw new Error(data.error || response.statusText);
  return data;
}

function resize() {
  const stage = document.getElementById("stage");
  canvas.width = stage.clientWidth; canvas.height = stage.clientHeight;
  draw();
}
function fit() {
  if (!state.session) return;
  const w = state.session.width_px, h = state.session.height_px;
  state.scale = Math.min(canvas.width / w, canvas.height / h);
  state.ox = (canvas.width - w * state.scale) / 2; state.oy = (canvas.height - h * state.scale) / 2;
  draw();
}

function marker(u, v, colour, shape, label) {
  const [x, y] = toCanvas(u, v);
  ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = 1.5;
  ctx.beginPath();
  if (shape === "cross") { ctx.moveTo(x - 9, y); ctx.lineTo(x + 9, y); ctx.moveTo(x, y - 9); ctx.lineTo(x, y + 9); }
  else if (shape === "diamond") { ctx.moveTo(x, y - 7); ctx.lineTo(x + 7, y); ctx.lineTo(x, y + 7); ctx.lineTo(x - 7, y); ctx.closePath(); }
  else if (shape === "ring") { ctx.arc(x, y, 11, 0, 2 * Math.PI); }
  else { ctx.arc(x, y, 2.5, 0, 2 * Math.PI); ctx.fill(); }
  ctx.stroke();
  if (label) label_at(x + 12, y - 12, label, colour);
}

// a label on a dark box: readable over a white or an orange canopy alike
function label_at(x, y, text, colour) {
  ctx.font = "12px sans-serif";
  const w = ctx.measureText(text).width;
  if (x + w + 3 > canvas.width) x -= w + 24;  // kept inside the canvas: to the mark's left near the right edge
  y = Math.max(y, 14);
  ctx.fillStyle = "rgba(0, 0, 0, 0.75)"; ctx.fillRect(x - 3, y - 12, w + 6, 16);
  ctx.fillStyle = colour; ctx.fillText(text, x, y);
}

// the lens model (Brown/Bouguet, as OpenCV): an undistorted pixel -> the film pixel the real lens puts it on, so the
// loupe gives film pixels in either view, as the status panel does
function idealToFilm(u, v) {
  const c = state.session.camera;
  const x = (u - c.cx_px) / c.fx_px, y = (v - c.cy_px) / c.fy_px, r2 = x * x + y * y;
  const radial = 1 + c.k1 * r2 + c.k2 * r2 * r2 + c.k3 * r2 * r2 * r2;
  const xd = x * radial + 2 * c.p1 * x * y + c.p2 * (r2 + 2 * x * x);
  const yd = y * radial + c.p1 * (r2 + 2 * y * y) + 2 * c.p2 * x * y;
  return [c.cx_px + c.fx_px * xd, c.cy_px + c.fy_px * yd];
}
window.idealToFilm = idealToFilm;  // for tests: the page's lens model against drogue's

function draw() {
  ctx.fillStyle = "#111"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!state.session || !state.image.complete || !state.image.naturalWidth) return;
  ctx.imageSmoothingEnabled = state.scale < 2;
  ctx.drawImage(state.image, state.ox, state.oy, state.session.width_px * state.scale, state.session.height_px * state.scale);
  const f = state.frame;
  if (f && !state.hide) {
    const ideal = state.view === "undistorted";
    state.session.chutes.forEach((name, k) => {  // the user's own marks on an earlier frame, faint: which canopy is which
      const p = f.previous && f.previous[name];
      if (!p || (f.chutes[name] && f.chutes[name].vent)) return;
      const [x, y] = toCanvas(ideal ? p.u_ideal_px : p.u_px, ideal ? p.v_ideal_px : p.v_px);
      ctx.globalAlpha = 0.5;  // the ring faint, its label readable
      marker(ideal ? p.u_ideal_px : p.u_px, ideal ? p.v_ideal_px : p.v_px, COLOURS[k % COLOURS.length], "ring");
      ctx.globalAlpha = 1;
      label_at(x + 12, y - 12, `${name}, your mark on frame ${p.frame}`, COLOURS[k % COLOURS.length]);
    });
    state.session.chutes.forEach((name, k) => {
      const c = f.chutes[name]; const colour = COLOURS[k % COLOURS.length];
      if (c.vent) marker(ideal ? c.vent.u_ideal_px : c.vent.u_px, ideal ? c.vent.v_ideal_px : c.vent.v_px, colour, "cross", name);
      for (const p of c.rim) marker(ideal ? p.u_ideal_px : p.u_px, ideal ? p.v_ideal_px : p.v_px, colour, "dot");
      if (c.tracker && isFinite(c.tracker.u_px)) {
        marker(ideal ? c.tracker.u_ideal_px : c.tracker.u_px, ideal ? c.tracker.v_ideal_px : c.tracker.v_px, "#ffd54f", "diamond",
               c.difference_px !== undefined ? `tracker ${c.difference_px.toFixed(2)} px` : "tracker");
      }
    });
  }
  drawLoupe();
}

function drawLoupe() {
  lctx.fillStyle = "#000"; lctx.fillRect(0, 0, loupe.width, loupe.height);
  if (!state.mouse || !state.image.naturalWidth) return;
  const [u, v] = toImage(state.mouse[0], state.mouse[1]);
  const w = state.session.width_px, h = state.session.height_px;
  if (u < -0.5 || v < -0.5 || u > w - 0.5 || v > h - 0.5) {  // outside the image: no coordinates
    lctx.fillStyle = "#888"; lctx.font = "11px monospace"; lctx.fillText("outside the image", 4, loupe.height - 6);
    return;
  }
  const zoom = 6, half = loupe.width / zoom / 2;
  lctx.imageSmoothingEnabled = false;
  lctx.drawImage(state.image, u + 0.5 - half, v + 0.5 - half, 2 * half, 2 * half, 0, 0, loupe.width, loupe.height);
  lctx.strokeStyle = "#ffd54f"; lctx.beginPath();
  lctx.moveTo(loupe.width / 2, 0); lctx.lineTo(loupe.width / 2, loupe.height);
  lctx.moveTo(0, loupe.height / 2); lctx.lineTo(loupe.width, loupe.height / 2); lctx.stroke();
  const [fu, fv] = state.view === "undistorted" ? idealToFilm(u, v) : [u, v];
  const text = `${fu.toFixed(2)}, ${fv.toFixed(2)} film px`;
  lctx.fillStyle = "rgba(0, 0, 0, 0.7)"; lctx.fillRect(0, loupe.height - 20, loupe.width, 20);
  lctx.fillStyle = "#ffd54f"; lctx.font = "11px monospace"; lctx.fillText(text, 4, loupe.height - 6);
  loupe.dataset.filmPx = `${fu},${fv}`;  // for tests
}

function showStatus() {
  const f = state.frame; const s = state.session;
  document.getElementById("frame-label").textContent =
    `frame ${currentFrame()} (${state.index + 1} of ${s.frames.length})${f && f.done ? " \u2713" : ""}`;
  const lines = s.chutes.map((name, k) => {
    const c = f ? f.chutes[name] : null;
    let text = c && c.not_visible ? "not visible" : c && c.vent ? `vent ${c.vent.u_px.toFixed(2)}, ${c.vent.v_px.toFixed(2)} (film px)` : "not marked";
    if (c && c.rim.length) text += `, ${c.rim.length} rim points`;
    if (c && c.difference_px !== undefined) text += `; tracker ${c.difference_px.toFixed(2)} px away`;
    return `<div class="chute" style="color:${COLOURS[k % COLOURS.length]}">${name}: ${text}</div>`;
  });
  document.getElementById("status").innerHTML = lines.join("");
}

async function loadFrame() {
  const frame = currentFrame();
  state.frame = await api(`/api/frame/${frame}`);
  await new Promise((resolve) => {
    state.image.onload = resolve; state.image.onerror = resolve;
    state.image.src = `/frames/${frame}.jpg?view=${state.view}`;
  });
  // the chute selector on the first chute this frame still lacks (a click never lands on an unnoticed chute)
  const first = state.session.chutes.findIndex((name) => !state.frame.chutes[name].vent && !state.frame.chutes[name].not_visible);
  selectChute(first >= 0 ? first : 0);
  showStatus(); draw();
}

async function send(event) {
  try {
    const answer = await api("/api/click", Object.assign({ frame: currentFrame(), client: state.client }, event));
    state.frame = answer.frame; message("");
    if (event.kind === "vent" || event.kind === "not_visible") {
      const next = state.session.chutes.findIndex((name) => !state.frame.chutes[name].vent && !state.frame.chutes[name].not_visible);
      if (next >= 0) selectChute(next);
    }
    if (state.session.mode === "start" && state.frame.done) message("Both vents marked: the --init is printed where drogue verify runs.");
    showStatus(); draw();
  } catch (error) { message(error.message, "error"); }
}

function selectChute(k) { state.chute = k; document.getElementById("chute").value = String(k); }
function chuteName() { return state.session.chutes[state.chute]; }

function place(x, y) {
  const [u, v] = toImage(x, y);
  send({ chute: chuteName(), kind: state.kind, u_px: u, v_px: v, view: state.view });
}

function nudge(du, dv) {
  const c = state.frame && state.frame.chutes[chuteName()];
  if (!c || !c.vent) { message(`no vent of ${chuteName()} to nudge on this frame`, "error"); return; }
  const ideal = state.view === "undistorted";
  send({ chute: chuteName(), kind: "vent", view: state.view,
         u_px: (ideal ? c.vent.u_ideal_px : c.vent.u_px) + du, v_px: (ideal ? c.vent.v_ideal_px : c.vent.v_px) + dv });
}

function go(step) {
  const n = state.session.frames.length;
  state.index = Math.min(n - 1, Math.max(0, state.index + step));
  loadFrame();
}

// the pointer on the canvas, exactly: client coordinates less the canvas's (fractional) position; offsetX/Y are
// whole pixels in some browsers, a fifth of an image pixel off at a close zoom
function at(e) { const r = canvas.getBoundingClientRect(); return [e.clientX - r.left, e.clientY - r.top]; }
canvas.addEventListener("contextmenu", (e) => e.preventDefault());
canvas.addEventListener("mousedown", (e) => {
  const [x, y] = at(e);
  state.drag = { x, y, ox: state.ox, oy: state.oy, pan: e.button === 2 || e.button === 1 || e.shiftKey, moved: false };
});
canvas.addEventListener("mousemove", (e) => {
  const [x, y] = at(e);
  state.mouse = [x, y];
  const d = state.drag;
  if (d && d.pan) { state.ox = d.ox + x - d.x; state.oy = d.oy + y - d.y; d.moved = true; draw(); }
  else drawLoupe();
});
canvas.addEventListener("mouseup", (e) => {
  const d = state.drag; state.drag = null;
  if (d && !d.pan && e.button === 0) { const [x, y] = at(e); place(x, y); }
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const [x, y] = at(e);
  const factor = Math.exp(-e.deltaY * 0.0015);
  const [u, v] = toImage(x, y);
  state.scale = Math.min(40, Math.max(0.05, state.scale * factor));
  state.ox = x - (u + 0.5) * state.scale; state.oy = y - (v + 0.5) * state.scale;
  draw();
}, { passive: false });

document.getElementById("prev").onclick = () => go(-1);
document.getElementById("next").onclick = () => go(1);
document.getElementById("chute").onchange = (e) => selectChute(Number(e.target.value));
document.getElementById("kind").onchange = (e) => { state.kind = e.target.value; };
document.getElementById("not-visible").onclick = () => send({ chute: chuteName(), kind: "not_visible" });
document.getElementById("undo").onclick = () => send({ kind: "undo" });
document.getElementById("view").onclick = toggleView;
document.getElementById("hide").onclick = toggleHide;
document.getElementById("finish").onclick = async () => {
  try {
    let r = await api("/api/finish", {});
    if (r.question) {  // frames still unmarked: asked first
      if (!window.confirm(r.question)) { message(`Not written: ${r.marked} of ${r.frames} frames marked.`); return; }
      r = await api("/api/finish", { confirm: true });
    }
    const eff = r.agreement.filter((a) => a.chute === "effective").map((a) => `${a.axis} bias ${a.bias_deg.toFixed(3)}, RMS ${a.rms_deg.toFixed(3)} deg`);
    message(`${r.marked} of ${r.frames} frames marked, written into ${r.run}: manual against tracker, effective drogue: ${eff.join("; ")}`);
  } catch (error) { message(error.message, "error"); }
};

function toggleView() {
  state.view = state.view === "undistorted" ? "raw" : "undistorted";
  document.getElementById("view").textContent = `view: ${state.view}`;
  loadFrame();
}
function toggleHide() {
  state.hide = !state.hide;
  document.getElementById("hide").textContent = state.hide ? "show marks" : "hide marks";
  draw();
}

document.addEventListener("keydown", (e) => {
  if (e.target.tagName === "SELECT") return;
  const k = e.key;
  if (k === "f" || k === "ArrowRight") go(1);
  else if (k === "b" || k === "ArrowLeft") go(-1);
  else if (k === "Tab") { e.preventDefault(); selectChute((state.chute + 1) % state.session.chutes.length); }
  else if (/^[1-9]$/.test(k) && Number(k) <= state.session.chutes.length) selectChute(Number(k) - 1);
  else if (k === "v" || k === "r") { state.kind = k === "v" ? "vent" : "rim"; document.getElementById("kind").value = state.kind; }
  else if (k === "i") nudge(0, -0.25);
  else if (k === "k") nudge(0, 0.25);
  else if (k === "j") nudge(-0.25, 0);
  else if (k === "l") nudge(0.25, 0);
  else if (k === "x") send({ chute: chuteName(), kind: "not_visible" });
  else if (k === "z") send({ kind: "undo" });
  else if (k === "h") toggleHide();
  else if (k === "d") toggleView();
  else if (k === "0") fit();
});
window.addEventListener("resize", resize);

(async function start() {
  try {
    state.session = await api("/api/session");
    document.getElementById("film").textContent = `${state.session.film} against ${state.session.run}`;
    const select = document.getElementById("chute");
    state.session.chutes.forEach((name, k) => { const o = document.createElement("option"); o.value = String(k); o.textContent = name; select.appendChild(o); });
    state.index = Math.max(0, state.session.frames.indexOf(state.session.resume_frame));
    resize(); fit();
    await loadFrame(); fit();
    document.body.dataset.ready = "1";
  } catch (error) { message(error.message, "error"); }
})();

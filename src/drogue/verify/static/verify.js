// drogue verify: click the drogue vents on sampled frames. Every click goes to the server at once and is
// journaled there; this page keeps no state of its own that matters. With --fix (mode "fix"): any frame with the
// tracker's points and status, a vent dragged to where it is saved as a mark, the run re-tracked from the marks.
"use strict";

const COLOURS = ["#4fc3f7", "#ef5350", "#66bb6a", "#ab47bc"];
const STATUS_COLOURS = { 0: "#66ff66", 1: "#ffcc00", 2: "#ff4444", 3: "#4fc3f7", 4: "#ff55ff" };
const GRAB_PX = 14;  // a press this close to a chute's point drags that chute's vent (fix mode)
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
function fixing() { return state.session && state.session.mode === "fix"; }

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
      if (c.vent) marker(ideal ? c.vent.u_ideal_px : c.vent.u_px, ideal ? c.vent.v_ideal_px : c.vent.v_px, colour, "cross", fixing() ? `${name} mark` : name);
      for (const p of c.rim) marker(ideal ? p.u_ideal_px : p.u_px, ideal ? p.v_ideal_px : p.v_px, colour, "dot");
      if (c.tracker && Number.isFinite(c.tracker.u_px) && fixing()) {  // correction: the tracker's point in its status's colour
        const t = c.tracker, sigma = Number.isFinite(t.sigma_px) ? `, \u03c3 ${t.sigma_px.toFixed(2)} px` : "";
        marker(ideal ? t.u_ideal_px : t.u_px, ideal ? t.v_ideal_px : t.v_px, STATUS_COLOURS[t.status] || "#ffd54f", c.vent ? "diamond" : "ring",
               c.vent ? "" : `${name} ${t.status_name}${sigma}`);
      } else if (c.tracker && Number.isFinite(c.tracker.u_px)) {
        marker(ideal ? c.tracker.u_ideal_px : c.tracker.u_px, ideal ? c.tracker.v_ideal_px : c.tracker.v_px, "#ffd54f", "diamond",
               c.difference_px !== undefined ? `tracker ${c.difference_px.toFixed(2)} px` : "tracker");
      }
    });
    if (state.drag && state.drag.chute !== undefined && state.drag.moved) marker(state.drag.at[0], state.drag.at[1], "#ffffff", "cross");
  }
  drawLoupe();
}

// The loupe sits in the corner of the frame opposite the cursor's quadrant, never over what is being looked at
// (the user's own mark and its label near a corner among it)
function placeLoupe() {
  const right = !state.mouse || state.mouse[0] < canvas.clientWidth / 2;
  const top = !state.mouse || state.mouse[1] >= canvas.clientHeight / 2;
  loupe.style.left = right ? "auto" : "8px"; loupe.style.right = right ? "8px" : "auto";
  loupe.style.top = top ? "8px" : "auto"; loupe.style.bottom = top ? "auto" : "8px";
  loupe.dataset.corner = `${top ? "top" : "bottom"}-${right ? "right" : "left"}`;  // for tests
}

function drawLoupe() {
  placeLoupe();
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
  if (fixing()) { showFixStatus(); return; }
  document.getElementById("frame-label").textContent =
    `frame ${currentFrame()} (${state.index + 1} of ${s.frames.length})${f && f.done ? " \u2713" : ""}`;
  const lines = s.chutes.map((name, k) => {
    const c = f ? f.chutes[name] : null;
    let text = c && c.not_visible ? "not visible" : c && c.vent ? `vent ${c.vent.u_px.toFixed(2)}, ${c.vent.v_px.toFixed(2)} (film px)` : "not marked";
    if (c && c.rim.length) text += `, ${c.rim.length} rim points`;
    if (c && c.difference_px !== undefined) text += `; tracker ${c.difference_px.toFixed(2)} px away`;
    return chuteLine(name, k, text);
  });
  document.getElementById("status").replaceChildren(...lines);
}

// One chute's line in the status panel, in its colour (built as elements: the page's CSP admits no inline style)
function chuteLine(name, k, text) {
  const div = document.createElement("div");
  div.className = "chute"; div.style.color = COLOURS[k % COLOURS.length]; div.textContent = `${name}: ${text}`;
  return div;
}

function showFixStatus() {
  const f = state.frame; const s = state.session;
  document.getElementById("frame-label").textContent = `frame ${currentFrame()} of ${s.frames.length - 1}`;
  document.getElementById("status").replaceChildren(...s.chutes.map((name, k) => {
    const c = f ? f.chutes[name] : null; if (!c) return "";
    const t = c.tracker;
    let text = `tracker: ${t.status_name}` + (Number.isFinite(t.u_px) && t.status !== 1 && t.status !== 2 ? ` at ${t.u_px.toFixed(2)}, ${t.v_px.toFixed(2)}` : "")
      + (Number.isFinite(t.sigma_px) ? ` (\u03c3 ${t.sigma_px.toFixed(2)} px)` : "");
    if (c.vent) text += `; your mark ${c.vent.u_px.toFixed(2)}, ${c.vent.v_px.toFixed(2)}` + (c.difference_px !== undefined ? `, ${c.difference_px.toFixed(2)} px from the tracker` : "");
    return chuteLine(name, k, text);
  }));
  document.querySelectorAll("#stretches li").forEach((li) => {
    li.classList.toggle("current", Number(li.dataset.first) <= currentFrame() && currentFrame() <= Number(li.dataset.last));
  });
}

function showStretches() {
  const list = document.getElementById("stretches");
  list.replaceChildren();
  for (const st of state.session.stretches) {
    const li = document.createElement("li");
    li.dataset.first = st.first; li.dataset.last = st.last;
    li.textContent = `${st.chute} ${st.kind}: frames ${st.first}\u2013${st.last} (${st.frames})`;
    li.onclick = () => jump(st.first);
    list.appendChild(li);
  }
  if (!state.session.stretches.length) {
    const li = document.createElement("li"); li.textContent = "none: every vent measured with confidence"; list.appendChild(li);
  }
  document.getElementById("marks-file").textContent = `marks saved in ${state.session.marks_file}` +
    (state.session.command ? `; from the command line: ${state.session.command}` : "");
}

function jump(frame) { state.index = Math.min(state.session.frames.length - 1, Math.max(0, frame)); loadFrame(); }
function nextStretch(step) {
  const f = currentFrame(), starts = [...new Set(state.session.stretches.map((st) => st.first))].sort((a, b) => a - b);
  const target = step > 0 ? starts.find((x) => x > f) : starts.reverse().find((x) => x < f);
  if (target === undefined) message(step > 0 ? "no stretch after this frame" : "no stretch before this frame"); else jump(target);
}

async function retrack() {
  message("re-tracking from the marks\u2026");
  try {
    const r = await api("/api/retrack", {});
    const far = r.reports.filter((x) => x.far).map((x) => `${x.mark.chute} frame ${x.mark.frame}` +
      (x.distance_px === null ? " (the tracker had lost it)" : ` (${x.distance_px.toFixed(1)} px off)`));
    state.session.stretches = r.stretches; showStretches();
    message(`${r.note}` + (far.length ? `; far from the tracker: ${far.join(", ")}` : ""));
    await loadFrame();
  } catch (error) { message(error.message, "error"); }
}
window.drogueRetrack = retrack;

async function loadFrame() {
  const frame = currentFrame();
  state.frame = await api(`/api/frame/${frame}`);
  await new Promise((resolve) => {
    state.image.onload = resolve; state.image.onerror = resolve;
    state.image.src = `/frames/${frame}.jpg?view=${state.view}`;
  });
  // the chute selector on the first chute this frame still lacks (a click never lands on an unnoticed chute)
  if (fixing()) { showStatus(); draw(); return; }
  const first = state.session.chutes.findIndex((name) => !state.frame.chutes[name].vent && !state.frame.chutes[name].not_visible);
  selectChute(first >= 0 ? first : 0);
  showStatus(); draw();
}

async function send(event) {
  try {
    const answer = await api("/api/click", Object.assign({ frame: currentFrame(), client: state.client }, event));
    state.frame = answer.frame; message(fixing() ? `saved: ${answer.event.marks} marks` : "");
    if (!fixing() && (event.kind === "vent" || event.kind === "not_visible")) {
      const next = state.session.chutes.findIndex((name) => !state.frame.chutes[name].vent && !state.frame.chutes[name].not_visible);
      if (next >= 0) selectChute(next);
    }
    if (state.session.mode === "start" && state.frame.done) message("Both vents marked: the --init is printed where drogue verify runs.");
    showStatus(); draw();
  } catch (error) { message(error.message, "error"); }
}

function selectChute(k) { state.chute = k; document.getElementById("chute").value = String(k); }
function chuteName() { return state.session.chutes[state.chute]; }

function place(x, y, chute = chuteName()) {
  const [u, v] = toImage(x, y);
  send({ chute, kind: fixing() ? "vent" : state.kind, u_px: u, v_px: v, view: state.view });
}

// fix mode: the chute whose point (its mark, else the tracker's) is within GRAB_PX of the pointer
function grabbed(x, y) {
  if (!fixing() || !state.frame || state.hide) return undefined;
  const ideal = state.view === "undistorted";
  let best, bestD = GRAB_PX;
  state.session.chutes.forEach((name, k) => {
    const c = state.frame.chutes[name], p = c.vent || c.tracker;
    if (!p || !Number.isFinite(p.u_px)) return;
    const [px, py] = toCanvas(ideal ? p.u_ideal_px : p.u_px, ideal ? p.v_ideal_px : p.v_px);
    const d = Math.hypot(px - x, py - y);
    if (d < bestD) { bestD = d; best = k; }
  });
  return best;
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
  const pan = e.button === 2 || e.button === 1 || e.shiftKey;
  state.drag = { x, y, ox: state.ox, oy: state.oy, pan, moved: false, chute: pan ? undefined : grabbed(x, y), at: [0, 0] };
  if (state.drag.chute !== undefined) selectChute(state.drag.chute);
});
canvas.addEventListener("mousemove", (e) => {
  const [x, y] = at(e);
  state.mouse = [x, y];
  const d = state.drag;
  if (d && d.pan) { state.ox = d.ox + x - d.x; state.oy = d.oy + y - d.y; d.moved = true; draw(); }
  else if (d && d.chute !== undefined) { d.moved = true; d.at = toImage(x, y); draw(); }
  else drawLoupe();
});
canvas.addEventListener("mouseup", (e) => {
  const d = state.drag; state.drag = null;
  if (d && !d.pan && e.button === 0) { const [x, y] = at(e); place(x, y, d.chute !== undefined ? state.session.chutes[d.chute] : chuteName()); }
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
document.getElementById("undo").onclick = () => send(fixing() ? { kind: "undo", chute: chuteName() } : { kind: "undo" });
document.getElementById("retrack").onclick = retrack;
document.getElementById("goto").onchange = (e) => { if (e.target.value !== "") jump(Number(e.target.value)); e.target.blur(); };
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
  if (e.target.tagName === "SELECT" || e.target.tagName === "INPUT") return;
  const k = e.key;
  if (k === "f" || k === "ArrowRight") go(1);
  else if (k === "b" || k === "ArrowLeft") go(-1);
  else if (fixing() && (k === "F" || k === "B")) go(k === "F" ? 10 : -10);
  else if (fixing() && (k === "n" || k === "p")) nextStretch(k === "n" ? 1 : -1);
  else if (fixing() && k === "g") { e.preventDefault(); document.getElementById("goto").focus(); }
  else if (k === "Tab") { e.preventDefault(); selectChute((state.chute + 1) % state.session.chutes.length); }
  else if (/^[1-9]$/.test(k) && Number(k) <= state.session.chutes.length) selectChute(Number(k) - 1);
  else if (k === "v" || k === "r") { state.kind = k === "v" ? "vent" : "rim"; document.getElementById("kind").value = state.kind; }
  else if (k === "i") nudge(0, -0.25);
  else if (k === "k") nudge(0, 0.25);
  else if (k === "j") nudge(-0.25, 0);
  else if (k === "l") nudge(0.25, 0);
  else if (k === "x") send({ chute: chuteName(), kind: "not_visible" });
  else if (k === "z") send(fixing() ? { kind: "undo", chute: chuteName() } : { kind: "undo" });
  else if (k === "h") toggleHide();
  else if (k === "d") toggleView();
  else if (k === "0") fit();
});
window.addEventListener("resize", resize);

(async function start() {
  try {
    state.session = await api("/api/session");
    document.getElementById("film").textContent = `${state.session.film} against ${state.session.run}`;
    if (fixing()) {
      document.body.classList.add("fix");
      document.getElementById("film").textContent = `correcting ${state.session.run} (${state.session.film})`;
      showStretches();
    }
    const select = document.getElementById("chute");
    state.session.chutes.forEach((name, k) => { const o = document.createElement("option"); o.value = String(k); o.textContent = name; select.appendChild(o); });
    state.index = Math.max(0, state.session.frames.indexOf(state.session.resume_frame));
    resize(); fit();
    await loadFrame(); fit();
    document.body.dataset.ready = "1";
  } catch (error) { message(error.message, "error"); }
})();

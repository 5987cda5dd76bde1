// robochlam dashboard: plain JavaScript and canvas, no library. Data arrive on one WebSocket
// (/ws): JSON updates every 100 ms and binary camera frames (u32 LE header length, JSON header,
// JPEG). Controls are sent back on the same socket.
"use strict";

const COLORS = { measured: "#1aa34a", predicted: "#f08c0d", linear: "#3b6fd8",
                 nonlinear: "#9333ea", grid: "#e5e7eb", axis: "#6b7280", ink: "#1d2330" };
// Measured thrust further behind the clock than this [s] is drawn on its own time axis.
const LAG_SHOWN_S = 1.0;
const view = {
  windowS: 20, behindS: null, measured: { t: [], f: [] }, predicted: { t: [], f: [] },
  latest: null, frame: null, frameSeq: 0, theory: {}, theoryPending: {}, controls: false,
  calls: 0, dirty: true,
};

function $(id) { return document.getElementById(id); }

function fmt(x, digits = 4) {
  return (x === null || x === undefined || !isFinite(x)) ? "--" : Number(x).toPrecision(digits);
}

// -- connection -----------------------------------------------------------------------------

function connect() {
  const token = new URLSearchParams(location.search).get("token");
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const url = `${scheme}://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
  const ws = new WebSocket(url);
  ws.binaryType = "arraybuffer";
  ws.onopen = () => { $("connection").textContent = "live"; $("connection").className = "badge on"; };
  ws.onclose = () => {
    $("connection").textContent = "disconnected"; $("connection").className = "badge off";
    setControls(false, "disconnected: reconnecting");
    setTimeout(connect, 1000);
  };
  ws.onmessage = (event) => {
    if (typeof event.data === "string") onJson(JSON.parse(event.data));
    else onFrame(event.data);
  };
  view.ws = ws;
}

function onJson(msg) {
  if (msg.type === "hello") setControls(msg.controls, msg.note);
  else if (msg.type === "update") onUpdate(msg);
  else if (msg.type === "reply") {
    $("control-status").textContent = `${msg.service || "command"}: ${msg.ok ? "ok" : "refused"}` +
      (msg.message ? ` (${msg.message})` : "");
    $("control-status").dataset.ok = msg.ok ? "1" : "0";
  }
}

function append(series, update) {
  for (let i = 0; i < update.t.length; i++) { series.t.push(update.t[i]); series.f.push(update.f[i]); }
}

function prune(series, tMin) {
  let k = 0;
  while (k < series.t.length && series.t[k] < tMin) k++;
  if (k) { series.t.splice(0, k); series.f.splice(0, k); }
}

function onUpdate(msg) {
  if (msg.reset) { view.measured = { t: [], f: [] }; view.predicted = { t: [], f: [] }; }
  view.windowS = msg.window_s || 20;
  view.behindS = msg.measured_behind_s === undefined ? null : msg.measured_behind_s;
  append(view.measured, msg.measured); append(view.predicted, msg.predicted);
  // Each series keeps its own last window: one that lags (a rig behind real time) is not lost.
  for (const s of [view.measured, view.predicted]) prune(s, last(s.t, -Infinity) - view.windowS);
  view.latest = msg;
  if (msg.prediction) wantTheory(msg.prediction.amplitude);
  for (const p of msg.points || []) wantTheory(p.amplitude);
  renderText(msg);
  view.dirty = true;
}

function last(a, dflt) { return a.length ? a[a.length - 1] : dflt; }

function onFrame(buffer) {
  const n = new DataView(buffer).getUint32(0, true);
  const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n)));
  const blob = new Blob([new Uint8Array(buffer, 4 + n)], { type: "image/jpeg" });
  createImageBitmap(blob).then((bitmap) => {
    if (view.frame) view.frame.close();
    view.frame = bitmap; view.frameSeq = head.seq; view.frameShapes = head.shapes || {};
    const info = $("frame-info");
    info.dataset.seq = String(head.seq);
    info.textContent = `frame ${head.seq}, t = ${head.stamp.toFixed(3)} s, ${bitmap.width}x${bitmap.height}`;
    view.dirty = true;
  }).catch(() => {});
}

function wantTheory(amplitude) {
  if (!isFinite(amplitude) || amplitude <= 0) return;
  const key = amplitude.toFixed(3);
  if (view.theory[key] || view.theoryPending[key]) return;
  view.theoryPending[key] = true;
  fetch(`/api/theory?amplitude=${key}`).then((r) => r.ok ? r.json() : Promise.reject(r.status))
    .then((data) => { view.theory[key] = data; view.dirty = true; })
    .catch(() => { setTimeout(() => { delete view.theoryPending[key]; }, 5000); });
}

// -- text panels ----------------------------------------------------------------------------

function renderText(msg) {
  const m = last(view.measured.f, null), p = last(view.predicted.f, null);
  const latest = $("thrust-latest");
  latest.dataset.measured = m === null ? "" : String(m);
  latest.dataset.predicted = p === null ? "" : String(p);
  latest.dataset.t = String(last(view.measured.t, ""));
  latest.textContent = `measured ${fmt(m === null ? null : m * 1e3)} mN · predicted ${fmt(p === null ? null : p * 1e3)} mN`;
  const lag = $("thrust-lag"), behind = view.behindS;
  lag.dataset.behind = behind === null ? "" : String(behind);
  lag.hidden = !(behind > LAG_SHOWN_S);
  lag.textContent = lag.hidden ? "" : `measured thrust ${behind.toFixed(1)} s behind real time: drawn on its own time axis`;
  const a = msg.actuation, act = $("actuation");
  if (a) {
    act.textContent = `${a.state} · a0 ${a.amplitude.toFixed(3)} rad · ω ${a.angular_frequency.toFixed(3)} rad/s · cycle ${a.cycle}`;
    act.dataset.amplitude = String(a.amplitude); act.dataset.omega = String(a.angular_frequency);
    act.dataset.state = a.state;
  }
  const r = msg.residuals, pred = msg.prediction;
  const rows = [];
  if (r) {
    rows.push(["instantaneous residual", `${fmt(r.residual_force * 1e3)} mN`]);
    rows.push(["period-mean measured", `${fmt(r.measured_mean_force * 1e3)} ± ${fmt(r.measured_mean_force_uncertainty * 1e3, 2)} mN`]);
    rows.push(["period-mean predicted", `${fmt(r.predicted_mean_force * 1e3)} mN`]);
    rows.push(["mean residual", `${fmt(r.residual_mean_force * 1e3)} mN (${fmt(r.relative_mean_residual * 100, 3)} %)`]);
    rows.push(["cycles / settled", `${r.cycles} / ${r.settled ? "yes" : "no"}`]);
    rows.push(["shape difference (mean)", r.shapes_valid ? `${fmt(r.shape_difference, 3)} (${fmt(r.mean_shape_difference, 3)})` : "no shapes yet"]);
  }
  if (pred) rows.push(["model", `${pred.method} · calL ${fmt(pred.dimensionless_length)} · calF ${fmt(pred.dimensionless_force)}`]);
  if (rows.length) {
    $("residuals").innerHTML = rows.map(([k, v]) => `<tr><td>${k}</td><td>${escapeHtml(v)}</td></tr>`).join("");
  }
  const diags = msg.diagnostics || [];
  if (diags.length) {
    $("diagnostics").innerHTML = diags.map((d) =>
      `<li><span class="lvl lvl-${d.level}">${d.level_name}</span> <b>${escapeHtml(d.name)}</b>: ${escapeHtml(d.message)}</li>`).join("");
  }
  const services = new Set(msg.services || []);
  for (const button of document.querySelectorAll("button[data-control]")) {
    const ok = view.controls && services.has(button.dataset.control);
    button.disabled = !ok;
    button.title = ok ? "" : (view.controls ? "service not in the graph" : "controls are off");
  }
}

function escapeHtml(s) {
  return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));
}

function setControls(enabled, note) {
  view.controls = !!enabled;
  $("controls-note").textContent = note || "";
  if (!enabled) for (const b of document.querySelectorAll("button[data-control]")) b.disabled = true;
}

function sendControl(name) {
  const args = {};
  if (name === "set_actuation") {
    args.amplitude = parseFloat($("amplitude").value);
    args.angular_frequency = parseFloat($("omega").value);
    args.start = true;
  } else if (name === "tare") {
    args.end_of_trial = $("tare-end").checked;
  }
  view.calls += 1;
  view.ws.send(JSON.stringify({ op: "call", id: view.calls, service: name, args }));
  $("control-status").textContent = `${name}: sent`;
}

// -- plots ----------------------------------------------------------------------------------

function setup(canvas) {
  // The drawing keeps the aspect of the canvas' initial width and height attributes.
  if (!canvas.dataset.aspect) canvas.dataset.aspect = String(canvas.height / canvas.width);
  const aspect = parseFloat(canvas.dataset.aspect);
  const ratio = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || canvas.width, h = w * aspect;
  const cw = Math.max(1, Math.round(w * ratio)), ch = Math.max(1, Math.round(h * ratio));
  if (canvas.width !== cw || canvas.height !== ch) { canvas.width = cw; canvas.height = ch; }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  return { ctx, w, h };
}

function niceTicks(lo, hi, n) {
  const span = hi - lo || 1, step0 = span / n;
  const mag = Math.pow(10, Math.floor(Math.log10(step0)));
  const step = [1, 2, 5, 10].map((k) => k * mag).find((s) => s >= step0) || mag * 10;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12; v += step) out.push(v);
  return out;
}

function axes(ctx, box, xr, yr, xlabel, ylabel, xfmt, yfmt) {
  ctx.strokeStyle = COLORS.grid; ctx.fillStyle = COLORS.axis; ctx.lineWidth = 1;
  ctx.font = "11px system-ui, sans-serif";
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const x of niceTicks(xr[0], xr[1], 6)) {
    const px = box.x + (x - xr[0]) / (xr[1] - xr[0]) * box.w;
    ctx.beginPath(); ctx.moveTo(px, box.y); ctx.lineTo(px, box.y + box.h); ctx.stroke();
    ctx.fillText(xfmt(x), px, box.y + box.h + 3);
  }
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (const y of niceTicks(yr[0], yr[1], 5)) {
    const py = box.y + box.h - (y - yr[0]) / (yr[1] - yr[0]) * box.h;
    ctx.beginPath(); ctx.moveTo(box.x, py); ctx.lineTo(box.x + box.w, py); ctx.stroke();
    ctx.fillText(yfmt(y), box.x - 4, py);
  }
  ctx.strokeStyle = COLORS.axis; ctx.strokeRect(box.x, box.y, box.w, box.h);
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(xlabel, box.x + box.w / 2, box.y + box.h + 30);
  ctx.save(); ctx.translate(12, box.y + box.h / 2); ctx.rotate(-Math.PI / 2);
  ctx.textBaseline = "top"; ctx.fillText(ylabel, 0, 0); ctx.restore();
}

function line(ctx, box, xr, yr, xs, ys, color, width, gap) {
  // gap: a step in x larger than this starts a new stroke (missing samples are not bridged).
  ctx.strokeStyle = color; ctx.lineWidth = width || 1.5; ctx.beginPath();
  for (let i = 0; i < xs.length; i++) {
    const px = box.x + (xs[i] - xr[0]) / (xr[1] - xr[0]) * box.w;
    const py = box.y + box.h - (ys[i] - yr[0]) / (yr[1] - yr[0]) * box.h;
    if (i === 0 || (gap && xs[i] - xs[i - 1] > gap)) ctx.moveTo(px, py); else ctx.lineTo(px, py);
  }
  ctx.stroke();
}

function drawThrust() {
  const { ctx, w, h } = setup($("thrust"));
  ctx.clearRect(0, 0, w, h);
  const box = { x: 62, y: 8, w: w - 74, h: h - 48 };
  const lagging = view.behindS > LAG_SHOWN_S && view.measured.t.length > 0;
  const tEnd = lagging ? last(view.measured.t, 0)
    : Math.max(last(view.measured.t, 0), last(view.predicted.t, 0));
  const xr = [tEnd - view.windowS, tEnd];
  let lo = Infinity, hi = -Infinity;
  for (const s of [view.measured, view.predicted]) for (const f of s.f) { lo = Math.min(lo, f); hi = Math.max(hi, f); }
  if (!isFinite(lo)) { lo = -1e-3; hi = 1e-3; }
  const pad = 0.08 * (hi - lo || 1e-3);
  const yr = [(lo - pad) * 1e3, (hi + pad) * 1e3];
  axes(ctx, box, xr, yr, `time [s] (header stamps, 0 = newest ${lagging ? "measured " : ""}sample)`, "thrust [mN]",
    (x) => (x - tEnd).toFixed(0), (y) => y.toPrecision(3));
  ctx.save(); ctx.beginPath(); ctx.rect(box.x, box.y, box.w, box.h); ctx.clip();
  line(ctx, box, xr, yr, view.measured.t, view.measured.f.map((f) => f * 1e3), COLORS.measured, 1.2, 0.5);
  line(ctx, box, xr, yr, view.predicted.t, view.predicted.f.map((f) => f * 1e3), COLORS.predicted, 2, 0.5);
  ctx.restore();
}

function drawCamera() {
  const { ctx, w, h } = setup($("camera"));
  ctx.clearRect(0, 0, w, h);
  if (!view.frame) {
    ctx.fillStyle = COLORS.axis; ctx.font = "13px system-ui"; ctx.textAlign = "center";
    ctx.fillText("waiting for camera/image_raw", w / 2, h / 2); return;
  }
  const s = Math.min(w / view.frame.width, h / view.frame.height);
  const ox = (w - view.frame.width * s) / 2, oy = (h - view.frame.height * s) / 2;
  ctx.drawImage(view.frame, ox, oy, view.frame.width * s, view.frame.height * s);
  // The centrelines of the frame's own time (the latest ones may be a few frames newer).
  const shapes = view.frameShapes || {};
  for (const [which, color] of [["predicted", COLORS.predicted], ["measured", COLORS.measured]]) {
    const shape = shapes[which];
    if (!shape || !shape.pixels || shape.pixels.length < 2) continue;
    ctx.strokeStyle = color; ctx.lineWidth = which === "measured" ? 2 : 2.5;
    ctx.setLineDash(which === "predicted" ? [6, 4] : []);
    ctx.beginPath();
    shape.pixels.forEach(([u, v], i) => { const x = ox + u * s, y = oy + v * s; if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke(); ctx.setLineDash([]);
  }
}

function drawFig2() {
  const { ctx, w, h } = setup($("fig2"));
  ctx.clearRect(0, 0, w, h);
  const box = { x: 62, y: 8, w: w - 74, h: h - 48 };
  const points = (view.latest && view.latest.points) || [];
  const curves = [];
  for (const data of Object.values(view.theory)) {
    for (const [name, c] of Object.entries(data.curves)) curves.push([name, c]);
  }
  let xr = [1.0, 4.0], ymax = 0.3;
  for (const [, c] of curves) for (const f of c.dimensionless_force) ymax = Math.max(ymax, f * 1.1);
  for (const p of points) {
    xr = [Math.min(xr[0], p.dimensionless_length - 0.2), Math.max(xr[1], p.dimensionless_length + 0.2)];
    ymax = Math.max(ymax, (p.measured + p.uncertainty) * 1.1);
  }
  const yr = [0, ymax];
  axes(ctx, box, xr, yr, "calL = L (ω ξ⊥ / A)^1/4", "calF", (x) => x.toFixed(1), (y) => y.toFixed(2));
  ctx.save(); ctx.beginPath(); ctx.rect(box.x, box.y, box.w, box.h); ctx.clip();
  const seen = new Set();
  for (const [name, c] of curves) {
    if (seen.has(name)) continue; seen.add(name);
    line(ctx, box, xr, yr, c.dimensionless_length, c.dimensionless_force,
      name === "linear" ? COLORS.linear : COLORS.nonlinear, 1.6);
  }
  const px = (x) => box.x + (x - xr[0]) / (xr[1] - xr[0]) * box.w;
  const py = (y) => box.y + box.h - (y - yr[0]) / (yr[1] - yr[0]) * box.h;
  const current = view.latest && view.latest.prediction;
  for (const p of points) {
    const x = px(p.dimensionless_length), y = py(p.measured);
    ctx.strokeStyle = COLORS.measured; ctx.lineWidth = 1.2;
    ctx.beginPath(); ctx.moveTo(x, py(p.measured - p.uncertainty)); ctx.lineTo(x, py(p.measured + p.uncertainty)); ctx.stroke();
    const isCurrent = current && Math.abs(current.angular_frequency - p.angular_frequency) < 1e-3 &&
      Math.abs(current.amplitude - p.amplitude) < 1e-3;
    ctx.fillStyle = COLORS.measured; ctx.beginPath(); ctx.arc(x, y, isCurrent ? 6 : 4, 0, 2 * Math.PI); ctx.fill();
    if (isCurrent) { ctx.strokeStyle = COLORS.ink; ctx.stroke(); }
  }
  ctx.restore();
  ctx.fillStyle = COLORS.axis; ctx.font = "11px system-ui"; ctx.textAlign = "left";
  ctx.fillText(`${points.length} condition(s)`, box.x + 6, box.y + 14);
}

function frame() {
  if (view.dirty) {
    view.dirty = false;
    drawThrust(); drawCamera(); drawFig2();
  }
  requestAnimationFrame(frame);
}

for (const button of document.querySelectorAll("button[data-control]")) {
  button.addEventListener("click", () => sendControl(button.dataset.control));
}
window.addEventListener("resize", () => { view.dirty = true; });
setControls(false, "");
connect();
requestAnimationFrame(frame);

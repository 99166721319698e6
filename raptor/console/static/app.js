// Raptor console page: plain JavaScript, no build step, no external resources.
// The protocol is described in raptor/console/protocol.py.
"use strict";

const $ = (id) => document.getElementById(id);
const ROBOT_BODY_M = [0.39, 0.35];
const PING_PERIOD_MS = 1000;
const SILENCE_LOST_MS = 3000;

// Exposed for people debugging and for the browser test.
const raptor = window.raptor = {
  poses: 0, poseTimes: [], rate: 0, coveredFraction: null, lastPose: null,
  replies: [], errors: [], connected: false, zenoh: false, bed: null,
};

const view = {
  robot: localStorage.getItem("raptor.robot") || "",
  readOnly: false, robots: [], trail: [], plan: null, coverage: null, covImage: null,
  covCanvas: null, footprint: null, pose: null, online: null, onlineSince: null,
  obstacles: new Map(), givenUpM2: null, cell: null,
  zenohSince: Date.now(), wsSince: Date.now(), dirty: true, lastPoseAt: 0,
};
const planning = { front: [], selected: null, model: null, member: null, memberCov: null };

let ws = null, nextId = 1, lastHeard = 0, backoffMs = 500, reconnectTimer = null;
const pending = new Map();

function token() {
  const t = new URLSearchParams(location.search).get("token");
  if (t) sessionStorage.setItem("raptor.token", t);
  return t || sessionStorage.getItem("raptor.token");
}

function connect() {
  clearTimeout(reconnectTimer);
  const t = token();
  const url = `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws` +
    (t ? `?token=${encodeURIComponent(t)}` : "");
  ws = new WebSocket(url);
  ws.onopen = () => { backoffMs = 500; lastHeard = Date.now(); raptor.connected = true; };
  ws.onmessage = (ev) => {
    lastHeard = Date.now();
    let msg;
    try { msg = JSON.parse(ev.data); } catch (e) { return; }
    try { handle(msg); } catch (e) { console.error("message", msg.type, e); }
  };
  ws.onclose = () => {
    if (raptor.connected || view.wsSince === null) view.wsSince = Date.now();
    raptor.connected = false;
    ws = null;
    updateLinkState();
    reconnectTimer = setTimeout(connect, backoffMs);
    backoffMs = Math.min(backoffMs * 2, 5000);
  };
}

function send(msg) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return null;
  msg.id = nextId++;
  ws.send(JSON.stringify(msg));
  return msg.id;
}

setInterval(() => {
  if (ws && ws.readyState === WebSocket.OPEN) {
    if (Date.now() - lastHeard > SILENCE_LOST_MS) { ws.close(); return; }
    send({ type: "ping" });
  }
  const now = performance.now();
  raptor.poseTimes = raptor.poseTimes.filter((t) => now - t <= 5000);
  raptor.rate = raptor.poseTimes.length >= 2
    ? (raptor.poseTimes.length - 1) * 1000 / (raptor.poseTimes[raptor.poseTimes.length - 1] - raptor.poseTimes[0])
    : 0;
  $("rate").textContent = `${raptor.rate.toFixed(1)} pose/s`;
  updateLinkState();
}, PING_PERIOD_MS);

// ---- incoming messages ------------------------------------------------------------------------

function handle(msg) {
  switch (msg.type) {
    case "hello":
      view.readOnly = msg.read_only;
      document.body.classList.toggle("read-only", msg.read_only);
      $("mode").hidden = !msg.read_only;
      view.wsSince = null;
      if (view.robot) send({ type: "select", robot: view.robot });
      break;
    case "link":
      raptor.zenoh = msg.zenoh;
      view.zenohSince = Date.now() - 1000 * msg.changed_s;
      updateLinkState();
      break;
    case "robots": onRobots(msg.robots); break;
    case "snapshot": if (msg.robot === view.robot) onSnapshot(msg); break;
    case "pose": if (msg.robot === view.robot) onPose(msg); break;
    case "state": if (msg.robot === view.robot) showState(msg.state); break;
    case "health": if (msg.robot === view.robot) showHealth(msg.health); break;
    case "telemetry": if (msg.robot === view.robot) showTelemetry(msg.telemetry); break;
    case "obstacle": if (msg.robot === view.robot) onObstacle(msg); break;
    case "reply": onReply(msg); break;
    case "error": onError(msg); break;
    case "progress": onProgress(msg); break;
    case "plan-result": onPlanResult(msg); break;
    case "design-result": onDesign(msg); break;
  }
}

function onRobots(robots) {
  view.robots = robots;
  const sel = $("robot");
  const names = robots.map((r) => r.name);
  if (!view.robot || !names.includes(view.robot)) {
    const first = robots.find((r) => r.online) || robots[0];
    if (first && (!view.robot || !names.includes(view.robot))) selectRobot(first.name);
  }
  sel.replaceChildren(...(robots.length ? robots : [{ name: "", online: false }]).map((r) => {
    const o = document.createElement("option");
    o.value = r.name;
    o.textContent = r.name ? `${r.name} ${r.online ? "●" : "○ offline"}` : "(none seen)";
    o.selected = r.name === view.robot;
    return o;
  }));
  const me = robots.find((r) => r.name === view.robot);
  if (me) {
    if (me.online !== view.online) view.onlineSince = Date.now() - 1000 * me.changed_s;
    view.online = me.online;
  }
  updateLinkState();
}

function selectRobot(name) {
  view.robot = name;
  localStorage.setItem("raptor.robot", name);
  view.trail = []; view.coverage = null; view.plan = null; view.pose = null;
  view.dirty = true;
  send({ type: "select", robot: name });
}

$("robot").addEventListener("change", (ev) => selectRobot(ev.target.value));

function onSnapshot(s) {
  view.online = s.online;
  if (s.online_changed_s !== null) view.onlineSince = Date.now() - 1000 * s.online_changed_s;
  view.trail = s.trail.slice();
  view.plan = s.plan;
  setCoverage(s.coverage);
  $("coverage-note").textContent = s.coverage_note || "";
  const l = s.latest || {};
  if (l.pose) { view.pose = l.pose; showPose(l.pose); }
  if (l.state) showState(l.state);
  if (l.health) showHealth(l.health);
  if (l.telemetry) showTelemetry(l.telemetry);
  view.obstacles = new Map();
  mergeObstacles(s.obstacles);
  updateLinkState();
  view.dirty = true;
}

function mergeObstacles(list) {
  for (const o of list || []) if (typeof o.index === "number") view.obstacles.set(o.index, o);
  raptor.obstacles = view.obstacles.size;
  view.dirty = true;
}

function onObstacle(m) { mergeObstacles(m.obstacles); }   // the area given up: health.blocked

function onPose(m) {
  raptor.poses += 1;
  raptor.poseTimes.push(performance.now());
  raptor.lastPose = m.pose;
  view.pose = m.pose;
  view.lastPoseAt = Date.now();
  if (m.trail) view.trail.push(m.trail);
  if (m.cov && m.cov.length && view.coverage) paintRuns(m.cov);
  if (m.covered_fraction !== null && view.coverage) {
    view.coverage.fraction = m.covered_fraction;
    raptor.coveredFraction = m.covered_fraction;
  }
  showPose(m.pose);
  view.dirty = true;
}

// ---- link state -------------------------------------------------------------------------------

function clock(ms) { return new Date(ms).toLocaleTimeString(); }

function updateLinkState() {
  const wsUp = raptor.connected && view.wsSince === null;
  const lost = !wsUp || !raptor.zenoh;
  const offline = !lost && view.robot && view.online === false;
  document.body.classList.toggle("lost", lost);
  document.body.classList.toggle("offline", Boolean(offline));
  const link = $("link");
  link.className = "pill " + (lost ? "bad" : "ok");
  link.textContent = !wsUp ? "console link lost" : !raptor.zenoh ? "Zenoh link lost" : "link ok";
  let text = "";
  if (!wsUp) text = `link lost since ${clock(view.wsSince || Date.now())}: no connection to the console server, reconnecting…`;
  else if (!raptor.zenoh) text = `link lost since ${clock(view.zenohSince)}: the console has no Zenoh link to the robots (reconnecting)`;
  else if (offline) text = `robot ${view.robot} offline since ${clock(view.onlineSince || Date.now())}`;
  else if (!view.robot) text = "no robot seen yet";
  $("banner").textContent = text;
  if (!view.robot && !lost) document.body.classList.add("offline");
  const p = $("presence");
  p.textContent = !view.robot ? "no robot" : view.online ? `${view.robot} online` : `${view.robot} offline`;
  p.className = "pill " + (view.online ? "ok" : "bad");
  const stale = view.online && view.lastPoseAt && Date.now() - view.lastPoseAt > 2500;
  if (stale && !lost) { $("rate").className = "pill warn"; } else { $("rate").className = "pill"; }
}

// ---- panels -----------------------------------------------------------------------------------

const num = (v, d = 2, unit = "") =>
  typeof v === "number" && isFinite(v) ? `${v.toFixed(d)}${unit}` : "-";

function showPose(p) {
  $("pose-x").textContent = num(p.x_m, 3, " m");
  $("pose-y").textContent = num(p.y_m, 3, " m");
  $("pose-yaw").textContent = num(typeof p.yaw_rad === "number" ? p.yaw_rad * 180 / Math.PI : null, 1, "°");
  $("pose-v").textContent = `${num(p.v_m_s, 2, " m/s")}  ${num(p.omega_rad_s, 2, " rad/s")}`;
  $("pose-sigma").textContent = num(p.position_sigma_m, 3, " m");
  const h = $("pose-health");
  h.textContent = p.health || "-";
  h.className = p.health === "ok" ? "" : "bad";
}

function showState(s) {
  $("state").textContent = s.state || "-";
  $("reason").textContent = s.reason ? `(${s.reason})` : "";
  $("row").textContent = s.n_rows ? `${s.row === null ? "-" : s.row} / ${s.n_rows}` : "-";
  $("motion").textContent = s.n_motions ? `${s.motion_index} / ${s.n_motions}` : "-";
  $("rows-done").textContent = Array.isArray(s.rows_completed) ? String(s.rows_completed.length) : "-";
  $("cell").textContent = s.n_cells ? `${s.cell ?? "-"} / ${s.n_cells}` : "-";  // plans with cells only
  if (view.cell !== (s.cell ?? null)) { view.cell = s.cell ?? null; view.dirty = true; }
  $("plan-id").textContent = s.plan_id || "-";
  const st = s.state;
  for (const b of document.querySelectorAll("[data-verb]")) {
    const v = b.dataset.verb;
    b.disabled = !((v === "start" && (st === "idle" || st === "done")) ||
      (v === "pause" && ["aligning", "row", "turning", "transition"].includes(st)) ||
      (v === "resume" && st === "paused") ||
      (v === "stop" && st !== "idle"));
  }
}

function showHealth(h) {
  const est = h.estimator || {};
  $("ekf").textContent = `${est.health || "-"}  σ ${num(est.position_sigma_m, 3, " m")}`;
  $("ekf").className = est.health === "ok" ? "" : "bad";
  $("beacon-age").textContent = num(est.beacon_age_s, 2, " s");
  $("holds").textContent = (h.holds || []).join(", ") || "none";
  $("fault").textContent = h.fault || "none";
  view.devices = h.devices || {};
  view.estCounters = est.counters;
  const b = h.blocked;
  if (b) { mergeObstacles(b.obstacles); if (typeof b.given_up_m2 === "number") view.givenUpM2 = b.given_up_m2; }
  renderDevices();
}

function showTelemetry(t) {
  view.telemetry = t;
  const loop = t.loop || {};
  $("loop").textContent = `${num(loop.rate_hz, 1, " Hz")}  p50 ${num(loop.period_p50_s * 1e3, 1, " ms")}  overruns ${loop.overruns ?? "-"}`;
  $("jitter").textContent = `p50 ${num(loop.jitter_p50_s * 1e3, 2, " ms")}  p99 ${num(loop.jitter_p99_s * 1e3, 2, " ms")}`;
  const e = t.energy || {}, bat = e.battery || {};
  $("energy").textContent = t.energy
    ? `mission ${num(e.mission_j, 0, " J")}  motion ${num((e.motion || {}).energy_j, 0, " J")}  battery ${num(typeof bat.soc === "number" ? bat.soc * 100 : null, 0, " %")}`
    : "-";
  $("counters").textContent = JSON.stringify({ drivers: t.drivers, estimator: t.estimator, link: t.link }, null, 1);
  renderDevices();
}

function renderDevices() {
  const devices = view.devices || {};
  const t = view.telemetry || {};
  const rows = Object.entries(devices).map(([name, d]) => {
    const tr = document.createElement("tr");
    const drv = (t.drivers || {})[name] || {};
    const errors = Object.entries(drv).filter(([k, v]) => /err|timeout|crc|bad|drop/i.test(k) && v)
      .map(([k, v]) => `${k} ${v}`).join(", ") || "0";
    const down = d.last_error ? `DOWN: ${d.last_error}` : "DOWN";  // why it does not come up
    const cells = [name, d.connected ? "up" : down, num(d.last_ok_age_s, 2, " s"),
      num((t.battery_v || {})[name], 1, " V"), errors];
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = c;
      if (i === 1) td.className = d.connected ? "ok" : "bad";
      tr.append(td);
    });
    return tr;
  });
  $("devices").tBodies[0].replaceChildren(...rows);
}

// ---- commands ---------------------------------------------------------------------------------

function command(verb, args = {}) {
  const out = $("reply");
  if (!view.robot) { out.textContent = "no robot selected"; out.className = "reply control bad"; return; }
  const id = send({ type: "command", robot: view.robot, verb, args });
  if (id === null) { out.textContent = `${verb}: not sent — no link to the console`; out.className = "reply control bad"; return; }
  pending.set(id, verb);
  out.textContent = `${verb}: sent…`;
  out.className = "reply control";
}

for (const b of document.querySelectorAll("[data-verb]")) {
  b.addEventListener("click", () => command(b.dataset.verb));
}
$("estop").addEventListener("click", () => command("estop", { reason: "console e-stop" }));

function onReply(m) {
  raptor.replies.push(m);
  pending.delete(m.id);
  const out = m.verb === "plan" ? $("plan-status") : $("reply");
  const base = m.verb === "plan" ? "reply" : "reply control";
  if (m.ok) {
    const r = m.result || {};
    const extra = r.plan_id ? `  plan ${r.plan_id}` : "";
    out.textContent = `${m.robot} ${m.verb}: ok → ${r.state || "?"}${r.reason ? ` (${r.reason})` : ""}${extra}`;
    out.className = `${base} ok`;
    if (r.state) showState({ ...r, n_rows: null, n_motions: null, rows_completed: null });
    send({ type: "select", robot: view.robot });
  } else {
    out.textContent = `${m.robot} ${m.verb} refused: ${m.error.code}: ${m.error.reason}`;
    out.className = `${base} bad`;
  }
}

function onError(m) {
  raptor.errors.push(m);
  const planId = m.id !== null && m.id === planning.requestId;
  const out = planId ? $("plan-status") : $("reply");
  out.textContent = `error: ${m.error.code}: ${m.error.reason}`;
  out.className = planId ? "reply bad" : "reply control bad";
  if (planId) $("plan-progress").hidden = true;
}

// ---- planning ---------------------------------------------------------------------------------

$("plan-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  const n = (k) => Number(f.get(k));
  const request = {
    bed: { length_m: n("length_m"), width_m: n("width_m") }, model: f.get("model"),
    pop: Math.round(n("pop")), gens: Math.round(n("gens")), seed: Math.round(n("seed")),
  };
  planning.requestId = send({ type: "plan", request });
  $("plan-progress").hidden = false;
  $("plan-progress").value = 0;
  $("plan-status").textContent = planning.requestId === null ? "not sent — no link" : "planning…";
  $("plan-status").className = "reply";
});

function onProgress(m) {
  $("plan-progress").value = m.fraction;
  $("plan-status").textContent = `planning ${(100 * m.fraction).toFixed(0)} %`;
}

function onPlanResult(m) {
  $("plan-progress").hidden = true;
  planning.front = m.front;
  planning.model = m.model;
  const a = m.algorithm || {};
  $("plan-status").textContent = `plan: ${m.front.length} designs on the front (${m.model} model` +
    (a.name ? `, ${a.name} pop ${a.pop} × ${a.gens} gens` : "") + "); click one to see it";
  $("plan-status").className = "reply ok";
  onDesign(m);
}

function onDesign(m) {
  planning.selected = m.index;
  planning.member = m.plan;
  planning.memberCov = m.coverage;
  const o = m.plan.objectives || {}, d = m.plan.design || {};
  const z = m.plan.zigzag || {};
  $("design-info").textContent = `design ${m.index}: x ${num(d.x_m, 3)} m, y ${num(d.y_m, 3)} m, ` +
    `α ${num(d.alpha_rad, 3)}, β ${num(d.beta_rad, 3)} rad — path ${num(o.path_length_m, 2, " m")}, ` +
    `${z.n_rows ?? "?"} rows, model area missed ${num(o.area_missed_m2, 4, " m²")}, ` +
    (m.coverage ? `predicted true coverage ${num(100 * m.coverage.fraction, 2, " %")}`
      : "no camera in this plan: no predicted coverage");
  $("upload").disabled = false;
  drawFront();
  drawPlanCanvas();
}

$("upload").addEventListener("click", () => {
  if (planning.selected === null) return;
  const id = send({ type: "upload", robot: view.robot, index: planning.selected });
  $("plan-status").textContent = id === null ? "not sent — no link" : `uploading design ${planning.selected} to ${view.robot}…`;
});

function drawFront() {
  const svg = $("front");
  const ns = "http://www.w3.org/2000/svg";
  const W = 320, H = 220, pad = 34;
  const pts = planning.front.map((p) => [p.objectives.path_length_m, p.objectives.area_missed_m2]);
  svg.replaceChildren();
  if (!pts.length) return;
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const [x0, x1] = [Math.min(...xs), Math.max(...xs)], [y0, y1] = [Math.min(...ys), Math.max(...ys)];
  const sx = (x) => pad + (W - pad - 8) * (x1 > x0 ? (x - x0) / (x1 - x0) : 0.5);
  const sy = (y) => H - pad + (-(H - pad - 8)) * (y1 > y0 ? (y - y0) / (y1 - y0) : 0.5);
  const el = (tag, attrs, text) => {
    const e = document.createElementNS(ns, tag);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    svg.append(e);
    return e;
  };
  el("line", { x1: pad, y1: H - pad, x2: W - 4, y2: H - pad, stroke: "#999" });
  el("line", { x1: pad, y1: 4, x2: pad, y2: H - pad, stroke: "#999" });
  el("text", { x: W / 2, y: H - 6, "text-anchor": "middle" }, "path length [m]");
  el("text", { x: 4, y: 12 }, "area missed [m²]");
  el("text", { x: pad, y: H - pad + 12 }, x0.toFixed(1));
  el("text", { x: W - 30, y: H - pad + 12 }, x1.toFixed(1));
  el("text", { x: 2, y: H - pad }, y0.toFixed(3));
  el("text", { x: 2, y: 24 }, y1.toFixed(3));
  pts.forEach((p, i) => {
    const c = el("circle", { cx: sx(p[0]), cy: sy(p[1]), r: i === planning.selected ? 6 : 4,
      class: i === planning.selected ? "sel" : "", "data-index": i });
    c.addEventListener("click", () => {
      $("design-info").textContent = `loading design ${i}…`;
      send({ type: "design", index: i });
    });
  });
}

// ---- drawing ----------------------------------------------------------------------------------

function setCoverage(cov) {
  view.coverage = cov;
  view.covCanvas = null;
  if (!cov) { raptor.coveredFraction = null; return; }
  raptor.coveredFraction = cov.fraction;
  const c = document.createElement("canvas");
  c.width = cov.nx; c.height = cov.ny;
  const img = c.getContext("2d").createImageData(cov.nx, cov.ny);
  const bits = atob(cov.bits);
  for (let i = 0; i < cov.nx * cov.ny; i++) {
    const on = (bits.charCodeAt(i >> 3) >> (7 - (i & 7))) & 1;
    setCell(img.data, i, on);
  }
  view.covCanvas = c; view.covImage = img; view.covDirty = true;
}

function setCell(data, i, on) {
  const o = 4 * i;
  if (on) { data[o] = 143; data[o + 1] = 209; data[o + 2] = 158; }
  else { data[o] = 245; data[o + 1] = 194; data[o + 2] = 194; }
  data[o + 3] = 255;
}

function paintRuns(runs) {
  if (!view.covImage) return;
  for (let k = 0; k < runs.length; k += 2) {
    for (let i = runs[k]; i < runs[k] + runs[k + 1]; i++) setCell(view.covImage.data, i, true);
  }
  view.covDirty = true;
}

function bedOf() {
  const b = (view.plan && view.plan.bed) || (view.coverage && { length_m: view.coverage.length_m, width_m: view.coverage.width_m });
  if (b) return [b.length_m, b.width_m];
  let L = 4, B = 2;
  for (const [x, y] of view.trail) { L = Math.max(L, x + 0.3); B = Math.max(B, y + 0.3); }
  return [L, B];
}

function fitCanvas(canvas, L, B) {
  const w = canvas.clientWidth || 600;
  const h = Math.round(w * (B + 0.3) / (L + 0.3));
  canvas.style.aspectRatio = `${L + 0.3} / ${B + 0.3}`;
  const dpr = window.devicePixelRatio || 1;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
  }
  const s = canvas.width / (L + 0.3);
  return { s, ox: 0.15 * s, oy: canvas.height - 0.15 * s };
}

function drawPath(ctx, plan, style) {
  if (!plan || !plan.motions) return;
  ctx.save();
  ctx.strokeStyle = style; ctx.setLineDash([0.05, 0.04]); ctx.lineWidth = 0.012;
  ctx.beginPath();
  for (const m of plan.motions) {
    if (m.kind !== "straight") continue;
    ctx.moveTo(m.from_m[0], m.from_m[1]); ctx.lineTo(m.to_m[0], m.to_m[1]);
  }
  ctx.stroke();
  ctx.restore();
}

// A keep-out as the robot marks it (raptor/mission/obstacles.py): a square of size_m beyond the
// contact point, its near side's middle there, facing the body's centre (centred on a turn's).
function drawObstacles(ctx) {
  ctx.save();
  ctx.fillStyle = "rgba(197,48,48,0.35)"; ctx.strokeStyle = "#c53030"; ctx.lineWidth = 0.01;
  for (const o of view.obstacles.values()) {
    const h = o.size_m / 2, dx = o.x_m - o.pose[0], dy = o.y_m - o.pose[1];
    const d = Math.hypot(dx, dy), u = d > 1e-6 ? dx / d : 1, v = d > 1e-6 ? dy / d : 0;
    const cx = d > 1e-6 ? o.x_m + u * h : o.x_m, cy = d > 1e-6 ? o.y_m + v * h : o.y_m;
    ctx.beginPath();
    [[1, 1], [1, -1], [-1, -1], [-1, 1]].forEach(([a, b], i) => {
      const x = cx + a * u * h - b * v * h, y = cy + a * v * h + b * u * h;
      if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y);
    });
    ctx.closePath(); ctx.fill(); ctx.stroke();
  }
  ctx.restore();
}

const OUTSIDE_FILL = "#c9ccd1";
const FEATURE_STYLE = {   // fill, stroke (raptor.bed/1 feature kinds)
  void: ["#3d4450", "#1d232b"], hatch: ["#3d4450", "#d69e2e"],
  obstacle: ["rgba(139,90,43,0.85)", "#5c3a1a"], keepout: ["rgba(214,158,46,0.30)", "#b7791f"],
};

function ringsPath(ctx, rings) {
  ctx.beginPath();
  for (const ring of rings) {
    ring.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.closePath();
  }
}

// The bed of a bed plan (raptor/console/ceiling.py): outline with its holes, voids and hatches
// (openings), obstacles, keep-outs, rods (drawn at least 15 mm wide so that they show), the
// plan's cells (the one being driven solid) — and a count of each for the browser test.
function drawCeiling(ctx, c) {
  const count = { name: c.name, outline: c.outline[0].length, holes: c.outline.length - 1,
    rods: 0, openings: 0, obstacles: 0, keepouts: 0, cells: c.cells.length, currentCell: null };
  ctx.save();
  for (const hole of c.outline.slice(1)) {
    ringsPath(ctx, [hole]); ctx.fillStyle = OUTSIDE_FILL; ctx.fill();
  }
  for (const f of c.features) {
    if (f.kind === "rod") continue;
    const [fill, stroke] = FEATURE_STYLE[f.kind] || ["rgba(0,0,0,0.2)", "#000"];
    ringsPath(ctx, f.rings); ctx.fillStyle = fill; ctx.fill("evenodd");
    ctx.strokeStyle = stroke; ctx.lineWidth = 0.012; ctx.setLineDash(f.kind === "keepout" ? [0.04, 0.03] : []);
    ctx.stroke();
    if (f.kind === "obstacle") count.obstacles += 1;
    else if (f.kind === "keepout") count.keepouts += 1;
    else count.openings += 1;
  }
  ctx.setLineDash([]);
  ctx.fillStyle = "#111";
  for (const f of c.features) {
    if (f.kind !== "rod") continue;
    ctx.beginPath(); ctx.arc(f.at[0], f.at[1], Math.max(f.radius_m, 0.0075), 0, 2 * Math.PI); ctx.fill();
    count.rods += 1;
  }
  ringsPath(ctx, c.outline); ctx.strokeStyle = "#333"; ctx.lineWidth = 0.015; ctx.stroke();
  for (const cell of c.cells) {
    const here = cell.index === view.cell;
    if (here) count.currentCell = cell.index;
    ringsPath(ctx, [cell.ring]);
    if (here) { ctx.fillStyle = "rgba(128,90,213,0.10)"; ctx.fill(); }
    ctx.strokeStyle = "#805ad5"; ctx.lineWidth = here ? 0.02 : 0.01;
    ctx.setLineDash(here ? [] : [0.06, 0.04]); ctx.stroke();
    const [sx, sy] = cell.ring.reduce(([a, b], [x, y]) => [a + x, b + y], [0, 0]);
    ctx.save(); ctx.translate(sx / cell.ring.length, sy / cell.ring.length); ctx.scale(0.01, -0.01);
    ctx.fillStyle = "#553c9a"; ctx.font = "18px sans-serif"; ctx.textAlign = "center";
    ctx.fillText(String(cell.index), 0, 0); ctx.restore();
  }
  ctx.restore();
  $("ceiling-name").textContent = c.name || "-";
  raptor.bed = count;
}

function drawBed() {
  const canvas = $("bed");
  const [L, B] = bedOf();
  const { s, ox, oy } = fitCanvas(canvas, L, B);
  const ctx = canvas.getContext("2d");
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.setTransform(s, 0, 0, -s, ox, oy);
  const ceiling = view.plan && view.plan.ceiling;
  document.body.classList.toggle("ceiling", Boolean(ceiling));
  ctx.save();
  if (ceiling) {   // no panel outside the outline: grey, and the covered picture only inside
    ctx.fillStyle = OUTSIDE_FILL; ctx.fillRect(0, 0, L, B);
    ringsPath(ctx, ceiling.outline); ctx.clip("evenodd");
  }
  if (view.covCanvas) {
    if (view.covDirty) { view.covCanvas.getContext("2d").putImageData(view.covImage, 0, 0); view.covDirty = false; }
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(view.covCanvas, 0, 0, L, B);
  } else {
    ctx.fillStyle = "#eef0f3"; ctx.fillRect(0, 0, L, B);
  }
  ctx.restore();
  if (ceiling) drawCeiling(ctx, ceiling);
  else {
    ctx.strokeStyle = "#333"; ctx.lineWidth = 0.015; ctx.strokeRect(0, 0, L, B);
    raptor.bed = null;
  }
  drawPath(ctx, view.plan, "#7d8794");
  drawObstacles(ctx);
  if (view.trail.length > 1) {
    ctx.strokeStyle = "#2b6cb0"; ctx.lineWidth = 0.015; ctx.beginPath();
    ctx.moveTo(view.trail[0][0], view.trail[0][1]);
    for (const [x, y] of view.trail) ctx.lineTo(x, y);
    ctx.stroke();
  }
  const p = view.pose;
  if (p && typeof p.x_m === "number") {
    ctx.save();
    ctx.translate(p.x_m, p.y_m); ctx.rotate(p.yaw_rad);
    const fp = view.coverage && view.coverage.footprint_robot;
    if (fp) {
      ctx.fillStyle = "rgba(43,108,176,0.18)"; ctx.strokeStyle = "rgba(43,108,176,0.8)"; ctx.lineWidth = 0.008;
      ctx.beginPath(); fp.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
      ctx.closePath(); ctx.fill(); ctx.stroke();
    }
    const [bl, bw] = ROBOT_BODY_M;
    ctx.fillStyle = p.health === "ok" ? "rgba(29,35,43,0.85)" : "rgba(197,48,48,0.85)";
    ctx.fillRect(-bl / 2, -bw / 2, bl, bw);
    ctx.strokeStyle = "#fff"; ctx.lineWidth = 0.02;
    ctx.beginPath(); ctx.moveTo(0, 0); ctx.lineTo(bl / 2 + 0.08, 0); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(bl / 2 + 0.08, 0); ctx.lineTo(bl / 2 + 0.02, 0.04);
    ctx.lineTo(bl / 2 + 0.02, -0.04); ctx.closePath(); ctx.fillStyle = "#fff"; ctx.fill();
    ctx.restore();
  }
  const f = view.coverage ? view.coverage.fraction : null;
  $("covered").textContent = f === null || f === undefined ? "-" : `${(100 * f).toFixed(1)} %`;
  $("given-up").textContent = view.givenUpM2 === null ? "-" :
    `${view.givenUpM2.toFixed(2)} m² (${view.obstacles.size} obstacles)`;
}

function drawPlanCanvas() {
  const canvas = $("plan-canvas");
  const m = planning.member;
  if (!m) return;
  const L = m.bed.length_m, B = m.bed.width_m;
  const { s, ox, oy } = fitCanvas(canvas, L, B);
  const ctx = canvas.getContext("2d");
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.setTransform(s, 0, 0, -s, ox, oy);
  const cov = planning.memberCov;
  if (cov) {
    const c = document.createElement("canvas");
    c.width = cov.nx; c.height = cov.ny;
    const img = c.getContext("2d").createImageData(cov.nx, cov.ny);
    const bits = atob(cov.bits);
    for (let i = 0; i < cov.nx * cov.ny; i++) setCell(img.data, i, (bits.charCodeAt(i >> 3) >> (7 - (i & 7))) & 1);
    c.getContext("2d").putImageData(img, 0, 0);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(c, 0, 0, L, B);
  }
  ctx.strokeStyle = "#333"; ctx.lineWidth = 0.015; ctx.strokeRect(0, 0, L, B);
  ctx.save();
  ctx.strokeStyle = "#1d232b"; ctx.lineWidth = 0.015; ctx.beginPath();
  for (const mo of m.motions) {
    if (mo.kind !== "straight") continue;
    ctx.moveTo(mo.from_m[0], mo.from_m[1]); ctx.lineTo(mo.to_m[0], mo.to_m[1]);
  }
  ctx.stroke();
  ctx.restore();
  ctx.fillStyle = "#1f8a4c"; ctx.beginPath();
  ctx.arc(m.start.x_m, m.start.y_m, 0.04, 0, 2 * Math.PI); ctx.fill();
}

function frame() {
  if (view.dirty || view.covDirty) { view.dirty = false; drawBed(); }
  requestAnimationFrame(frame);
}

window.addEventListener("resize", () => { view.dirty = true; drawPlanCanvas(); });
updateLinkState();
connect();
requestAnimationFrame(frame);

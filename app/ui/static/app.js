// The tablet page: one WebSocket to the daemon's bridge (docs/ui.md). Positions are in the
// map frame (m). Nothing is shown as live unless it is: the state stream must refresh
// within STALE_MS, the WebSocket must be open and the daemon's liveliness token present.
const STALE_MS = 1500;
const $ = (id) => document.getElementById(id);

const ui = {
  ws: null, connected: false, daemon: false, loggedIn: false, needLogin: false,
  state: null, stateAt: 0, pose: null, status: null, map: null, model: null,
  object: null, place: null, markMode: "object", req: 0, pending: new Map(),
  backoff: 500, view: { yaw: 0.6, pitch: 0.5 }, cameraImage: null, tree: null,
};
// Measurements read by app/ui/bench.py and the browser tests: for each state sample,
// the wall time (ms) from the daemon's stamp to the DOM showing it; the e-stop tap's time.
window.uiProbe = { stateLatencyMs: [], estopTapAt: null, lastStamp: null };
const wallMs = () => performance.timeOrigin + performance.now();

// ---- the link -------------------------------------------------------------------------
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ui.ws = ws;
  ws.onopen = () => { ui.connected = true; ui.backoff = 500; render(); };
  ws.onclose = () => {
    ui.connected = false; ui.loggedIn = false;
    for (const [, p] of ui.pending) p.reject(new Error("connection lost"));
    ui.pending.clear();
    render();
    setTimeout(connect, ui.backoff);
    ui.backoff = Math.min(ui.backoff * 2, 5000);
  };
  ws.onmessage = (ev) => { try { handle(JSON.parse(ev.data)); } catch (e) { console.error(e); } };
}

function send(obj) { if (ui.ws && ui.ws.readyState === WebSocket.OPEN) ui.ws.send(JSON.stringify(obj)); }

function request(op, payload = {}) {
  return new Promise((resolve, reject) => {
    if (!ui.ws || ui.ws.readyState !== WebSocket.OPEN) { reject(new Error("not connected")); return; }
    const req = ++ui.req;
    ui.pending.set(req, { resolve, reject });
    send({ type: "request", req, op, payload });
    setTimeout(() => { if (ui.pending.delete(req)) reject(new Error("no answer")); }, 15000);
  });
}

function handle(msg) {
  const d = msg.data;
  switch (msg.type) {
    case "hello":
      ui.needLogin = d.login_required; ui.loggedIn = !d.login_required;
      if (ui.needLogin && ui.creds) send({ type: "login", ...ui.creds }); // after a drop
      $("login").classList.toggle("hidden", !ui.needLogin || !!ui.creds);
      if (ui.loggedIn) onLoggedIn();
      break;
    case "login":
      $("login-message").textContent = d.message || "";
      if (d.ok) { ui.loggedIn = true; $("login").classList.add("hidden"); onLoggedIn(); }
      else { ui.creds = null; $("login").classList.remove("hidden"); }
      break;
    case "link": ui.daemon = !!d.daemon; break;
    case "state": // a replayed sample arrives with its age: it is not fresh
      ui.state = d; ui.stateAt = performance.now() - 1000 * (msg.age || 0);
      render();
      if (!msg.age || msg.age < 0.5) {
        const p = window.uiProbe; p.lastStamp = d.stamp;
        p.stateLatencyMs.push(wallMs() - 1000 * d.stamp);
        if (p.stateLatencyMs.length > 2000) p.stateLatencyMs.shift();
      }
      $("mode").dataset.stamp = String(d.stamp);
      return;
    case "pose": ui.pose = d; break;
    case "status": ui.status = d; break;
    case "tree": ui.tree = d; drawTree(); break;
    case "model": ui.model = d; drawModel(); break;
    case "image": addOrbitImage(d); break;
    case "reply": {
      const p = ui.pending.get(msg.req);
      if (p) { ui.pending.delete(msg.req); p.resolve(msg); }
      break;
    }
    case "error": toast(d.message || "error"); break;
  }
  render();
}

async function onLoggedIn() {
  try { const r = await request("map"); if (r.ok) { ui.map = r.data; render(); } } catch (e) { /* retried on reconnect */ }
}

// ---- what the page shows ----------------------------------------------------------------
function live() {
  return ui.connected && ui.loggedIn && ui.daemon && ui.state &&
    performance.now() - ui.stateAt < STALE_MS;
}

function render() {
  const isLive = live();
  const conn = $("connection");
  conn.textContent = isLive ? "connected" : "disconnected";
  conn.className = "pill " + (isLive ? "good" : "bad");
  const mode = $("mode");
  const m = ui.state ? ui.state.mode : "unknown";
  mode.textContent = isLive ? m : "unknown";
  mode.className = "pill mode " + (isLive ? m : "stale");
  $("estop").classList.toggle("latched", isLive && m === "estop");
  $("latched").classList.toggle("hidden", !(isLive && m === "estop"));
  $("release").disabled = !(isLive && m === "estop");
  document.body.classList.toggle("not-live", !isLive);
  const drv = ui.state && ui.state.drivers ? ui.state.drivers : {};
  $("drivers").textContent = `arm ${drv.arm ? "ok" : "down"} · base ${drv.base ? "ok" : "down"}`;
  $("drivers").className = "pill " + (!isLive ? "stale" : drv.arm && drv.base ? "good" : "bad");
  const bat = ui.state && ui.state.battery;
  $("battery").textContent = bat && bat.voltage != null ? `battery ${bat.voltage.toFixed(1)} V` : "battery —";
  $("battery").classList.toggle("stale", !isLive);
  const st = ui.status;
  $("task-state").textContent = st ? st.state : "none";
  $("task-state").dataset.task = st ? st.task : "";
  $("stage").textContent = st ? st.stage : "—";
  $("task-state").classList.toggle("stale", !isLive);
  $("follow-stage").textContent = st ? `${st.state} · ${st.stage}` : "—";
  $("follow-message").textContent = st ? (st.message || "") + (st.error ? ` (${st.error})` : "") : "";
  $("progress-bar").style.width = st ? `${Math.round(100 * (st.progress || 0))}%` : "0";
  const active = st && (st.state === "accepted" || st.state === "executing");
  $("cancel").disabled = !active;
  $("send-pick").disabled = !ui.object || !isLive;
  $("stage-text").textContent = st ? `Task ${st.task}: ${st.state} · ${st.stage} · ${Math.round(100 * (st.progress || 0))} % — ${st.message || ""}` : "";
  if (ui.pose) {
    $("pose-text").textContent = `Base x ${ui.pose.x.toFixed(3)} m, y ${ui.pose.y.toFixed(3)} m, ` +
      `θ ${ui.pose.theta.toFixed(3)} rad.`;
  }
  const arm = ui.state && ui.state.arm;
  $("arm-text").textContent = arm && arm.joints ? `Arm joints (rad): ${arm.joints.map((q) => q.toFixed(2)).join(", ")}` +
    (arm.moving ? " · moving" : " · still") + (arm.gripper != null ? ` · gripper ${Math.round(100 * arm.gripper)} % open` : "") : "arm joints —";
  drawMap($("map"), false);
  drawMap($("table-view"), true);
}
setInterval(render, 250); // staleness shows even when nothing arrives

// ---- the top-down map ---------------------------------------------------------------------
function mapFrame(canvas, zoomTable) {
  const t = ui.map && ui.map.table;
  let cx = 0, cy = 0, span = 4;
  if (zoomTable && t) { cx = t.center[0]; cy = t.center[1]; span = Math.max(t.size[0], t.size[1]) * 1.4; }
  else { // the room around the table, the base and the marks (at least 3 m across)
    const xs = [], ys = [];
    if (t) { xs.push(t.center[0] - t.size[0] / 2, t.center[0] + t.size[0] / 2); ys.push(t.center[1] - t.size[1] / 2, t.center[1] + t.size[1] / 2); }
    for (const p of [ui.pose && [ui.pose.x, ui.pose.y], ui.object, ui.place]) if (p) { xs.push(p[0]); ys.push(p[1]); }
    if (xs.length) {
      cx = (Math.min(...xs) + Math.max(...xs)) / 2; cy = (Math.min(...ys) + Math.max(...ys)) / 2;
      span = Math.max(3, 1.3 * Math.max(Math.max(...xs) - Math.min(...xs), (Math.max(...ys) - Math.min(...ys)) * canvas.width / canvas.height));
    }
  }
  const s = canvas.width / span;
  // map x → right, map y → up on the screen (REP-103: x forward, y left, seen from above)
  return {
    s, toPx: (x, y) => [canvas.width / 2 + (x - cx) * s, canvas.height / 2 - (y - cy) * s],
    toMap: (px, py) => [cx + (px - canvas.width / 2) / s, cy - (py - canvas.height / 2) / s],
  };
}

function drawMap(canvas, zoomTable) {
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const f = mapFrame(canvas, zoomTable);
  const t = ui.map && ui.map.table;
  if (t) {
    const [x0, y0] = f.toPx(t.center[0] - t.size[0] / 2, t.center[1] + t.size[1] / 2);
    g.fillStyle = "#d6c6a8"; g.fillRect(x0, y0, t.size[0] * f.s, t.size[1] * f.s);
  } else {
    g.fillStyle = "#6b7280"; g.fillText("waiting for the map…", 10, 20);
  }
  if (ui.pose) {
    const [px, py] = f.toPx(ui.pose.x, ui.pose.y);
    const r = 0.2 * f.s, th = ui.pose.theta;
    g.save(); g.translate(px, py); g.rotate(-th);
    g.fillStyle = live() ? "#1d4ed8" : "#9ca3af";
    g.beginPath(); g.moveTo(r, 0); g.lineTo(-r * 0.7, r * 0.6); g.lineTo(-r * 0.7, -r * 0.6); g.closePath(); g.fill();
    g.restore();
  }
  const mark = (p, color, cross) => {
    if (!p) return;
    const [x, y] = f.toPx(p[0], p[1]);
    g.strokeStyle = g.fillStyle = color; g.lineWidth = 3;
    if (cross) { g.beginPath(); g.moveTo(x - 10, y); g.lineTo(x + 10, y); g.moveTo(x, y - 10); g.lineTo(x, y + 10); g.stroke(); }
    else { g.beginPath(); g.arc(x, y, 8, 0, 2 * Math.PI); g.fill(); }
  };
  mark(ui.object, "#c62828", false);
  mark(ui.place, "#1e7d32", true);
  // the scale: a bar of a round length, and the map axes
  const nice = [0.05, 0.1, 0.2, 0.25, 0.5, 1, 2, 5].find((v) => v * f.s >= canvas.width / 8) || 5;
  const x0 = 14, y0 = canvas.height - 16;
  g.strokeStyle = g.fillStyle = "#111827"; g.lineWidth = 3; g.font = "16px system-ui";
  g.beginPath(); g.moveTo(x0, y0); g.lineTo(x0 + nice * f.s, y0); g.moveTo(x0, y0 - 6); g.lineTo(x0, y0 + 4);
  g.moveTo(x0 + nice * f.s, y0 - 6); g.lineTo(x0 + nice * f.s, y0 + 4); g.stroke();
  g.fillText(nice >= 1 ? `${nice} m` : `${Math.round(nice * 1000)} mm`, x0 + nice * f.s + 8, y0 + 5);
  const ax = canvas.width - 60, ay = canvas.height - 16;
  g.beginPath(); g.moveTo(ax, ay); g.lineTo(ax + 36, ay); g.moveTo(ax, ay); g.lineTo(ax, ay - 36); g.stroke();
  g.fillText("x", ax + 40, ay + 5); g.fillText("y", ax - 4, ay - 42);
}

// Client (CSS px) coordinates of a map point on a map canvas: for tests and tools.
window.uiProbe.mapToClient = (id, x, y) => {
  const c = $(id), r = c.getBoundingClientRect(), [px, py] = mapFrame(c, id === "table-view").toPx(x, y);
  return [r.left + px * r.width / c.width, r.top + py * r.height / c.height];
};

function tableZ() { const t = ui.map && ui.map.table; return t ? t.center[2] : 0; }

function setMark(p) {
  if (ui.markMode === "object") ui.object = p; else ui.place = p;
  $("pick-text").textContent = `Object ${fmt(ui.object)} · place ${fmt(ui.place)}`;
  render();
}
const fmt = (p) => (p ? `(${p.map((v) => v.toFixed(3)).join(", ")}) m` : "not set");

$("table-view").addEventListener("pointerdown", (ev) => {
  const c = ev.currentTarget, r = c.getBoundingClientRect();
  const px = (ev.clientX - r.left) * (c.width / r.width), py = (ev.clientY - r.top) * (c.height / r.height);
  const [x, y] = mapFrame(c, true).toMap(px, py);
  setMark([x, y, tableZ()]);
});

$("camera").addEventListener("pointerdown", async (ev) => {
  const img = ev.currentTarget; if (!img.naturalWidth || !ui.cameraImage) { toast("take a camera image first"); return; }
  const r = img.getBoundingClientRect();
  const u = (ev.clientX - r.left) * (img.naturalWidth / r.width), v = (ev.clientY - r.top) * (img.naturalHeight / r.height);
  await tapImage(ui.cameraImage, u, v);
});

async function tapImage(image, u, v) {
  if (!image) { toast("take a camera image first"); return; }
  try {
    const rep = await request("pixel", { image, u, v });
    if (rep.ok) setMark(rep.data.position); else toast(rep.data.message);
  } catch (e) { toast(e.message); }
}

function showCamera(d) {
  $("camera").src = `data:image/png;base64,${d.png}`; ui.cameraImage = d.image;
  $("camera").dataset.meta = JSON.stringify(d.meta || {}); // the pose a tap is resolved with
}

$("refresh-view").addEventListener("click", async () => {
  try {
    const rep = await request("view");
    if (rep.ok) showCamera(rep.data); else toast(rep.data.message || rep.data.error);
  } catch (e) { toast(e.message); }
});

for (const [id, mode] of [["mode-object", "object"], ["mode-place", "place"]]) {
  $(id).addEventListener("click", () => {
    ui.markMode = mode;
    $("mode-object").classList.toggle("active", mode === "object");
    $("mode-place").classList.toggle("active", mode === "place");
  });
}

$("send-pick").addEventListener("click", async () => {
  const payload = { object: { position: ui.object }, place: ui.place ? { position: ui.place } : null };
  try {
    const rep = await request("pick", payload);
    toast(rep.ok ? `task ${rep.data.task} accepted` : `rejected: ${rep.data.error} — ${rep.data.message}`);
    if (rep.ok) { window.uiProbe.lastTask = rep.data.task; showTab("follow"); }
  } catch (e) { toast(e.message); }
});

// ---- safety and task control -----------------------------------------------------------
async function estop(engage) {
  try {
    const rep = await request("estop", { engage });
    if (!rep.ok) toast(`e-stop: ${rep.data.message || rep.data.error}`);
  } catch (e) { toast(`e-stop not confirmed: ${e.message}`); }
}
$("estop").addEventListener("pointerdown", () => { window.uiProbe.estopTapAt = wallMs(); estop(true); }); // on touch
$("estop").addEventListener("keydown", (e) => { if (e.key === "Enter" || e.key === " ") estop(true); });
$("release").addEventListener("click", () => estop(false));
$("cancel").addEventListener("click", async () => {
  if (!ui.status) return;
  try {
    const rep = await request("cancel", { task: ui.status.task });
    toast(rep.ok ? `task ${rep.data.state}` : rep.data.message);
  } catch (e) { toast(e.message); }
});

// ---- following a pick ----------------------------------------------------------------------
function addOrbitImage(d) {
  if (!d.png) return;
  const task = d.meta ? d.meta.task : null;
  if (task !== ui.orbitTask) { ui.orbitTask = task; ui.orbitCount = 0; $("orbit").replaceChildren(); }
  const img = document.createElement("img");
  img.src = `data:image/png;base64,${d.png}`;
  img.alt = "orbit image"; img.title = "tap to use it on the Pick screen";
  img.addEventListener("click", () => { showCamera(d); showTab("pick"); });
  const box = $("orbit"); box.prepend(img);
  while (box.children.length > 24) box.lastChild.remove();
  $("orbit-count").textContent = `${++ui.orbitCount} images`;
  if (d.meta && d.meta.map_from_camera) showCamera(d); // the latest wrist image, for taps
}
ui.orbitCount = 0;

function drawTree() {
  const box = $("tree"), d = ui.tree;
  box.replaceChildren();
  if (!d || !d.nodes || !d.nodes.length) { box.textContent = "no tree yet"; return; }
  for (const n of d.nodes) {
    const row = document.createElement("div");
    row.className = `node ${n.status.toLowerCase()}`; row.style.paddingLeft = `${n.depth * 18 + 6}px`;
    row.dataset.status = n.status;
    const mark = { SUCCESS: "✓", FAILURE: "✕", RUNNING: "●", INVALID: "·" }[n.status] || "?";
    row.textContent = `${mark} ${n.name}${n.feedback ? " — " + n.feedback : ""}`;
    box.append(row);
  }
}

function drawModel() {
  const c = $("model"), g = c.getContext("2d");
  g.clearRect(0, 0, c.width, c.height);
  const m = ui.model;
  if (!m || !m.points || !m.points.length) {
    g.fillStyle = "#6b7280"; g.font = "18px system-ui";
    g.fillText("no model yet: it appears after the model stage", 16, 30); return;
  }
  const pts = m.points, n = pts.length;
  const mean = [0, 1, 2].map((k) => pts.reduce((a, p) => a + p[k], 0) / n);
  const { yaw, pitch } = ui.view;
  const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  const proj = (p) => {
    const x = p[0] - mean[0], y = p[1] - mean[1], z = p[2] - mean[2];
    const x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    return [x1, cp * z - sp * y1, sp * z + cp * y1];
  };
  let ext = 1e-3; for (const p of pts) { const q = proj(p); ext = Math.max(ext, Math.abs(q[0]), Math.abs(q[1])); }
  const s = 0.42 * Math.min(c.width, c.height) / ext;
  g.fillStyle = "#374151";
  for (const p of pts) { const q = proj(p); g.fillRect(c.width / 2 + q[0] * s, c.height / 2 - q[1] * s, 2, 2); }
  if (m.grasp && m.grasp.pose) {
    const T = m.grasp.pose, w = (m.grasp.width || 0.04) / 2;
    const o = [T[0][3], T[1][3], T[2][3]], xa = [T[0][0], T[1][0], T[2][0]], za = [T[0][2], T[1][2], T[2][2]];
    const at = (a, b) => { const q = proj(o.map((v, i) => v + a * xa[i] + b * za[i])); return [c.width / 2 + q[0] * s, c.height / 2 - q[1] * s]; };
    g.strokeStyle = "#c62828"; g.lineWidth = 3; g.beginPath();
    for (const side of [-1, 1]) { const a = at(side * w, -0.03), b = at(side * w, 0.02); g.moveTo(...a); g.lineTo(...b); }
    const p1 = at(-w, -0.03), p2 = at(w, -0.03), palm = at(0, -0.07);
    g.moveTo(...p1); g.lineTo(...p2); g.moveTo((p1[0] + p2[0]) / 2, (p1[1] + p2[1]) / 2); g.lineTo(...palm); g.stroke();
  }
}
(() => {
  let last = null;
  const c = $("model");
  c.addEventListener("pointerdown", (e) => { last = [e.clientX, e.clientY]; c.setPointerCapture(e.pointerId); });
  c.addEventListener("pointermove", (e) => {
    if (!last) return;
    ui.view.yaw += (e.clientX - last[0]) * 0.01; ui.view.pitch += (e.clientY - last[1]) * 0.01;
    last = [e.clientX, e.clientY]; drawModel();
  });
  c.addEventListener("pointerup", () => { last = null; });
})();

// ---- history ---------------------------------------------------------------------------------
async function loadHistory() {
  try {
    const rep = await request("history", { limit: 50 });
    const body = $("history"); body.replaceChildren();
    if (!rep.ok) { toast(rep.data.message || "no history"); return; }
    for (const t of rep.data.tasks || []) {
      const tr = document.createElement("tr");
      const took = t.finished && t.created ? `${(t.finished - t.created).toFixed(1)} s` : "";
      for (const v of [t.task, t.state, t.stage || "", t.created ? new Date(t.created * 1000).toLocaleString() : "", took, t.error || ""]) {
        const td = document.createElement("td"); td.textContent = v; tr.append(td);
      }
      body.append(tr);
    }
  } catch (e) { toast(e.message); }
}
$("refresh-history").addEventListener("click", loadHistory);

// ---- tabs, toasts ----------------------------------------------------------------------------
function showTab(name) {
  for (const b of document.querySelectorAll(".tab")) b.classList.toggle("active", b.dataset.tab === name);
  for (const p of document.querySelectorAll(".panel")) p.classList.toggle("active", p.id === `tab-${name}`);
  if (name === "history") loadHistory();
  if (name === "follow") { drawModel(); drawTree(); }
}
for (const b of document.querySelectorAll(".tab")) b.addEventListener("click", () => showTab(b.dataset.tab));

let toastTimer = null;
function toast(text) {
  const t = $("toast"); t.textContent = text; t.classList.remove("hidden");
  clearTimeout(toastTimer); toastTimer = setTimeout(() => t.classList.add("hidden"), 4000);
}

$("login-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  ui.creds = { user: $("login-user").value, password: $("login-password").value }; // memory only
  send({ type: "login", ...ui.creds });
});

connect();
render();

// shoal dashboard. Plain JavaScript, no build step, nothing from outside.
// Reads the operator token from the URL fragment (#token=...), which browsers
// never send to a server, keeps it for this tab only, and sends it as
// "Authorization: Bearer ..." on writes.
"use strict";

// The tank, until GET /api/config says what the missions service configured.
let TANK_X_M = 2.0, TANK_Y_M = 1.0;
const TRAIL_POINTS = 300;      // head positions kept per fish
const PLOT_WINDOW_S = 10;      // seconds of live plots
const $ = (id) => document.getElementById(id);

// --- token -----------------------------------------------------------------
let token = null;
(function readToken() {
  const m = /(?:^|[#&])token=([^&]+)/.exec(location.hash);
  if (m) {
    token = decodeURIComponent(m[1]);
    try { sessionStorage.setItem("shoal-token", token); } catch (_) {}
    // Out of the address bar (and of screenshots); kept for this tab.
    history.replaceState(null, "", location.pathname + location.search);
  } else {
    try { token = sessionStorage.getItem("shoal-token"); } catch (_) {}
  }
  const a = $("auth");
  a.textContent = token ? "operator" : "read only (no #token=)";
  a.className = "pill " + (token ? "pill-ok" : "pill-bad");
})();

// --- state -----------------------------------------------------------------
const fish = new Map();        // id -> {summary, twin, observed, telemetry, trail, series}
const missions = new Map();    // mission id -> Mission
let selected = null;           // fish id whose plots are shown
let gotoPoint = null;          // [x, y] picked on the tank
let fleetDirty = true, missionsDirty = true;

function entry(id) {
  let f = fish.get(id);
  if (!f) {
    f = { id, summary: null, twin: null, observed: null, telemetry: null, trail: [], series: [] };
    fish.set(id, f);
    fleetDirty = true;
    if (selected === null) selected = id;
  }
  return f;
}

// --- messages --------------------------------------------------------------
let messageTimer = null;
function say(text, kind, action) {
  const m = $("message");
  m.textContent = text;
  m.className = "message" + (kind === "info" ? " info" : "");
  // An action the message offers (the fence's advice: a mission that fits).
  if (action) {
    const b = document.createElement("button");
    b.id = "message-action";
    b.type = "button";
    b.textContent = action.label;
    b.addEventListener("click", () => { m.hidden = true; action.run(); });
    m.append(" ", b);
  }
  m.hidden = false;
  clearTimeout(messageTimer);
  messageTimer = setTimeout(() => { m.hidden = true; }, kind === "info" ? 4000 : 15000);
}

// --- REST ------------------------------------------------------------------
async function api(method, path, body) {
  const headers = { "Accept": "application/json" };
  if (token) headers["Authorization"] = "Bearer " + token;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let resp;
  try {
    resp = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch (e) {
    throw new Error("The gateway cannot be reached (" + e.message + "). Is shoal running?");
  }
  const text = await resp.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (_) {}
  if (!resp.ok) {
    let words = (data && data.detail) ? data.detail : (text || resp.statusText);
    if (resp.status === 401 && !token) words += " Open the dashboard with the URL that shoal printed (…/#token=…).";
    const err = new Error(words);
    err.status = resp.status;
    // A refusal by the fence says what would fit instead, as a mission.
    if (data && data.instead) err.instead = data.instead;
    throw err;
  }
  return data;
}

function targetFish() {
  const v = $("target").value;
  return v === "all" ? [...fish.keys()].sort((a, b) => a - b) : [Number(v)];
}

async function sendMission(mission) {
  const ids = targetFish();
  if (ids.length === 0) { say("There is no fish to command yet."); return; }
  try {
    let created;
    if (ids.length === 1 && $("target").value !== "all") {
      created = [await api("POST", "/api/fish/" + ids[0] + "/missions", mission)];
    } else {
      created = await api("POST", "/api/fleet/missions", { fish: ids, mission });
    }
    for (const m of created) remember(m);
    say(describe(mission) + " sent to " + ids.map((i) => "Fish " + i).join(", ") + ".", "info");
  } catch (e) {
    const action = e.instead
      ? { label: "Do this instead: " + describe(e.instead), run: () => sendMission(e.instead) }
      : undefined;
    say("Not sent: " + e.message, undefined, action);
  }
}

function describe(m) {
  switch (m.kind) {
    case "swim": return "Swim " + m.frequency_hz + " Hz, " + m.amplitude_deg + "°" + (m.duration_s ? " for " + m.duration_s + " s" : "");
    case "turn": return "Turn " + m.direction + " " + m.angle_deg + "°";
    case "goto": return "Go to (" + m.x_m + ", " + m.y_m + ") m";
    case "stop": return "Stop";
    default: return m.kind;
  }
}

function num(id) {
  const v = $(id).value.trim();
  return v === "" ? null : Number(v);
}

$("swim-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const m = { kind: "swim", frequency_hz: num("swim-frequency"), amplitude_deg: num("swim-amplitude") };
  const d = num("swim-duration");
  if (d !== null && d > 0) m.duration_s = d;
  sendMission(m);
});
$("turn-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sendMission({ kind: "turn", direction: $("turn-direction").value, angle_deg: num("turn-angle") });
});
$("goto-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sendMission({ kind: "goto", x_m: num("goto-x"), y_m: num("goto-y") });
});
$("stop").addEventListener("click", () => sendMission({ kind: "stop" }));
$("estop").addEventListener("click", async () => {
  try {
    await api("POST", "/api/fleet/estop", { reason: "e-stop button on the dashboard" });
    say("E-STOP sent: every fish is stopping.", "info");
    setTimeout(loadLatch, 300);
  } catch (e) {
    say("E-STOP NOT SENT: " + e.message);
  }
});
// The e-stop latch, from GET /api/health (the missions service's word).
async function loadLatch() {
  try {
    const h = await api("GET", "/api/health");
    const l = h && h.estop;
    $("latch").hidden = !(l && l.latched);
    if (l && l.latched) {
      $("latch-text").textContent = "E-STOPPED" + (l.source ? " by " + l.source : "") +
        ": no mission starts until reset";
      $("latch-reset").hidden = !token;
    }
  } catch (_) { /* the fleet view reports the gateway's state */ }
}
$("latch-reset").addEventListener("click", async () => {
  try {
    await api("POST", "/api/fleet/estop/reset");
    say("E-stop reset: missions may start again.", "info");
  } catch (e) {
    say("E-stop NOT reset: " + e.message);
  }
  loadLatch();
});
$("target").addEventListener("change", () => {
  const v = $("target").value;
  if (v !== "all") { selected = Number(v); fleetDirty = true; }
});

// --- missions --------------------------------------------------------------
// A mission only moves forward (queued, running, ended); copies come by the
// stream, replies and periodic lists, not in order, so an older copy is dropped.
const stage = (s) => (s === "queued" ? 0 : s === "running" ? 1 : 2);
function remember(m) {
  const known = missions.get(m.id);
  if (known && stage(m.state) < stage(known.state)) return;
  missions.set(m.id, m);
  missionsDirty = true;
  fleetDirty = true;
}

async function loadMissions() {
  try {
    const list = await api("GET", "/api/missions");
    for (const m of list) remember(m);
  } catch (e) {
    if (e.status === 503) say("Mission history unavailable: " + e.message);
  }
}

function currentMission(id) {
  let best = null;
  for (const m of missions.values()) {
    if (m.fish !== id || ["succeeded", "failed", "aborted"].includes(m.state)) continue;
    const rank = (x) => (x.state === "running" ? 1 : 0);
    if (!best || rank(m) > rank(best) || (rank(m) === rank(best) && m.created_s > best.created_s)) best = m;
  }
  return best;
}

function renderMissions() {
  const tbody = $("missions").querySelector("tbody");
  const list = [...missions.values()].sort((a, b) => b.created_s - a.created_s).slice(0, 50);
  tbody.replaceChildren(...list.map((m) => {
    const tr = document.createElement("tr");
    tr.dataset.mission = m.id;
    tr.dataset.state = m.state;
    const cells = [m.id, "Fish " + m.fish, describe(m), m.state, m.reason || ""];
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = c;
      if (i === 3) td.className = "state-" + m.state;
      tr.appendChild(td);
    });
    const td = document.createElement("td");
    if (m.state === "running" || m.state === "queued") {
      const b = document.createElement("button");
      b.className = "small";
      b.textContent = "abort";
      b.addEventListener("click", async () => {
        try { remember(await api("DELETE", "/api/missions/" + encodeURIComponent(m.id))); }
        catch (e) { say("Not aborted: " + e.message); }
      });
      td.appendChild(b);
    }
    tr.appendChild(td);
    return tr;
  }));
}

// --- fleet list ------------------------------------------------------------
function fmt(v, digits, unit) {
  return (v === null || v === undefined || Number.isNaN(v)) ? "–" : v.toFixed(digits) + unit;
}

function renderFleet() {
  const ul = $("fleet");
  const ids = [...fish.keys()].sort((a, b) => a - b);
  if (ids.length === 0) return;
  ul.replaceChildren(...ids.map((id) => {
    const f = fish.get(id);
    const s = f.summary || {};
    const link = s.link || {};
    const li = document.createElement("li");
    li.dataset.fish = id;
    li.dataset.link = link.state || "unknown";
    if (id === selected) li.classList.add("selected");
    const name = document.createElement("span");
    name.className = "name"; name.textContent = "Fish " + id;
    const state = document.createElement("span");
    state.className = "state " + (link.state || "");
    state.textContent = link.state === "up" ? "link up" : "link " + (link.state || "?");
    if (link.reason) state.title = link.reason;
    const facts = document.createElement("div");
    facts.className = "facts";
    const battery = f.telemetry ? f.telemetry.battery_v : s.battery_v;
    const loss = link.packet_loss;
    const t = f.twin;
    [
      "battery " + fmt(battery, 2, " V"),
      "loss " + (loss === undefined ? "–" : (100 * loss).toFixed(1) + " %"),
      "crc " + (link.crc_errors ?? "–"),
      t ? "(" + t.x_m.toFixed(2) + ", " + t.y_m.toFixed(2) + ") m" : "no twin yet",
      t ? fmt(t.speed_m_s, 2, " m/s") : "",
      // The twin's own uncertainty once the tracker corrects it (2 sigma).
      t && t.estimate
        ? "twin \u00b1" + (2000 * Math.max(t.estimate.sd_x_m, t.estimate.sd_y_m)).toFixed(0) + " mm"
        : t ? "twin open loop" : "",
      // How far the twin is from the camera's fish right now.
      t && f.observed
        ? "vs camera " + (1000 * Math.hypot(t.x_m - f.observed.x_m, t.y_m - f.observed.y_m)).toFixed(0) + " mm"
        : "",
    ].filter(Boolean).forEach((x) => { const sp = document.createElement("span"); sp.textContent = x; facts.appendChild(sp); });
    const mission = document.createElement("div");
    mission.className = "mission";
    mission.dataset.fishMission = id;
    const m = currentMission(id);
    mission.textContent = m ? m.state + ": " + describe(m) + " (" + m.id + ")" : "no mission";
    li.append(name, state, facts, mission);
    li.addEventListener("click", () => { selected = id; fleetDirty = true; });
    return li;
  }));
  // The target selector follows the fleet.
  const sel = $("target");
  const want = ["all", ...ids.map(String)];
  const have = [...sel.options].map((o) => o.value);
  if (want.join() !== have.join()) {
    const keep = sel.value;
    sel.replaceChildren(...want.map((v) => {
      const o = document.createElement("option");
      o.value = v; o.textContent = v === "all" ? "All fish" : "Fish " + v;
      return o;
    }));
    sel.value = want.includes(keep) ? keep : "all";
  }
  $("plot-fish").textContent = selected ? "Fish " + selected : "(pick a fish)";
}

async function loadFleet() {
  try {
    const list = await api("GET", "/api/fish");
    for (const s of list) {
      const f = entry(s.id);
      f.summary = s;
      if (s.observed) f.observed = s.observed;
      if (s.mission) remember(s.mission);
    }
    fleetDirty = true;
  } catch (e) {
    say("Cannot read the fleet: " + e.message);
  }
}

// --- live stream -----------------------------------------------------------
let backoff = 500;
function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const url = proto + "//" + location.host + "/api/stream";
  // The token rides in a subprotocol (browsers cannot set headers on a
  // WebSocket, and a token in the URL would end up in logs).
  let ws;
  try { ws = token ? new WebSocket(url, ["shoal", "shoal.bearer." + token]) : new WebSocket(url); }
  catch (_) { ws = new WebSocket(url); }
  ws.onopen = () => { $("conn").textContent = "live"; $("conn").className = "pill pill-ok"; backoff = 500; };
  ws.onclose = () => {
    $("conn").textContent = "reconnecting…"; $("conn").className = "pill pill-bad";
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 5000);
  };
  ws.onmessage = (ev) => {
    let e;
    try { e = JSON.parse(ev.data); } catch (_) { return; }
    onEvent(e);
  };
}

function onEvent(e) {
  switch (e.type) {
    case "hello":
      for (const s of e.fish) { const f = entry(s.id); f.summary = s; if (s.mission) remember(s.mission); }
      fleetDirty = true;
      break;
    case "twin": {
      const f = entry(e.fish);
      const t = e.data;
      f.twin = t;
      const last = f.trail[f.trail.length - 1];
      if (!last || Math.hypot(last[0] - t.x_m, last[1] - t.y_m) > 0.003) {
        f.trail.push([t.x_m, t.y_m]);
        if (f.trail.length > TRAIL_POINTS) f.trail.shift();
      }
      f.series.push({ t: performance.now() / 1000, servo: t.servo_deg, phi: t.phi_deg, speed: t.speed_m_s, heading: t.heading_deg });
      while (f.series.length && f.series[0].t < performance.now() / 1000 - PLOT_WINDOW_S) f.series.shift();
      break;
    }
    case "link": {
      const f = entry(e.fish);
      const l = e.data, heard = l.frames_rx + l.frames_lost;
      f.summary = f.summary || { id: e.fish };
      f.summary.link = Object.assign({}, f.summary.link, l, { packet_loss: heard ? l.frames_lost / heard : 0 });
      fleetDirty = true;
      break;
    }
    case "telemetry": entry(e.fish).telemetry = e.data; fleetDirty = true; break;
    case "observed": entry(e.fish).observed = e.data; break;
    case "mission": entry(e.fish); remember(e.data); break;
    // The stream dropped events for this slow tab: read the state afresh.
    case "lagged": loadFleet(); loadMissions(); break;
  }
}

// --- tank ------------------------------------------------------------------
const tank = $("tank");
const tctx = tank.getContext("2d");
const css = getComputedStyle(document.documentElement);
const color = (name) => css.getPropertyValue(name).trim();

function toPx(x, y) {
  return [x / TANK_X_M * tank.width, (1 - y / TANK_Y_M) * tank.height];
}

tank.addEventListener("click", (ev) => {
  const r = tank.getBoundingClientRect();
  const x = (ev.clientX - r.left) / r.width * TANK_X_M;
  const y = (1 - (ev.clientY - r.top) / r.height) * TANK_Y_M;
  gotoPoint = [Math.round(x * 100) / 100, Math.round(y * 100) / 100];
  $("goto-x").value = gotoPoint[0];
  $("goto-y").value = gotoPoint[1];
  say("Goto point (" + gotoPoint[0] + ", " + gotoPoint[1] + ") m picked: press Go.", "info");
});

function polyline(ctx, pts) {
  ctx.beginPath();
  pts.forEach((p, i) => { const [x, y] = toPx(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
  ctx.stroke();
}

function drawTank() {
  const ctx = tctx, W = tank.width, H = tank.height;
  ctx.clearRect(0, 0, W, H);
  ctx.strokeStyle = "#17384d"; ctx.lineWidth = 1;
  for (let x = 0.25; x < TANK_X_M; x += 0.25) { const [px] = toPx(x, 0); ctx.beginPath(); ctx.moveTo(px, 0); ctx.lineTo(px, H); ctx.stroke(); }
  for (let y = 0.25; y < TANK_Y_M; y += 0.25) { const [, py] = toPx(0, y); ctx.beginPath(); ctx.moveTo(0, py); ctx.lineTo(W, py); ctx.stroke(); }
  ctx.fillStyle = "#5d7a90"; ctx.font = "14px system-ui, sans-serif";
  ctx.fillText("0", 4, H - 6); ctx.fillText("2 m", W - 30, H - 6); ctx.fillText("1 m", 4, 16);
  if (gotoPoint) {
    const [gx, gy] = toPx(gotoPoint[0], gotoPoint[1]);
    ctx.fillStyle = color("--goto"); ctx.beginPath(); ctx.arc(gx, gy, 6, 0, 2 * Math.PI); ctx.fill();
  }
  for (const f of fish.values()) {
    if (f.trail.length > 1) {
      ctx.strokeStyle = "rgba(88,166,255,0.35)"; ctx.lineWidth = 2; ctx.setLineDash([]);
      polyline(ctx, f.trail);
    }
    if (f.observed) {
      const o = f.observed, [ox, oy] = toPx(o.x_m, o.y_m), h = o.heading_deg * Math.PI / 180;
      ctx.strokeStyle = color("--obs"); ctx.lineWidth = 2; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.arc(ox, oy, 10, 0, 2 * Math.PI); ctx.stroke();
      ctx.beginPath(); ctx.moveTo(ox, oy); ctx.lineTo(ox + 22 * Math.cos(h), oy - 22 * Math.sin(h)); ctx.stroke();
      ctx.setLineDash([]);
    }
    const t = f.twin;
    if (!t || !t.midline_m || t.midline_m.length < 2) continue;
    const mid = t.midline_m, n = mid.length;
    // Midline: nose, O' (head), active-body joints, then the tail's 4 PRBM points.
    const tailStart = Math.max(1, n - 5);
    ctx.lineCap = "round"; ctx.lineJoin = "round";
    ctx.strokeStyle = color("--head"); ctx.lineWidth = 9; polyline(ctx, mid.slice(0, 2));
    ctx.strokeStyle = color("--body"); ctx.lineWidth = 7; polyline(ctx, mid.slice(1, tailStart + 1));
    ctx.strokeStyle = color("--tail"); ctx.lineWidth = 4; polyline(ctx, mid.slice(tailStart));
    // The estimator's 2-sigma ellipse of O' (at least a few pixels, so it is
    // seen; a twin running open loop has none).
    if (t.estimate) {
      const [hx, hy] = toPx(t.x_m, t.y_m), [px1] = toPx(1, 0), [px0] = toPx(0, 0);
      const pxPerM = px1 - px0;
      ctx.strokeStyle = color("--obs"); ctx.lineWidth = 1; ctx.setLineDash([]);
      ctx.beginPath();
      ctx.ellipse(hx, hy, Math.max(3, 2 * t.estimate.sd_x_m * pxPerM), Math.max(3, 2 * t.estimate.sd_y_m * pxPerM), 0, 0, 2 * Math.PI);
      ctx.stroke();
    }
    const [lx, ly] = toPx(mid[0][0], mid[0][1]);
    ctx.fillStyle = f.id === selected ? "#ffffff" : "#b8c7d4"; ctx.font = "bold 15px system-ui, sans-serif";
    ctx.fillText("Fish " + f.id, lx + 8, ly - 8);
  }
}

// --- plots -----------------------------------------------------------------
function plot(canvas, series, lines, fixed) {
  const ctx = canvas.getContext("2d"), W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  if (series.length < 2) { ctx.fillStyle = "#5d7a90"; ctx.font = "13px system-ui"; ctx.fillText("no twin data", 8, 20); return; }
  let lo = fixed ? fixed[0] : Infinity, hi = fixed ? fixed[1] : -Infinity;
  if (!fixed) for (const p of series) for (const l of lines) { lo = Math.min(lo, p[l.key]); hi = Math.max(hi, p[l.key]); }
  if (hi - lo < 1e-6) { hi += 1; lo -= 1; }
  const t1 = series[series.length - 1].t, t0 = t1 - PLOT_WINDOW_S;
  const X = (t) => (t - t0) / PLOT_WINDOW_S * W, Y = (v) => H - 4 - (v - lo) / (hi - lo) * (H - 8);
  ctx.strokeStyle = "#2a3a4a"; ctx.lineWidth = 1;
  if (lo < 0 && hi > 0) { ctx.beginPath(); ctx.moveTo(0, Y(0)); ctx.lineTo(W, Y(0)); ctx.stroke(); }
  for (const l of lines) {
    ctx.strokeStyle = l.color; ctx.lineWidth = 2; ctx.beginPath();
    series.forEach((p, i) => { const x = X(p.t), y = Y(p[l.key]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
  }
  ctx.fillStyle = "#8ba0b3"; ctx.font = "12px system-ui";
  ctx.fillText(hi.toFixed(2), 4, 12); ctx.fillText(lo.toFixed(2), 4, H - 4);
}

function drawPlots() {
  const f = selected !== null ? fish.get(selected) : null;
  const s = f ? f.series : [];
  plot($("plot-angles"), s, [{ key: "servo", color: color("--body") }, { key: "phi", color: color("--tail") }]);
  plot($("plot-speed"), s, [{ key: "speed", color: color("--ok") }]);
  plot($("plot-heading"), s, [{ key: "heading", color: color("--obs") }], [-180, 180]);
}

// --- loop ------------------------------------------------------------------
let lastList = 0;
function frame(now) {
  drawTank();
  if (now - lastList > 250) {      // lists at 4 Hz are plenty and keep the DOM calm
    lastList = now;
    if (fleetDirty) { fleetDirty = false; renderFleet(); }
    if (missionsDirty) { missionsDirty = false; renderMissions(); }
    drawPlots();
  }
  requestAnimationFrame(frame);
}

// The configured tank: its size sets the drawing and the canvas's aspect.
async function loadConfig() {
  try {
    const c = await api("GET", "/api/config");
    if (c && c.tank && c.tank.length_m > 0 && c.tank.width_m > 0) {
      TANK_X_M = c.tank.length_m;
      TANK_Y_M = c.tank.width_m;
      tank.height = Math.round(tank.width * TANK_Y_M / TANK_X_M);
    }
  } catch (_) { /* keep the default: the fleet view reports the gateway's state */ }
}

loadConfig();
loadLatch();
setInterval(loadLatch, 2000);
loadFleet();
loadMissions();
connect();
setInterval(loadFleet, 5000);      // link ages, staleness, fish a stream gap missed
requestAnimationFrame(frame);

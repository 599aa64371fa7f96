// shoal dashboard. Plain JavaScript modules, no build step, nothing from
// outside. This module wires the page: the fleet's state (kept from the live
// stream and REST reads), commands and their feedback, the e-stop latch, the
// predicted path of the mission being edited, and the drawing loop.
"use strict";

import { api, auth, readToken, onAuthChange } from "./api.js";
import { say, log, markInvalid, clearInvalid } from "./events.js";
import { renderFleet } from "./fleet.js";
import { drawTank, setTank, metresAt } from "./tank.js";
import { drawPlots, record, view } from "./plots.js";
import { setupDrive, tick as driveTick } from "./drive.js";
import { setupReplay, loadLogs, tick as replayTick } from "./replay.js";
import { cameraHealth } from "./health.js";
import { setupCalibration } from "./calibrate.js";

const TRAIL_POINTS = 300;      // head positions kept per fish
const $ = (id) => document.getElementById(id);
const nowS = () => performance.now() / 1000;

// --- state -----------------------------------------------------------------
const fish = new Map();        // id -> {summary, twin, twinReceivedS, observed, telemetry, trail, series, crcSamples}
const missions = new Map();    // mission id -> Mission
let selected = null;           // the fish whose plots are shown and, when picked, that commands go to
let gotoPoint = null;          // [x, y] picked on the tank
let live = false;              // the stream is up
let fleetDirty = true, missionsDirty = true;

function entry(id) {
  let f = fish.get(id);
  if (!f) {
    f = { id, summary: null, twin: null, twinReceivedS: 0, observed: null, telemetry: null, trail: [], series: [],
      crcSamples: [], linkHeardS: null, stale: false };
    fish.set(id, f);
    fleetDirty = true;
    if (selected === null) selected = id;
  }
  return f;
}

// --- who is commanded --------------------------------------------------------
// Selecting a fish anywhere (the list, the tank, the selector) selects it for
// commands too; "All fish" in the selector commands the fleet.
function select(id) {
  selected = id;
  $("target").value = String(id);
  fleetDirty = true;
}
$("target").addEventListener("change", () => {
  const v = $("target").value;
  if (v !== "all") { selected = Number(v); fleetDirty = true; }
});

function targetFish() {
  const v = $("target").value;
  return v === "all" ? [...fish.keys()].sort((a, b) => a - b) : [Number(v)];
}

function syncTargetOptions() {
  const sel = $("target");
  const ids = [...fish.keys()].sort((a, b) => a - b);
  const want = ["all", ...ids.map(String)];
  const have = [...sel.options].map((o) => o.value);
  if (want.join() === have.join()) return;
  const keep = sel.value;
  sel.replaceChildren(...want.map((v) => {
    const o = document.createElement("option");
    o.value = v; o.textContent = v === "all" ? "All fish" : "Fish " + v;
    return o;
  }));
  sel.value = want.includes(keep) ? keep : "all";
}

// --- auth ------------------------------------------------------------------
onAuthChange((a) => {
  const p = $("auth");
  if (a.token) { p.textContent = "operator"; p.className = "pill pill-ok"; }
  else if (a.expired) { p.textContent = "token expired: paste the new URL"; p.className = "pill pill-bad"; }
  else { p.textContent = "read only (no #token=)"; p.className = "pill pill-bad"; }
  p.dataset.state = a.token ? "operator" : a.expired ? "expired" : "read-only";
  $("latch-reset").hidden = !a.token;
  // The stream was opened with the old token: open it again.
  if (socket) socket.close();
});

// --- commands --------------------------------------------------------------
function describe(m) {
  switch (m.kind) {
    case "swim": return "Swim " + m.frequency_hz + " Hz, " + m.amplitude_deg + "°" +
      (m.bias_deg ? " bias " + m.bias_deg + "°" : "") + (m.duration_s ? " for " + m.duration_s + " s" : "");
    case "turn": return "Turn " + m.direction + " " + m.angle_deg + "°";
    case "goto": return "Go to (" + m.x_m + ", " + m.y_m + ") m";
    case "stop": return "Stop";
    case "drive": return "Drive " + m.frequency_hz + " Hz" + (m.bias_deg ? " steer " + m.bias_deg + "°" : "");
    default: return m.kind;
  }
}

// Which input holds a mission field, for marking what the server refused.
const FIELD_INPUT = {
  frequency_hz: "swim-frequency", amplitude_deg: "swim-amplitude", duration_s: "swim-duration",
  angle_deg: "turn-angle", direction: "turn-direction", x_m: "goto-x", y_m: "goto-y",
};

/// Send a mission to the targeted fish; the answer goes beside `where`.
async function sendMission(mission, where) {
  const ids = targetFish();
  if (ids.length === 0) { say("There is no fish to command yet.", "bad", where); return; }
  try {
    let created;
    if (ids.length === 1 && $("target").value !== "all") {
      created = [await api("POST", "/api/fish/" + ids[0] + "/missions", mission)];
    } else {
      created = await api("POST", "/api/fleet/missions", { fish: ids, mission });
    }
    for (const m of created) remember(m);
    say(describe(mission) + " sent to " + ids.map((i) => "Fish " + i).join(", ") + ".", "ok", where);
    prediction = null;
  } catch (e) {
    const input = e.field && $(FIELD_INPUT[e.field]);
    if (input) markInvalid(input, e.message);
    say("Not sent: " + e.message, "bad", where, adviceAction(e, where));
  }
}

// The fence's advice as a button: send its mission at once, or, when the
// fence says it fits only once the fish has coasted on (`instead_after_s`),
// when it said (counted from the refusal, not from the click).
function adviceAction(e, where) {
  if (!e.instead) return null;
  if (!(e.insteadAfterS > 0)) {
    return { label: "Do this instead: " + describe(e.instead), run: () => sendMission(e.instead, where) };
  }
  const due = Date.now() + 1000 * e.insteadAfterS;
  return {
    label: "Do this in " + Math.round(e.insteadAfterS) + " s: " + describe(e.instead),
    run: () => {
      const wait = Math.max(0, due - Date.now());
      say(describe(e.instead) + ": sending in " + (wait / 1000).toFixed(1) + " s, once the fish has coasted on.", "ok", where);
      setTimeout(() => sendMission(e.instead, where), wait);
    },
  };
}

function num(id) {
  const v = $(id).value.trim();
  return v === "" ? null : Number(v);
}

// The form's mission, or null with the bad fields marked. The server checks
// every range again; the page catches what it would misread (a negative
// duration is not "until stopped").
function formMission(kind) {
  const bad = [];
  const need = (id, what, ok) => {
    const v = num(id);
    if (v === null || !Number.isFinite(v) || !ok(v)) bad.push([id, what + " (got " + ($(id).value || "nothing") + ")"]);
    return v;
  };
  let m;
  if (kind === "swim") {
    m = { kind, frequency_hz: need("swim-frequency", "frequency must be a number of Hz", () => true),
      amplitude_deg: need("swim-amplitude", "amplitude must be a number of degrees", () => true) };
    const d = $("swim-duration").value.trim();
    if (d !== "") m.duration_s = need("swim-duration", "duration must be more than 0 s, or empty for until stopped", (v) => v > 0);
  } else if (kind === "turn") {
    m = { kind, direction: $("turn-direction").value, angle_deg: need("turn-angle", "angle must be a number of degrees", () => true) };
  } else {
    m = { kind, x_m: need("goto-x", "x must be a number of metres", () => true), y_m: need("goto-y", "y must be a number of metres", () => true) };
  }
  clearInvalid($(kind + "-form"));
  for (const [id, why] of bad) markInvalid($(id), why);
  if (bad.length) { say("Not sent: " + bad.map((b) => b[1]).join("; ") + ".", "bad", kind + "-feedback"); return null; }
  return m;
}

for (const kind of ["swim", "turn", "goto"]) {
  $(kind + "-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    const m = formMission(kind);
    if (m) sendMission(m, kind + "-feedback");
  });
}
$("stop").addEventListener("click", () => sendMission({ kind: "stop" }, "stop-feedback"));

$("estop").addEventListener("click", async () => {
  try {
    await api("POST", "/api/fleet/estop", { reason: "e-stop button on the dashboard" });
    say("E-STOP sent: every fish is stopping.", "ok");
    setTimeout(loadLatch, 300);
  } catch (e) {
    say("E-STOP NOT SENT: " + e.message, "bad");
  }
});

// The e-stop latch, from GET /api/health (the missions service's word).
let latched = false;
async function loadLatch() {
  try {
    const h = await api("GET", "/api/health");
    const l = h && h.estop;
    const now = !!(l && l.latched);
    if (now !== latched) log(now ? "E-stop latched" + (l.source ? " by " + l.source : "") : "E-stop reset", now ? "bad" : "ok");
    latched = now;
    $("latch").hidden = !now;
    document.body.classList.toggle("estopped", now);
    if (now) $("latch-text").textContent = "E-STOPPED" + (l.source ? " by " + l.source : "") + ": no mission starts until reset";
  } catch (_) { /* the stream's pill reports the gateway's state */ }
}
$("latch-reset").addEventListener("click", async () => {
  try {
    await api("POST", "/api/fleet/estop/reset");
    say("E-stop reset: missions may start again.", "ok");
  } catch (e) {
    say("E-stop NOT reset: " + e.message, "bad");
  }
  loadLatch();
});

// --- the predicted path of the mission being edited ------------------------
// While a form is edited, the twin of the fish it would go to predicts it
// (POST /api/fish/{id}/predict: the fence's own predictor) and the tank shows
// the path, green if it fits, amber if cut short, red if refused.
let prediction = null;
let editing = null, editedAt = 0, predicting = false;
const PREVIEW_S = 15;          // the preview stays this long after the last edit

for (const kind of ["swim", "turn", "goto"]) {
  const form = $(kind + "-form");
  const edited = () => {
    // One preview at a time: the other forms' predictions are of the past.
    if (editing !== kind) clearPredictions();
    editing = kind; editedAt = nowS();
  };
  form.addEventListener("input", edited);
  form.addEventListener("focusin", edited);
}

function clearPredictions() {
  prediction = null;
  delete $("tank").dataset.prediction;
  for (const k of ["swim", "turn", "goto"]) { $(k + "-predicted").textContent = ""; }
}

async function preview() {
  if (predicting || editing === null) return;
  if (nowS() - editedAt > PREVIEW_S) { editing = null; clearPredictions(); return; }
  const ids = targetFish();
  const id = ids.length === 1 ? ids[0] : selected;
  if (id === null || id === undefined) return;
  const mission = quietMission(editing);
  if (!mission) { prediction = null; return; }
  predicting = true;
  const kind = editing;
  try {
    const p = await api("POST", "/api/fish/" + id + "/predict", mission);
    if (editing !== kind) return;          // another form is being edited now
    prediction = p;
    const v = p.fence.verdict;
    $("tank").dataset.prediction = v;      // what the overlay shows, for a reader of the DOM
    const words = v === "fits" ? "fits" : v === "cut_short" ? "fits cut short to " + p.fence.duration_s.toFixed(1) + " s" : "refused: " + p.fence.reason;
    const out = $(kind + "-predicted");
    const plan = p.plan && p.plan.steps.length > 1
      ? "; plan of " + p.plan.steps.length + " steps (" + p.plan.why + "), at rest at (" + p.plan.end.x_m.toFixed(2) + ", " + p.plan.end.y_m.toFixed(2) + ") m in " + p.plan.end.t_s.toFixed(0) + " s"
      : "";
    out.textContent = "Fish " + id + ", predicted: " + words + plan + (p.from === "rest" ? " (from rest: no twin)" : "");
    out.className = "predicted " + (v === "fits" ? "ok" : v === "cut_short" ? "warn" : "bad");
  } catch (e) {
    prediction = null;
    $(kind + "-predicted").textContent = "no prediction: " + e.message;
  } finally {
    predicting = false;
  }
}

// The form's mission without marking anything (a half-typed field is normal).
function quietMission(kind) {
  const n = (id) => num(id);
  if (kind === "swim") {
    const m = { kind, frequency_hz: n("swim-frequency"), amplitude_deg: n("swim-amplitude") };
    const d = n("swim-duration");
    if (d !== null) m.duration_s = d;
    return m.frequency_hz === null || m.amplitude_deg === null || (d !== null && !(d > 0)) ? null : m;
  }
  if (kind === "turn") {
    const a = n("turn-angle");
    return a === null ? null : { kind, direction: $("turn-direction").value, angle_deg: a };
  }
  const x = n("goto-x"), y = n("goto-y");
  return x === null || y === null ? null : { kind, x_m: x, y_m: y };
}

// --- missions --------------------------------------------------------------
// A mission only moves forward (queued, running, ended); copies come by the
// stream, replies and periodic lists, not in order, so an older copy is dropped.
const stage = (s) => (s === "queued" ? 0 : s === "running" ? 1 : 2);
const FINAL = ["succeeded", "failed", "aborted"];
function remember(m) {
  const known = missions.get(m.id);
  if (known && stage(m.state) < stage(known.state)) return;
  if (known && known.state !== m.state && FINAL.includes(m.state)) {
    log("Fish " + m.fish + ": " + describe(m) + " " + shownState(m) + (m.reason ? ": " + m.reason : ""),
      m.state === "succeeded" || shownState(m) === "stopped" ? "ok" : "bad");
  }
  missions.set(m.id, m);
  missionsDirty = true;
  fleetDirty = true;
}

// A swim the operator ended with a Stop was not a failure: it reads "stopped".
function shownState(m) {
  if (m.state !== "aborted" || !m.reason) return m.state;
  const by = /replaced by mission (\S+)/.exec(m.reason);
  const next = by && missions.get(by[1]);
  return next && next.kind === "stop" ? "stopped" : m.state;
}

async function loadMissions() {
  try {
    const list = await api("GET", "/api/missions");
    for (const m of list) remember(m);
  } catch (e) {
    if (e.status === 503) say("Mission history unavailable: " + e.message, "bad");
  }
}

function currentMission(id) {
  let best = null;
  for (const m of missions.values()) {
    if (m.fish !== id || FINAL.includes(m.state)) continue;
    const rank = (x) => (x.state === "running" ? 1 : 0);
    if (!best || rank(m) > rank(best) || (rank(m) === rank(best) && m.created_s > best.created_s)) best = m;
  }
  return best;
}

// Rows are kept per mission and only their text changes (an abort button
// rebuilt under the pointer would lose the click); the newest 50 are shown.
const missionRows = new Map();     // mission id -> <tr>
function missionRow(m) {
  let tr = missionRows.get(m.id);
  if (tr) return tr;
  tr = document.createElement("tr");
  tr.dataset.mission = m.id;
  for (let i = 0; i < 6; i++) tr.appendChild(document.createElement("td"));
  const b = document.createElement("button");
  b.className = "small";
  b.textContent = "abort";
  b.addEventListener("click", async () => {
    try { remember(await api("DELETE", "/api/missions/" + encodeURIComponent(m.id))); }
    catch (e) { say("Not aborted: " + e.message, "bad"); }
  });
  tr.lastChild.appendChild(b);
  missionRows.set(m.id, tr);
  return tr;
}

function renderMissions() {
  const tbody = $("missions").querySelector("tbody");
  const list = [...missions.values()].sort((a, b) => b.created_s - a.created_s).slice(0, 50);
  const keep = new Set(list.map((m) => m.id));
  for (const [id, tr] of missionRows) if (!keep.has(id)) { tr.remove(); missionRows.delete(id); }
  list.forEach((m, i) => {
    const tr = missionRow(m);
    tr.dataset.state = m.state;
    const state = shownState(m);
    const cells = [m.id, "Fish " + m.fish, describe(m), state, m.reason || ""];
    cells.forEach((c, j) => { if (tr.children[j].textContent !== c) tr.children[j].textContent = c; });
    tr.children[3].className = "state-" + state;
    tr.lastChild.firstChild.hidden = !(m.state === "running" || m.state === "queued");
    if (tbody.children[i] !== tr) tbody.insertBefore(tr, tbody.children[i] || null);
  });
}

// --- fleet reads -------------------------------------------------------------
function takeSummary(s) {
  const f = entry(s.fish);
  f.summary = s;
  if (s.observed) f.observed = s.observed;
  if (s.mission) remember(s.mission);
  if (s.link) {
    noteCrc(f, s.link.crc_errors);
    if (s.link.heard_ago_s !== null && s.link.heard_ago_s !== undefined) f.linkHeardS = nowS() - s.link.heard_ago_s;
  }
}

function noteCrc(f, total) {
  if (total === undefined || total === null) return;
  f.crcSamples.push([nowS(), total]);
  while (f.crcSamples.length > 2 && f.crcSamples[1][0] < nowS() - 30) f.crcSamples.shift();
}

async function loadFleet() {
  try {
    const list = await api("GET", "/api/fish");
    for (const s of list) takeSummary(s);
    fleetDirty = true;
  } catch (e) {
    say("Cannot read the fleet: " + e.message, "bad");
  }
}

// --- live stream -----------------------------------------------------------
let backoff = 500;
let socket = null;
function setLive(on, words) {
  live = on;
  $("conn").textContent = words;
  $("conn").className = "pill " + (on ? "pill-ok" : "pill-bad");
  fleetDirty = true;
}

function connect() {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  const url = proto + "//" + location.host + "/api/stream";
  // The token rides in a subprotocol (browsers cannot set headers on a
  // WebSocket, and a token in the URL would end up in logs).
  let ws;
  try { ws = auth.token ? new WebSocket(url, ["shoal", "shoal.bearer." + auth.token]) : new WebSocket(url); }
  catch (_) { ws = new WebSocket(url); }
  socket = ws;
  let opened = false;
  ws.onopen = () => { opened = true; setLive(true, "live"); backoff = 500; };
  ws.onclose = () => {
    if (socket !== ws) return;
    setLive(false, "no live stream: reconnecting…");
    // Refused before it opened: perhaps the token expired. A read finds out
    // (and drops a token the gateway no longer takes).
    if (!opened && auth.token) api("GET", "/api/health").catch(() => {});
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
      for (const s of e.fish) takeSummary(s);
      fleetDirty = true;
      break;
    case "twin": {
      const f = entry(e.fish);
      const t = e.data;
      f.twin = t;
      f.twinReceivedS = nowS();
      const last = f.trail[f.trail.length - 1];
      if (!last || Math.hypot(last[0] - t.x_m, last[1] - t.y_m) > 0.003) {
        f.trail.push([t.x_m, t.y_m]);
        if (f.trail.length > TRAIL_POINTS) f.trail.shift();
      }
      record(f, t, nowS());
      break;
    }
    case "link": {
      const f = entry(e.fish);
      const l = e.data, heard = l.frames_rx + l.frames_lost;
      const before = f.summary && f.summary.link && f.summary.link.state;
      f.summary = f.summary || { fish: e.fish };
      f.summary.link = Object.assign({}, f.summary.link, l, { packet_loss: heard ? l.frames_lost / heard : 0 });
      // When the bridge last heard the fish, on this page's clock.
      if (l.last_heard_s !== null && l.last_heard_s !== undefined) f.linkHeardS = nowS() - Math.max(0, l.t_s - l.last_heard_s);
      if (before && before !== l.state) log("Fish " + e.fish + ": link " + l.state + (l.reason ? " (" + l.reason + ")" : ""), l.state === "up" ? "ok" : "bad");
      noteCrc(f, l.crc_errors);
      fleetDirty = true;
      break;
    }
    case "telemetry": entry(e.fish).telemetry = e.data; fleetDirty = true; break;
    case "observed": entry(e.fish).observed = e.data; break;
    case "tracker": tracker = { status: e.data, receivedS: nowS() }; showCamera(); break;
    case "mission": entry(e.fish); remember(e.data); break;
    // The stream dropped events for this slow tab: read the state afresh.
    case "lagged": loadFleet(); loadMissions(); break;
  }
}

// --- tank and plots ----------------------------------------------------------
$("tank").addEventListener("click", (ev) => {
  const [x, y] = metresAt(ev);
  gotoPoint = [Math.round(x * 100) / 100, Math.round(y * 100) / 100];
  $("goto-x").value = gotoPoint[0];
  $("goto-y").value = gotoPoint[1];
  if (editing !== "goto") clearPredictions();
  editing = "goto"; editedAt = nowS();
  say("Goto point (" + gotoPoint[0] + ", " + gotoPoint[1] + ") m picked: press Go.", "info", "goto-feedback");
});
$("plot-pause").addEventListener("click", () => {
  view.pausedAt = view.pausedAt === null ? nowS() : null;
  $("plot-pause").textContent = view.pausedAt === null ? "Pause" : "Resume";
  $("plot-pause").setAttribute("aria-pressed", String(view.pausedAt !== null));
});
$("plot-window").addEventListener("change", () => { view.windowS = Number($("plot-window").value); });

// --- driving by hand ---------------------------------------------------------
// drive.js reads the keys and the gamepad; here it is told whom to drive and
// how to send. Only refusals are said (a renewal five times a second is not news).
let lastDriveError = "";
setupDrive({
  fishId: () => ($("target").value === "all" ? null : Number($("target").value)),
  send: async (m) => {
    const id = $("target").value === "all" ? null : Number($("target").value);
    if (id === null) return;
    try {
      const created = await api("POST", "/api/fish/" + id + "/missions", m);
      remember(created);
      lastDriveError = "";
    } catch (e) {
      const words = "Not driving: " + e.message;
      if (words !== lastDriveError) say(words, "bad", "drive-state");
      lastDriveError = words;
      throw e;
    }
  },
  show: (text, kind) => say(text, kind, "drive-state"),
});

setupReplay({ say, describe });

// --- theme -------------------------------------------------------------------
// Follows the system's light or dark preference until the operator picks one
// (kept for this browser).
const THEMES = ["auto", "light", "dark"];
const systemLight = matchMedia("(prefers-color-scheme: light)");
function applyTheme() {
  let pick = "auto";
  try { pick = localStorage.getItem("shoal-theme") || "auto"; } catch (_) {}
  const theme = pick === "auto" ? (systemLight.matches ? "light" : "dark") : pick;
  document.documentElement.dataset.theme = theme;
  $("theme").textContent = "theme: " + pick;
}
$("theme").addEventListener("click", () => {
  let pick = "auto";
  try { pick = localStorage.getItem("shoal-theme") || "auto"; } catch (_) {}
  pick = THEMES[(THEMES.indexOf(pick) + 1) % THEMES.length];
  try { localStorage.setItem("shoal-theme", pick); } catch (_) {}
  applyTheme();
});
systemLight.addEventListener("change", applyTheme);
applyTheme();

// --- loop ------------------------------------------------------------------
let lastList = 0, lastPreview = 0;
function frame(now) {
  const plans = [...fish.keys()].map(currentMission).filter((m) => m && m.plan).map((m) => m.plan);
  $("tank").dataset.plans = String(plans.length);   // how many plans are drawn, for a reader of the DOM
  drawTank(fish, selected, gotoPoint, editing ? prediction : null, undefined, plans);
  if (now - lastList > 250) {      // lists at 4 Hz are plenty and keep the DOM calm
    lastList = now;
    // Freshness changes with time alone, so the list is brought up to date
    // every round, in place (fleet.js changes only what changed).
    renderFleet(fish, selected, currentMission, describe, live, nowS(), select);
    if (fleetDirty) { fleetDirty = false; syncTargetOptions(); }
    if (missionsDirty) { missionsDirty = false; renderMissions(); }
    $("plot-fish").textContent = selected ? "Fish " + selected : "(pick a fish)";
    drawPlots(selected !== null ? fish.get(selected) : null, nowS());
  }
  if (editing && now - lastPreview > 1000) { lastPreview = now; preview(); }
  driveTick(now);
  replayTick(now);
  requestAnimationFrame(frame);
}

// The camera tracker, when there is one: a pill in the bar, and the fish it
// cannot see named in the event log when it loses them.
let tracker = null;            // {status, receivedS}
let cameraLost = new Set();
function showCamera() {
  const h = tracker && cameraHealth(tracker.status, nowS() - tracker.receivedS);
  const p = $("camera");
  p.hidden = !h;
  if (!h) return;
  p.textContent = h.words;
  p.className = "pill " + (h.level === "ok" ? "pill-ok" : h.level === "warn" ? "pill-warn" : "pill-bad");
  const lost = new Set(h.lost);
  for (const id of lost) if (!cameraLost.has(id)) log("Camera: fish " + id + " lost (hidden, or out of view)", "bad");
  for (const id of cameraLost) if (!lost.has(id)) log("Camera: fish " + id + " seen again", "ok");
  cameraLost = lost;
}
async function loadTracker() {
  try {
    const r = await api("GET", "/api/tracker");
    if (r && r.status) tracker = { status: r.status, receivedS: nowS() - r.age_s };
  } catch (_) { /* 404: no tracker; the pill stays hidden */ }
  showCamera();
}

// The configured tank: its size sets the drawing and the canvas's aspect.
async function loadConfig() {
  try {
    const c = await api("GET", "/api/config");
    if (c && c.tank && c.tank.length_m > 0 && c.tank.width_m > 0) {
      setTank(c.tank.length_m, c.tank.width_m, c.tank.margin_m);
      tankKnown(c.tank.length_m, c.tank.width_m);
      $("tank-size").textContent = c.tank.length_m + " m × " + c.tank.width_m + " m";
    }
  } catch (_) { /* keep the default: the stream's pill reports the gateway's state */ }
}

// The calibration panel learns the tank's size with the rest of the page.
let tankKnown = () => {};
setupCalibration((f) => { tankKnown = f; });
readToken();
loadConfig();
loadLogs();
loadLatch();
setInterval(loadLatch, 2000);
loadFleet();
loadMissions();
loadTracker();
setInterval(showCamera, 1000);     // a tracker that falls silent turns red
connect();
setInterval(loadFleet, 5000);      // link ages, staleness, fish a stream gap missed
requestAnimationFrame(frame);

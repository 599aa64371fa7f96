// Logs on a timeline: the recorder's MCAP files (GET /api/logs) and one of
// them replayed in its own tank view, with a scrubber, play/pause and speed,
// and the missions as they stood at that moment; the live view goes on
// beside it. The log comes from GET /api/logs/{name}/timeline: each fish's
// twin and camera pose at 10 Hz and every mission update.

import { api } from "./api.js";
import { drawTank } from "./tank.js";

const $ = (id) => document.getElementById(id);
const TRAIL_S = 30;                   // seconds of trail drawn behind each fish

let log = null;                       // the open timeline
let at = 0;                           // seconds since the log's start
let playing = false, lastNow = null;
let hooks = null;

/// `hooks`: {say(text, kind), describe(mission)}.
export function setupReplay(h) {
  hooks = h;
  $("logs-refresh").addEventListener("click", loadLogs);
  $("replay-play").addEventListener("click", () => setPlaying(!playing));
  $("replay-time").addEventListener("input", () => { at = Number($("replay-time").value); render(); });
  $("replay-close").addEventListener("click", () => { log = null; setPlaying(false); $("replay").hidden = true; });
}

export async function loadLogs() {
  const ul = $("logs");
  try {
    const files = await api("GET", "/api/logs");
    if (files.length === 0) {
      ul.replaceChildren(item("No logs yet in the recorder's directory."));
      return;
    }
    ul.replaceChildren(...files.map((f) => {
      const li = item(f.name + " · " + (f.bytes / 1e6).toFixed(1) + " MB · " + new Date(f.modified_s * 1000).toLocaleString() + " ");
      li.dataset.log = f.name;
      const b = document.createElement("button");
      b.type = "button"; b.className = "small"; b.textContent = "Replay";
      b.addEventListener("click", () => open(f.name));
      // The file itself, for Foxglove (File > Open local file) or anything
      // else that reads MCAP.
      const a = document.createElement("a");
      a.href = "/api/logs/" + encodeURIComponent(f.name);
      a.download = f.name;
      a.textContent = "Download for Foxglove";
      li.append(b, " ", a);
      return li;
    }));
  } catch (e) {
    ul.replaceChildren(item(e.status === 503
      ? "No recorder answers: start shoal with --record DIR to keep logs."
      : "Cannot list the logs: " + e.message));
  }
}

function item(text) {
  const li = document.createElement("li");
  li.textContent = text;
  return li;
}

async function open(name) {
  try {
    log = await api("GET", "/api/logs/" + encodeURIComponent(name) + "/timeline");
  } catch (e) {
    hooks.say("Cannot replay " + name + ": " + e.message, "bad");
    return;
  }
  const span = Math.max(0, log.end_s - log.start_s);
  $("replay").hidden = false;
  $("replay-name").textContent = name + (log.cut ? " (still being written or cut: " + log.cut + ")" : "");
  $("replay-time").max = span.toFixed(1);
  at = 0;
  $("replay-time").value = "0";
  setPlaying(false);
  render();
}

function setPlaying(on) {
  playing = on && !!log;
  lastNow = null;
  $("replay-play").textContent = playing ? "Pause" : "Play";
  $("replay-play").setAttribute("aria-pressed", String(playing));
}

// The last sample at or before time t (samples sorted by t_s), or null.
function before(samples, t) {
  let lo = 0, hi = samples ? samples.length - 1 : -1, best = -1;
  while (lo <= hi) {
    const mid = (lo + hi) >> 1;
    if (samples[mid].t_s <= t) { best = mid; lo = mid + 1; } else hi = mid - 1;
  }
  return best;
}

/// Advance a playing replay and draw it; called every frame.
export function tick(now) {
  if (!log) return;
  if (playing) {
    if (lastNow !== null) at += (now - lastNow) / 1000 * Number($("replay-speed").value);
    lastNow = now;
    const span = log.end_s - log.start_s;
    if (at >= span) { at = span; setPlaying(false); }
    $("replay-time").value = at.toFixed(1);
  }
  render();
}

function render() {
  if (!log) return;
  const t = log.start_s + at;
  const fish = new Map();
  for (const [id, track] of Object.entries(log.twin)) {
    const i = before(track, t);
    if (i < 0) continue;
    const trail = [];
    for (let j = i; j >= 0 && track[j].t_s >= t - TRAIL_S; j--) trail.push([track[j].x_m, track[j].y_m]);
    const seen = log.observed[id], k = before(seen, t);
    fish.set(Number(id), {
      id: Number(id), twin: track[i], trail: trail.reverse(), stale: false,
      observed: k >= 0 && t - seen[k].t_s < 1 ? seen[k] : null,
    });
  }
  drawTank(fish, null, null, null, $("replay-tank"));
  $("replay-tank").dataset.fish = String(fish.size);
  $("replay-clock").textContent = at.toFixed(1) + " s of " + (log.end_s - log.start_s).toFixed(1) + " s · " +
    new Date(t * 1000).toLocaleTimeString();
  // Each mission as it stood at t.
  const now = new Map();
  for (const u of log.missions) { if (u.t_s > t) break; now.set(u.mission.id, u.mission); }
  const rows = [...now.values()].reverse().slice(0, 12).map((m) =>
    "Fish " + m.fish + ": " + hooks.describe(m) + " " + m.state + (m.reason ? " (" + m.reason + ")" : ""));
  const ul = $("replay-missions");
  const text = rows.join("\n");
  if (ul.dataset.text !== text) {
    ul.dataset.text = text;
    ul.replaceChildren(...(rows.length ? rows : ["no mission yet"]).map(item));
  }
}

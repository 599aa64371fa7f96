// The fleet list: one entry per fish, kept (not rebuilt) as the data changes,
// so a click is never lost to a re-render; each entry can be reached by
// keyboard and selects its fish for the plots and for commands.
//
// What an entry shows, and how much to believe it: the link's health in
// words and colour (thresholds in health.js), the twin's freshness, where
// the fish is (or that it is outside the tank), its battery and mission.

import { linkHealth, recentCount, twinFreshness, outside } from "./health.js";
import { tank } from "./tank.js";

const entries = new Map();     // fish id -> {li, name, state, facts, warn, mission}

function fmt(v, digits, unit) {
  return (v === null || v === undefined || Number.isNaN(v)) ? "–" : v.toFixed(digits) + unit;
}

function set(el, text) { if (el.textContent !== text) el.textContent = text; }

function make(id, onSelect) {
  const li = document.createElement("li");
  li.dataset.fish = id;
  li.tabIndex = 0;
  li.setAttribute("role", "button");
  const parts = {};
  for (const [k, tag] of [["name", "span"], ["state", "span"], ["facts", "div"], ["warn", "div"], ["mission", "div"]]) {
    parts[k] = document.createElement(tag);
    parts[k].className = k;
    li.append(parts[k]);
  }
  parts.name.textContent = "Fish " + id;
  parts.mission.dataset.fishMission = id;
  li.addEventListener("click", () => onSelect(id));
  li.addEventListener("keydown", (ev) => {
    if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); onSelect(id); }
  });
  return { li, ...parts };
}

/// `fish`: id -> the page's record of it; `currentMission(id)` the mission
/// running or queued; `describe(m)` a mission in words; `live` whether the
/// stream is up; `nowS` the page's clock (performance.now, in s).
export function renderFleet(fish, selected, currentMission, describe, live, nowS, onSelect) {
  const ul = document.getElementById("fleet");
  const ids = [...fish.keys()].sort((a, b) => a - b);
  if (ids.length === 0) return;
  ul.querySelector(".empty")?.remove();
  for (const id of ids) {
    let e = entries.get(id);
    if (!e) {
      e = make(id, onSelect);
      entries.set(id, e);
      const after = [...ul.children].find((li) => Number(li.dataset.fish) > id);
      ul.insertBefore(e.li, after || null);
    }
    const f = fish.get(id);
    const s = f.summary || {};
    const link = s.link || {};
    // Heard-ago runs on between reports: a bridge gone quiet ages too.
    const heard = f.linkHeardS === null ? link : { ...link, heard_ago_s: nowS - f.linkHeardS };
    const health = linkHealth(heard, recentCount(f.crcSamples, nowS), live);
    e.li.dataset.link = link.state || "unknown";
    e.li.dataset.health = health.level;
    e.li.classList.toggle("selected", id === selected);
    e.li.setAttribute("aria-pressed", String(id === selected));
    // Without the stream, the link's state is only what was last heard.
    set(e.state, (live ? "" : "last: ") + (link.state === "up" ? "link up" : "link " + (link.state || "?")));
    e.state.className = "state " + health.level;
    if (link.reason) e.state.title = link.reason;

    const twin = twinFreshness(f.twin, f.twinReceivedS, nowS, live);
    f.stale = twin.state === "stale" || !live;
    e.li.dataset.twin = twin.state;
    const t = f.twin;
    const battery = f.telemetry ? f.telemetry.battery_v : s.battery_v;
    const facts = [
      "battery " + fmt(battery, 2, " V"),
      "loss " + (link.packet_loss === undefined ? "–" : (100 * link.packet_loss).toFixed(1) + " %"),
      "crc " + (link.crc_errors ?? "–"),
      t ? "(" + t.x_m.toFixed(2) + ", " + t.y_m.toFixed(2) + ") m" : "",
      t ? fmt(t.speed_m_s, 2, " m/s") : "",
      twin.words,
      // The twin's own uncertainty once the tracker corrects it (2 sigma).
      t && t.estimate ? "twin \u00b1" + (2000 * Math.max(t.estimate.sd_x_m, t.estimate.sd_y_m)).toFixed(0) + " mm"
        : t ? "twin open loop" : "",
      // How far the twin is from the camera's fish right now.
      t && f.observed ? "vs camera " + (1000 * Math.hypot(t.x_m - f.observed.x_m, t.y_m - f.observed.y_m)).toFixed(0) + " mm" : "",
    ].filter(Boolean);
    // The spans are kept and their text changed: a span replaced between
    // the press and the release of a click loses the click (seen: 1 in 20).
    while (e.facts.children.length < facts.length) e.facts.append(document.createElement("span"));
    while (e.facts.children.length > facts.length) e.facts.lastChild.remove();
    facts.forEach((x, i) => set(e.facts.children[i], x));
    // Warnings in words: the link's, the twin's, the fish's place.
    const at = t ? [t.x_m, t.y_m] : f.observed ? [f.observed.x_m, f.observed.y_m] : null;
    const warnings = [...health.words];
    if (twin.state === "stale" || twin.state === "predicted") warnings.push(twin.words);
    const off = at && outside(at[0], at[1], tank.lengthM, tank.widthM);
    if (off) warnings.push(off);
    set(e.warn, warnings.join("; "));
    // The line is kept when empty: an entry that changed height under the
    // pointer would take the click meant for its neighbour.
    e.warn.className = "warn " + (off ? "bad" : health.level === "ok" ? "warn" : health.level);

    const m = currentMission(id);
    set(e.mission, m ? m.state + ": " + describe(m) + " (" + m.id + ")" : "no mission");
  }
}

// Driving by hand: keyboard or gamepad teleoperation of one fish, with a
// dead-man on both sides.
//
// While a drive key or the stick is held, the page sends a `drive` mission
// (POST /api/fish/{id}/missions, kind "drive") every RENEW_MS; the missions
// service renews the same mission in place and sends the radio a command only
// when the gait changes. Let go and the page sends a stop at once; if the page
// cannot (the tab closed, the network went), the server's lease (0.5 s,
// DRIVE_LEASE_S) stops the fish anyway.
//
// Keys (when "Drive" is on and no text field has the focus):
//   W or ArrowUp     swim (at the strength set on the slider)
//   A / D, ← / →     steer left / right while swimming (bias)
//   Q / E            a 20° turn left / right (a turn mission)
//   Space or Escape  stop
// Gamepad (the first one): left stick up to swim (how far = how strong),
// left or right to steer; button A (0) stops.

export const RENEW_MS = 200;          // 5 Hz: well inside the radio's command budget
const STEER_DEG = 30;                 // bias at full steer (a 0.4-0.5 m radius)
const AMPLITUDE_DEG = 30;
const DEADZONE = 0.15;                // of a stick's travel

const held = new Set();
let enabled = false;
let lastSent = 0, lastKey = "", driving = false, warned = false;
let hooks = null;

/// `hooks`: {fishId() -> id or null, send(mission) -> Promise, show(text, kind)}.
export function setupDrive(h) {
  hooks = h;
  const toggle = document.getElementById("drive-toggle");
  toggle.addEventListener("click", () => {
    setEnabled(!enabled);
    // Keys go to the page, not to this button (Space would press it again).
    toggle.blur();
  });
  window.addEventListener("keydown", (ev) => {
    if (!enabled || typing(ev)) return;
    const k = key(ev);
    if (!k) return;
    ev.preventDefault();
    if (k === "stop") { held.clear(); release("stopped by key"); return; }
    if (k === "turn-left" || k === "turn-right") {
      if (!ev.repeat) hooks.send({ kind: "turn", direction: k === "turn-left" ? "left" : "right", angle_deg: 20 });
      return;
    }
    held.add(k);
    tick(performance.now());
  });
  window.addEventListener("keyup", (ev) => {
    const k = key(ev);
    if (!k || !held.has(k)) return;
    held.delete(k);
    tick(performance.now());
  });
  // A tab that loses the focus cannot see keys come up: let go.
  window.addEventListener("blur", () => { if (held.size) { held.clear(); tick(performance.now()); } });
}

function setEnabled(on) {
  enabled = on;
  const toggle = document.getElementById("drive-toggle");
  toggle.setAttribute("aria-pressed", String(on));
  toggle.textContent = on ? "Drive: on (W A S D, Q E, Space)" : "Drive by keyboard or gamepad: off";
  if (!on) { held.clear(); if (driving) release("drive switched off"); }
  show();
}

function typing(ev) {
  const t = ev.target;
  return t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA");
}

function key(ev) {
  switch (ev.key) {
    case "w": case "W": case "ArrowUp": return "forward";
    case "a": case "A": case "ArrowLeft": return "left";
    case "d": case "D": case "ArrowRight": return "right";
    case "q": case "Q": return "turn-left";
    case "e": case "E": return "turn-right";
    case " ": case "Escape": case "s": case "S": case "ArrowDown": return "stop";
    default: return null;
  }
}

function strength() {
  return Number(document.getElementById("drive-strength").value) / 100;
}

/// What the operator asks for now: {frequency_hz, bias_deg}, or null (nothing held).
function wanted() {
  const pad = gamepad();
  if (pad) return pad;
  if (!held.has("forward")) return null;
  const steer = (held.has("left") ? 1 : 0) - (held.has("right") ? 1 : 0);
  return { s: strength(), steer };
}

function gamepad() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  const p = pads && [...pads].find((g) => g && g.connected);
  if (!p || !enabled) return null;
  if (p.buttons[0] && p.buttons[0].pressed) { held.clear(); return null; }
  const x = p.axes[0] || 0, y = -(p.axes[1] || 0);
  if (y < DEADZONE) return null;
  return { s: Math.min(1, y), steer: Math.abs(x) < DEADZONE ? 0 : -x };
}

function mission(w) {
  // Strength 0..1: 1 to 3.5 Hz (the servo's limit).
  const f = Math.round((1 + 2.5 * w.s) * 10) / 10;
  return { kind: "drive", frequency_hz: f, amplitude_deg: AMPLITUDE_DEG, bias_deg: Math.round(STEER_DEG * w.steer) };
}

/// Called every frame: renews the drive while input is held, stops on release.
export function tick(now) {
  if (!hooks || !enabled) return;
  const w = wanted();
  if (!w) { warned = false; if (driving) release("let go"); return; }
  const m = mission(w);
  const k = JSON.stringify(m);
  // Renew on time, or at once (but not faster than 10 Hz) when the input changed.
  if (now - lastSent < RENEW_MS && !(k !== lastKey && now - lastSent > RENEW_MS / 2)) return;
  lastSent = now; lastKey = k;
  const id = hooks.fishId();
  if (id === null) {
    if (!warned) hooks.show("Pick one fish to drive (not All fish).", "bad");
    warned = true;
    return;
  }
  driving = true;
  hooks.send(m).catch(() => {});
  show(m, id);
}

function release(why) {
  driving = false; lastKey = "";
  hooks.send({ kind: "stop" }).catch(() => {});
  show(null, null, why);
}

function show(m, id, why) {
  const out = document.getElementById("drive-state");
  if (!enabled) { out.textContent = ""; out.className = "feedback"; return; }
  if (m) {
    out.textContent = "DRIVING Fish " + id + ": " + m.frequency_hz + " Hz" + (m.bias_deg ? ", steer " + (m.bias_deg > 0 ? "left " : "right ") + Math.abs(m.bias_deg) + "°" : "");
    out.className = "feedback driving";
  } else {
    out.textContent = why ? "Not driving (" + why + "): hold W or push the stick" : "Hold W or push the stick to swim";
    out.className = "feedback info";
  }
}

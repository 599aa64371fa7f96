// Camera calibration on a still frame: take the tracker's latest frame, click
// the tank's corners (then its mid-walls and middle, to check the fit and fit
// the lens), have the gateway fit it (the same code `shoal track` runs), and
// download the file `shoal track --calibration` reads (docs/tracking.md).
"use strict";

import { api, auth, ApiError } from "./api.js";

const $ = (id) => document.getElementById(id);

/// The tank points to click, in order: the corners (the four a calibration
/// needs), then the mid-walls and the middle (to check it and fit the lens).
export function tankPoints(lengthM, widthM) {
  const L = lengthM, W = widthM;
  return [
    ["corner (0, 0)", [0, 0]], ["corner (" + L + ", 0)", [L, 0]],
    ["corner (" + L + ", " + W + ")", [L, W]], ["corner (0, " + W + ")", [0, W]],
    ["middle of the wall y = 0", [L / 2, 0]], ["middle of the wall x = " + L, [L, W / 2]],
    ["middle of the wall y = " + W, [L / 2, W]], ["middle of the wall x = 0", [0, W / 2]],
    ["middle of the tank", [L / 2, W / 2]],
  ];
}

/// The calibration as `shoal track --calibration` reads it (TOML).
export function calibrationToml(cal) {
  const n = (v) => (Number.isInteger(v) ? v.toFixed(1) : String(Math.round(v * 1e4) / 1e4));
  let out = "# shoal track calibration, clicked on the dashboard\nimage_px = [" + cal.image_px.join(", ") + "]\n";
  for (const p of cal.points) {
    out += "\n[[points]]\npx = [" + p.px.map(n).join(", ") + "]\ntank_m = [" + p.tank_m.map(n).join(", ") + "]\n";
  }
  return out;
}

const state = { image: null, points: [], next: 0, tank: [2, 1], fit: null };

function draw() {
  const c = $("cal-image"), img = state.image;
  if (!img) return;
  const ctx = c.getContext("2d");
  ctx.drawImage(img, 0, 0, c.width, c.height);
  const k = c.width / img.naturalWidth;
  ctx.lineWidth = 2;
  state.points.forEach((p, i) => {
    const [x, y] = [p.px[0] * k, p.px[1] * k];
    ctx.strokeStyle = "#ff2bd6";
    ctx.beginPath(); ctx.moveTo(x - 8, y); ctx.lineTo(x + 8, y); ctx.moveTo(x, y - 8); ctx.lineTo(x, y + 8); ctx.stroke();
    ctx.fillStyle = "#ff2bd6";
    ctx.fillText(String(i + 1), x + 6, y - 6);
  });
}

function list() {
  const names = tankPoints(state.tank[0], state.tank[1]);
  const ol = $("cal-points");
  ol.replaceChildren(...state.points.map((p, i) => {
    const li = document.createElement("li");
    const r = state.fit && state.fit.residual_mm[i];
    li.textContent = p.name + ": (" + p.px.map((v) => v.toFixed(1)).join(", ") + ") px" +
      (r === undefined || r === null ? "" : " · off by " + r.toFixed(1) + " mm");
    return li;
  }));
  const next = names[state.next];
  $("cal-next").textContent = next
    ? "Click " + next[0] + (state.next >= 4 ? " (optional: more points check the fit and fit the lens)" : "") + "."
    : "All nine points clicked: check the fit.";
  $("cal-fit").disabled = state.points.length < 4;
  const cal = calibration();
  const a = $("cal-download");
  a.hidden = state.points.length < 4;
  if (cal) a.href = "data:text/plain;charset=utf-8," + encodeURIComponent(calibrationToml(cal));
}

function calibration() {
  if (!state.image) return null;
  return {
    image_px: [state.image.naturalWidth, state.image.naturalHeight],
    points: state.points.map((p) => ({ px: p.px, tank_m: p.tank_m })),
  };
}

async function takeStill() {
  const out = $("cal-result");
  out.textContent = "Asking the tracker for a frame…";
  const headers = {};
  if (auth.token) headers["Authorization"] = "Bearer " + auth.token;
  let resp;
  try { resp = await fetch("/api/camera/still", { headers }); } catch (e) { out.textContent = "The gateway cannot be reached: " + e.message; return; }
  if (!resp.ok) {
    let words = resp.statusText;
    try { words = (await resp.json()).detail || words; } catch (_) {}
    out.textContent = "No still: " + words;
    return;
  }
  const url = URL.createObjectURL(await resp.blob());
  const img = new Image();
  img.onload = () => {
    state.image = img;
    state.points = []; state.next = 0; state.fit = null;
    const c = $("cal-image");
    c.width = Math.min(img.naturalWidth, c.parentElement.clientWidth || img.naturalWidth);
    c.height = Math.round(c.width * img.naturalHeight / img.naturalWidth);
    $("cal").hidden = false;
    out.textContent = "A " + img.naturalWidth + " × " + img.naturalHeight + " frame: click the points in order.";
    draw(); list();
  };
  img.onerror = () => { out.textContent = "The still could not be shown (" + resp.headers.get("Content-Type") + ", " + resp.headers.get("Content-Length") + " bytes)"; };
  img.src = url;
}

export function setupCalibration(tankSize) {
  $("cal-still").addEventListener("click", takeStill);
  $("cal-image").addEventListener("click", (ev) => {
    const names = tankPoints(state.tank[0], state.tank[1]);
    if (!state.image || state.next >= names.length) return;
    const c = $("cal-image"), r = c.getBoundingClientRect();
    const k = state.image.naturalWidth / r.width;
    const [name, tank_m] = names[state.next++];
    state.points.push({ name, tank_m, px: [(ev.clientX - r.left) * k, (ev.clientY - r.top) * k] });
    state.fit = null;
    draw(); list();
  });
  $("cal-skip").addEventListener("click", () => {
    if (state.next < tankPoints(1, 1).length) state.next++;
    list();
  });
  $("cal-undo").addEventListener("click", () => {
    const p = state.points.pop();
    if (p) state.next = tankPoints(state.tank[0], state.tank[1]).findIndex((n) => n[0] === p.name);
    state.fit = null;
    draw(); list();
  });
  $("cal-fit").addEventListener("click", async () => {
    const out = $("cal-result");
    try {
      const fit = await api("POST", "/api/camera/calibration", calibration());
      state.fit = fit;
      out.textContent = "Fits to " + fit.rms_mm.toFixed(1) + " mm rms, worst " + fit.max_mm.toFixed(1) + " mm, lens k1 " +
        fit.k1.toFixed(3) + (fit.exact ? " (4 points fit exactly: click more to check it)" : "") +
        ". Download the file for shoal track --calibration.";
    } catch (e) {
      out.textContent = e instanceof ApiError ? "Cannot fit: " + e.message : String(e);
    }
    list();
  });
  tankSize((l, w) => { state.tank = [l, w]; list(); });
}

// Live plots of the selected fish's twin: a time axis in seconds before now,
// y ticks at round values with the decimals they need, a legend per signal,
// heading unwrapped (a turn through 180 deg is a step, not a jump from +180
// to -180), pause, and a choice of window (10, 30 or 60 s).

import { fitCanvas, niceTicks, tickLabel, cssVar } from "./draw.js";

export const KEEP_S = 60;            // seconds of history kept per fish

export const view = { windowS: 10, pausedAt: null };

/// Add a twin state to a fish's series, unwrapping the heading.
export function record(f, twin, nowS) {
  let heading = twin.heading_deg;
  const last = f.series[f.series.length - 1];
  if (last) {
    const d = ((((heading - last.heading) % 360) + 540) % 360) - 180;   // the short way round
    heading = last.heading + d;
  }
  f.series.push({ t: nowS, servo: twin.servo_deg, phi: twin.phi_deg, speed: twin.speed_m_s, heading });
  while (f.series.length && f.series[0].t < nowS - KEEP_S) f.series.shift();
}

function plot(canvas, series, lines, nowS) {
  const { ctx, w: W, h: H } = fitCanvas(canvas);
  const left = 44, bottom = 18, top = 16, right = 6;
  ctx.clearRect(0, 0, W, H);
  ctx.font = "12px system-ui, sans-serif";
  const dim = cssVar("--dim"), grid = cssVar("--line");
  const t1 = view.pausedAt ?? nowS, t0 = t1 - view.windowS;
  const shown = series.filter((p) => p.t >= t0 && p.t <= t1);
  if (shown.length < 2) {
    ctx.fillStyle = dim; ctx.fillText("no twin data in this window", left, 30);
    return;
  }
  let lo = Infinity, hi = -Infinity;
  for (const p of shown) for (const l of lines) { lo = Math.min(lo, p[l.key]); hi = Math.max(hi, p[l.key]); }
  // The least span shown, so that noise is not blown up to full height.
  const least = lines[0].minSpan;
  if (hi - lo < least) { const mid = (hi + lo) / 2; lo = mid - least / 2; hi = mid + least / 2; }
  const pad = (hi - lo) * 0.08; lo -= pad; hi += pad;
  const X = (t) => left + (t - t0) / view.windowS * (W - left - right);
  const Y = (v) => top + (hi - v) / (hi - lo) * (H - top - bottom);
  // y grid and labels
  const yt = niceTicks(lo, hi, 3);
  ctx.strokeStyle = grid; ctx.lineWidth = 1; ctx.fillStyle = dim; ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (const v of yt.ticks) {
    ctx.beginPath(); ctx.moveTo(left, Y(v)); ctx.lineTo(W - right, Y(v)); ctx.stroke();
    ctx.fillText(tickLabel(v, yt.step), left - 4, Y(v));
  }
  // time axis: seconds before now (or before the pause)
  const xt = niceTicks(-view.windowS, 0, 5);
  ctx.textAlign = "center"; ctx.textBaseline = "alphabetic";
  for (const v of xt.ticks) {
    const x = X(t1 + v);
    ctx.beginPath(); ctx.moveTo(x, H - bottom); ctx.lineTo(x, H - bottom + 3); ctx.stroke();
    // The last label ends at the edge rather than past it.
    ctx.textAlign = v === 0 ? "right" : "center";
    ctx.fillText(v === 0 ? (view.pausedAt ? "paused" : "now") : tickLabel(v, xt.step) + " s", v === 0 ? W - right : x, H - 3);
  }
  ctx.save();
  ctx.beginPath(); ctx.rect(left, top, W - left - right, H - top - bottom); ctx.clip();
  for (const l of lines) {
    ctx.strokeStyle = cssVar(l.color); ctx.lineWidth = 2; ctx.beginPath();
    shown.forEach((p, i) => { const x = X(p.t), y = Y(p[l.key]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
  }
  ctx.restore();
  // legend, top right: a swatch and the signal's name and unit
  ctx.textAlign = "right"; ctx.textBaseline = "top";
  let x = W - right;
  for (const l of [...lines].reverse()) {
    ctx.fillStyle = dim; ctx.fillText(l.label, x, 1);
    x -= ctx.measureText(l.label).width + 4;
    ctx.fillStyle = cssVar(l.color); ctx.fillRect(x - 10, 4, 10, 6);
    x -= 18;
  }
  ctx.textAlign = "left";
}

export function drawPlots(f, nowS) {
  const s = f ? f.series : [];
  plot(document.getElementById("plot-angles"), s, [
    { key: "servo", color: "--body", label: "servo (°)", minSpan: 10 },
    { key: "phi", color: "--tail", label: "Φ (°)", minSpan: 10 },
  ], nowS);
  plot(document.getElementById("plot-speed"), s, [
    { key: "speed", color: "--ok", label: "speed (m/s)", minSpan: 0.02 },
  ], nowS);
  plot(document.getElementById("plot-heading"), s, [
    { key: "heading", color: "--obs", label: "heading, unwrapped (°)", minSpan: 10 },
  ], nowS);
}

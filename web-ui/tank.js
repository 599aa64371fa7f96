// The tank from above: the walls and the fence's margin, every fish's twin
// (head, active body, compliant tail), the camera's pose, trails, the goto
// point and the predicted path of the mission being edited.
//
// Nothing is silently left out: a fish outside the tank is drawn at the edge
// of the view with a warning; a fish whose data is stale is drawn faded and
// labelled so.

import { fitCanvas, cssVar } from "./draw.js";
import { outside } from "./health.js";

export const tank = { lengthM: 2.0, widthM: 1.0, marginM: 0.03 };
const canvas = document.getElementById("tank");

/// Set the tank's size (from GET /api/config); the canvas keeps its aspect.
export function setTank(lengthM, widthM, marginM) {
  tank.lengthM = lengthM; tank.widthM = widthM;
  if (marginM !== undefined) tank.marginM = marginM;
  for (const c of document.querySelectorAll("canvas.tank")) c.style.aspectRatio = lengthM + " / " + widthM;
}

/// Tank metres of a click on the canvas.
export function metresAt(ev) {
  const r = canvas.getBoundingClientRect();
  return [(ev.clientX - r.left) / r.width * tank.lengthM, (1 - (ev.clientY - r.top) / r.height) * tank.widthM];
}

/// Draw `fish` (id -> {id, twin, observed, trail, stale}) on `target` (the
/// live tank, or the replay's).
/// `plans`: the plans of the missions running now ({path, end}, in tank
/// metres), drawn thin under the fish so the twin is seen following its plan.
export function drawTank(fish, selected, gotoPoint, prediction, target = canvas, plans = []) {
  const { ctx, w: W, h: H } = fitCanvas(target);
  const toPx = (x, y) => [x / tank.lengthM * W, (1 - y / tank.widthM) * H];
  const pxPerM = W / tank.lengthM;
  // A point of the view, clamped to its edge if off it.
  const inView = (x, y) => {
    const [px, py] = toPx(x, y);
    return [Math.min(Math.max(px, 8), W - 8), Math.min(Math.max(py, 8), H - 8)];
  };
  const polyline = (pts) => {
    ctx.beginPath();
    pts.forEach((p, i) => { const [x, y] = toPx(p[0], p[1]); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
  };
  ctx.clearRect(0, 0, W, H);
  ctx.fillStyle = cssVar("--water"); ctx.fillRect(0, 0, W, H);
  // Grid every 0.25 m, and the fence's margin inside the walls.
  ctx.strokeStyle = cssVar("--grid"); ctx.lineWidth = 1; ctx.setLineDash([]);
  for (let x = 0.25; x < tank.lengthM; x += 0.25) { const [px] = toPx(x, 0); ctx.beginPath(); ctx.moveTo(px, 0); ctx.lineTo(px, H); ctx.stroke(); }
  for (let y = 0.25; y < tank.widthM; y += 0.25) { const [, py] = toPx(0, y); ctx.beginPath(); ctx.moveTo(0, py); ctx.lineTo(W, py); ctx.stroke(); }
  const m = tank.marginM * pxPerM;
  ctx.strokeStyle = cssVar("--warn"); ctx.setLineDash([6, 6]);
  ctx.strokeRect(m, m, W - 2 * m, H - 2 * m);
  ctx.setLineDash([]);
  ctx.fillStyle = cssVar("--dim"); ctx.font = "12px system-ui, sans-serif";
  ctx.fillText("0", 4, H - 6);
  ctx.fillText(tank.lengthM + " m", W - 34, H - 6);
  ctx.fillText(tank.widthM + " m", 4, 16);

  for (const plan of plans) drawPlan(ctx, toPx, plan);
  if (prediction) drawPrediction(ctx, toPx, prediction);
  if (gotoPoint) {
    const [gx, gy] = toPx(gotoPoint[0], gotoPoint[1]);
    ctx.fillStyle = cssVar("--goto"); ctx.beginPath(); ctx.arc(gx, gy, 6, 0, 2 * Math.PI); ctx.fill();
  }
  for (const f of fish.values()) {
    ctx.globalAlpha = f.stale ? 0.45 : 1;
    if (f.trail.length > 1) {
      ctx.strokeStyle = cssVar("--trail"); ctx.lineWidth = 2;
      polyline(f.trail);
    }
    if (f.observed) {
      const o = f.observed, [ox, oy] = inView(o.x_m, o.y_m), h = o.heading_deg * Math.PI / 180;
      ctx.strokeStyle = cssVar("--obs"); ctx.lineWidth = 2; ctx.setLineDash([4, 3]);
      ctx.beginPath(); ctx.arc(ox, oy, 10, 0, 2 * Math.PI); ctx.stroke();
      ctx.beginPath(); ctx.moveTo(ox, oy); ctx.lineTo(ox + 22 * Math.cos(h), oy - 22 * Math.sin(h)); ctx.stroke();
      ctx.setLineDash([]);
    }
    const t = f.twin;
    const at = t ? [t.x_m, t.y_m] : f.observed ? [f.observed.x_m, f.observed.y_m] : null;
    if (!at) continue;
    const off = outside(at[0], at[1], tank.lengthM, tank.widthM);
    let label = "Fish " + f.id + (f.stale ? " (stale)" : "");
    if (off) {
      // Off the view: a warning marker at the edge, pointing the way.
      const [ex, ey] = inView(at[0], at[1]);
      ctx.fillStyle = cssVar("--bad");
      ctx.beginPath(); ctx.moveTo(ex, ey - 9); ctx.lineTo(ex + 8, ey + 6); ctx.lineTo(ex - 8, ey + 6); ctx.closePath(); ctx.fill();
      ctx.fillStyle = cssVar("--text"); ctx.font = "bold 13px system-ui, sans-serif";
      ctx.textAlign = ex > W / 2 ? "right" : "left";
      ctx.fillText(label + " " + off, ex + (ex > W / 2 ? -12 : 12), Math.min(Math.max(ey, 20), H - 10));
      ctx.textAlign = "left";
      ctx.globalAlpha = 1;
      continue;
    }
    if (t && t.midline_m && t.midline_m.length >= 2) {
      const mid = t.midline_m, n = mid.length;
      // Midline: nose, O' (head), active-body joints, then the tail's 4 PRBM points.
      const tailStart = Math.max(1, n - 5);
      ctx.lineCap = "round"; ctx.lineJoin = "round";
      ctx.strokeStyle = cssVar("--head"); ctx.lineWidth = 9; polyline(mid.slice(0, 2));
      ctx.strokeStyle = cssVar("--body"); ctx.lineWidth = 7; polyline(mid.slice(1, tailStart + 1));
      ctx.strokeStyle = cssVar("--tail"); ctx.lineWidth = 4; polyline(mid.slice(tailStart));
      // The estimator's 2-sigma ellipse of O' (at least a few pixels, so it
      // is seen; a twin running open loop has none).
      if (t.estimate) {
        const [hx, hy] = toPx(t.x_m, t.y_m);
        ctx.strokeStyle = cssVar("--obs"); ctx.lineWidth = 1;
        ctx.beginPath();
        ctx.ellipse(hx, hy, Math.max(3, 2 * t.estimate.sd_x_m * pxPerM), Math.max(3, 2 * t.estimate.sd_y_m * pxPerM), 0, 0, 2 * Math.PI);
        ctx.stroke();
      }
    }
    const [lx, ly] = toPx(at[0], at[1]);
    ctx.fillStyle = f.id === selected ? cssVar("--text") : cssVar("--dim");
    ctx.font = "bold 14px system-ui, sans-serif";
    ctx.fillText(label, Math.min(lx + 8, W - 90), Math.max(ly - 8, 14));
    ctx.globalAlpha = 1;
  }
}

// A running mission's plan: where the planner predicted the fish would go,
// and where it would come to rest.
function drawPlan(ctx, toPx, plan) {
  ctx.strokeStyle = cssVar("--dim"); ctx.lineWidth = 1.5; ctx.setLineDash([3, 4]);
  ctx.beginPath();
  plan.path.forEach((q, i) => { const [x, y] = toPx(q.x_m, q.y_m); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
  ctx.stroke();
  ctx.setLineDash([]);
  const [ex, ey] = toPx(plan.end.x_m, plan.end.y_m);
  ctx.beginPath(); ctx.arc(ex, ey, 4, 0, 2 * Math.PI); ctx.stroke();
}

// The twin's prediction of the mission being edited: its path (green if it
// fits, amber if the fence cuts it short, red if refused), where it ends,
// and the first wall contact.
function drawPrediction(ctx, toPx, p) {
  const verdict = p.fence ? p.fence.verdict : "fits";
  ctx.strokeStyle = cssVar(verdict === "fits" ? "--ok" : verdict === "cut_short" ? "--warn" : "--bad");
  ctx.lineWidth = 3; ctx.setLineDash([8, 5]);
  ctx.beginPath();
  p.path.forEach((q, i) => { const [x, y] = toPx(q.x_m, q.y_m); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
  ctx.stroke();
  ctx.setLineDash([]);
  const [ex, ey] = toPx(p.end.x_m, p.end.y_m);
  ctx.beginPath(); ctx.arc(ex, ey, 5, 0, 2 * Math.PI); ctx.stroke();
  if (p.first_contact) {
    const [cx, cy] = toPx(p.first_contact.x_m, p.first_contact.y_m);
    ctx.strokeStyle = cssVar("--bad"); ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(cx - 7, cy - 7); ctx.lineTo(cx + 7, cy + 7); ctx.moveTo(cx + 7, cy - 7); ctx.lineTo(cx - 7, cy + 7); ctx.stroke();
  }
}

// Canvas helpers shared by the tank and the plots.

/// Size the canvas's pixels to its size on screen (times the device's pixel
/// ratio) and return a context that draws in CSS pixels: text set at 12 px is
/// 12 px on a phone too (a fixed 1000 px canvas shrunk to 390 px drew 5 px
/// labels).
export function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, canvas.clientWidth), h = Math.max(1, canvas.clientHeight);
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w, h };
}

/// Ticks at 1, 2 or 5 times a power of ten, about `n` of them over [lo, hi].
export function niceTicks(lo, hi, n = 4) {
  const span = hi - lo;
  if (!(span > 0) || !Number.isFinite(span)) return { step: 1, ticks: [lo] };
  const raw = span / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((k) => k * p).find((s) => s >= raw) || 10 * p;
  const ticks = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) ticks.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return { step, ticks };
}

/// A tick's label with as many decimals as its step needs (0.005-0.014 reads
/// 0.006 / 0.010 / 0.014, not 0.01 / 0.01).
export function tickLabel(v, step) {
  const decimals = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  return v.toFixed(decimals);
}

/// A CSS custom property of the page (the theme's colours).
export function cssVar(name) {
  return getComputedStyle(document.documentElement).getPropertyValue(name).trim();
}

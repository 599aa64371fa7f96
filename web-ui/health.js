// How much to believe what the page shows: link health with thresholds (as
// QGroundControl's vehicle warnings have), and the freshness of each value.
// Pure functions of what was heard and when, so they are easy to check.

// Thresholds. The bridge reports each link every second and the twin
// publishes at 10-50 Hz, so a second of silence is already news.
export const LIMITS = {
  lossWarn: 0.05,        // share of frames lost (5 %: a retry or two per command)
  lossBad: 0.20,         // 20 %: commands start to fail after their retries
  heardWarnS: 1.5,       // s since the bridge last heard the fish
  heardBadS: 3.0,
  crcWindowS: 10,        // CRC errors counted over this window...
  crcWarn: 3,            // ...a few are radio noise, more is a failing link
  twinStaleS: 1.0,       // s without a twin state
  observedStaleS: 1.0,   // s without a camera pose
  trackerSilentS: 3.0,   // s without the camera tracker's status (it says once a second)
  trackerSlowFps: 10,    // frames per second below which the camera's poses lag
};

const rank = { ok: 0, warn: 1, bad: 2 };
const worse = (a, b) => (rank[b] > rank[a] ? b : a);

/// The link's level ("ok", "warn", "bad") and its words, worst first.
/// `link` is the gateway's LinkSummary (or the stream's LinkStatus with
/// packet_loss filled in); `crcRecent` the CRC errors of the last window;
/// `liveStream` whether the page still hears the gateway at all.
export function linkHealth(link, crcRecent, liveStream) {
  if (!liveStream) return { level: "bad", words: ["no live stream: last known"] };
  if (!link || !link.state) return { level: "warn", words: ["link not reported yet"] };
  let level = "ok";
  const words = [];
  if (link.state !== "up") {
    level = "bad";
    words.push("link " + link.state + (link.reason ? ": " + link.reason : ""));
  }
  const loss = link.packet_loss;
  if (loss >= LIMITS.lossBad) { level = worse(level, "bad"); words.push((100 * loss).toFixed(1) + " % loss"); }
  else if (loss >= LIMITS.lossWarn) { level = worse(level, "warn"); words.push((100 * loss).toFixed(1) + " % loss"); }
  const ago = link.heard_ago_s;
  if (ago !== null && ago !== undefined) {
    if (ago >= LIMITS.heardBadS) { level = worse(level, "bad"); words.push("not heard for " + ago.toFixed(0) + " s"); }
    else if (ago >= LIMITS.heardWarnS) { level = worse(level, "warn"); words.push("heard " + ago.toFixed(1) + " s ago"); }
  }
  if (crcRecent >= LIMITS.crcWarn) { level = worse(level, "warn"); words.push(crcRecent + " CRC errors in " + LIMITS.crcWindowS + " s"); }
  return { level, words };
}

/// CRC errors within the window, from (time, total) samples kept per fish.
export function recentCount(samples, nowS) {
  if (samples.length === 0) return 0;
  const start = nowS - LIMITS.crcWindowS;
  let base = samples[0][1];
  for (const [t, n] of samples) if (t < start) base = n;
  // A bridge restart starts its counters again.
  return Math.max(0, samples[samples.length - 1][1] - base);
}

/// How fresh the twin is: "live", "predicted" (the twin runs on the gait
/// generator: servo samples are missing) or "stale" (nothing for a while).
export function twinFreshness(twin, receivedS, nowS, liveStream) {
  if (!twin) return { state: "none", words: "no twin yet" };
  const age = nowS - receivedS;
  if (!liveStream || age > LIMITS.twinStaleS) {
    return { state: "stale", words: "twin " + (age < 10 ? age.toFixed(1) : age.toFixed(0)) + " s old" };
  }
  if (twin.source === "predicted") return { state: "predicted", words: "twin predicted: no servo samples" };
  return { state: "live", words: "twin live" };
}

/// Whether a point is in the tank, and where it is off it if not (words).
export function outside(x, y, lengthM, widthM) {
  const off = [];
  if (x < 0) off.push((-x).toFixed(2) + " m behind x = 0");
  if (x > lengthM) off.push((x - lengthM).toFixed(2) + " m past x = " + lengthM);
  if (y < 0) off.push((-y).toFixed(2) + " m below y = 0");
  if (y > widthM) off.push((y - widthM).toFixed(2) + " m past y = " + widthM);
  return off.length ? "outside the tank: " + off.join(", ") : null;
}

/// The camera tracker (`GET /api/tracker`, the stream's "tracker" events) in
/// a word: its level, its words and the fish it has lost. `status` is its
/// TrackerStatus, `ageS` how long ago it came; null: no tracker (the pill
/// stays hidden).
export function cameraHealth(status, ageS) {
  if (!status) return null;
  if (ageS > LIMITS.trackerSilentS) return { level: "bad", words: "camera silent for " + ageS.toFixed(0) + " s", lost: [] };
  if (status.ended) return { level: "bad", words: "camera stopped: " + status.ended, lost: [] };
  const lost = status.fish.filter((f) => f.state !== "tracked").map((f) => f.fish);
  let level = lost.length ? "warn" : "ok";
  const words = ["camera " + status.fps.toFixed(0) + " fps", status.latency_ms_p50.toFixed(0) + " ms"];
  if (status.fps < LIMITS.trackerSlowFps) { level = "warn"; words[0] += " (slow)"; }
  if (lost.length) words.push("lost: fish " + lost.join(", "));
  else words.push(status.fish.length + " tracked");
  if (status.calibration_rms_mm !== null && status.calibration_rms_mm !== undefined) {
    words.push("calibration " + status.calibration_rms_mm.toFixed(1) + " mm");
  }
  return { level, words: words.join(" · "), lost };
}

// The dashboard's pure parts, under Node's own test runner (no packages):
//   node --test web-ui/test/
import { test } from "node:test";
import assert from "node:assert/strict";
import { linkHealth, recentCount, twinFreshness, outside, cameraHealth, LIMITS } from "../health.js";
import { niceTicks, tickLabel } from "../draw.js";

const up = { state: "up", packet_loss: 0, heard_ago_s: 0.1 };

test("a healthy link is ok and says nothing", () => {
  assert.deepEqual(linkHealth(up, 0, true), { level: "ok", words: [] });
});

test("81.7 % loss beside LINK UP is bad, in words", () => {
  const h = linkHealth({ ...up, packet_loss: 0.817 }, 0, true);
  assert.equal(h.level, "bad");
  assert.deepEqual(h.words, ["81.7 % loss"]);
});

test("loss, silence and CRC errors each have a warning threshold", () => {
  assert.equal(linkHealth({ ...up, packet_loss: LIMITS.lossWarn }, 0, true).level, "warn");
  assert.equal(linkHealth({ ...up, heard_ago_s: 2 }, 0, true).level, "warn");
  assert.equal(linkHealth({ ...up, heard_ago_s: 5 }, 0, true).level, "bad");
  assert.equal(linkHealth(up, LIMITS.crcWarn, true).level, "warn");
});

test("without the live stream nothing is ok", () => {
  const h = linkHealth(up, 0, false);
  assert.equal(h.level, "bad");
  assert.match(h.words[0], /no live stream/);
});

test("a lost link says why", () => {
  const h = linkHealth({ ...up, state: "lost", reason: "no frame for 3 s" }, 0, true);
  assert.equal(h.level, "bad");
  assert.equal(h.words[0], "link lost: no frame for 3 s");
});

test("CRC errors are counted over the window only", () => {
  const s = [[0, 5], [5, 6], [12, 9], [19, 10]];
  assert.equal(recentCount(s, 20), 4);      // since t = 10: from 6 to 10
  assert.equal(recentCount([], 20), 0);
  assert.equal(recentCount([[0, 9], [15, 2]], 20), 0);   // the bridge restarted
});

test("the twin is stale after a second without a state, or with no stream", () => {
  const twin = { source: "confirmed" };
  assert.equal(twinFreshness(twin, 10, 10.5, true).state, "live");
  assert.equal(twinFreshness(twin, 10, 12, true).state, "stale");
  assert.equal(twinFreshness(twin, 10, 10.5, false).state, "stale");
  assert.equal(twinFreshness({ source: "predicted" }, 10, 10.5, true).state, "predicted");
  assert.equal(twinFreshness(null, 0, 1, true).state, "none");
});

test("outside the tank says where", () => {
  assert.equal(outside(1, 0.5, 2, 1), null);
  assert.equal(outside(2.4, 0.5, 2, 1), "outside the tank: 0.40 m past x = 2");
  assert.match(outside(-0.1, 1.2, 2, 1), /behind x = 0.*past y = 1/);
});

test("ticks are round and their labels carry the decimals they need", () => {
  const t = niceTicks(0.005, 0.014, 5);
  assert.equal(t.step, 0.002);
  const labels = t.ticks.map((v) => tickLabel(v, t.step));
  assert.deepEqual(labels, ["0.006", "0.008", "0.010", "0.012", "0.014"]);
  const h = niceTicks(-10, 0, 5);
  assert.deepEqual(h.ticks, [-10, -8, -6, -4, -2, 0]);
  assert.equal(tickLabel(-4, h.step), "-4");
});

test("the camera's pill: hidden without a tracker, its lost fish named, silent when it stops", () => {
  assert.equal(cameraHealth(null, 0), null);
  const status = { frames: 100, fps: 25, latency_ms_p50: 7.4, latency_ms_max: 12, dropped: 0, ended: null, t_s: 1,
    calibration_rms_mm: 0.42,
    fish: [{ fish: 1, state: "tracked", lost_frames: 0, quality: 0.9 }, { fish: 2, state: "lost", lost_frames: 14, quality: 0.8 }] };
  const h = cameraHealth(status, 0.5);
  assert.equal(h.level, "warn");
  assert.deepEqual(h.lost, [2]);
  assert.equal(h.words, "camera 25 fps · 7 ms · lost: fish 2 · calibration 0.4 mm");
  const ok = cameraHealth({ ...status, fish: [status.fish[0]] }, 0.5);
  assert.equal(ok.level, "ok");
  assert.match(ok.words, /1 tracked/);
  assert.equal(cameraHealth(status, 5).level, "bad");
  assert.match(cameraHealth({ ...status, ended: "the stream of frames ended" }, 0).words, /camera stopped/);
});

test("the calibration's points and its file", async () => {
  // calibrate.js imports api.js, which reads the page only when called.
  const { tankPoints, calibrationToml } = await import("../calibrate.js");
  const pts = tankPoints(2, 1);
  assert.equal(pts.length, 9);
  assert.deepEqual(pts[2][1], [2, 1]);
  assert.deepEqual(pts[8][1], [1, 0.5]);
  const toml = calibrationToml({ image_px: [1280, 720], points: [{ px: [63.25, 689], tank_m: [0, 0] }] });
  assert.match(toml, /image_px = \[1280, 720\]/);
  assert.match(toml, /\[\[points\]\]\npx = \[63.25, 689.0\]\ntank_m = \[0.0, 0.0\]/);
});

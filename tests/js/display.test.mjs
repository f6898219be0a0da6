// Pure display helpers of the pages: numbers, names, ranges and how a verdict is shown.
import { strict as assert } from "node:assert";
import { test } from "node:test";

import { estimateRange } from "../../static/js/drive.js";
import { chipParts, perMille, STATE_TEXT } from "../../static/js/pressure.js";
import { runText } from "../../static/js/reprocess.js";
import { BASIS, fileName, fmt, formMessage, fromInput, inputValue, plotText, VEHICLE_LABELS, VERDICT, when, wrapWords,
  zoneName } from "../../static/js/util.js";

test("a chip shows the server's state, deviation and reason, and judges nothing", () => {
  const verdict = { status: "warning", deviation_hz: -1.234, reason: "1.23 Hz below ..." };
  assert.deepEqual(chipParts("RR", verdict), { state: "warning", text: "RR low -1.23 Hz", title: "1.23 Hz below ..." });
  assert.deepEqual(chipParts("FL", { status: "ok", deviation_hz: 0.2, reason: null }),
    { state: "ok", text: "FL ok +0.20 Hz", title: "ok" });
  assert.equal(chipParts("FR", null).state, "unknown", "no verdict: unknown, not ok");
  assert.equal(chipParts("FR", { status: "uncalibrated", deviation_hz: null }).text, "FR not calibrated");
  assert.deepEqual(Object.keys(STATE_TEXT).sort(), Object.values(VERDICT).sort(), "a word for every state");
  assert.deepEqual(Object.values(BASIS), ["calibration", "other_wheels"]);
});

test("per mille to 0.1, signed, with no negative zero", () => {
  assert.equal(perMille(0.00123), "+1.2 ‰");
  assert.equal(perMille(-0.00049), "-0.5 ‰");
  assert.equal(perMille(-0.00001), "0.0 ‰");
});

test("numbers, times and names for files", () => {
  assert.equal(fmt(1.005, 1), "1.0");
  assert.equal(fmt(null), "—");
  assert.equal(fmt(Number.NaN), "—");
  assert.equal(when(null), "—");
  assert.equal(plotText("<b>&</b>"), "&lt;b&gt;&amp;&lt;/b&gt;");
  assert.equal(fileName({ vehicle: "Volvo V70 #1", drive: 7, plot: "resonance", wheel: "RR" }),
    "Volvo_V70_1-drive7-resonance-RR");
  assert.ok(fileName({ vehicle: "x".repeat(300), plot: "speed" }).length <= 120);
});

test("the resonance range holds every estimate and band, padded by at least 0.5 Hz", () => {
  const resonance = { wheels: { FL: { f_hz: [44.0, 45.0] }, RR: { f_hz: [43.0] } } };
  const bands = [{ y: [44.5, 46.0] }];
  assert.deepEqual(estimateRange(resonance, ["FL", "RR"], bands), { range: [42.5, 46.5] });
  const wide = { wheels: { FL: { f_hz: [0, 100] } } };
  assert.deepEqual(estimateRange(wide, ["FL"], []), { range: [-5, 105] }, "5 % of a wide range");
  assert.deepEqual(estimateRange({ wheels: { FL: { f_hz: [] } } }, ["FL"], []), {}, "nothing to show");
});

test("a reprocess run's line counts finished drives and says only what applies", () => {
  const run = { state: "running", total: 120, done: 38, failed: 2, in_flight: 4, cancelled: 0, remaining_s: 290 };
  assert.equal(runText(run), "Reprocessing: 40 of 120 drives done, 2 failed, 4 in flight, about 5 min left.");
  assert.equal(runText({ ...run, state: "done", done: 120, failed: 0, in_flight: 0, remaining_s: null }),
    "Reprocessed: 120 of 120 drives done.");
  assert.equal(runText({ state: "cancelling", total: 1, done: 0, failed: 0, in_flight: 1, cancelled: 0, remaining_s: null }),
    "Cancelled; finishing the drives in flight: 0 of 1 drive done, 1 in flight.");
  assert.equal(runText({ ...run, remaining_s: 30 }).endsWith("under a minute left."), true);
});

test("a campaign's numbers read as a person says them", async () => {
  const { duration, falseWarningText, outcomeRows, OUTCOME_TEXT } = await import("../../static/js/campaign.js");
  assert.equal(falseWarningText(0, 3, 0.9986), "0 in 3.00 h of nominal driving: at most 1.0 per hour (95 %)");
  assert.match(falseWarningText(0, 0, null), /no nominal driving/);
  assert.equal(duration(null), "—");
  assert.equal(duration(42.4), "42 s");
  assert.equal(duration(185), "3 min 05 s");
  const rows = outcomeRows({ drives: [{ drive_id: 7, label: "x", wheels: { RL: { class: "hit" }, FL: { class: "miss" } } }] });
  assert.deepEqual(rows.map((r) => [r.drive_id, r.wheel, r.class]), [[7, "RL", "hit"], [7, "FL", "miss"]]);
  assert.equal(Object.keys(OUTCOME_TEXT).length, 6, "a word for every class");
});

test("markers draw a line or a band, one label per time, at the bottom", async () => {
  const { markerMarks, markerText, withMarks } = await import("../../static/js/markers.js");
  const markers = [
    { id: 1, t_s: 120, end_s: null, kind: "pressure", wheel: "RL", pressure_kpa: 176, text: null },
    { id: 2, t_s: 120, end_s: null, kind: "pressure", wheel: "RR", pressure_kpa: 180, text: null },
    { id: 3, t_s: 300, end_s: 420, kind: "road", wheel: null, pressure_kpa: null, text: "gravel" },
  ];
  const { shapes, annotations } = markerMarks(markers, (t) => t + 1000);
  assert.deepEqual(shapes.map((s) => [s.type, s.x0, s.x1]), [["line", 1120, 1120], ["line", 1120, 1120], ["rect", 1300, 1420]]);
  assert.deepEqual(annotations.map((a) => [a.x, a.text, a.y, a.yanchor]),
    [[1120, "RL 176 kPa, RR 180 kPa", 0, "bottom"], [1300, "gravel", 0, "bottom"]]);
  assert.equal(markerText({ kind: "note", text: null }), "note");
  assert.equal(withMarks({ shapes: [1] }, { shapes: [2], annotations: [3] }).shapes.length, 2);
});

test("the operating curve puts the current settings apart and rates the others", async () => {
  const { curveTraces } = await import("../../static/js/campaign.js");
  const p = (threshold, current, median, fw, hours) => ({ threshold, allowance_scale: 1, current, hits: 3, lossy_wheels: 4,
    detection_rate: 0.75, median_detection_driving_s: median, false_warnings: fw, nominal_hours: hours,
    false_warnings_per_hour: hours ? fw / hours : null, false_warnings_per_hour_upper_95: 1.2 });
  const [others, now] = curveTraces({ points: [p(5, false, 12, 2, 4), p(10, true, 20, 0, 4), p(20, false, null, 0, 4)] });
  assert.deepEqual([others.x, others.y], [[12], [0.5]], "a setting that found nothing has no time: left out");
  assert.deepEqual([now.x, now.y, now.marker.symbol], [[20], [0], "star"]);
  assert.match(now.text[0], /3 of 4 found, 0 false \(≤ 1\.2\/h\)/);
});

test("times: stored in UTC, shown and taken on the browser's clock, which they name", () => {
  const zone = process.env.TZ;
  try {
    process.env.TZ = "UTC";
    assert.equal(when("2026-12-18T09:05:31.123"), "2026-12-18 09:05 UTC", "no offset from the API: UTC");
    process.env.TZ = "Europe/Stockholm";
    assert.equal(when("2026-12-18T09:05:31Z"), "2026-12-18 10:05 UTC+1");
    assert.equal(when("2026-07-01T09:05:00Z"), "2026-07-01 11:05 UTC+2", "summer time");
    assert.equal(inputValue("2026-12-18T09:05:31Z"), "2026-12-18T10:05");
    assert.equal(fromInput("2026-12-18T10:00"), "2026-12-18T09:00:00.000Z", "10:00 in Stockholm is 09:00Z");
    assert.equal(fromInput(""), null);
    process.env.TZ = "Asia/Kolkata";
    assert.equal(zoneName(new Date("2026-12-18T00:00:00Z")), "UTC+5:30");
  } finally {
    if (zone === undefined) delete process.env.TZ; else process.env.TZ = zone;
  }
});

test("words wrap into lines of a width, a long word alone", () => {
  assert.deepEqual(wrapWords("a bb ccc dddd", 6), ["a bb", "ccc", "dddd"]);
  assert.deepEqual(wrapWords("averyveryverylongword x", 5), ["averyveryverylongword", "x"]);
});

test("a refusal is said in the form's words: its labels, not the API's names", () => {
  const error = new Error("clock_period_s: Input should be less than or equal to 0.001");
  error.fields = [{ field: "clock_period_s", message: "Input should be less than or equal to 0.001" },
    { field: "channel_map.FL", message: "matches no channel" }, { field: "", message: "whole body" }];
  assert.equal(formMessage(error, VEHICLE_LABELS), "Clock period (µs): Input should be less than or equal to " +
    "0.001; Channels (FL): matches no channel; whole body");
  assert.equal(formMessage(new Error("plain"), VEHICLE_LABELS), "plain", "no fields: the sentence");
});

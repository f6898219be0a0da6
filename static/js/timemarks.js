// What a drive's time plots draw besides their data: gaps as gaps, stretches below the minimum
// speed as "stopped", the warnings' lines with one label per moment, and the words an empty plot
// shows instead of axes. Pure functions of the API's answers (node --test tests/js/).
import { fmt, VERDICT, WHEEL_COLORS, WHEELS } from "./util.js";

// A step this many times the series' usual one is a gap (app/drives/presenters.py GAP_STEPS):
// the server never averages across one, and the plots draw none across it.
export const GAP_STEPS = 3;
// Resonance blocks need this many tooth events a second (app/pipeline/wheel.py WheelConfig).
export const MIN_EVENT_RATE_HZ = 200;
// Each estimate is the spectrum of a block this long (app/pipeline/tracking.py TrackConfig).
export const BLOCK_S = 2;
export const BELOW_MINIMUM_SPEED = "below_minimum_speed";  // app/pipeline/events.py
const STOP_COLOR = "#5a6472";

// `x` and each of `ys` with a null between two samples a gap apart, which plotly draws as a gap.
export function withGaps(x, ys) {
  const n = x.length;
  const out = { x: [], ys: ys.map(() => []) };
  if (n < 3) return { x: x.slice(), ys: ys.map((y) => y.slice()) };
  const steps = [];
  for (let i = 1; i < n; i++) steps.push(x[i] - x[i - 1]);
  const usual = steps.slice().sort((a, b) => a - b)[Math.floor(steps.length / 2)];
  for (let i = 0; i < n; i++) {
    if (i > 0 && steps[i - 1] > GAP_STEPS * usual) {
      out.x.push(null);
      out.ys.forEach((y) => y.push(null));
    }
    out.x.push(x[i]);
    out.ys.forEach((y, j) => y.push(ys[j][i]));
  }
  return out;
}

// The stretches where the wheels were too slow to measure (stopped), merged over the wheels
// shown and across the short stretches between them: [{ start_s, end_s }], in time order.
export function stoppedStretches(drive, wheels, joinS = 1.0) {
  const spans = [];
  for (const w of wheels) {
    for (const d of drive.wheels[w]?.dropped || []) {
      if (d.reason === BELOW_MINIMUM_SPEED && d.start_s !== null && d.start_s !== undefined) {
        spans.push([d.start_s, d.end_s]);
      }
    }
  }
  spans.sort((a, b) => a[0] - b[0]);
  const merged = [];
  for (const [a, b] of spans) {
    const last = merged[merged.length - 1];
    if (last && a <= last.end_s + joinS) last.end_s = Math.max(last.end_s, b);
    else merged.push({ start_s: a, end_s: b });
  }
  return merged;
}

// A grey band over each stopped stretch, with its words written up the band.
export function stopMarks(stretches, x = (t) => t) {
  return {
    shapes: stretches.map((s) => ({ type: "rect", xref: "x", yref: "paper", x0: x(s.start_s), x1: x(s.end_s),
      y0: 0, y1: 1, fillcolor: STOP_COLOR, opacity: 0.12, line: { width: 0 }, layer: "below" })),
    annotations: stretches.map((s) => ({ x: x((s.start_s + s.end_s) / 2), xref: "x", yref: "paper", y: 0.5,
      showarrow: false, textangle: -90, text: "stopped / below minimum speed", font: { size: 10, color: STOP_COLOR },
      hovertext: `${fmt(s.start_s, 1)}-${fmt(s.end_s, 1)} s: too slow for the counter to time the teeth` })),
  };
}

// One label per moment: warnings within `joinS` of the first of a group share its label, which
// names all their wheels ("FL, FR, RL, RR low at 14.2-17.0 s"). Each wheel keeps its line.
export function warningGroups(assessment, joinS) {
  const raised = WHEELS.map((w) => [w, assessment.wheels?.[w]])
    .filter(([, v]) => v && v.status === VERDICT.warning && v.warning_at_s !== null && v.warning_at_s !== undefined)
    .map(([w, v]) => ({ wheel: w, t_s: v.warning_at_s }))
    .sort((a, b) => a.t_s - b.t_s);
  const groups = [];
  for (const r of raised) {
    const last = groups[groups.length - 1];
    if (last && r.t_s - last.t_s <= joinS) { last.wheels.push(r.wheel); last.last_s = r.t_s; }
    else groups.push({ t_s: r.t_s, last_s: r.t_s, wheels: [r.wheel] });
  }
  for (const g of groups) g.wheels.sort((a, b) => WHEELS.indexOf(a) - WHEELS.indexOf(b));
  return groups;
}

// The warnings' dashed lines and their labels, inside the plot's top edge, clear of its title.
export function warningMarks(assessment, x, spanS) {
  const groups = warningGroups(assessment, Math.max(1, 0.04 * spanS));
  const shapes = groups.flatMap((g) => g.wheels.map((w) => {
    const t = assessment.wheels[w].warning_at_s;
    return { type: "line", xref: "x", yref: "paper", x0: x(t), x1: x(t), y0: 0, y1: 1,
             line: { color: WHEEL_COLORS[w], width: 2, dash: "dash" } };
  }));
  const annotations = groups.map((g) => ({
    x: x(g.t_s), xref: "x", yref: "paper", y: 1, yanchor: "top", xanchor: "left", showarrow: false,
    bgcolor: "rgba(255,255,255,0.8)", font: { color: g.wheels.length === 1 ? WHEEL_COLORS[g.wheels[0]] : "#b42318" },
    text: `${g.wheels.join(", ")} low`,
    hovertext: g.last_s > g.t_s ? `warned at ${fmt(g.t_s, 1)}-${fmt(g.last_s, 1)} s` : `warned at ${fmt(g.t_s, 1)} s`,
  }));
  return { shapes, annotations };
}

// Why a drive has no resonance estimate, in the user's terms: too slow (an estimate needs
// MIN_EVENT_RATE_HZ tooth events a second), too short, or no estimate passed the checks.
export function whyNoEstimates(drive, vehicle, speed, wheels) {
  const failed = wheels.filter((w) => drive.wheels[w]?.error);
  if (failed.length === wheels.length && wheels.length) {
    return `No resonance estimates: processing failed on ${failed.join(", ")} (see Data quality below).`;
  }
  const radius = vehicle.effective_rolling_radius_m || vehicle.rolling_radius_m;
  const needKmh = (MIN_EVENT_RATE_HZ * 2 * Math.PI / vehicle.teeth) * radius * 3.6;
  let fastest = 0, fastS = 0;
  for (const w of wheels) {
    const s = speed?.wheels?.[w];
    if (!s) continue;
    let above = 0;
    for (let i = 0; i < s.speed_kmh.length; i++) {
      fastest = Math.max(fastest, s.speed_kmh[i]);
      if (i > 0 && s.speed_kmh[i] >= needKmh) above += s.t_s[i] - s.t_s[i - 1];
    }
    fastS = Math.max(fastS, above);
  }
  const need = `an estimate needs at least ${fmt(needKmh, 0)} km/h (${MIN_EVENT_RATE_HZ} tooth events a second ` +
    `on this ${vehicle.teeth}-tooth ring)`;
  if (fastest < needKmh) {
    return `No resonance estimates: too slow. ${cap(need)}; this drive never went faster than ${fmt(fastest, 0)} km/h.`;
  }
  if (fastS < 2 * BLOCK_S) {
    return `No resonance estimates: too short. ${cap(need)}, for ${2 * BLOCK_S} s or more; ` +
      `this drive spent ${fmt(fastS, 0)} s above it.`;
  }
  return "No resonance estimates: no estimate passed the checks (see Data quality below).";
}

const cap = (text) => text.charAt(0).toUpperCase() + text.slice(1);

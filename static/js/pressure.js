// How the pages say what a tire's state means: the assessment against the vehicle's active
// calibration (GET /api/drives/{id}/assessment, /api/vehicles/{id}/status), in words and colour.
import { el, fmt, VERDICT, WHEELS } from "./util.js";

// The assessment statuses, as the API names them, and what the pages call them.
export const STATE_TEXT = { ok: "ok", warning: "low", unknown: "unknown", uncalibrated: "not calibrated" };

export function wheelChip(wheel, verdict) {
  const state = verdict ? verdict.status : "unknown";
  const deviation = verdict && verdict.deviation_hz !== null && verdict.deviation_hz !== undefined
    ? ` ${verdict.deviation_hz >= 0 ? "+" : ""}${fmt(verdict.deviation_hz)} Hz` : "";
  const title = verdict && verdict.reason ? verdict.reason : STATE_TEXT[state];
  return el("span", { class: `chip state-${state}`, title, "data-wheel": wheel, "data-state": state },
    `${wheel} ${STATE_TEXT[state]}${deviation}`);
}

export function wheelChips(assessment) {
  return WHEELS.filter((w) => assessment.wheels[w]).map((w) => wheelChip(w, assessment.wheels[w]));
}

const RADIUS_HELP = "Wheel-radius comparison, eq. (5.2): how much faster this wheel or its diagonal " +
  "partner turns than at calibration, in per mille. A soft tire rolls on a smaller radius and turns " +
  "faster; the comparison cannot tell diagonal partners apart, so it only confirms the resonance.";

function perMille(fraction) {
  const value = Math.round(fraction * 1e4) / 10;  // 0.1 per mille; no "-0.0"
  return `${value > 0 ? "+" : ""}${(value === 0 ? 0 : value).toFixed(1)} ‰`;
}

// One sentence for the whole drive or vehicle.
export function summary(assessment, { cumulative = false, vehicleId = null } = {}) {
  const wheels = Object.entries(assessment.wheels);
  const low = wheels.filter(([, v]) => v.status === VERDICT.warning).map(([w]) => w);
  if (assessment.status === VERDICT.uncalibrated) {
    if (vehicleId !== null) {
      return el("span", {}, "The vehicle is not calibrated yet, so no pressure can be judged: calibrate it on ",
        el("a", { href: `/vehicles/${vehicleId}` }, "its page"), " from drives at nominal pressure.");
    }
    return "Not calibrated yet: select drives at nominal pressure in the table below and press " +
      "“Calibrate from selected drives”.";
  }
  const scope = cumulative ? "Since the calibration" : "On this drive";
  if (low.length) {
    return `${scope}, ${low.join(", ")} ${low.length === 1 ? "has" : "have"} lost pressure ` +
      "(resonance below the calibrated value).";
  }
  if (assessment.status === VERDICT.unknown) {
    return `${scope}, not every wheel could be judged (see why on each wheel).`;
  }
  return `${scope}, every tire is within the allowance of its calibrated resonance.`;
}

// A table: wheel, state, deviation, since when, why.
export function verdictTable(assessment, { driveLinks = false } = {}) {
  const rows = WHEELS.filter((w) => assessment.wheels[w]).map((w) => {
    const v = assessment.wheels[w];
    const since = v.warning_at_s === null || v.warning_at_s === undefined ? "—"
      : driveLinks && v.warning_drive_id
        ? el("span", {}, el("a", { href: `/drives/${v.warning_drive_id}` }, `drive ${v.warning_drive_id}`),
            `, ${fmt(v.warning_at_s, 0)} s in`)
        : `${fmt(v.warning_at_s, 0)} s into the drive`;
    const radius = v.indicators && v.indicators.wheel_radius ? v.indicators.wheel_radius.epsilon_evidence : null;
    return el("tr", { "data-wheel": w },
      el("th", { scope: "row" }, w),
      el("td", {}, wheelChip(w, v)),
      el("td", {}, v.deviation_hz === null ? "—" : v.deviation_std_hz === null || v.deviation_std_hz === undefined
        ? `${fmt(v.deviation_hz)} Hz` : `${fmt(v.deviation_hz)} ± ${fmt(v.deviation_std_hz)} Hz`),
      el("td", {}, since),
      el("td", { title: RADIUS_HELP }, radius && radius.deviation !== null ? perMille(radius.deviation) : "—"),
      el("td", { class: "reason" }, v.reason || ""));
  });
  return el("div", { class: "scroll" }, el("table", { class: "verdicts" },
    el("caption", { class: "sr-only" }, "Tire pressure state per wheel"),
    el("thead", {}, el("tr", {}, ["Wheel", "State", "Deviation (recent)", "Low since",
      "Rolls faster (5.2)", "Why"].map((h) => el("th", { scope: "col", title: h.startsWith("Rolls") ? RADIUS_HELP : null }, h)))),
    el("tbody", {}, rows)));
}

// Without a calibration: each wheel's mean resonance on this drive against the median of the
// others. A tire more than 1.5 Hz below stands out; a loss on all four cannot.
export const RELATIVE_LOW_HZ = 1.5;

export function relativeVerdicts(drive) {
  if (drive.warnings && drive.warnings.length) {  // its numbers are not a tire's: say so
    const reason = "not judged: the declared ABS spec does not fit this drive (see its warnings)";
    return { status: "unknown", summary: "Not judged: the declared ABS spec does not fit this drive.",
             wheels: Object.fromEntries(WHEELS.filter((w) => drive.wheels[w]).map((w) => [w,
               { status: "unknown", deviation_hz: null, deviation_std_hz: null, warning_at_s: null,
                 reason, indicators: {} }])) };
  }
  const means = Object.fromEntries(WHEELS.filter((w) => drive.wheels[w])
    .map((w) => [w, drive.wheels[w].resonance_hz_mean]));
  const wheels = {};
  for (const [w, m] of Object.entries(means)) {
    const others = Object.entries(means).filter(([o, v]) => o !== w && v !== null).map(([, v]) => v)
      .sort((a, b) => a - b);
    if (m === null || !others.length) {
      wheels[w] = { status: "unknown", deviation_hz: null, deviation_std_hz: null, warning_at_s: null,
                    reason: m === null ? "no resonance estimates on this wheel" : "no other wheel to compare with",
                    indicators: {} };
      continue;
    }
    const median = others.length % 2 ? others[(others.length - 1) / 2]
      : (others[others.length / 2 - 1] + others[others.length / 2]) / 2;
    const below = median - m;
    const low = below > RELATIVE_LOW_HZ;
    wheels[w] = { status: low ? VERDICT.warning : VERDICT.ok, deviation_hz: m - median, deviation_std_hz: null,
                  warning_at_s: null, indicators: {},
                  reason: `${fmt(Math.abs(below))} Hz ${below > 0 ? "below" : "above"} the median of the other wheels` +
                    (low ? ": probably lower pressure" : "") };
  }
  const lows = Object.entries(wheels).filter(([, v]) => v.status === VERDICT.warning).map(([w]) => w);
  const judged = Object.values(wheels).filter((v) => v.status !== VERDICT.unknown).length;
  if (judged < 2) {
    return { status: "unknown", wheels,
             summary: "Too few resonance estimates to compare the wheels: the drive was too slow or too short." };
  }
  return {
    status: lows.length ? VERDICT.warning : VERDICT.ok,
    wheels,
    summary: lows.length
      ? `${lows.join(", ")} ${lows.length === 1 ? "sits" : "sit"} more than ${RELATIVE_LOW_HZ} Hz below the other wheels: probably lower pressure.`
      : `No wheel sits more than ${RELATIVE_LOW_HZ} Hz below the others (an equal loss on all four would not show).`,
  };
}

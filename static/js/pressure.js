// How the pages show the server's verdict on a tire (GET /api/drives/{id}/assessment,
// /api/vehicles/{id}/status): in words and colour. The verdict, its reasons and its summary are
// the server's (app/pipeline/judgement.py); nothing here judges.
import { el, fmt, WHEELS } from "./util.js";

// The assessment statuses, as the API names them, and what the pages call them.
export const STATE_TEXT = { ok: "ok", warning: "low", unknown: "unknown", uncalibrated: "not calibrated" };

// What a wheel's chip says: its state (the CSS class), its text and its tooltip.
export function chipParts(wheel, verdict) {
  const state = verdict ? verdict.status : "unknown";
  const deviation = verdict && verdict.deviation_hz !== null && verdict.deviation_hz !== undefined
    ? ` ${verdict.deviation_hz >= 0 ? "+" : ""}${fmt(verdict.deviation_hz)} Hz` : "";
  const title = verdict && verdict.reason ? verdict.reason : STATE_TEXT[state];
  return { state, text: `${wheel} ${STATE_TEXT[state]}${deviation}`, title };
}

export function wheelChip(wheel, verdict) {
  const { state, text, title } = chipParts(wheel, verdict);
  return el("span", { class: `chip state-${state}`, title, "data-wheel": wheel, "data-state": state }, text);
}

export function wheelChips(assessment) {
  return WHEELS.filter((w) => assessment.wheels[w]).map((w) => wheelChip(w, assessment.wheels[w]));
}

const RADIUS_HELP = "Wheel-radius comparison, eq. (5.2): how much faster this wheel or its diagonal " +
  "partner turns than at calibration, in per mille. A soft tire rolls on a smaller radius and turns " +
  "faster; the comparison cannot tell diagonal partners apart, so it only confirms the resonance.";

export function perMille(fraction) {
  const value = Math.round(fraction * 1e4) / 10;  // 0.1 per mille; no "-0.0"
  return `${value > 0 ? "+" : ""}${(value === 0 ? 0 : value).toFixed(1)} ‰`;
}

// What to do without a calibration: where to make one (the page's own instruction).
export function calibrateHint(vehicleId) {
  if (vehicleId !== null && vehicleId !== undefined) {
    return el("span", {}, "The vehicle is not calibrated yet, so no pressure can be judged: ",
      "calibrate it on ", el("a", { href: `/vehicles/${vehicleId}` }, "its page"), " from drives at nominal pressure.");
  }
  return "Not calibrated yet: select drives at nominal pressure in the table below and press " +
    "“Calibrate from selected drives”.";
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

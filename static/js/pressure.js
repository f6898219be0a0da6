// How the pages show the server's verdict on a tire (GET /api/drives/{id}/assessment,
// /api/vehicles/{id}/status): in words and colour. The verdict, its reasons and its summary are
// the server's (app/pipeline/judgement.py); nothing here judges.
import { BASIS, el, fmt, when, WHEELS } from "./util.js";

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

// What a vehicle's verdict was judged against: its calibration and the drives since, or (without
// one, or while learning) its wheels against each other on its latest comparable drive.
export function basisLine(status) {
  if (status.basis === BASIS.calibration) {
    return [`vs calibration #${status.calibration_id}, ${status.drive_ids.length} drive(s) since`];
  }
  const evidence = status.drive_ids.length ? status.drive_ids[status.drive_ids.length - 1] : null;
  const on = evidence ? [" on ", el("a", { href: `/drives/${evidence}` }, `drive ${evidence}`),
    status.evidence_at ? ` of ${when(status.evidence_at)}` : ""] : [];
  return [status.learning ? "while learning: wheels vs each other" : "not calibrated: wheels vs each other", ...on];
}

export function wheelChips(assessment) {
  return WHEELS.filter((w) => assessment.wheels[w]).map((w) => wheelChip(w, assessment.wheels[w]));
}

const RADIUS_HELP = "Wheel-radius comparison (thesis eq. 5.2): how much faster one of a diagonal pair " +
  "turns than at calibration, in per mille. A soft tire rolls on a smaller radius and turns faster; the " +
  "comparison cannot tell the two wheels of a diagonal apart (both show the same number), so it only " +
  "confirms the resonance.";
const DIAGONAL = { FL: "RR", RR: "FL", FR: "RL", RL: "FR" };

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
  const deviationHead = deviationHeading(assessment);
  const heads = ["Wheel", "State", deviationHead.text, "Low since", "Diagonal turns faster", "Why"];
  const rows = WHEELS.filter((w) => assessment.wheels[w]).map((w) => {
    const v = assessment.wheels[w];
    const since = v.warning_at_s === null || v.warning_at_s === undefined ? "—"
      : driveLinks && v.warning_drive_id
        ? el("span", {}, el("a", { href: `/drives/${v.warning_drive_id}` }, `drive ${v.warning_drive_id}`),
            `, ${fmt(v.warning_at_s, 0)} s in`)
        : `${fmt(v.warning_at_s, 0)} s into the drive`;
    const radius = v.indicators && v.indicators.wheel_radius ? v.indicators.wheel_radius.epsilon_evidence : null;
    // Each cell names its column too: on a phone the rows stack and the header is not shown.
    return el("tr", { "data-wheel": w },
      el("th", { scope: "row" }, w),
      el("td", { "data-label": heads[1] }, wheelChip(w, v)),
      el("td", { "data-label": heads[2] }, v.deviation_hz === null ? "—" : v.deviation_std_hz === null || v.deviation_std_hz === undefined
        ? `${fmt(v.deviation_hz)} Hz` : `${fmt(v.deviation_hz)} ± ${fmt(v.deviation_std_hz)} Hz`),
      el("td", { "data-label": heads[3] }, since),
      el("td", { title: RADIUS_HELP, "data-label": heads[4] }, radius && radius.deviation !== null
        ? `${perMille(radius.deviation)} (${w} or ${DIAGONAL[w]})` : "—"),
      el("td", { class: "reason", "data-label": heads[5] }, v.reason || ""));
  });
  return el("div", { class: "scroll" }, el("table", { class: "verdicts" },
    el("caption", { class: "sr-only" }, "Tire pressure state per wheel"),
    el("thead", {}, el("tr", {}, heads.map((h) => el("th", { scope: "col",
      title: h === heads[4] ? RADIUS_HELP : h === heads[2] ? deviationHead.title : null }, h)))),
    el("tbody", {}, rows)));
}

// What the deviation column averages: the detector's recent driving (the last `recent_s` of
// the drives judged) against the calibration, or the whole drive against the other wheels.
export function deviationHeading(assessment) {
  if (assessment.basis === BASIS.calibration && assessment.recent_s) {
    const span = assessment.recent_s % 60 === 0 ? `${assessment.recent_s / 60} min` : `${fmt(assessment.recent_s, 0)} s`;
    return { text: `Deviation (last ${span})`, title: `Mean deviation from the calibrated resonance over the last ` +
      `${span} of driving judged; a slow leak's track ends lower than this mean.` };
  }
  return { text: "Deviation (drive mean)", title: "The wheel's mean resonance over the drive against the median of the other wheels' means." };
}

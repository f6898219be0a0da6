// Campaigns: the list, and one campaign's report - each drive's outcome against its truth, the
// procedures' verdicts, the detection table and the false warnings per hour. Every number is
// the server's (GET /api/campaigns/{id}/outcomes); this module only lays it out.
import { api, CAMPAIGN_DESCRIPTION_MAX_CHARS, CAMPAIGN_NAME_MAX_CHARS, apiPage, el, fmt, OUTCOME, panel, plot, setMain, when } from "./util.js";

// How each outcome class reads (app/pipeline/outcomes.py OutcomeClass).
export const OUTCOME_TEXT = Object.freeze({
  [OUTCOME.hit]: "hit",
  [OUTCOME.miss]: "miss",
  [OUTCOME.false_warning]: "false warning",
  [OUTCOME.correct_silence]: "correct silence",
  [OUTCOME.wrong_wheel]: "wrong wheel",
  [OUTCOME.no_truth]: "no truth",
});

const VERDICT_TEXT = { pass: "pass", fail: "fail", not_applicable: "not applicable" };

// The false-warning rate as an honest bound: with none in 3 h, "at most 1.0 per hour (95 %)".
export function falseWarningText(count, hours, upper) {
  if (upper === null || upper === undefined) return "no nominal driving with a truth to count on";
  const seen = `${count} in ${fmt(hours, 2)} h of nominal driving`;
  return `${seen}: at most ${fmt(upper, 1)} per hour (95 %)`;
}

// Seconds as minutes and seconds, "3 min 05 s"; "—" for none.
export function duration(seconds) {
  if (seconds === null || seconds === undefined) return "—";
  const whole = Math.round(seconds);
  const minutes = Math.floor(whole / 60);
  const rest = String(whole % 60).padStart(2, "0");
  return minutes ? `${minutes} min ${rest} s` : `${whole} s`;
}

// The operating curve's traces: one point per setting (x: median detection time of driving,
// y: false warnings per hour of nominal driving, its 95 % bound where none was seen), the
// current settings apart, and each procedure's time limit as a dashed line.
export function curveTraces(curve) {
  const point = (p) => ({
    x: p.median_detection_driving_s,
    y: p.false_warnings ? p.false_warnings_per_hour : 0,
    text: `threshold ${fmt(p.threshold, 1)}, allowances ×${fmt(p.allowance_scale, 2)}: `
      + `${p.hits} of ${p.lossy_wheels} found, ${p.false_warnings} false `
      + `(≤ ${fmt(p.false_warnings_per_hour_upper_95, 1)}/h)`,
    rate: p.detection_rate,
  });
  const others = curve.points.filter((p) => !p.current && p.median_detection_driving_s !== null).map(point);
  const now = curve.points.filter((p) => p.current && p.median_detection_driving_s !== null).map(point);
  const trace = (pts, name, marker) => ({
    type: "scatter", mode: "markers", name, x: pts.map((p) => p.x), y: pts.map((p) => p.y),
    text: pts.map((p) => p.text), hovertemplate: "%{text}<extra></extra>", marker,
  });
  return [
    trace(others, "other settings", { size: 9, color: others.map((p) => p.rate), colorscale: "Viridis",
      cmin: 0, cmax: 1, colorbar: { title: { text: "detection rate" } } }),
    trace(now, "current settings", { size: 16, symbol: "star", color: "#a3261b" }),
  ];
}

// One row per drive and wheel, in the order the server gave them.
export function outcomeRows(outcomes) {
  return outcomes.drives.flatMap((drive) => Object.entries(drive.wheels).map(([wheel, o]) => ({
    drive_id: drive.drive_id, label: drive.label, wheel, ...o,
  })));
}

// The id of the campaign named `name` (any case), made if there is none: an upload or a
// selection that names its campaign. Two tabs making it at once: the loser finds the winner's.
export async function campaignNamed(name) {
  for (let attempt = 0; ; attempt++) {
    const found = await api(`/api/campaigns?limit=1&name=${encodeURIComponent(name.trim())}`);
    if (found.length) return found[0].id;
    try {
      const made = await api("/api/campaigns", {
        method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({ name: name.trim() }),
      });
      return made.id;
    } catch (error) {
      if (error.status !== 409 || attempt) throw error;
    }
  }
}

// Put drives in a campaign (the API takes up to 1000 a request); what it answers for the last.
export async function joinCampaign(campaignId, driveIds) {
  let answer = { added: 0, drive_count: 0 };
  let added = 0;
  for (let at = 0; at < driveIds.length; at += 1000) {
    answer = await api(`/api/campaigns/${campaignId}/drives`, {
      method: "POST", headers: { "content-type": "application/json" },
      body: JSON.stringify({ drive_ids: driveIds.slice(at, at + 1000) }),
    });
    added += answer.added;
  }
  return { added, drive_count: answer.drive_count };
}

// The campaigns' names for an input's suggestions (a datalist): the newest hundred.
export function campaignSuggestions(id) {
  const list = el("datalist", { id });
  api("/api/campaigns?limit=100").then((items) =>
    list.replaceChildren(...items.map((c) => el("option", { value: c.name }))), () => {});
  return list;
}

export async function campaignsPage() {
  const { items, total } = await apiPage("/api/campaigns?limit=100");
  setMain(
    el("h1", {}, "Campaigns"),
    el("p", { class: "muted" },
      "A campaign judges its drives against the truth: the pressures measured before and after, ",
      "and the pressure events noted on each drive's timeline."),
    items.length
      ? el("div", { class: "scroll" }, el("table", { class: "campaigns" },
        el("thead", {}, el("tr", {}, ["Campaign", "Drives", "Loss threshold", "Created"]
          .map((h) => el("th", { scope: "col" }, h)))),
        el("tbody", {}, items.map((c) => el("tr", {},
          el("td", {}, el("a", { href: `/campaigns/${c.id}` }, c.name)),
          el("td", {}, String(c.drive_count)),
          el("td", {}, `${fmt(c.loss_threshold_pct, 0)} %`),
          el("td", { class: "nowrap" }, when(c.created_at)))))))
      : el("p", { class: "muted" }, "No campaigns yet. Make one here, name one when uploading drives, or tick ",
        "drives on a vehicle's page and add them."),
    total > items.length ? el("p", { class: "muted" }, `The newest ${items.length} of ${total}.`) : "",
    newCampaignForm(),
  );
}

// A new, empty campaign (engineers): its drives come from uploads and vehicle pages.
function newCampaignForm() {
  const name = el("input", { id: "campaign-name", required: true, maxlength: CAMPAIGN_NAME_MAX_CHARS, placeholder: "e.g. winter validation 2026" });
  const description = el("input", { id: "campaign-description", maxlength: CAMPAIGN_DESCRIPTION_MAX_CHARS });
  const threshold = el("input", { id: "campaign-threshold", type: "number", min: 0.5, max: 99, step: 0.5, value: 10 });
  const message = el("p", { id: "campaign-message", role: "status" });
  const form = el("form", { class: "card needs-engineer", id: "new-campaign" },
    el("h2", {}, "New campaign"),
    el("div", { class: "inline" }, el("label", {}, "Name ", name), el("label", {}, "Description ", description),
      el("label", {}, "Lossy from (% below nominal) ", threshold),
      el("button", { type: "submit" }, "Make it")),
    message);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    message.className = "";
    try {
      const made = await api("/api/campaigns", {
        method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify({ name: name.value.trim(), description: description.value.trim() || null,
                               loss_threshold_pct: Number(threshold.value) }),
      });
      location.assign(`/campaigns/${made.id}`);
    } catch (error) {
      message.className = "error";
      message.textContent = `Not made: ${error.message}`;
    }
  });
  return form;
}

export async function campaignPage(campaignId) {
  const [campaign, outcomes] = await Promise.all([
    api(`/api/campaigns/${campaignId}`),
    api(`/api/campaigns/${campaignId}/outcomes`),
  ]);
  const rows = outcomeRows(outcomes);
  const filter = el("select", { id: "outcome-filter", "aria-label": "show outcomes" },
    el("option", { value: "" }, "every outcome"),
    Object.entries(OUTCOME_TEXT).map(([value, text]) => el("option", { value }, text)));
  const body = el("tbody", {});
  const draw = () => body.replaceChildren(...rows
    .filter((r) => !filter.value || r.class === filter.value)
    .map((r) => el("tr", { "data-class": r.class },
      el("td", {}, el("a", { href: `/drives/${r.drive_id}` }, r.label || "(no label)"),
        el("span", { class: "muted" }, ` #${r.drive_id}`)),
      el("td", {}, r.wheel),
      el("td", {}, el("span", { class: `outcome ${r.class}` }, OUTCOME_TEXT[r.class] || r.class)),
      el("td", {}, r.true_loss_pct === null ? "—" : `${fmt(r.true_loss_pct, 1)} %`),
      el("td", {}, r.loss_start_s === null ? "—" : `${fmt(r.loss_start_s, 1)} s`),
      el("td", {}, r.warning_at_s === null ? "—" : `${fmt(r.warning_at_s, 1)} s`),
      el("td", {}, duration(r.detection_time_s)),
      el("td", {}, duration(r.detection_driving_s)),
      el("td", {}, r.lost_pct_when_warned === null ? "—" : `${fmt(r.lost_pct_when_warned, 1)} %`))));
  filter.addEventListener("change", draw);
  draw();
  // The curve re-judges every drive 25 times (15 s at 100 drive-hours): asked for, not on every view.
  const curveNode = el("div", { class: "plot", id: "plot-curve" });
  const curveSettings = el("div", {});
  const adoptMessage = el("p", { id: "adopt-message", role: "status" });
  const curveButton = el("button", { type: "button", id: "curve-compute", class: "secondary" },
    `Compute it (${campaign.drive_count} drive(s) judged again 25 times)`);
  const counts = Object.entries(outcomes.classes).filter(([, n]) => n)
    .map(([c, n]) => `${OUTCOME_TEXT[c] || c} ${n}`).join(" · ");
  setMain(
    el("p", {}, el("a", { href: "/campaigns" }, "← Campaigns")),
    el("h1", {}, campaign.name),
    campaign.description ? el("p", {}, campaign.description) : "",
    el("p", { class: "muted" },
      `${campaign.drive_count} drive(s); a tire counts as lossy from ${fmt(outcomes.loss_threshold_pct, 0)} % `,
      "below its nominal (README: Outcome rules)."),
    el("p", { id: "report-links" }, "Download the report: ",
      el("a", { href: `/api/campaigns/${campaignId}/report?format=html` }, "HTML"), " · ",
      el("a", { href: `/api/campaigns/${campaignId}/report?format=pdf` }, "PDF"),
      el("span", { class: "muted" }, " (one file with every table and chart, to attach)")),
    el("section", { class: "card", id: "summary" },
      el("h2", {}, "Summary"),
      el("p", {}, counts || "No wheel judged yet."),
      el("p", { id: "false-warnings" }, "False warnings: ",
        falseWarningText(outcomes.false_warnings, outcomes.nominal_hours, outcomes.false_warnings_per_hour_upper_95))),
    el("section", { class: "card", id: "procedures" },
      el("h2", {}, "Test procedures"),
      el("div", { class: "scroll" }, el("table", { class: "verdicts" },
        el("thead", {}, el("tr", {}, ["Procedure", "Verdict", "Why"].map((h) => el("th", { scope: "col" }, h)))),
        el("tbody", {}, outcomes.procedures.map((p) => el("tr", { "data-verdict": p.verdict },
          el("td", {}, p.name),
          el("td", {}, el("span", { class: `verdict ${p.verdict}` }, VERDICT_TEXT[p.verdict] || p.verdict)),
          el("td", { class: "reason" }, el("ul", {}, p.reasons.map((r) => el("li", {}, r)))))))))),
    el("section", { class: "card", id: "detection" },
      el("h2", {}, "Detection by loss and tires"),
      outcomes.detection.length
        ? el("div", { class: "scroll" }, el("table", {},
          el("thead", {}, el("tr", {}, ["Loss", "Tires low", "Lossy tires", "Hits", "Rate", "Median time (driving)"]
            .map((h) => el("th", { scope: "col" }, h)))),
          el("tbody", {}, outcomes.detection.map((d) => el("tr", {},
            el("td", {}, d.loss_level), el("td", {}, String(d.tires)), el("td", {}, String(d.lossy_wheels)),
            el("td", {}, String(d.hits)),
            el("td", {}, d.detection_rate === null ? "—" : `${fmt(100 * d.detection_rate, 0)} %`),
            el("td", {}, duration(d.median_detection_driving_s)))))))
        : el("p", { class: "muted" }, "No tire of these drives lost pressure.")),
    el("section", { class: "card", id: "curve" },
      el("h2", {}, "Operating curve"),
      el("p", { class: "muted" }, "The campaign judged again under other detection settings, from the stored ",
        "tracks: what a setting trades between finding losses sooner and false warnings."),
      curveButton, curveNode, curveSettings, adoptMessage),
    el("section", { class: "card", id: "outcomes" },
      el("h2", {}, "Each drive's outcome"),
      el("p", {}, el("label", { for: "outcome-filter" }, "Show "), filter),
      el("div", { class: "scroll" }, el("table", { class: "outcomes" },
        el("thead", {}, el("tr", {}, ["Drive", "Wheel", "Outcome", "True loss", "Loss from", "Warned at",
          "Detection (log)", "Detection (driving)", "Lost when warned"].map((h) => el("th", { scope: "col" }, h)))),
        body)),
      outcomes.not_judged.length
        ? el("p", { class: "muted" }, "Not judged: ",
          outcomes.not_judged.map((n) => `drive ${n.drive_id} (${n.reason})`).join("; "))
        : ""),
  );
  curveButton.addEventListener("click", () => drawCurve(campaignId, curveNode, curveButton, curveSettings, adoptMessage));
}

async function drawCurve(campaignId, curveNode, button, below, message) {
  button.disabled = true;
  curveNode.replaceChildren(el("p", { class: "muted" }, "Judging the campaign again under 25 settings…"));
  await panel(curveNode, "operating curve", async () => {
    const curve = await api(`/api/campaigns/${campaignId}/operating-curve`);
    curveNode.replaceChildren();
    const times = curve.points.map((p) => p.median_detection_driving_s).filter((t) => t !== null);
    const reach = Math.max(...times, 1) * 1.3;
    const limits = curve.limits.filter((l) => l.time_limit_s <= reach);
    await plot(curveNode, curveTraces(curve), {
      title: { text: "False warnings against detection time, one point per setting" },
      xaxis: { title: { text: "median detection time (s of driving)" }, rangemode: "tozero" },
      yaxis: { title: { text: "false warnings per hour" }, rangemode: "tozero" },
      shapes: limits.map((l) => ({ type: "line", xref: "x", yref: "paper", x0: l.time_limit_s, x1: l.time_limit_s,
        y0: 0, y1: 1, line: { color: "#a3261b", dash: "dash", width: 1 } })),
      annotations: limits.map((l, i) => ({ x: l.time_limit_s, xref: "x", yref: "paper", y: 1 - 0.08 * i,
        xanchor: "left", showarrow: false, text: l.name, font: { size: 10, color: "#a3261b" } })),
    });
    below.replaceChildren(settingsTable(campaignId, curve,
      () => drawCurve(campaignId, curveNode, button, below, message), message));
  });
  button.disabled = false;
}

// Every setting of the curve as a row; an admin adopts one for the fleet in one click (a new,
// audited settings record, activated: the fleet's drives are judged again under it).
export function settingsTable(campaignId, curve, redraw, message) {
  const rate = (p) => (p.detection_rate === null ? "—" : `${fmt(100 * p.detection_rate, 0)} %`);
  const rows = curve.points.map((p) => el("tr", { class: p.current ? "current" : "", "data-key": p.settings_key },
    el("td", {}, fmt(p.threshold, 1)),
    el("td", {}, `×${fmt(p.allowance_scale, 2)}`),
    el("td", { class: "nowrap" }, `${fmt(p.common_drift_hz, 3)} / ${fmt(p.wheel_drift_hz, 3)} Hz`),
    el("td", {}, `${rate(p)} (${p.hits} of ${p.lossy_wheels})`),
    el("td", {}, duration(p.median_detection_driving_s)),
    el("td", {}, `${p.false_warnings} (≤ ${fmt(p.false_warnings_per_hour_upper_95, 1)}/h)`),
    el("td", {}, p.current ? el("span", { class: "status done" }, "current")
      : el("button", { type: "button", class: "secondary needs-admin", "data-adopt": p.settings_key,
                       onclick: () => adopt(p) }, "Adopt for the fleet"))));
  async function adopt(point) {
    message.className = "";
    message.textContent = "Adopting…";
    try {
      const record = await api("/api/detection-settings", {
        method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify({ values: point.values,
          note: `adopted from campaign ${campaignId}'s operating curve: threshold ${point.threshold}, `
            + `allowances x${point.allowance_scale}` }),
      });
      const done = await api(`/api/detection-settings/${record.id}/activate`, {
        method: "POST", headers: { "content-type": "application/json" }, body: "{}",
      });
      await redraw();
      message.textContent = `Settings #${record.id} are the fleet's now; ${done.rejudging_vehicles} vehicle(s) `
        + "being judged again.";
    } catch (error) {
      message.className = "error";
      message.textContent = `Not adopted: ${error.message}`;
    }
  }
  return el("div", { id: "curve-settings", class: "scroll" }, el("table", { class: "settings" },
      el("thead", {}, el("tr", {}, ["Threshold", "Allowances", "Common / wheel allowance", "Detected",
        "Median detection (driving)", "False warnings", ""].map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, rows)));
}

import { api, apiPage, BASIS, el, fmt, formMessage, setMain, statusBadge, VEHICLE_LABELS, VEHICLE_LIMITS, VERDICT, WHEELS,
  when } from "./util.js";
import { basisLine, wheelChips } from "./pressure.js";

// One request per page of vehicles, whatever the fleet's size (GET /api/fleet).
const PAGE = 100;

export async function fleetPage() {
  document.title = "Fleet · TPMS";
  const offset = Math.max(0, Math.floor(Number(new URLSearchParams(location.search).get("offset"))) || 0);
  const { items: fleet, total } = await apiPage(`/api/fleet?limit=${PAGE}&offset=${offset}`);

  const rows = fleet.map(({ vehicle: v, drives, last_drive: last, status }) => {
    const active = drives.queued + drives.processing;
    return el("tr", { "data-vehicle": v.id },
      el("td", {}, el("a", { href: `/vehicles/${v.id}` }, v.name)),
      el("td", {}, `${v.teeth} teeth, ${fmt(v.clock_period_s * 1e6, 2)} µs, ${v.counter_bits} bit`),
      el("td", {}, v.tire || "—"),
      el("td", {}, String(drives.total), active ? el("span", { class: "muted" }, ` (${active} processing)`) : ""),
      el("td", {}, last ? [el("a", { href: `/drives/${last.id}` }, last.label || `drive ${last.id}`), " ",
        statusBadge(last.status), el("div", { class: "muted" }, when(last.started_at || last.created_at))] : "—"),
      el("td", {}, tireChips(status)),
    );
  });

  const table = total
    ? el("div", { class: "scroll" }, el("table", { id: "fleet" },
        el("thead", {}, el("tr", {}, ...["Vehicle", "ABS", "Tire", "Drives", "Last drive",
          "Tire pressure now"].map((h) => el("th", { scope: "col" }, h)))),
        el("tbody", {}, rows)))
    : el("div", { class: "empty" }, "No vehicles yet. Add one below, then drop its drive logs on its page ",
        "(or run ", el("code", {}, "python -m app demo"), " for a simulated fleet).");

  setMain(el("h1", {}, "Fleet"), table, pager(offset, fleet.length, total),
    el("p", { class: "muted" }, "Tire pressure now: each wheel judged against the vehicle's active calibration, over ",
      "all drives since it (deviation in Hz of resonance over the last minutes of driving judged; low means pressure ",
      "lost). A warning stays, as a car's does, until the tire is found re-inflated or the vehicle is calibrated ",
      "again. A vehicle without a calibration can only be compared wheel against wheel, on its latest drive ",
      "with estimates on two or more wheels (a chip's tooltip says how far it sits from the others), and a loss ",
      "in all four tires cannot show there."),
    addVehicleForm());
}

// "vehicles 101-200 of 512" with links to the neighbouring pages, when there is more than one.
function pager(offset, shown, total) {
  if (total <= PAGE && offset === 0) return "";
  const link = (to, text) => el("a", { href: `/?offset=${to}` }, text);
  return el("p", { class: "muted", id: "fleet-pages" },
    offset > 0 ? [link(Math.max(0, offset - PAGE), "« previous"), " "] : "",
    `vehicles ${shown ? offset + 1 : 0}–${offset + shown} of ${total}`,
    offset + shown < total ? [" ", link(offset + PAGE, "next »")] : "");
}

function addVehicleForm() {
  const message = el("span", { class: "error" });
  const field = (label, name, attrs) => el("label", {}, label, el("input", { name, ...attrs }));
  const form = el("form", { class: "inline card", id: "add-vehicle" },
    field("Name", "name", { required: true, maxlength: 200 }),
    field("Teeth", "teeth", { type: "number", value: 48, min: VEHICLE_LIMITS.teeth[0], max: VEHICLE_LIMITS.teeth[1],
      required: true }),
    field("Clock period (µs)", "clock_us", { type: "number", value: 0.4, step: "any", min: VEHICLE_LIMITS.clock_us[0],
      max: VEHICLE_LIMITS.clock_us[1], required: true }),
    field("Counter bits", "counter_bits", { type: "number", value: 16, min: VEHICLE_LIMITS.counter_bits[0],
      max: VEHICLE_LIMITS.counter_bits[1] }),
    field("Tire", "tire", { maxlength: 200 }),
    field("Nominal pressure (kPa)", "nominal", { type: "number", step: "any", min: 1, max: VEHICLE_LIMITS.nominal_kpa[1] }),
    field("Rolling radius (mm, optional)", "radius_mm", { type: "number", step: "any", min: VEHICLE_LIMITS.radius_mm[0] + 1,
      max: VEHICLE_LIMITS.radius_mm[1], placeholder: "from the tire size" }),
    el("button", { type: "submit" }, "Add vehicle"), message);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const f = new FormData(form);
    const body = {
      name: f.get("name"), teeth: Number(f.get("teeth")),
      clock_period_s: Number(f.get("clock_us")) * 1e-6, counter_bits: Number(f.get("counter_bits") || 16),
      tire: f.get("tire") || null, nominal_pressure_kpa: f.get("nominal") ? Number(f.get("nominal")) : null,
      rolling_radius_m: f.get("radius_mm") ? Number(f.get("radius_mm")) / 1000 : null,
    };
    try {
      const vehicle = await api("/api/vehicles", { method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify(body) });
      window.location.href = `/vehicles/${vehicle.id}`;
    } catch (error) {
      message.textContent = formMessage(error, VEHICLE_LABELS);
    }
  });
  return el("div", { class: "needs-admin" }, el("h2", {}, "Add a vehicle"), form);
}

// The server's verdict on the vehicle's tires now, and what it was judged against.
function tireChips(status) {
  const learning = status.learning ? [learningLine(status.learning)] : [];
  if (!status.drive_ids.length && status.basis !== BASIS.calibration) {
    return [el("span", { class: "muted" }, "no processed drive yet"), ...learning];
  }
  const rejudging = status.rejudging_drives
    ? [el("div", { class: "muted rejudging" }, `re-judging ${status.rejudging_drives} drive(s)…`)] : [];
  return [...wheelChips(status), el("div", { class: "muted" }, ...basisLine(status)), ...raisedLines(status),
    ...learning, ...rejudging];
}

// A warning against the calibration is kept, as a car's is, until something ends it: where and
// when it was raised, and what ends it, so a low chip beside a later nominal drive is explained.
export function raisedLines(status) {
  if (status.basis !== BASIS.calibration) return [];
  const byDrive = new Map();
  for (const w of WHEELS) {
    const v = status.wheels[w];
    if (v?.status !== VERDICT.warning || !v.warning_drive_id) continue;
    const seen = byDrive.get(v.warning_drive_id) || { wheels: [], at_s: v.warning_at_s };
    seen.wheels.push(w);
    seen.at_s = Math.min(seen.at_s, v.warning_at_s);
    byDrive.set(v.warning_drive_id, seen);
  }
  if (!byDrive.size) return [];
  return [...[...byDrive].map(([driveId, { wheels, at_s: atS }]) => el("div", { class: "muted raised",
    "data-wheels": wheels.join(" ") }, `${wheels.join(", ")} low since `,
    el("a", { href: `/drives/${driveId}` }, `drive ${driveId}`), `, ${fmt(atS, 0)} s in`)),
  el("div", { class: "muted" }, "a warning stays until the tire is found re-inflated or the vehicle is calibrated again")];
}

// "learning: 3.2 of 5 min of driving …", and why it will not finish where something stops it.
export function learningLine(learning) {
  return el("div", { class: `learning${learning.refusal ? " refused" : ""}`, title: learning.refusal || "" },
    el("span", { class: "chip state-learning" }, "learning"), " ",
    `${fmt(learning.driving_s / 60, 1)} of ${fmt(learning.required_s / 60, 0)} min of driving`,
    learning.refusal ? el("div", { class: "error" }, `not learned yet: ${learning.refusal}`) : "");
}

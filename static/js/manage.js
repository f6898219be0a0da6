// Edit, reprocess and delete, for drives and vehicles. Every change goes through the REST API;
// a delete asks first.
import { api, el, formMessage, fromInput, inputValue, LABEL_MAX_CHARS, VEHICLE_LABELS, VEHICLE_LIMITS, WHEELS,
  zoneName } from "./util.js";

function field(label, input) {
  return el("label", {}, label, input);
}

function message() {
  return el("span", { class: "form-message", role: "status" });
}

function fail(node, error, labels = null) {
  node.className = "form-message error";
  node.setAttribute("role", "alert");
  node.textContent = labels ? formMessage(error, labels) : error.message;
}


export function pressureInputs(prefix, pressures = null) {
  const inputs = {};
  const rows = WHEELS.map((w) => {
    const p = pressures?.[w] || {};
    inputs[w] = {
      before: el("input", { type: "number", min: 1, max: 1999, step: "any", id: `${prefix}-${w}-before`,
                            value: p.before ?? "", "aria-label": `${w} pressure before the drive, kPa` }),
      after: el("input", { type: "number", min: 1, max: 1999, step: "any", id: `${prefix}-${w}-after`,
                           value: p.after ?? "", "aria-label": `${w} pressure after the drive, kPa` }),
    };
    return el("tr", {}, el("th", { scope: "row" }, w), el("td", {}, inputs[w].before), el("td", {}, inputs[w].after));
  });
  const table = el("table", { class: "pressures" },
    el("caption", {}, "Measured pressures (kPa)"),
    el("thead", {}, el("tr", {}, el("th", { scope: "col" }, "Wheel"), el("th", { scope: "col" }, "before"),
      el("th", { scope: "col" }, "after"))),
    el("tbody", {}, rows));
  const value = () => {
    const out = {};
    for (const [w, { before, after }] of Object.entries(inputs)) {
      const entry = {};
      if (before.value !== "") entry.before = Number(before.value);
      if (after.value !== "") entry.after = Number(after.value);
      if (Object.keys(entry).length) out[w] = entry;
    }
    return Object.keys(out).length ? out : null;
  };
  // Every reading as the form shows it, an empty field as null: a PATCH merges the readings
  // it names (the API's rule), so a field emptied here must say so to delete its reading.
  const patch = () => Object.fromEntries(Object.entries(inputs).map(([w, { before, after }]) => [w, {
    before: before.value === "" ? null : Number(before.value),
    after: after.value === "" ? null : Number(after.value),
  }]));
  return { table, value, patch };
}

export function driveEditor(drive, vehicle, onChange) {
  const label = el("input", { id: "edit-label", value: drive.label || "", maxlength: LABEL_MAX_CHARS });
  const started = el("input", { id: "edit-started", type: "datetime-local", value: inputValue(drive.started_at) });
  const pressures = pressureInputs("edit", drive.pressures_kpa);
  const note = message();
  const save = el("button", { type: "submit" }, "Save details");
  const reprocess = el("button", { type: "button", class: "secondary", id: "drive-reprocess" }, "Reprocess");
  const remove = el("button", { type: "button", class: "danger needs-admin", id: "drive-delete" }, "Delete drive");
  const form = el("form", { class: "inline card", id: "drive-edit" },
    field("Label", label), field(`Started (your time, ${zoneName()})`, started), pressures.table, save, reprocess, remove, note);
  // The page is drawn again after a save: the sign that it was saved outlives that.
  const savedKey = `drive-${drive.id}-saved`;
  const savedAt = sessionStorage.getItem(savedKey);
  if (savedAt) {
    sessionStorage.removeItem(savedKey);
    note.textContent = `Saved at ${savedAt}.`;
  }
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    save.disabled = true;
    note.className = "form-message";
    note.textContent = "Saving…";
    try {
      await api(`/api/drives/${drive.id}`, { method: "PATCH", headers: { "content-type": "application/json" },
        body: JSON.stringify({ label: label.value.trim() || null, started_at: started.value === inputValue(drive.started_at)
          ? drive.started_at : fromInput(started.value),  // untouched: to the second, as stored
                               pressures_kpa: pressures.patch() }) });
      sessionStorage.setItem(savedKey, new Date().toLocaleTimeString());
      onChange();
    } catch (error) {
      save.disabled = false;
      fail(note, error, { label: "Label", started_at: "Started", pressures_kpa: "Pressures" });
    }
  });
  reprocess.addEventListener("click", async () => {
    try {
      await api(`/api/drives/${drive.id}/reprocess`, { method: "POST" });
      onChange();
    } catch (error) { fail(note, error); }
  });
  remove.addEventListener("click", async () => {
    if (!window.confirm(`Delete drive ${drive.id} (${drive.label || drive.original_filename}) and its results?`)) return;
    try {
      await api(`/api/drives/${drive.id}`, { method: "DELETE" });
      window.location.href = `/vehicles/${vehicle.id}`;
    } catch (error) { fail(note, error); }
  });
  return el("details", { class: "manage needs-engineer", open: Boolean(savedAt) },
    el("summary", {}, "Edit details, reprocess or delete"), form);
}

// The channel map to send: null (the default, each wheel's own name) when nothing else is set.
function channelMap(inputs) {
  const set = Object.entries(inputs).map(([w, input]) => [w, input.value.trim()]).filter(([, v]) => v);
  return set.length && set.some(([w, v]) => v !== w) ? Object.fromEntries(set) : null;
}

export function vehicleEditor(vehicle, onChange) {
  const inputs = {
    name: el("input", { id: "vehicle-name", value: vehicle.name, required: true, maxlength: 200 }),
    tire: el("input", { id: "vehicle-tire", value: vehicle.tire || "", maxlength: 200 }),
    nominal: el("input", { id: "vehicle-nominal", type: "number", step: "any", min: 1, max: VEHICLE_LIMITS.nominal_kpa[1],
                           value: vehicle.nominal_pressure_kpa ?? "" }),
    radius: el("input", { id: "vehicle-radius", type: "number", step: "any", min: VEHICLE_LIMITS.radius_mm[0] + 1,
                          max: VEHICLE_LIMITS.radius_mm[1],
                          value: vehicle.rolling_radius_m ? vehicle.rolling_radius_m * 1000 : "",
                          placeholder: "from the tire size" }),
    teeth: el("input", { id: "vehicle-teeth", type: "number", min: VEHICLE_LIMITS.teeth[0], max: VEHICLE_LIMITS.teeth[1],
                         value: vehicle.teeth }),
    clock: el("input", { id: "vehicle-clock", type: "number", step: "any", min: VEHICLE_LIMITS.clock_us[0],
                         max: VEHICLE_LIMITS.clock_us[1], value: vehicle.clock_period_s * 1e6 }),
    bits: el("input", { id: "vehicle-bits", type: "number", min: VEHICLE_LIMITS.counter_bits[0],
                        max: VEHICLE_LIMITS.counter_bits[1], value: vehicle.counter_bits }),
  };
  // Which channel of a logger's file is which wheel (an MDF channel, a CSV/Parquet column or
  // wheel label): a name, or a regular expression.
  const channels = Object.fromEntries(WHEELS.map((w) => [w, el("input", {
    id: `vehicle-channel-${w}`, maxlength: 200, value: (vehicle.channel_map || {})[w] ?? "",
    placeholder: `e.g. .*_${w}$` })]));
  const note = message();
  const remove = el("button", { type: "button", class: "danger", id: "vehicle-delete" }, "Delete vehicle");
  const form = el("form", { class: "inline card", id: "vehicle-edit" },
    field("Name", inputs.name), field("Tire", inputs.tire), field("Nominal pressure (kPa)", inputs.nominal),
    field("Rolling radius (mm)", inputs.radius), field("Teeth", inputs.teeth), field("Clock period (µs)", inputs.clock),
    field("Counter bits", inputs.bits),
    ...WHEELS.map((w) => field(`${w} channel`, channels[w])),
    el("button", { type: "submit" }, "Save vehicle"), remove, note,
    el("p", { class: "muted" }, "Channels: the name, or a regular expression matching exactly one, of each wheel's ",
      "counter in the logger's files (an MDF channel, a CSV or Parquet column, or a wheel column's label); ",
      "empty for the wheel's own name. A changed ABS spec applies to drives processed afterwards: reprocess the old ones."));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const body = {
      name: inputs.name.value, tire: inputs.tire.value.trim() || null,
      nominal_pressure_kpa: inputs.nominal.value ? Number(inputs.nominal.value) : null,
      rolling_radius_m: inputs.radius.value ? Number(inputs.radius.value) / 1000 : null,
      teeth: Number(inputs.teeth.value), clock_period_s: Number(inputs.clock.value) * 1e-6,
      counter_bits: Number(inputs.bits.value),
      channel_map: channelMap(channels),
    };
    try {
      await api(`/api/vehicles/${vehicle.id}`, { method: "PATCH", headers: { "content-type": "application/json" },
        body: JSON.stringify(body) });
      onChange();
    } catch (error) { fail(note, error, VEHICLE_LABELS); }
  });
  remove.addEventListener("click", async () => {
    if (!window.confirm(`Delete ${vehicle.name} with all its drives and calibrations?`)) return;
    try {
      await api(`/api/vehicles/${vehicle.id}`, { method: "DELETE" });
      window.location.href = "/";
    } catch (error) { fail(note, error); }
  });
  return el("details", { class: "manage needs-admin" }, el("summary", {}, "Edit or delete the vehicle"), form);
}

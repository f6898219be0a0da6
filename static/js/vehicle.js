import { api, CAMPAIGN_NAME_MAX_CHARS, CHANGE_STATUS, apiPage, BASIS, el, fmt, plot, plotText, setMain, STATUS, statusBadge, WHEELS, when } from "./util.js";
import { basisLine, calibrateHint, verdictTable, wheelChip } from "./pressure.js";
import { vehicleEditor } from "./manage.js";
import { uploadBox } from "./upload.js";
import { historyPanel } from "./history.js";
import { reprocessPanel } from "./reprocess.js";
import { campaignNamed, campaignSuggestions, joinCampaign } from "./campaign.js";
import { learningLine } from "./fleet.js";

// Where a calibration record came from (app/calibrations/models.py CalibrationOrigin).
const CHANGE_TEXT = { new_tires: "new tires: learning started", reinflation: "re-inflated",
  ring: "ABS ring or sensor changed", reset: "reset: learning started" };
// A proposed change waits for an engineer: what it asks, and what applying it does.
const PROPOSED_TEXT = { new_tires: "new tires? Or all four low" };
const APPLY_TEXT = { swap: "Apply the swap", new_tires: "Learn the new tires" };
const SOURCE_TEXT = { manual: "by hand", auto: "learned by itself", swap: "a wheel swap applied" };

// The drive table shows a page of the vehicle's drives (oldest first, the newest page first).
const PAGE = 100;

export async function vehiclePage(vehicleId) {
  const vehicle = await api(`/api/vehicles/${vehicleId}`);
  document.title = `${vehicle.name} · TPMS`;
  const tableHolder = el("div", { id: "drives-table" });
  const plotNode = el("div", { class: "plot", id: "vehicle-resonance" });
  const statusCard = el("div", { class: "card", id: "vehicle-status" }, el("b", {}, "Tire pressure"),
    el("p", { class: "muted" }, "Loading…"));
  const calibrationCard = el("div", { class: "card", id: "calibrations" });
  const changesCard = el("div", { class: "card", id: "changes", hidden: true });
  const filter = el("input", { placeholder: "filter by label", id: "label-filter", "aria-label": "filter drives by label" });
  const from = el("input", { type: "date", id: "date-from", "aria-label": "drives from this date" });
  const to = el("input", { type: "date", id: "date-to", "aria-label": "drives up to this date" });
  const note = el("input", { id: "calibration-note", placeholder: "note, e.g. new summer tires",
                             maxlength: 2000, "aria-label": "calibration note" });
  const calibrateButton = el("button", { type: "button", id: "calibrate", disabled: true },
    "Calibrate from selected drives");
  const calibrateMessage = el("span", { id: "calibrate-message", role: "status" });
  // The same selection into a campaign, named (made if new): a campaign of chosen drives.
  const campaignName = el("input", { id: "campaign-for-selected", list: "campaign-names", maxlength: CAMPAIGN_NAME_MAX_CHARS,
                                     placeholder: "campaign name", "aria-label": "campaign to add the selected drives to" });
  const campaignButton = el("button", { type: "button", id: "add-to-campaign", class: "secondary", disabled: true },
    "Add selected to campaign");
  const campaignMessage = el("span", { id: "campaign-message", role: "status" });
  const selected = new Set();
  let drives = [];
  let assessments = {};
  let total = 0;
  let sort = { key: "id", dir: 1 };
  const url = new URLSearchParams(location.search);
  const asked = url.get("offset");
  // null: the newest page, wherever it starts once the total is known.
  let offset = asked === null ? null : Math.max(0, Math.floor(Number(asked)) || 0);
  // The narrowing lives in the URL too, so the pager's links and a reload keep it.
  filter.value = url.get("label") || "";
  from.value = url.get("driven_from") || "";
  to.value = url.get("driven_to") || "";
  const pagerHolder = el("div", { id: "drive-pages" });
  // Read again with the drives (an upload or a calibration on this page is history at once).
  const history = historyPanel(`/api/vehicles/${vehicleId}/history`, { now: false });

  // The label and the days narrow the vehicle's whole history on the server, not one page.
  function narrowing() {
    const asked = new URLSearchParams();
    if (filter.value.trim()) asked.set("label", filter.value.trim());
    if (from.value) asked.set("driven_from", from.value);
    if (to.value && (!from.value || to.value >= from.value)) asked.set("driven_to", to.value);
    return asked.toString();
  }

  async function fetchPage(at) {
    const narrowed = narrowing();
    const range = `limit=${PAGE}&offset=${at}` + (narrowed ? `&${narrowed}` : "");
    const [page, verdicts] = await Promise.all([
      apiPage(`/api/drives?vehicle_id=${vehicleId}&${range}`),
      api(`/api/vehicles/${vehicleId}/assessments?${range}`),
    ]);
    return { page, verdicts };
  }

  async function reload({ tableOnly = false } = {}) {
    let at = offset ?? 0;
    let { page, verdicts } = await fetchPage(at);
    if (offset === null && page.total > PAGE) {  // land on the newest drives
      at = Math.floor((page.total - 1) / PAGE) * PAGE;
      ({ page, verdicts } = await fetchPage(at));
    }
    drives = page.items;
    total = page.total;
    assessments = verdicts;
    pagerHolder.replaceChildren(drivePager(at, drives.length, total));
    render();
    if (tableOnly) return;
    await Promise.all([renderStatus(), renderCalibrations(), renderChanges(), history.refresh()]);
  }

  function drivePager(at, shown, all) {
    if (all <= PAGE) return "";
    const narrowed = narrowing();
    const link = (start, text) => el("a", { href: `/vehicles/${vehicleId}?offset=${start}${narrowed ? `&${narrowed}` : ""}#drives` },
      text);
    return el("p", { class: "muted" },
      at > 0 ? [link(Math.max(0, at - PAGE), "« older"), " "] : "",
      `drives ${shown ? at + 1 : 0}–${at + shown} of ${all}${narrowing() ? " matching" : ""} (sorting applies to this page)`,
      at + shown < all ? [" ", link(at + PAGE, "newer »")] : "");
  }

  async function renderStatus() {
    const status = await api(`/api/vehicles/${vehicleId}/status`);
    const calibrated = status.basis === BASIS.calibration;
    const parts = [el("b", {}, calibrated ? "Tire pressure since the calibration" : "Tire pressure, wheels against each other"),
      calibrated
        ? el("p", { class: `summary state-${status.status}`, id: "vehicle-summary" }, status.summary)
        : el("p", { class: "summary state-uncalibrated", id: "vehicle-summary" }, calibrateHint())];
    // Without a calibration (or while learning) the server still compares the wheels of the
    // latest drive that allows it, as the fleet page shows: a puncture is not hidden here.
    if (!calibrated && status.drive_ids.length) {
      parts.push(verdictTable(status, { driveLinks: true }),
        el("p", { class: "muted", id: "vehicle-basis" }, ...basisLine(status)));
    }
    if (calibrated) {
      // No drive since the calibration: the summary says so, and a table would have no rows.
      if (Object.keys(status.wheels).length) parts.push(verdictTable(status, { driveLinks: true }));
      parts.push(
        el("p", { class: "muted" }, `Judged as one drive: ${status.drive_ids.length} drive(s) recorded after `,
          `the calibration's drives, in time order (${fmt(status.driving_s / 60, 0)} min of driving)`,
          status.pending_drive_ids.length ? `; ${status.pending_drive_ids.length} still processing` : "", "."));
    }
    if (status.learning) parts.push(learningLine(status.learning));
    for (const text of status.notes || []) parts.push(el("p", { class: "muted" }, text));
    parts.push(resetForm());
    statusCard.replaceChildren(...parts);
    // Learning goes on in a worker after each drive: show its progress as it comes.
    if (status.learning && !status.rejudging_drives && document.contains(statusCard)) {
      setTimeout(() => document.contains(statusCard) && renderStatus(), 10000);
    }
    // A worker is judging drives again (a recalibration, a late upload): show its result.
    if (status.rejudging_drives && document.contains(statusCard)) setTimeout(renderStatus, 2000);
  }

  // What the drives show changed since a calibration: a proposed swap is applied (a new
  // record) or dismissed here, and so are new tires the worker would not learn by itself;
  // other new tires started learning by themselves.
  async function renderChanges() {
    const { items } = await apiPage(`/api/vehicles/${vehicleId}/changes?limit=20`);
    changesCard.hidden = !items.length;
    if (!items.length) return;
    const message = el("p", { id: "change-message", role: "status" });
    const act = async (change, what) => {
      try {
        await api(`/api/vehicles/${vehicleId}/changes/${change.id}/${what}`, { method: "POST" });
        await reload();
      } catch (error) {
        message.className = "error";
        message.textContent = `Not ${what === "apply" ? "applied" : "dismissed"}: ${error.message}`;
      }
    };
    const rows = items.map((c) => el("tr", { "data-change": c.id, "data-status": c.status },
      el("td", {}, when(c.created_at)),
      el("td", {}, c.kind === "swap" ? `${c.name}?`
        : (c.status === CHANGE_STATUS.proposed && PROPOSED_TEXT[c.kind]) || CHANGE_TEXT[c.kind] || c.kind),
      el("td", {}, c.drive_id ? el("a", { href: `/drives/${c.drive_id}` }, `drive ${c.drive_id}`) : "—"),
      el("td", {}, c.calibration_id ? `against #${c.calibration_id}` : "—"),
      el("td", {}, c.status === CHANGE_STATUS.proposed
        ? el("span", { class: "inline needs-engineer" },
          el("button", { type: "button", "data-apply": c.id, onclick: () => act(c, "apply") },
            APPLY_TEXT[c.kind] || "Apply"),
          el("button", { type: "button", class: "secondary", "data-dismiss": c.id, onclick: () => act(c, "dismiss") },
            "Dismiss"))
        : [c.status, c.result_calibration_id ? ` (record #${c.result_calibration_id})` : ""])));
    changesCard.replaceChildren(el("b", {}, "Changes the drives show"),
      el("div", { class: "scroll" }, el("table", { id: "change-list" },
        el("thead", {}, el("tr", {}, ["Found", "What", "Drive", "Calibration", "State"]
          .map((h) => el("th", { scope: "col" }, h)))),
        el("tbody", {}, rows))),
      items.some((c) => c.kind === "swap")
        ? el("p", { class: "muted" }, "A swap moves the calibrated tire values to the wheels the tires went to; ",
          "the tooth errors stay with their hubs. The new record becomes active, and every drive since is judged again.")
        : "",
      message);
  }

  // The driver's reset button: the tires were changed or inflated, learn them again.
  function resetForm() {
    const resetNote = el("input", { id: "reset-note", maxlength: 2000, placeholder: "e.g. new winter tires",
                                    "aria-label": "what was changed" });
    const message = el("span", { id: "reset-message", role: "status" });
    const button = el("button", { type: "button", class: "secondary", id: "reset" },
      "Tires changed or inflated: learn again");
    button.addEventListener("click", async () => {
      button.disabled = true;
      try {
        await api(`/api/vehicles/${vehicleId}/reset`, {
          method: "POST", headers: { "content-type": "application/json" },
          body: JSON.stringify({ note: resetNote.value.trim() || null }),
        });
        await reload();
      } catch (error) {
        message.className = "error";
        message.textContent = `Not reset: ${error.message}`;
        button.disabled = false;
      }
    });
    return el("details", { class: "manage needs-engineer", id: "reset-box" },
      el("summary", {}, "Tires changed, swapped back or inflated?"),
      el("p", { class: "muted" }, "Learning again stops judging against the active calibration at once; the next ",
        "5 min of driving (above the calibration's minimum speed) are learned from, and the new record becomes ",
        "active by itself unless a tire looks or measures low. Meanwhile each drive is judged wheel against wheel. ",
        "Activating a record below rolls back."),
      el("div", { class: "inline" }, button, resetNote, message));
  }

  async function renderCalibrations() {
    const history = await api(`/api/vehicles/${vehicleId}/calibrations`);
    const heading = el("b", {}, "Calibrations");
    if (!history.length) {
      calibrationCard.replaceChildren(heading, el("p", { class: "muted" },
        "None yet. A calibration learns each tire's resonance at nominal pressure from drives you ",
        "choose, like the driver's calibrate button of an indirect TPMS (thesis section 5.3.4)."));
      return;
    }
    const rows = history.map((c) => el("tr", { "data-calibration": c.id, class: c.active ? "active" : "" },
      el("td", {}, `#${c.id}`),
      el("td", {}, when(c.created_at), el("div", { class: "muted" }, SOURCE_TEXT[c.source] || c.source)),
      el("td", {}, c.sources.map((s) => el("div", {}, el("a", { href: `/drives/${s.drive_id}` }, `drive ${s.drive_id}`),
        ` ${s.label || ""} (${when(s.started_at || s.created_at)})`))),
      el("td", {}, c.note || "—"),
      el("td", {}, WHEELS.filter((w) => c.wheels[w]).map((w) => el("div", { class: "nowrap" },
        `${w} ${fmt(c.wheels[w].resonance_hz)} ± ${fmt(c.wheels[w].resonance_hz_std)} Hz`))),
      el("td", {}, (() => {
        const slope = Object.values(c.wheels)[0]?.speed_slope_hz_per_kmh;
        const ref = Object.values(c.wheels)[0]?.reference_speed_kmh;
        return slope ? `${fmt(slope * 100, 2)} Hz per 100 km/h around ${fmt(ref, 0)} km/h` : "none shown by the data";
      })()),
      el("td", {}, c.active ? el("span", { class: "status done" }, "active")
        : el("button", { type: "button", class: "secondary needs-engineer", "data-activate": c.id,
                         onclick: () => activate(c.id) }, "Activate"))));
    calibrationCard.replaceChildren(heading,
      el("div", { class: "scroll" }, el("table", { id: "calibration-history" },
        el("thead", {}, el("tr", {}, ["Record", "Made", "Learned from", "Note", "Nominal resonance ± spread",
          "Speed dependence", "State"].map((h) => el("th", { scope: "col" }, h)))),
        el("tbody", {}, rows))),
      el("p", { class: "muted" }, "Records never change. Activating an older one rolls back to it; every drive is ",
        "judged again against the active record, without reprocessing (a long history by a worker: the status says so meanwhile)."));
  }

  async function activate(calibrationId) {
    await api(`/api/calibrations/${calibrationId}/activate`, { method: "POST" });
    calibrateMessage.className = "";
    calibrateMessage.textContent = `Calibration #${calibrationId} is active again.`;
    await reload();
  }

  async function calibrate() {
    calibrateMessage.className = "";
    calibrateMessage.textContent = "Learning…";
    try {
      const record = await api(`/api/vehicles/${vehicleId}/calibrations`, {
        method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify({ drive_ids: [...selected], note: note.value.trim() || null }),
      });
      calibrateMessage.textContent = `Calibration #${record.id} learned from ${record.drive_ids.length} drive(s) and active.`;
      selected.clear();
      note.value = "";
      await reload();
    } catch (error) {
      calibrateMessage.className = "error";
      calibrateMessage.setAttribute("role", "alert");
      calibrateMessage.textContent = `Not calibrated: ${error.message}`;
    }
  }
  calibrateButton.addEventListener("click", calibrate);

  async function addToCampaign() {
    const name = campaignName.value.trim();
    campaignMessage.className = "";
    if (!name) {
      campaignMessage.className = "error";
      campaignMessage.textContent = "Name the campaign first.";
      campaignName.focus();
      return;
    }
    try {
      const campaignId = await campaignNamed(name);
      const answer = await joinCampaign(campaignId, [...selected]);
      campaignMessage.replaceChildren(`${answer.added} drive(s) added, ${answer.drive_count} in all: `,
        el("a", { href: `/campaigns/${campaignId}` }, name));
    } catch (error) {
      campaignMessage.className = "error";
      campaignMessage.textContent = `Not added: ${error.message}`;
    }
  }
  campaignButton.addEventListener("click", addToCampaign);

  function updateButton() {
    calibrateButton.disabled = selected.size === 0;
    campaignButton.disabled = selected.size === 0;
    calibrateButton.textContent = selected.size
      ? `Calibrate from ${selected.size} selected drive${selected.size > 1 ? "s" : ""}` : "Calibrate from selected drives";
  }

  function render() {
    // The server sent only the drives the filter lets through (`narrowing`).
    const shown = [...drives].sort((a, b) => {
      const va = sortValue(a, sort.key), vb = sortValue(b, sort.key);
      return (va > vb ? 1 : va < vb ? -1 : 0) * sort.dir;
    });
    if (!total && !narrowing()) {
      tableHolder.replaceChildren(el("div", { class: "empty" },
        "No drives yet: drop drive logs on the box above."));
    } else if (!shown.length) {
      tableHolder.replaceChildren(el("div", { class: "empty" }, "No drive matches the filter."));
    } else {
      // Ticking drives is for calibrating and campaigns: a viewer has neither, so no boxes.
      const header = [el("th", { scope: "col", class: "needs-engineer" }, el("span", { class: "sr-only" }, "Select"))];
      // Sorting is a button in each header, so the keyboard reaches it; aria-sort says the order.
      header.push(...[["id", "Drive"], ["date", "Driven"], ["label", "Label"], ["status", "Status"],
        ["duration", "Duration (s)"]].map(([key, title]) => el("th", { class: "sortable", "data-sort": key, scope: "col",
          "aria-sort": sort.key === key ? (sort.dir > 0 ? "ascending" : "descending") : "none" },
          el("button", { type: "button", class: "sort", "data-sort-button": key,
            onclick: () => { sort = { key, dir: sort.key === key ? -sort.dir : 1 }; render();
                             tableHolder.querySelector(`[data-sort-button=${key}]`)?.focus(); } }, title))));
      const calibrated = Object.values(assessments).some((a) => a.basis === BASIS.calibration);
      header.push(el("th", { scope: "col" }, calibrated ? "Tire state vs calibration" : "Tire state (wheel vs wheel: not calibrated)"),
        el("th", { scope: "col" }, "Mean resonance per wheel (Hz)"), el("th", { scope: "col" }, "Pressures (kPa)"));
      tableHolder.replaceChildren(el("div", { class: "scroll" }, el("table", {}, el("thead", {}, el("tr", {}, header)),
        el("tbody", {}, shown.map((d) => {
          const box = el("input", { type: "checkbox", "data-select": d.id, "aria-label": `select drive ${d.id}`,
                                    disabled: d.status !== STATUS.done, checked: selected.has(d.id) });
          box.addEventListener("change", () => {
            if (box.checked) selected.add(d.id); else selected.delete(d.id);
            updateButton();
          });
          const verdict = assessments[d.id];
          return el("tr", { "data-drive": d.id },
            el("td", { class: "needs-engineer" }, box),
            el("td", {}, el("a", { href: `/drives/${d.id}` }, String(d.id))),
            // When it was driven: its start, else (the file did not say) when it was uploaded.
            el("td", { class: "nowrap" }, d.started_at ? when(d.started_at)
              : [when(d.created_at), el("div", { class: "muted" }, "uploaded (no start given)")]),
            el("td", {}, d.label || "—"),
            el("td", {}, statusBadge(d.status), d.warnings && d.warnings.length
              ? el("span", { class: "chip state-warning", title: d.warnings.join(" ") }, "ABS spec?") : ""),
            el("td", {}, fmt(d.duration_s, 0)),
            el("td", { class: "verdict" }, stateChips(d, verdict)),
            el("td", {}, WHEELS.filter((w) => d.wheels[w]).map((w) =>
              el("span", { class: "chip" }, `${w} ${fmt(d.wheels[w].resonance_hz_mean)}`))),
            el("td", {}, d.pressures_kpa ? Object.entries(d.pressures_kpa).map(([w, p]) =>
              el("span", { class: "chip" }, `${w} ${p.before ?? "?"}${p.after !== undefined ? "→" + p.after : ""}`)) : "—"),
          );
        })))));
    }
    updateButton();
    drawPlot(shown);
  }

  function drawPlot(shown) {
    const done = shown.filter((d) => d.status === STATUS.done);
    if (!done.length) {
      plotNode.replaceChildren(el("div", { class: "empty" }, "Processed drives appear here."));
      return;
    }
    const symbols = { FL: "circle", FR: "square", RL: "diamond", RR: "triangle-up" };
    // One category per drive id; a drive without a label is still "#8", never 8.5 on an axis.
    const category = (d) => plotText(`#${d.id} ${d.label || ""}`.trim());
    const measured = (d, w) => d.pressures_kpa?.[w]?.before ?? null;
    const traces = [];
    let unmeasuredShown = false;
    for (const w of WHEELS) {
      const rows = done.filter((d) => d.wheels[w] && d.wheels[w].resonance_hz_mean != null);
      const points = (list) => ({ x: list.map(category), y: list.map((d) => d.wheels[w].resonance_hz_mean),
        error_y: { type: "data", array: list.map((d) => d.wheels[w].resonance_hz_std || 0), visible: true, thickness: 1 } });
      traces.push({
        name: w, type: "scatter", mode: "markers", legendgroup: w, ...points(rows.filter((d) => measured(d, w) !== null)),
        marker: { symbol: symbols[w], size: 11, color: rows.filter((d) => measured(d, w) !== null).map((d) => measured(d, w)),
                  // Low measured pressure red, nominal green.
                  colorscale: [[0, "#d73027"], [0.5, "#fee08b"], [1, "#1a9850"]], cmin: (vehicle.nominal_pressure_kpa || 200) * 0.6,
                  cmax: (vehicle.nominal_pressure_kpa || 200) * 1.05,
                  colorbar: w === "FL" ? { title: { text: "measured kPa" } } : undefined,
                  showscale: w === "FL", line: { width: 1, color: "#333" } },
      });
      // A tire nobody measured has no colour to take: hollow and grey, and the legend says so.
      const unmeasured = rows.filter((d) => measured(d, w) === null);
      if (unmeasured.length) {
        traces.push({ name: "no measured pressure (hollow)", type: "scatter", mode: "markers", legendgroup: "unmeasured",
          showlegend: !unmeasuredShown, ...points(unmeasured),
          marker: { symbol: `${symbols[w]}-open`, size: 11, color: "#5a6472", line: { width: 1.5 } } });
        unmeasuredShown = true;
      }
    }
    plot(plotNode, traces, {
      title: { text: "Mean resonance per drive and wheel" },
      xaxis: { title: { text: "drive" }, type: "category" }, yaxis: { title: { text: "resonance frequency (Hz)" } },
    }, {}, { vehicle: vehicle.name, plot: "resonance-per-drive" });
  }

  // A new narrowing starts again from its newest page; typing is let settle first.
  let narrowingTimer;
  for (const input of [filter, from, to]) {
    input.addEventListener("input", () => {
      clearTimeout(narrowingTimer);
      narrowingTimer = setTimeout(() => {
        offset = null;
        const here = new URL(window.location.href);
        here.search = narrowing();
        window.history.replaceState(null, "", here);
        reload({ tableOnly: true });
      }, 250);
    });
  }
  setMain(
    el("a", { class: "skip-inline", href: "#drives" }, "Jump to the drives table"),
    el("h1", {}, vehicle.name),
    el("div", { class: "card facts" },
      el("div", {}, el("b", {}, "ABS ring"), `${vehicle.teeth} teeth`),
      el("div", {}, el("b", {}, "Counter clock"), `${fmt(vehicle.clock_period_s * 1e6, 2)} µs, ${vehicle.counter_bits}-bit`),
      el("div", {}, el("b", {}, "Tire"), vehicle.tire || "—"),
      el("div", {}, el("b", {}, "Nominal pressure"), vehicle.nominal_pressure_kpa ? `${vehicle.nominal_pressure_kpa} kPa` : "—"),
      el("div", {}, el("b", {}, "Rolling radius"), `${fmt(vehicle.effective_rolling_radius_m * 1000, 0)} mm`,
        el("span", { class: "muted" }, ` (${vehicle.rolling_radius_source})`)),
    ),
    vehicleEditor(vehicle, () => vehiclePage(vehicleId)),
    reprocessPanel(vehicleId, reload),
    statusCard,
    changesCard,
    calibrationCard,
    el("div", { class: "needs-engineer" }, el("h2", {}, "Upload drives"), uploadBox(vehicleId, reload)),
    el("h2", {}, "Resonance per drive"), plotNode,
    el("h2", { id: "drives", tabindex: "-1" }, "Drives"), el("div", { class: "inline" }, filter, " from ", from, " to ", to),
    el("div", { class: "inline calibrate needs-engineer" }, calibrateButton, note, calibrateMessage),
    el("div", { class: "inline needs-engineer" }, campaignButton, campaignName, campaignSuggestions("campaign-names"),
      campaignMessage),
    el("p", { class: "muted needs-engineer" }, "To calibrate, tick drives taken at nominal pressure (two minutes or more above ",
      "30 km/h each; they must agree with each other) and press the button. The new record becomes active."),
    pagerHolder,
    tableHolder,
    el("h2", {}, "History"),
    history,
  );
  await reload();
}

// Each drive's tires as the server judged them: vs the calibration, else wheel vs wheel (the
// header says which).
function stateChips(drive, verdict) {
  if (drive.status !== STATUS.done || !verdict) return "—";
  return WHEELS.filter((w) => verdict.wheels[w]).map((w) => wheelChip(w, verdict.wheels[w]));
}

function sortValue(d, key) {
  if (key === "date") return d.started_at || d.created_at;
  if (key === "duration") return d.duration_s ?? -1;
  if (key === "label") return (d.label || "").toLowerCase();
  return d[key];
}

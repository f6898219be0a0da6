import { api, el, fmt, plot, setMain, statusBadge, when, WHEELS } from "./util.js";
import { uploadBox } from "./upload.js";

export async function vehiclePage(vehicleId) {
  const vehicle = await api(`/api/vehicles/${vehicleId}`);
  document.title = `${vehicle.name} · TPMS`;
  const tableHolder = el("div", { id: "drives-table" });
  const plotNode = el("div", { class: "plot", id: "vehicle-resonance" });
  const filter = el("input", { placeholder: "filter by label", id: "label-filter" });
  const from = el("input", { type: "date", id: "date-from" });
  const to = el("input", { type: "date", id: "date-to" });
  let drives = [];
  let sort = { key: "id", dir: 1 };

  async function reload() {
    drives = await api(`/api/drives?vehicle_id=${vehicleId}`);
    render();
  }

  function visible() {
    const text = filter.value.trim().toLowerCase();
    return drives.filter((d) => {
      const day = (d.started_at || d.created_at).slice(0, 10);
      return (!text || (d.label || "").toLowerCase().includes(text))
        && (!from.value || day >= from.value) && (!to.value || day <= to.value);
    });
  }

  function render() {
    const shown = visible().sort((a, b) => {
      const va = sortValue(a, sort.key), vb = sortValue(b, sort.key);
      return (va > vb ? 1 : va < vb ? -1 : 0) * sort.dir;
    });
    if (!drives.length) {
      tableHolder.replaceChildren(el("div", { class: "empty" },
        "No drives yet: drop drive logs on the box above."));
    } else {
      const header = [["id", "Drive"], ["date", "Date"], ["label", "Label"], ["status", "Status"],
        ["duration", "Duration (s)"]].map(([key, title]) => el("th", { class: "sortable", "data-sort": key,
          onclick: () => { sort = { key, dir: sort.key === key ? -sort.dir : 1 }; render(); } }, title));
      header.push(el("th", {}, "Mean resonance per wheel (Hz)"), el("th", {}, "Pressures (kPa)"));
      tableHolder.replaceChildren(el("table", {}, el("thead", {}, el("tr", {}, header)),
        el("tbody", {}, shown.map((d) => el("tr", { "data-drive": d.id },
          el("td", {}, el("a", { href: `/drives/${d.id}` }, String(d.id))),
          el("td", {}, when(d.started_at || d.created_at)),
          el("td", {}, d.label || "—"),
          el("td", {}, statusBadge(d.status)),
          el("td", {}, fmt(d.duration_s, 0)),
          el("td", {}, WHEELS.filter((w) => d.wheels[w]).map((w) =>
            el("span", { class: "chip" }, `${w} ${fmt(d.wheels[w].resonance_hz_mean)}`))),
          el("td", {}, d.pressures_kpa ? Object.entries(d.pressures_kpa).map(([w, p]) =>
            el("span", { class: "chip" }, `${w} ${p.before ?? "?"}${p.after !== undefined ? "→" + p.after : ""}`)) : "—"),
        )))));
    }
    drawPlot(shown);
  }

  function drawPlot(shown) {
    const done = shown.filter((d) => d.status === "done");
    if (!done.length) {
      plotNode.replaceChildren(el("div", { class: "empty" }, "Processed drives appear here."));
      return;
    }
    const symbols = { FL: "circle", FR: "square", RL: "diamond", RR: "triangle-up" };
    const traces = WHEELS.map((w) => {
      const rows = done.filter((d) => d.wheels[w] && d.wheels[w].resonance_hz_mean != null);
      return {
        name: w, type: "scatter", mode: "markers",
        x: rows.map((d) => `#${d.id} ${d.label || ""}`.trim()),
        y: rows.map((d) => d.wheels[w].resonance_hz_mean),
        error_y: { type: "data", array: rows.map((d) => d.wheels[w].resonance_hz_std || 0), visible: true, thickness: 1 },
        marker: { symbol: symbols[w], size: 11,
                  color: rows.map((d) => d.pressures_kpa?.[w]?.before ?? null),
                  // Low measured pressure red, nominal green.
                  colorscale: [[0, "#d73027"], [0.5, "#fee08b"], [1, "#1a9850"]], cmin: (vehicle.nominal_pressure_kpa || 200) * 0.6,
                  cmax: (vehicle.nominal_pressure_kpa || 200) * 1.05,
                  colorbar: w === "FL" ? { title: { text: "measured kPa" } } : undefined,
                  showscale: w === "FL", line: { width: 1, color: "#333" } },
      };
    });
    plot(plotNode, traces, {
      title: { text: "Mean resonance per drive and wheel (Fig. 5.8b / 5.9)" },
      xaxis: { title: { text: "drive" } }, yaxis: { title: { text: "resonance frequency (Hz)" } },
    });
  }

  for (const input of [filter, from, to]) input.addEventListener("input", render);
  setMain(
    el("h1", {}, vehicle.name),
    el("div", { class: "card facts" },
      el("div", {}, el("b", {}, "ABS ring"), `${vehicle.teeth} teeth`),
      el("div", {}, el("b", {}, "Counter clock"), `${fmt(vehicle.clock_period_s * 1e6, 2)} µs, ${vehicle.counter_bits}-bit`),
      el("div", {}, el("b", {}, "Tire"), vehicle.tire || "—"),
      el("div", {}, el("b", {}, "Nominal pressure"), vehicle.nominal_pressure_kpa ? `${vehicle.nominal_pressure_kpa} kPa` : "—"),
    ),
    el("div", { class: "card", id: "calibrations" }, el("b", {}, "Calibrations"),
      el("p", { class: "muted" }, "Calibration records for this vehicle will be managed here.")),
    el("h2", {}, "Upload drives"), uploadBox(vehicleId, reload),
    el("h2", {}, "Resonance per drive"), plotNode,
    el("h2", {}, "Drives"), el("div", { class: "inline" }, filter, " from ", from, " to ", to), tableHolder,
  );
  await reload();
}

function sortValue(d, key) {
  if (key === "date") return d.started_at || d.created_at;
  if (key === "duration") return d.duration_s ?? -1;
  if (key === "label") return (d.label || "").toLowerCase();
  return d[key];
}


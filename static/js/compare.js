import { api, BASIS, el, plot, plotText, pressureState, setMain, STATUS, WHEEL_COLORS, WHEELS } from "./util.js";

// Five drives overlaid stay apart: a qualitative palette (Tableau 10).
const DRIVE_COLORS = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1",
  "#ff9da7", "#9c755f", "#bab0ac"];

export async function comparePage() {
  document.title = "Compare · TPMS";
  const [vehicles, drives] = await Promise.all([api("/api/vehicles"), api("/api/drives")]);
  const vehicleById = new Map(vehicles.map((v) => [v.id, v]));
  const done = drives.filter((d) => d.status === STATUS.done);
  if (!done.length) {
    setMain(el("h1", {}, "Fleet comparison"),
      el("div", { class: "empty" }, "No processed drives yet: upload drives on a vehicle's page."));
    return;
  }
  const group = el("select", { id: "group-by" }, [["vehicle", "vehicle"], ["tire", "tire"],
    ["pressure", "pressure state"]].map(([v, t]) => el("option", { value: v }, t)));
  const metric = el("select", { id: "metric" }, [["deviation", "deviation from calibration"],
    ["resonance", "mean resonance"]].map(([v, t]) => el("option", { value: v }, t)));
  // Each drive judged against its vehicle's active calibration, one request per vehicle.
  const verdicts = new Map();
  await Promise.all(vehicles.map(async (v) => {
    for (const [id, a] of Object.entries(await api(`/api/vehicles/${v.id}/assessments`))) {
      verdicts.set(Number(id), a);
    }
  }));
  const deviation = (d, w) => {
    const a = verdicts.get(d.id);
    return a && a.wheels[w] && a.basis === BASIS.calibration ? a.wheels[w].deviation_hz : null;
  };
  const spread = el("div", { class: "plot", id: "plot-spread" });
  const overlay = el("div", { class: "plot", id: "plot-overlay" });
  const describe = (d) => `#${d.id} ${vehicleById.get(d.vehicle_id)?.name || ""} · ${d.label || ""} · ` +
    `${(d.started_at || d.created_at).slice(0, 10)}`;
  const picker = el("select", { id: "drive-picker", multiple: true, size: 8, "aria-label": "drives to overlay" },
    done.map((d) => el("option", { value: d.id }, describe(d))));
  for (const option of [...picker.options].slice(0, 2)) option.selected = true;
  const search = el("input", { id: "drive-search", type: "search", placeholder: "search drives: vehicle, label, date",
                               "aria-label": "search drives" });
  search.addEventListener("input", () => {
    const text = search.value.trim().toLowerCase();
    for (const option of picker.options) option.hidden = Boolean(text) && !option.text.toLowerCase().includes(text);
  });
  const overlayWheel = el("select", { id: "overlay-wheel", "aria-label": "wheel to overlay" },
    WHEELS.map((w) => el("option", { value: w }, w)));

  // Vehicles are told apart by id (names are unique now, but the id is what stays).
  function groupOf(d, wheel) {
    const v = vehicleById.get(d.vehicle_id);
    if (group.value === "tire") return plotText(v?.tire || "unknown tire");
    if (group.value === "pressure") return pressureState(d, v, wheel);
    return plotText(`${v?.name || "vehicle"} (#${d.vehicle_id})`);
  }

  function drawSpread() {
    const byDeviation = metric.value === "deviation";
    const value = (d, w) => (byDeviation ? deviation(d, w) : d.wheels[w]?.resonance_hz_mean);
    const traces = WHEELS.map((w) => {
      const rows = done.filter((d) => d.wheels[w] && value(d, w) != null);
      return { type: "box", name: w, x: rows.map((d) => groupOf(d, w)), y: rows.map((d) => value(d, w)),
               boxpoints: "all", jitter: 0.4, pointpos: 0, marker: { color: WHEEL_COLORS[w] },
               text: rows.map((d) => plotText(`drive ${d.id}: ${d.label || ""}`)) };
    });
    const skipped = byDeviation ? done.filter((d) => verdicts.get(d.id)?.basis !== BASIS.calibration).length : 0;
    spreadNote.textContent = byDeviation
      ? "Deviation of each wheel's resonance from its vehicle's active calibration (recent driving of each drive): " +
        "below about -0.6 Hz a tire has lost pressure, and a vehicle with all four tires low stands out as a whole." +
        (skipped ? ` ${skipped} drive(s) of vehicles without a calibration are not shown.` : "")
      : "Mean resonance of each wheel over each drive; vehicles and tires differ by a few Hz at nominal pressure.";
    plot(spread, traces, { title: { text: byDeviation ? "Deviation from calibration per drive, by group and wheel"
      : "Mean resonance per drive, by group and wheel" }, boxmode: "group",
      xaxis: { title: { text: group.options[group.selectedIndex].text } },
      yaxis: { title: { text: byDeviation ? "deviation from calibration (Hz)" : "resonance frequency (Hz)" } } });
  }

  // One colour per drive, one wheel at a time: five drives stay readable.
  async function drawOverlay() {
    const ids = [...picker.selectedOptions].map((o) => Number(o.value));
    const w = overlayWheel.value;
    const tracks = await Promise.all(ids.map((id) => api(`/api/drives/${id}/resonance?max_points=1500`)));
    const traces = [];
    tracks.forEach((track, i) => {
      const r = track.wheels[w];
      if (!r) return;
      const d = done.find((x) => x.id === ids[i]);
      traces.push({ type: "scatter", mode: "lines", x: r.t_s, y: r.f_hz, name: plotText(describe(d)),
                    line: { color: DRIVE_COLORS[i % DRIVE_COLORS.length], width: 1.5 } });
    });
    await plot(overlay, traces, { title: { text: `Resonance tracks of the selected drives, ${w}` },
      legend: { orientation: "h", y: -0.25 },
      xaxis: { title: { text: "time since drive start (s)" } }, yaxis: { title: { text: "resonance frequency (Hz)" } } },
      {}, { plot: "overlay", wheel: w });
  }

  const spreadNote = el("p", { class: "muted", id: "spread-note" });
  group.addEventListener("change", drawSpread);
  metric.addEventListener("change", drawSpread);
  picker.addEventListener("change", drawOverlay);
  overlayWheel.addEventListener("change", drawOverlay);
  setMain(el("h1", {}, "Fleet comparison"),
    el("div", { class: "inline" }, el("label", {}, "Show ", metric), " ", el("label", {}, " grouped by ", group)),
    spread, spreadNote,
    el("h2", {}, "Overlay"), el("p", { class: "muted" }, "Select two or more drives (Ctrl/⌘-click)."),
    el("div", { class: "inline" }, search, el("label", {}, " wheel ", overlayWheel)),
    el("div", { class: "grid" }, picker, overlay));
  drawSpread();
  await drawOverlay();
}

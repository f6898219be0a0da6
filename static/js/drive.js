import { api, el, fmt, plot, setMain, statusBadge, when, WHEEL_COLORS, WHEELS } from "./util.js";
import { summary, verdictTable } from "./pressure.js";

export async function drivePage(driveId) {
  const drive = await api(`/api/drives/${driveId}`);
  const vehicle = await api(`/api/vehicles/${drive.vehicle_id}`);
  document.title = `Drive ${driveId} · TPMS`;
  const header = [
    el("h1", {}, el("a", { href: `/vehicles/${vehicle.id}` }, vehicle.name), " · ", drive.label || `drive ${drive.id}`),
    el("div", { class: "card facts" },
      el("div", {}, el("b", {}, "Status"), statusBadge(drive.status)),
      el("div", {}, el("b", {}, "Started"), when(drive.started_at)),
      el("div", {}, el("b", {}, "Duration"), drive.duration_s ? `${fmt(drive.duration_s, 0)} s` : "—"),
      el("div", {}, el("b", {}, "File"), el("a", { href: `/api/drives/${drive.id}/file` }, drive.original_filename),
        ` (${drive.file_format}, ${(drive.file_size / 1e6).toFixed(1)} MB)`),
      el("div", {}, el("b", {}, "Pipeline"), drive.pipeline_version || "—"),
      el("div", {}, el("b", {}, "Data"), el("a", { href: `/api/drives/${drive.id}/resonance?format=csv` }, "resonance CSV"),
        " · ", el("a", { href: `/api/drives/${drive.id}/speed?format=csv` }, "speed CSV")),
    ),
  ];
  if (drive.status !== "done") {
    const message = drive.status === "failed"
      ? el("div", { class: "empty error", id: "drive-state" }, `Processing failed: ${drive.error}. `,
          "Fix the file and upload it again, or reprocess after a pipeline update.")
      : el("div", { class: "empty", id: "drive-state" }, `This drive is ${drive.status}; the page updates when it is done.`);
    setMain(...header, message);
    if (drive.status !== "failed") setTimeout(() => drivePage(driveId), 1500);
    return;
  }
  const assessment = await api(`/api/drives/${driveId}/assessment`);
  const wheels = WHEELS.filter((w) => drive.wheels[w]);
  const wheelSelect = el("select", { id: "wheel-select" }, wheels.map((w) => el("option", { value: w }, w)));
  const nodes = Object.fromEntries(["speed", "resonance", "spectrogram", "periodogram", "teeth"].map(
    (name) => [name, el("div", { class: "plot", id: `plot-${name}` })]));
  setMain(...header, ...specWarnings(drive), pressureCard(assessment, vehicle.id),
    el("div", { class: "grid" }, nodes.speed, nodes.resonance),
    el("div", { class: "inline" }, el("label", {}, "Wheel for the plots below: "), wheelSelect),
    el("div", { class: "grid" }, nodes.spectrogram, nodes.periodogram),
    el("div", { class: "grid" }, nodes.teeth, quality(drive, wheels)));

  let window_ = null;  // [t0, t1] after a zoom
  const query = () => (window_ ? `&t0_s=${window_[0]}&t1_s=${window_[1]}` : "");

  // Per-drive data that zooming does not change, fetched once and at once with the rest.
  const fixed = Promise.all([api(`/api/drives/${driveId}/periodogram`),
                             api(`/api/drives/${driveId}/tooth_errors`)]);

  async function drawSeries() {
    const [speed, resonance] = await Promise.all([
      api(`/api/drives/${driveId}/speed?max_points=2000${query()}`),
      api(`/api/drives/${driveId}/resonance?max_points=2000${query()}`),
    ]);
    const range = window_ ? { range: window_ } : {};
    await plot(nodes.speed, wheels.map((w) => ({
      name: w, type: "scatter", mode: "lines", x: speed.wheels[w].t_s, y: speed.wheels[w].speed_kmh,
      customdata: speed.wheels[w].speed_rad_s,
      hovertemplate: `${w} %{y:.1f} km/h (%{customdata:.2f} rad/s)<extra></extra>`,
      line: { color: WHEEL_COLORS[w], width: 1 } })),
      { title: { text: "Wheel speed" }, xaxis: { title: { text: "time (s)" }, ...range },
        yaxis: { title: { text: "speed (km/h)" } } });
    const traces = referenceTraces(resonance, assessment, wheels);
    for (const w of wheels) {
      const r = resonance.wheels[w];
      const upper = r.f_hz.map((f, i) => f + r.std_hz[i]);
      const lower = r.f_hz.map((f, i) => f - r.std_hz[i]);
      traces.push({ x: r.t_s, y: upper, mode: "lines", line: { width: 0 }, showlegend: false,
                    hoverinfo: "skip", type: "scatter" });
      traces.push({ x: r.t_s, y: lower, mode: "lines", line: { width: 0 }, fill: "tonexty",
                    fillcolor: WHEEL_COLORS[w] + "33", name: `${w} ±1σ`, hoverinfo: "skip", type: "scatter" });
      traces.push({ x: r.t_s, y: r.f_hz, mode: "lines+markers", name: w, type: "scatter",
                    line: { color: WHEEL_COLORS[w] }, marker: { size: 3 } });
    }
    await plot(nodes.resonance, traces, { title: { text: "Resonance over time (Fig. 5.7 / 5.10)" },
      xaxis: { title: { text: "time (s)" }, ...range }, yaxis: { title: { text: "resonance frequency (Hz)" } },
      ...warningMarks(assessment, wheels.some((w) => resonance.wheels[w].t_s.length)) });
    return resonance;
  }

  async function drawWheel(resonance, spectrogram) {
    const w = wheelSelect.value;
    const [spec, [periodogram, teeth]] = await Promise.all([
      spectrogram || api(`/api/drives/${driveId}/spectrogram?wheel=${w}&max_columns=400${query()}`),
      fixed,
    ]);
    const r = resonance.wheels[w];
    await plot(nodes.spectrogram, [
      { type: "heatmap", x: spec.t_s, y: spec.f_hz, z: transpose(spec.power_db), colorscale: "Viridis",
        colorbar: { title: { text: "dB" } }, name: "power", zsmooth: false },
      { type: "scatter", mode: "lines", x: r.t_s, y: r.f_hz, name: `${w} resonance track`,
        line: { color: "#fff", width: 2 } },
    ], { title: { text: `Spectrogram of the corrected speed, ${w} (Fig. 5.4)` },
         xaxis: { title: { text: "time (s)" } }, yaxis: { title: { text: "frequency (Hz)" }, range: [0, 120] } });
    const p = periodogram.wheels[w];
    await plot(nodes.periodogram, [
      { type: "scatter", mode: "lines", x: p.f_hz, y: p.raw_db, name: "raw speed (2.15)", line: { color: "#999" } },
      { type: "scatter", mode: "lines", x: p.f_hz, y: p.corrected_db, name: "corrected speed (2.59)", line: { color: "#1f6feb" } },
    ], { title: { text: `Periodogram, raw vs corrected, ${w} (Fig. 1.3 / 5.6)` },
         xaxis: { title: { text: "frequency (Hz)" } }, yaxis: { title: { text: "power density (dB re (rad/s)²/Hz)" } } });
    const t = teeth.wheels[w];
    await plot(nodes.teeth, [{ type: "bar", x: t.tooth_errors_rad.map((_, i) => i), y: t.tooth_errors_rad.map((v) => v * 1e3),
      error_y: { type: "data", array: t.std_error_rad.map((v) => v * 1e3), visible: true }, name: `${w} tooth errors`,
      marker: { color: WHEEL_COLORS[w] } }],
      { title: { text: `Estimated tooth errors, ${w} (eq. 2.57)` }, xaxis: { title: { text: "tooth index" } },
        yaxis: { title: { text: "tooth error (mrad)" } } });
  }

  // Start every request before drawing anything: the spectrogram is the slowest.
  const firstSpectrogram = api(`/api/drives/${driveId}/spectrogram?wheel=${wheelSelect.value}&max_columns=400`);
  let resonance = await drawSeries();
  await drawWheel(resonance, firstSpectrogram);
  wheelSelect.addEventListener("change", () => drawWheel(resonance));
  // Zooming a time range refetches that range at full detail.
  for (const node of [nodes.speed, nodes.resonance]) {
    node.on("plotly_relayout", async (event) => {
      // Drag-zoom reports range[0]/range[1]; Plotly.relayout(..., {"xaxis.range": [a, b]}) the pair.
      const pair = event["xaxis.range"] || [];
      const t0 = event["xaxis.range[0]"] ?? pair[0], t1 = event["xaxis.range[1]"] ?? pair[1];
      if (t0 !== undefined && t1 !== undefined) window_ = [t0, t1];
      else if (event["xaxis.autorange"]) window_ = null;
      else return;
      resonance = await drawSeries();
      await drawWheel(resonance);
      document.body.dataset.zoomed = window_ ? "true" : "false";
    });
  }
}

function transpose(rows) {
  if (!rows.length) return [];
  return rows[0].map((_, j) => rows.map((row) => row[j]));
}

function quality(drive, wheels) {
  const rows = wheels.map((w) => {
    const s = drive.wheels[w];
    const reasons = {};
    for (const d of s.dropped || []) reasons[d.reason] = (reasons[d.reason] || 0) + 1;
    return el("tr", {}, el("td", {}, w), el("td", {}, String(s.events)),
      el("td", {}, `${fmt(100 * (s.valid_fraction ?? 0), 1)} %`),
      el("td", {}, `${fmt(s.resonance_hz_mean)} ± ${fmt(s.resonance_hz_std)}`),
      el("td", {}, Object.keys(reasons).length ? Object.entries(reasons).map(([r, n]) =>
        el("span", { class: "chip" }, `${r} ×${n}`)) : "none"),
      el("td", { class: "error" }, s.error || ""));
  });
  return el("div", { class: "card", id: "quality" }, el("b", {}, "Data quality"),
    el("table", {}, el("thead", {}, el("tr", {}, ["Wheel", "Tooth events", "Valid", "Resonance (Hz)",
      "Dropped stretches", ""].map((h) => el("th", {}, h)))), el("tbody", {}, rows)),
    el("p", { class: "muted" }, "Valid: share of the drive in trustworthy segments. Dropped stretches are ",
      "cut out (below the counter's minimum speed, implausible jumps, lost teeth) and never processed."));
}

// The calibrated nominal of each wheel at the speed of each estimate, with its spread: the band a
// healthy tire's track stays in.
function referenceTraces(resonance, assessment, wheels) {
  const traces = [];
  for (const w of wheels) {
    const verdict = assessment.wheels[w];
    const ref = verdict && verdict.indicators && verdict.indicators.resonance;
    const r = resonance.wheels[w];
    if (!ref || ref.calibrated_hz === null || !r) continue;
    const expected = r.speed_kmh.map((v) => ref.calibrated_hz + ref.speed_slope_hz_per_kmh * (v - ref.reference_speed_kmh));
    const spread = ref.calibrated_std_hz || 0;
    traces.push({ x: r.t_s, y: expected.map((f) => f + spread), mode: "lines", line: { width: 0 }, showlegend: false,
                  hoverinfo: "skip", type: "scatter", legendgroup: `cal-${w}` });
    traces.push({ x: r.t_s, y: expected.map((f) => f - spread), mode: "lines", fill: "tonexty", type: "scatter",
                  fillcolor: WHEEL_COLORS[w] + "14", line: { width: 1, dash: "dot", color: WHEEL_COLORS[w] },
                  name: `${w} calibrated`, legendgroup: `cal-${w}`, hoverinfo: "skip" });
  }
  return traces;
}

// A vertical line where each wheel's warning started; a word where there is nothing to draw.
function warningMarks(assessment, anyEstimates) {
  const shapes = [], annotations = [];
  if (!anyEstimates) {
    annotations.push({ xref: "paper", yref: "paper", x: 0.5, y: 0.5, showarrow: false,
      text: "no resonance estimates (too slow, too short, or see the warnings above)" });
  }
  for (const [w, v] of Object.entries(assessment.wheels)) {
    if (v.status !== "warning" || v.warning_at_s === null) continue;
    shapes.push({ type: "line", xref: "x", yref: "paper", x0: v.warning_at_s, x1: v.warning_at_s, y0: 0, y1: 1,
                  line: { color: WHEEL_COLORS[w], width: 2, dash: "dash" } });
    annotations.push({ x: v.warning_at_s, xref: "x", yref: "paper", y: 1, yanchor: "bottom", showarrow: false,
                       text: `${w} low`, font: { color: WHEEL_COLORS[w] } });
  }
  return { shapes, annotations };
}

function pressureCard(assessment, vehicleId) {
  const parts = [el("b", {}, assessment.status === "uncalibrated" ? "Tire pressure"
    : `Tire pressure vs calibration #${assessment.calibration_id}`),
    el("p", { class: `summary state-${assessment.status}`, id: "drive-summary" },
      summary(assessment, { vehicleId }))];
  if (assessment.status !== "uncalibrated") {
    parts.push(verdictTable(assessment));
    for (const text of assessment.notes || []) parts.push(el("p", { class: "muted" }, text));
  }
  return el("div", { class: "card", id: "assessment" }, ...parts);
}

function specWarnings(drive) {
  if (!drive.warnings || !drive.warnings.length) return [];
  return [el("div", { class: "card warning", id: "drive-warnings", role: "alert" },
    el("b", {}, "The declared ABS spec does not fit this drive"),
    el("ul", {}, drive.warnings.map((w) => el("li", {}, w))))];
}

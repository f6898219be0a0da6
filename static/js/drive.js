import { api, BASIS, el, fmt, instant, localText, panel, plot, setMain, STATUS, statusBadge, WHEEL_COLORS, WHEELS,
  when, wrapWords, zoneName } from "./util.js";
import { calibrateHint, verdictTable } from "./pressure.js";
import { driveEditor } from "./manage.js";
import { historyPanel } from "./history.js";
import { markerMarks, markersCard, withMarks } from "./markers.js";
import { stopMarks, stoppedStretches, warningMarks, whyNoEstimates, withGaps } from "./timemarks.js";

export async function drivePage(driveId) {
  const drive = await api(`/api/drives/${driveId}`);
  // A done drive's data is asked for at once, while the vehicle and plotly.js load.
  const first = drive.status === STATUS.done ? prefetch(drive) : null;
  const vehicle = await api(`/api/vehicles/${drive.vehicle_id}`);
  document.title = `${drive.label || `Drive ${driveId}`} · ${vehicle.name} · TPMS`;
  const header = [
    el("h1", {}, el("a", { href: `/vehicles/${vehicle.id}` }, vehicle.name), " · ", drive.label || `drive ${drive.id}`),
    el("div", { class: "card facts" },
      el("div", {}, el("b", {}, "Status"), statusBadge(drive.status)),
      el("div", {}, el("b", {}, "Started"), when(drive.started_at)),
      el("div", {}, el("b", {}, "Uploaded"), when(drive.created_at)),
      el("div", {}, el("b", {}, "Duration"), drive.duration_s ? `${fmt(drive.duration_s, 0)} s` : "—"),
      el("div", {}, el("b", {}, "File"), el("a", { href: `/api/drives/${drive.id}/file` }, drive.original_filename),
        ` (${drive.file_format}, ${drive.file_size >= 1e5 ? `${(drive.file_size / 1e6).toFixed(1)} MB`
          : `${Math.max(1, Math.round(drive.file_size / 1e3))} kB`})`),
      el("div", {}, el("b", {}, "Pipeline"), drive.pipeline_version || "—"),
      el("div", {}, el("b", {}, "Data (full resolution)"),
        el("a", { href: `/api/drives/${drive.id}/resonance?format=csv` }, "resonance CSV"),
        " · ", el("a", { href: `/api/drives/${drive.id}/speed?format=csv` }, "speed CSV")),
      drive.status === STATUS.done ? el("div", { id: "drive-export" }, el("b", {}, "Export (all results, with units)"),
        ...["mf4", "parquet", "csv"].flatMap((f, i) => [i ? " · " : "",
          el("a", { href: `/api/drives/${drive.id}/export?format=${f}` }, { mf4: "MDF4", parquet: "Parquet", csv: "CSV" }[f])])) : "",
    ),
    driveEditor(drive, vehicle, () => drivePage(driveId)),
  ];
  if (drive.status !== STATUS.done) {
    const message = drive.status === STATUS.failed
      ? el("div", { class: "empty error", id: "drive-state" }, `Processing failed: ${drive.error}. `,
          "Fix the file and upload it again, or reprocess after a pipeline update.")
      : el("div", { class: "empty", id: "drive-state" }, `This drive is ${drive.status}; the page updates when it is done.`);
    setMain(...header, message, el("h2", {}, "History"), historyPanel(`/api/drives/${driveId}/history`));
    if (drive.status !== STATUS.failed) setTimeout(() => drivePage(driveId), 1500);
    return;
  }
  const wheels = WHEELS.filter((w) => drive.wheels[w]);
  // Time axes in seconds from the start, or (?clock=1, when the start is known) the clock.
  const time = timeScale(drive, new URLSearchParams(window.location.search).get("clock") === "1");
  const clockToggle = drive.started_at ? el("label", { class: "inline" },
    el("input", { type: "checkbox", id: "clock-time", checked: time.clock, onchange: (event) => {
      const url = new URL(window.location.href);
      if (event.target.checked) url.searchParams.set("clock", "1"); else url.searchParams.delete("clock");
      window.history.replaceState(null, "", url);
      drivePage(driveId);
    } }), ` time axes on the clock (${zoneName(instant(drive.started_at))})`) : null;
  const wheelSelect = el("select", { id: "wheel-select", "aria-label": "wheel for the spectrogram, periodogram and tooth errors" },
    wheels.map((w) => el("option", { value: w }, w)));
  const nodes = Object.fromEntries(["speed", "resonance", "spectrogram", "periodogram", "teeth"].map(
    (name) => [name, el("div", { class: "plot", id: `plot-${name}` })]));
  const resonanceCaption = el("p", { class: "muted caption", id: "resonance-caption" });
  const pressure = el("div", { class: "card", id: "assessment" }, el("b", {}, "Tire pressure"),
    el("p", { class: "muted" }, "Loading…"));
  const markers = await first.markers;
  const marked = markersCard(driveId, markers, () => drivePage(driveId));
  const marks = markerMarks(markers, time.x);
  const stops = stopMarks(stoppedStretches(drive, wheels), time.x);
  setMain(...header, ...specWarnings(drive), pressure, marked.card,
    el("div", { class: "grid" }, nodes.speed, el("div", {}, nodes.resonance, resonanceCaption)),
    el("div", { class: "inline" }, el("label", { for: "wheel-select" }, "Wheel for the plots below: "), wheelSelect,
      clockToggle ? " · " : null, clockToggle),
    el("div", { class: "grid" }, nodes.spectrogram, nodes.periodogram),
    el("div", { class: "grid" }, nodes.teeth, quality(drive, wheels)),
    el("details", { class: "manage", id: "plot-help" }, el("summary", {}, "Where these plots come from"),
      el("p", { class: "muted" }, "The method is Persson's thesis, Event Based Sampling with Application to Spectral ",
        "Estimation (2002). Resonance over time: Fig. 5.7 and 5.10. Spectrogram: Fig. 5.4. Periodogram: Fig. 1.3 and ",
        "5.6; the raw speed is eq. (2.15), the corrected one eq. (2.59). Tooth errors: eq. (2.57). “Diagonal turns ",
        "faster” in the table above: eq. (5.2).")),
    el("h2", {}, "History"), historyPanel(`/api/drives/${driveId}/history`));

  // The zoomed time range lives in the URL (?t0=..&t1=..), so a zoomed view can be shared.
  const params = new URLSearchParams(window.location.search);
  let window_ = params.has("t0") && params.has("t1") ? [Number(params.get("t0")), Number(params.get("t1"))] : null;
  if (window_ && !(window_[1] > window_[0])) window_ = null;
  const query = () => (window_ ? `&t0_s=${window_[0]}&t1_s=${window_[1]}` : "");
  const about = (what, wheel) => ({ vehicle: vehicle.name, drive: drive.id, label: drive.label, plot: what, wheel });

  // Every request starts at once; each panel draws when its own data is in, and fails alone.
  const assessment = first.assessment;
  const fixed = { periodogram: first.periodogram, teeth: first.teeth };
  const pending = { speed: first.speed, resonance: first.resonance, spectrogram: first.spectrogram };
  const fetchOnce = (key, path) => {
    const ready = pending[key];
    pending[key] = null;
    return ready || api(path);
  };
  // What each time panel holds and for which window: a zoom refetches only a panel whose data
  // was thinned or does not cover the new window; the others just move their axis.
  const held = {};
  const fetchSeries = async (key, path) => {
    const asked = window_;
    const data = await fetchOnce(key, path + query());
    held[key] = { data, window: asked };
    return data;
  };
  const holdsWindow = (key) => {
    const h = held[key];
    if (!h || h.data.decimated) return false;
    return !h.window || (window_ && h.window[0] <= window_[0] && window_[1] <= h.window[1]);
  };

  async function drawPressure() {
    const a = await assessment;
    if (a.error) {
      pressure.replaceChildren(el("b", {}, "Tire pressure"),
        el("p", { class: "error", role: "alert" }, `The assessment could not be loaded: ${a.error.message}`));
      return null;
    }
    pressure.replaceChildren(...pressureCard(a, vehicle.id));
    return a;
  }

  async function drawSpeed() {
    return panel(nodes.speed, "speed plot", async () => {
      const speed = await fetchSeries("speed", `/api/drives/${driveId}/speed?max_points=${pointBudget()}`);
      await plot(nodes.speed, wheels.map((w) => {
        const s = speed.wheels[w];
        const { x, ys: [kmh, rad] } = withGaps(s.t_s, [s.speed_kmh, s.speed_rad_s]);
        return { name: w, type: "scatter", mode: "lines", x: time.xs(x), y: kmh, customdata: rad,
          hovertemplate: `${w} %{y:.1f} km/h (%{customdata:.2f} rad/s)<extra></extra>`,
          line: { color: WHEEL_COLORS[w], width: 1 } };
      }),
        { title: { text: "Wheel speed" }, hovermode: "x", xaxis: time.axis(window_),
          yaxis: { title: { text: "speed (km/h)" } }, ...withMarks(stops, marks) }, {}, about("speed"));
      return speed;
    });
  }

  async function drawResonance() {
    return panel(nodes.resonance, "resonance plot", async () => {
      const [resonance, verdict] = await Promise.all([
        fetchSeries("resonance", `/api/drives/${driveId}/resonance?max_points=${2 * pointBudget()}`), assessment]);
      const judged = verdict && !verdict.error ? verdict : { wheels: {} };
      const reference = referenceTraces(resonance, judged, wheels, time);
      const traces = [...reference];
      for (const w of wheels) {
        const r = resonance.wheels[w];
        traces.push(band(time, r.t_s, r.f_hz.map((f, i) => f - r.std_hz[i]), r.f_hz.map((f, i) => f + r.std_hz[i]),
          { fillcolor: WHEEL_COLORS[w] + "33", line: { width: 0 }, name: `${w} ±1σ`, legendgroup: w, showlegend: false }));
        const { x, ys: [f] } = withGaps(r.t_s, [r.f_hz]);
        // Markers only where they can be told apart: thousands of SVG markers cost a redraw ~0.3 s.
        traces.push({ x: time.xs(x), y: f, mode: r.t_s.length <= 300 ? "lines+markers" : "lines", name: w,
                      legendgroup: w, type: "scatter", line: { color: WHEEL_COLORS[w] }, marker: { size: 3 } });
      }
      const empty = !wheels.some((w) => resonance.wheels[w].t_s.length);
      // A plot with nothing on it shows why, not axes of -1..6 s and -1..4 Hz.
      const hidden = { visible: false };
      const why = empty ? whyNoEstimates(drive, vehicle, await first.speed.catch(() => null), wheels) : "";
      resonanceCaption.textContent = empty ? "" : judged.calibration_id
        ? "Shaded: ±1σ of each estimate. Dotted: the calibrated resonance at the speed driven, ± its spread."
        : "Shaded: ±1σ of each estimate.";
      await plot(nodes.resonance, traces, { title: { text: "Resonance over time" },
        hovermode: "x", xaxis: empty ? hidden : time.axis(window_),
        yaxis: empty ? hidden : { title: { text: "resonance frequency (Hz)" }, ...estimateRange(resonance, wheels, reference) },
        showlegend: !empty,
        ...(empty ? { annotations: [{ xref: "paper", yref: "paper", x: 0.5, y: 0.5, showarrow: false,
          text: wrapWords(why, Math.max(30, Math.floor(nodes.resonance.clientWidth / 7.5))).join("<br>"), align: "center" }] }
          // The stops' bands, their words on the speed plot only (here they would cover the track).
          : withMarks(warningMarks(judged, time.x, drive.duration_s || 0), withMarks({ shapes: stops.shapes }, marks))) },
        {}, about("resonance"));
      nodes.resonance.dataset.empty = empty ? why : "";
      return resonance;
    });
  }

  async function drawSpectrogram(resonance) {
    const w = wheelSelect.value;
    return panel(nodes.spectrogram, "spectrogram", async () => {
      const path = `/api/drives/${driveId}/spectrogram?wheel=${w}&max_columns=400&encoding=u8${query()}`;
      const spec = await (w === first.wheel ? fetchOnce("spectrogram", path) : api(path));
      const r = (await resonance)?.wheels?.[w];
      const traces = [{ type: "heatmap", x: time.xs(spec.t_s), y: spec.f_hz, z: powerRows(spec), colorscale: "Viridis",
        colorbar: { title: { text: "dB" } }, name: "power", zsmooth: false }];
      if (r) {
        const { x, ys: [f] } = withGaps(r.t_s, [r.f_hz]);
        traces.push({ type: "scatter", mode: "lines", x: time.xs(x), y: f, name: `${w} resonance track`,
                      line: { color: "#fff", width: 2 } });
      }
      await plot(nodes.spectrogram, traces, { title: { text: `Spectrogram of the corrected speed, ${w}` },
        xaxis: { ...time.axis(window_), showspikes: false },
        yaxis: { title: { text: "frequency (Hz)" }, range: [0, 120] }, ...marks },
        {}, about("spectrogram", w));
    });
  }

  async function drawPeriodogram() {
    const w = wheelSelect.value;
    return panel(nodes.periodogram, "periodogram", async () => {
      const p = (await fixed.periodogram).wheels[w];
      await plot(nodes.periodogram, [
        { type: "scatter", mode: "lines", x: p.f_hz, y: p.raw_db, name: "raw speed", line: { color: "#999" } },
        { type: "scatter", mode: "lines", x: p.f_hz, y: p.corrected_db, name: "corrected speed", line: { color: "#1f6feb" } },
      ], { title: { text: `Periodogram, raw vs corrected, ${w}` },
           xaxis: { title: { text: "frequency (Hz)" } }, yaxis: { title: { text: "power density (dB re (rad/s)²/Hz)" } } },
      {}, about("periodogram", w));
    });
  }

  async function drawTeeth() {
    const w = wheelSelect.value;
    return panel(nodes.teeth, "tooth errors", async () => {
      const t = (await fixed.teeth).wheels[w];
      await plot(nodes.teeth, [{ type: "bar", x: t.tooth_errors_rad.map((_, i) => i), y: t.tooth_errors_rad.map((v) => v * 1e3),
        error_y: { type: "data", array: t.tooth_error_std_rad.map((v) => v * 1e3), visible: true }, name: `${w} tooth errors`,
        marker: { color: WHEEL_COLORS[w] } }],
        { title: { text: `Estimated tooth errors, ${w}` }, xaxis: { title: { text: "tooth index" } },
          yaxis: { title: { text: "tooth error (mrad)" } } }, {}, about("tooth-errors", w));
    });
  }

  const drawWheel = (resonance) => Promise.all([drawSpectrogram(resonance), drawPeriodogram(), drawTeeth()]);
  let resonance = drawResonance();
  await Promise.all([drawPressure(), drawSpeed(), resonance, drawWheel(resonance)]);
  wheelSelect.addEventListener("change", () => drawWheel(resonance));
  linkHover(nodes.speed, nodes.resonance);
  // A click on a time plot gives the marker form its time.
  for (const node of [nodes.speed, nodes.resonance]) {
    if (node.on) node.on("plotly_click", (event) => {
      if (event.points?.length) marked.timeInput.value = time.seconds(event.points[0].x).toFixed(1);
    });
  }

  // Zooming a time range refetches that range at full detail where the view was thinned.
  for (const node of [nodes.speed, nodes.resonance]) {
    if (!node.on) continue;  // the panel failed: nothing to zoom
    node.on("plotly_relayout", async (event) => {
      // Drag-zoom reports range[0]/range[1]; Plotly.relayout(..., {"xaxis.range": [a, b]}) the pair.
      const pair = event["xaxis.range"] || [];
      const t0 = event["xaxis.range[0]"] ?? pair[0], t1 = event["xaxis.range[1]"] ?? pair[1];
      let next;
      if (t0 !== undefined && t1 !== undefined) next = [time.seconds(t0), time.seconds(t1)];
      else if (event["xaxis.autorange"]) next = null;
      else return;
      // Zoomed out to the whole drive (or past it) is no zoom.
      if (next && next[0] <= time.full[0] + 1e-3 && next[1] >= time.full[1] - 1e-3) next = null;
      // A double-click's autorange fits this plot to its own data: back to the drive's range.
      if (event["xaxis.autorange"]) Plotly.relayout(node, { "xaxis.range": time.full.map(time.x) });

      // The other panel's axis, moved below, reports the same window back: nothing more to do.
      // (Clock times round-trip exactly: both sides are whole milliseconds.)
      if (JSON.stringify(next) === JSON.stringify(window_)) return;
      window_ = next;
      const url = new URL(window.location.href);
      if (window_) { url.searchParams.set("t0", window_[0].toFixed(1)); url.searchParams.set("t1", window_[1].toFixed(1)); }
      else { url.searchParams.delete("t0"); url.searchParams.delete("t1"); }
      window.history.replaceState(null, "", url);
      const stale = { speed: !holdsWindow("speed"), resonance: !holdsWindow("resonance") };
      const moveAxis = (other) => (other === node || !other.data ? null  // plotly has moved this one
        : Plotly.relayout(other, { "xaxis.range": (window_ || time.full).map(time.x) }));
      if (stale.resonance) resonance = drawResonance();
      await Promise.all([stale.speed ? drawSpeed() : moveAxis(nodes.speed),
        stale.resonance ? resonance : moveAxis(nodes.resonance), drawSpectrogram(resonance)]);
      linkHover(nodes.speed, nodes.resonance);
      performance.mark("zoom-drawn");  // read by python -m bench.pages
      document.body.dataset.zoomed = window_ ? "true" : "false";
    });
  }
}

// The first view's requests, started before anything else is known.
function prefetch(drive) {
  const id = drive.id;
  const params = new URLSearchParams(window.location.search);
  const zoom = params.has("t0") && params.has("t1") ? `&t0_s=${params.get("t0")}&t1_s=${params.get("t1")}` : "";
  const wheel = WHEELS.find((w) => drive.wheels[w]);
  const quiet = (p) => { p.catch(() => {}); return p; };  // each panel reports its own failure
  return {
    wheel,
    assessment: api(`/api/drives/${id}/assessment`).catch((error) => ({ error })),
    speed: quiet(api(`/api/drives/${id}/speed?max_points=${pointBudget()}${zoom}`)),
    resonance: quiet(api(`/api/drives/${id}/resonance?max_points=${2 * pointBudget()}${zoom}`)),
    spectrogram: quiet(api(`/api/drives/${id}/spectrogram?wheel=${wheel}&max_columns=400&encoding=u8${zoom}`)),
    periodogram: quiet(api(`/api/drives/${id}/periodogram`)),
    teeth: quiet(api(`/api/drives/${id}/tooth_errors`)),
    markers: api(`/api/drives/${id}/markers?limit=1000`).catch(() => []),
  };
}

// Points per time series: about one per pixel of the window (no plot is wider), in steps so
// that a resize does not change every URL. A zoom refetches a thinned series at this budget.
// The resonance track gets twice as many: each estimate is a point of evidence (one per ~2 s,
// so a 1-hour drive comes whole), and averaging them would hide the outliers.
function pointBudget() {
  return Math.min(4000, Math.max(500, Math.ceil(window.innerWidth / 500) * 500));
}

// The time axes' scale: seconds from the start of the drive, or the clock, the browser's (the
// start is stored in UTC; a plotly date axis shows the local times it is given as they are).
function timeScale(drive, wanted) {
  const startMs = drive.started_at ? instant(drive.started_at).getTime() : NaN;
  const clock = Boolean(wanted) && Number.isFinite(startMs);
  const full = [0, drive.duration_s || 0];
  const x = clock ? (t) => localText(new Date(startMs + 1000 * t)) : (t) => t;
  return {
    clock,
    full,
    x,
    xs: (ts) => (clock ? ts.map((t) => (t === null ? null : x(t))) : ts),
    // An axis value (seconds, or a date string on a date axis) back to seconds from the start.
    // A date-time without an offset is the browser's clock to Date.parse.
    seconds: (v) => (clock && typeof v === "string" ? (Date.parse(v.replace(" ", "T")) - startMs) / 1000 : Number(v)),
    axis: (window_) => ({
      type: clock ? "date" : "linear",
      // On the clock the tick labels carry time and date: a title would collide with them.
      title: { text: clock ? "" : "time (s)" },
      // Always a range: an autorange fits each plot to its own data (the resonance track starts
      // later and ends sooner than the speed), and the panels would no longer line up.
      range: (window_ || full).map(x),
      showspikes: true, spikemode: "across", spikesnap: "cursor", spikethickness: 1, spikedash: "dot",
    }),
  };
}

// One cursor for both time plots: hovering one shows the same instant on the other.
let mirroring = false;  // a mirrored hover must not mirror back
function linkHover(a, b) {
  for (const [from, to] of [[a, b], [b, a]]) {
    if (!from.on || !to.data || from.dataset.linked) continue;
    from.dataset.linked = "true";
    from.on("plotly_hover", (event) => {
      const x = event.points && event.points[0] ? event.points[0].x : null;
      if (mirroring || x === null || !to.data) return;
      mirroring = true;
      try { Plotly.Fx.hover(to, { xval: x }, "xy"); } finally { mirroring = false; }
    });
    from.on("plotly_unhover", () => {
      if (mirroring || !to.data) return;
      mirroring = true;
      try { Plotly.Fx.unhover(to); } finally { mirroring = false; }
    });
  }
}

// The spectrogram's bytes (encoding=u8: one byte per value, a time column after another) as
// plotly's z, one row per frequency.
function powerRows(spec) {
  const bytes = Uint8Array.from(atob(spec.power_db_u8), (c) => c.charCodeAt(0));
  const columns = spec.t_s.length, freqs = spec.f_hz.length;
  const rows = [];
  for (let j = 0; j < freqs; j++) {
    const row = new Array(columns);
    for (let i = 0; i < columns; i++) row[i] = spec.power_db_offset + spec.power_db_step * bytes[i * freqs + j];
    rows.push(row);
  }
  return rows;
}

// The pipeline's reasons for dropping a stretch (app/pipeline/events.py), in words.
export const REASON_TEXT = {
  below_minimum_speed: "below the minimum speed", too_short: "too short to use",
  implausible_jump: "implausible jump", missing_tooth_events: "lost tooth events", duplicate_event: "duplicate event",
};

function quality(drive, wheels) {
  const rows = wheels.map((w) => {
    const s = drive.wheels[w];
    const reasons = {};
    for (const d of s.dropped || []) reasons[d.reason] = (reasons[d.reason] || 0) + 1;
    return el("tr", {}, el("th", { scope: "row" }, w), el("td", {}, String(s.events)),
      el("td", {}, `${fmt(100 * (s.valid_fraction ?? 0), 1)} %`),
      el("td", {}, s.resonance_hz_mean === null ? "— (no estimate)" : `${fmt(s.resonance_hz_mean)} ± ${fmt(s.resonance_hz_std)}`),
      el("td", {}, Object.keys(reasons).length ? Object.entries(reasons).map(([r, n]) =>
        el("span", { class: "chip", "data-reason": r }, `${REASON_TEXT[r] || r.replaceAll("_", " ")} ×${n}`)) : "none"),
      el("td", { class: "error" }, s.error || ""));
  });
  return el("div", { class: "card", id: "quality" }, el("b", {}, "Data quality"),
    el("div", { class: "scroll" }, el("table", {}, el("thead", {}, el("tr", {}, ["Wheel", "Tooth events", "Valid",
      "Resonance: mean ± spread (Hz)", "Dropped stretches", "Error"].map((h) => el("th", { scope: "col" }, h)))),
      el("tbody", {}, rows))),
    el("p", { class: "muted" }, "Valid: share of the drive in trustworthy segments. Dropped stretches are ",
      "cut out (below the counter's minimum speed, implausible jumps, lost teeth) and never processed. ",
      "Spread: the standard deviation of the resonance estimates over the drive."));
}

// The calibrated nominal of each wheel at the speed of each estimate, with its spread: the band a
// healthy tire's track stays in.
function referenceTraces(resonance, assessment, wheels, time) {
  const traces = [];
  for (const w of wheels) {
    const verdict = assessment.wheels[w];
    const ref = verdict && verdict.indicators && verdict.indicators.resonance;
    const r = resonance.wheels[w];
    if (!ref || ref.calibrated_hz === null || !r) continue;
    const expected = r.speed_kmh.map((v) => ref.calibrated_hz + ref.speed_slope_hz_per_kmh * (v - ref.reference_speed_kmh));
    const spread = ref.calibrated_std_hz || 0;
    traces.push(band(time, r.t_s, expected.map((f) => f - spread), expected.map((f) => f + spread),
      { fillcolor: WHEEL_COLORS[w] + "14", line: { width: 1, dash: "dot", color: WHEEL_COLORS[w] },
        name: `${w} calibrated`, legendgroup: w, showlegend: false }));
  }
  return traces;
}

// The y range that shows every estimate and the calibrated bands, but not a band of an estimate
// whose standard error is huge (a fit with no curvature, e.g. on a drive with a wrong ABS
// spec): such a band fills the plot's height, which is what it says, instead of squashing every
// track into a line.
export function estimateRange(resonance, wheels, traces) {
  let lo = Infinity, hi = -Infinity;
  const take = (f) => { if (f !== null) { lo = Math.min(lo, f); hi = Math.max(hi, f); } };  // null: a gap
  for (const w of wheels) resonance.wheels[w].f_hz.forEach(take);
  for (const t of traces) t.y.forEach(take);  // calibrated bands
  if (!(hi >= lo)) return {};
  const pad = Math.max(0.5, 0.05 * (hi - lo));
  return { range: [lo - pad, hi + pad] };
}

// A band between two curves as one trace (half the traces of a "tonexty" pair to draw): a closed
// shape per run between gaps, the shapes apart (nulls), so no band bridges a gap.
function band(time, t_s, lower, upper, style) {
  const { x, ys: [lo, hi] } = withGaps(t_s, [lower, upper]);
  const xs = [], ys = [];
  let start = 0;
  for (let i = 0; i <= x.length; i++) {
    if (i < x.length && x[i] !== null) continue;
    const run = [start, i];
    if (xs.length) { xs.push(null); ys.push(null); }
    const ts = x.slice(...run);
    xs.push(...ts, ...ts.slice().reverse());
    ys.push(...hi.slice(...run), ...lo.slice(...run).reverse());
    start = i + 1;
  }
  return { type: "scatter", mode: "lines", fill: "toself", hoverinfo: "skip", ...style,
           x: time.xs(xs), y: ys };
}

// What the drive says about its tires: against the calibration when there is one, else wheel
// against wheel, and which of the two it is.
function pressureCard(assessment, vehicleId) {
  const calibrated = assessment.basis === BASIS.calibration;
  const parts = [el("b", {}, calibrated ? `Tire pressure vs calibration #${assessment.calibration_id}`
      : "Tire pressure (no calibration: wheels compared with each other)"),
    el("p", { class: `summary state-${assessment.status}`, id: "drive-summary" }, assessment.summary),
    verdictTable(assessment)];
  if (!calibrated) parts.push(el("p", { class: "muted" }, calibrateHint(vehicleId)));
  for (const text of assessment.notes || []) parts.push(el("p", { class: "muted" }, text));
  return parts;
}

function specWarnings(drive) {
  if (!drive.warnings || !drive.warnings.length) return [];
  return [el("div", { class: "card warning", id: "drive-warnings", role: "alert" },
    el("b", {}, "The declared ABS spec does not fit this drive"),
    el("ul", {}, drive.warnings.map((w) => el("li", {}, w))))];
}

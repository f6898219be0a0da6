// Small API and page helpers, and the server's names.
import { el } from "./dom.js";
import { me, signIn } from "./session.js";

export { el };

export async function api(path, options = {}) {
  return (await request(path, options)).body;
}

// A page of a list endpoint: its items, and how long the whole list is (X-Total-Count).
export async function apiPage(path) {
  const { body, response } = await request(path);
  return { items: body, total: Number(response.headers.get("X-Total-Count")) };
}

async function request(path, options = {}) {
  const method = (options.method || "GET").toUpperCase();
  if (method !== "GET" && method !== "HEAD") {
    const { csrf_token: csrf } = await me();
    if (csrf) options = { ...options, headers: { ...(options.headers || {}), "X-CSRF-Token": csrf } };
  }
  const response = await fetch(path, options);
  if (response.status === 401) { signIn(); return new Promise(() => {}); }
  let body = null;
  const text = await response.text();
  try { body = text ? JSON.parse(text) : null; } catch { body = text; }
  if (!response.ok) {
    const detail = body && body.detail ? body.detail : `${response.status} ${response.statusText}`;
    const error = new Error(detail);
    error.status = response.status;
    error.fields = body && Array.isArray(body.errors) ? body.errors : null;  // [{ field, message }]
    throw error;
  }
  return { body, response };
}

// The server's definitions (app/pipeline/vehicle.py WHEELS, app/drives/models.py DriveStatus,
// app/pipeline/detection.py Status, app/pipeline/judgement.py Basis, app/pipeline/outcomes.py
// OutcomeClass, a drive label's length);
// tests/test_ui_constants.py keeps these equal to them.
export const WHEELS = ["FL", "FR", "RL", "RR"];
export const STATUS = Object.freeze({
  queued: "queued", processing: "processing", done: "done", failed: "failed",
});
export const VERDICT = Object.freeze({
  ok: "ok", warning: "warning", unknown: "unknown", uncalibrated: "uncalibrated",
});
export const BASIS = Object.freeze({ calibration: "calibration", other_wheels: "other_wheels" });
// What became of a change the history showed (app/calibrations/changes.py).
export const CHANGE_STATUS = Object.freeze({ proposed: "proposed", applied: "applied", dismissed: "dismissed" });
export const OUTCOME = Object.freeze({
  hit: "hit", miss: "miss", false_warning: "false_warning", correct_silence: "correct_silence",
  wrong_wheel: "wrong_wheel", no_truth: "no_truth",
});
export const LABEL_MAX_CHARS = 500;  // app/drives/models.py
// An ABS unit's bounds (app/vehicles/schemas.py), in the forms' units: a form refuses what the
// server would, in its own words and units, before it sends anything.
export const VEHICLE_LIMITS = Object.freeze({
  teeth: [8, 500], clock_us: [0.001, 1000], counter_bits: [8, 32], radius_mm: [100, 1000], nominal_kpa: [0, 2000],
});
// The API's field names as the vehicle forms label them.
export const VEHICLE_LABELS = Object.freeze({
  name: "Name", teeth: "Teeth", clock_period_s: "Clock period (µs)", counter_bits: "Counter bits", tire: "Tire",
  nominal_pressure_kpa: "Nominal pressure (kPa)", rolling_radius_m: "Rolling radius (mm)", channel_map: "Channels",
});

// A refusal in the form's words: each field by its label (a clock in seconds is the form's
// "Clock period (µs)"), else the server's sentence.
export function formMessage(error, labels) {
  if (!error.fields || !error.fields.length) return error.message;
  return error.fields.map(({ field, message }) => {
    const top = String(field).split(".")[0];
    return labels[top] ? `${labels[top]}${field.includes(".") ? ` (${field.split(".").slice(1).join(".")})` : ""}: ${message}`
      : field ? `${field}: ${message}` : message;
  }).join("; ");
}
export const CAMPAIGN_NAME_MAX_CHARS = 200;  // app/campaigns/models.py NAME_MAX_CHARS
export const CAMPAIGN_DESCRIPTION_MAX_CHARS = 5000;  // app/campaigns/schemas.py
export const WHEEL_COLORS = { FL: "#1f77b4", FR: "#ff7f0e", RL: "#2ca02c", RR: "#d62728" };

export function fmt(value, digits = 2) {
  return value === null || value === undefined || Number.isNaN(value) ? "—" : Number(value).toFixed(digits);
}

export function statusBadge(status) {
  return el("span", { class: `status ${status}` }, status);
}

// Times are stored in UTC and shown in the browser's zone, which they name: "2026-12-03 10:00
// UTC+1". A time without an offset from the API is UTC.
export function when(iso) {
  if (!iso) return "—";
  const date = instant(iso);
  if (Number.isNaN(date.getTime())) return String(iso);
  return `${localText(date).slice(0, 16)} ${zoneName(date)}`;
}

export function instant(iso) {
  return new Date(/[zZ]|[+-]\d\d:?\d\d$/.test(iso) ? iso : `${iso}Z`);
}

// "YYYY-MM-DD HH:MM:SS.mmm" on the browser's clock.
export function localText(date) {
  const pad = (n, w = 2) => String(n).padStart(w, "0");
  return `${date.getFullYear()}-${pad(date.getMonth() + 1)}-${pad(date.getDate())} ` +
    `${pad(date.getHours())}:${pad(date.getMinutes())}:${pad(date.getSeconds())}.${pad(date.getMilliseconds(), 3)}`;
}

// The browser's offset from UTC at that instant: "UTC", "UTC+1", "UTC-4:30".
export function zoneName(date = new Date()) {
  const minutes = -date.getTimezoneOffset();
  if (!minutes) return "UTC";
  const sign = minutes > 0 ? "+" : "-", h = Math.floor(Math.abs(minutes) / 60), m = Math.abs(minutes) % 60;
  return `UTC${sign}${h}${m ? `:${String(m).padStart(2, "0")}` : ""}`;
}

// A datetime-local input shows and takes the browser's clock; the API wants an instant.
export const inputValue = (iso) => (iso ? localText(instant(iso)).slice(0, 16).replace(" ", "T") : "");
export const fromInput = (value) => (value ? new Date(value).toISOString() : null);

// Text for plotly's titles and labels, which read a little HTML (<b>, <a href>): user text must
// stay text there too.
export function plotText(text) {
  return String(text ?? "").replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
}

// Plots are drawn one at a time, each followed by a chance to paint: the first plot shows
// while the others wait, instead of all appearing together at the end of one long task.
let drawQueue = Promise.resolve();
const nextPaint = () => new Promise((resolve) => {
  requestAnimationFrame(() => setTimeout(resolve, 0));
  setTimeout(resolve, 50);  // rAF does not fire in a hidden tab; drawing must not stall there
});

// Plotly with the defaults every plot here shares: titled axes with units, legend, PNG export.
// Nothing may leave the server: no "Share chart" (plotly.js 4 shows it by default), no Plotly
// Cloud URL. `about` ({ vehicle, drive, wheel, plot }) names the PNG and is printed in it.
export function plot(node, traces, layout, extra = {}, about = null) {
  const turn = drawQueue.then(async () => {
    await window.plotlyReady;
    const full = plotLayout(layout, about, node.clientWidth);
    if (full.showlegend !== false && !full.margin.fixed) {
      // Room under the plot for its tick labels, the x-axis title and the legend's rows: plotly
      // puts the title just above a legend at the figure's edge, and the ticks at the plot's.
      full.margin = { ...full.margin, b: Math.max(full.margin.b, 58 + legendHeight(traces, node.clientWidth)) };
    }
    const drawn = await Plotly.react(node, traces, full, plotConfig(about, extra));
    performance.mark(`plot-drawn:${node.id}`);  // read by python -m bench.pages
    return drawn;
  });
  drawQueue = turn.catch(() => {}).then(nextPaint);
  return turn;
}

function plotLayout(layout, about, widthPx) {
  const base = {
    // The legend at the figure's bottom edge, under the x-axis title (plotly makes the room):
    // placed in the plot's own fraction, it lands on the title at some height or other.
    margin: { l: 60, r: 20, t: 50, b: 50 },
    legend: { orientation: "h", x: 0, xanchor: "left", yref: "container", y: 0, yanchor: "bottom" },
    hovermode: "closest",
  };
  const title = layout.title ? { ...layout.title, x: 0.01, xanchor: "left" } : undefined;
  const full = { ...base, ...layout, legend: { ...base.legend, ...(layout.legend || {}) }, ...(title ? { title } : {}) };
  if (title) {
    // Titles break into lines the plot's width holds (plotly cuts them off otherwise).
    const chars = (px) => Math.max(20, Math.floor((widthPx || 600) / px));
    const where = about ? [about.vehicle, about.drive ? `drive ${about.drive}` : null, about.label, about.wheel]
      .filter(Boolean).map(plotText).join(" · ") : "";
    const lines = wrapWords(title.text, chars(9.5));
    const sub = where ? `<br><span style="font-size:11px">${wrapWords(where, chars(6.2)).join("<br>")}</span>` : "";
    full.title = { ...title, text: lines.join("<br>") + sub };
    full.margin = { ...full.margin, t: Math.max(full.margin.t, 24 + 20 * lines.length + (where ? 14 * wrapWords(where, chars(6.2)).length : 0)) };
  }
  return full;
}

// About how tall plotly's horizontal legend of these traces is at this width, px: entries of
// ~7 px a character and 40 px of symbol and padding, laid out in rows, 19 px a line of text.
export function legendHeight(traces, widthPx) {
  const groups = new Set();
  const shown = [];
  for (const t of traces) {
    if (t.showlegend === false || !t.name || t.type === "heatmap") continue;
    if (t.legendgroup && groups.has(t.legendgroup)) continue;  // one entry per group
    if (t.legendgroup) groups.add(t.legendgroup);
    const lines = String(t.name).split("<br>");
    shown.push({ width: 40 + 7 * Math.max(...lines.map((l) => l.replace(/<[^>]*>/g, "").length)), lines: lines.length });
  }
  if (!shown.length) return 0;
  const room = Math.max(100, (widthPx || 600) - 20);
  let height = 0, rowWidth = 0, rowLines = 0;
  for (const e of shown) {
    if (rowWidth && rowWidth + e.width > room) { height += 19 * rowLines; rowWidth = 0; rowLines = 0; }
    rowWidth += e.width;
    rowLines = Math.max(rowLines, e.lines);
  }
  return height + 19 * rowLines + 8;
}

// Words in lines of at most `width` characters (a longer word is a line of its own).
export function wrapWords(text, width) {
  const lines = [""];
  for (const word of String(text).split(" ")) {
    const last = lines[lines.length - 1];
    if (last && last.length + 1 + word.length > width) lines.push(word);
    else lines[lines.length - 1] = last ? `${last} ${word}` : word;
  }
  return lines;
}

function plotConfig(about, extra) {
  return {
    responsive: true, displaylogo: false, showSendToCloud: false, showEditInChartStudio: false,
    plotlyServerURL: "", modeBarButtonsToRemove: ["sendChartToCloud", "editInChartStudio"],
    toImageButtonOptions: { format: "png", filename: about ? fileName(about) : "plot" }, ...extra,
  };
}

// {vehicle}-drive{id}-{plot}.png, in characters every file system takes.
export function fileName({ vehicle, drive, plot: what, wheel }) {
  const safe = (part) => String(part).replace(/[^A-Za-z0-9.]+/g, "_").replace(/^_+|_+$/g, "");
  const parts = [vehicle, drive ? `drive${drive}` : null, what, wheel].filter(Boolean).map(safe);
  return parts.filter(Boolean).join("-").slice(0, 120);
}

// A panel that loads on its own: while it (re)loads it says so, and if it fails it shows why
// in its place, leaving the rest of the page alone.
export async function panel(node, name, draw) {
  node.classList.add("busy");
  node.setAttribute("aria-busy", "true");
  try {
    const result = await draw();
    node.querySelector(":scope > .panel-error")?.remove();
    return result;
  } catch (error) {
    if (window.Plotly && node.data) Plotly.purge(node);
    node.replaceChildren(el("div", { class: "empty error panel-error", role: "alert" },
      `The ${name} could not be loaded: ${error.message}`));
    return null;
  } finally {
    node.classList.remove("busy");
    node.removeAttribute("aria-busy");
  }
}

export function setMain(...children) {
  const main = document.getElementById("main");
  main.replaceChildren(...children);
  return main;
}


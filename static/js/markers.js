// Markers on a drive's timeline: pressure events (the truth a campaign judges against) and
// notes ("gravel", "trailer"). Every time plot draws them; engineers add them here, by REST
// (POST /api/drives/{id}/markers) underneath, with the time taken from a click on a plot.
import { api, el, fmt, WHEEL_COLORS, WHEELS } from "./util.js";

export const SUGGESTED_KINDS = ["pressure", "note", "road", "load", "weather", "logger"];  // app/markers/models.py
const NOTE_COLOR = "#5a6472";

// What a marker says in a word or two: "RL 176 kPa", or its text, or its kind.
export function markerText(marker) {
  if (marker.kind === "pressure") return `${marker.wheel} ${fmt(marker.pressure_kpa, 0)} kPa`;
  return marker.text || marker.kind;
}

// Plotly shapes and annotations for the markers on a time axis (`x` maps seconds to it): a
// dotted line at an instant, a band over a stretch, and their words at the bottom of the
// plot, clear of its title and of the warnings' labels at the top. Markers at one time share
// one label.
export function markerMarks(markers, x = (t) => t) {
  const shapes = [], annotations = [];
  const labels = new Map();
  for (const m of markers) {
    const color = m.kind === "pressure" ? WHEEL_COLORS[m.wheel] || NOTE_COLOR : NOTE_COLOR;
    if (m.end_s !== null && m.end_s !== undefined && m.end_s > m.t_s) {
      shapes.push({ type: "rect", xref: "x", yref: "paper", x0: x(m.t_s), x1: x(m.end_s), y0: 0, y1: 1,
        fillcolor: color, opacity: 0.08, line: { width: 0 }, layer: "below" });
    } else {
      shapes.push({ type: "line", xref: "x", yref: "paper", x0: x(m.t_s), x1: x(m.t_s), y0: 0, y1: 1,
        line: { color, width: 1, dash: "dot" } });
    }
    const key = String(m.t_s);
    labels.set(key, { t_s: m.t_s, color, words: [...(labels.get(key)?.words || []), markerText(m)] });
  }
  for (const { t_s, color, words } of labels.values()) {
    annotations.push({ x: x(t_s), xref: "x", yref: "paper", y: 0, yanchor: "bottom", xanchor: "left",
      showarrow: false, text: words.join(", "), font: { size: 10, color }, bgcolor: "rgba(255,255,255,0.7)" });
  }
  return { shapes, annotations };
}

// Two sets of marks on one plot.
export function withMarks(a, b) {
  return { shapes: [...(a.shapes || []), ...(b.shapes || [])],
           annotations: [...(a.annotations || []), ...(b.annotations || [])] };
}

// The list of the drive's markers and the form that adds one (engineers only: the page hides
// it from viewers; the API refuses them anyway). `timeInput` is filled by clicks on the plots.
export function markersCard(driveId, markers, onChange) {
  const t = el("input", { id: "marker-t", type: "number", step: "0.1", min: "0", required: true, "aria-label": "time (s)" });
  const end = el("input", { id: "marker-end", type: "number", step: "0.1", min: "0", "aria-label": "end (s), for a stretch" });
  const kind = el("input", { id: "marker-kind", list: "marker-kinds", value: "pressure", required: true, "aria-label": "kind" });
  const kinds = el("datalist", { id: "marker-kinds" }, SUGGESTED_KINDS.map((k) => el("option", { value: k })));
  const wheel = el("select", { id: "marker-wheel", "aria-label": "wheel" },
    el("option", { value: "" }, "no wheel"), WHEELS.map((w) => el("option", { value: w }, w)));
  const kpa = el("input", { id: "marker-kpa", type: "number", step: "1", min: "1", "aria-label": "pressure (kPa)" });
  const text = el("input", { id: "marker-text", "aria-label": "text", placeholder: "e.g. valve opened" });
  const note = el("p", { class: "form-message", role: "status", id: "marker-message" });
  const form = el("form", { class: "inline needs-engineer", id: "marker-form" },
    el("label", {}, "At (s) ", t), el("label", {}, "until (s) ", end), el("label", {}, "Kind ", kind), kinds,
    el("label", {}, "Wheel ", wheel), el("label", {}, "Pressure (kPa) ", kpa), el("label", {}, "Text ", text),
    el("button", { type: "submit" }, "Add marker"), note);
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    const number = (input) => (input.value === "" ? null : Number(input.value));
    try {
      await api(`/api/drives/${driveId}/markers`, { method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify({ t_s: number(t), end_s: number(end), kind: kind.value, wheel: wheel.value || null,
                               pressure_kpa: number(kpa), text: text.value || null }) });
      note.className = "form-message";
      note.textContent = "Marker added.";
      onChange();
    } catch (error) {
      note.className = "form-message error";
      note.textContent = error.message;
    }
  });
  const rows = markers.map((m) => el("li", { "data-marker": m.id },
    `${fmt(m.t_s, 1)} s${m.end_s !== null ? `-${fmt(m.end_s, 1)} s` : ""}: `, el("b", {}, m.kind), " ",
    markerText(m), m.kind === "pressure" && m.text ? ` (${m.text})` : "",
    el("button", { type: "button", class: "link needs-engineer", "aria-label": `delete marker ${m.id}`,
      onclick: async () => {
        try { await api(`/api/markers/${m.id}`, { method: "DELETE" }); onChange(); } catch (error) { note.textContent = error.message; }
      } }, "delete")));
  const card = el("div", { class: "card", id: "markers" }, el("b", {}, "Markers"),
    rows.length ? el("ul", {}, rows) : el("p", { class: "muted" }, "None yet. Click a time plot to take its time."),
    form);
  return { card, timeInput: t };
}

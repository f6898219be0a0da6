// Small DOM and API helpers. Text always goes in as text nodes, never as HTML: vehicle names and
// labels are typed by users.

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") node.className = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value === true ? "" : String(value));
  }
  for (const child of children.flat()) {
    if (child === null || child === undefined || child === false) continue;
    node.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return node;
}

export async function api(path, options = {}) {
  const response = await fetch(path, options);
  let body = null;
  const text = await response.text();
  try { body = text ? JSON.parse(text) : null; } catch { body = text; }
  if (!response.ok) {
    const detail = body && body.detail ? body.detail : `${response.status} ${response.statusText}`;
    const error = new Error(detail);
    error.status = response.status;
    throw error;
  }
  return body;
}

export const WHEELS = ["FL", "FR", "RL", "RR"];
export const WHEEL_COLORS = { FL: "#1f77b4", FR: "#ff7f0e", RL: "#2ca02c", RR: "#d62728" };

export function fmt(value, digits = 2) {
  return value === null || value === undefined || Number.isNaN(value) ? "—" : Number(value).toFixed(digits);
}

export function statusBadge(status) {
  return el("span", { class: `status ${status}` }, status);
}

export function when(iso) {
  if (!iso) return "—";
  return iso.replace("T", " ").slice(0, 16);
}

// Plotly with the defaults every plot here shares: titled axes with units, legend, PNG export.
export async function plot(node, traces, layout, extra = {}) {
  await window.plotlyReady;
  const base = {
    margin: { l: 60, r: 20, t: 40, b: 50 }, legend: { orientation: "h", y: -0.2 },
    hovermode: "closest",
  };
  const config = { responsive: true, displaylogo: false, toImageButtonOptions: { format: "png" },
                   ...extra };
  return Plotly.react(node, traces, { ...base, ...layout }, config);
}

export function setMain(...children) {
  const main = document.getElementById("main");
  main.replaceChildren(...children);
  return main;
}

export function pressureState(drive, vehicle) {
  // "low" when any measured pressure is below 90 % of the vehicle's nominal pressure.
  const nominal = vehicle && vehicle.nominal_pressure_kpa;
  if (!drive.pressures_kpa || !nominal) return "unknown";
  const values = Object.values(drive.pressures_kpa).map((p) => p.before ?? p.after);
  return values.some((v) => v < 0.9 * nominal) ? "under-inflated" : "nominal";
}

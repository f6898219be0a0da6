import { api, apiPage, el, plot, plotText, setMain, WHEEL_COLORS, WHEELS, when, wrapWords } from "./util.js";
import { withGaps } from "./timemarks.js";

// Five drives overlaid stay apart: a qualitative palette (Tableau 10).
const DRIVE_COLORS = ["#4e79a7", "#f28e2b", "#e15759", "#76b7b2", "#59a14f", "#edc948", "#b07aa1",
  "#ff9da7", "#9c755f", "#bab0ac"];

// The picker offers this many drives at a time: the newest, or those the search finds.
const PICK = 50;

export async function comparePage() {
  document.title = "Compare · TPMS";
  // One request each, the same size at 5 vehicles and at 500: the server groups the drives.
  const first = await api("/api/fleet/spread?group_by=vehicle&metric=deviation");
  if (!first.drives) {
    setMain(el("h1", {}, "Fleet comparison"),
      el("div", { class: "empty" }, "No processed drives yet: upload drives on a vehicle's page."));
    return;
  }
  // Names of the vehicles the picker shows, asked for by id as rows arrive: not the whole fleet.
  const vehicleById = new Map();
  async function nameVehicles(drives) {
    const ids = [...new Set(drives.map((d) => d.vehicle_id))].filter((id) => !vehicleById.has(id));
    if (!ids.length) return;
    const found = await api(`/api/vehicles?limit=${ids.length}&` + ids.map((id) => `id=${id}`).join("&"));
    for (const v of found) vehicleById.set(v.id, v);
  }
  const group = el("select", { id: "group-by" }, [["vehicle", "vehicle"], ["tire", "tire"],
    ["pressure", "pressure state"]].map(([v, t]) => el("option", { value: v }, t)));
  const metric = el("select", { id: "metric" }, [["deviation", "deviation from calibration"],
    ["resonance", "mean resonance"]].map(([v, t]) => el("option", { value: v }, t)));
  const spread = el("div", { class: "plot", id: "plot-spread" });
  const overlay = el("div", { class: "plot", id: "plot-overlay" });
  const describe = (d) => `#${d.id} ${vehicleById.get(d.vehicle_id)?.name || `vehicle ${d.vehicle_id}`} · ` +
    `${d.label || ""} · ${when(d.started_at || d.created_at).slice(0, 10)}`;
  const picker = el("select", { id: "drive-picker", multiple: true, size: 8, "aria-label": "drives to overlay" });
  const pickerNote = el("p", { class: "muted", id: "picker-note" });
  const search = el("input", { id: "drive-search", type: "search", placeholder: "search drives: vehicle, label, date",
                               "aria-label": "search drives" });
  let shownDrives = new Map();
  async function fillPicker(text, { selectFirst = false, also = [] } = {}) {
    const query = `/api/drives?status=done&order=newest&limit=${PICK}` + (text ? `&q=${encodeURIComponent(text)}` : "");
    const { items, total } = await apiPage(query);
    // Drives the URL asks for, also those older than the newest page: fetched by id.
    const missing = also.filter((id) => !items.some((d) => d.id === id));
    const asked = (await Promise.all(missing.slice(0, 10).map((id) => api(`/api/drives/${id}`).catch(() => null))))
      .filter(Boolean);
    const kept = [...[...picker.selectedOptions].map((o) => shownDrives.get(Number(o.value))).filter(Boolean),
      ...asked, ...items.filter((d) => also.includes(d.id))];
    const rows = [...kept, ...items.filter((d) => !kept.some((k) => k.id === d.id))];
    await nameVehicles(rows);
    shownDrives = new Map(rows.map((d) => [d.id, d]));
    picker.replaceChildren(...rows.map((d) => el("option", { value: d.id, selected: kept.includes(d) }, describe(d))));
    if (selectFirst) for (const option of [...picker.options].slice(0, 2)) option.selected = true;
    pickerNote.textContent = total > items.length
      ? `The newest ${items.length} of ${total} matching drives; search to find others.` : "";
  }
  let searching;
  search.addEventListener("input", () => {
    clearTimeout(searching);
    searching = setTimeout(() => fillPicker(search.value.trim()), 250);
  });
  const overlayWheel = el("select", { id: "overlay-wheel", "aria-label": "wheel to overlay" },
    WHEELS.map((w) => el("option", { value: w }, w)));

  // What is compared lives in the URL (?group_by=&metric=&wheel=&drives=3,9), to share or reload.
  const asked = new URLSearchParams(window.location.search);
  const askedDrives = (asked.get("drives") || "").split(",").map(Number).filter((n) => Number.isInteger(n) && n > 0);
  for (const [node, key] of [[group, "group_by"], [metric, "metric"], [overlayWheel, "wheel"]]) {
    if ([...node.options].some((o) => o.value === asked.get(key))) node.value = asked.get(key);
  }
  function share() {
    const url = new URL(window.location.href);
    const ids = [...picker.selectedOptions].map((o) => o.value);
    url.search = new URLSearchParams({ group_by: group.value, metric: metric.value, wheel: overlayWheel.value,
      ...(ids.length ? { drives: ids.join(",") } : {}) }).toString();
    window.history.replaceState(null, "", url);
  }

  let latest = first;
  async function drawSpread() {
    share();
    const asked = `group_by=${group.value}&metric=${metric.value}`;
    const body = latest && latest.group_by === group.value && latest.metric === metric.value
      ? latest : await api(`/api/fleet/spread?${asked}`);
    latest = body;
    const byDeviation = body.metric === "deviation";
    const traces = WHEELS.map((w) => {
      const boxes = body.boxes.filter((b) => b.wheel === w);
      return { type: "box", name: w, x: boxes.map((b) => plotText(b.group)), q1: boxes.map((b) => b.q1),
               median: boxes.map((b) => b.median), q3: boxes.map((b) => b.q3), mean: boxes.map((b) => b.mean),
               lowerfence: boxes.map((b) => b.lower_fence), upperfence: boxes.map((b) => b.upper_fence),
               marker: { color: WHEEL_COLORS[w] },
               text: boxes.map((b) => plotText(`${b.n} drive(s)`)), hoverinfo: "y+text" };
    });
    const left = [];
    const shownGroups = new Set(body.boxes.map((b) => b.group)).size;
    const cut = body.groups_total > shownGroups
      ? ` Showing the ${shownGroups} of ${body.groups_total} ${group.options[group.selectedIndex].text} groups ` +
        "whose lowest wheel sits lowest." : "";
    if (byDeviation && body.not_calibrated) left.push(`${body.not_calibrated} drive(s) of vehicles without a calibration are not shown.`);
    if (byDeviation && body.not_judged) left.push(`${body.not_judged} drive(s) not judged yet or not judged for their ABS spec.`);
    spreadNote.textContent = byDeviation
      ? "Deviation of each wheel's resonance from its vehicle's active calibration (recent driving of each drive): " +
        "below about -0.6 Hz a tire has lost pressure, and a vehicle with all four tires low stands out as a whole. " +
        `Boxes over ${body.drives} drive(s): median, quartiles, whiskers to 1.5 interquartile ranges. ` + left.join(" ") + cut
      : `Mean resonance of each wheel over each of ${body.drives} drive(s); vehicles and tires differ by a few Hz ` +
        "at nominal pressure." + cut;
    plot(spread, traces, { title: { text: byDeviation ? "Deviation from calibration per drive, by group and wheel"
      : "Mean resonance per drive, by group and wheel" }, boxmode: "group",
      xaxis: { title: { text: group.options[group.selectedIndex].text, standoff: 14 }, automargin: true },
      yaxis: { title: { text: byDeviation ? "deviation from calibration (Hz)" : "resonance frequency (Hz)" } } });
  }

  // One colour per drive, one wheel at a time: five drives stay readable.
  async function drawOverlay() {
    share();
    const ids = [...picker.selectedOptions].map((o) => Number(o.value));
    const w = overlayWheel.value;
    const tracks = await Promise.all(ids.map((id) => api(`/api/drives/${id}/resonance?max_points=1500`)));
    const traces = [];
    tracks.forEach((track, i) => {
      const r = track.wheels[w];
      if (!r) return;
      const d = shownDrives.get(ids[i]);
      // A drive's name is long; broken into lines the plot holds, its legend stays in the plot.
      const name = wrapWords(plotText(describe(d)), Math.max(24, Math.floor(overlay.clientWidth / 7.5) - 6)).join("<br>");
      const { x, ys: [f] } = withGaps(r.t_s, [r.f_hz]);
      traces.push({ type: "scatter", mode: "lines", x, y: f, name,
                    line: { color: DRIVE_COLORS[i % DRIVE_COLORS.length], width: 1.5 } });
    });
    await plot(overlay, traces, { title: { text: `Resonance tracks of the selected drives, ${w}` },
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
    el("div", { class: "inline" }, search, el("label", {}, " wheel ", overlayWheel)), pickerNote,
    el("div", { class: "grid" }, picker, overlay));
  await Promise.all([drawSpread(), fillPicker("", { selectFirst: !askedDrives.length, also: askedDrives })]);
  await drawOverlay();
}

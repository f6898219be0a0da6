import { me } from "./session.js";
import { api, el, STATUS, statusBadge } from "./util.js";
import { pressureInputs } from "./manage.js";

// Drag-and-drop upload of one or many files, a progress bar per file while it uploads, then the
// drive's live status until done or failed (with the server's reason).
export function uploadBox(vehicleId, onChange) {
  const list = el("div", { id: "uploads" });
  const input = el("input", { type: "file", multiple: true, id: "file-input" });
  const zone = el("div", { class: "dropzone", id: "dropzone" },
    el("label", { for: "file-input" }, "Drop drive logs here (CSV, also .gz/.bz2/.zst, Parquet, MDF .mf4/.mdf/.dat), or choose files: "), input);
  // What the test engineer knows of the drive(s) about to be uploaded; applies to each file of
  // the next drop, and can be edited on each drive's page afterwards.
  const label = el("input", { id: "upload-label", maxlength: 500, placeholder: "e.g. 70 % RL, highway" });
  const started = el("input", { id: "upload-started", type: "datetime-local" });
  const pressures = pressureInputs("upload");
  const meta = el("details", { class: "manage", id: "upload-meta" },
    el("summary", {}, "Label, start time and measured pressures for the next upload"),
    el("div", { class: "inline card" }, el("label", {}, "Label", label), el("label", {}, "Started", started),
      pressures.table,
      el("p", { class: "muted" }, "Filled in fields go with every file of the next drop or choice; leave the label ",
        "empty to keep each file's own name out of it.")));
  zone.addEventListener("dragover", (e) => { e.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    zone.classList.remove("over");
    for (const file of e.dataTransfer.files) send(file);
  });
  input.addEventListener("change", () => { for (const file of input.files) send(file); input.value = ""; });

  async function send(file) {
    const { csrf_token: csrf } = await me();
    const bar = el("progress", { max: 100, value: 0 });
    const state = el("span", {}, "uploading…");
    const row = el("div", { class: "upload-row", "data-file": file.name }, el("span", {}, file.name), bar, state);
    list.append(row);
    const request = new XMLHttpRequest();
    request.open("POST", `/api/vehicles/${vehicleId}/drives`);
    if (csrf) request.setRequestHeader("X-CSRF-Token", csrf);
    request.upload.addEventListener("progress", (e) => {
      if (e.lengthComputable) bar.value = (100 * e.loaded) / e.total;
    });
    request.addEventListener("load", () => {
      let body = {};
      try { body = JSON.parse(request.responseText); } catch { /* not JSON */ }
      if (request.status >= 400) {
        bar.value = 0;
        state.replaceChildren(el("span", { class: "error" }, body.detail || `error ${request.status}`));
        row.dataset.state = "rejected";
        return;
      }
      bar.value = 100;
      watch(body.id, state, row, request.status === 200);
    });
    request.addEventListener("error", () => state.replaceChildren(el("span", { class: "error" }, "network error")));
    const form = new FormData();
    form.append("file", file);
    if (label.value.trim()) form.append("label", label.value.trim());
    if (started.value) form.append("started_at", started.value);
    const measured = pressures.value();
    if (measured) form.append("pressures_kpa", JSON.stringify(measured));
    request.send(form);
  }

  async function watch(driveId, state, row, existing) {
    const link = el("a", { href: `/drives/${driveId}` }, `drive ${driveId}`);
    for (;;) {
      const drive = await api(`/api/drives/${driveId}`);
      const note = existing ? " (already uploaded)" : "";
      state.replaceChildren(link, " ", statusBadge(drive.status), note,
        drive.status === STATUS.failed ? el("div", { class: "error" }, drive.error) : "");
      row.dataset.state = drive.status;
      if (drive.status === STATUS.done || drive.status === STATUS.failed) { onChange(); return; }
      await new Promise((resolve) => setTimeout(resolve, 700));
    }
  }

  return el("div", {}, meta, zone, list);
}

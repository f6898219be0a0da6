import { api, el, statusBadge } from "./util.js";

// Drag-and-drop upload of one or many files, a progress bar per file while it uploads, then the
// drive's live status until done or failed (with the server's reason).
export function uploadBox(vehicleId, onChange) {
  const list = el("div", { id: "uploads" });
  const input = el("input", { type: "file", multiple: true, id: "file-input" });
  const zone = el("div", { class: "dropzone", id: "dropzone" },
    "Drop drive logs here (CSV, Parquet, MDF4), or ", input);
  zone.addEventListener("dragover", (e) => { e.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    zone.classList.remove("over");
    for (const file of e.dataTransfer.files) send(file);
  });
  input.addEventListener("change", () => { for (const file of input.files) send(file); input.value = ""; });

  function send(file) {
    const bar = el("progress", { max: 100, value: 0 });
    const state = el("span", {}, "uploading…");
    const row = el("div", { class: "upload-row", "data-file": file.name }, el("span", {}, file.name), bar, state);
    list.append(row);
    const request = new XMLHttpRequest();
    request.open("POST", `/api/vehicles/${vehicleId}/drives`);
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
    request.send(form);
  }

  async function watch(driveId, state, row, existing) {
    const link = el("a", { href: `/drives/${driveId}` }, `drive ${driveId}`);
    for (;;) {
      const drive = await api(`/api/drives/${driveId}`);
      const note = existing ? " (already uploaded)" : "";
      state.replaceChildren(link, " ", statusBadge(drive.status), note,
        drive.status === "failed" ? el("div", { class: "error" }, drive.error) : "");
      row.dataset.state = drive.status;
      if (drive.status === "done" || drive.status === "failed") { onChange(); return; }
      await new Promise((resolve) => setTimeout(resolve, 700));
    }
  }

  return el("div", {}, zone, list);
}

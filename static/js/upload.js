import { me } from "./session.js";
import { api, CAMPAIGN_NAME_MAX_CHARS, el, fromInput, LABEL_MAX_CHARS, STATUS, statusBadge, zoneName } from "./util.js";
import { pressureInputs } from "./manage.js";
import { isLeftover, isZip, zipEntries } from "./zip.js";
import { campaignNamed, campaignSuggestions, joinCampaign } from "./campaign.js";

// A campaign's uploads run a few at a time: dozens at once would only share the same link and
// the server's two parsers, and a zip's entries are unpacked only when their turn comes.
const UPLOADS_AT_ONCE = 2;

// Drag-and-drop upload of files, folders or zips of drive logs: a row per drive with a progress
// bar while it uploads, then the drive's live status until done or failed (with the server's
// reason), and a summary of the whole campaign saying which files failed and why.
export function uploadBox(vehicleId, onChange) {
  const list = el("div", { id: "uploads" });
  const summary = el("div", { id: "upload-summary", class: "card", hidden: true });
  const input = el("input", { type: "file", multiple: true, id: "file-input" });
  const folder = el("input", { type: "file", webkitdirectory: true, id: "folder-input" });
  const zone = el("div", { class: "dropzone", id: "dropzone" },
    el("p", {}, "Drop drive logs, a campaign's folder or a zip of drives here (CSV, also .gz/.bz2/.zst, "
      + "Parquet, MDF .mf4/.mdf/.dat), or choose them:"),
    el("div", { class: "pickers" },
      el("label", {}, "Files or zips ", input), el("label", {}, "A folder ", folder)));
  // What the test engineer knows of the drive(s) about to be uploaded; applies to each file of
  // the next drop, and can be edited on each drive's page afterwards.
  const label = el("input", { id: "upload-label", maxlength: LABEL_MAX_CHARS, placeholder: "e.g. 70 % RL, highway" });
  const started = el("input", { id: "upload-started", type: "datetime-local" });
  const pressures = pressureInputs("upload");
  const nameAsLabel = el("input", { id: "upload-label-from-name", type: "checkbox" });
  // A campaign upload: every drive of the next drop joins this campaign (made if new).
  const campaign = el("input", { id: "upload-campaign", list: "upload-campaign-names", maxlength: CAMPAIGN_NAME_MAX_CHARS,
                                 placeholder: "e.g. winter validation 2026" });
  const meta = el("details", { class: "manage", id: "upload-meta" },
    el("summary", {}, "Campaign, label, start time and measured pressures for the next upload"),
    el("div", { class: "inline card" }, el("label", {}, "Campaign", campaign), campaignSuggestions("upload-campaign-names"),
      el("label", {}, "Label", label), el("label", {}, `Started (your time, ${zoneName()})`, started),
      pressures.table,
      el("p", { class: "muted" }, "Filled in fields go with every file of the next drop or choice; leave the label ",
        "empty to keep each file's own name out of it.")));
  const waiting = [];
  let running = 0;
  zone.addEventListener("dragover", (e) => { e.preventDefault(); zone.classList.add("over"); });
  zone.addEventListener("dragleave", () => zone.classList.remove("over"));
  zone.addEventListener("drop", (e) => {
    e.preventDefault();
    zone.classList.remove("over");
    // The entries must be taken now: the browser empties the drop's data after this handler.
    const entries = [...e.dataTransfer.items].map((item) => item.webkitGetAsEntry && item.webkitGetAsEntry());
    if (entries.every(Boolean)) { for (const entry of entries) addEntry(entry); } else addFiles(e.dataTransfer.files);
  });
  input.addEventListener("change", () => { addFiles(input.files); input.value = ""; });
  folder.addEventListener("change", () => { addFiles(folder.files); folder.value = ""; });

  // What the next drop or choice goes up with, fixed now (the fields may change meanwhile):
  // the form fields, and whether each file's name is to be its label.
  function uploadOptions() {
    const fields = {};
    if (label.value.trim()) fields.label = label.value.trim();
    if (started.value) fields.started_at = fromInput(started.value);  // the browser's clock, sent as UTC
    const measured = pressures.value();
    if (measured) fields.pressures_kpa = JSON.stringify(measured);
    // One lookup (or creation) per drop, shared by its files, started when the first needs it.
    const name = campaign.value.trim();
    let campaignId = null;
    const campaignOf = name ? () => (campaignId ??= campaignNamed(name)) : null;
    return { fields, nameAsLabel: nameAsLabel.checked && !fields.label, campaignOf, campaignName: name };
  }

  function addFiles(files) {
    const options = uploadOptions();
    // In path order, so a campaign's rows read like its folder.
    const byPath = [...files].map((file) => [file.webkitRelativePath || file.name, file])
      .sort(([a], [b]) => a.localeCompare(b));
    for (const [path, file] of byPath) if (!isLeftover(path)) addFile(file, path, options);
  }

  // A dropped folder, walked recursively (a directory reader hands out its entries in batches).
  async function addEntry(entry, options = uploadOptions()) {
    if (isLeftover(entry.fullPath.replace(/^\//, ""))) return;
    if (entry.isFile) {
      entry.file((file) => addFile(file, entry.fullPath.replace(/^\//, ""), options));
      return;
    }
    const reader = entry.createReader();
    const children = [];
    for (;;) {
      const batch = await new Promise((resolve, reject) => reader.readEntries(resolve, reject));
      if (!batch.length) break;
      children.push(...batch);
    }
    children.sort((a, b) => a.name.localeCompare(b.name));
    for (const child of children) await addEntry(child, options);
  }

  async function addFile(file, path, options) {
    if (!isZip(file)) { enqueue({ path, name: file.name, open: async () => file }, options); return; }
    let entries;
    try {
      entries = await zipEntries(file);
    } catch (error) {
      const row = addRow(path);
      refuse(row, error.message);
      return;
    }
    if (!entries.length) refuse(addRow(path), "the zip holds no files");
    for (const entry of entries) {
      const name = entry.path.split("/").pop();
      enqueue({ path: `${path}/${entry.path}`, name, open: entry.open }, options);
    }
  }

  function addRow(path) {
    const bar = el("progress", { max: 100, value: 0 });
    const state = el("span", {}, "waiting");
    const row = el("div", { class: "upload-row", "data-file": path, "data-state": "waiting" },
      uploadName(path), bar, state);
    row.bar = bar;
    row.state = state;
    list.append(row);
    summarise();
    return row;
  }

  function refuse(row, reason) {
    row.bar.value = 0;
    row.state.replaceChildren(el("span", { class: "error" }, reason));
    row.dataset.reason = reason;
    setState(row, "rejected");
  }

  function setState(row, state) {
    row.dataset.state = state;
    summarise();
  }

  function enqueue(item, options) {
    waiting.push({ item, options, row: addRow(item.path) });
    pump();
  }

  function pump() {
    while (running < UPLOADS_AT_ONCE && waiting.length) {
      const job = waiting.shift();
      running++;
      send(job).finally(() => { running--; pump(); });
    }
  }

  async function send({ item, options, row }) {
    let blob;
    try {
      blob = await item.open();
    } catch (error) {
      refuse(row, error.message);
      return;
    }
    const { csrf_token: csrf } = await me();
    row.state.replaceChildren("uploading…");
    setState(row, "uploading");
    const form = new FormData();
    form.append("file", blob, item.name);
    for (const [key, value] of Object.entries(options.fields)) form.append(key, value);
    if (options.nameAsLabel) form.append("label", item.name);
    await new Promise((resolve) => {
      const request = new XMLHttpRequest();
      request.open("POST", `/api/vehicles/${vehicleId}/drives`);
      if (csrf) request.setRequestHeader("X-CSRF-Token", csrf);
      request.upload.addEventListener("progress", (e) => {
        if (e.lengthComputable) row.bar.value = (100 * e.loaded) / e.total;
      });
      // Sent: the server reads and checks the whole file before it answers (seconds for a
      // big one), which a bar standing at 100 % does not say.
      request.upload.addEventListener("load", () => {
        row.state.replaceChildren("checking the file…");
        setState(row, "checking");
      });
      request.addEventListener("load", () => {
        let body = {};
        try { body = JSON.parse(request.responseText); } catch { /* not JSON */ }
        if (request.status >= 400) {
          refuse(row, body.detail || `error ${request.status}`);
        } else {
          row.bar.value = 100;
          const asked = form.get("label");
          // Bytes uploaded before are that drive: nothing of this upload's details is applied.
          watch(body.id, row, request.status === 200 ? { label: body.label, relabel: asked && asked !== body.label } : null);
          if (options.campaignOf) join(options, body.id, row);
        }
        resolve();
      });
      request.addEventListener("error", () => { refuse(row, "network error"); resolve(); });
      request.send(form);
    });
  }

  // The drive is stored: into the campaign now, whatever its processing comes to. A refusal
  // is said on the row; the drive stays uploaded.
  async function join(options, driveId, row) {
    const note = el("small", { class: "campaign-note" });
    row.append(note);
    try {
      const campaignId = await options.campaignOf();
      await joinCampaign(campaignId, [driveId]);
      note.replaceChildren("in campaign ", el("a", { href: `/campaigns/${campaignId}` }, options.campaignName));
    } catch (error) {
      note.className = "campaign-note error";
      note.textContent = `not added to campaign ${options.campaignName}: ${error.message}`;
    }
  }

  // The campaign so far: how many files are where, and each failure with its reason.
  function summarise() {
    const rows = [...list.querySelectorAll(".upload-row")];
    const count = (states) => rows.filter((r) => states.includes(r.dataset.state)).length;
    const failed = rows.filter((r) => r.dataset.state === "rejected" || r.dataset.state === STATUS.failed);
    const done = count([STATUS.done]);
    const pending = rows.length - done - failed.length;
    summary.hidden = rows.length < 2;
    summary.replaceChildren(
      el("strong", {}, `${rows.length} files: ${done} done, ${pending} in progress, ${failed.length} failed`),
      failed.length ? el("ul", { class: "upload-failures" }, failed.map((r) =>
        el("li", {}, el("code", {}, r.dataset.file), ": ", r.dataset.reason || ""))) : "");
  }

  async function watch(driveId, row, existing) {
    const link = el("a", { href: `/drives/${driveId}` }, `drive ${driveId}`);
    for (;;) {
      const drive = await api(`/api/drives/${driveId}`);
      const note = !existing ? "" : existing.relabel
        ? ` (already uploaded, labelled “${existing.label || "no label"}”: nothing changed; edit it on its page)`
        : " (already uploaded)";
      row.state.replaceChildren(link, " ", statusBadge(drive.status), note,
        drive.status === STATUS.failed ? el("div", { class: "error" }, drive.error) : "");
      if (drive.status === STATUS.failed) row.dataset.reason = drive.error || "failed";
      setState(row, drive.status);
      if (drive.status === STATUS.done || drive.status === STATUS.failed) { onChange(); return; }
      await new Promise((resolve) => setTimeout(resolve, 700));
    }
  }

  const options = el("p", {}, el("label", {}, nameAsLabel, " Label each drive with its file name (where no label is filled in)"));
  return el("div", {}, meta, zone, options, summary, list);
}

// A row's file: its name first (what tells drives apart), then the folder or zip it came from.
function uploadName(path) {
  const cut = path.lastIndexOf("/");
  return el("span", { class: "upload-name", title: path }, el("span", {}, path.slice(cut + 1)),
    cut > 0 ? el("small", { class: "muted" }, path.slice(0, cut)) : "");
}

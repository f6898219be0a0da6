// Bulk reprocessing on the vehicle page: start a run of every drive (after a pipeline update or
// a corrected ABS spec), follow its progress, cancel it. The workers do the work a few drives at
// a time (app/reprocessing/service.py): the pages keep showing the other drives meanwhile.
import { api, el } from "./util.js";

// One line for a run: "Reprocessing: 40 of 120 drives done, 2 failed, 4 in flight, about 5 min left."
export function runText(run) {
  const finished = run.done + run.failed;
  const head = {
    running: "Reprocessing",
    cancelling: "Cancelled; finishing the drives in flight",
    cancelled: "Reprocessing cancelled",
    done: "Reprocessed",
  }[run.state];
  const parts = [`${finished} of ${run.total} drive${run.total === 1 ? "" : "s"} done`];
  if (run.failed) parts.push(`${run.failed} failed`);
  if (run.in_flight) parts.push(`${run.in_flight} in flight`);
  if (run.cancelled) parts.push(`${run.cancelled} not reprocessed`);
  if (run.remaining_s !== null && run.remaining_s !== undefined) {
    parts.push(run.remaining_s < 60 ? "under a minute left" : `about ${Math.round(run.remaining_s / 60)} min left`);
  }
  return `${head}: ${parts.join(", ")}.`;
}

const POLL_MS = 3000;

export function reprocessPanel(vehicleId, onEnded) {
  const line = el("span", { id: "reprocess-progress", role: "status" });
  const start = el("button", { type: "button", class: "secondary", id: "reprocess-all" }, "Reprocess all drives");
  const cancel = el("button", { type: "button", class: "secondary", id: "reprocess-cancel", hidden: true }, "Cancel");
  const panel = el("div", { class: "inline needs-engineer", id: "reprocess" }, start, cancel, line);
  let current = null;

  async function follow(run) {
    current = run;
    line.className = run.failed ? "form-message error" : "muted";
    line.textContent = runText(run);
    const active = run.state === "running" || run.state === "cancelling";
    start.hidden = active;
    cancel.hidden = run.state !== "running";
    if (active && document.contains(panel)) {
      setTimeout(async () => follow(await api(`/api/reprocess/${run.id}`)), POLL_MS);
    } else if (!active && onEnded) {
      onEnded(run);
    }
  }

  start.addEventListener("click", async () => {
    if (!window.confirm("Reprocess every drive of this vehicle with the current pipeline and ABS spec? "
        + "A few drives at a time are unavailable while they are processed again.")) return;
    try {
      await follow(await api(`/api/vehicles/${vehicleId}/reprocess`, { method: "POST" }));
    } catch (error) {
      line.className = "form-message error";
      line.textContent = error.message;
    }
  });
  cancel.addEventListener("click", async () => {
    try {
      current = await api(`/api/reprocess/${current.id}/cancel`, { method: "POST" });
    } catch (error) {
      line.textContent = error.message;
    }
  });
  api(`/api/reprocess?active=true&vehicle_id=${vehicleId}&limit=1`)
    .then((active) => { if (active.length) follow(active[0]); })
    .catch((error) => { line.className = "form-message error"; line.textContent = error.message; });
  return panel;
}

// Client-side routing: the server answers every page URL with this app; the path picks the page.
import { el, setMain } from "./util.js";
import { fleetPage } from "./fleet.js";
import { vehiclePage } from "./vehicle.js";
import { drivePage } from "./drive.js";
import { comparePage } from "./compare.js";
import { accountPage } from "./account.js";
import { auditPage } from "./history.js";
import { campaignPage, campaignsPage } from "./campaign.js";
import { showUser } from "./session.js";

const routes = [
  [/^\/$/, () => fleetPage()],
  [/^\/vehicles\/(\d+)$/, (m) => vehiclePage(Number(m[1]))],
  [/^\/drives\/(\d+)$/, (m) => drivePage(Number(m[1]))],
  [/^\/compare$/, () => comparePage()],
  [/^\/account$/, () => accountPage()],
  [/^\/audit$/, () => auditPage()],
  [/^\/campaigns$/, () => campaignsPage()],
  [/^\/campaigns\/(\d+)$/, (m) => campaignPage(Number(m[1]))],
];

async function route() {
  const path = window.location.pathname;
  try {
    await showUser();
  } catch (error) {
    setMain(el("h1", {}, "Something went wrong"), el("p", { class: "error" }, error.message));
    document.body.dataset.ready = "true";
    return;
  }
  for (const [pattern, page] of routes) {
    const match = path.match(pattern);
    if (match) {
      try {
        await page(match);
      } catch (error) {
        setMain(el("h1", {}, "Something went wrong"), el("p", { class: "error" }, error.message));
      }
      document.body.dataset.ready = "true";  // end-to-end tests wait for this
      performance.mark("page-ready");
      return;
    }
  }
  setMain(el("h1", {}, "Page not found"), el("p", {}, el("a", { href: "/" }, "Back to the fleet")));
  document.body.dataset.ready = "true";
  performance.mark("page-ready");  // python -m bench.pages's baseline: the shell alone
}

route();

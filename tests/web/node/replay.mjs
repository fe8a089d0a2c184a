// The page replays a recording: pick it in the source menu, see the tracks and the recorded violation.
// Usage: node replay.mjs <base url> <recording name> <screenshot.png>   (API key on stdin)
import { chromium } from "playwright-core";

const [base, recording, shot] = process.argv.slice(2);
const key = (await new Promise((resolve) => {
  let data = "";
  process.stdin.on("data", (d) => { data += d; });
  process.stdin.on("end", () => resolve(data));
})).trim();
const origin = new URL(base);
const browser = await chromium.launch({
  executablePath: process.env.UTM_CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const out = { offOrigin: [], consoleErrors: [] };
try {
  const context = await browser.newContext({ viewport: { width: 1400, height: 860 } });
  await context.route("**/*", (route) => {
    const u = new URL(route.request().url());
    if (u.host === origin.host || u.protocol === "data:") return route.continue();
    out.offOrigin.push(u.href);
    return route.abort();
  });
  const page = await context.newPage();
  page.on("console", (m) => { if (m.type() === "error") out.consoleErrors.push(m.text()); });
  await page.goto(base);
  await page.fill("#key-input", key);
  await page.click("#login button[type=submit]");
  await page.waitForSelector(`#source-select option[value="${recording}"]`, { state: "attached", timeout: 20000 });
  await page.selectOption("#source-select", recording);
  await page.waitForFunction(() => window.utmPage.hello?.source.kind === "replay", null, { timeout: 20000 });
  // sent to the running replay; at 2x case C's 2.1 s violation stays about 1 s in the table (at 5x its
  // 0.4 s could pass between two frames of a page starved of CPU, and the wait below timed out in one CI run)
  await page.selectOption("#speed-select", "2");
  out.sourceLabel = await page.textContent("#source-label");
  await page.waitForFunction(() => Number(document.getElementById("vehicle-count").textContent) === 2, null, { timeout: 20000 });
  const rowSel = '#active-alerts tr[data-kind="violation"]';
  await page.waitForSelector(rowSel, { timeout: 30000 });
  // read the cells in one step in the page (as e2e.mjs does): the table is redrawn every tick, and a row
  // handle taken a moment earlier may be detached, whose innerText has no cell tabs
  out.violationRow = await page.$eval(rowSel, (tr) => Array.from(tr.cells, (c) => c.innerText).join('\t'));
  out.violationLogged = await page.locator('#alert-log li[data-kind="violation"]').count();
  await page.screenshot({ path: shot });
  await page.waitForFunction(() => document.getElementById("conn").textContent === "replay ended", null, { timeout: 30000 });
  out.ended = true;
  out.ok = true;
} catch (e) {
  out.error = String(e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(out));

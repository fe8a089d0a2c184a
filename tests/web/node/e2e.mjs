// End-to-end check of the live page in Debian's chromium, driven by playwright-core (no browser download).
// Usage: node e2e.mjs <base url> <screenshot.png> <timeout s> <ownship id> <obstacle id>   (API key on stdin)
// Prints one JSON line: what the page showed, every request it made, and any request off the origin.
import { chromium } from "playwright-core";

const [base, shot, timeoutS = "120", ownId = "uav", obsId = "obstacle"] = process.argv.slice(2);
const key = (await new Promise((resolve) => {
  let data = "";
  process.stdin.on("data", (d) => { data += d; });
  process.stdin.on("end", () => resolve(data));
})).trim(); // on stdin, not argv: a command line is visible to every process on the machine
const deadline = Number(timeoutS) * 1000;
const origin = new URL(base);
const sameOrigin = (u) => {
  const url = new URL(u);
  return url.host === origin.host && ["http:", "ws:"].includes(url.protocol) || url.protocol === "data:";
};

const browser = await chromium.launch({
  executablePath: process.env.UTM_CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const out = { requests: [], offOrigin: [], consoleErrors: [], pageErrors: [] };
try {
  const context = await browser.newContext({ viewport: { width: 1400, height: 860 } });
  // Every request the page makes goes through here: same-origin ones proceed, anything else is refused and logged.
  await context.route("**/*", (route) => {
    const u = route.request().url();
    out.requests.push(u);
    if (sameOrigin(u)) return route.continue();
    out.offOrigin.push(u);
    return route.abort();
  });
  const page = await context.newPage();
  page.on("websocket", (ws) => { out.requests.push(ws.url()); if (!sameOrigin(ws.url())) out.offOrigin.push(ws.url()); });
  page.on("console", (m) => { if (m.type() === "error") out.consoleErrors.push(m.text()); });
  page.on("pageerror", (e) => out.pageErrors.push(String(e)));
  page.on("request", (r) => { if (!sameOrigin(r.url())) out.offOrigin.push(r.url()); });

  await page.goto(base, { waitUntil: "load" });
  await page.waitForSelector("#login[open]", { timeout: 10000 });
  out.dataBeforeKey = await page.evaluate(() => window.utmPage.frame !== null);
  await page.fill("#key-input", key);
  await page.click("#login button[type=submit]");
  await page.waitForFunction(() => Number(document.getElementById("vehicle-count").textContent) >= 2, null, { timeout: deadline });
  out.vehiclesShown = Number(await page.textContent("#vehicle-count"));
  out.ids = await page.evaluate(() => window.utmPage.ids.slice());
  // watch the pair from the start, so its series shows the approach and the crossing
  await page.waitForFunction(([a, b]) => window.utmPage.idIndex.has(a) && window.utmPage.idIndex.has(b), [ownId, obsId], { timeout: deadline });
  await page.evaluate(([a, b]) => window.utmPage.selectPair(window.utmPage.idIndex.get(a), window.utmPage.idIndex.get(b)), [ownId, obsId]);
  const rowSel = '#active-alerts tr[data-kind="violation"]';
  await page.waitForSelector(rowSel, { timeout: deadline });
  // read the cells in one step in the page: the table is redrawn every tick (the held-age threshold moves with
  // the ages), and a row handle taken a moment earlier may be detached, whose innerText has no cell tabs
  out.violationRow = await page.$eval(rowSel, (tr) => Array.from(tr.cells, (c) => c.innerText).join('\t'));
  out.violationLogged = await page.locator('#alert-log li[data-kind="violation"]').count();
  out.violationAlert = await page.locator('#alert-log li[data-kind="violation"]').first().innerText();
  await page.evaluate((a) => window.utmPage.selectVehicle(window.utmPage.idIndex.get(a)), ownId);
  await page.waitForSelector("#vehicle-details dl", { timeout: 10000 });
  await page.waitForTimeout(300); // the next panel refresh
  await page.screenshot({ path: shot }); // during the violation
  await page.waitForTimeout(2000); // the series past the crossing
  out.seriesPoints = await page.evaluate(() => window.utmPage.seriesPoints());
  out.pairValues = await page.textContent("#pair-values");
  out.vehicleDetails = await page.innerText("#vehicle-details");
  out.ok = true;
} catch (e) {
  out.error = String(e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(out));

// Browser-side cost of the live page: animation-frame intervals, long tasks and frames received,
// measured in Debian's chromium over `seconds` while the service streams.  (bench/bench_web_browser.py)
// Usage: node perf.mjs <base url> <seconds> <screenshot.png>   (API key on stdin)
import { chromium } from "playwright-core";

const [base, seconds = "10", shot = ""] = process.argv.slice(2);
const key = (await new Promise((resolve) => {
  let data = "";
  process.stdin.on("data", (d) => { data += d; });
  process.stdin.on("end", () => resolve(data));
})).trim();
const browser = await chromium.launch({
  executablePath: process.env.UTM_CHROMIUM || "/usr/bin/chromium",
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
const out = {};
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 860 } });
  await page.addInitScript(() => {
    window.__perf = { raf: [], long: [] };
    new PerformanceObserver((list) => { for (const e of list.getEntries()) window.__perf.long.push(e.duration); })
      .observe({ type: "longtask", buffered: true });
  });
  await page.goto(base, { waitUntil: "load" });
  await page.fill("#key-input", key);
  await page.click("#login button[type=submit]");
  await page.waitForFunction(() => window.utmPage.frame !== null, null, { timeout: 30000 });
  await page.waitForTimeout(2000); // warm-up
  const cdp = await page.context().newCDPSession(page);
  await cdp.send("Performance.enable");
  const metrics = async () => Object.fromEntries((await cdp.send("Performance.getMetrics")).metrics.map((m) => [m.name, m.value]));
  const before = await metrics();
  out.result = await page.evaluate((ms) => new Promise((resolve) => {
    const p = window.__perf; p.long.length = 0;
    const v = window.utmPage.view, draw = v.draw.bind(v), drawMs = [];
    v.draw = (s) => { const a = performance.now(); draw(s); drawMs.push(performance.now() - a); };
    const seq0 = window.utmPage.frame.seq;
    let last = performance.now();
    const t0 = last;
    const gaps = [];
    function step(now) {
      gaps.push(now - last); last = now;
      if (now - t0 < ms) requestAnimationFrame(step);
      else {
        gaps.sort((a, b) => a - b);
        const q = (f) => gaps[Math.min(gaps.length - 1, Math.floor(f * gaps.length))];
        resolve({
          seconds: (now - t0) / 1000,
          vehicles: window.utmPage.frame.n,
          open_conflicts: window.utmPage.status ? window.utmPage.status.conflicts.length : 0,
          frames_received: window.utmPage.frame.seq - seq0,
          animation_frames: gaps.length,
          raf_p50_ms: q(0.5), raf_p95_ms: q(0.95), raf_max_ms: gaps[gaps.length - 1],
          draws: drawMs.length,
          draw_p50_ms: drawMs.sort((a, b) => a - b)[Math.floor(drawMs.length / 2)] ?? 0,
          draw_max_ms: drawMs.length ? drawMs[drawMs.length - 1] : 0,
          long_tasks: p.long.length, long_task_max_ms: p.long.length ? Math.max(...p.long) : 0,
          heap_mb: performance.memory ? performance.memory.usedJSHeapSize / 1e6 : null,
        });
      }
    }
    requestAnimationFrame(step);
  }), Number(seconds) * 1000);
  const after = await metrics();
  // main-thread time spent on tasks / scripts / layout+style during the window, as a fraction of it
  const span = out.result.seconds;
  out.result.main_thread_busy = (after.TaskDuration - before.TaskDuration) / span;
  out.result.script_busy = (after.ScriptDuration - before.ScriptDuration) / span;
  out.result.layout_style_busy = (after.LayoutDuration + after.RecalcStyleDuration - before.LayoutDuration - before.RecalcStyleDuration) / span;
  if (shot) await page.screenshot({ path: shot });
  out.ok = true;
} catch (e) {
  out.error = String(e);
} finally {
  await browser.close();
}
console.log(JSON.stringify(out));

// Drives the demo page in headless Chromium (Debian's, through playwright-core): loads it, runs
// one pair given by URL (or, for LEFT_URL "sample", clicks the page's sample button), and writes
// what the page computed and a screenshot.
//
//   node examples/web/drive.mjs URL LEFT_URL RIGHT_URL OUT.json SHOT.png [CHROMIUM]
import { writeFileSync } from "node:fs";
import { chromium } from "playwright-core";

const [url, left, right, out, shot, executable = "/usr/bin/chromium"] = process.argv.slice(2);
if (!shot) {
  console.error("usage: node drive.mjs URL LEFT_URL RIGHT_URL OUT.json SHOT.png [CHROMIUM]");
  process.exit(2);
}
// the flags a closed network needs: no background connections, no component updates
const browser = await chromium.launch({
  executablePath: executable,
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 900, height: 700 } });
  const messages = [];
  page.on("console", (m) => messages.push(`${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => messages.push(`pageerror: ${e.message}`));
  await page.goto(url);
  await page.waitForFunction(() => window.phasor !== undefined);
  // LEFT_URL "sample": the page's own button, as a visitor runs the sample pair
  const result = left === "sample"
    ? await (async () => {
      await page.evaluate(() => window.phasor.ready);
      await page.click("#sample");
      await page.waitForFunction(() => /^\d+x\d+ in \d+ ms|^error/.test(document.getElementById("status").textContent),
        null, { timeout: 240000 });
      return page.evaluate(() => window.phasor.last ?? { error: document.getElementById("status").textContent });
    })().catch((e) => ({ error: String(e) }))
    : await page.evaluate(async ([l, r]) => {
      await window.phasor.ready;
      return window.phasor.runUrls(l, r);
    }, [left, right]).catch((e) => ({ error: String(e) }));
  result.isolated = await page.evaluate(() => self.crossOriginIsolated);
  result.status = await page.textContent("#status");
  result.messages = messages;
  writeFileSync(out, JSON.stringify(result));
  await page.screenshot({ path: shot, fullPage: true });
} finally {
  await browser.close();
}

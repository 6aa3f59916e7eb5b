// Opens a run's report.html in headless Chromium (through playwright-core) and prints one
// JSON line: console errors and page errors, whether the tables and the viewer are
// there, how many canvas pixels differ from the background, and the screenshots taken.
// Usage: node report_check.js REPORT.html OUT_DIR (NODE_PATH must reach playwright-core;
// TPGP_CHROMIUM names the browser, default /usr/bin/chromium).
const path = require('path');
const { chromium } = require('playwright-core');

(async () => {
  const [report, outDir] = process.argv.slice(2);
  const browser = await chromium.launch({
    executablePath: process.env.TPGP_CHROMIUM || '/usr/bin/chromium',
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
  const errors = [];
  const requests = [];
  const page = await browser.newPage({ viewport: { width: 1280, height: 1280 } });
  page.on('console', (m) => { if (m.type() === 'error') errors.push(`console: ${m.text()}`); });
  page.on('pageerror', (e) => errors.push(`page: ${e.message}`));
  page.on('request', (r) => { if (!r.url().startsWith('file:') && !r.url().startsWith('data:')) requests.push(r.url()); });
  const url = 'file://' + path.resolve(report);
  await page.goto(url + '#t=' + (process.env.TPGP_REPORT_TIME || '1.1'));
  await page.waitForFunction(() => document.body.dataset.viewer === 'ready', null, { timeout: 60000 });
  const state = await page.evaluate(() => {
    const c = document.getElementById('viewer');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let painted = 0;
    for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - 0xf4) + Math.abs(d[i + 1] - 0xf5) + Math.abs(d[i + 2] - 0xf7) > 24) painted++;
    return {
      painted,
      pixels: c.width * c.height,
      triangles: Number(c.dataset.triangles || 0),
      tables: document.querySelectorAll('table').length,
      motions: document.querySelectorAll('script.motion').length,
      images: Array.from(document.images).filter((i) => i.complete && i.naturalWidth > 0).length,
      frame: document.getElementById('frame').textContent,
    };
  });
  const shots = { page: path.join(outDir, 'report.png'), viewer: path.join(outDir, 'report-viewer.png') };
  await page.screenshot({ path: shots.page, fullPage: false });
  await page.locator('#viewer').screenshot({ path: shots.viewer });
  // Plays (the frame advances), pauses, and scrubs (back to the first frame).
  const frame = () => page.locator('#frame').textContent();
  const paused = await frame();
  await page.click('#play');
  await page.waitForTimeout(700);
  const playing = await frame();
  await page.click('#play');
  await page.locator('#scrub').fill('0');
  const scrubbed = await frame();
  state.played = playing !== paused;
  state.scrubbed = scrubbed.startsWith('frame 1 /');
  await browser.close();
  console.log(JSON.stringify({ errors, requests, ...state, shots }));
})().catch((e) => {
  console.error(`report check: ${e.stack || e}`);
  process.exit(2);
});

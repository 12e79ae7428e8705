// Drives the ground station's dashboard in Debian's chromium (headless), for
// tests/system/ground.rs:
//   node dashboard.mjs URL [--start] [--bad-map PATH] [--outside-map YAML] [--screenshot PNG] [--timeout-s N]
// 1. loads the page and waits until frames of both cameras, poses and every service's
//    health arrive (the page's DOM counters);
// 2. with --start clicks Start; waits until the vehicle is armed and airborne, clicks Abort,
//    and waits until the page shows it landed and disarmed;
// 3. bad operator input (a corrupt map, a goal outside a map, an unreadable mission): each
//    must be refused in the page.
// Prints one JSON line with what it saw; exits 1 with the reason on stderr otherwise.
import { chromium } from 'playwright-core';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

const args = process.argv.slice(2);
const url = args[0];
const opt = (name) => { const i = args.indexOf(name); return i > 0 ? args[i + 1] : undefined; };
const timeoutMs = Number(opt('--timeout-s') || 300) * 1000;
if (!url) { console.error('usage: node dashboard.mjs URL [options]'); process.exit(2); }

const profile = mkdtempSync(join(tmpdir(), 'vnav-chromium-'));
const context = await chromium.launchPersistentContext(profile, {
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium',
  headless: true,
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
    '--disable-component-update', '--disable-sync'],
});
const seen = { results: [] };
let failed = null;
try {
  const page = context.pages()[0] || await context.newPage();
  page.on('pageerror', (e) => { failed = failed || `page error: ${e.message}`; });
  await page.goto(url);
  const num = (id) => page.$eval('#' + id, (e) => Number(e.textContent));
  const text = (sel) => page.$eval(sel, (e) => e.textContent).catch(() => '');
  const until = async (what, f, ms = timeoutMs) => {
    const t0 = Date.now();
    for (;;) {
      if (failed) throw new Error(failed);
      if (await f()) return Date.now() - t0;
      if (Date.now() - t0 > ms) throw new Error(`timed out (${ms / 1000} s) waiting for ${what}`);
      await page.waitForTimeout(200);
    }
  };

  // 1. Live data.
  seen.live_ms = await until('frames, poses and health', async () =>
    (await num('n-frames-down')) >= 5 && (await num('n-frames-front')) >= 5 && (await num('n-poses')) >= 10 &&
    (await num('n-services')) >= 5 && (await num('n-truth')) >= 1);
  for (const c of ['frames-down', 'frames-front', 'poses', 'truth', 'health', 'services']) seen[c.replace('-', '_')] = await num('n-' + c);
  seen.services_shown = await page.$$eval('#health tr', (rows) => rows.map((r) => r.dataset.service));
  seen.link_topics = await page.$$eval('#link tr', (rows) => rows.map((r) => r.dataset.topic));
  seen.cam_down_width = await page.$eval('#cam-down', (e) => e.naturalWidth);

  const submit = async (fill, button) => {
    const n = Number(await page.$eval('#result', (e) => e.dataset.n || 0));
    await fill();
    await page.click(button);
    await until('the answer to ' + button, async () => Number(await page.$eval('#result', (e) => e.dataset.n || 0)) > n, 20000);
    const r = await page.$eval('#result', (e) => ({ cls: e.className, text: e.textContent }));
    seen.results.push(r);
    return r;
  };
  // 2. With --start: the flight waits for the operator (vnav fly --operator-start), so a short
  //    flight cannot end before the page watches it. Then abort it in the air and watch it come down.
  if (args.includes('--start')) {
    const start = await submit(async () => {}, '#btn-start');
    seen.start = start;
    if (start.cls !== 'ok') throw new Error(`start refused: ${start.text}`);
  }
  seen.airborne_ms = await until('the vehicle armed and above 1 m', async () =>
    (await text('#vehicle-armed')) === 'ARMED' && Number(await text('#vehicle-alt')) > 1.0);
  seen.altitude_at_abort = Number(await text('#vehicle-alt'));
  const abort = await submit(async () => {}, '#btn-abort');
  seen.abort = abort;
  if (abort.cls !== 'ok') throw new Error(`abort refused: ${abort.text}`);
  seen.landed_ms = await until('the vehicle landed and disarmed', async () =>
    (await text('#vehicle-armed')) === 'disarmed' && (await text('#vehicle-landed')) === 'landed', 180000);
  // 3. Bad operator input: refused, with the reason in the page.
  const badMap = opt('--bad-map');
  if (badMap) {
    await submit(async () => {
      await page.fill('#map-yaml', badMap); await page.fill('#goal-n', '1'); await page.fill('#goal-e', '1');
    }, '#load-map');
  }
  const outside = opt('--outside-map');
  if (outside) {
    await submit(async () => {
      await page.fill('#map-yaml', outside); await page.fill('#goal-n', '1000'); await page.fill('#goal-e', '0');
    }, '#load-map');
  }
  await submit(async () => { await page.fill('#mission-text', 'waypoints = [[0, 0'); }, '#load-mission');

  const shot = opt('--screenshot');
  if (shot) await page.screenshot({ path: shot, fullPage: true });
  seen.frames_down_end = await num('n-frames-down');
} catch (e) {
  failed = String(e && e.message || e);
} finally {
  await context.close().catch(() => {});
  rmSync(profile, { recursive: true, force: true });
}
console.log(JSON.stringify(seen));
if (failed) { console.error('dashboard test: ' + failed); process.exit(1); }

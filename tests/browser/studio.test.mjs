// Headless Chromium tests of the studio page. Needs: web/pkg/ (wasm-bindgen output) and a web
// model directory web/models/$STUDIO_MODEL (default test-tiny, e.g. `motionlab export-web
// --random mft-tiny -o web/models/test-tiny`). Serves the repository root with python3's
// http.server. Screenshots go to $STUDIO_SCREENSHOTS (default tests/browser/screenshots).
import { chromium } from 'playwright-core';
import { spawn } from 'node:child_process';
import { mkdirSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const root = path.resolve(here, '../..');
const model = process.env.STUDIO_MODEL || 'test-tiny';
const shots = process.env.STUDIO_SCREENSHOTS || path.join(here, 'screenshots');
const port = Number(process.env.STUDIO_PORT || 8799);
mkdirSync(shots, { recursive: true });

let failures = 0;
function check(cond, what) {
  if (cond) console.log(`ok   ${what}`);
  else { console.log(`FAIL ${what}`); failures += 1; }
}

const server = spawn('python3', ['-m', 'http.server', String(port), '--bind', '127.0.0.1'], { cwd: root, stdio: 'ignore' });
await new Promise((r) => setTimeout(r, 800));
const base = `http://127.0.0.1:${port}/index.html?model=${model}`;
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || '/usr/bin/chromium', headless: true,
  args: ['--enable-unsafe-webgpu', '--no-first-run', '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});

async function openPage(url) {
  const page = await browser.newPage({ viewport: { width: 1300, height: 800 } });
  const errors = [];
  let bytes = 0;
  page.on('console', (m) => { if (m.type() === 'error') errors.push(m.text()); });
  page.on('pageerror', (e) => errors.push(String(e)));
  page.on('response', (r) => { const n = Number(r.headers()['content-length'] || 0); bytes += n; });
  const t0 = Date.now();
  await page.goto(url);
  return { page, errors, bytes: () => bytes, t0 };
}

async function generate(page, task, text, steps, seconds) {
  const before = await page.evaluate(() => window.__studio.generations);
  await page.selectOption('#task', task);
  await page.fill('#text', text);
  await page.fill('#steps', String(steps));
  await page.$eval('#length', (el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }, String(seconds));
  await page.click('#generate');
  await page.waitForFunction((n) => window.__studio.generations > n || document.getElementById('message').hidden === false, before, { timeout: 120000 });
  return page.evaluate(() => ({ ...window.__studio, message: document.getElementById('message').hidden ? '' : document.getElementById('message').textContent }));
}

// Counts pixels of the figure's colour (red) on the viewport canvas.
const figurePixels = (page) => page.$eval('#viewport', (c) => {
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) if (d[i] > 150 && d[i + 1] < 80 && d[i + 2] < 80 && d[i + 3] > 200) n++;
  return n;
});

try {
  // 1. Load, generate from text, see a figure.
  const { page, errors, bytes, t0 } = await openPage(base);
  await page.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
  const loadMs = Date.now() - t0;
  check(await page.evaluate(() => window.__studio.ready), 'page loads the model');
  await page.screenshot({ path: path.join(shots, '1-loaded.png') });
  const s1 = await generate(page, 'text', 'a person walks forward', 4, 4);
  const firstMotionMs = Date.now() - t0;
  check(s1.generations === 1 && !s1.message, `text generation completes (${s1.message || 'no error'})`);
  check(s1.frames === 80, `80 frames for 4 s (got ${s1.frames})`);
  await page.waitForTimeout(300);
  const px = await figurePixels(page);
  check(px > 50, `viewport shows the figure (${px} figure pixels)`);
  const counter = await page.textContent('#framecounter');
  check(/^\d+ \/ 80$/.test(counter), `frame counter reads "${counter}"`);
  const travel = await page.evaluate(() => {
    const m = window.__studioApi.current(); const n = m.length / 66;
    return Math.hypot(m[(n - 1) * 66] - m[0], m[(n - 1) * 66 + 2] - m[2]);
  });
  console.log(`info pelvis travel over the clip: ${travel.toFixed(3)} m (model: ${JSON.stringify((await page.evaluate(() => window.__studio.model)).origin)})`);
  console.log(`info first visit: ${bytes()} bytes; page open to model ready ${loadMs} ms; page open to first motion ${firstMotionMs} ms (in-page clock ${s1.firstMotionMs.toFixed(0)} ms) (generation ${s1.lastGenMs.toFixed(0)} ms)`);
  await page.screenshot({ path: path.join(shots, '2-text-generation.png') });

  // 2. Space toggles playback; the counter moves while playing.
  await page.keyboard.press('Space');
  const paused = await page.evaluate(() => window.__studio.playing);
  await page.keyboard.press('Space');
  check(paused === false && (await page.evaluate(() => window.__studio.playing)) === true, 'space pauses and resumes');

  // 3. Edit, regenerate a range, in-between.
  const s2 = await generate(page, 'text-edit', 'raise the left hand higher', 3, 4);
  check(s2.generations === 2 && !s2.message, `text edit completes (${s2.message || 'no error'})`);
  await page.screenshot({ path: path.join(shots, '3-text-edit.png') });
  await page.fill('#range', '10-30');
  const s3 = await generate(page, 'masked', '', 3, 4);
  check(s3.generations === 3 && !s3.message, `range regeneration completes (${s3.message || 'no error'})`);
  const s4 = await generate(page, 'unconditional', '', 3, 3);
  check(s4.generations === 4 && s4.frames === 60, `surprise me completes with 60 frames (got ${s4.frames})`);
  await page.click('#undo');
  check((await page.evaluate(() => window.__studio.frames)) === s3.frames, 'undo returns to the previous motion');

  // 4. BVH export, then import of that BVH through the page.
  const bvh = await page.evaluate(() => window.__studioApi.exportBvh());
  check(bvh.startsWith('HIERARCHY'), 'BVH export');
  await page.setInputFiles('#bvhfile', { name: 'roundtrip.bvh', mimeType: 'text/plain', buffer: Buffer.from(bvh) });
  await page.waitForFunction(() => document.querySelectorAll('#history li').length === 5, null, { timeout: 30000 });
  check(true, 'exported BVH imports again');
  await page.screenshot({ path: path.join(shots, '4-bvh-import.png') });

  // 5. Share link round trip in a fresh page.
  await page.click('#share');
  const link = await page.inputValue('#sharelink');
  const original = await page.evaluate(() => Array.from(window.__studioApi.current()));
  console.log(`info share link length: ${link.length} characters for ${original.length / 66} frames`);
  const p2 = await openPage(link);
  await p2.page.waitForFunction(() => window.__studio.fromLink || window.__studio.linkError, null, { timeout: 60000 });
  const restored = await p2.page.evaluate(() => Array.from(window.__studioApi.current() || []));
  let worst = restored.length === original.length ? 0 : Infinity;
  for (let i = 0; i < original.length && worst < Infinity; i += 3) {
    worst = Math.max(worst, Math.hypot(original[i] - restored[i], original[i + 1] - restored[i + 1], original[i + 2] - restored[i + 2]));
  }
  check(worst <= 0.001, `shared link restores the motion (worst joint error ${(worst * 1000).toFixed(3)} mm)`);
  await p2.page.screenshot({ path: path.join(shots, '5-shared-link.png') });
  check(p2.errors.length === 0, `no console errors on the shared page (${p2.errors.join(' | ')})`);

  // 6. Damaged and future-version links show a message; the page still works.
  for (const [frag, want] of [['m1.@@@@not-base64', 'damaged'], ['m9.AAAA', 'newer version'], [`m1.${'A'.repeat(70000)}`, 'too long']]) {
    const p3 = await openPage(`${base}#${frag}`);
    await p3.page.waitForFunction(() => window.__studio.linkError, null, { timeout: 60000 });
    const msg = await p3.page.textContent('#message');
    check(msg.includes(want), `link ${frag.slice(0, 12)}… shows "${want}" (${msg.slice(0, 90)})`);
    await p3.page.waitForFunction(() => window.__studio.ready, null, { timeout: 120000 });
    if (want === 'damaged') await p3.page.screenshot({ path: path.join(shots, '6-broken-link.png') });
    await p3.page.close();
  }
  check(errors.length === 0, `no console errors on the main page (${errors.join(' | ')})`);
} catch (e) {
  console.log(`FAIL ${e.stack || e}`);
  failures += 1;
} finally {
  await browser.close();
  server.kill();
}
console.log(failures ? `${failures} check(s) failed` : 'all browser checks passed');
process.exit(failures ? 1 : 0);

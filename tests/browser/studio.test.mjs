// Headless Chromium tests of the studio page. Needs: web/pkg/ (wasm-bindgen output) and a web
// model directory web/models/$STUDIO_MODEL (default test-tiny, e.g. `motionlab export-web
// --random mft-tiny -o web/models/test-tiny`), and the shared data ($MOTIONLAB_SHARED, default
// ../shared beside the repository) for a real BVH. Serves the repository root with python3's
// http.server. Screenshots go to $STUDIO_SCREENSHOTS (default tests/browser/screenshots). The
// exported GLB is checked by the Khronos validator where it is installed ($GLTF_VALIDATOR_DIR,
// see gltf-validate.mjs) and shown by three.js (gltf-view.html; its screenshot goes to
// $GLTF_THREE_SCREENSHOT, default 4b-glb-three.png among the others).
import { chromium } from 'playwright-core';
import { spawn, execFileSync } from 'node:child_process';
import { existsSync, mkdirSync, readFileSync } from 'node:fs';
import { inflateSync } from 'node:zlib';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { loadValidator, validateGlb, summary } from './gltf-validate.mjs';

const here = path.dirname(fileURLToPath(import.meta.url));
const root = path.resolve(here, '../..');
const model = process.env.STUDIO_MODEL || 'test-tiny';
const shots = process.env.STUDIO_SCREENSHOTS || path.join(here, 'screenshots');
const port = Number(process.env.STUDIO_PORT || 8799);
const shared = process.env.MOTIONLAB_SHARED || path.resolve(root, '../shared');
// The style steps use the shipped default model (it has a style encoder; test-tiny has none).
const styleModel = process.env.STUDIO_STYLE_MODEL || 'default';
mkdirSync(shots, { recursive: true });
if (styleModel === 'default' && !existsSync(path.join(root, 'web/models/default/minilm/model.quant.safetensors'))) {
  // The repository ships the default model without its text-encoder files: complete it.
  execFileSync(path.join(root, 'target/release/motionlab'), ['studio', '--no-serve', '--no-build', '--model', 'default'], { cwd: root, stdio: 'inherit' });
}

let failures = 0;
function check(cond, what) {
  if (cond) console.log(`ok   ${what}`);
  else { console.log(`FAIL ${what}`); failures += 1; }
}

const server = spawn('python3', ['-m', 'http.server', String(port), '--bind', '127.0.0.1'], { cwd: root, stdio: 'ignore' });
await new Promise((r) => setTimeout(r, 800));
// ?first=none: no motion of its own on opening, so that every generation counted is the test's.
const base = `http://127.0.0.1:${port}/index.html?model=${model}&first=none`;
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
  page.on('crash', () => { errors.push('the page crashed'); console.log(`info page crashed: ${url}`); });
  page.on('response', (r) => { const n = Number(r.headers()['content-length'] || 0); bytes += n; });
  const t0 = Date.now();
  await page.goto(url);
  return { page, errors, bytes: () => bytes, t0 };
}

async function generate(page, task, text, steps, seconds) {
  const before = await page.evaluate(() => window.__studio.generations);
  await page.selectOption('#task', task);
  if (await page.isVisible('#text')) await page.fill('#text', text);   // the panel shows it only for tasks with text
  await page.fill('#steps', String(steps));
  await page.$eval('#length', (el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }, String(seconds));
  await page.click('#generate');
  await page.waitForFunction((n) => window.__studio.generations > n || document.getElementById('message').hidden === false, before, { timeout: 120000 });
  return page.evaluate(() => ({ ...window.__studio, message: document.getElementById('message').hidden ? '' : document.getElementById('message').textContent }));
}

// PNG (8-bit RGB or RGBA, as Chromium writes screenshots) → RGBA pixels.
function decodePng(buf) {
  let off = 8, w = 0, h = 0, depth = 0, type = 0;
  const idat = [];
  while (off < buf.length) {
    const len = buf.readUInt32BE(off), kind = buf.toString('ascii', off + 4, off + 8), data = buf.subarray(off + 8, off + 8 + len);
    if (kind === 'IHDR') { w = data.readUInt32BE(0); h = data.readUInt32BE(4); depth = data[8]; type = data[9]; if (data[12] !== 0) throw new Error('interlaced PNG'); }
    else if (kind === 'IDAT') idat.push(data);
    else if (kind === 'IEND') break;
    off += 12 + len;
  }
  if (depth !== 8 || (type !== 6 && type !== 2)) throw new Error(`PNG depth ${depth} colour type ${type} not handled`);
  const bpp = type === 6 ? 4 : 3, stride = w * bpp, raw = inflateSync(Buffer.concat(idat));
  const out = Buffer.alloc(w * h * 4);
  let prev = Buffer.alloc(stride);
  for (let y = 0; y < h; y++) {
    const filter = raw[y * (stride + 1)], line = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1)), cur = Buffer.alloc(stride);
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? cur[x - bpp] : 0, b = prev[x], c = x >= bpp ? prev[x - bpp] : 0;
      let v = line[x];
      if (filter === 1) v += a; else if (filter === 2) v += b; else if (filter === 3) v += (a + b) >> 1;
      else if (filter === 4) { const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c); v += pa <= pb && pa <= pc ? a : (pb <= pc ? b : c); }
      cur[x] = v & 255;
    }
    for (let x = 0; x < w; x++) for (let k = 0; k < 4; k++) out[(y * w + x) * 4 + k] = k < bpp ? cur[x * bpp + k] : 255;
    prev = cur;
  }
  return { w, h, data: out };
}

// Pixel statistics of the viewport as the screen shows it (a screenshot of the element works for
// WebGPU, WebGL2 and 2D canvases alike): figure-red pixels, luminance spread, distinct colours.
async function viewportStats(page, file) {
  const png = await page.locator('#viewport').screenshot(file ? { path: path.join(shots, file) } : {});
  const { w, h, data } = decodePng(png);
  let red = 0, sum = 0, sum2 = 0;
  const colours = new Set();
  for (let i = 0; i < w * h * 4; i += 4) {
    const r = data[i], g = data[i + 1], b = data[i + 2];
    if (r > 90 && r > 1.6 * g && r > 1.6 * b) red++;
    const l = 0.3 * r + 0.59 * g + 0.11 * b;
    sum += l; sum2 += l * l;
    colours.add((r >> 3) << 10 | (g >> 3) << 5 | (b >> 3));
  }
  const n = w * h, mean = sum / n;
  return { w, h, red, std: Math.sqrt(Math.max(0, sum2 / n - mean * mean)), colours: colours.size };
}

// Drops a file on the viewport the way a browser does (a drop event with a DataTransfer).
async function dropFile(page, name, text) {
  await page.evaluate(([n, t]) => {
    const dt = new DataTransfer();
    dt.items.add(new File([t], n, { type: 'text/plain' }));
    document.getElementById('viewport').dispatchEvent(new DragEvent('drop', { dataTransfer: dt, bubbles: true, cancelable: true }));
  }, [name, text]);
}

const badgeViewport = (page) => page.$eval('#badge', (b) => ({ text: b.textContent, kind: b.dataset.viewport }));

// A chain of three joints: a BVH the importer must refuse as not a humanoid.
const CHAIN_BVH = ['HIERARCHY', 'ROOT Base', '{', '  OFFSET 0 0 0', '  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation',
  '  JOINT Link1', '  {', '    OFFSET 0 10 0', '    CHANNELS 3 Zrotation Xrotation Yrotation', '    JOINT Link2', '    {', '      OFFSET 0 10 0',
  '      CHANNELS 3 Zrotation Xrotation Yrotation', '      End Site', '      {', '        OFFSET 0 10 0', '      }', '    }', '  }', '}',
  'MOTION', 'Frames: 2', 'Frame Time: 0.033333', '0 0 0 0 0 0 0 0 0 0 0 0', '0 0 0 0 10 0 0 0 0 0 0 0', ''].join('\n');

try {
  // 1. Load, generate from text, see a figure.
  const { page, errors, bytes, t0 } = await openPage(base);
  await page.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
  const loadMs = Date.now() - t0;
  check(await page.evaluate(() => window.__studio.ready), 'page loads the model');
  const b1 = await badgeViewport(page);
  check(['WebGPU', 'WebGL2'].includes(b1.kind) && b1.text.includes(`viewport: ${b1.kind}`), `3D viewport initialises; badge "${b1.text}"`);
  const why = await page.evaluate(() => window.__studio.viewportWhy);
  if (why) console.log(`info backends refused before ${b1.kind}: ${why}`);
  const empty = await viewportStats(page);
  check(empty.red === 0 && empty.std > 1, `empty viewport: floor and grid, no figure (std ${empty.std.toFixed(1)}, ${empty.red} red pixels)`);
  await page.screenshot({ path: path.join(shots, '1-loaded.png') });
  check(await page.isHidden('#textknows'), 'a model nobody measured says nothing of what it follows');
  const s1 = await generate(page, 'text', 'a person walks forward', 4, 4);
  const firstMotionMs = Date.now() - t0;
  check(s1.generations === 1 && !s1.message, `text generation completes (${s1.message || 'no error'})`);
  check(s1.frames === 80, `80 frames for 4 s (got ${s1.frames})`);
  await page.waitForTimeout(300);
  const st = await viewportStats(page, '2-viewport-after-generation.png');
  check(st.red > 200 && st.std > 5 && st.colours > 50, `viewport shows the figure after a generation (${st.red} figure pixels of ${st.w}×${st.h}, luminance std ${st.std.toFixed(1)}, ${st.colours} colours)`);
  check((await page.evaluate(() => window.__studio.rendered)) > 0, 'the 3D viewport rendered frames');
  const counter = await page.textContent('#framecounter');
  check(/^\d+ \/ 80$/.test(counter), `frame counter reads "${counter}"`);
  const travel = await page.evaluate(() => {
    const m = window.__studioApi.current(); const n = m.length / 66;
    return Math.hypot(m[(n - 1) * 66] - m[0], m[(n - 1) * 66 + 2] - m[2]);
  });
  console.log(`info pelvis travel over the clip: ${travel.toFixed(3)} m (model: ${JSON.stringify((await page.evaluate(() => window.__studio.model)).origin)})`);
  console.log(`info first visit: ${bytes()} bytes; page open to model ready ${loadMs} ms; page open to first motion ${firstMotionMs} ms (in-page clock ${s1.firstMotionMs.toFixed(0)} ms) (generation ${s1.lastGenMs.toFixed(0)} ms)`);
  await page.screenshot({ path: path.join(shots, '2-text-generation.png') });
  const lastTime = await page.textContent('#lasttime');
  check(/^last generation: \d+\.\d\d s, \d+ steps on the (CPU|GPU)$/.test(lastTime), `the panel shows the last generation's time and steps ("${lastTime}")`);

  // 2. Space toggles playback; the counter moves while playing.
  await page.keyboard.press('Space');
  const paused = await page.evaluate(() => window.__studio.playing);
  await page.keyboard.press('Space');
  check(paused === false && (await page.evaluate(() => window.__studio.playing)) === true, 'space pauses and resumes');

  // 3. Edit, regenerate a range, in-between.
  const s2 = await generate(page, 'text-edit', 'raise the left hand higher', 3, 4);
  check(s2.generations === 2 && !s2.message, `text edit completes (${s2.message || 'no error'})`);
  await page.screenshot({ path: path.join(shots, '3-text-edit.png') });
  await page.selectOption('#task', 'masked');
  await page.fill('#range', '10-30');
  const s3 = await generate(page, 'masked', '', 3, 4);
  check(s3.generations === 3 && !s3.message, `range regeneration completes (${s3.message || 'no error'})`);
  const s4 = await generate(page, 'unconditional', '', 3, 3);
  check(s4.generations === 4 && s4.frames === 60, `surprise me completes with 60 frames (got ${s4.frames})`);
  await page.click('#undo');
  check((await page.evaluate(() => window.__studio.frames)) === s3.frames, 'undo returns to the previous motion');

  // 3b. Trajectory editing: "Edit the path" pre-fills the sketch with the current motion's
  // pelvis path; bend it (as a Shift+drag near it does) and edit; the result meets the new path.
  const noStyle = await page.evaluate(() => ({ why: window.__studio.styleWhy, disabled: document.querySelector('#task option[value="style-transfer"]').disabled,
    hidden: document.getElementById('stylerow').hidden }));
  check(noStyle.disabled && noStyle.hidden && noStyle.why.includes('no style encoder'), `a model without a style encoder disables the style tasks ("${noStyle.why.slice(0, 80)}…")`);
  await page.selectOption('#task', 'trajectory-edit');      // the path tasks show "Edit the path"
  await page.click('#editpath');
  const pre = await page.evaluate(() => ({ path: window.__studioApi.path(), m: Array.from(window.__studioApi.current()), task: document.getElementById('task').value }));
  const nCur = pre.m.length / 66;
  const preOk = pre.path.length === nCur - 1 && pre.path.every((q, f) => Math.hypot(q[0] - pre.m[f * 66], q[1] - pre.m[f * 66 + 2]) < 1e-6);
  check(preOk && pre.task === 'trajectory-edit', `"Edit the path" pre-fills the sketch with the pelvis path (${pre.path.length} points for ${nCur} frames, task ${pre.task})`);
  await page.evaluate(() => window.__studioApi.bendPath(60, 0.6, -0.3));
  const bent = await page.evaluate(() => window.__studioApi.path());
  const moved = Math.hypot(bent[60][0] - pre.path[60][0], bent[60][1] - pre.path[60][1]);
  check(Math.abs(moved - Math.hypot(0.6, 0.3)) < 1e-6 && Math.hypot(bent[0][0] - pre.path[0][0], bent[0][1] - pre.path[0][1]) < 0.05, `bending moves the grabbed point ${moved.toFixed(3)} m and barely the start`);
  const s3b = await generate(page, 'trajectory-edit', '', 3, 4);
  const te = await page.evaluate(() => ({ m: Array.from(window.__studioApi.current()), r: window.__studioApi.recipe() }));
  let teWorst = 0;
  for (const [f, x, z] of te.r.path) teWorst = Math.max(teWorst, Math.hypot(te.m[f * 66] - x, te.m[f * 66 + 2] - z));
  check(s3b.generations === 5 && !s3b.message && te.m.length / 66 === nCur - 1, `trajectory edit completes with the current motion's length (${s3b.message || `${te.m.length / 66} frames`})`);
  check(te.r.path.length > 10 && teWorst < 0.002, `the trajectory edit meets the edited path (worst pelvis error ${(teWorst * 1000).toFixed(2)} mm over ${te.r.path.length} points)`);
  await page.waitForTimeout(300);
  await page.screenshot({ path: path.join(shots, '3b-trajectory-edit.png') });

  // 4. BVH export, then import of that BVH through the page.
  const bvh = await page.evaluate(() => window.__studioApi.exportBvh());
  check(bvh.startsWith('HIERARCHY'), 'BVH export');
  await page.setInputFiles('#bvhfile', { name: 'roundtrip.bvh', mimeType: 'text/plain', buffer: Buffer.from(bvh) });
  await page.waitForFunction(() => document.querySelectorAll('#history li').length === 6, null, { timeout: 30000 });
  check(true, 'exported BVH imports again');
  await page.screenshot({ path: path.join(shots, '4-bvh-import.png') });

  // 4b. GLB export: the button's download passes the glTF validator, and three.js's GLTFLoader
  // plays it: 22 joints in our order, the motion's duration at the chosen rate, the pelvis where
  // the motion starts.
  await page.selectOption('#glbfps', '30');
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click('#exportglb')]);
  const glb = readFileSync(await dl.path());
  const cur = await page.evaluate(() => Array.from(window.__studioApi.current()));
  const nFrames = cur.length / 66;
  check(dl.suggestedFilename() === 'motion.glb' && glb.subarray(0, 4).toString('latin1') === 'glTF', `Export GLB downloads ${dl.suggestedFilename()} (${glb.length} bytes)`);
  const { validator, from } = loadValidator();
  if (validator) {
    const r = await validateGlb(validator, glb, 'motion.glb');
    check(r.errors === 0, `the Khronos glTF validator ${r.version} on the GLB: ${summary(r)}`);
    for (const m of r.issues) console.log(`info   ${m.severity} ${m.code} ${m.pointer}: ${m.message}`);
  } else check(false, `the Khronos glTF validator runs on the GLB (a devDependency: npm ci in tests/browser): ${from}`);
  const viewer = await openPage(`http://127.0.0.1:${port}/tests/browser/gltf-view.html`);
  await viewer.page.waitForFunction(() => window.viewerReady === true, null, { timeout: 30000 });
  const b64 = glb.toString('base64');
  const g0 = await viewer.page.evaluate(([b, t]) => window.showGlb(b, t), [b64, 0]);
  const wantDuration = Math.floor(((nFrames - 1) * 30) / 20) / 30;
  const pelvisOff = Math.hypot(g0.positions[0][0] - cur[0], g0.positions[0][1] - cur[1], g0.positions[0][2] - cur[2]);
  check(Math.abs(g0.duration - wantDuration) < 1e-4 && g0.joints === 22 && g0.names[0] === 'pelvis' && g0.names[21] === 'right_wrist' && pelvisOff < 1e-4,
    `three.js GLTFLoader plays the GLB: animation "${g0.clip}" of ${g0.duration.toFixed(4)} s (${nFrames} frames at 20 fps resampled to 30: ${wantDuration.toFixed(4)} s), ${g0.joints} joints, ${g0.tracks} tracks, ${g0.vertices} vertices, pelvis at t=0 ${(pelvisOff * 1000).toFixed(3)} mm from the motion's`);
  const gMid = await viewer.page.evaluate(([b, t]) => window.showGlb(b, t), [b64, g0.duration / 2]);
  const threeShot = process.env.GLTF_THREE_SCREENSHOT || path.join(shots, '4b-glb-three.png');
  await viewer.page.locator('#view').screenshot({ path: threeShot });
  check(gMid.figurePixels > 3000 && viewer.errors.length === 0, `three.js draws the GLB's mannequin mid-clip (${gMid.figurePixels} figure pixels; ${threeShot})${viewer.errors.length ? `; errors: ${viewer.errors.join(' | ')}` : ''}`);
  await viewer.page.close();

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
  // 7. A real BVH from the shared data, dropped on the viewport: the mapping report appears.
  const walk = readFileSync(path.join(shared, 'data/bandai-namco/dataset-1/data/dataset-1_walk_active_001.bvh'), 'utf8');
  await dropFile(page, 'dataset-1_walk_active_001.bvh', walk);
  await page.waitForFunction(() => document.querySelectorAll('#history li').length === 7 || window.__studio.importError, null, { timeout: 30000 });
  const report = await page.textContent('#report');
  const visible = await page.evaluate(() => !document.getElementById('reportbox').hidden);
  check(visible && /^pelvis\s+Hips\s+name(\s|$)/m.test(report), `dropped BVH shows the mapping report with Hips → pelvis (${report.split('\n').find((l) => l.startsWith('pelvis')) || 'no pelvis row'})`);
  check(/^unit: /m.test(report) && /^up axis: /m.test(report) && /^frame time: /m.test(report) && /^frames: \d+/m.test(report) && /^duration: /m.test(report) && /^warnings?: /m.test(report),
    'report names unit, up axis, frame time, frames, duration and warnings');
  const rep = await page.evaluate(() => window.__studio.report);
  check(rep && rep.mapping.joints.length === 22 && rep.mapping.joints[0].joint === 'pelvis' && rep.mapping.joints[0].source === 'Hips', 'structured report: 22 rows, pelvis from Hips');
  await page.waitForTimeout(200);
  const st2 = await viewportStats(page);
  check(st2.red > 200, `the dropped walk is drawn (${st2.red} figure pixels)`);
  await page.screenshot({ path: path.join(shots, '7-bvh-drop-report.png'), fullPage: true });
  // 7a'. Keyboard: End jumps to the last frame, ArrowLeft steps back one, Home to the first.
  await page.evaluate(() => document.activeElement && document.activeElement.blur()); await page.keyboard.press('End');
  const fEnd = await page.evaluate(() => window.__studio.frame);
  await page.keyboard.press('ArrowLeft');
  const fBack = await page.evaluate(() => window.__studio.frame);
  await page.keyboard.press('Home');
  const fHome = await page.evaluate(() => window.__studio.frame);
  const nKey = await page.evaluate(() => window.__studio.frames);
  check(fEnd === nKey - 1 && fBack === nKey - 2 && fHome === 0, `keys End/ArrowLeft/Home go to frames ${fEnd}/${fBack}/${fHome} of ${nKey}`);
  // 7a. "Export on the imported rig": the current motion written on the dropped file's skeleton.
  check(await page.evaluate(() => !document.getElementById('exportrig').disabled), 'export on the imported rig is enabled after the drop');
  const onRig = await page.evaluate(() => window.__studioApi.exportOnRig());
  const rigNames = (t) => [...t.matchAll(/^\s*(?:ROOT|JOINT)\s+(\S+)/gm)].map((m) => m[1]).join(',');
  check(rigNames(onRig.text) === rigNames(walk) && onRig.report.driven.length === 21,
    `motion written on the imported rig: its ${rigNames(walk).split(',').length} joints, ${onRig.report.driven.length} driven, ${onRig.report.frames} frames at ${onRig.report.fps} fps`);
  await page.click('#exportrig');
  await page.waitForFunction(() => document.getElementById('genstatus').textContent.startsWith('written on'), null, { timeout: 10000 });
  await page.screenshot({ path: path.join(shots, '7c-export-on-rig.png'), fullPage: true });

  // 7b. A non-humanoid BVH shows the importer's error; nothing is added to the history.
  await dropFile(page, 'chain.bvh', CHAIN_BVH);
  await page.waitForFunction(() => window.__studio.importError, null, { timeout: 30000 });
  const err = await page.textContent('#report');
  const isErr = await page.evaluate(() => document.getElementById('reportbox').classList.contains('error'));
  check(isErr && err.includes('not a humanoid') && err.includes('chain.bvh'), `non-humanoid BVH shows the error (${err.slice(0, 120)}…)`);
  check((await page.$$('#history li')).length === 7, 'the refused file is not added to the history');
  await page.screenshot({ path: path.join(shots, '7b-non-humanoid.png'), fullPage: true });
  // A file name is shown as text, never as HTML.
  await dropFile(page, '<img src=x onerror=window.__xss=1>.bvh', CHAIN_BVH);
  await page.waitForFunction(() => window.__studio.importError && window.__studio.importError.includes('<img'), null, { timeout: 30000 });
  check((await page.$$('#reportbox img, #message img')).length === 0 && !(await page.evaluate(() => window.__xss)), 'a file name with markup stays text');

  // Foot lock is on by default; turned off, the recipe (and so a link) says so.
  const on0 = await page.evaluate(() => document.getElementById('footlock').checked);
  const sfl0 = await generate(page, 'text', 'a person walks forward', 4, 4);
  const fl0 = { on: on0, r: await page.evaluate(() => window.__studioApi.recipe()) };
  await page.uncheck('#footlock');
  const sfl = await generate(page, 'text', 'a person walks forward', 4, 4);
  const fl1 = await page.evaluate(() => window.__studioApi.recipe());
  await page.check('#footlock');
  check(fl0.on && fl0.r && fl0.r.no_foot_lock === undefined && !sfl0.message && !sfl.message && fl1 && fl1.no_foot_lock === true,
    `foot lock: on by default, and a generation with it off records no_foot_lock (${sfl.message || 'no error'})`);
  // History survives a reload (kept in the browser's storage); "Clear history" empties it.
  const nBefore = (await page.$$('#history li')).length;
  const curBefore = await page.evaluate(() => Array.from(window.__studioApi.current().slice(0, 66)));
  await page.goto(base);   // the page without the share link its URL now carries (a link would add its motion)
  await page.waitForFunction(() => window.__studio.ready, null, { timeout: 120000 });
  const nAfter = (await page.$$('#history li')).length;
  const curAfter = await page.evaluate(() => (window.__studioApi.current() ? Array.from(window.__studioApi.current().slice(0, 66)) : null));
  const note = await page.textContent('#storenote');
  check(nAfter === nBefore && JSON.stringify(curAfter) === JSON.stringify(curBefore), `history survives a reload (${nBefore} -> ${nAfter} entries, the current motion restored; "${note}")`);
  await page.screenshot({ path: path.join(shots, '7d-history-after-reload.png'), fullPage: true });
  await page.click('#clearhistory');
  const cleared = await page.evaluate(() => document.querySelectorAll('#history li').length === 0 && localStorage.getItem('motionlab.history.v1') === null);
  check(cleared, 'Clear history empties the list and the stored copy');
  // A damaged stored history is cleared with a message, and the page still works.
  await page.evaluate(() => localStorage.setItem('motionlab.history.v1', '{"items":[{"motion":"@@","recipe":{},"label":"x"}]}'));
  await page.goto(base);
  await page.waitForFunction(() => window.__studio.ready, null, { timeout: 120000 });
  const dmg = await page.textContent('#message');
  check(dmg.includes('could not be read') && (await page.$$('#history li')).length === 0, `a damaged stored history is cleared with a message ("${dmg.slice(0, 80)}")`);
  check(errors.length === 0, `no console errors on the main page (${errors.join(' | ')})`);

  await p2.page.close();
  await page.close();

  // 8. The WebGL2 path and the 2D fallback (asked for with ?viewport=), each drawing a dropped BVH.
  for (const [mode, want] of [['webgl2', 'WebGL2'], ['2d', '2D']]) {
    const p4 = await openPage(`${base}&viewport=${mode}`);
    await p4.page.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    const b = await badgeViewport(p4.page);
    check(b.kind === want && b.text.includes(`viewport: ${want}`), `?viewport=${mode}: badge "${b.text}"`);
    if (want === '2D') check(!(await p4.page.evaluate(() => document.getElementById('viewnote').hidden)), '2D fallback says why the 3D viewport is not used');
    await dropFile(p4.page, 'walk.bvh', walk);
    await p4.page.waitForFunction(() => window.__studio.frames > 0 || window.__studio.importError, null, { timeout: 30000 });
    await p4.page.waitForTimeout(300);
    const s5 = await viewportStats(p4.page, `8-viewport-${mode}.png`);
    check(s5.red > 100 && s5.std > 5, `${want} viewport draws the figure (${s5.red} figure pixels, std ${s5.std.toFixed(1)})`);
    check(p4.errors.length === 0, `no console errors with ?viewport=${mode} (${p4.errors.join(' | ')})`);
    await p4.page.close();
  }

  // 8b. Style transfer with the shipped model's style encoder: a style label, then the style of
  // a dropped BVH; a link keeps the label and says that a dropped clip cannot be carried.
  {
    const sp = await openPage(`http://127.0.0.1:${port}/index.html?model=${styleModel}&first=none`);
    await sp.page.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 180000 });
    const labels = await sp.page.evaluate(() => window.__studio.styleLabels);
    const opts = await sp.page.$$eval('#style option', (os) => os.map((o) => o.value));
    check(labels.length >= 10 && labels.includes('happy') && opts.includes('happy') && opts.includes('__clip__'),
      `the style picker lists the model's ${labels.length} style labels and "from a dropped BVH"`);
    const g0 = await generate(sp.page, 'text', 'a person walks forward', 2, 3);
    check(g0.generations === 1 && !g0.message, `a motion to restyle (${g0.message || `${g0.frames} frames`})`);
    await sp.page.selectOption('#task', 'style-transfer');
    check(!(await sp.page.evaluate(() => document.getElementById('stylerow').hidden)), 'the style picker shows for style transfer');
    await sp.page.selectOption('#style', 'happy');
    const g1 = await generate(sp.page, 'style-transfer', '', 3, 3);
    const r1 = await sp.page.evaluate(() => window.__studioApi.recipe());
    check(g1.generations === 2 && !g1.message && g1.frames === g0.frames - 1 && r1.style === 'happy', `style transfer (label happy) completes (${g1.message || `${g1.frames} frames`})`);
    await sp.page.waitForTimeout(300);
    await sp.page.screenshot({ path: path.join(shots, '8b-style-transfer-label.png') });
    await sp.page.click('#share');
    const slink = await sp.page.inputValue('#sharelink');
    const sp2 = await openPage(slink);
    await sp2.page.waitForFunction(() => window.__studio.ready && window.__studio.fromLink, null, { timeout: 180000 });
    const restored = await sp2.page.evaluate(() => ({ task: document.getElementById('task').value, style: document.getElementById('style').value }));
    check(restored.task === 'style-transfer' && restored.style === 'happy', `a link restores the style transfer's recipe (task ${restored.task}, style ${restored.style})`);
    await sp2.page.close();
    // The style of a dropped BVH: the file becomes the style clip, not the current motion.
    await sp.page.selectOption('#style', '__clip__');
    const tired = readFileSync(path.join(shared, 'data/bandai-namco/dataset-1/data/dataset-1_walk_tired_001.bvh'), 'utf8');
    await dropFile(sp.page, 'dataset-1_walk_tired_001.bvh', tired);
    await sp.page.waitForFunction(() => window.__studio.styleClip || window.__studio.importError, null, { timeout: 30000 });
    const clipState = await sp.page.evaluate(() => ({ clip: window.__studio.styleClip, n: document.querySelectorAll('#history li').length, note: document.getElementById('stylenote').textContent }));
    check(clipState.clip === 'dataset-1_walk_tired_001.bvh' && clipState.n === 2 && clipState.note.includes('cannot carry'), `a dropped BVH becomes the style clip (${clipState.note})`);
    const g2 = await generate(sp.page, 'style-transfer', '', 3, 3);
    const r2 = await sp.page.evaluate(() => window.__studioApi.recipe());
    check(g2.generations === 3 && !g2.message && r2.style_clip === clipState.clip, `style transfer from the dropped clip completes (${g2.message || `${g2.frames} frames`})`);
    await sp.page.click('#share');
    const smsg = await sp.page.textContent('#message');
    check(smsg.includes('cannot be in a link') && (await sp.page.inputValue('#sharelink')).includes('#m1.'), `sharing says the dropped style clip is not in the link (${smsg.slice(0, 90)})`);
    await sp.page.waitForTimeout(300);
    await sp.page.screenshot({ path: path.join(shots, '8c-style-transfer-clip.png') });
    // Style-based generation (style only), with a label, takes the length slider.
    await sp.page.selectOption('#style', 'proud');
    const g3 = await generate(sp.page, 'style', '', 2, 2.5);
    const r3 = await sp.page.evaluate(() => window.__studioApi.recipe());
    check(g3.generations === 4 && !g3.message && g3.frames === 50 && r3.style === 'proud', `style-based generation (proud) completes (${g3.message || `${g3.frames} frames`})`);
    check(sp.errors.length === 0, `no console errors on the style page (${sp.errors.join(' | ')})`);
    await sp.page.close();
  }

  // 10. Paths of other joints over a frame window, and in-betweening from a library clip.
  {
    const jp = await openPage(base);
    await jp.page.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    const offOf = (m, f, j, x, z) => Math.hypot(m[f * 66 + 3 * j] - x, m[f * 66 + 3 * j + 2] - z);
    // The shown motion is one rigid skeleton: a hinted joint meets its point, or (where the
    // limb cannot reach it) its chain from `root` is stretched straight toward it. Returns the
    // worst miss over the points that were within reach, and how many were out of reach.
    const J = (m, f, j) => m.slice(f * 66 + 3 * j, f * 66 + 3 * j + 3);
    const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
    const rigidMiss = (m, pts, chain) => {
      const reach = chain.slice(1).reduce((a, j, i) => a + dist(J(m, 0, j), J(m, 0, chain[i])), 0);
      let worst = 0, out = 0;
      for (const [f, x, z] of pts) {
        const e = offOf(m, f, chain[chain.length - 1], x, z);
        if (Math.abs(dist(J(m, f, chain[chain.length - 1]), J(m, f, chain[0])) - reach) < 1e-3 && e >= 0.002) out += 1;
        else worst = Math.max(worst, e);
      }
      return { worst, out };
    };
    // A left-hand path, sketched as a line, over frames 10..50 of a 3 s clip.
    await jp.page.selectOption('#task', 'trajectory');
    const rowShown = await jp.page.evaluate(() => !document.getElementById('pathrow').hidden);
    await jp.page.selectOption('#pathjoint', 'left_wrist');
    await jp.page.fill('#pathwindow', '10-50');
    await jp.page.evaluate(() => window.__studioApi.setPath(Array.from({ length: 30 }, (_, i) => [0.3 + 0.03 * i, 0.2 - 0.01 * i])));
    const h = await generate(jp.page, 'trajectory', '', 3, 3);
    const hr = await jp.page.evaluate(() => ({ m: Array.from(window.__studioApi.current()), r: window.__studioApi.recipe() }));
    let hWorst = 0, pelvisNear = Infinity;
    for (const [f, x, z] of hr.r.path) { hWorst = Math.max(hWorst, offOf(hr.m, f, 20, x, z)); pelvisNear = Math.min(pelvisNear, offOf(hr.m, f, 0, x, z)); }
    const inWindow = hr.r.path.every(([f]) => f >= 10 && f < 50) && hr.r.path[0][0] === 10 && hr.r.path[hr.r.path.length - 1][0] === 49;
    check(rowShown && !h.message && h.frames === 60 && hr.r.path_joint === 'left_wrist' && inWindow && JSON.stringify(hr.r.path_window) === '[10,50]',
      `a left-hand path over frames 10..50 generates (${h.message || `${h.frames} frames, ${hr.r.path.length} points on frames ${hr.r.path[0][0]}..${hr.r.path[hr.r.path.length - 1][0]}`})`);
    const hm = rigidMiss(hr.m, hr.r.path, [13, 16, 18, 20]);
    check(hm.worst < 0.002 && hm.out < hr.r.path.length && pelvisNear > 0.05,
      `the result meets the hand path where the rigid arm reaches it (worst left-wrist error ${(hm.worst * 1000).toFixed(2)} mm; ${hm.out} of ${hr.r.path.length} points beyond the arm's reach, the arm stretched toward them; raw worst ${(hWorst * 1000).toFixed(0)} mm), the pelvis stays off it (nearest ${pelvisNear.toFixed(3)} m)`);
    await jp.page.waitForTimeout(300);
    await jp.page.screenshot({ path: path.join(shots, '10a-hand-path.png') });
    // A head path with text over the whole clip.
    await jp.page.selectOption('#pathjoint', 'head');
    await jp.page.fill('#pathwindow', '');
    await jp.page.evaluate(() => window.__studioApi.setPath(Array.from({ length: 40 }, (_, i) => [0.5 * Math.sin(i / 10), 0.04 * i])));
    const hd = await generate(jp.page, 'text-trajectory', 'a person walks forward', 3, 3);
    const hdr = await jp.page.evaluate(() => ({ m: Array.from(window.__studioApi.current()), r: window.__studioApi.recipe() }));
    let hdWorst = 0;
    for (const [f, x, z] of hdr.r.path) hdWorst = Math.max(hdWorst, offOf(hdr.m, f, 15, x, z));
    const hdm = rigidMiss(hdr.m, hdr.r.path, [3, 6, 9, 12, 15]);
    check(!hd.message && hdr.r.path_joint === 'head' && !('path_window' in hdr.r) && hdr.r.path.length > 10 && hdm.worst < 0.002,
      `a head path with text completes and meets the path where the bending spine reaches it (${hd.message || `worst head error ${(hdm.worst * 1000).toFixed(2)} mm; ${hdm.out} of ${hdr.r.path.length} points beyond reach; raw worst ${(hdWorst * 1000).toFixed(0)} mm`})`);
    await jp.page.waitForTimeout(300);
    await jp.page.screenshot({ path: path.join(shots, '10b-head-path.png') });
    // A window past the clip is the engine's typed error, shown on the page.
    await jp.page.fill('#pathwindow', '10-90');
    const bad = await generate(jp.page, 'trajectory', '', 2, 3);
    check(bad.message.includes('path window') && bad.generations === hd.generations, `a window past the clip is refused ("${bad.message.slice(0, 90)}")`);
    await jp.page.fill('#pathwindow', '');

    // In-betweening: pinned poses from the first library clip instead of the current motion.
    await jp.page.selectOption('#task', 'inbetween');
    const lib = await jp.page.evaluate(() => ({ clips: window.__studio.libraryClips, shown: !document.getElementById('kfrow').hidden,
      options: Array.from(document.querySelectorAll('#kfsource option')).map((o) => o.value) }));
    check(lib.shown && lib.clips.length >= 3 && lib.clips.every((c) => lib.options.includes(c)), `the keyframe library lists ${lib.clips.length} clips (${lib.clips.join(', ')})`);
    const clipName = lib.clips[0];
    await jp.page.selectOption('#kfsource', clipName);
    await jp.page.fill('#keyframes', '0,30,55');
    const before = await jp.page.evaluate(() => Array.from(window.__studioApi.current()));
    const ib = await generate(jp.page, 'inbetween', '', 3, 3);
    const ibr = await jp.page.evaluate(async (name) => {
      const mod = await import('/web/pkg/studio.js');
      const clip = mod.import_bvh(await (await fetch(`web/library/${name}`)).text());
      return { m: Array.from(window.__studioApi.current()), r: window.__studioApi.recipe(), canon: Array.from(mod.canonical_motion(clip)) };
    }, clipName);
    let pinWorst = 0, fromCurrent = 0;
    for (const k of [0, 30, 55]) {
      for (let j = 0; j < 22; j++) {
        const a = ibr.m.slice(k * 66 + 3 * j, k * 66 + 3 * j + 3), b = ibr.canon.slice(k * 66 + 3 * j, k * 66 + 3 * j + 3);
        pinWorst = Math.max(pinWorst, Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]));
        const c = before.slice(k * 66 + 3 * j, k * 66 + 3 * j + 3);
        fromCurrent = Math.max(fromCurrent, Math.hypot(a[0] - c[0], a[1] - c[1], a[2] - c[2]));
      }
    }
    check(!ib.message && ib.frames === 60 && ibr.r.keyframe_clip === clipName, `in-betweening with library clip ${clipName} completes (${ib.message || `${ib.frames} frames`})`);
    check(pinWorst < 0.002 && fromCurrent > 0.05, `the pinned frames take the clip's poses (worst joint error ${(pinWorst * 1000).toFixed(2)} mm; ${fromCurrent.toFixed(2)} m from the previous motion's)`);
    await jp.page.waitForTimeout(300);
    await jp.page.screenshot({ path: path.join(shots, '10c-inbetween-library.png') });
    // A link carries the joint, window and clip name; opening it restores the controls.
    await jp.page.click('#share');
    const link = await jp.page.inputValue('#sharelink');
    const p4 = await openPage(link);
    await p4.page.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    const restored = await p4.page.evaluate(() => ({ task: document.getElementById('task').value, kf: document.getElementById('kfsource').value }));
    check(restored.task === 'inbetween' && restored.kf === clipName, `a link restores in-betweening from ${restored.kf}`);
    await p4.page.close();
    check(jp.errors.length === 0, `no console errors on the joint-path page (${jp.errors.join(' | ')})`);
    await jp.page.close();
  }

  // 11. A phone screen (414 × 860, touch): the viewport comes first and fits the screen; with
  //     "draw path" ticked a finger drag (real touch input through the DevTools protocol, which
  //     the page sees as pointer events) sketches the path, a slow stroke is walked slowly, and
  //     the generated motion's pelvis meets the drawn path.
  {
    const phone = await browser.newContext({ viewport: { width: 414, height: 860 }, hasTouch: true, isMobile: true });
    const pg = await phone.newPage();
    const perrs = [];
    pg.on('pageerror', (e) => perrs.push(String(e)));
    await pg.goto(base);
    await pg.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    const box = await pg.locator('#viewport').boundingBox();
    const ctl = await pg.locator('#controls').boundingBox();
    check(box.x >= 0 && box.x + box.width <= 414 + 0.5 && box.y < 160 && box.height > 150 && ctl.y >= box.y + box.height - 1,
      `on a 414 px screen the viewport comes first and fits (${box.width.toFixed(0)}×${box.height.toFixed(0)} at y ${box.y.toFixed(0)}; controls from y ${ctl.y.toFixed(0)})`);
    await pg.screenshot({ path: path.join(shots, '11a-phone-loaded.png') });
    await pg.selectOption('#task', 'trajectory');
    await pg.check('#drawpath');
    await pg.locator('#viewport').scrollIntoViewIfNeeded();
    const b = await pg.locator('#viewport').boundingBox();
    const cdp = await phone.newCDPSession(pg);
    // A stroke up the screen: its first half drawn quickly, its second half three times slower.
    const pts = [];
    for (let i = 0; i <= 24; i++) pts.push([b.x + b.width * (0.5 + 0.1 * Math.sin(i / 8)), b.y + b.height * (0.92 - 0.3 * i / 24)]);
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchStart', touchPoints: [{ x: pts[0][0], y: pts[0][1] }] });
    for (let i = 1; i < pts.length; i++) {
      await pg.waitForTimeout(i <= 12 ? 20 : 60);
      await cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: [{ x: pts[i][0], y: pts[i][1] }] });
    }
    await cdp.send('Input.dispatchTouchEvent', { type: 'touchEnd', touchPoints: [] });
    const drawn = await pg.evaluate(() => window.__studioApi.path());
    const len = drawn.reduce((a, q, i) => (i ? a + Math.hypot(q[0] - drawn[i - 1][0], q[1] - drawn[i - 1][1]) : 0), 0);
    check(drawn.length >= 20 && len > 0.5, `a finger drag draws the path (${drawn.length} points, ${len.toFixed(2)} m)`);
    const gen = await generate(pg, 'trajectory', '', 3, 4);
    const res = await pg.evaluate(() => ({ m: Array.from(window.__studioApi.current()), r: window.__studioApi.recipe() }));
    let worst = 0;
    for (const [f, x, z] of res.r.path) worst = Math.max(worst, Math.hypot(res.m[f * 66] - x, res.m[f * 66 + 2] - z));
    // As drawn: the slow second half of the stroke takes about three quarters of the clip.
    const mid = res.r.path[Math.floor(res.r.path.length / 2)][0] / res.r.frames;
    check(!gen.message && res.r.path.length > 10 && worst < 0.002 && mid > 0.12 && mid < 0.45,
      `the drawn path is walked (${gen.message || `pelvis within ${(worst * 1000).toFixed(2)} mm of ${res.r.path.length} points; the stroke's middle point at ${(100 * mid).toFixed(0)} % of the clip, as drawn`})`);
    await pg.waitForTimeout(300);
    await pg.screenshot({ path: path.join(shots, '11b-phone-drawn-path.png'), fullPage: true });
    check(perrs.length === 0, `no page errors on the phone screen (${perrs.join(' | ')})`);
    await phone.close();
  }

  // 9. Second visit: the model files come from the Cache API, not the network.
  const ctx = await browser.newContext({ viewport: { width: 1300, height: 800 } });
  const visit = async () => {
    const pg = await ctx.newPage();
    let modelBytes = 0;
    pg.on('response', (r) => { if (r.url().includes(`/web/models/${model}/`) && !r.url().endsWith('manifest.json')) modelBytes += Number(r.headers()['content-length'] || 0); });
    const t = Date.now();
    await pg.goto(base);
    await pg.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    const r = { modelBytes, ms: Date.now() - t, hits: await pg.evaluate(() => window.__studio.cacheHits), stored: await pg.evaluate(() => window.__studio.cacheStored) };
    await pg.close();
    return r;
  };
  const v1 = await visit(), v2 = await visit();
  console.log(`info first visit: ${v1.modelBytes} model bytes over the network, ${v1.stored} files cached, ready in ${v1.ms} ms; second visit: ${v2.modelBytes} bytes, ${v2.hits} cache hits, ready in ${v2.ms} ms`);
  check(v1.modelBytes > 0 && v2.modelBytes === 0 && v2.hits === v1.stored && v2.hits > 0, 'a second visit reads the model from the cache');
  await ctx.close();

  // 13. The panel follows the task: each task shows only the controls it reads (text for the text
  //     tasks, pinned frames for in-betweening, the range for regenerating part, the path tools for
  //     the path tasks), on a desktop and on a phone screen; a screenshot of each.
  for (const [w, h] of [[1280, 720], [414, 860]]) {
    const pctx = await browser.newContext({ viewport: { width: w, height: h } });
    const pg = await pctx.newPage();
    await pg.goto(base);
    await pg.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    if (w === 1280) {
      // A laptop screen: the viewport, the player and the timeline fit without scrolling.
      const vb = await pg.locator('#viewport').boundingBox(), tb = await pg.locator('#track').boundingBox();
      check(vb.width > 600 && tb.y + tb.height <= h && vb.y >= 0,
        `at 1280×720 the viewport (${vb.width.toFixed(0)}×${vb.height.toFixed(0)}) and the timeline (bottom at ${(tb.y + tb.height).toFixed(0)} px) fit the screen`);
    }
    const tasks = await pg.$$eval('#task option', (os) => os.filter((o) => !o.disabled).map((o) => o.value));
    let wrong = [];
    for (const t of tasks) {
      await pg.selectOption('#task', t);
      const v = await pg.evaluate(() => Object.fromEntries(['textrow', 'kfinput', 'rangeinput', 'drawrow', 'editpath', 'lengthrow', 'taskhint'].map((id) => [id, !document.getElementById(id).hidden && document.getElementById(id).offsetParent !== null])));
      const want = { textrow: t.includes('text'), kfinput: t === 'inbetween', rangeinput: t === 'masked', drawrow: t.includes('trajectory'), editpath: t.includes('trajectory') };
      for (const [id, on] of Object.entries(want)) if (v[id] !== on) wrong.push(`${t}: ${id} ${v[id] ? 'shown' : 'hidden'}`);
      if (!v.taskhint) wrong.push(`${t}: no line saying what the task does`);
      await pg.screenshot({ path: path.join(shots, `13-panel-${t}-${w}px.png`), fullPage: true });
    }
    check(tasks.length >= 9 && wrong.length === 0, `at ${w} px the panel shows each of ${tasks.length} tasks' own controls only (${wrong.join('; ') || 'all as expected'})`);
    if (w === 1280) {
      // The playhead pins frames and sets the range: a motion, End, ArrowLeft ×3, "Pin this frame"; P at
      // Home; then [ and ] around a stretch for the range task.
      await generate(pg, 'text', 'a person walks forward', 3, 3);
      await pg.selectOption('#task', 'inbetween');
      await pg.fill('#keyframes', '');
      await pg.locator('#viewport').click({ position: { x: 5, y: 5 } });
      await pg.keyboard.press('End');
      for (let i = 0; i < 3; i++) await pg.keyboard.press('ArrowLeft');
      const at = await pg.evaluate(() => window.__studio.frame);
      await pg.click('#pinframe');
      await pg.locator('#viewport').click({ position: { x: 5, y: 5 } });
      await pg.keyboard.press('Home');
      await pg.keyboard.press('p');
      const kf = await pg.inputValue('#keyframes');
      check(kf === `0,${at}`, `"Pin this frame" and P pin the playhead's frames (${kf}, playhead was at ${at})`);
      await pg.selectOption('#task', 'masked');
      await pg.locator('#viewport').click({ position: { x: 5, y: 5 } });
      for (let i = 0; i < 10; i++) await pg.keyboard.press('ArrowRight');
      await pg.keyboard.press('[');
      for (let i = 0; i < 15; i++) await pg.keyboard.press('ArrowRight');
      await pg.click('#rangeend');
      const rg = await pg.inputValue('#range');
      check(rg === '10-25', `[ and "End here" set the range to regenerate from the playhead (${rg})`);
    }
    await pctx.close();
  }

  // 14. Pointing at time and at the body, as a person would (mouse and touch input through the
  //     DevTools protocol, which the page sees as pointer events): a click on the timeline goes to
  //     a frame; in-betweening, clicks pin frames, a drag moves a pin, a click on a pin unpins it;
  //     regenerating, a drag over the timeline shades the range; with "move joints" a drag on the
  //     right hand sets a target that the next generation meets; the source of an edit side by side.
  {
    const pctx = await browser.newContext({ viewport: { width: 1300, height: 800 } });
    const pg = await pctx.newPage();
    const perrs = [];
    pg.on('pageerror', (e) => perrs.push(String(e)));
    await pg.goto(base);
    await pg.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    await generate(pg, 'text', 'a person waves with the right hand', 4, 4);
    let frames = await pg.evaluate(() => window.__studio.frames);
    const tb = await pg.locator('#track').boundingBox();
    const fx = (f) => tb.x + 8 + (tb.width - 16) * f / (frames - 1);
    const ty = tb.y + tb.height / 2;
    await pg.mouse.click(fx(40), ty);
    const went = await pg.evaluate(() => ({ f: window.__studio.frame, playing: window.__studio.playing }));
    check(went.f === 40 && !went.playing, `a click on the timeline goes to that frame and pauses (frame ${went.f})`);

    await pg.check('#movejoints');
    const vb = await pg.locator('#viewport').boundingBox();
    const w0 = await pg.evaluate(() => window.__studioApi.jointOnScreen('right_wrist'));
    await pg.mouse.move(vb.x + w0[0], vb.y + w0[1]);
    await pg.mouse.down();
    for (let i = 1; i <= 10; i++) await pg.mouse.move(vb.x + w0[0] + 2 * i, vb.y + w0[1] - 5 * i);
    await pg.screenshot({ path: path.join(shots, '14a-move-joint-dragging.png') });
    await pg.mouse.up();
    const handBefore = await pg.evaluate(() => { const m = window.__studioApi.current(), o = (40 * 22 + 21) * 3; return [m[o], m[o + 1], m[o + 2]]; });
    const tg = await pg.evaluate(() => ({ t: window.__studioApi.targets(), task: document.getElementById('task').value, note: document.getElementById('targetnote').textContent }));
    check(tg.t.length === 1 && tg.t[0].joint === 'right_wrist' && tg.t[0].frame === 40 && tg.task === 'trajectory-edit',
      `a drag on the right hand sets its target on frame 40 and the motion is edited (a path edit on its own pelvis path) (${tg.t.length} target(s), task ${tg.task}: "${tg.note}")`);
    await pg.screenshot({ path: path.join(shots, '14b-joint-target-set.png') });
    // The path bent too (with "draw path", a mouse drag that starts on the pre-filled path near frame
    // 40 pulls it sideways): path and target in one edit.
    await pg.check('#drawpath');
    const movedOff = !(await pg.isChecked('#movejoints'));
    const pre = await pg.evaluate(() => window.__studioApi.path());
    const k = Math.floor(pre.length / 2);
    const at0 = await pg.evaluate((q) => window.__studioApi.pointOnScreen([q[0], 0, q[1]]), pre[k]);
    await pg.mouse.move(vb.x + at0[0], vb.y + at0[1]);
    await pg.mouse.down();
    for (let i = 1; i <= 10; i++) await pg.mouse.move(vb.x + at0[0] + 6 * i, vb.y + at0[1]);
    await pg.mouse.up();
    const bentBy = await pg.evaluate((p0) => { const p = window.__studioApi.path(); return Math.max(...p.map((q, i) => Math.hypot(q[0] - p0[i][0], q[1] - p0[i][1]))); }, pre);
    const before = await pg.evaluate(() => window.__studio.generations);
    await pg.click('#generate');
    await pg.waitForFunction((n) => window.__studio.generations > n || !document.getElementById('message').hidden, before, { timeout: 120000 });
    const res = await pg.evaluate(() => ({ r: window.__studioApi.recipe(), m: Array.from(window.__studioApi.current()), msg: document.getElementById('message').hidden ? '' : document.getElementById('message').textContent }));
    const goal = res.r && res.r.targets && res.r.targets[0];
    const o = goal ? (goal.frame * 22 + 21) * 3 : 0;
    const miss = goal ? Math.hypot(res.m[o] - goal.position[0], res.m[o + 1] - goal.position[1], res.m[o + 2] - goal.position[2]) : Infinity;
    const dragged = goal ? Math.hypot(handBefore[0] - goal.position[0], handBefore[1] - goal.position[1], handBefore[2] - goal.position[2]) : 0;
    let pelvisMiss = 0;
    for (const [f, x, z] of (res.r && res.r.path) || []) pelvisMiss = Math.max(pelvisMiss, Math.hypot(res.m[f * 66] - x, res.m[f * 66 + 2] - z));
    check(movedOff && !res.msg && goal && dragged > 0.1 && miss < 0.01 && res.r.path.length > 5 && bentBy > 0.1 && pelvisMiss < 0.01,
      `a path bent (by up to ${(bentBy * 100).toFixed(0)} cm) and a joint target in one edit: the right hand on its target (${res.msg || `${(miss * 1000).toFixed(1)} mm off on frame ${goal && goal.frame}, dragged ${(dragged * 100).toFixed(0)} cm from where it was`}), the pelvis on the ${res.r && res.r.path.length} path points (worst ${(pelvisMiss * 1000).toFixed(1)} mm)`);
    await pg.uncheck('#drawpath');
    await pg.mouse.click(fx(40), ty);
    await pg.waitForTimeout(300);
    await pg.screenshot({ path: path.join(shots, '14c-joint-target-met.png') });
    await pg.click('#cleartargets');
    await pg.uncheck('#movejoints');
    // The edit keeps the motion's feature frames (one fewer than its poses): the timeline follows.
    frames = await pg.evaluate(() => window.__studio.frames);

    await pg.selectOption('#task', 'inbetween');
    await pg.fill('#keyframes', '');
    for (const f of [0, 30, frames - 1]) await pg.mouse.click(fx(f), ty);
    const pinned = await pg.inputValue('#keyframes');
    await pg.mouse.move(fx(30), ty); await pg.mouse.down(); await pg.mouse.move(fx(45), ty, { steps: 6 }); await pg.mouse.up();
    const moved = await pg.inputValue('#keyframes');
    await pg.screenshot({ path: path.join(shots, '14d-timeline-pins.png') });
    await pg.mouse.click(fx(45), ty);
    const unpinned = await pg.inputValue('#keyframes');
    check(pinned === `0,30,${frames - 1}` && moved === `0,45,${frames - 1}` && unpinned === `0,${frames - 1}`,
      `clicks on the timeline pin frames (${pinned}), a drag moves a pin (${moved}), a click on a pin unpins it (${unpinned})`);
    await pg.selectOption('#task', 'masked');
    await pg.mouse.move(fx(50), ty); await pg.mouse.down(); await pg.mouse.move(fx(20), ty, { steps: 6 }); await pg.mouse.up();
    const range = await pg.inputValue('#range');
    await pg.mouse.click(fx(10), ty);
    const clicked = { range: await pg.inputValue('#range'), frame: await pg.evaluate(() => window.__studio.frame) };
    check(range === '20-50' && clicked.range === '20-50' && clicked.frame === 10,
      `a drag over the timeline sets the range to regenerate (${range}); a click there only moves the playhead (frame ${clicked.frame}, range ${clicked.range})`);
    await pg.screenshot({ path: path.join(shots, '14e-timeline-range.png') });
    const rg = await generate(pg, 'masked', '', 4, 4);
    check(!rg.message, `the range drawn on the timeline regenerates (${rg.message || 'done'})`);
    await pg.selectOption('#sourceview', 'side');
    await pg.mouse.click(fx(35), ty);
    await pg.waitForTimeout(300);
    await pg.screenshot({ path: path.join(shots, '14f-source-side-by-side.png') });
    await pg.selectOption('#sourceview', 'overlay');
    await pg.waitForTimeout(300);
    await pg.screenshot({ path: path.join(shots, '14g-source-overlaid.png') });
    check(perrs.length === 0, `no page errors while pointing at the timeline and the body (${perrs.join(' | ')})`);
    await pctx.close();

    // On a phone: a finger on the timeline pins a frame, a finger on the head sets its target.
    const phone = await browser.newContext({ viewport: { width: 414, height: 860 }, hasTouch: true, isMobile: true });
    const pp = await phone.newPage();
    await pp.goto(base);
    await pp.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 120000 });
    await generate(pp, 'text', 'a person jumps', 3, 3);
    const cdp = await phone.newCDPSession(pp);
    const touch = async (pts, wait = 20) => {
      await cdp.send('Input.dispatchTouchEvent', { type: 'touchStart', touchPoints: [{ x: pts[0][0], y: pts[0][1] }] });
      for (let i = 1; i < pts.length; i++) { await pp.waitForTimeout(wait); await cdp.send('Input.dispatchTouchEvent', { type: 'touchMove', touchPoints: [{ x: pts[i][0], y: pts[i][1] }] }); }
      await cdp.send('Input.dispatchTouchEvent', { type: 'touchEnd', touchPoints: [] });
    };
    await pp.selectOption('#task', 'inbetween');
    await pp.fill('#keyframes', '');
    await pp.locator('#track').scrollIntoViewIfNeeded();
    const pframes = await pp.evaluate(() => window.__studio.frames);
    const pb = await pp.locator('#track').boundingBox();
    await touch([[pb.x + 8 + (pb.width - 16) * 20 / (pframes - 1), pb.y + pb.height / 2]]);
    const ppin = await pp.inputValue('#keyframes');
    check(ppin === '20', `at 414 px a tap on the timeline pins a frame (${ppin})`);
    await pp.check('#movejoints');
    await pp.locator('#viewport').scrollIntoViewIfNeeded();
    const pvb = await pp.locator('#viewport').boundingBox();
    const h0 = await pp.evaluate(() => window.__studioApi.jointOnScreen('head'));
    await touch(Array.from({ length: 8 }, (_, i) => [pvb.x + h0[0] - 2 * i, pvb.y + h0[1] + 4 * i]));
    const pt = await pp.evaluate(() => window.__studioApi.targets());
    check(pt.length === 1 && pt[0].joint === 'head' && pt[0].frame === 20, `at 414 px a finger drag on the head sets its target (${JSON.stringify(pt.map((t) => [t.joint, t.frame]))})`);
    await pp.screenshot({ path: path.join(shots, '14h-phone-timeline-and-target.png'), fullPage: true });
    await phone.close();
  }

  // 12. The shipped default as a newcomer gets it from `motionlab studio`: the bytes of the first
  //     visit over the network (precompressed files, Content-Encoding), page open to ready and to
  //     the first motion; the second visit's bytes (the service worker and the model cache answer);
  //     then the network turned off: the page opens again and generates.
  {
    const sport = port + 1;
    const srv = spawn(path.join(root, 'target/release/motionlab'), ['studio', '--no-build', '--model', 'default', '--port', String(sport)], { cwd: root, stdio: ['ignore', 'pipe', 'inherit'] });
    await new Promise((resolve, reject) => {
      srv.stdout.on('data', (d) => { if (String(d).includes('http://127.0.0.1')) resolve(); });
      srv.on('exit', (c) => reject(new Error(`motionlab studio exited with ${c}`)));
    });
    const url = `http://127.0.0.1:${sport}/index.html`;
    const sctx = await browser.newContext({ viewport: { width: 1300, height: 800 } });
    const visitBytes = async (pg) => {
      const cdp = await sctx.newCDPSession(pg);
      await cdp.send('Network.enable');
      const served = new Map();   // requestId -> answered by the network (not the worker or a cache)
      let bytes = 0, requests = 0;
      cdp.on('Network.responseReceived', (e) => served.set(e.requestId, !(e.response.fromServiceWorker || e.response.fromDiskCache || e.response.fromPrefetchCache)));
      cdp.on('Network.loadingFinished', (e) => { if (served.get(e.requestId)) { bytes += e.encodedDataLength; requests += 1; } });
      return () => ({ bytes, requests });
    };
    const timed = async (pg) => {
      const t0 = Date.now();
      await pg.goto(url);
      await pg.waitForFunction(() => window.__studio.ready || window.__studio.error, null, { timeout: 180000 });
      const ready = Date.now() - t0;
      // A first visit opens on a motion of its own; a later one restores its history, so the test
      // asks for one (the Generate button, as a person would).
      if (await pg.evaluate(() => window.__studio.generations === 0 && window.__studio.frames > 0)) await pg.click('#generate');
      await pg.waitForFunction(() => window.__studio.generations > 0 || window.__studio.error, null, { timeout: 180000 });
      return { ready, first: Date.now() - t0, error: await pg.evaluate(() => window.__studio.error), phases: await pg.evaluate(() => JSON.stringify(window.__studio.loadTimes || {})) };
    };
    const p1 = await sctx.newPage();
    const b1 = await visitBytes(p1);
    const t1 = await timed(p1);
    await p1.waitForFunction(() => window.__studio.offline === 'ready' || /refused|unavailable/.test(window.__studio.offline || ''), null, { timeout: 120000 });
    await p1.waitForTimeout(500);
    const first = b1();
    const sw = await p1.evaluate(() => window.__studio.offline);
    console.log(`info first visit of the default model: ${(first.bytes / 1e6).toFixed(2)} MB over the network in ${first.requests} responses; ready in ${t1.ready} ms, first motion at ${t1.first} ms; service worker ${sw}; load phases (ms from the module's start) ${t1.phases}`);
    check(!t1.error && first.bytes <= 25e6, `the first visit downloads at most 25 MB (${(first.bytes / 1e6).toFixed(2)} MB)`);
    check(sw === 'ready', `the service worker is installed (${sw})`);
    // What the default was measured to follow (its manifest's text_following), under the text box.
    await p1.click('#textknows summary');   // folded until a person opens it
    const knows = await p1.evaluate(() => ({ text: document.getElementById('textknowstext').textContent, shown: !document.getElementById('textknows').hidden && document.getElementById('textknowstext').getBoundingClientRect().height > 0, manifest: window.__studio.model.text_following }));
    check(!!knows.manifest && knows.shown && knows.text.includes(`follows well: ${knows.manifest.well.join(', ')}`) && knows.text.includes('often misses'),
      `the text box says what the default was measured to follow ("${knows.text.slice(0, 140)}…")`);
    await p1.screenshot({ path: path.join(shots, '12a-default-first-visit.png') });
    await p1.close();
    const p2 = await sctx.newPage();
    const b2 = await visitBytes(p2);
    const t2 = await timed(p2);
    const second = b2();
    console.log(`info second visit: ${second.bytes} bytes over the network in ${second.requests} responses; ready in ${t2.ready} ms, first motion at ${t2.first} ms; load phases ${t2.phases}`);
    check(!t2.error && second.bytes === 0, `a second visit downloads nothing (${second.bytes} bytes)`);
    await p2.close();
    await sctx.setOffline(true);
    const p3 = await sctx.newPage();
    const t3 = await timed(p3);
    const res = await p3.evaluate(() => ({ frames: window.__studio.frames, text: document.getElementById('message').textContent }));
    check(!t3.error && res.frames > 10, `offline, the page opens and generates (${t3.error || `${res.frames} frames at ${t3.first} ms`})`);
    await p3.screenshot({ path: path.join(shots, '12b-default-offline.png') });
    await p3.close();
    await sctx.close();
    srv.kill();
  }
} catch (e) {
  console.log(`FAIL ${e.stack || e}`);
  failures += 1;
} finally {
  await browser.close();
  server.kill();
}
console.log(failures ? `${failures} check(s) failed` : 'all browser checks passed');
process.exit(failures ? 1 : 0);

// Page glue: DOM, controls, camera input. The 3D viewport (wgpu: WebGPU, else WebGL2), model,
// sampling, BVH/GLB/JSON export, mapping reports and share links are in the wasm module (crates/studio);
// a Canvas-2D drawing remains for browsers where neither WebGPU nor WebGL2 starts. Nothing read
// from a link or a file is inserted as HTML (textContent only).
import init, { Studio, create_viewport, import_bvh, import_bvh_report, export_bvh, export_on_rig, export_glb, export_json, share_encode, share_decode, page_tables } from './pkg/studio.js';

const $ = (id) => document.getElementById(id);
// The skeleton, the tasks, the path joints and the camera come from the wasm module (`engine::PageTables`),
// read once `init()` has run; the defaults below only serve the page before that (or when it fails).
let J = 22, FPS = 20, CHAIN = [];
const state = { ready: false, frame: 0, frames: 0, playing: true, lastGenMs: null, generations: 0, drawn: 0, error: null, firstMotionMs: null,
  viewport: null, viewportWhy: '', rendered: 0, cacheHits: 0, cacheStored: 0, report: null, importError: null,
  styleLabels: [], styleWhy: '', styleClip: '' };
window.__studio = state;
const t0 = performance.now();

let studio = null;
let current = null;      // Float32Array frames*66
let source = null;       // translucent source motion
let rig = null;          // the last imported BVH {name, text}: "Export on the imported rig" writes on its skeleton
let path = [];           // sketched path of the chosen joint [[x, z], ...]
let pathTimes = [];      // the pointer's time stamp (ms) of each sketched point; [] for a path not drawn by hand
// Joint targets set by dragging the figure: {frame, joint (a PATH_JOINTS name), position [x, y, z]},
// at most one per frame and joint; they join the hint of the path tasks and of in-betweening.
let targets = [];
// Tasks that work on the current motion (it is their source, or their keyframes' poses).
let SOURCE_TASKS = [];
// Edits that keep the current motion's length (one frame less: its feature frames).
let KEEP_LENGTH = [];
let STYLE_TASKS = [];
let PATH_EDIT_TASKS = [];
let TARGET_TASKS = [];   // tasks whose hint takes joint targets (the path tasks and in-betweening)
// Joints a path may control (names of the 22-joint skeleton) and their indices.
let PATH_JOINTS = { pelvis: 0 };
let FOV_Y = 0.9, CAM_HEIGHT = 0.9;
function readTables() {
  const t = JSON.parse(page_tables());
  const names = (f) => t.tasks.filter(f).map((k) => k.name);
  J = t.joints; FPS = t.fps; CHAIN = t.chains; PATH_JOINTS = t.path_joints; FOV_Y = t.fov_y; CAM_HEIGHT = t.camera.target[1];
  SOURCE_TASKS = names((k) => k.needs_current);
  KEEP_LENGTH = names((k) => k.keeps_length);
  STYLE_TASKS = names((k) => k.style);
  PATH_EDIT_TASKS = names((k) => k.path_edit);
  TARGET_TASKS = names((k) => k.path || k.keyframes);
  Object.assign(cam, { yaw: t.camera.yaw, pitch: t.camera.pitch, dist: t.camera.dist, target: t.camera.target.slice() });
}
// The keyframe library (web/library/index.json) and the clips loaded from it (name -> poses).
const library = { clips: [], loaded: new Map(), why: '' };
const history = [];      // {motion, recipe, label}
let historyIndex = -1;
let cancelRequested = false;
let sceneVersion = 0;    // bumped when a motion or a condition shown in the viewport changes
const params = new URLSearchParams(location.search);

function showMessage(text) {
  const m = $('message');
  m.textContent = text;       // text only, never HTML
  m.hidden = !text;
}

// ---------- loading ----------
async function fetchWithProgress(url, expected, onBytes) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`);
  const reader = r.body.getReader();
  const buf = new Uint8Array(expected);
  let off = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    if (off + value.length > expected) throw new Error(`${url}: larger than the manifest's ${expected} bytes`);
    buf.set(value, off); off += value.length; onBytes(value.length);
  }
  if (off !== expected) throw new Error(`${url}: ${off} bytes, the manifest says ${expected}`);
  return buf;
}

// Model files are kept in the Cache API under their sha256, so a second visit reads them
// from disk; the wasm side checks every file's sha256 again when it loads them.
const CACHE = 'motionlab-models-v1';
async function openCache() {
  try { return self.caches ? await caches.open(CACHE) : null; } catch { return null; }
}
async function fetchCached(cache, url, f, onBytes) {
  const key = new URL(`${url}?sha256=${f.sha256}`, location.href).href;
  if (cache) {
    try {
      const hit = await cache.match(key);
      if (hit) {
        const b = new Uint8Array(await hit.arrayBuffer());
        if (b.length === f.bytes) { onBytes(b.length); state.cacheHits += 1; return { bytes: b, key, cached: true }; }
        await cache.delete(key);
      }
    } catch { /* a broken cache entry: fetch again */ }
  }
  const b = await fetchWithProgress(url, f.bytes, onBytes);
  if (cache) {
    try { await cache.put(key, new Response(b, { headers: { 'content-type': 'application/octet-stream' } })); state.cacheStored += 1; } catch { /* quota: not cached */ }
  }
  return { bytes: b, key, cached: false };
}

async function loadModel() {
  const name = (params.get('model') || 'default').replace(/[^A-Za-z0-9_.-]/g, '');
  const base = `web/models/${name}/`;
  const mark = (k) => { state.loadTimes[k] = Math.round(performance.now() - t0); };
  state.loadTimes = {};
  mark('start');
  const mr = await fetch(base + 'manifest.json', { cache: 'no-cache' });
  mark('manifest');
  if (!mr.ok) throw new Error(`no model at ${base} (run: motionlab export-web)`);
  studio = new Studio(new Uint8Array(await mr.arrayBuffer()));
  const files = JSON.parse(studio.files());
  const desc = JSON.parse(studio.describe());
  const total = files.reduce((a, f) => a + f.bytes, 0);
  const bar = $('loadbar');
  let cache = await openCache();
  let loaded = null;
  for (let attempt = 0; ; attempt++) {
    let got = 0;
    const out = {};
    const keys = new Set();
    let fromCache = 0;
    // All files at once: each read of the Cache API waits some 0.4 s in Chromium whatever its size
    // (measured: 9 files one after the other took 4.7 s on a second visit), so they overlap.
    const fetched = await Promise.all(files.map((f) => fetchCached(cache, base + f.name, f, (n) => {
      got += n; bar.value = got / total;
      $('loadtext').textContent = `Loading ${desc.name}: ${(got / 1e6).toFixed(1)} / ${(total / 1e6).toFixed(1)} MB`;
    })));
    files.forEach((f, i) => { const r = fetched[i]; out[f.name] = r.bytes; keys.add(r.key); if (r.cached) fromCache += 1; });
    mark('files');
    $('loadtext').textContent = 'Preparing model…';
    await new Promise((r) => setTimeout(r, 0));
    try {
      studio.load(out['mft.quant.safetensors'], out['stats.safetensors'], out['instructions.safetensors'],
        out['minilm/model.quant.safetensors'], out['minilm/tokenizer.json'], out['minilm/config.json']);
    } catch (e) {
      // A damaged cached copy: drop the cache and download once more.
      if (fromCache > 0 && attempt === 0) { await caches.delete(CACHE); cache = await openCache(); continue; }
      throw e;
    }
    if (cache) {           // forget other versions of this model's files
      const prefix = new URL(base, location.href).href;
      try { for (const req of await cache.keys()) if (req.url.startsWith(prefix) && !keys.has(req.url)) await cache.delete(req); } catch { /* best effort */ }
    }
    loaded = out;
    break;
  }
  mark('model');
  setupStyles(studio.has_style_encoder() ? loaded : null);
  mark('styles');
  $('loading').hidden = true;
  state.ready = true;
  state.model = desc;
  showTextFollowing(desc.text_following);
  updateBadge();
  initGpu();
}

// The style picker: the model's style labels, plus "from a dropped BVH". A model without a
// style encoder offers no style task (the options are disabled and say why).
function setupStyles(files) {
  let why = '';
  if (files) {
    try {
      state.styleLabels = JSON.parse(studio.load_style(files['style_encoder.json'], files['style_encoder.safetensors'],
        files['style_centroids.safetensors'] || new Uint8Array(0)));
    } catch (e) { why = String(e.message || e); }
  } else why = studio.style_unavailable();
  const sel = $('style');
  for (const l of state.styleLabels) {
    const o = document.createElement('option'); o.value = l; o.textContent = l; sel.insertBefore(o, sel.lastElementChild);
  }
  if (state.styleLabels.length) sel.value = state.styleLabels.includes(state.pendingStyle) ? state.pendingStyle : state.styleLabels[0];
  state.styleWhy = why;
  for (const o of $('task').options) {
    if (!STYLE_TASKS.includes(o.value)) continue;
    o.disabled = !!why; o.hidden = !!why;
    if (why) o.title = why;
  }
  if (why && STYLE_TASKS.includes($('task').value)) $('task').value = 'text';
  $('stylerow').hidden = !!why;
  if (why) console.info(`style tasks unavailable: ${why}`);
  updateTaskControls();
}

// Shows the controls the chosen task uses.
// The panel follows the task: only the controls the chosen task reads are shown, named in the
// user's words, with a line saying what the task works on.
const TEXT_LABELS = { 'text-edit': 'How should it change?', 'text-trajectory-edit': 'How should it change?' };
const TASK_HINTS = {
  text: 'A new motion from your words.',
  unconditional: 'A new motion of the model\'s own choosing.',
  'text-edit': 'Changes the current motion as described; its length stays.',
  inbetween: 'Keeps the pinned frames\' poses and makes the motion between them.',
  masked: 'Makes the chosen frames again; the rest of the current motion stays.',
  trajectory: 'Walks the path you sketch on the floor.',
  'text-trajectory': 'Does what you describe along the path you sketch.',
  'trajectory-edit': 'Moves the current motion onto the path you sketch or bend.',
  'text-trajectory-edit': 'Moves the current motion onto your path and changes it as described.',
  'style-transfer': 'The current motion in the chosen style.',
  style: 'A new motion in the chosen style.',
};
function updateTaskControls() {
  const t = $('task').value;
  const paths = t.includes('trajectory');
  $('kfrow').hidden = t !== 'inbetween';
  $('kfinput').hidden = t !== 'inbetween';
  $('rangeinput').hidden = t !== 'masked';
  $('pinframe').hidden = t !== 'inbetween';
  $('rangestart').hidden = t !== 'masked';
  $('rangeend').hidden = t !== 'masked';
  $('pathrow').hidden = !paths;
  $('drawrow').hidden = !paths;
  $('pathhint').hidden = !paths;
  $('editpath').hidden = !paths;
  $('textrow').hidden = !t.includes('text');
  $('textknows').hidden = !t.includes('text') || t.includes('edit') || !$('textknowstext').textContent;
  $('textlabel').textContent = TEXT_LABELS[t] || 'Describe the motion';
  $('lengthrow').hidden = KEEP_LENGTH.includes(t);
  $('stylerow').hidden = !!state.styleWhy || !STYLE_TASKS.includes(t);
  $('taskhint').textContent = TASK_HINTS[t] || '';
}

function styleClipNote() {
  $('stylenote').textContent = state.styleClip ? `Style clip: ${state.styleClip} (a link cannot carry it; it stays in this page only).`
    : 'Style clip: none yet (drop a BVH on the viewport while “from a dropped BVH” is chosen).';
}
function takesStyleClip() {
  return STYLE_TASKS.includes($('task').value) && $('style').value === '__clip__' && !state.styleWhy;
}

// "Edit the path": the sketch becomes the current motion's pelvis path (one point per target
// frame of the edit), ready to bend or redraw.
function editPath() {
  if (!current) { showMessage('Edit the path works on the current motion: generate or import one first.'); return; }
  const n = state.frames - 1;
  path = []; pathTimes = [];
  const j = PATH_JOINTS[$('pathjoint').value] ?? 0;
  const w = pathWindow(n);
  for (let f = w ? w[0] : 0; f < (w ? w[1] : n); f++) { const p = joint(current, f, j); path.push([p[0], p[2]]); }
  if (!PATH_EDIT_TASKS.includes($('task').value)) $('task').value = 'trajectory-edit';
  updateTaskControls();
  sceneVersion += 1;
  showMessage('');
}

// What the model was measured to follow of text (the manifest's `text_following`, written by
// `motionlab notes`), under the text box: a newcomer learns that a kick may come out as a wave
// before trying ten phrasings of it.
function showTextFollowing(tf) {
  const el = $('textknowstext');
  const parts = [];
  if (tf && tf.well.length) parts.push(`This model follows well: ${tf.well.join(', ')}.`);
  if (tf && tf.poorly.length) parts.push(`It often misses: ${tf.poorly.join(', ')}.`);
  el.textContent = parts.join(' ');
  $('textknows').title = tf ? `Measured: ${tf.measured}` : '';
  updateTaskControls();
}

// The GPU path (WebGPU compute) when a hardware adapter is there; the CPU path until then and
// otherwise. Runs after the page is ready, so a slow or silent adapter never blocks it.
// `?gpu=software` also accepts a software adapter (SwiftShader: correct but ~30x slower).
function initGpu() {
  const cpu = (reason) => ({ kind: 'cpu', name: 'CPU (candle)', reason });
  if (!navigator.gpu) { state.backend = cpu('this browser has no WebGPU'); updateBadge(); return; }
  const allow = new URLSearchParams(location.search).get('gpu') === 'software';
  const timeout = new Promise((r) => setTimeout(() => r(null), 10000));
  Promise.race([studio.init_gpu(allow), timeout])
    .then((json) => { state.backend = json ? JSON.parse(json) : cpu('the GPU did not answer within 10 s'); })
    .catch((e) => { state.backend = cpu(`${e.message || e}`); })
    .finally(updateBadge);
}

function updateBadge() {
  const parts = [];
  const be = state.backend;
  if (state.model && be && be.kind !== 'cpu') parts.push(`backend: WebGPU (${be.name})`);
  else if (state.model) parts.push('backend: CPU (candle, wasm)');
  else parts.push('backend: loading…');
  if (state.viewport) parts.push(`viewport: ${state.viewport}${view.adapter ? ` (${view.adapter})` : ''}`);
  if (state.model) parts.push(`${state.model.name}${state.model.trained ? '' : ' · untrained weights'}`);
  $('badge').textContent = parts.join(' · ');
  $('badge').title = be && be.kind === 'cpu' && be.reason ? `GPU not used: ${be.reason}` : '';
  $('badge').dataset.viewport = state.viewport || '';
}

// ---------- recipe ----------
// The path's frame window `[start, end)` from its text (`start-end`, end exclusive), or null
// for the whole clip; a window past the clip is kept, so the engine names the problem.
function pathWindow(frames) {
  const t = $('pathwindow').value.trim();
  if (!t) return null;
  const w = t.split('-').map((v) => parseInt(v.trim(), 10));
  return w.length === 2 && w.every(Number.isFinite) ? w : [0, frames];
}

// A library clip's poses (imported once, through the same BVH importer as a dropped file).
async function libraryClip(name) {
  if (library.loaded.has(name)) return library.loaded.get(name);
  const entry = library.clips.find((c) => c.file === name);
  if (!entry) throw new Error(`the keyframe library has no clip ${name}`);
  const r = await fetch(`web/library/${encodeURIComponent(entry.file)}`);
  if (!r.ok) throw new Error(`web/library/${entry.file}: HTTP ${r.status}`);
  const m = import_bvh(await r.text());
  library.loaded.set(name, m);
  return m;
}

async function loadLibrary() {
  try {
    const r = await fetch('web/library/index.json');
    if (!r.ok) throw new Error(`HTTP ${r.status}`);
    const idx = await r.json();
    library.clips = (Array.isArray(idx.clips) ? idx.clips : []).filter((c) => c && typeof c.file === 'string' && /^[\w.-]+\.bvh$/.test(c.file));
    for (const c of library.clips) {
      const o = document.createElement('option');
      o.value = c.file; o.textContent = `library: ${String(c.label || c.file).slice(0, 60)}`;
      $('kfsource').appendChild(o);
    }
    if (state.pendingKeyframeClip && library.clips.some((c) => c.file === state.pendingKeyframeClip)) $('kfsource').value = state.pendingKeyframeClip;
  } catch (e) {
    library.why = `the keyframe library could not be read (${e.message || e})`;
  }
  state.libraryClips = library.clips.map((c) => c.file);
}

// Where each sketched point lies in [0, 1] of the path's time: by the drawing's own timing
// ("drawn": the pointer's time stamps, so a stroke drawn slowly is walked slowly), or by arc
// length ("even"). A path not drawn by hand (pre-filled from a motion, or set by a link) has one
// point per frame, so "drawn" takes its points' order as their time.
function pathParameters(mode) {
  const n = path.length;
  if (n < 2) return [0];
  if (mode === 'even') {
    const s = [0];
    for (let i = 1; i < n; i++) s.push(s[i - 1] + Math.hypot(path[i][0] - path[i - 1][0], path[i][1] - path[i - 1][1]));
    const L = s[n - 1];
    return L > 1e-9 ? s.map((v) => v / L) : path.map((_, i) => i / (n - 1));
  }
  const t = pathTimes.length === n ? pathTimes : null;
  const T = t ? t[n - 1] - t[0] : 0;
  return t && T > 1e-6 ? t.map((v) => (v - t[0]) / T) : path.map((_, i) => i / (n - 1));
}

function recipeFromControls() {
  const g = $('guidance').value.trim();
  const guidance = g ? g.split(',').map(Number) : [];
  const kf = $('keyframes').value.split(',').map((s) => parseInt(s.trim(), 10)).filter((n) => Number.isFinite(n));
  const rg = $('range').value.split('-').map((s) => parseInt(s.trim(), 10));
  const task = $('task').value;
  // Edits that keep the current motion's length generate its feature frames.
  const frames = KEEP_LENGTH.includes(task) && current ? state.frames - 1 : Math.round(parseFloat($('length').value) * FPS);
  const r = {
    task: $('task').value, text: $('text').value, frames,
    steps: parseInt($('steps').value, 10) || 10, guidance, seed: parseInt($('seed').value, 10) || 0,
    keyframes: kf, range: rg.length === 2 && rg.every(Number.isFinite) ? rg : null, path: [],
  };
  if (r.task.includes('trajectory') && path.length > 1) {
    // The joint and the frame window the path applies to; its points are spread over the window.
    if ($('pathjoint').value !== 'pelvis') r.path_joint = $('pathjoint').value;
    const w = pathWindow(frames);
    if (w) r.path_window = w;
    const [w0, w1] = w || [0, frames];
    // At most 64 points (evenly along the sketch) in millimetres, so a link carries the recipe.
    // Each point's frame: where it lies in the drawing's time (as drawn) or along its length
    // (even speed), spread over the window.
    const n = path.length, k = Math.min(n, 64);
    const at = pathParameters($('pathtiming').value);
    const mm = (v) => Math.round(v * 1000) / 1000;
    const seen = new Set();
    for (let i = 0; i < k; i++) {
      const j = k === 1 ? 0 : Math.round(i * (n - 1) / (k - 1));
      const f = w0 + Math.round(at[j] * Math.max(0, w1 - 1 - w0));
      if (!seen.has(f)) { seen.add(f); r.path.push([f, mm(path[j][0]), mm(path[j][1])]); }
    }
  }
  if (!$('footlock').checked) r.no_foot_lock = true;
  if (TARGET_TASKS.includes(r.task) && targets.length) {
    const mm = (v) => Math.round(v * 1000) / 1000;
    r.targets = targets.map((t) => ({ frame: t.frame, joint: t.joint, position: t.position.map(mm) }));
  }
  if (r.task === 'inbetween' && $('kfsource').value) r.keyframe_clip = $('kfsource').value;
  if (STYLE_TASKS.includes(r.task)) {
    if ($('style').value === '__clip__') r.style_clip = state.styleClip; else r.style = $('style').value;
  }
  return r;
}

// Pinned frames shown as keyframe markers (while an in-betweening task is chosen).
// The playhead sets pinned frames and the range to regenerate (buttons, and P, [ and ] keys).
function pinFrame() {
  const kf = new Set($('keyframes').value.split(',').map((x) => parseInt(x.trim(), 10)).filter(Number.isFinite));
  if (kf.has(state.frame)) kf.delete(state.frame); else kf.add(state.frame);
  $('keyframes').value = Array.from(kf).sort((a, b) => a - b).join(',');
  sceneVersion += 1;
}
function setRangeEnd(which) {
  const rg = $('range').value.split('-').map((s) => parseInt(s.trim(), 10));
  let [a, b] = rg.length === 2 && rg.every(Number.isFinite) ? rg : [0, Math.max(0, state.frames - 1)];
  if (which === 'start') a = state.frame; else b = state.frame;
  if (a > b) [a, b] = [b, a];
  $('range').value = `${a}-${b}`;
}

function shownKeyframes() {
  if ($('task').value !== 'inbetween') return [];
  return $('keyframes').value.split(',').map((x) => parseInt(x.trim(), 10)).filter((n) => Number.isFinite(n) && n >= 0 && n < state.frames);
}

// ---------- joint targets ----------
const JOINT_WORDS = { pelvis: 'pelvis', head: 'head', left_wrist: 'left hand', right_wrist: 'right hand', left_foot: 'left foot', right_foot: 'right foot' };
function targetNote() {
  const n = targets.length;
  const shown = targets.slice(0, 4).map((t) => `${JOINT_WORDS[t.joint] || t.joint} on frame ${t.frame}`).join(', ');
  $('targetnote').textContent = n ? `${n} joint target${n > 1 ? 's' : ''}: ${shown}${n > 4 ? ', …' : ''}.`
    : 'No joint targets. Tick “move joints”, stop on a frame and drag a hand, the head, a foot or the pelvis.';
  $('cleartargets').disabled = !n;
  state.targets = n;
}
// Where a joint is shown on a frame: its target there if it has one, else the current motion's.
function jointShown(f, name) {
  const t = targets.find((q) => q.frame === f && q.joint === name);
  return t ? t.position : joint(current, f, PATH_JOINTS[name]);
}
// A target for `name` on frame `f` (replacing one there). Moving a joint of the figure on screen
// edits that motion: a task that takes no targets gives way to the path edit (the edit by text to
// the path edit with text), its path the current motion's pelvis path, so the body stays where it
// was and the joint goes where it was put. (A new motion from a lone hand target puts the body
// elsewhere, out of the hand's reach: measured on the default model, 16 cm off.)
function setTarget(f, name, position) {
  targets = targets.filter((q) => !(q.frame === f && q.joint === name));
  targets.push({ frame: f, joint: name, position });
  targets.sort((a, b) => a.frame - b.frame || a.joint.localeCompare(b.joint));
  const t = $('task').value;
  if (!TARGET_TASKS.includes(t)) {
    $('task').value = t === 'text-edit' ? 'text-trajectory-edit' : 'trajectory-edit';
    $('pathjoint').value = 'pelvis'; $('pathwindow').value = '';
    editPath();
    showMessage('');
  }
  targetNote(); sceneVersion += 1;
}
function clearTargets() { targets = []; targetNote(); sceneVersion += 1; }

// ---------- the timeline ----------
// A strip under the scrubber: pinned frames (in-betweening), the range to regenerate, joint
// targets and the playhead; pointed at and dragged with mouse, pen or finger.
const track = { drag: null };
function trackGeometry() {
  const el = $('track');
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const w = Math.max(1, Math.round(el.clientWidth * dpr)), h = Math.max(1, Math.round(el.clientHeight * dpr));
  if (el.width !== w || el.height !== h) { el.width = w; el.height = h; }
  const pad = 8 * dpr, n = Math.max(1, state.frames - 1);
  return { el, w, h, dpr, x: (f) => pad + (w - 2 * pad) * f / n, frame: (px) => Math.min(n, Math.max(0, Math.round((px - pad) / (w - 2 * pad) * n))) };
}
function rangeNow() {
  const rg = $('range').value.split('-').map((v) => parseInt(v.trim(), 10));
  return rg.length === 2 && rg.every(Number.isFinite) ? rg : null;
}
function drawTrack() {
  const g = trackGeometry(), c = g.el.getContext('2d');
  c.clearRect(0, 0, g.w, g.h);
  if (!state.frames) return;
  const t = $('task').value, H = g.h;
  c.fillStyle = '#90a4ae';                                   // a tick every second
  for (let f = 0; f < state.frames; f += FPS) c.fillRect(g.x(f), H - 6 * g.dpr, g.dpr, 6 * g.dpr);
  if (t === 'masked') {                                      // the range to regenerate, shaded
    const rg = rangeNow();
    if (rg) { c.fillStyle = 'rgba(21,101,192,0.28)'; c.fillRect(g.x(Math.min(...rg)), 2 * g.dpr, Math.max(2, g.x(Math.max(...rg)) - g.x(Math.min(...rg))), H - 4 * g.dpr); }
  }
  if (t === 'inbetween') {                                   // pinned frames: green flags
    c.fillStyle = '#2e7d32';
    for (const k of shownKeyframes()) { const x = g.x(k); c.fillRect(x - g.dpr, 2 * g.dpr, 2 * g.dpr, H - 4 * g.dpr); c.beginPath(); c.moveTo(x, 2 * g.dpr); c.lineTo(x + 7 * g.dpr, 6 * g.dpr); c.lineTo(x, 10 * g.dpr); c.fill(); }
  }
  c.fillStyle = TARGET_TASKS.includes(t) ? '#e65100' : '#bcaaa4';   // joint targets: diamonds
  for (const q of targets) {
    if (q.frame >= state.frames) continue;
    const x = g.x(q.frame), y = H / 2, r = 5 * g.dpr;
    c.beginPath(); c.moveTo(x, y - r); c.lineTo(x + r, y); c.lineTo(x, y + r); c.lineTo(x - r, y); c.fill();
  }
  c.fillStyle = '#c62828'; c.fillRect(g.x(state.frame) - g.dpr, 0, 2 * g.dpr, H);   // the playhead
}
function wireTrack() {
  const el = $('track');
  const at = (e) => { const g = trackGeometry(), r = el.getBoundingClientRect(); return g.frame((e.clientX - r.left) * g.w / r.width); };
  const pins = () => $('keyframes').value.split(',').map((v) => parseInt(v.trim(), 10)).filter(Number.isFinite);
  const setPins = (k) => { $('keyframes').value = Array.from(new Set(k)).sort((a, b) => a - b).join(','); sceneVersion += 1; };
  el.addEventListener('pointerdown', (e) => {
    if (!e.isPrimary || !state.frames) return;
    const f = at(e), t = $('task').value;
    if (state.playing) $('play').click();
    state.frame = f;
    // A pin within two frames of the pointer is grabbed (a click on it unpins it, a drag moves it).
    const near = t === 'inbetween' ? pins().find((k) => Math.abs(k - f) <= 2) : undefined;
    track.drag = { kind: t === 'masked' ? 'range' : t === 'inbetween' ? 'pin' : 'scrub', from: f, pin: near, moved: false };
    // Regenerating: a drag shades the range (a click only moves the playhead).
    el.setPointerCapture(e.pointerId);
  });
  el.addEventListener('pointermove', (e) => {
    const d = track.drag;
    if (!d || !e.isPrimary) return;
    const f = at(e);
    if (f !== d.from) d.moved = true;
    state.frame = f;
    if (d.kind === 'range' && d.moved) { $('range').value = `${Math.min(d.from, f)}-${Math.max(d.from, f)}`; }
    else if (d.kind === 'pin' && d.pin !== undefined && d.moved) { setPins(pins().filter((k) => k !== d.pin).concat([f])); d.pin = f; }
  });
  const end = (e) => {
    const d = track.drag;
    track.drag = null;
    if (!d || e.type === 'pointercancel') return;
    if (d.kind === 'pin' && !d.moved) setPins(d.pin !== undefined ? pins().filter((k) => k !== d.pin) : pins().concat([d.from]));
  };
  el.addEventListener('pointerup', end);
  el.addEventListener('pointercancel', end);
}

// The source of an edit next to its result: overlaid, side by side (moved a metre to the left
// of the result's direction of travel), or hidden.
let sourceShownCache = { of: null, mode: '', cur: null, motion: null };
function sourceShown() {
  if (!source || source === current) return null;
  const mode = $('sourceview').value;
  if (mode === 'hidden') return null;
  if (mode === 'overlay') return source;
  if (sourceShownCache.of === source && sourceShownCache.mode === mode && sourceShownCache.cur === current) return sourceShownCache.motion;
  const n = state.frames, a = joint(current, 0, 0), b = joint(current, Math.max(0, n - 1), 0);
  let dx = b[0] - a[0], dz = b[2] - a[2];
  const L = Math.hypot(dx, dz);
  if (L < 0.3) { dx = 0; dz = 1; } else { dx /= L; dz /= L; }
  const ox = dz, oz = -dx;                                  // a metre to the left of the travel
  const out = new Float32Array(source);
  for (let i = 0; i < out.length; i += 3) { out[i] += ox; out[i + 2] += oz; }
  sourceShownCache = { of: source, mode, cur: current, motion: out };
  return out;
}

function applyRecipe(r) {
  if (!r || typeof r !== 'object') return;
  const opts = Array.from($('task').options).map((o) => o.value);
  if (opts.includes(r.task)) $('task').value = r.task;
  if (typeof r.text === 'string') $('text').value = r.text.slice(0, 300);
  if (Number.isFinite(r.steps)) $('steps').value = r.steps;
  if (Number.isFinite(r.seed)) $('seed').value = r.seed;
  if (Array.isArray(r.guidance)) $('guidance').value = r.guidance.filter(Number.isFinite).join(',');
  if (Array.isArray(r.path) && r.path.length > 1 && r.path.length <= 4096) {
    const ok = r.path.filter((q) => Array.isArray(q) && Number.isFinite(q[0]) && Number.isFinite(q[1]) && Number.isFinite(q[2]));
    // The points' frames stand in for their drawing times, so the restored recipe spreads them as before.
    if (ok.length > 1) { path = ok.map((q) => [q[1], q[2]]); pathTimes = ok.map((q) => q[0]); sceneVersion += 1; }
  }
  if (typeof r.style === 'string' && r.style) {
    if (state.styleLabels.includes(r.style)) $('style').value = r.style;
    else if (!state.ready) state.pendingStyle = r.style;       // a link opened before the labels load
  }
  if (typeof r.style_clip === 'string' && r.style_clip) $('style').value = '__clip__';
  $('footlock').checked = r.no_foot_lock !== true;
  // Joint targets: checked like any input (a link is untrusted); the engine checks them again.
  targets = Array.isArray(r.targets) ? r.targets.slice(0, 1200).filter((t) => t && Number.isInteger(t.frame) && t.frame >= 0
    && typeof t.joint === 'string' && t.joint in PATH_JOINTS && Array.isArray(t.position) && t.position.length === 3
    && t.position.every(Number.isFinite)).map((t) => ({ frame: t.frame, joint: t.joint, position: t.position.slice() })) : [];
  targetNote(); sceneVersion += 1;
  $('pathjoint').value = typeof r.path_joint === 'string' && r.path_joint in PATH_JOINTS ? r.path_joint : 'pelvis';
  $('pathwindow').value = Array.isArray(r.path_window) && r.path_window.length === 2 && r.path_window.every(Number.isFinite) ? r.path_window.join('-') : '';
  if (typeof r.keyframe_clip === 'string' && r.keyframe_clip) {
    if (library.clips.some((c) => c.file === r.keyframe_clip)) $('kfsource').value = r.keyframe_clip;
    else state.pendingKeyframeClip = r.keyframe_clip;           // a link opened before the library loads
  } else if (r.task === 'inbetween') $('kfsource').value = '';
  updateTaskControls();
  if (!KEEP_LENGTH.includes(r.task) && Number.isFinite(r.frames)) { $('length').value = (r.frames / FPS).toFixed(1); $('lengthval').textContent = `${(r.frames / FPS).toFixed(1)} s`; }
}

// ---------- generation ----------
async function generate() {
  if (!state.ready) return;
  const recipe = recipeFromControls();
  // In-betweening from a library clip pins that clip's poses instead of the current motion's.
  const fromLibrary = !!recipe.keyframe_clip;
  const needsSource = SOURCE_TASKS.includes(recipe.task) && !fromLibrary;
  if (STYLE_TASKS.includes(recipe.task) && state.styleWhy) { showMessage(`Style tasks are not available: ${state.styleWhy}`); return; }
  if (recipe.style_clip === '' && STYLE_TASKS.includes(recipe.task) && !recipe.style) {
    showMessage('Choose a style, or drop a BVH on the viewport as the style clip.'); return;
  }
  if (needsSource && !current) { showMessage('This task works on the current motion: generate or import one first.'); return; }
  showMessage('');
  $('generate').disabled = true; $('cancel').disabled = false; cancelRequested = false;
  const start = performance.now();
  try {
    const given = fromLibrary ? await libraryClip(recipe.keyframe_clip) : needsSource ? current : new Float32Array(0);
    studio.begin(JSON.stringify(recipe), given);
    let onGpu = 'cpu';
    if (state.backend && state.backend.kind !== 'cpu') {
      onGpu = await studio.run_gpu((a, b) => {
        $('genbar').value = a / b; $('genstatus').textContent = `step ${a} / ${b} (GPU)`;
        return !cancelRequested;
      });
      if (onGpu === 'cancelled') { $('genstatus').textContent = 'cancelled'; return; }
      if (onGpu === 'fallback') {
        state.backend = JSON.parse(studio.backend());
        updateBadge();
        showMessage(`The GPU failed (${state.backend.reason}); continuing on the CPU.`);
      }
    }
    for (; onGpu !== 'done';) {
      const done = studio.step();
      const [a, b] = studio.progress();
      $('genbar').value = a / b; $('genstatus').textContent = `step ${a} / ${b}`;
      if (done) break;
      await new Promise((r) => setTimeout(r, 0));
      if (cancelRequested) { studio.cancel(); $('genstatus').textContent = `cancelled at step ${a} / ${b}`; return; }
    }
    const m = studio.finish();
    const ms = performance.now() - start;
    state.lastGenMs = ms; state.generations += 1;
    if (state.firstMotionMs === null) state.firstMotionMs = performance.now() - t0;
    const where = onGpu === 'done' ? 'GPU' : 'CPU';   // the CPU loop above runs only when the GPU did not finish
    $('lasttime').textContent = `last generation: ${(ms / 1000).toFixed(2)} s, ${recipe.steps} steps on the ${where}`;
    // How a path was followed (walked by the text's gait, or moved along): next to the progress.
    const note = studio.note();
    if (note) $('genstatus').textContent = note;
    source = needsSource ? current : null;
    const what = STYLE_TASKS.includes(recipe.task) ? (recipe.style || recipe.style_clip)
      : fromLibrary ? `poses of ${recipe.keyframe_clip}` : recipe.path_joint ? `${recipe.path_joint} path ${recipe.text || ''}` : (recipe.text || '');
    pushHistory(m, recipe, `${recipe.task}: ${what}`.slice(0, 60));
  } catch (e) {
    showMessage(`Generation failed: ${e.message || e}`);
  } finally {
    $('generate').disabled = false; $('cancel').disabled = true;
  }
}

// ---------- history ----------
function setCurrent(m) {
  current = m; state.frames = m ? m.length / (J * 3) : 0; state.frame = 0; sceneVersion += 1;
  $('scrub').max = Math.max(0, state.frames - 1); $('scrub').value = 0;
}
function pushHistory(motion, recipe, label) {
  history.push({ motion, recipe, label }); historyIndex = history.length - 1;
  setCurrent(motion); renderHistory(); saveHistory();
}

// ---------- the history kept in the browser ----------
// Motions and recipes survive a reload or a crashed tab (localStorage, at most STORE_MAX
// characters: the oldest entries go first); what is read back is checked like any input.
const STORE_KEY = 'motionlab.history.v1', STORE_MAX = 4_000_000, STORE_ITEMS = 200, STORE_FRAMES = 10_000;
function motionToText(m) {
  const b = new Uint8Array(m.buffer, m.byteOffset, m.byteLength);
  let s = ''; for (let i = 0; i < b.length; i += 0x8000) s += String.fromCharCode.apply(null, b.subarray(i, i + 0x8000));
  return btoa(s);
}
function motionFromText(t) {
  const s = atob(t);
  if (s.length % (J * 3 * 4) !== 0 || s.length / (J * 3 * 4) > STORE_FRAMES) throw new Error('a stored motion has a wrong size');
  const b = new Uint8Array(s.length); for (let i = 0; i < s.length; i++) b[i] = s.charCodeAt(i);
  const m = new Float32Array(b.buffer);
  if (!m.every(Number.isFinite)) throw new Error('a stored motion has non-finite values');
  return m;
}
function saveHistory() {
  try {
    const items = history.map((h) => ({ motion: motionToText(h.motion), recipe: h.recipe, label: h.label }));
    let json = JSON.stringify({ index: historyIndex, items });
    let dropped = 0;
    while (json.length > STORE_MAX && items.length > 1) { items.shift(); dropped += 1; json = JSON.stringify({ index: Math.max(0, historyIndex - dropped), items }); }
    localStorage.setItem(STORE_KEY, json);
    state.stored = items.length;
    $('storenote').textContent = `${items.length} of ${history.length} motions kept in this browser${dropped ? ' (the oldest did not fit)' : ''}`;
  } catch (e) {
    state.stored = 0;
    $('storenote').textContent = `The history is not kept across reloads: ${e.name === 'QuotaExceededError' ? 'the browser storage is full' : (e.message || e)}`;
  }
}
function loadHistory() {
  let raw = null;
  try { raw = localStorage.getItem(STORE_KEY); } catch (e) { $('storenote').textContent = `The browser refuses storage: ${e.message || e}`; return; }
  if (!raw) return;
  try {
    if (raw.length > STORE_MAX * 1.5) throw new Error('too large');
    const v = JSON.parse(raw);
    if (!v || !Array.isArray(v.items) || v.items.length > STORE_ITEMS) throw new Error('not a history');
    const items = v.items.map((h) => {
      if (typeof h.label !== 'string' || typeof h.motion !== 'string' || typeof h.recipe !== 'object') throw new Error('a malformed entry');
      return { motion: motionFromText(h.motion), recipe: h.recipe, label: h.label.slice(0, 100) };
    });
    history.push(...items);
    historyIndex = Math.min(Math.max(0, Number.isInteger(v.index) ? v.index : items.length - 1), items.length - 1);
    if (items.length) { setCurrent(history[historyIndex].motion); applyRecipe(history[historyIndex].recipe); }
    renderHistory();
    state.stored = items.length;
    $('storenote').textContent = `${items.length} motions restored from this browser`;
  } catch (e) {
    try { localStorage.removeItem(STORE_KEY); } catch (_) { /* storage refused: nothing to clear */ }
    showMessage(`The history kept in this browser could not be read (${e.message || e}) and was cleared.`);
  }
}
function clearHistory() {
  history.length = 0; historyIndex = -1; renderHistory();
  try { localStorage.removeItem(STORE_KEY); } catch (_) { /* storage refused: nothing to clear */ }
  state.stored = 0; $('storenote').textContent = 'History cleared (the motion on screen stays until you generate or import another).';
}
function renderHistory() {
  const ol = $('history'); ol.replaceChildren();
  history.forEach((h, i) => {
    const li = document.createElement('li');
    li.textContent = `${h.label} (${(h.motion.length / 66 / FPS).toFixed(1)} s)`;
    if (i === historyIndex) li.className = 'current';
    li.onclick = () => { historyIndex = i; setCurrent(h.motion); applyRecipe(h.recipe); renderHistory(); saveHistory(); };
    ol.appendChild(li);
  });
}
function undo() {
  if (historyIndex <= 0) return;
  historyIndex -= 1; const h = history[historyIndex];
  setCurrent(h.motion); applyRecipe(h.recipe); source = null; sceneVersion += 1; renderHistory();
}

// ---------- share links ----------
function share() {
  if (!current) { showMessage('Nothing to share yet.'); return; }
  try {
    const h = history[historyIndex];
    const frag = share_encode(current, JSON.stringify(h ? h.recipe : {}));
    const url = `${location.origin}${location.pathname}${location.search}#${frag}`;
    $('sharelink').value = url; state.linkLength = url.length;
    if (h && h.recipe && h.recipe.style_clip) {
      showMessage(`The link carries the motion and its recipe, but not the style clip ${h.recipe.style_clip}: a style from a dropped BVH cannot be in a link.`);
    }
    window.history.replaceState(null, '', `#${frag}`);
    if (navigator.clipboard) navigator.clipboard.writeText(url).catch(() => {});
  } catch (e) { showMessage(`Could not make a link: ${e.message || e}`); }
}
function openLink() {
  const h = location.hash;
  if (!h || h.length < 2) return;
  try {
    const s = share_decode(h);
    let recipe = {};
    try { recipe = JSON.parse(s.recipe()); } catch { recipe = {}; }
    applyRecipe(recipe);
    pushHistory(s.motion(), recipe, 'shared link');
    state.fromLink = true;
    if (recipe && typeof recipe.style_clip === 'string' && recipe.style_clip) {
      showMessage(`This motion's style came from a dropped BVH (${recipe.style_clip.slice(0, 100)}), which a link cannot carry: drop that file again to redo the transfer.`);
    }
  } catch (e) {
    showMessage(`This link could not be opened: ${e.message || e}. The studio works as usual.`);
    state.linkError = String(e.message || e);
  }
}

// ---------- import / export ----------
// The mapping report of a dropped or imported BVH, as text (what `motionlab inspect` prints).
function showReport(text, isError) {
  const box = $('reportbox');
  $('report').textContent = text;           // text only: the file is untrusted
  box.classList.toggle('error', isError);
  box.hidden = !text;
}
// `asStyle`: the file becomes the style clip of the style tasks instead of the current motion.
async function importFile(file, asStyle = false) {
  const name = String(file.name || 'file').slice(0, 100);
  try {
    if (file.size > 50e6) throw new Error('file is larger than 50 MB');
    const text = await file.text();
    const imp = import_bvh_report(text, name);
    const report = imp.report();
    const m = imp.motion();
    if (asStyle) {
      studio.set_style_clip(m, name);
      state.styleClip = name; $('style').value = '__clip__'; styleClipNote();
      state.report = report; state.importError = null;
      showReport(report.text, false);
      return;
    }
    state.report = report; state.importError = null;
    showReport(report.text, false);
    // The file's own skeleton, kept for "Export on the imported rig" (the text only: re-parsed on export).
    rig = { name, text };
    $('exportrig').disabled = false;
    $('exportrig').title = `write the current motion on ${name}'s skeleton (its joint names, offsets, channels, unit and frame rate)`;
    state.rig = name;
    source = m;
    pushHistory(m, { task: 'import', text: name }, `imported ${name}`.slice(0, 60));
  } catch (e) {
    const msg = `Could not import ${name}: ${e.message || e}`;
    state.importError = msg; state.report = null;
    showReport(msg, true);
    showMessage(msg);
  }
}
function download(name, data, type = 'text/plain') {
  const a = document.createElement('a');
  a.href = URL.createObjectURL(new Blob([data], { type }));
  a.download = name; a.click(); setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}

// ---------- viewport ----------
// The camera is the page's (orbit with the mouse, zoom with the wheel, follows the pelvis); the
// 3D viewport and the 2D fallback project with the same eye and vertical field of view (FOV_Y, from
// the module's tables like the camera's defaults).
const cam = { yaw: 0.6, pitch: 0.35, dist: 5, target: [0, 0.9, 0] };
let canvas = $('viewport');
let ctx = null;                 // Canvas 2D context (fallback only)
const view = { gpu: null, adapter: '', uploaded: -1, key: '' };

// A canvas keeps the first kind of context it gave out: each new try gets a fresh canvas.
function freshCanvas() {
  const fresh = canvas.cloneNode(false);
  canvas.replaceWith(fresh); canvas = fresh;
  if (wiredCanvas) wireCanvas();
}

async function setupViewport(skip = []) {
  const wanted = (params.get('viewport') || 'auto').toLowerCase();
  const order = (wanted === 'webgpu' || wanted === 'webgl2') ? [wanted] : wanted === '2d' ? [] : ['webgpu', 'webgl2'];
  const why = [];
  view.gpu = null; view.key = ''; view.uploaded = -1;
  for (const kind of order.filter((k) => !skip.includes(k))) {
    let pending = Promise.reject(new Error('not started'));
    pending.catch(() => {});
    try {
      // A browser can leave a WebGPU device hanging: give each backend a few seconds.
      pending = create_viewport(canvas, kind);
      let timer;
      const vp = await Promise.race([pending, new Promise((_, reject) => { timer = setTimeout(() => reject(new Error(`${kind}: no answer in 5 s`)), 5000); })]);
      clearTimeout(timer);
      if (!vp) throw new Error(`${kind}: no viewport`);
      view.gpu = vp; view.adapter = vp.adapter(); state.viewport = vp.backend(); state.viewportSamples = vp.samples();
      break;
    } catch (e) {
      why.push(String(e.message || e)); freshCanvas();
      pending.then((late) => late.free()).catch(() => {});   // one that answers after its time is dropped
    }
  }
  if (wanted === '2d') why.push('the 2D view was asked for (?viewport=2d)');
  state.viewportWhy = why.join('; ');
  if (!view.gpu) {
    ctx = canvas.getContext('2d'); view.adapter = '';
    state.viewport = '2D';
    const note = $('viewnote');
    note.textContent = `3D viewport unavailable: ${state.viewportWhy}. Showing a simple 2D view instead.`;
    note.hidden = false;
  } else if (why.length) console.info(`viewport: ${state.viewport} (${why.join('; ')})`);
  updateBadge();
}

// The browser took the device away while drawing: try the remaining backends on a fresh canvas.
let recovering = false;
async function recoverViewport() {
  if (recovering) return;
  recovering = true;
  const lostKind = state.viewport === 'WebGPU' ? 'webgpu' : 'webgl2';
  view.gpu = null; freshCanvas();
  await setupViewport(lostKind === 'webgpu' ? ['webgpu'] : ['webgpu', 'webgl2']);
  recovering = false;
}

function basis() {
  const cp = Math.cos(cam.pitch), sp = Math.sin(cam.pitch), cy = Math.cos(cam.yaw), sy = Math.sin(cam.yaw);
  const eye = [cam.target[0] + cam.dist * cp * sy, cam.target[1] + cam.dist * sp, cam.target[2] + cam.dist * cp * cy];
  const f = [cam.target[0] - eye[0], cam.target[1] - eye[1], cam.target[2] - eye[2]];
  const fl = Math.hypot(...f); f[0] /= fl; f[1] /= fl; f[2] /= fl;
  const r = [f[2], 0, -f[0]]; const rl = Math.hypot(...r); r[0] /= rl; r[2] /= rl;   // right = f × up (sign chosen for screen x)
  const u = [r[1] * f[2] - r[2] * f[1], r[2] * f[0] - r[0] * f[2], r[0] * f[1] - r[1] * f[0]];
  return { eye, f, r: [-r[0], 0, -r[2]], u: [-u[0], -u[1], -u[2]] };
}
function project(p, B) {
  const d = [p[0] - B.eye[0], p[1] - B.eye[1], p[2] - B.eye[2]];
  const z = d[0] * B.f[0] + d[1] * B.f[1] + d[2] * B.f[2];
  if (z < 0.05) return null;
  const x = d[0] * B.r[0] + d[1] * B.r[1] + d[2] * B.r[2];
  const y = d[0] * B.u[0] + d[1] * B.u[1] + d[2] * B.u[2];
  const fpx = canvas.height / (2 * Math.tan(FOV_Y / 2));
  return [canvas.width / 2 + fpx * x / z, canvas.height / 2 - fpx * y / z, z, fpx];
}
function joint(m, f, j) { const o = (f * J + j) * 3; return [m[o], m[o + 1], m[o + 2]]; }

function drawFigure(m, f, B, alpha, color) {
  const segs = [];
  for (const ch of CHAIN) for (let i = 0; i + 1 < ch.length; i++) {
    const a = joint(m, f, ch[i]), b = joint(m, f, ch[i + 1]);
    const pa = project(a, B), pb = project(b, B);
    if (pa && pb) segs.push([pa, pb, (pa[2] + pb[2]) / 2]);
  }
  segs.sort((s, t) => t[2] - s[2]);
  ctx.globalAlpha = alpha; ctx.lineCap = 'round'; ctx.strokeStyle = color;
  for (const [pa, pb, z] of segs) { ctx.lineWidth = Math.max(2, 0.07 * pa[3] / z); ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke(); }
  const head = project(joint(m, f, 15), B);
  if (head) { ctx.fillStyle = color; ctx.beginPath(); ctx.arc(head[0], head[1], Math.max(3, 0.11 * head[3] / head[2]), 0, 7); ctx.fill(); }
  ctx.globalAlpha = 1;
  state.drawn += segs.length;
}
function drawShadow(m, f, B) {
  const p = joint(m, f, 0); const c = project([p[0], 0, p[2]], B);
  if (!c) return;
  const g = ctx.createRadialGradient(c[0], c[1], 1, c[0], c[1], 0.45 * c[3] / c[2]);
  g.addColorStop(0, 'rgba(0,0,0,0.35)'); g.addColorStop(1, 'rgba(0,0,0,0)');
  ctx.fillStyle = g; ctx.save(); ctx.translate(c[0], c[1]); ctx.scale(1, 0.4); ctx.translate(-c[0], -c[1]);
  ctx.beginPath(); ctx.arc(c[0], c[1], 0.45 * c[3] / c[2], 0, 7); ctx.fill(); ctx.restore();
}
function drawGpu() {
  const vp = view.gpu;
  if (vp.is_lost()) { recoverViewport(); return; }
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(w * 560 / 900));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; vp.resize(w, h); }
  if (view.uploaded !== sceneVersion) {
    vp.set_target(current || new Float32Array(0));
    vp.set_source(sourceShown() || new Float32Array(0));
    vp.set_path(new Float32Array(path.flat()));
    vp.set_keyframes(new Uint32Array(shownKeyframes()));
    view.uploaded = sceneVersion;
  }
  vp.set_camera(cam.yaw, cam.pitch, cam.dist, cam.target[0], cam.target[1], cam.target[2]);
  const key = `${state.frame}|${cam.yaw}|${cam.pitch}|${cam.dist}|${cam.target.join(',')}|${sceneVersion}|${w}x${h}`;
  if (key !== view.key && vp.render(state.frame)) { view.key = key; state.rendered += 1; }
}

function draw() {
  // The camera follows the pelvis (not while a joint is dragged: the view holds still under the pointer).
  if (current && state.frames > 0 && !poseDrag) { const p = joint(current, state.frame, 0); cam.target = [p[0], CAM_HEIGHT, p[2]]; }
  $('framecounter').textContent = `${state.frames ? state.frame + 1 : 0} / ${state.frames}`;
  drawTrack();
  drawOverlay();
  if (view.gpu) { drawGpu(); return; }
  if (recovering) return;
  if (!ctx) return;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  state.drawn = 0;
  const B = basis();
  ctx.strokeStyle = '#b0b8bd'; ctx.lineWidth = 1;
  const cx = Math.round(cam.target[0]), cz = Math.round(cam.target[2]);
  for (let i = -8; i <= 8; i++) for (const [a, b] of [[[cx + i, 0, cz - 8], [cx + i, 0, cz + 8]], [[cx - 8, 0, cz + i], [cx + 8, 0, cz + i]]]) {
    const pa = project(a, B), pb = project(b, B);
    if (pa && pb) { ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke(); }
  }
  if (path.length > 1) {           // sketched trajectory markers
    ctx.strokeStyle = '#e65100'; ctx.lineWidth = 3; ctx.beginPath();
    path.forEach((q, i) => { const p = project([q[0], 0.01, q[1]], B); if (p) (i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])); });
    ctx.stroke();
  }
  const shownSource = sourceShown();
  if (shownSource) {
    const n = shownSource.length / 66; drawFigure(shownSource, Math.min(state.frame, n - 1), B, 0.3, '#1565c0');
  }
  if (current && state.frames > 0) {
    drawShadow(current, state.frame, B);
    drawFigure(current, state.frame, B, 1, '#c62828');
    ctx.strokeStyle = '#2e7d32'; ctx.lineWidth = 3;          // keyframe markers: crosses on the floor
    for (const k of shownKeyframes()) {
      const q = joint(current, k, 0), a = project([q[0] - 0.1, 0.01, q[2]], B), b = project([q[0] + 0.1, 0.01, q[2]], B);
      const c = project([q[0], 0.01, q[2] - 0.1], B), d = project([q[0], 0.01, q[2] + 0.1], B);
      if (a && b && c && d) { ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.moveTo(c[0], c[1]); ctx.lineTo(d[0], d[1]); ctx.stroke(); }
    }
  }
}

let last = performance.now(), acc = 0;
function tick(now) {
  const dt = (now - last) / 1000; last = now;
  if (state.playing && state.frames > 0) {
    acc += dt * FPS * parseFloat($('speed').value);
    while (acc >= 1) {
      acc -= 1; state.frame += 1;
      if (state.frame >= state.frames) state.frame = $('loop').checked ? 0 : state.frames - 1;
    }
  }
  if (state.frames > 0 && $('scrub').value != state.frame) $('scrub').value = state.frame;   // also after a key step
  draw();
  requestAnimationFrame(tick);
}

function floorPoint(ev) {
  const rect = canvas.getBoundingClientRect();
  const sx = (ev.clientX - rect.left) * canvas.width / rect.width, sy = (ev.clientY - rect.top) * canvas.height / rect.height;
  const B = basis(); const fpx = canvas.height / (2 * Math.tan(FOV_Y / 2));
  const x = (sx - canvas.width / 2) / fpx, y = -(sy - canvas.height / 2) / fpx;
  const d = [B.f[0] + x * B.r[0] + y * B.u[0], B.f[1] + x * B.r[1] + y * B.u[1], B.f[2] + x * B.r[2] + y * B.u[2]];
  if (d[1] >= -1e-6) return null;
  const t = -B.eye[1] / d[1];
  return [B.eye[0] + t * d[0], B.eye[2] + t * d[2]];
}

// The path point within 0.3 m of a floor point (-1: none).
function nearestPathPoint(p) {
  let best = -1, bd = 0.3;
  path.forEach((q, i) => { const d = Math.hypot(q[0] - p[0], q[1] - p[1]); if (d < bd) { bd = d; best = i; } });
  return best;
}
// Moves path point k by (dx, dz) and its neighbours by less (Gaussian falloff along the path).
function bendPath(k, dx, dz) {
  const s = Math.max(3, path.length / 8);
  path = path.map((q, i) => { const w = Math.exp(-0.5 * ((i - k) / s) ** 2); return [q[0] + w * dx, q[1] + w * dz]; });
  sceneVersion += 1;
}

// ---------- moving joints ----------
// With "move joints" ticked, a drag that starts on a controllable joint of the figure (within
// 22 px) moves it in the plane facing the camera at its depth; letting go sets a target there.
let poseDrag = null;     // {name, frame, depth, position}
function screenPoint(e) {
  const rect = canvas.getBoundingClientRect();
  return [(e.clientX - rect.left) * canvas.width / rect.width, (e.clientY - rect.top) * canvas.height / rect.height, canvas.width / rect.width];
}
function pickJoint(e) {
  if (!current || !state.frames) return null;
  const [sx, sy, scale] = screenPoint(e), B = basis();
  let best = null, bd = 22 * scale;
  for (const name of Object.keys(PATH_JOINTS)) {
    const p = jointShown(state.frame, name), q = project(p, B);
    if (!q) continue;
    const d = Math.hypot(q[0] - sx, q[1] - sy);
    if (d < bd) { bd = d; best = { name, frame: state.frame, depth: q[2], position: p.slice() }; }
  }
  return best;
}
function dragTo(e) {
  const [sx, sy] = screenPoint(e), B = basis(), fpx = canvas.height / (2 * Math.tan(FOV_Y / 2));
  const x = (sx - canvas.width / 2) / fpx, y = -(sy - canvas.height / 2) / fpx;
  const d = [B.f[0] + x * B.r[0] + y * B.u[0], B.f[1] + x * B.r[1] + y * B.u[1], B.f[2] + x * B.r[2] + y * B.u[2]];
  const z = poseDrag.depth;
  poseDrag.position = [B.eye[0] + z * d[0], Math.min(3, Math.max(0, B.eye[1] + z * d[1])), B.eye[2] + z * d[2]];
}
function drawOverlay() {
  const ov = $('overlay');
  if (ov.width !== canvas.width || ov.height !== canvas.height) { ov.width = canvas.width; ov.height = canvas.height; }
  ov.style.width = `${canvas.clientWidth}px`; ov.style.height = `${canvas.clientHeight}px`;
  const c = ov.getContext('2d');
  c.clearRect(0, 0, ov.width, ov.height);
  if (!current || !state.frames) return;
  const B = basis(), s = canvas.width / Math.max(1, canvas.clientWidth);
  const on = TARGET_TASKS.includes($('task').value) || $('movejoints').checked;
  for (const t of targets) {
    if (t.frame >= state.frames || (poseDrag && poseDrag.frame === t.frame && poseDrag.name === t.joint)) continue;
    const q = project(t.position, B);
    if (!q) continue;
    c.globalAlpha = on ? (t.frame === state.frame ? 1 : 0.35) : 0.2;
    c.strokeStyle = '#e65100'; c.lineWidth = 3 * s;
    c.beginPath(); c.arc(q[0], q[1], (t.frame === state.frame ? 9 : 5) * s, 0, 7); c.stroke();
    if (t.frame === state.frame) {      // from where the joint is now to its target
      const p = project(joint(current, t.frame, PATH_JOINTS[t.joint]), B);
      if (p) { c.setLineDash([4 * s, 4 * s]); c.beginPath(); c.moveTo(p[0], p[1]); c.lineTo(q[0], q[1]); c.stroke(); c.setLineDash([]); }
    }
  }
  c.globalAlpha = 1;
  if ($('movejoints').checked) {        // handles on the joints a drag can move
    for (const name of Object.keys(PATH_JOINTS)) {
      const dragging = poseDrag && poseDrag.name === name;
      const q = project(dragging ? poseDrag.position : jointShown(state.frame, name), B);
      if (!q) continue;
      c.fillStyle = dragging ? '#e65100' : 'rgba(255,255,255,0.85)'; c.strokeStyle = '#263238'; c.lineWidth = 1.5 * s;
      c.beginPath(); c.arc(q[0], q[1], 6 * s, 0, 7); c.fill(); c.stroke();
    }
  }
}

let wiredCanvas = false;
function wireCanvas() {
  wiredCanvas = true;
  let drag = null;
  // Pointer events serve mouse, pen and touch alike: with "draw path" ticked (or Shift held) a
  // drag sketches the path, else it turns the camera.
  canvas.addEventListener('pointerdown', (e) => {
    if (!e.isPrimary) return;
    const picked = !e.shiftKey && $('movejoints').checked ? pickJoint(e) : null;
    if (picked) {
      if (state.playing) $('play').click();
      poseDrag = picked; drag = 'pose';
    } else if (e.shiftKey || $('drawpath').checked) {
      const p = floorPoint(e);
      const near = p && PATH_EDIT_TASKS.includes($('task').value) ? nearestPathPoint(p) : -1;
      if (near >= 0) drag = { bend: near, last: p };             // bend the path around that point
      else { path = p ? [p] : []; pathTimes = p ? [e.timeStamp] : []; sceneVersion += 1; drag = 'sketch'; }
    } else drag = [e.clientX, e.clientY];
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener('pointercancel', () => { drag = null; poseDrag = null; });
  canvas.addEventListener('pointermove', (e) => {
    if (!e.isPrimary) return;
    if (drag === 'pose') dragTo(e);
    else if (drag === 'sketch') { const p = floorPoint(e); if (p && path.length < 4096) { path.push(p); pathTimes.push(e.timeStamp); sceneVersion += 1; } }
    else if (drag && drag.bend !== undefined) { const p = floorPoint(e); if (p) { bendPath(drag.bend, p[0] - drag.last[0], p[1] - drag.last[1]); drag.last = p; } }
    else if (drag) { cam.yaw -= (e.clientX - drag[0]) * 0.01; cam.pitch = Math.min(1.4, Math.max(0.05, cam.pitch + (e.clientY - drag[1]) * 0.01)); drag = [e.clientX, e.clientY]; }
  });
  canvas.addEventListener('pointerup', (e) => {
    if (drag === 'pose' && poseDrag) {
      dragTo(e);
      const p0 = jointShown(poseDrag.frame, poseDrag.name);
      // A click without a drag sets no target.
      if (Math.hypot(poseDrag.position[0] - p0[0], poseDrag.position[1] - p0[1], poseDrag.position[2] - p0[2]) > 0.01) setTarget(poseDrag.frame, poseDrag.name, poseDrag.position);
    }
    drag = null; poseDrag = null;
  });
  canvas.addEventListener('wheel', (e) => { e.preventDefault(); cam.dist = Math.min(30, Math.max(1.5, cam.dist * Math.exp(e.deltaY * 0.001))); }, { passive: false });
  canvas.addEventListener('dragover', (e) => e.preventDefault());
  canvas.addEventListener('drop', (e) => { e.preventDefault(); const f = e.dataTransfer.files[0]; if (f) importFile(f, takesStyleClip()); });
}

function wire() {
  $('task').addEventListener('change', () => { sceneVersion += 1; updateTaskControls(); });
  $('stylefile').addEventListener('change', (e) => { const f = e.target.files[0]; if (f) importFile(f, true); });
  $('editpath').onclick = editPath;
  // "draw path" and "move joints" are two uses of a drag on the viewport: one at a time.
  $('drawpath').addEventListener('change', (e) => {
    if (e.target.checked) $('movejoints').checked = false;
    canvas.classList.toggle('drawing', e.target.checked); canvas.classList.remove('posing');
  });
  $('movejoints').addEventListener('change', (e) => {
    if (e.target.checked) { $('drawpath').checked = false; canvas.classList.remove('drawing'); if (state.playing) $('play').click(); }
    canvas.classList.toggle('posing', e.target.checked);
  });
  $('cleartargets').addEventListener('click', clearTargets);
  $('sourceview').addEventListener('change', () => { sceneVersion += 1; });
  wireTrack();
  $('keyframes').addEventListener('input', () => { sceneVersion += 1; });
  $('bvhfile').addEventListener('change', (e) => { const f = e.target.files[0]; if (f) importFile(f); });
  $('generate').onclick = generate;
  $('cancel').onclick = () => { cancelRequested = true; };
  $('undo').onclick = undo;
  $('clearhistory').onclick = clearHistory;
  $('share').onclick = share;
  $('exportbvh').onclick = () => { try { if (current) download('motion.bvh', export_bvh(current)); } catch (e) { showMessage(String(e.message || e)); } };
  $('exportglb').onclick = () => {
    try { if (current) download('motion.glb', export_glb(current, parseInt($('glbfps').value, 10)), 'model/gltf-binary'); } catch (e) { showMessage(String(e.message || e)); }
  };
  $('exportrig').onclick = () => {
    try {
      if (!current || !rig) return;
      const out = export_on_rig(current, rig.text);
      const r = out.report();
      download(rig.name.replace(/\.bvh$/i, '') + '-motion.bvh', out.text());
      const warn = r.warnings.length ? ` (${r.warnings.join('; ')})` : '';
      $('genstatus').textContent = `written on ${rig.name}: ${r.driven.length} joints driven, ${r.kept} kept, ${r.frames} frames at ${r.fps} fps${warn}`;
    } catch (e) { showMessage(String(e.message || e)); }
  };
  $('exportjson').onclick = () => { try { if (current) download('motion.json', export_json(current)); } catch (e) { showMessage(String(e.message || e)); } };
  $('play').onclick = () => { state.playing = !state.playing; $('play').textContent = state.playing ? 'Pause' : 'Play'; };
  $('scrub').addEventListener('input', (e) => { state.frame = parseInt(e.target.value, 10) || 0; });
  $('length').addEventListener('input', (e) => { $('lengthval').textContent = `${parseFloat(e.target.value).toFixed(1)} s`; });
  // Keyboard: space plays/pauses, arrows step a frame (and pause), Home/End jump to the ends,
  // Ctrl+Z (Cmd+Z) undoes; never while typing in a field.
  document.addEventListener('keydown', (e) => {
    const typing = e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement || e.target instanceof HTMLTextAreaElement;
    if (typing) return;
    const pause = () => { if (state.playing) $('play').click(); };
    const last = Math.max(0, state.frames - 1);
    if (e.code === 'Space') { e.preventDefault(); $('play').click(); }
    else if (e.key === 'ArrowLeft' || e.key === 'ArrowRight') {
      e.preventDefault(); pause();
      state.frame = Math.min(last, Math.max(0, state.frame + (e.key === 'ArrowRight' ? 1 : -1)));
    } else if (e.key === 'Home' || e.key === 'End') { e.preventDefault(); pause(); state.frame = e.key === 'Home' ? 0 : last; }
    else if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === 'z') { e.preventDefault(); undo(); }
    else if (e.key.toLowerCase() === 'p' && $('task').value === 'inbetween') { e.preventDefault(); pinFrame(); }
    else if ((e.key === '[' || e.key === ']') && $('task').value === 'masked') { e.preventDefault(); setRangeEnd(e.key === '[' ? 'start' : 'end'); }
  });
  $('pinframe').addEventListener('click', pinFrame);
  $('rangestart').addEventListener('click', () => setRangeEnd('start'));
  $('rangeend').addEventListener('click', () => setRangeEnd('end'));
  window.addEventListener('hashchange', openLink);
}

async function main() {
  wire();
  targetNote();
  updateTaskControls();
  $('play').textContent = 'Pause';
  try {
    await init();
    readTables();
    updateTaskControls();
  } catch (e) {
    state.error = String(e.message || e);
    showMessage(`Could not start: ${state.error}`);
  }
  if (!state.error) await setupViewport();
  else { ctx = canvas.getContext('2d'); state.viewport = '2D'; updateBadge(); }
  wireCanvas();
  requestAnimationFrame(tick);
  if (state.error) return;
  try {
    await loadLibrary();
    loadHistory();
    openLink();
    await loadModel();
    registerOffline();
    // A first visit opens on a motion: the default text at the default steps (not when a link or
    // the saved history brings one, nor with ?first=none, which the browser tests use).
    if (!current && !location.hash && params.get('first') !== 'none') await generate();
  } catch (e) {
    state.error = String(e.message || e);
    showMessage(`Could not start: ${state.error}`);
  }
}

// After the first visit the page opens and generates offline: the service worker (sw.js, written
// by `motionlab studio`) keeps the page, and the model files are in the page's own cache.
// Registered once the model is loaded, so its download does not compete with the model's.
async function registerOffline() {
  state.offline = 'unavailable';
  if (!('serviceWorker' in navigator) || !/^https?:$/.test(location.protocol)) return;
  try {
    const reg = await navigator.serviceWorker.register('sw.js');
    state.offline = reg.active ? 'ready' : 'installing';
    navigator.serviceWorker.ready.then(() => { state.offline = 'ready'; });
  } catch (e) {
    state.offline = `refused: ${e.message || e}`;   // e.g. no sw.js on a static host without it
  }
}
// Test hooks (read-only state plus the two actions a test drives).
window.__studioApi = { generate, share, undo, editPath, bendPath, exportBvh: () => export_bvh(current),
  exportOnRig: () => { const o = export_on_rig(current, rig.text); return { text: o.text(), report: o.report() }; }, exportGlb: (fps) => export_glb(current, fps), current: () => current,
  path: () => path.map((q) => q.slice()),
  targets: () => targets.map((t) => ({ ...t, position: t.position.slice() })),
  // Where a joint of the figure is on the screen (CSS pixels from the viewport's corner), so a test
  // can point at it as a person would.
  pointOnScreen: (p) => { const q = project(p, basis()); const s = canvas.width / canvas.getBoundingClientRect().width; return q && [q[0] / s, q[1] / s]; },
  jointOnScreen: (name) => { const q = project(jointShown(state.frame, name), basis()); const s = canvas.width / canvas.getBoundingClientRect().width; return q && [q[0] / s, q[1] / s]; },
  recipe: () => (history[historyIndex] ? history[historyIndex].recipe : null),
  setPath: (p) => { path = p.map((q) => [Number(q[0]), Number(q[1])]); pathTimes = []; sceneVersion += 1; } };
main();

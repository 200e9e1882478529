// MotionLab Studio's service worker (`motionlab studio` writes /sw.js from this file, with
// VERSION the sha256 of the page's files and of every model manifest, so that a changed page
// installs a new worker and a second visit otherwise downloads nothing).
//
// Cache first for the page and the models' manifests; the model files themselves are kept by
// the page in its own cache under their sha256 (web/app.js, fetchCached), so they pass through.
const VERSION = '__VERSION__';
const SHELL = `motionlab-shell-${VERSION}`;
const FILES = __FILES__;

self.addEventListener('install', (event) => {
  event.waitUntil(caches.open(SHELL).then((c) => c.addAll(FILES)).then(() => self.skipWaiting()));
});

self.addEventListener('activate', (event) => {
  event.waitUntil((async () => {
    for (const name of await caches.keys()) {
      if (name.startsWith('motionlab-shell-') && name !== SHELL) await caches.delete(name);
    }
    await self.clients.claim();
  })());
});

function isModelFile(url) {
  return /\/web\/models\/[^/]+\/.+/.test(url.pathname) && !url.pathname.endsWith('/manifest.json');
}

self.addEventListener('fetch', (event) => {
  const req = event.request;
  const url = new URL(req.url);
  if (req.method !== 'GET' || url.origin !== self.location.origin || isModelFile(url)) return;
  event.respondWith((async () => {
    const cache = await caches.open(SHELL);
    // The page's own address answers with the page, whatever its query (?model=, #share links).
    const key = url.pathname === '/' || url.pathname.endsWith('/index.html') ? new URL('index.html', self.registration.scope).href : url.origin + url.pathname;
    const hit = await cache.match(key);
    if (hit) return hit;
    const res = await fetch(req);
    if (res.ok) { try { await cache.put(key, res.clone()); } catch { /* quota: not kept */ } }
    return res;
  })());
});

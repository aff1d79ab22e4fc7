import { readFileSync } from 'node:fs';
import { createHash } from 'node:crypto';
import { resolve } from 'node:path';
import { expect, test, type Page } from '@playwright/test';
import { dropFile, fixture, hook, manifestJson, MODEL_DIR, waitReady } from './helpers';

// Start-up: a repeat visit takes the graphs and the template from Cache Storage (every copy
// hashed against the manifest again), a tampered copy is refused and downloaded again, a new
// export (a new hash in the manifest) is downloaded and the old copy evicted; and the page can be
// used while the model loads. What came from where is read from the app's own counters, not timed.

const CACHE = 'facepolicy-models-v1';
const sha256 = (b: Buffer | Uint8Array) => createHash('sha256').update(b).digest('hex');

/** The model files this page's load downloaded (requests that reached the network or the route). */
function countModelRequests(page: Page): Map<string, number> {
  const seen = new Map<string, number>();
  page.on('request', (r) => {
    const path = new URL(r.url()).pathname;
    if (path.startsWith('/models/default/')) seen.set(path.slice('/models/default/'.length), (seen.get(path.slice('/models/default/'.length)) ?? 0) + 1);
  });
  return seen;
}

/** Cache keys of the model folder, with the sha256 of what each one holds. */
async function cachedEntries(page: Page): Promise<{ key: string; sha256: string }[]> {
  return page.evaluate(async (name) => {
    const cache = await caches.open(name);
    const out: { key: string; sha256: string }[] = [];
    for (const req of await cache.keys()) {
      const bytes = await (await cache.match(req))!.arrayBuffer();
      const digest = new Uint8Array(await crypto.subtle.digest('SHA-256', bytes));
      out.push({ key: req.url, sha256: Array.from(digest, (b) => b.toString(16).padStart(2, '0')).join('') });
    }
    return out;
  }, CACHE);
}

async function visit(page: Page): Promise<Map<string, number>> {
  const seen = countModelRequests(page);
  await page.goto('/');
  await waitReady(page);
  // The downloads are stored in the background: wait for them before the next visit.
  expect(await page.evaluate(() => (window as any).__facepolicy.cacheWrites())).toEqual([]);
  return seen;
}

test('a repeat visit loads the model from Cache Storage, hash-checked; a tampered copy and a new export are fetched again', async ({ browser }) => {
  test.setTimeout(300_000);
  const manifest = manifestJson();
  // Every file the model needs: its graphs (a guided model's closure detector among them), the
  // closure pose and the articulation weights where it has them, and the template.
  const files: string[] = [...Object.values(manifest.graphs as Record<string, { file: string }>).map((g) => g.file),
    ...(manifest.closure ? [manifest.closure.pose.file] : []), ...(manifest.articulation ? [manifest.articulation.weights.file] : []), manifest.template.file];
  const size = (f: string) => readFileSync(resolve(MODEL_DIR, f)).length;
  const total = files.reduce((s, f) => s + size(f), 0);
  const context = await browser.newContext();
  const page = await context.newPage();

  // First visit: everything from the network, then stored.
  const first = await visit(page);
  let h = await hook(page);
  expect(h.cache).toEqual({ available: true, rejected: [] });
  expect(h.modelBytes).toEqual({ total, fromCache: 0 });
  for (const f of ['manifest.json', ...files]) expect(first.get(f), f).toBe(1);
  expect(await page.locator('#backend').getAttribute('title')).toMatch(/Model files: downloaded, kept in this browser's cache for the next visit/);
  const stored = await cachedEntries(page);
  expect(stored.map((e) => e.sha256).sort()).toEqual(files.map((f) => manifest.files[f] ?? manifest.template.sha256).sort());

  // Second visit: only the manifest is asked for; every model byte came from the cache.
  const second = await visit(page);
  h = await hook(page);
  expect(h.modelBytes).toEqual({ total, fromCache: total });
  expect(h.cache).toEqual({ available: true, rejected: [] });
  expect([...second.keys()]).toEqual(['manifest.json']);
  expect(await page.locator('#backend').getAttribute('title')).toMatch(/Model files: from this browser's cache, hash-checked/);

  // A cached copy with other bytes under the same key: refused by its hash, downloaded again, replaced.
  const denoiser = manifest.graphs.denoiser.file;
  await page.evaluate(async ({ name, file }) => {
    const cache = await caches.open(name);
    const key = (await cache.keys()).find((r) => new URL(r.url).pathname.endsWith(`/${file}`))!;
    const good = new Uint8Array(await (await cache.match(key))!.arrayBuffer());
    good[good.length >> 1] ^= 0xff;
    await cache.put(key, new Response(good));
  }, { name: CACHE, file: denoiser });
  const third = await visit(page);
  h = await hook(page);
  expect(h.cache).toEqual({ available: true, rejected: [denoiser] });
  expect(h.modelBytes).toEqual({ total, fromCache: total - size(denoiser) });
  expect([...third.keys()].sort()).toEqual([denoiser, 'manifest.json'].sort());
  expect(h.error).toBeNull();
  expect((await cachedEntries(page)).find((e) => e.key.includes(denoiser))!.sha256).toBe(manifest.files[denoiser]);

  // A new export of the perception graph (other bytes: a second doc_string field, which the
  // protobuf reader takes instead of the first) and a manifest naming its hash.
  const perception = manifest.graphs.perception.file;
  const original = readFileSync(resolve(MODEL_DIR, perception));
  const note = Buffer.from('re-exported');
  const reexport = Buffer.concat([original, Buffer.from([0x32, note.length]), note]);
  const changed = { ...manifest, files: { ...manifest.files, [perception]: sha256(reexport) } };
  await page.route('**/models/default/manifest.json', (r) => r.fulfill({ contentType: 'application/json', body: JSON.stringify(changed) }));
  await page.route(`**/models/default/${perception}`, (r) => r.fulfill({ contentType: 'application/octet-stream', body: reexport }));
  const fourth = await visit(page);
  h = await hook(page);
  expect(h.error).toBeNull();
  expect(h.cache).toEqual({ available: true, rejected: [] }); // a new hash is a new entry, not a refused one
  expect(h.modelBytes).toEqual({ total: total + reexport.length - original.length, fromCache: total - original.length });
  expect([...fourth.keys()].sort()).toEqual(['manifest.json', perception].sort());
  const perceptionEntries = (await cachedEntries(page)).filter((e) => e.key.includes(perception));
  expect(perceptionEntries.map((e) => e.sha256)).toEqual([sha256(reexport)]); // the old export's copy was evicted
  await context.close();
});

test('without Cache Storage the model loads from the network and the page says why', async ({ browser }) => {
  const context = await browser.newContext();
  // As in a page whose Cache Storage throws (a private window, or storage refused).
  await context.addInitScript(() => {
    Object.defineProperty(CacheStorage.prototype, 'open', { value: () => Promise.reject(new DOMException('The operation is insecure.', 'SecurityError')) });
  });
  const page = await context.newPage();
  await page.goto('/');
  await waitReady(page);
  const h = await hook(page);
  expect(h.cache).toEqual({ available: false, reason: expect.stringMatching(/Cache Storage could not be opened \(SecurityError/), rejected: [] });
  expect(h.modelBytes.fromCache).toBe(0);
  expect(await page.locator('#backend').getAttribute('title')).toMatch(/Model files: downloaded, not cached: Cache Storage could not be opened/);
  await context.close();
});

test('a file dropped while the model loads plays once it is ready; the microphone button works meanwhile', async ({ browser }) => {
  test.setTimeout(180_000);
  const context = await browser.newContext();
  const page = await context.newPage();
  // Hold the denoiser's download until the file has been dropped, so the drop lands mid-load.
  let release!: () => void;
  const held = new Promise<void>((r) => { release = r; });
  // (Under heavy load the hold can outlast the app's 20 s stall limit: the app then retries, and
  // the abandoned request can no longer be continued.)
  await page.route('**/models/default/denoiser.onnx', async (r) => { await held; await r.continue().catch(() => {}); });
  await page.goto('/');
  await expect(page.locator('#load-progress')).toBeVisible();
  await expect(page.locator('#mic')).toBeEnabled();
  await dropFile(page, fixture('speech_22k.wav'));
  await expect(page.locator('#source')).toHaveText('speech_22k.wav · plays once the model has loaded');
  expect((await hook(page)).ready).toBe(false);
  release();
  await waitReady(page);
  await page.waitForFunction(() => (window as any).__facepolicy.framesReceived > 0, null, { timeout: 120_000 });
  const h = await hook(page);
  expect(h.decoded?.description).toMatch(/22050 Hz/);
  expect(h.error).toBeNull();
  await context.close();
});

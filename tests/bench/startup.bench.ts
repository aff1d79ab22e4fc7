import { test, type Page } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { dropFile, fixture, hook, waitReady } from '../e2e/helpers';
import { bench, budget, f, instrument, stats, table, writeSection } from './lib';

// Start-up: a fresh browser context each time (empty cache), page navigation -> model ready
// (downloaded, sha256-checked, template parsed, sessions created and warmed up) -> first frame;
// then a repeat visit in the same context (graphs and template from Cache Storage, hash-checked).

test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: chromiumArgs } });

const RUNS = 3;

interface Resource { name: string; transfer: number; encoded: number; decoded: number; start: number; end: number; worker?: boolean }
interface Visit {
  domContentLoadedMs: number; readyMs: number; loadMs: { fetchAndVerify: number; template: number; backend: number } | null;
  /** Model bytes the app took from Cache Storage, of all it loaded. */
  modelBytes: { total: number; fromCache: number };
  /** When the inference worker's own fetch of onnxruntime's wasm started and ended, and the demo's early fetch of it (ms after navigation). */
  wasmFetch: { start: number; end: number } | null;
  wasmPrefetch: { start: number; end: number } | null;
  firstFrameAfterDropMs: number; firstStepMs: number; playingAfterDropMs: number;
  modelTransferBytes: number; modelBodyBytes: number; allTransferBytes: number; wasmTransferBytes: number; resources: Resource[];
}

async function measureVisit(page: Page): Promise<Visit> {
  await instrument(page);
  await page.goto('/');
  await waitReady(page, 300_000);
  const t = await page.evaluate(() => {
    const nav = performance.getEntriesByType('navigation')[0] as PerformanceNavigationTiming;
    return { domContentLoaded: nav.domContentLoadedEventEnd, origin: performance.timeOrigin };
  });
  const resources: Resource[] = [];
  // Start and end on the page's clock (ms after navigation), whichever global's timeline an entry is on.
  const grab = (pageOrigin: number) => performance.getEntriesByType('resource').map((e) => {
    const r = e as PerformanceResourceTiming, shift = performance.timeOrigin - pageOrigin;
    return { name: new URL(r.name).pathname, transfer: r.transferSize, encoded: r.encodedBodySize, decoded: r.decodedBodySize, start: r.startTime + shift, end: r.responseEnd + shift };
  });
  resources.push(...(await page.evaluate(grab, t.origin)));
  // The inference worker fetches onnxruntime's wasm itself: its own resource timeline.
  // (onnxruntime's pthread workers may be blocked in a wait: give each a moment, then move on.)
  const none = (ms: number) => new Promise<Resource[]>((done) => setTimeout(() => done([]), ms));
  for (const w of page.workers()) {
    const own = await Promise.race([w.evaluate(grab, t.origin).catch(() => []), none(3000)]);
    resources.push(...own.map((r) => ({ ...r, worker: true })));
  }
  const h = await hook(page);
  await dropFile(page, fixture('speech_22k.wav'));
  await page.waitForFunction(() => (window as any).__bench.firstFrameAt > 0, null, { timeout: 120_000 });
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'playing', null, { timeout: 120_000 });
  const playingAt = await page.evaluate(() => performance.now());
  const b = await bench(page);
  // The downloads are stored in Cache Storage in the background: the next visit must find them.
  await page.evaluate(() => (window as any).__facepolicy.cacheWrites());
  const sum = (pick: (r: Resource) => boolean, key: 'transfer' | 'encoded') => resources.filter(pick).reduce((a, r) => a + r[key], 0);
  const isModel = (r: Resource) => r.name.includes('/models/');
  const ortWasm = (r: Resource) => r.name.endsWith('.wasm') && r.name.includes('ort-wasm');
  const span = (r: Resource | undefined) => (r ? { start: r.start, end: r.end } : null);
  return {
    domContentLoadedMs: t.domContentLoaded, readyMs: b.readyAt, loadMs: h.loadMs, modelBytes: h.modelBytes,
    wasmFetch: span(resources.find((r) => ortWasm(r) && r.worker)), wasmPrefetch: span(resources.find((r) => ortWasm(r) && !r.worker)),
    firstFrameAfterDropMs: b.firstFrameAt - b.dropAt, firstStepMs: b.steps[0]?.stepMs ?? NaN, playingAfterDropMs: playingAt - b.dropAt,
    modelTransferBytes: sum(isModel, 'transfer'), modelBodyBytes: sum(isModel, 'encoded'),
    allTransferBytes: sum(() => true, 'transfer'), wasmTransferBytes: sum((r) => r.name.endsWith('.wasm'), 'transfer'),
    resources,
  };
}

test('cold start, repeat visit and bytes transferred', async ({ browser }) => {
  test.setTimeout(15 * 60_000);
  const baseURL = test.info().project.use.baseURL!;
  const runs: { cold: Visit; repeat: Visit }[] = [];
  for (let i = 0; i < RUNS; i++) {
    const context = await browser.newContext({ baseURL });
    const cold = await measureVisit(await context.newPage());
    const repeat = await measureVisit(await context.newPage()); // same context: its Cache Storage and HTTP cache
    await context.close();
    runs.push({ cold, repeat });
  }
  const mb = (x: number) => f(x / 1e6, 1);
  const rows = (['cold', 'repeat'] as const).map((kind) => {
    const med = (pick: (r: Visit) => number) => stats(runs.map((r) => pick(r[kind]))).p50;
    return {
      kind, ready: med((r) => r.readyMs),
      cells: [kind === 'cold' ? 'first visit (empty cache)' : 'repeat visit (same browser)',
        f(med((r) => r.domContentLoadedMs), 0), f(med((r) => r.readyMs), 0),
        `${f(med((r) => r.loadMs?.fetchAndVerify ?? NaN), 0)} / ${f(med((r) => r.loadMs?.template ?? NaN), 0)} / ${f(med((r) => r.loadMs?.backend ?? NaN), 0)}`,
        `${f(med((r) => r.wasmFetch?.start ?? NaN), 0)}–${f(med((r) => r.wasmFetch?.end ?? NaN), 0)} (${f(med((r) => r.wasmPrefetch?.start ?? NaN), 0)}–${f(med((r) => r.wasmPrefetch?.end ?? NaN), 0)})`,
        `${f(med((r) => r.firstFrameAfterDropMs), 0)} (${f(med((r) => r.firstStepMs), 0)})`, f(med((r) => r.playingAfterDropMs), 0),
        `${mb(med((r) => r.modelBytes.fromCache))} of ${mb(med((r) => r.modelBytes.total))}`,
        `${mb(med((r) => r.modelTransferBytes))} (${mb(med((r) => r.modelBodyBytes))})`, mb(med((r) => r.wasmTransferBytes)), mb(med((r) => r.allTransferBytes))],
    };
  });
  const text = [
    `${RUNS} runs, each in a fresh browser context: a first visit (no cache), then a repeat visit in the same context; localhost; medians. The model counts as ready when the app reports it (face shown, WASM sessions created and warmed up).`,
    '',
    table(['visit', 'navigation → DOMContentLoaded ms', 'navigation → model ready ms', 'of which: model files + sha256 / template / sessions + warm-up', 'onnxruntime wasm: the worker\'s fetch (the page\'s early fetch), ms after navigation', 'file dropped → first model frame ms (of which the first step)', 'file dropped → playback (first animated frame) ms', 'model MB from Cache Storage', 'model files transferred MB (body)', 'onnxruntime wasm transferred MB', 'everything transferred MB'],
      rows.map((r) => r.cells)),
    '',
    budget('first visit ≤ 2.5 s on localhost (navigation → model ready)', `${f(rows[0].ready / 1000, 2)} s`, rows[0].ready <= 2500),
    budget('repeat visit ≤ 1.0 s on localhost (navigation → model ready)', `${f(rows[1].ready / 1000, 2)} s`, rows[1].ready <= 1000),
  ].join('\n');
  writeSection('1-cold-start', 'Start-up: first and repeat visit', text, runs);
});

import { test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { dropFile, fixture, hook, waitReady } from '../e2e/helpers';
import { bench, budget, f, instrument, stats, table, writeSection } from './lib';

// Cold start: a fresh browser context each time (empty cache), page navigation -> model ready
// (downloaded, sha256-checked, template parsed, sessions created and warmed up) -> first frame.

test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: chromiumArgs } });

const RUNS = 3;

interface Resource { name: string; transfer: number; encoded: number; decoded: number }
interface ColdRun {
  domContentLoadedMs: number; readyMs: number; loadMs: { fetchAndVerify: number; template: number; backend: number } | null;
  firstFrameAfterDropMs: number; firstStepMs: number; playingAfterDropMs: number;
  modelTransferBytes: number; modelBodyBytes: number; allTransferBytes: number; wasmTransferBytes: number; resources: Resource[];
}

test('cold start and bytes transferred', async ({ browser }) => {
  test.setTimeout(15 * 60_000);
  const baseURL = test.info().project.use.baseURL!;
  const runs: ColdRun[] = [];
  for (let i = 0; i < RUNS; i++) {
    const context = await browser.newContext({ baseURL });
    const page = await context.newPage();
    await instrument(page);
    await page.goto('/');
    await waitReady(page, 300_000);
    const t = await page.evaluate(() => {
      const nav = performance.getEntriesByType('navigation')[0] as PerformanceNavigationTiming;
      return { domContentLoaded: nav.domContentLoadedEventEnd, load: nav.loadEventEnd };
    });
    const resources: Resource[] = [];
    const grab = () => performance.getEntriesByType('resource').map((e) => {
      const r = e as PerformanceResourceTiming;
      return { name: new URL(r.name).pathname, transfer: r.transferSize, encoded: r.encodedBodySize, decoded: r.decodedBodySize };
    });
    resources.push(...(await page.evaluate(grab)));
    // The inference worker fetches onnxruntime's wasm itself: its own resource timeline.
    // (onnxruntime's pthread workers may be blocked in a wait: give each a moment, then move on.)
    const none = (ms: number) => new Promise<Resource[]>((done) => setTimeout(() => done([]), ms));
    for (const w of page.workers()) resources.push(...(await Promise.race([w.evaluate(grab).catch(() => []), none(3000)])));
    const h = await hook(page);
    await dropFile(page, fixture('speech_22k.wav'));
    await page.waitForFunction(() => (window as any).__bench.firstFrameAt > 0, null, { timeout: 120_000 });
    await page.waitForFunction(() => (window as any).__facepolicy.state === 'playing', null, { timeout: 120_000 });
    const playingAt = await page.evaluate(() => performance.now());
    const b = await bench(page);
    const dropAt = b.dropAt;
    await context.close();
    const sum = (pick: (r: Resource) => boolean, key: keyof Omit<Resource, 'name'>) => resources.filter(pick).reduce((a, r) => a + r[key], 0);
    const isModel = (r: Resource) => r.name.includes('/models/');
    runs.push({
      domContentLoadedMs: t.domContentLoaded, readyMs: b.readyAt, loadMs: h.loadMs,
      firstFrameAfterDropMs: b.firstFrameAt - dropAt, firstStepMs: b.steps[0]?.stepMs ?? NaN, playingAfterDropMs: playingAt - dropAt,
      modelTransferBytes: sum(isModel, 'transfer'), modelBodyBytes: sum(isModel, 'encoded'),
      allTransferBytes: sum(() => true, 'transfer'), wasmTransferBytes: sum((r) => r.name.endsWith('.wasm'), 'transfer'),
      resources,
    });
  }
  const med = (pick: (r: ColdRun) => number) => stats(runs.map(pick)).p50;
  const mb = (x: number) => f(x / 1e6, 1);
  const text = [
    `${RUNS} cold starts, each in a fresh browser context (no cache), localhost; medians. The model counts as ready when the app reports it (face shown, WASM sessions created and warmed up).`,
    '',
    table(['navigation → DOMContentLoaded ms', 'navigation → model ready ms', 'of which: fetch + sha256 / template / sessions + warm-up', 'file dropped → first model frame ms (of which the first step)', 'file dropped → playback (first animated frame) ms'],
      [[f(med((r) => r.domContentLoadedMs), 0), f(med((r) => r.readyMs), 0),
        `${f(med((r) => r.loadMs?.fetchAndVerify ?? NaN), 0)} / ${f(med((r) => r.loadMs?.template ?? NaN), 0)} / ${f(med((r) => r.loadMs?.backend ?? NaN), 0)}`,
        `${f(med((r) => r.firstFrameAfterDropMs), 0)} (${f(med((r) => r.firstStepMs), 0)})`, f(med((r) => r.playingAfterDropMs), 0)]]),
    '',
    table(['model files transferred MB (body)', 'onnxruntime wasm MB', 'everything MB'],
      [[`${mb(med((r) => r.modelTransferBytes))} (${mb(med((r) => r.modelBodyBytes))})`, mb(med((r) => r.wasmTransferBytes)), mb(med((r) => r.allTransferBytes))]]),
    '',
    budget('cold start ≤ 3 s on localhost (navigation → model ready)', `${f(med((r) => r.readyMs) / 1000, 2)} s`, med((r) => r.readyMs) <= 3000),
  ].join('\n');
  writeSection('1-cold-start', 'Cold start', text, runs);
});

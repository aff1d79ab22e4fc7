import { test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { fakeDevice, waitReady } from '../e2e/helpers';
import { browserRssMiB, budget, f, instrument, manifest, table, writeSection } from './lib';

// Memory over a long fake-microphone session (BENCH_MEMORY_MINUTES, default 10): the page's JS
// heap, the browser's own measurement of the page and its workers (wasm memory included), and
// the resident memory of all the browser's processes.

const MINUTES = Number(process.env.BENCH_MEMORY_MINUTES ?? 10);
const WARMUP_S = 30; // the first sample is taken once the stream runs steadily
const EVERY_S = Math.max(5, Math.min(30, (MINUTES * 60) / 20));

test.use({
  launchOptions: {
    executablePath: '/usr/bin/chromium',
    args: [...chromiumArgs, ...fakeDevice, '--use-fake-ui-for-media-stream', '--enable-precise-memory-info', '--enable-blink-features=ForceEagerMeasureMemory'],
  },
});

interface Sample { s: number; jsHeapMiB: number; jsHeapBeforeGcMiB: number; uaMemoryMiB?: number; workersMiB?: number; browserRssMiB: number; framesReceived: number }

test('memory over a long microphone session', async ({ page }) => {
  if (!(MINUTES > 0)) throw new Error(`BENCH_MEMORY_MINUTES must be a positive number of minutes, not "${process.env.BENCH_MEMORY_MINUTES}"`);
  test.setTimeout((MINUTES * 60 + WARMUP_S + 300) * 1000);
  await instrument(page);
  await page.goto('/');
  await waitReady(page, 300_000);
  await page.locator('#mic').click();
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'mic', null, { timeout: 60_000 });
  await page.waitForTimeout(WARMUP_S * 1000);
  const samples: Sample[] = [];
  const cdp = await page.context().newCDPSession(page);
  const t0 = Date.now();
  for (;;) {
    const s = (Date.now() - t0) / 1000;
    const heapBeforeGc = await page.evaluate(() => {
      // Records that only the test hook and this bench keep (not the app) are dropped first.
      const h = (window as any).__facepolicy, b = (window as any).__bench;
      h.trace.length = 0; h.steps.length = 0; h.frameOpenings = []; b.steps.length = 0; b.longTasks.length = 0;
      return (performance as any).memory?.usedJSHeapSize as number | undefined;
    });
    // What is still alive, not what the collector has yet to reclaim.
    await cdp.send('HeapProfiler.collectGarbage');
    const m = await page.evaluate(async () => {
      const h = (window as any).__facepolicy;
      const heap = (performance as any).memory?.usedJSHeapSize as number | undefined;
      let ua: { bytes: number; breakdown: { bytes: number; attribution: { scope: string }[] }[] } | undefined;
      try { ua = await (performance as any).measureUserAgentSpecificMemory?.(); } catch { /* needs cross-origin isolation */ }
      const workers = ua?.breakdown.filter((x) => x.attribution.some((a) => a.scope === 'DedicatedWorkerGlobalScope')).reduce((a, x) => a + x.bytes, 0);
      return { heap, ua: ua?.bytes, workers, frames: h.framesReceived as number, error: h.error };
    });
    if (m.error) throw new Error(`the microphone session failed: ${JSON.stringify(m.error)}`);
    if (m.heap === undefined) throw new Error('performance.memory is missing: Chromium needs --enable-precise-memory-info');
    const mib = (x?: number) => (x === undefined ? undefined : x / 2 ** 20);
    samples.push({ s, jsHeapMiB: mib(m.heap)!, jsHeapBeforeGcMiB: mib(heapBeforeGc)!, uaMemoryMiB: mib(m.ua), workersMiB: mib(m.workers), browserRssMiB: browserRssMiB(), framesReceived: m.frames });
    if (s >= MINUTES * 60) break;
    await page.waitForTimeout(Math.min(EVERY_S, MINUTES * 60 - s) * 1000);
  }
  await page.locator('#mic').click();
  const first = samples[0], last = samples[samples.length - 1];
  const middle = samples[Math.floor(samples.length / 2)];
  const growth = (pick: (x: Sample) => number | undefined, from = first) => {
    const a = pick(from), b = pick(last);
    return a === undefined || b === undefined ? undefined : (100 * (b - a)) / a;
  };
  const peak = (pick: (x: Sample) => number | undefined) => Math.max(...samples.map((x) => pick(x) ?? NaN));
  const rows = ([['page JS heap after a forced GC (performance.memory)', (x: Sample) => x.jsHeapMiB],
    ['page JS heap before it (garbage included)', (x: Sample) => x.jsHeapBeforeGcMiB],
    ['page + workers, wasm included (measureUserAgentSpecificMemory)', (x: Sample) => x.uaMemoryMiB],
    ['of which dedicated workers', (x: Sample) => x.workersMiB],
    ['all browser processes, resident', (x: Sample) => x.browserRssMiB]] as [string, (x: Sample) => number | undefined][])
    .map(([what, pick]) => [what, f(pick(first)), f(pick(middle)), f(pick(last)), f(peak(pick)),
      pick(first) === undefined ? 'not available' : `${f(growth(pick), 1)} %`, pick(first) === undefined ? '' : `${f(growth(pick, middle), 1)} %`]);
  const steps = (last.framesReceived - first.framesReceived) / manifest.windows.n_act;
  const text = [
    `Fake microphone (the espeak-ng sentence, looped) for ${f(last.s / 60, 1)} min after ${WARMUP_S} s of warm-up; ${samples.length} samples, every ${EVERY_S} s; ${f(steps, 0)} policy steps meanwhile. MiB.`,
    '',
    table(['memory', 'first', `at ${f(middle.s / 60, 1)} min`, 'last', 'peak', 'growth first → last', 'growth over the second half'], rows),
    '',
    budget(`memory growth < 10 % over ${f(last.s / 60, 1)} minutes`, `JS heap (live) ${f(growth((x) => x.jsHeapMiB), 1)} %, page + workers ${f(growth((x) => x.uaMemoryMiB), 1)} %, browser processes ${f(growth((x) => x.browserRssMiB), 1)} %`,
      [growth((x) => x.jsHeapMiB), growth((x) => x.uaMemoryMiB), growth((x) => x.browserRssMiB)].every((g) => g === undefined || g < 10)),
  ].join('\n');
  writeSection('6-memory', `Memory over a ${MINUTES}-minute microphone session`, text, samples);
});

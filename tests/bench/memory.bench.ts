import { closeSync, mkdirSync, openSync, ftruncateSync, writeSync } from 'node:fs';
import { createServer, type Server } from 'node:http';
import type { AddressInfo } from 'node:net';
import { resolve } from 'node:path';
import { test, type CDPSession, type Page } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { dropFile, fakeDevice, fixture, waitReady } from '../e2e/helpers';
import { BENCH_FIXTURES, browserRssMiB, budget, f, instrument, manifest, table, writeSection } from './lib';

// Memory, two ways. (1) Through hostile inputs: a WAV far over the audio cap and a fake graph far
// over the download cap (announced by its Content-Length, and one that only says so by arriving)
// must be refused before they are buffered, so that memory stays within 1.5x of the idle page; and
// repeated plays of one file must not grow it. (2) Over a long fake-microphone session
// (BENCH_MEMORY_MINUTES, default 10): the page's JS heap, the browser's own measurement of the
// page and its workers (wasm memory included), and the resident memory of all the browser's
// processes. Part (1) fails the bench when a bar is missed; part (2) reports its growth.

const MINUTES = Number(process.env.BENCH_MEMORY_MINUTES ?? 10);
const PLAYS = Number(process.env.BENCH_MEMORY_PLAYS ?? 12);
const WARMUP_S = 30; // the first sample is taken once the stream runs steadily
const EVERY_S = Math.max(5, Math.min(30, (MINUTES * 60) / 20));
/** The bar: memory through the oversized inputs within this factor of the idle page's. */
const IDLE_FACTOR = 1.5;
/** Repeated plays: the page and its workers after the last play within this of after the first. */
const PLAY_GROWTH = 0.1;
/** What the hostile inputs claim to be (the sizes of the report). */
const HUGE_WAV_BYTES = 346e6;
const FAKE_GRAPH_BYTES = 1.5e9;

test.use({
  // No trace: it would record the page into the very memory measured here.
  trace: 'off',
  launchOptions: {
    executablePath: '/usr/bin/chromium',
    args: [...chromiumArgs, ...fakeDevice, '--use-fake-ui-for-media-stream', '--enable-precise-memory-info', '--enable-blink-features=ForceEagerMeasureMemory'],
  },
});

interface Sample { s: number; jsHeapMiB: number; jsHeapBeforeGcMiB: number; uaMemoryMiB?: number; workersMiB?: number; browserRssMiB: number; framesReceived: number }

const mib = (x?: number) => (x === undefined ? undefined : x / 2 ** 20);

/** One memory sample of the page: what is alive after a forced GC, and the browser's processes. */
async function sample(page: Page, cdp: CDPSession, s: number): Promise<Sample> {
  const heapBeforeGc = await page.evaluate(() => {
    // Records that only the test hook and this bench keep (not the app) are dropped first.
    const h = (window as any).__facepolicy, b = (window as any).__bench;
    if (h) { h.trace.length = 0; h.steps.length = 0; h.frameOpenings = []; }
    if (b) { b.steps.length = 0; b.longTasks.length = 0; }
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
    return { heap, ua: ua?.bytes, workers, frames: (h?.framesReceived ?? 0) as number };
  });
  if (m.heap === undefined) throw new Error('performance.memory is missing: Chromium needs --enable-precise-memory-info');
  return { s, jsHeapMiB: mib(m.heap)!, jsHeapBeforeGcMiB: mib(heapBeforeGc)!, uaMemoryMiB: mib(m.ua), workersMiB: mib(m.workers), browserRssMiB: browserRssMiB(), framesReceived: m.frames };
}

/** The largest resident memory of the browser's processes while `during` runs (polled every 100 ms). */
async function peakRss<T>(during: () => Promise<T>): Promise<{ result: T; peakMiB: number }> {
  let peakMiB = browserRssMiB();
  const timer = setInterval(() => { peakMiB = Math.max(peakMiB, browserRssMiB()); }, 100);
  try {
    const result = await during();
    return { result, peakMiB: Math.max(peakMiB, browserRssMiB()) };
  } finally {
    clearInterval(timer);
  }
}

/** A WAV whose header promises `bytes` of 16-bit mono audio, written sparse (no disk, no memory). */
function hugeWav(path: string, bytes: number): string {
  const h = Buffer.alloc(44);
  h.write('RIFF', 0); h.writeUInt32LE(bytes - 8, 4); h.write('WAVE', 8);
  h.write('fmt ', 12); h.writeUInt32LE(16, 16); h.writeUInt16LE(1, 20); h.writeUInt16LE(1, 22);
  h.writeUInt32LE(48000, 24); h.writeUInt32LE(96000, 28); h.writeUInt16LE(2, 32); h.writeUInt16LE(16, 34);
  h.write('data', 36); h.writeUInt32LE(bytes - 44, 40);
  mkdirSync(resolve(path, '..'), { recursive: true });
  const fd = openSync(path, 'w');
  try { writeSync(fd, h); ftruncateSync(fd, bytes); } finally { closeSync(fd); }
  return path;
}

/**
 * A server of fake graphs: FAKE_GRAPH_BYTES of zeros made as they are sent, with or without a
 * Content-Length (?length=0: the size shows only as the bytes arrive). It stops when the browser
 * hangs up; `sent` says how much went out.
 */
async function fakeGraphServer(): Promise<{ url: string; sent: () => number; close: () => Promise<void> }> {
  let sent = 0;
  const chunk = Buffer.alloc(1 << 20);
  const server: Server = createServer((req, res) => {
    const withLength = !req.url?.includes('length=0');
    res.writeHead(200, {
      'Content-Type': 'application/octet-stream',
      'Cross-Origin-Resource-Policy': 'cross-origin',
      'Access-Control-Allow-Origin': '*',
      ...(withLength ? { 'Content-Length': String(FAKE_GRAPH_BYTES) } : {}),
    });
    let left = FAKE_GRAPH_BYTES;
    const pump = () => {
      while (left > 0 && !res.destroyed) {
        const n = Math.min(left, chunk.length);
        left -= n;
        sent += n;
        if (!res.write(n === chunk.length ? chunk : chunk.subarray(0, n))) { res.once('drain', pump); return; }
      }
      if (left <= 0) res.end();
    };
    res.on('close', () => { left = 0; });
    pump();
  });
  await new Promise<void>((ok) => server.listen(0, '127.0.0.1', ok));
  const { port } = server.address() as AddressInfo;
  return { url: `http://127.0.0.1:${port}/fake.onnx`, sent: () => sent, close: () => new Promise((ok) => { server.closeAllConnections(); server.close(() => ok()); }) };
}

async function messageCode(page: Page, timeout: number): Promise<{ code: string | null; text: string }> {
  await page.waitForFunction(() => !!document.querySelector('#message')?.getAttribute('data-code'), null, { timeout });
  return page.evaluate(() => ({ code: document.querySelector('#message')!.getAttribute('data-code'), text: document.querySelector('#message')!.textContent ?? '' }));
}

async function waitPlayed(page: Page): Promise<void> {
  await page.waitForFunction(() => ['ended', 'idle'].includes((window as any).__facepolicy.state) && (window as any).__facepolicy.framesReceived > 0, null, { timeout: 5 * 60_000 });
  const err = await page.evaluate(() => (window as any).__facepolicy.error);
  if (err) throw new Error(`a play failed: ${JSON.stringify(err)}`);
}

test('memory through oversized inputs and repeated plays', async ({ page, browser }) => {
  if (!(PLAYS >= 2)) throw new Error(`BENCH_MEMORY_PLAYS must be at least 2, not "${process.env.BENCH_MEMORY_PLAYS}"`);
  test.setTimeout((10 + PLAYS) * 60_000);
  await instrument(page);
  await page.goto('/');
  await waitReady(page, 300_000);
  const cdp = await page.context().newCDPSession(page);
  const t0 = Date.now();
  const now = () => (Date.now() - t0) / 1000;
  const idle = await sample(page, cdp, now());

  interface Case { what: string; expected: string; code: string | null; message: string; peakRssMiB: number; after?: Sample; sentMiB?: number }
  const cases: Case[] = [];

  // A WAV over the audio cap, through the file picker (the browser reads the file, the test does not).
  const wav = hugeWav(resolve(BENCH_FIXTURES, 'huge.wav'), HUGE_WAV_BYTES);
  {
    const { result, peakMiB } = await peakRss(async () => {
      await page.locator('#file').setInputFiles(wav);
      return messageCode(page, 120_000);
    });
    cases.push({ what: `a ${f(HUGE_WAV_BYTES / 1e6, 0)} MB WAV (file picker)`, expected: 'audio-too-large', code: result.code, message: result.text, peakRssMiB: peakMiB, after: await sample(page, cdp, now()) });
  }

  // Repeated plays of one file: the page and its workers after each, after a GC.
  const plays: Sample[] = [];
  for (let i = 0; i < PLAYS; i++) {
    await dropFile(page, fixture('speech_48k.wav'));
    await waitPlayed(page);
    plays.push(await sample(page, cdp, now()));
  }
  const idleAfterPlays = plays[plays.length - 1];
  await page.close();

  // Fake graphs over the download cap, each in a fresh context (an empty cache, so the graph is
  // fetched): the manifest is the real one, the denoiser's bytes come from the fake server.
  const fake = await fakeGraphServer();
  try {
    for (const withLength of [true, false]) {
      const context = await browser.newContext({ baseURL: test.info().project.use.baseURL });
      const p = await context.newPage();
      const before = fake.sent();
      await p.route(`**/models/default/${manifest.graphs.denoiser.file}`, (route) => route.continue({ url: `${fake.url}?length=${withLength ? 1 : 0}` }));
      const { result, peakMiB } = await peakRss(async () => {
        await p.goto('/');
        return messageCode(p, 300_000);
      });
      const c = await context.newCDPSession(p);
      cases.push({
        what: `a ${f(FAKE_GRAPH_BYTES / 1e9, 1)} GB fake ${manifest.graphs.denoiser.file}, ${withLength ? 'its Content-Length says so' : 'no Content-Length (refused as the bytes arrive)'}`,
        expected: 'file-too-large', code: result.code, message: result.text, peakRssMiB: peakMiB, after: await sample(p, c, now()), sentMiB: (fake.sent() - before) / 2 ** 20,
      });
      await context.close();
    }
  } finally {
    await fake.close();
  }

  const limit = (x: number | undefined) => (x === undefined ? undefined : IDLE_FACTOR * x);
  const caseRows = cases.map((c) => [c.what, c.code === c.expected ? c.code : `**${c.code ?? 'no error'}** (expected ${c.expected})`, f(c.peakRssMiB), f(c.peakRssMiB / idle.browserRssMiB, 2),
    f(c.after?.uaMemoryMiB), c.after?.uaMemoryMiB === undefined || idle.uaMemoryMiB === undefined ? '—' : f(c.after.uaMemoryMiB / idle.uaMemoryMiB, 2), c.sentMiB === undefined ? '—' : f(c.sentMiB, 1)]);
  const playGrowth = (pick: (x: Sample) => number | undefined) => {
    const a = pick(plays[0]), b = pick(plays[plays.length - 1]);
    return a === undefined || b === undefined ? undefined : (b - a) / a;
  };
  const playRows = ([['page JS heap after a forced GC', (x: Sample) => x.jsHeapMiB], ['page + workers, wasm included', (x: Sample) => x.uaMemoryMiB],
    ['all browser processes, resident', (x: Sample) => x.browserRssMiB]] as [string, (x: Sample) => number | undefined][])
    .map(([what, pick]) => [what, f(pick(idle)), f(pick(plays[0])), f(Math.max(...plays.map((x) => pick(x) ?? NaN))), f(pick(idleAfterPlays)), `${f(100 * (playGrowth(pick) ?? NaN), 1)} %`]);

  const verdicts: [string, boolean][] = [];
  for (const c of cases) {
    const refused = c.code === c.expected;
    const rssOk = c.peakRssMiB <= limit(idle.browserRssMiB)!;
    const uaOk = c.after?.uaMemoryMiB === undefined || idle.uaMemoryMiB === undefined || c.after.uaMemoryMiB <= limit(idle.uaMemoryMiB)!;
    verdicts.push([budget(`${c.what}: refused (${c.expected}), memory ≤ ${IDLE_FACTOR}× idle`,
      `${c.code ?? 'no error'}; browser processes peak ${f(c.peakRssMiB)} MiB against ${f(limit(idle.browserRssMiB))}; page + workers after ${f(c.after?.uaMemoryMiB)} MiB against ${f(limit(idle.uaMemoryMiB))}`, refused && rssOk && uaOk), refused && rssOk && uaOk]);
  }
  const g = playGrowth((x) => x.uaMemoryMiB) ?? playGrowth((x) => x.jsHeapMiB)!;
  verdicts.push([budget(`${PLAYS} plays: page + workers grow < ${100 * PLAY_GROWTH} % from the first play to the last`, `${f(100 * g, 1)} %`, g < PLAY_GROWTH), g < PLAY_GROWTH]);

  const text = [
    `Idle (model ready, nothing playing): browser processes ${f(idle.browserRssMiB)} MiB resident, page + workers ${f(idle.uaMemoryMiB)} MiB (measureUserAgentSpecificMemory), page JS heap ${f(idle.jsHeapMiB)} MiB. Peak = the largest resident memory of all the browser's processes, polled every 100 ms while the input was handled; "after" = page + workers after a forced GC once the error showed. MiB.`,
    '',
    table(['input', 'error', 'peak resident', '× idle', 'page + workers after', '× idle', 'fake bytes sent (MiB)'], caseRows),
    '',
    `${PLAYS} plays of the espeak-ng sentence (${'speech_48k.wav'}), each sampled after a forced GC once it ended:`,
    '',
    table(['memory', 'idle', 'after play 1', 'peak', `after play ${PLAYS}`, 'growth play 1 → last'], playRows),
    '',
    ...verdicts.map(([line]) => line),
  ].join('\n');
  writeSection('6-memory-limits', 'Memory through oversized inputs and repeated plays', text, { idle, cases, plays });
  const missed = verdicts.filter(([, ok]) => !ok).map(([line]) => line);
  if (missed.length) throw new Error(`memory bars missed:\n${missed.join('\n')}`);
});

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
    samples.push(await sample(page, cdp, s));
    const error = await page.evaluate(() => (window as any).__facepolicy.error);
    if (error) throw new Error(`the microphone session failed: ${JSON.stringify(error)}`);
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

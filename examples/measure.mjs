#!/usr/bin/env node
/**
 * What sharing one worker costs: the example page (strict CSP, cross-origin isolated) in headless
 * Chromium, one face playing a file alone, then two faces playing files at once. Prints a table
 * and writes bench-results/embed.json.
 *
 *   npm run build:lib && node examples/measure.mjs [--runs 2]
 *
 * Needs the test fixtures (bash tests/fixtures/make-fixtures.sh) and Debian's Chromium.
 */
import { chromium } from '@playwright/test';
import { mkdirSync, writeFileSync } from 'node:fs';
import { cpus, loadavg } from 'node:os';
import { resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { serve } from './serve.mjs';

const root = resolve(fileURLToPath(import.meta.url), '../..');
const args = process.argv.slice(2);
const runs = Number(args[args.indexOf('--runs') + 1]) || 2;
const { server, url } = await serve({ port: 0, mounts: { '/fixtures/': resolve(root, 'build/test-fixtures') } });
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM_PATH ?? '/usr/bin/chromium',
  args: ['--no-sandbox', '--disable-quic', '--no-first-run', '--autoplay-policy=no-user-gesture-required'],
});

const median = (xs) => { const s = [...xs].sort((a, b) => a - b); return s.length ? s[s.length >> 1] : NaN; };

try {
  const page = await browser.newPage({ viewport: { width: 1100, height: 520 } });
  const t0 = Date.now();
  await page.goto(`${url}/examples/two-faces/`);
  await page.waitForFunction(() => window.faces?.a.player?.ready && window.faces?.b.player?.ready, null, { timeout: 120_000 });
  const readyMs = Date.now() - t0;
  const play = (ids) => page.evaluate(async (ids) => {
    const src = { a: '/fixtures/speech_22k.wav', b: '/fixtures/speech_48k.wav' };
    const steps = [];
    // Both faces share one client: its frames messages carry every stream's step time.
    const off = window.faces.a.player['client'].addListener({ frames: (e) => steps.push({ ms: e.stepMs, rtf: e.realTimeFactor }) });
    const t = performance.now();
    const ends = await Promise.all(ids.map(async (id) => {
      const face = window.faces[id];
      const ended = new Promise((ok) => face.addEventListener('end', (e) => ok(e.detail), { once: true }));
      await face.playUrl(src[id]);
      return ended;
    }));
    off();
    return { steps, wallMs: performance.now() - t, stalls: ends.reduce((n, e) => n + e.stalls, 0) };
  }, ids);
  const rows = [];
  for (const ids of [['a'], ['a', 'b']]) {
    for (let r = 0; r < runs; r++) {
      const res = await play(ids);
      rows.push({ faces: ids.length, run: r + 1, steps: res.steps.length, stepMs: median(res.steps.map((s) => s.ms)), rtf: median(res.steps.map((s) => s.rtf)), wallMs: res.wallMs, stalls: res.stalls });
    }
  }
  const result = { date: new Date().toISOString(), cores: cpus().length, load: loadavg()[0], readyMs, rows };
  console.log(`two faces ready ${readyMs} ms after navigation (one model download, one worker); load average ${result.load.toFixed(1)} on ${result.cores} cores`);
  console.log('| faces | run | steps | median step (ms) | median RTF per step | wall (ms) for 5.7 s of audio | stalls |');
  console.log('|---|---|---|---|---|---|---|');
  for (const r of rows) console.log(`| ${r.faces} | ${r.run} | ${r.steps} | ${r.stepMs.toFixed(0)} | ${r.rtf.toFixed(2)} | ${r.wallMs.toFixed(0)} | ${r.stalls} |`);
  mkdirSync(resolve(root, 'bench-results'), { recursive: true });
  writeFileSync(resolve(root, 'bench-results/embed.json'), JSON.stringify(result, null, 2));
} finally {
  await browser.close();
  server.close();
}

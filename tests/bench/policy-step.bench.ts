import { mkdirSync, writeFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { dropFile, fixture, hook, manifestJson, waitReady } from '../e2e/helpers';

// Wall time of whole policy steps (audio encoder + perception + K denoiser calls + inverse +
// accumulate) in the inference worker, in headless Chromium, streaming a 5.8 s espeak-ng file.
// WebGPU here is SwiftShader (software): timed once at K = 1 for completeness, not for speed.

const manifest = manifestJson();
const stepSeconds = manifest.windows.n_act / manifest.fps;
const rows: string[] = [];
const loads: string[] = [];
const results: unknown[] = [];

function stats(ms: number[]) {
  const s = [...ms].sort((a, b) => a - b);
  const q = (p: number) => s[Math.min(s.length - 1, Math.floor(p * s.length))];
  return { n: s.length, median: q(0.5), p90: q(0.9), min: s[0] };
}

test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: [...chromiumArgs, ...(process.env.BENCH_WEBGPU ? ['--enable-unsafe-webgpu'] : [])] } });

const configs: { backend: string; threads: number; k: number }[] = process.env.BENCH_WEBGPU
  ? [{ backend: 'webgpu', threads: 1, k: 1 }]
  : [1, 2].flatMap((threads) => [1, 2, 4, 8].map((k) => ({ backend: 'wasm', threads, k })));

test('policy step timings', async ({ page }) => {
  for (const c of configs) {
    await page.goto(`/?backend=${c.backend}&threads=${c.threads}`);
    await waitReady(page, 300_000);
    await page.locator('#steps').fill(String(c.k));
    await dropFile(page, fixture('speech_22k.wav'));
    await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 600_000 });
    const h = await hook(page);
    const s = stats(h.steps.slice(1).map((x) => x.ms)); // the first step includes ramp-up
    const load = h.loadMs!;
    loads.push(`| ${h.backend?.backend} | ${h.backend?.threads} | ${load.fetchAndVerify.toFixed(0)} | ${load.template.toFixed(0)} | ${load.backend.toFixed(0)} |`);
    const row = { ...c, load, backendInUse: h.backend?.backend, threadsInUse: h.backend?.threads, ...s, rtf: s.median / 1000 / stepSeconds, stalls: h.stalls };
    results.push(row);
    rows.push(`| ${row.backendInUse} | ${row.threadsInUse} | ${c.k} | ${s.n} | ${s.median.toFixed(1)} | ${s.p90.toFixed(1)} | ${s.min.toFixed(1)} | ${row.rtf.toFixed(2)} | ${h.stalls} |`);
  }
  const table = [
    `policy step, ${manifest.name} (${manifest.vertex_count} vertices, N_act ${manifest.windows.n_act} = ${(stepSeconds * 1000).toFixed(0)} ms of audio per step)`,
    '| backend | threads | K | steps | median ms | p90 ms | min ms | RTF (median) | playback stalls |',
    '|---|---|---|---|---|---|---|---|---|',
    ...rows,
    '',
    'model load (ms): download + sha256 of graphs and template, template parse, sessions + warm-up run',
    '| backend | threads | fetch + verify | template | sessions + warm-up |',
    '|---|---|---|---|---|',
    ...loads,
  ].join('\n');
  console.log(`\n${table}\n`);
  const out = resolve(import.meta.dirname, '../../bench-results');
  mkdirSync(out, { recursive: true });
  writeFileSync(resolve(out, `web-policy-step${process.env.BENCH_WEBGPU ? '-webgpu' : ''}.json`), JSON.stringify(results, null, 2));
  writeFileSync(resolve(out, `web-policy-step${process.env.BENCH_WEBGPU ? '-webgpu' : ''}.md`), `${table}\n`);
});

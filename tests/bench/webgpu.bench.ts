import { resolve } from 'node:path';
import { test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { waitReady } from '../e2e/helpers';
import { BENCH_FIXTURES, instrument, STEP_COUNTS, writeSection } from './lib';
import { stepTable, timeSteps, type WebRun } from './steps';

// WebGPU speed, only on a hardware adapter: Chromium's software adapter (SwiftShader) runs the
// model correctly but far slower than WASM, so timing it would say nothing about a GPU.

test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: [...chromiumArgs, '--enable-unsafe-webgpu'] } });

interface Adapter { vendor: string; architecture: string; device: string; description: string; fallback: boolean }

test('policy step on WebGPU', async ({ page }) => {
  await page.route('**/__bench/blank.html', (r) => r.fulfill({ body: '<!doctype html><title>bench</title>', contentType: 'text/html' }));
  await page.goto('/__bench/blank.html');
  const adapter: Adapter | null = await page.evaluate(async () => {
    const a = await navigator.gpu?.requestAdapter({ powerPreference: 'high-performance' });
    if (!a) return null;
    const i = a.info;
    return { vendor: i.vendor, architecture: i.architecture, device: i.device, description: i.description, fallback: Boolean((i as { isFallbackAdapter?: boolean }).isFallbackAdapter ?? (a as { isFallbackAdapter?: boolean }).isFallbackAdapter) };
  });
  const name = adapter ? [adapter.vendor, adapter.architecture, adapter.device, adapter.description].filter(Boolean).join(' ') : 'none';
  const software = !adapter || adapter.fallback || /swiftshader|llvmpipe|lavapipe|software|microsoft basic/i.test(name) || adapter.vendor.toLowerCase() === 'google';
  if (software) {
    writeSection('2b-webgpu', 'Policy step on WebGPU', `no hardware WebGPU adapter: skipped (adapter found: ${name}${adapter?.fallback ? ', a fallback adapter' : ''})`, { adapter, skipped: true });
    return;
  }
  await instrument(page);
  await page.goto('/?backend=webgpu');
  await waitReady(page, 300_000);
  const info = await page.evaluate(() => (window as any).__facepolicy.backend);
  if (info.backend !== 'webgpu') throw new Error(`the app fell back to ${info.backend} on adapter ${name}: ${info.fallbackReason}`);
  const runs: WebRun[] = [];
  for (const k of STEP_COUNTS) runs.push({ backend: 'webgpu', threads: 1, k, adapter: name, ...(await timeSteps(page, k, resolve(BENCH_FIXTURES, 'speech_x2_48k.wav'))) });
  writeSection('2b-webgpu', `Policy step on WebGPU (${name})`, stepTable(runs), { adapter, runs });
});

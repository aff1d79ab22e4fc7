import { expect, test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { dropFile, fixture, hook, manifestJson, waitReady } from './helpers';

// SwiftShader's software WebGPU adapter: correct but 60-100x slower than WASM, so these tests
// check correctness and the fallback, never speed, and keep the work small.
test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: [...chromiumArgs, '--enable-unsafe-webgpu'] } });
test.setTimeout(240_000);

test('on a WebGPU adapter the golden run passes, and a lost device falls back to WASM mid-stream', async ({ page }) => {
  await page.goto('/');
  await waitReady(page, 180_000);
  let h = await hook(page);
  expect(h.backend?.backend).toBe('webgpu');
  await expect(page.locator('#backend')).toHaveText('WebGPU');

  const result = await page.evaluate(() => (window as any).__facepolicy.selfTest());
  expect(result.error).toBeUndefined();
  expect(result.backend.backend).toBe('webgpu');
  expect(result.maxError).toBeLessThanOrEqual(result.tolerance);

  // Stream a file (one DDIM step: software WebGPU is slow), lose the GPU after the first policy
  // step: the face carries on from where it was.
  await page.locator('#steps').fill('1');
  await dropFile(page, fixture('speech_22k.wav'));
  await page.waitForFunction(() => (window as any).__facepolicy.framesReceived > 0, null, { timeout: 120_000 });
  const before = await hook(page);
  expect(before.backend?.backend).toBe('webgpu');
  await page.evaluate(() => (window as any).__facepolicy.loseGpuDevice());
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'webgpu-lost', { timeout: 60_000 });
  await expect(page.locator('#message')).toContainText('continuing on WASM');
  await expect(page.locator('#backend')).toHaveText(/^WASM/);
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 120_000 });
  h = await hook(page);
  expect(h.error).toBeNull();
  expect(h.backend?.backend).toBe('wasm');
  expect(h.backend?.fallbackReason).toMatch(/WebGPU/);
  // Every frame of the file arrived, counted from the same stream: nothing restarted at frame 1.
  expect(h.framesReceived).toBeGreaterThanOrEqual(Math.ceil(h.decoded!.seconds * h.fps));
  const nAct = manifestJson().windows.n_act;
  expect(h.steps.length).toBe(Math.ceil((h.framesReceived - 1) / nAct));
});

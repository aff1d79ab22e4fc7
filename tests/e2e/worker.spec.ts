import { expect, test, type Page } from '@playwright/test';
import { dropFile, fixture, hook, waitReady } from './helpers';

// A dead or hung inference worker is reported, restarted, and the next file plays.
test.use({ viewport: { width: 800, height: 500 } });

const speech = fixture('speech_22k.wav');

/** Drops the file and waits until the model's frames are arriving. */
async function playing(page: Page): Promise<void> {
  await dropFile(page, speech);
  await page.waitForFunction(() => (window as any).__facepolicy.framesReceived > 16, null, { timeout: 90_000 });
}

/** The next file plays to its end, every frame of it. */
async function nextFilePlays(page: Page): Promise<void> {
  await dropFile(page, speech);
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 120_000 });
  const h = await hook(page);
  expect(h.error).toBeNull();
  expect(h.framesReceived).toBeGreaterThanOrEqual(Math.ceil(5.74 * h.fps));
}

test('a worker that crashes mid-file is reported within 2 s, restarted, and the next file plays', async ({ page }) => {
  await page.goto('/');
  await waitReady(page);
  await playing(page);
  // The time from the fault to the error event, measured in the page.
  const ms = await page.evaluate(() => new Promise<number>((resolve) => {
    const h = (window as any).__facepolicy;
    const t0 = performance.now();
    const poll = setInterval(() => { if (h.error) { clearInterval(poll); resolve(performance.now() - t0); } }, 10);
    h.crashWorker('throw');
  }));
  const h = await hook(page);
  expect(h.error?.code).toBe('worker-died');
  expect(h.error?.message).toMatch(/^Playing speech_22k\.wav stopped: The face's inference worker crashed \(.*test crash.*\)\. The face was restarted: play the file again/);
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'worker-died');
  expect(h.state).toBe('idle');
  expect(ms).toBeLessThan(2000);
  await nextFilePlays(page);
});

test('a worker that goes silent (closed itself) counts as hung, is restarted, and the next file plays', async ({ page }) => {
  // A short deadline for this test only (default 30 s); the worker answers pings every second.
  await page.goto('/?workerHangMs=6000');
  await waitReady(page);
  await playing(page);
  await page.evaluate(() => (window as any).__facepolicy.crashWorker('close'));
  await page.waitForFunction(() => (window as any).__facepolicy.error, null, { timeout: 60_000 });
  const h = await hook(page);
  expect(h.error?.code).toBe('worker-hung');
  expect(h.error?.message).toMatch(/^Playing speech_22k\.wav stopped: The face's inference worker stopped answering \(nothing for 6 s\)\. The face was restarted/);
  expect(h.state).toBe('idle');
  await nextFilePlays(page);
});

import { expect, test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { fakeDevice, hook, waitReady } from './helpers';

// Chromium's fake capture device plays the espeak-ng sentence (looped) as the microphone.
test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: [...chromiumArgs, ...fakeDevice, '--use-fake-ui-for-media-stream'] } });

test.use({ viewport: { width: 800, height: 500 } });

test.describe('fake microphone (espeak-ng speech)', () => {
  test('drives the face live, and stops', async ({ page }) => {
    await page.goto('/');
    await waitReady(page);
    await page.locator('#mic').click();
    await expect(page.locator('#mic')).toHaveText('Stop microphone');
    // Three seconds of the looping sentence: steps arrive continuously and the mouth moves.
    await page.waitForFunction(() => (window as any).__facepolicy.framesReceived > 3 * 30, null, { timeout: 60_000 });
    const h = await hook(page);
    expect(h.state).toBe('mic');
    expect(h.error).toBeNull();
    const openings = h.trace.map((p) => p.opening);
    const range = Math.max(...openings) - Math.min(...openings);
    expect(range).toBeGreaterThan(0.5e-3); // half a millimetre or more of lip motion
    expect(h.micLatency).toBeGreaterThan(0.2); // at least the model's look-ahead
    // How far behind it runs depends on the machine's load: `npm run bench` measures it. Here only
    // a pipeline that keeps falling behind (audio piling up unprocessed) is caught.
    expect(h.micLatency).toBeLessThan(10);
    await expect(page.locator('#source')).toContainText('ms behind');
    await page.locator('#face').screenshot({ path: test.info().outputPath('mic-face.png') });
    await page.locator('#mic').click();
    await expect(page.locator('#mic')).toHaveText('Start microphone');
    const received = (await hook(page)).framesReceived;
    await page.waitForTimeout(1000);
    expect((await hook(page)).framesReceived).toBeLessThanOrEqual(received + 8);
  });
});


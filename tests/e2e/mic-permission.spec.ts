import { expect, test } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { fakeDevice, waitReady } from './helpers';

// A capture device exists, but nobody answers the permission prompt: headless Chromium denies it.
test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: [...chromiumArgs, ...fakeDevice] } });

test('denied microphone permission says how to allow it', async ({ page }) => {
  await page.goto('/');
  await waitReady(page);
  await page.locator('#mic').click();
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'mic-permission');
  await expect(page.locator('#message')).toContainText('Microphone access was denied');
});

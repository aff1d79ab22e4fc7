import { defineConfig } from '@playwright/test';
import base from '../../playwright.config';

// Timings, not tests: run with `npm run bench:web`, never as part of `npm test`.
export default defineConfig({
  ...base,
  testDir: '.',
  testMatch: '*.bench.ts',
  globalSetup: '../e2e/global-setup.ts',
  timeout: 600_000,
  outputDir: '../../bench-results/playwright',
});

import { resolve } from 'node:path';
import { defineConfig } from '@playwright/test';
import base from '../../playwright.config';

const PORT = 4175;
export const BENCH_DIST = 'build/bench-dist';

// Benchmarks, not tests: `npm run bench` (never part of `npm test`). One browser at a time, on
// its own port, so that a test server elsewhere cannot be picked up by mistake.
export default defineConfig({
  ...base,
  testDir: '.',
  testMatch: '*.bench.ts',
  globalSetup: './setup.ts',
  globalTeardown: './report.ts',
  timeout: 30 * 60_000,
  retries: 0,
  outputDir: '../../bench-results/playwright',
  use: { ...base.use, baseURL: `http://127.0.0.1:${PORT}` },
  webServer: {
    ...base.webServer,
    // A build folder of its own: the tests' builds into dist/ cannot swap files under a running bench.
    command: `npx vite build --logLevel warn --outDir ${BENCH_DIST} --emptyOutDir && npx vite preview --outDir ${BENCH_DIST} --port ${PORT} --strictPort --host 127.0.0.1`,
    url: `http://127.0.0.1:${PORT}/`,
    cwd: resolve(import.meta.dirname, '../..'),
    reuseExistingServer: false,
  } as NonNullable<typeof base.webServer>,
});

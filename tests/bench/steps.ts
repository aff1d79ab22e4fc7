import type { Page } from '@playwright/test';
import { dropFile } from '../e2e/helpers';
import { bench, f, manifest, stats, stepSeconds, table, type Stats } from './lib';

const SKIP = 2; // the first steps include ramp-up (first-run allocations)

/** One backend / thread count / K: whole steps and their parts (ms), as the worker times them. */
export interface WebRun {
  /** threads: what the worker runs with; asked: what the page asked for (?threads=); reason: the worker's why. */
  backend: string; threads: number; k: number; adapter?: string; asked?: number; threadsReason?: string;
  step: Stats; rtfP50: number; rtfP95: number;
  parts: { audioEncoder: Stats; perception: Stats; denoiser: Stats; denoiserCall: Stats; other: Stats };
}

/** Streams the file at K DDIM steps on an app page that is ready, and splits the step times. */
export async function timeSteps(page: Page, k: number, file: string): Promise<Omit<WebRun, 'backend' | 'threads' | 'k'>> {
  await page.evaluate(() => { (window as any).__bench.steps.length = 0; });
  await page.locator('#steps').fill(String(k));
  await dropFile(page, file);
  await page.waitForFunction(() => ['ended', 'idle'].includes((window as any).__facepolicy.state) && (window as any).__bench.steps.length > 0, null, { timeout: 20 * 60_000 });
  const err = await page.evaluate(() => (window as any).__facepolicy.error);
  if (err) throw new Error(`streaming failed: ${JSON.stringify(err)}`);
  const steps = (await bench(page)).steps.slice(SKIP);
  const parts = steps.map((s) => s.parts).filter((p) => p !== undefined);
  const step = stats(steps.map((s) => s.stepMs));
  return {
    step, rtfP50: stepSeconds / (step.p50 / 1000), rtfP95: stepSeconds / (step.p95 / 1000),
    parts: {
      audioEncoder: stats(parts.map((p) => p.audioEncoderMs)),
      perception: stats(parts.map((p) => p.perceptionMs)),
      denoiser: stats(parts.map((p) => p.denoiserMs)),
      denoiserCall: stats(parts.flatMap((p) => p.denoiserCallMs)),
      other: stats(parts.map((p) => p.otherMs)),
    },
  };
}

export function stepTable(runs: WebRun[]): string {
  const def = manifest.scheduler.ddim_steps;
  const reasons = [...new Set(runs.map((r) => r.threadsReason).filter((x): x is string => !!x))];
  return [
    table(
      ['backend', 'threads asked → used', 'K', 'steps', 'step p50 ms', 'step p95 ms', 'audio enc. p50 (p95)', 'perception p50', `denoiser ×K p50 (per call)`, 'rest: JS and waiting p50 (p95)', 'RTF at p50', 'RTF at p95'],
      runs.map((r) => [
        r.backend, `${r.asked ?? '?'} → ${r.threads}${r.threadsReason ? ` [${reasons.indexOf(r.threadsReason) + 1}]` : ''}`, r.k === def ? `${r.k} (default)` : r.k, r.step.n, f(r.step.p50), f(r.step.p95),
        `${f(r.parts.audioEncoder.p50)} (${f(r.parts.audioEncoder.p95)})`, f(r.parts.perception.p50),
        `${f(r.parts.denoiser.p50)} (${f(r.parts.denoiserCall.p50)})`, `${f(r.parts.other.p50)} (${f(r.parts.other.p95)})`, f(r.rtfP50, 2), f(r.rtfP95, 2),
      ]),
    ),
    ...(reasons.length ? ['', ...reasons.map((x, i) => `[${i + 1}] ${x}`)] : []),
  ].join('\n');
}

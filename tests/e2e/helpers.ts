import { readFileSync } from 'node:fs';
import { basename, resolve } from 'node:path';
import type { Page } from '@playwright/test';
import type { TestHook } from '../../src/demo/test-hook';

export const FIXTURES = resolve(import.meta.dirname, '../../build/test-fixtures');
export const fixture = (name: string) => resolve(FIXTURES, name);

/** The default model folder the server serves (FACEPOLICY_MODELS_DIR moves it, as in vite.config.ts). */
export const MODEL_DIR = resolve(import.meta.dirname, '../..', process.env.FACEPOLICY_MODELS_DIR ?? 'models', 'default');
export const manifestJson = () => JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8'));

/** Chromium flags for a fake capture device that plays the espeak-ng sentence as the microphone. */
export const fakeDevice = ['--use-fake-device-for-media-stream', `--use-file-for-fake-audio-capture=${fixture('speech_48k.wav')}`];

/** The plain data of window.__facepolicy, as the tests read it. */
export type Hook = Omit<TestHook, 'selfTest' | 'loseGpuDevice' | 'crashWorker' | 'vertices' | 'reset' | 'onDisplayed' | 'onSampled'>;

export async function hook(page: Page): Promise<Hook> {
  return page.evaluate(() => {
    const h = (window as unknown as { __facepolicy: Hook & { vertices(): number[] } }).__facepolicy;
    return JSON.parse(JSON.stringify(h));
  });
}

export async function waitReady(page: Page, timeout = 90_000): Promise<void> {
  await page.waitForFunction(() => {
    const h = (window as unknown as { __facepolicy?: Hook }).__facepolicy;
    return h?.ready || h?.error;
  }, null, { timeout });
  const h = await hook(page);
  if (!h.ready) throw new Error(`the app did not load: ${JSON.stringify(h.error)}`);
}

/** Drops a file on the drop zone the way a user's drag-and-drop does (a real drop event). */
export async function dropFile(page: Page, path: string): Promise<void> {
  const bytes = [...readFileSync(path)];
  const name = basename(path);
  const dataTransfer = await page.evaluateHandle(({ bytes, name }) => {
    const dt = new DataTransfer();
    dt.items.add(new File([new Uint8Array(bytes)], name));
    return dt;
  }, { bytes, name });
  await page.locator('#drop').dispatchEvent('drop', { dataTransfer });
}

/** Mono samples and rate of a 16-bit PCM WAV fixture (the ones sox/espeak-ng write). */
export function readPcm16(path: string): { rate: number; samples: Float32Array } {
  const b = readFileSync(path);
  let o = 12;
  let rate = 0, channels = 1;
  while (o + 8 <= b.length) {
    const id = b.toString('ascii', o, o + 4), size = b.readUInt32LE(o + 4);
    if (id === 'fmt ') { channels = b.readUInt16LE(o + 10); rate = b.readUInt32LE(o + 12); }
    if (id === 'data') {
      const n = Math.floor(size / 2 / channels);
      const s = new Float32Array(n);
      for (let i = 0; i < n; i++) s[i] = b.readInt16LE(o + 8 + i * 2 * channels) / 32768;
      return { rate, samples: s };
    }
    o += 8 + size + (size & 1);
  }
  throw new Error(`${path}: no data chunk`);
}

/** RMS loudness of the audio around time t (a 1/fps window). */
export function envelopeAt(audio: { rate: number; samples: Float32Array }, t: number, fps = 30): number {
  const half = Math.round(audio.rate / fps / 2);
  const c = Math.round(t * audio.rate);
  let s = 0, n = 0;
  for (let i = Math.max(0, c - half); i < Math.min(audio.samples.length, c + half); i++) { s += audio.samples[i] ** 2; n++; }
  return n ? Math.sqrt(s / n) : 0;
}

export function pearson(a: number[], b: number[]): number {
  const n = a.length;
  const ma = a.reduce((s, x) => s + x, 0) / n, mb = b.reduce((s, x) => s + x, 0) / n;
  let num = 0, da = 0, db = 0;
  for (let i = 0; i < n; i++) { num += (a[i] - ma) * (b[i] - mb); da += (a[i] - ma) ** 2; db += (b[i] - mb) ** 2; }
  return num / Math.sqrt(da * db || 1);
}

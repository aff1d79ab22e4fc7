import { execFileSync } from 'node:child_process';
import { mkdirSync, readdirSync, readFileSync, statSync, writeFileSync } from 'node:fs';
import { resolve } from 'node:path';
import type { Page } from '@playwright/test';
import { validateManifest } from '../../src/core/manifest';
import { manifestJson, MODEL_DIR } from '../e2e/helpers';

export { MODEL_DIR };
export const ROOT = resolve(import.meta.dirname, '../..');
export const OUT = resolve(ROOT, 'bench-results');
/** One JSON file per section while the run goes; the teardown merges them into bench-<date>.json. */
export const PARTS = resolve(OUT, 'parts');
export const BENCH_FIXTURES = resolve(OUT, 'fixtures');
export const manifest = validateManifest(manifestJson(), 'manifest.json'); // contract v2's names, whichever version
/** Seconds of animation one policy step makes (N_act frames). */
export const stepSeconds = manifest.windows.n_act / manifest.fps;
/**
 * The DDIM step counts the issue asks for, plus the manifest's default; BENCH_STEP_COUNTS
 * ("1,2", or "default") measures fewer.
 */
export const STEP_COUNTS = listFromEnv('BENCH_STEP_COUNTS', [2, 4, 8, manifest.scheduler.ddim_steps], { default: manifest.scheduler.ddim_steps });

/** A comma-separated list of positive integers from the environment, or the fallback. */
export function listFromEnv(name: string, fallback: number[], words: Record<string, number> = {}): number[] {
  const raw = process.env[name];
  const list = raw === undefined || raw.trim() === '' ? fallback : raw.split(',').map((x) => words[x.trim()] ?? Number(x));
  if (list.some((x) => !Number.isInteger(x) || x < 1)) throw new Error(`${name} must be a comma-separated list of positive integers${Object.keys(words).length ? ` or ${Object.keys(words).join(', ')}` : ''}, not "${raw}"`);
  return [...new Set(list)].sort((a, b) => a - b);
}

export interface Stats { n: number; p50: number; p95: number; min: number; max: number; mean: number }

export function stats(xs: number[]): Stats {
  if (xs.length === 0) return { n: 0, p50: NaN, p95: NaN, min: NaN, max: NaN, mean: NaN };
  const s = [...xs].sort((a, b) => a - b);
  // Linear interpolation between order statistics, as numpy.percentile does.
  const q = (p: number) => {
    const x = p * (s.length - 1), i = Math.floor(x);
    return i + 1 < s.length ? s[i] + (x - i) * (s[i + 1] - s[i]) : s[i];
  };
  return { n: s.length, p50: q(0.5), p95: q(0.95), min: s[0], max: s[s.length - 1], mean: s.reduce((a, b) => a + b, 0) / s.length };
}

export const f = (x: number | undefined, digits = 1) => (x === undefined || !Number.isFinite(x) ? '—' : x.toFixed(digits));

export function table(head: string[], rows: (string | number)[][]): string {
  return [`| ${head.join(' | ')} |`, `|${head.map(() => '---').join('|')}|`, ...rows.map((r) => `| ${r.join(' | ')} |`)].join('\n');
}

/** A section's result: printed now, and kept for the run's JSON and the summary the teardown prints. */
export function writeSection(name: string, title: string, text: string, data: unknown): void {
  mkdirSync(PARTS, { recursive: true });
  writeFileSync(resolve(PARTS, `${name}.json`), JSON.stringify({ name, title, text, data }, null, 1));
  console.log(`\n## ${title}\n\n${text}\n`);
}

/** The sections this run has written so far (by name), older files left out. */
export function readSections(): { name: string; title: string; text: string; data: unknown }[] {
  const since = Number(process.env.BENCH_RUN_START ?? 0);
  let files: string[] = [];
  try { files = readdirSync(PARTS).filter((n) => n.endsWith('.json') && statSync(resolve(PARTS, n)).mtimeMs >= since).sort(); } catch { /* none yet */ }
  return files.map((n) => JSON.parse(readFileSync(resolve(PARTS, n), 'utf8')));
}

/** Native onnxruntime (Python) on the same model, through training/facepolicy/evaluate/benchmark.py. */
export function nativeBenchmark(threads: number, steps: number[]): NativeResult {
  const python = resolve(ROOT, '.venv/bin/python');
  const out = execFileSync(python, ['-m', 'facepolicy.evaluate.benchmark', MODEL_DIR, '--json', '--threads', String(threads), '--ddim-steps', ...steps.map(String)], { cwd: ROOT, encoding: 'utf8', maxBuffer: 1 << 24 });
  return JSON.parse(out) as NativeResult;
}

export interface NativeResult {
  runtime: string;
  threads: number;
  parts: Record<'audio_encoder' | 'perception' | 'denoiser_call', { p50: number; p95: number }>;
  steps: { k: number; p50: number; p95: number; rtf: number }[];
  flops: { per_graph: Record<string, { total: number; by_op: Record<string, number> }>; per_step: Record<string, number> };
  matmul: { m: number; k: number; n: number; threads: number; ms_p50: number; gflops: number }[];
}

/** What the bench records in the page, next to window.__facepolicy (see instrument()). */
export interface BenchRecord {
  steps: { t: number; stream: number; first: number; stepMs: number; parts?: import('../../src/core/protocol').StepParts }[];
  longTasks: { start: number; duration: number }[];
  onsets: number[];
  /** What the capture worklet delivered: batches, peak |sample|, longest near-silence (s). */
  capture: { batches: number; peak: number; longestQuiet: number; rate: number };
  rafs: number;
  readyAt: number;
  firstFrameAt: number;
  dropAt: number;
}

/**
 * Instruments a page before its scripts run, from the outside only: a listener on the inference
 * worker's messages (the per-part timing of each 'frames' message), the main thread's long tasks,
 * animation frames, the moment the model is ready and the first model frame is on screen, and,
 * for the microphone, sound onsets in the batches the capture worklet posts (page clock).
 */
export async function instrument(page: Page): Promise<void> {
  await page.addInitScript(() => {
    const rec = { steps: [] as unknown[], longTasks: [] as unknown[], onsets: [] as number[], capture: { batches: 0, peak: 0, longestQuiet: 0, rate: 0 }, rafs: 0, readyAt: -1, firstFrameAt: -1, dropAt: -1 };
    (window as unknown as { __bench: typeof rec }).__bench = rec;
    // The moment a file lands on the page (not when the bench started handing it over).
    window.addEventListener('drop', () => { rec.dropAt = performance.now(); }, true);
    const NativeWorker = window.Worker;
    window.Worker = class extends NativeWorker {
      constructor(url: string | URL, opts?: WorkerOptions) {
        super(url, opts);
        this.addEventListener('message', (e: MessageEvent) => {
          const m = e.data;
          if (m?.type === 'frames') rec.steps.push({ t: performance.now(), stream: m.stream, first: m.first, stepMs: m.stepMs, parts: m.parts });
        });
      }
    };
    try {
      new PerformanceObserver((list) => {
        for (const e of list.getEntries()) rec.longTasks.push({ start: e.startTime, duration: e.duration });
      }).observe({ type: 'longtask', buffered: true });
    } catch { /* no Long Tasks API: the table says so */ }
    const tick = () => {
      rec.rafs++;
      const h = (window as unknown as { __facepolicy?: { ready: boolean; framesReceived: number; framesShown: number } }).__facepolicy;
      if (h?.ready && rec.readyAt < 0) rec.readyAt = performance.now();
      if (h && h.framesReceived > 0 && rec.firstFrameAt < 0) rec.firstFrameAt = performance.now();
      requestAnimationFrame(tick);
    };
    requestAnimationFrame(tick);
    // The capture worklet's batches: a sound after at least 0.4 s of near-silence is an onset.
    // Registered before the app's own handler, so it reads each batch before it is transferred on.
    const NativeNode = window.AudioWorkletNode;
    if (NativeNode) {
      window.AudioWorkletNode = class extends NativeNode {
        constructor(ctx: BaseAudioContext, name: string, opts?: AudioWorkletNodeOptions) {
          super(ctx, name, opts);
          if (name !== 'facepolicy-capture') return;
          const rate = ctx.sampleRate;
          let quiet = 0, armed = false;
          this.port.addEventListener('message', (e: MessageEvent) => {
            const x = e.data as Float32Array;
            const now = performance.now();
            const c = rec.capture;
            c.batches++;
            c.rate = rate;
            for (let i = 0; i < x.length; i++) {
              const a = Math.abs(x[i]);
              quiet = a < 0.01 ? quiet + 1 : 0;
              if (quiet >= 0.4 * rate) armed = true;
              // (the rise from silence passes through small values first: stay armed through them)
              if (armed && a > 0.05) { rec.onsets.push(now - ((x.length - i) / rate) * 1000); armed = false; }
              c.peak = Math.max(c.peak, a);
              c.longestQuiet = Math.max(c.longestQuiet, quiet / rate);
            }
          });
        }
      } as typeof AudioWorkletNode;
    }
  });
}

export async function bench(page: Page): Promise<BenchRecord> {
  return page.evaluate(() => JSON.parse(JSON.stringify((window as unknown as { __bench: unknown }).__bench)));
}

/** A 16-bit PCM mono WAV. */
export function writeWav(path: string, rate: number, samples: Float32Array): void {
  const b = Buffer.alloc(44 + samples.length * 2);
  b.write('RIFF', 0); b.writeUInt32LE(36 + samples.length * 2, 4); b.write('WAVE', 8);
  b.write('fmt ', 12); b.writeUInt32LE(16, 16); b.writeUInt16LE(1, 20); b.writeUInt16LE(1, 22);
  b.writeUInt32LE(rate, 24); b.writeUInt32LE(rate * 2, 28); b.writeUInt16LE(2, 32); b.writeUInt16LE(16, 34);
  b.write('data', 36); b.writeUInt32LE(samples.length * 2, 40);
  for (let i = 0; i < samples.length; i++) b.writeInt16LE(Math.round(Math.max(-1, Math.min(1, samples[i])) * 32767), 44 + i * 2);
  mkdirSync(resolve(path, '..'), { recursive: true });
  writeFileSync(path, b);
}

/** Sum of the resident memory (MiB) of every process below this one: the browser, all its processes. */
export function browserRssMiB(): number {
  const rows = execFileSync('ps', ['-eo', 'pid=,ppid=,rss='], { encoding: 'utf8' }).trim().split('\n').map((l) => l.trim().split(/\s+/).map(Number));
  const children = new Map<number, number[]>();
  for (const [pid, ppid] of rows) children.set(ppid, [...(children.get(ppid) ?? []), pid]);
  const rss = new Map(rows.map(([pid, , r]) => [pid, r]));
  let kib = 0;
  const stack = [...(children.get(process.pid) ?? [])];
  while (stack.length) {
    const p = stack.pop()!;
    kib += rss.get(p) ?? 0;
    stack.push(...(children.get(p) ?? []));
  }
  return kib / 1024;
}

/** A budget line of a section: what was asked, what was measured, met or missed. */
export function budget(what: string, measured: string, met: boolean): string {
  return `- budget ${what}: ${measured}, **${met ? 'met' : 'missed'}**`;
}

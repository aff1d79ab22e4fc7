import { execFileSync } from 'node:child_process';
import { loadavg } from 'node:os';
import { resolve } from 'node:path';
import fixtures from '../e2e/global-setup';
import { readPcm16 } from '../e2e/helpers';
import { BENCH_FIXTURES, ROOT, writeWav } from './lib';

/**
 * Before the run: the e2e fixtures, the MatMul graphs the browser times (written by the Python
 * benchmark, so both sides run the same graph), and the fake microphone's onset signal.
 */
export default function setup(): void {
  fixtures();
  // Sections written from now on belong to this run (another run's sections may sit beside them).
  process.env.BENCH_RUN_START = String(Date.now());
  process.env.BENCH_LOAD_START = loadavg().map((x) => x.toFixed(2)).join(' ');
  execFileSync(resolve(ROOT, '.venv/bin/python'), ['-m', 'facepolicy.evaluate.benchmark', 'unused', '--write-matmul', resolve(BENCH_FIXTURES, 'matmul')], { cwd: ROOT, stdio: 'inherit' });
  // 2 s of silence, then the first 1.2 s of the espeak-ng sentence: each loop of the fake device
  // gives one sharp speech onset after silence.
  const speech = readPcm16(resolve(ROOT, 'build/test-fixtures/speech_48k.wav'));
  const rate = speech.rate;
  const start = speech.samples.findIndex((x) => Math.abs(x) > 0.05);
  const out = new Float32Array(Math.round(3.2 * rate));
  out.set(speech.samples.subarray(start, start + Math.round(1.2 * rate)), 2 * rate);
  writeWav(resolve(BENCH_FIXTURES, 'onsets_48k.wav'), rate, out);
  // Longer files for steady streaming: the sentence twice (policy steps) and five times (main thread, A/V sync).
  for (const n of [2, 5]) {
    const rep = new Float32Array(speech.samples.length * n);
    for (let i = 0; i < n; i++) rep.set(speech.samples, i * speech.samples.length);
    writeWav(resolve(BENCH_FIXTURES, `speech_x${n}_48k.wav`), rate, rep);
  }
}

import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';

export const FIXTURES = resolve(import.meta.dirname, '../../build/test-fixtures');

export function fixture(name: string): ArrayBuffer {
  const b = readFileSync(resolve(FIXTURES, name));
  return b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer;
}

/** ffmpeg's decoding of a fixture: interleaved float32, split into channels. */
export function reference(name: string, channels: number): Float32Array[] {
  const all = new Float32Array(fixture(name.replace(/\.wav$/, '.f32')));
  const frames = all.length / channels;
  return Array.from({ length: channels }, (_, c) => {
    const ch = new Float32Array(frames);
    for (let i = 0; i < frames; i++) ch[i] = all[i * channels + c];
    return ch;
  });
}

export function maxAbsDiff(a: ArrayLike<number>, b: ArrayLike<number>): number {
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
}

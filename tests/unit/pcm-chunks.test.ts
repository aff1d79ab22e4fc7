import { describe, expect, it } from 'vitest';
import { checkSampleRate, pcmToFloat32 } from '../../src/audio/pcm';
import { FacePolicyError } from '../../src/core/errors';

function refused(fn: () => unknown): FacePolicyError {
  try { fn(); } catch (e) { if (e instanceof FacePolicyError) return e; throw e; }
  throw new Error('expected a FacePolicyError');
}

describe('PCM chunks for push()', () => {
  it('Int16 chunks are scaled to ±1, Float32 chunks are taken as they are', () => {
    const f = pcmToFloat32(new Int16Array([0, 16384, -32768, 32767]), 48000, 'push() chunk 1');
    expect(Array.from(f)).toEqual([0, 0.5, -1, 32767 / 32768]);
    const floats = new Float32Array([0.25, -0.5]);
    expect(pcmToFloat32(floats, 16000, 'push() chunk 1')).toBe(floats); // no copy
    expect(pcmToFloat32(new Int16Array(0), 16000, 'x')).toHaveLength(0);
  });

  it('a chunk of the wrong type names what it was and what to give instead', () => {
    for (const [chunk, what] of [
      [new Uint8Array(4), 'Uint8Array'], [new Float64Array(4), 'Float64Array'], [new ArrayBuffer(8), 'an ArrayBuffer'],
      [[0.1, 0.2], 'a object'], [null, 'null'], ['pcm', 'a string'],
    ] as const) {
      const e = refused(() => pcmToFloat32(chunk, 48000, 'push() chunk 3'));
      expect(e.code).toBe('audio-unsupported');
      expect(e.message).toBe(`push() chunk 3: the chunk is ${what}; give mono samples as a Float32Array (±1) or an Int16Array (16-bit PCM). For raw bytes of 16-bit little-endian PCM use new Int16Array(buffer).`);
    }
  });

  it('NaN, infinity or samples far beyond ±1 in a float chunk are refused, naming the sample', () => {
    const nan = new Float32Array(960);
    nan[17] = NaN;
    let e = refused(() => pcmToFloat32(nan, 48000, 'push() chunk 5'));
    expect(e.code).toBe('audio-corrupt');
    expect(e.message).toMatch(/^push\(\) chunk 5: sample 17 is NaN\. /);
    e = refused(() => pcmToFloat32(new Float32Array([0, -Infinity]), 48000, 'push() chunk 1'));
    expect(e.message).toMatch(/^push\(\) chunk 1: sample 1 is infinite\. /);
    e = refused(() => pcmToFloat32(new Float32Array([0.1, 16384]), 48000, 'push() chunk 2'));
    expect(e.code).toBe('audio-corrupt');
    expect(e.message).toMatch(/^push\(\) chunk 2: sample 1 is 16380, far beyond full scale .* 16-bit PCM goes in as an Int16Array/);
    expect(pcmToFloat32(new Float32Array([1.5, -2]), 48000, 'x')).toHaveLength(2); // hot, but audio
  });

  it('sample rates: finite, positive, within what browsers play', () => {
    expect(checkSampleRate(48000, 'x')).toBe(48000);
    expect(checkSampleRate(8000, 'x')).toBe(8000);
    for (const [rate, shown] of [[0, '0'], [-16000, '-16000'], [NaN, 'NaN'], [Infinity, 'Infinity'], [1e9, '1000000000'], [100, '100'], ['48000', 'a string'], [undefined, 'missing']] as const) {
      const e = refused(() => checkSampleRate(rate, 'push() chunk 1'));
      expect(e.code).toBe('audio-unsupported');
      expect(e.message).toBe(`push() chunk 1: the sample rate is ${shown}; it must be the chunk's rate in Hz, a number from 3000 to 768000 (e.g. 16000, 24000 or 48000).`);
    }
  });

  it('a chunk longer than a minute is refused (a stream comes in pieces)', () => {
    const e = refused(() => pcmToFloat32(new Int16Array(8000 * 61), 8000, 'push() chunk 1'));
    expect(e.code).toBe('audio-too-large');
    expect(e.message).toMatch(/^push\(\) chunk 1: the chunk holds 61\.0 s of audio; chunks of up to 60 s are taken\./);
  });
});

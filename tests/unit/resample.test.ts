import { describe, expect, it } from 'vitest';
import { resample, StreamingResampler } from '../../src/audio/resample';
import { parseWav } from '../../src/audio/wav';
import { fixture } from './fixtures';

const sine = (hz: number, rate: number, n: number, amp = 0.5) =>
  Float32Array.from({ length: n }, (_, i) => amp * Math.sin((2 * Math.PI * hz * i) / rate));

function rms(x: Float32Array, from = 0, to = x.length): number {
  let s = 0;
  for (let i = from; i < to; i++) s += x[i] * x[i];
  return Math.sqrt(s / (to - from));
}

describe('resampling', () => {
  it('keeps in-band tones exact (44.1 kHz -> 16 kHz)', () => {
    for (const hz of [200, 440, 3000, 6000]) {
      const y = resample(sine(hz, 44100, 44100), 44100, 16000);
      expect(y.length).toBe(16000);
      const ideal = sine(hz, 16000, 16000);
      let err = 0;
      for (let i = 400; i < 15600; i++) err = Math.max(err, Math.abs(y[i] - ideal[i]));
      expect(err, `${hz} Hz`).toBeLessThan(2e-3);
    }
  });

  it('removes content above the new Nyquist frequency instead of aliasing it', () => {
    const y = resample(sine(10000, 44100, 44100), 44100, 16000);
    expect(rms(y, 400, 15600)).toBeLessThan(1e-3); // linear interpolation leaves ~0.3 here
  });

  it('upsamples (11025 -> 16000) like sox', () => {
    const src = parseWav(fixture('pcm16_mono_11k.wav'));
    const ref = parseWav(fixture('tone_11k_to16k_sox.wav')).channels[0];
    const y = resample(src.channels[0], 11025, 16000);
    expect(Math.abs(y.length - ref.length)).toBeLessThanOrEqual(1);
    const diff = Float32Array.from({ length: ref.length - 800 }, (_, i) => y[i + 400] - ref[i + 400]);
    expect(rms(diff)).toBeLessThan(1e-3);
  });

  it.each([['speech_22k.wav', 'speech_22k_to16k_sox.wav'], ['speech_48k.wav', 'speech_48k_to16k_sox.wav']])(
    'matches sox on real speech: %s', (name, refName) => {
      const src = parseWav(fixture(name));
      const ref = parseWav(fixture(refName)).channels[0];
      const y = resample(src.channels[0], src.sampleRate, 16000);
      expect(Math.abs(y.length - ref.length)).toBeLessThanOrEqual(1);
      const n = Math.min(y.length, ref.length);
      const diff = Float32Array.from({ length: n }, (_, i) => y[i] - ref[i]);
      // Relative error: the filters differ only in their transition band.
      expect(rms(diff) / rms(ref.subarray(0, n))).toBeLessThan(0.02);
    });

  it('gives the same samples streamed in uneven chunks as in one piece', () => {
    const x = parseWav(fixture('speech_22k.wav')).channels[0];
    const whole = resample(x, 22050, 16000);
    const r = new StreamingResampler(22050, 16000);
    const parts: Float32Array[] = [];
    for (let at = 0, k = 0; at < x.length; k++) {
      const n = [1, 127, 4096, 333][k % 4];
      parts.push(r.push(x.subarray(at, at + n)));
      at += n;
    }
    parts.push(r.flush());
    const streamed = new Float32Array(parts.reduce((s, p) => s + p.length, 0));
    let o = 0;
    for (const p of parts) { streamed.set(p, o); o += p.length; }
    expect(streamed.length).toBe(whole.length);
    expect([...streamed]).toEqual([...whole]);
  });
});

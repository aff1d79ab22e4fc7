import { describe, expect, it } from 'vitest';
import { parseWav } from '../../src/audio/wav';
import { FacePolicyError } from '../../src/core/errors';
import { fixture, maxAbsDiff, reference } from './fixtures';

// name, channels, rate, what the description must say
const variants: [string, number, number, string][] = [
  ['pcm_u8_mono_8k.wav', 1, 8000, 'PCM 8-bit'],
  ['pcm16_stereo_44k.wav', 2, 44100, 'PCM 16-bit'],
  ['pcm16_mono_11k.wav', 1, 11025, 'PCM 16-bit'],
  ['pcm16_list_chunk.wav', 2, 44100, 'PCM 16-bit'],
  ['pcm24_plain_mono_48k.wav', 1, 48000, 'PCM 24-bit'],
  ['pcm24_ext_mono_48k.wav', 1, 48000, 'PCM 24-bit'],
  ['pcm32_ext_stereo_22k.wav', 2, 22050, 'PCM 32-bit'],
  ['float32_mono_16k.wav', 1, 16000, 'float 32-bit'],
  ['float32_ext_mono_16k.wav', 1, 16000, 'float 32-bit'],
  ['float64_stereo_96k.wav', 2, 96000, 'float 64-bit'],
  ['pcm16_ext_6ch_48k.wav', 6, 48000, 'PCM 16-bit'],
  ['alaw_mono_8k.wav', 1, 8000, 'A-law'],
  ['mulaw_mono_8k.wav', 1, 8000, 'mu-law'],
];

describe('parseWav decodes every WAV variant exactly as ffmpeg does', () => {
  it.each(variants)('%s', (name, channels, rate, kind) => {
    const decoded = parseWav(fixture(name), name);
    expect(decoded.sampleRate).toBe(rate);
    expect(decoded.channels).toHaveLength(channels);
    expect(decoded.description).toContain(kind);
    expect(decoded.description).toContain(`${channels} ch`);
    const ref = reference(name, channels);
    for (let c = 0; c < channels; c++) {
      expect(decoded.channels[c].length).toBe(ref[c].length);
      expect(maxAbsDiff(decoded.channels[c], ref[c])).toBeLessThan(1e-6);
    }
  });

  it('keeps channels apart (each carries its own tone)', () => {
    const { channels, sampleRate } = parseWav(fixture('pcm16_ext_6ch_48k.wav'));
    // Zero crossings per second = 2 * frequency; channel c is 220*(c+1) Hz.
    channels.forEach((ch, c) => {
      let crossings = 0;
      for (let i = 1; i < ch.length; i++) if ((ch[i - 1] < 0) !== (ch[i] < 0)) crossings++;
      const hz = crossings / 2 / (ch.length / sampleRate);
      expect(hz).toBeGreaterThan(220 * (c + 1) * 0.97);
      expect(hz).toBeLessThan(220 * (c + 1) * 1.03);
    });
  });

  it('reads a data chunk whose size was left unset by a streaming writer', () => {
    const b = new Uint8Array(fixture('pcm16_mono_11k.wav'));
    const v = new DataView(b.buffer);
    const data = findChunk(b, 'data');
    v.setUint32(4, 0xffffffff, true);
    v.setUint32(data + 4, 0xffffffff, true);
    const decoded = parseWav(b.buffer as ArrayBuffer);
    expect(maxAbsDiff(decoded.channels[0], reference('pcm16_mono_11k.wav', 1)[0])).toBeLessThan(1e-6);
  });
});

describe('parseWav rejects broken files with a specific message', () => {
  const cases: [string, string, RegExp][] = [
    ['bad_truncated.wav', 'audio-truncated', /truncated: its header promises 0\.50 s of audio but the file holds only 0\.02 s/],
    ['bad_header_only.wav', 'audio-truncated', /ends inside its format header/],
    ['bad_no_fmt.wav', 'audio-corrupt', /no format chunk/],
    ['bad_block_align.wav', 'audio-corrupt', /block size is 7 bytes but 2 channel\(s\) of 16-bit samples need 4/],
    ['bad_adpcm.wav', 'audio-unsupported', /Microsoft ADPCM-compressed audio \(format tag 0x0002\)/],
  ];
  it.each(cases)('%s -> %s', (name, code, message) => {
    const err = catchError(() => parseWav(fixture(name), name));
    expect(err.code).toBe(code);
    expect(err.message).toMatch(message);
    expect(err.message).toContain(name);
  });

  it('rejects a file that is not RIFF', () => {
    expect(catchError(() => parseWav(fixture('bad_random.wav'), 'x.wav')).message).toMatch(/does not start with "RIFF"/);
  });

  it('rejects an empty data chunk', () => {
    const b = new Uint8Array(fixture('pcm16_mono_11k.wav'));
    const data = findChunk(b, 'data');
    new DataView(b.buffer).setUint32(data + 4, 0, true);
    const err = catchError(() => parseWav(b.slice(0, data + 8).buffer as ArrayBuffer, 'e.wav'));
    expect(err.code).toBe('audio-empty');
  });
});

function findChunk(b: Uint8Array, id: string): number {
  for (let i = 12; i < b.length - 4; i++) if (String.fromCharCode(...b.subarray(i, i + 4)) === id) return i;
  throw new Error(`no ${id} chunk`);
}

function catchError(fn: () => unknown): FacePolicyError {
  try { fn(); } catch (e) { if (e instanceof FacePolicyError) return e; throw e; }
  throw new Error('expected an error');
}

import { describe, expect, it } from 'vitest';
import { OfflineAudioContext } from 'web-audio-api';
import { decodeAudioFile, mixToMono, sniffFormat, type AudioDecoder } from '../../src/audio/decode';
import { FacePolicyError } from '../../src/core/errors';
import { fixture } from './fixtures';

// web-audio-api's decodeAudioData (a Web Audio implementation for Node) stands in for the browser's.
const nodeDecoder = new OfflineAudioContext(1, 1, 44100) as unknown as AudioDecoder;
// A browser that knows no codecs: what happens when decodeAudioData rejects.
const refusingDecoder: AudioDecoder = { decodeAudioData: () => Promise.reject(new DOMException('Unable to decode', 'EncodingError')) };

async function errorOf(p: Promise<unknown>): Promise<FacePolicyError> {
  try { await p; } catch (e) { if (e instanceof FacePolicyError) return e; throw e; }
  throw new Error('expected an error');
}

describe('decodeAudioFile', () => {
  it.each([['tone.mp3', 'MP3'], ['tone.ogg', 'Ogg'], ['tone.opus', 'Ogg'], ['tone.flac', 'FLAC'], ['tone.m4a', 'MP4/M4A']])(
    'decodes %s through the platform decoder', async (name, format) => {
      expect(sniffFormat(new Uint8Array(fixture(name)))).toBe(format);
      const d = await decodeAudioFile(fixture(name), name, nodeDecoder);
      expect(d.channels).toHaveLength(2);
      expect(d.description).toContain(format);
      // Against ffmpeg's decoding of the same file (lossy codecs: priming and level differ a little).
      const ref = JSON.parse(new TextDecoder().decode(fixture(`${name}.ref.json`))) as { seconds: number; peak: number[] };
      expect(Math.abs(d.channels[0].length / d.sampleRate - ref.seconds)).toBeLessThan(0.06);
      d.channels.forEach((ch, c) => {
        const peak = ch.reduce((m, v) => Math.max(m, Math.abs(v)), 0);
        expect(Math.abs(peak - ref.peak[c]) / ref.peak[c]).toBeLessThan(0.05);
      });
    });

  it('decodes WAV with its own parser, without the platform decoder', async () => {
    const d = await decodeAudioFile(fixture('pcm24_ext_mono_48k.wav'), 'a.wav', refusingDecoder);
    expect(d.sampleRate).toBe(48000);
    expect(d.description).toBe('WAV PCM 24-bit, 1 ch, 48000 Hz');
  });

  it('hands a WAV codec it does not parse (ADPCM) to the platform decoder', async () => {
    const d = await decodeAudioFile(fixture('bad_adpcm.wav'), 'adpcm.wav', nodeDecoder);
    expect(d.description).toContain('browser-decoded');
    expect(d.channels[0].length).toBeGreaterThan(5000);
  });

  it.each([
    ['bad_adpcm.wav', refusingDecoder, 'audio-unsupported', /Microsoft ADPCM/],
    ['bad_truncated.wav', nodeDecoder, 'audio-truncated', /truncated/],
    ['bad_random.wav', refusingDecoder, 'audio-unsupported', /not an audio file this browser can read \(it starts with bytes/],
    ['bad_text.mp3', nodeDecoder, 'audio-unsupported', /not an audio file/],
    ['bad_mp3_cut.mp3', refusingDecoder, 'audio-corrupt', /looks like MP3 audio, but this browser could not decode it/],
    ['bad_empty.wav', nodeDecoder, 'audio-empty', /is empty \(0 bytes\)/],
  ] as const)('%s gives a specific error', async (name, decoder, code, message) => {
    const err = await errorOf(decodeAudioFile(fixture(name), name, decoder));
    expect(err.code).toBe(code);
    expect(err.message).toMatch(message);
    expect(err.message).toContain(name);
  });

  it('mixes channels down to mono by averaging', () => {
    const m = mixToMono([Float32Array.from([1, 0.5]), Float32Array.from([0, -0.5]), Float32Array.from([0.5, 0.3])]);
    expect(m[0]).toBeCloseTo(0.5, 6);
    expect(m[1]).toBeCloseTo(0.1, 6);
  });
});

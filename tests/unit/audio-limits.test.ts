import { describe, expect, it } from 'vitest';
import { checkAudioSize, decodeAudioFile, type AudioDecoder } from '../../src/audio/decode';
import { parseWav } from '../../src/audio/wav';
import { FacePolicyError } from '../../src/core/errors';

/** A WAV written here: `format` 1 = PCM 16-bit, 3 = float 32-bit; frames × channels samples from `sample`. */
function wav(opts: { format: 1 | 3; channels: number; frames: number; rate?: number; sample: (i: number, c: number) => number }): ArrayBuffer {
  const { format, channels, frames, rate = 16000 } = opts;
  const bytes = format === 1 ? 2 : 4;
  const data = frames * channels * bytes;
  const buf = new ArrayBuffer(44 + data);
  const v = new DataView(buf);
  const str = (at: number, s: string) => { for (let i = 0; i < s.length; i++) v.setUint8(at + i, s.charCodeAt(i)); };
  str(0, 'RIFF'); v.setUint32(4, 36 + data, true); str(8, 'WAVE');
  str(12, 'fmt '); v.setUint32(16, 16, true); v.setUint16(20, format, true); v.setUint16(22, channels, true);
  v.setUint32(24, rate, true); v.setUint32(28, rate * channels * bytes, true); v.setUint16(32, channels * bytes, true); v.setUint16(34, bytes * 8, true);
  str(36, 'data'); v.setUint32(40, data, true);
  let p = 44;
  for (let i = 0; i < frames; i++) {
    for (let c = 0; c < channels; c++) {
      const x = opts.sample(i, c);
      if (format === 1) v.setInt16(p, Math.max(-32768, Math.min(32767, Math.round(x * 32767))), true);
      else v.setFloat32(p, x, true);
      p += bytes;
    }
  }
  return buf;
}

const tone = (i: number) => 0.5 * Math.sin((2 * Math.PI * 220 * i) / 16000);
/** A decoder that must not be reached (the WAV path does not use the browser's). */
const noDecoder: AudioDecoder = { decodeAudioData: () => Promise.reject(new Error('not expected')) };

async function refused(data: ArrayBuffer, name: string, decoder = noDecoder, maxBytes?: number): Promise<FacePolicyError> {
  const e = await decodeAudioFile(data, name, decoder, maxBytes).then(() => undefined, (x) => x);
  expect(e).toBeInstanceOf(FacePolicyError);
  return e as FacePolicyError;
}

describe('odd audio gets a specific error instead of silent garbage', () => {
  it('a float WAV with NaN samples', async () => {
    const e = await refused(wav({ format: 3, channels: 1, frames: 16000, sample: (i) => (i === 8000 ? NaN : tone(i)) }), 'nan.wav');
    expect(e.code).toBe('audio-corrupt');
    expect(e.message).toBe('nan.wav holds NaN samples (the first in channel 1 at sample 8000): the file is damaged or was written by a broken encoder, and would animate garbage. Re-export it from your audio editor.');
  });

  it('a float WAV with infinite samples', async () => {
    const e = await refused(wav({ format: 3, channels: 2, frames: 16000, sample: (i, c) => (c === 1 && i === 100 ? -Infinity : tone(i)) }), 'inf.wav');
    expect(e.code).toBe('audio-corrupt');
    expect(e.message).toMatch(/^inf\.wav holds infinite samples \(the first in channel 2 at sample 100\)/);
  });

  it('a float WAV written unnormalised (samples in the thousands)', async () => {
    const e = await refused(wav({ format: 3, channels: 1, frames: 16000, sample: (i) => 3000 * tone(i) }), 'loud.wav');
    expect(e.code).toBe('audio-corrupt');
    expect(e.message).toMatch(/^loud\.wav has samples far beyond full scale \(±1\): they reach 1500 \(channel 1, sample \d+\), more than 4\. .*Normalise it \(for example: sox --norm in\.wav out\.wav\)\.$/);
  });

  it('a float WAV a little over full scale still plays', async () => {
    const a = await decodeAudioFile(wav({ format: 3, channels: 1, frames: 1600, sample: (i) => 2.6 * tone(i) }), 'hot.wav', noDecoder);
    expect(a.channels[0].length).toBe(1600);
  });

  it('a WAV with 33 channels says the limit and what to do, instead of Web Audio exceptions', async () => {
    const e = await refused(wav({ format: 1, channels: 33, frames: 160, sample: tone }), 'many.wav');
    expect(e.code).toBe('audio-unsupported');
    expect(e.message).toBe("many.wav has 33 channels; at most 32 can be played (the browser's Web Audio limit). Mix it down to mono or stereo (for example: ffmpeg -i in.wav -ac 1 out.wav).");
    expect(parseWav(wav({ format: 1, channels: 32, frames: 160, sample: tone }), '32.wav').channels).toHaveLength(32);
  });

  it('browser-decoded audio with NaN or too many channels is refused the same way', async () => {
    const buffer = (channels: Float32Array[]) => ({
      numberOfChannels: channels.length, sampleRate: 48000, length: channels[0].length, getChannelData: (c: number) => channels[c],
    }) as unknown as AudioBuffer;
    const ogg = new Uint8Array([0x4f, 0x67, 0x67, 0x53, 0, 0, 0, 0]).buffer;
    const nan = await refused(ogg, 'speech.ogg', { decodeAudioData: async () => buffer([new Float32Array([0, NaN, 0])]) });
    expect(nan.message).toMatch(/^speech\.ogg holds NaN samples/);
    const many = await refused(ogg, 'surround.ogg', { decodeAudioData: async () => buffer(Array.from({ length: 40 }, () => new Float32Array(4))) });
    expect(many.message).toMatch(/^surround\.ogg has 40 channels; at most 32 can be played/);
  });
});

describe('audio file size cap, before decoding', () => {
  it('a 346 MB file is refused from its size alone, with the limit and what to do', () => {
    const e = (() => { try { checkAudioSize(346e6, 'long.wav'); } catch (x) { return x as FacePolicyError; } })();
    expect(e?.code).toBe('audio-too-large');
    expect(e!.message).toBe('long.wav is 346.0 MB; audio files up to 200.0 MB are played (decoding more would freeze the page). Cut it into shorter parts, or convert it to a compressed format (MP3, Ogg, FLAC).');
  });

  it('decodeAudioFile applies the cap (here lowered) before parsing', async () => {
    const e = await refused(wav({ format: 1, channels: 1, frames: 16000, sample: tone }), 'speech.wav', noDecoder, 10_000);
    expect(e.code).toBe('audio-too-large');
    expect(e.message).toMatch(/^speech\.wav is 33 kB; audio files up to 10 kB are played/);
  });
});

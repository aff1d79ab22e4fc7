import { describe, expect, it } from 'vitest';
import { decodeAudioFile, MAX_AUDIO_SECONDS, type AudioDecoder } from '../../src/audio/decode';
import { FacePolicyError } from '../../src/core/errors';

// A compressed file's decoded length is known only after decoding: 200 MB of MP3 can be hours.
// The browser's decoder is stood in for by one that reports a long AudioBuffer and counts how
// often its channels are read (a refused decode must not be copied first).
function longDecoder(seconds: number, channels = 2, rate = 48000) {
  const reads = { count: 0 };
  const length = Math.round(seconds * rate);
  const decoder: AudioDecoder = {
    decodeAudioData: async () => ({
      numberOfChannels: channels, sampleRate: rate, length, duration: length / rate,
      getChannelData: () => { reads.count++; return new Float32Array(Math.min(length, 16)); },
    }) as unknown as AudioBuffer,
  };
  return { decoder, reads };
}

const mp3 = new Uint8Array([0x49, 0x44, 0x33, 4, 0, 0, 0, 0, 0, 0]).buffer; // "ID3": an MP3 by its first bytes
const ogg = new Uint8Array([0x4f, 0x67, 0x67, 0x53, 0, 2, 0, 0]).buffer;

async function refused(p: Promise<unknown>): Promise<FacePolicyError> {
  try { await p; } catch (e) { if (e instanceof FacePolicyError) return e; throw e; }
  throw new Error('expected a FacePolicyError');
}

describe('decoded length cap (compressed audio)', () => {
  it('an MP3 that decodes to 3 hours is refused naming the file, its length and the cap, before its samples are copied', async () => {
    const { decoder, reads } = longDecoder(3 * 3600);
    const e = await refused(decodeAudioFile(mp3, 'podcast.mp3', decoder));
    expect(e.code).toBe('audio-too-large');
    expect(e.message).toBe('podcast.mp3 decodes to 3 h 0 min of audio (518400000 samples × 2 channel(s) at 48000 Hz, 4147.2 MB of samples); audio up to 30 min 0 s is played. Cut it into shorter parts.');
    expect(reads.count).toBe(0);
  });

  it('the cap can be set, and audio within it decodes', async () => {
    const e = await refused(decodeAudioFile(ogg, 'talk.ogg', longDecoder(90, 1).decoder, undefined, 60));
    expect(e.message).toMatch(/^talk\.ogg decodes to 1 min 30 s of audio \(4320000 samples × 1 channel\(s\) at 48000 Hz, .*; audio up to 1 min 0 s is played\./);
    const ok = await decodeAudioFile(ogg, 'talk.ogg', longDecoder(59, 1).decoder, undefined, 60);
    expect(ok.channels).toHaveLength(1);
    expect(MAX_AUDIO_SECONDS).toBe(1800);
  });

  it('the byte cap still applies first', async () => {
    const { decoder, reads } = longDecoder(10);
    const e = await refused(decodeAudioFile(new Uint8Array(2000).fill(0x49).buffer, 'big.mp3', decoder, 1000));
    expect(e.message).toMatch(/^big\.mp3 is 2 kB; audio files up to 1 kB are played/);
    expect(reads.count).toBe(0);
  });

  it('a WAV longer than the cap is refused the same way', async () => {
    const rate = 8000, frames = rate * 3;
    const buf = new ArrayBuffer(44 + frames * 2);
    const v = new DataView(buf);
    const str = (at: number, s: string) => { for (let i = 0; i < s.length; i++) v.setUint8(at + i, s.charCodeAt(i)); };
    str(0, 'RIFF'); v.setUint32(4, 36 + frames * 2, true); str(8, 'WAVE');
    str(12, 'fmt '); v.setUint32(16, 16, true); v.setUint16(20, 1, true); v.setUint16(22, 1, true);
    v.setUint32(24, rate, true); v.setUint32(28, rate * 2, true); v.setUint16(32, 2, true); v.setUint16(34, 16, true);
    str(36, 'data'); v.setUint32(40, frames * 2, true);
    const e = await refused(decodeAudioFile(buf, 'long.wav', longDecoder(1).decoder, undefined, 2));
    expect(e.code).toBe('audio-too-large');
    expect(e.message).toMatch(/^long\.wav decodes to 3\.0 s of audio \(24000 samples × 1 channel\(s\) at 8000 Hz/);
  });
});

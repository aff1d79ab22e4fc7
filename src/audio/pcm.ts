/**
 * PCM chunks as a page hands them over (a voice agent's stream, a WebSocket, a decoder's output):
 * checked and turned into float samples. DOM-free, so it is unit-tested in Node.
 */
import { FacePolicyError } from '../core/errors';
import { MAX_SAMPLE_PEAK } from './decode';

/** The sample rates a chunk may have: what an AudioContext accepts (as for files). */
export const MIN_PCM_RATE = 3000;
export const MAX_PCM_RATE = 768000;
/** The longest single chunk: a chunk is a piece of a stream, not a whole recording. */
export const MAX_CHUNK_SECONDS = 60;

export type PcmChunk = Float32Array | Int16Array;

/** Refuses a sample rate that is not a finite number of Hz within what browsers play. */
export function checkSampleRate(rate: unknown, where: string): number {
  if (typeof rate !== 'number' || !Number.isFinite(rate) || rate < MIN_PCM_RATE || rate > MAX_PCM_RATE) {
    const shown = typeof rate === 'number' ? String(rate) : rate === undefined ? 'missing' : `a ${typeof rate}`;
    throw new FacePolicyError('audio-unsupported',
      `${where}: the sample rate is ${shown}; it must be the chunk's rate in Hz, a number from ${MIN_PCM_RATE} to ${MAX_PCM_RATE} (e.g. 16000, 24000 or 48000).`);
  }
  return rate;
}

/**
 * The chunk as float samples in ±1: an Int16Array is scaled by 1/32768, a Float32Array is taken
 * as it is (not copied) after the checks a decoded file gets (no NaN or infinity, no scale far
 * beyond ±1). Mono only: interleaved channels would be heard as one channel at twice the rate.
 */
export function pcmToFloat32(chunk: unknown, rate: number, where: string): Float32Array {
  let out: Float32Array;
  if (chunk instanceof Float32Array) {
    out = chunk;
  } else if (chunk instanceof Int16Array) {
    out = new Float32Array(chunk.length);
    for (let i = 0; i < chunk.length; i++) out[i] = chunk[i] / 32768;
  } else {
    const what = chunk === null ? 'null' : ArrayBuffer.isView(chunk) ? chunk.constructor.name : chunk instanceof ArrayBuffer ? 'an ArrayBuffer' : `a ${typeof chunk}`;
    throw new FacePolicyError('audio-unsupported',
      `${where}: the chunk is ${what}; give mono samples as a Float32Array (±1) or an Int16Array (16-bit PCM). ` +
      'For raw bytes of 16-bit little-endian PCM use new Int16Array(buffer).');
  }
  if (out.length > MAX_CHUNK_SECONDS * rate) {
    throw new FacePolicyError('audio-too-large',
      `${where}: the chunk holds ${(out.length / rate).toFixed(1)} s of audio; chunks of up to ${MAX_CHUNK_SECONDS} s are taken. ` +
      'Push a long recording in pieces, or play it with playBuffer().');
  }
  if (chunk instanceof Float32Array) checkFloatChunk(out, where);
  return out;
}

/** NaN, infinity or a scale far beyond ±1 would animate garbage (the same rule as for files). */
function checkFloatChunk(s: Float32Array, where: string): void {
  for (let i = 0; i < s.length; i++) {
    const v = s[i];
    if (v !== v || v === Infinity || v === -Infinity) {
      throw new FacePolicyError('audio-corrupt',
        `${where}: sample ${i} is ${v !== v ? 'NaN' : 'infinite'}. Float chunks must hold audio samples in ±1; check the decoder or the byte order that produced them.`);
    }
    if (v > MAX_SAMPLE_PEAK || v < -MAX_SAMPLE_PEAK) {
      throw new FacePolicyError('audio-corrupt',
        `${where}: sample ${i} is ${+v.toPrecision(4)}, far beyond full scale (±1, at most ${MAX_SAMPLE_PEAK}). ` +
        'Float chunks must be scaled to ±1: 16-bit PCM goes in as an Int16Array (or divided by 32768).');
    }
  }
}

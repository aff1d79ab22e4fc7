import { FacePolicyError } from '../core/errors';
import { looksLikeWav, MAX_CHANNELS, parseWav, type DecodedAudio } from './wav';

/** Largest audio file played (default): a 346 MB WAV froze the page for 4 s while it decoded. */
export const MAX_AUDIO_BYTES = 200e6;
/**
 * Longest decoded audio played (default), seconds. The byte cap alone does not bound a compressed
 * file: 200 MB of MP3 or Ogg decode to hours, gigabytes of float samples in the page.
 */
export const MAX_AUDIO_SECONDS = 30 * 60;

/**
 * Float samples are nominally within ±1; a little over is normal (inter-sample peaks, loud
 * masters), this far over (+12 dB) means the file's scale is wrong and the face would be garbage.
 */
export const MAX_SAMPLE_PEAK = 4;

const mb = (n: number) => (n >= 1e5 ? `${(n / 1e6).toFixed(1)} MB` : `${Math.ceil(n / 1e3)} kB`);

/** Refuses an audio file too large to decode in the page, before a byte of it is read. */
export function checkAudioSize(bytes: number, name: string, maxBytes = MAX_AUDIO_BYTES): void {
  if (bytes > maxBytes) {
    throw new FacePolicyError('audio-too-large',
      `${name} is ${mb(bytes)}; audio files up to ${mb(maxBytes)} are played (decoding more would freeze the page). ` +
      'Cut it into shorter parts, or convert it to a compressed format (MP3, Ogg, FLAC).');
  }
}

/**
 * Refuses samples that would animate garbage: NaN or infinite values, or a scale far beyond ±1
 * (a float WAV written unnormalised), and more channels than Web Audio plays.
 */
export function checkSamples(channels: Float32Array[], name: string): void {
  if (channels.length > MAX_CHANNELS) {
    throw new FacePolicyError('audio-unsupported',
      `${name} has ${channels.length} channels; at most ${MAX_CHANNELS} can be played (the browser's Web Audio limit). Mix it down to mono or stereo.`);
  }
  let peak = 0, peakAt = 0, peakCh = 0;
  for (let c = 0; c < channels.length; c++) {
    const ch = channels[c];
    for (let i = 0; i < ch.length; i++) {
      const v = ch[i];
      if (v !== v || v === Infinity || v === -Infinity) {
        throw new FacePolicyError('audio-corrupt',
          `${name} holds ${v !== v ? 'NaN' : 'infinite'} samples (the first in channel ${c + 1} at sample ${i}): the file is damaged or ` +
          'was written by a broken encoder, and would animate garbage. Re-export it from your audio editor.');
      }
      const a = v < 0 ? -v : v;
      if (a > peak) { peak = a; peakAt = i; peakCh = c; }
    }
  }
  if (peak > MAX_SAMPLE_PEAK) {
    throw new FacePolicyError('audio-corrupt',
      `${name} has samples far beyond full scale (±1): they reach ${peak.toPrecision(4)} (channel ${peakCh + 1}, sample ${peakAt}), ` +
      `more than ${MAX_SAMPLE_PEAK}. A float WAV written without normalising would animate garbage. Normalise it (for example: sox --norm in.wav out.wav).`);
  }
}

/** Container formats recognised by their first bytes, for messages that name what the file is. */
export function sniffFormat(bytes: Uint8Array): string | undefined {
  const s = (at: number, n: number) => String.fromCharCode(...bytes.subarray(at, at + n));
  if (bytes.length < 4) return undefined;
  if (looksLikeWav(bytes)) return 'WAV';
  if (s(0, 4) === 'OggS') return 'Ogg';
  if (s(0, 4) === 'fLaC') return 'FLAC';
  if (s(0, 3) === 'ID3' || (bytes[0] === 0xff && (bytes[1] & 0xe0) === 0xe0 && (bytes[1] & 0x06) !== 0)) return 'MP3';
  if (bytes[0] === 0xff && (bytes[1] & 0xf6) === 0xf0) return 'AAC (ADTS)';
  if (bytes.length >= 8 && s(4, 4) === 'ftyp') return 'MP4/M4A';
  if (bytes[0] === 0x1a && bytes[1] === 0x45 && bytes[2] === 0xdf && bytes[3] === 0xa3) return 'WebM/Matroska';
  if (s(0, 4) === 'FORM') return 'AIFF';
  if (s(0, 4) === 'caff') return 'CAF';
  return undefined;
}

/** Anything with a decodeAudioData (AudioContext or OfflineAudioContext). */
export interface AudioDecoder {
  decodeAudioData(data: ArrayBuffer): Promise<AudioBuffer>;
}

/**
 * Decodes a user's audio file. WAV goes through our own parser (every variant, precise errors);
 * other formats go to the browser's decoder, with our own sniffing so that a failure still says
 * what the file appears to be.
 */
export async function decodeAudioFile(data: ArrayBuffer, name: string, decoder: AudioDecoder, maxBytes = MAX_AUDIO_BYTES, maxSeconds = MAX_AUDIO_SECONDS): Promise<DecodedAudio> {
  const audio = await decodeUnchecked(data, name, decoder, maxBytes, maxSeconds);
  checkSamples(audio.channels, name);
  return audio;
}

const duration = (s: number) => (s >= 3600 ? `${Math.floor(s / 3600)} h ${Math.round((s % 3600) / 60)} min` : s >= 60 ? `${Math.floor(s / 60)} min ${Math.round(s % 60)} s` : `${s.toFixed(1)} s`);

/** Refuses decoded audio longer than `maxSeconds`, before its samples are copied or played. */
export function checkAudioDuration(frames: number, sampleRate: number, channels: number, name: string, maxSeconds = MAX_AUDIO_SECONDS): void {
  const seconds = frames / sampleRate;
  if (seconds > maxSeconds) {
    throw new FacePolicyError('audio-too-large',
      `${name} decodes to ${duration(seconds)} of audio (${frames} samples × ${channels} channel(s) at ${sampleRate} Hz, ` +
      `${mb(frames * channels * 4)} of samples); audio up to ${duration(maxSeconds)} is played. Cut it into shorter parts.`);
  }
}

async function decodeUnchecked(data: ArrayBuffer, name: string, decoder: AudioDecoder, maxBytes: number, maxSeconds: number): Promise<DecodedAudio> {
  const bytes = new Uint8Array(data);
  if (bytes.length === 0) throw new FacePolicyError('audio-empty', `${name} is empty (0 bytes).`);
  checkAudioSize(bytes.length, name, maxBytes);
  const format = sniffFormat(bytes);
  if (format === 'WAV') {
    let wav: DecodedAudio;
    try {
      wav = parseWav(data, name);
    } catch (e) {
      // A WAV codec we do not decode ourselves (ADPCM, GSM...) may still be one the browser knows.
      if (!(e instanceof FacePolicyError) || e.code !== 'audio-unsupported') throw e;
      const decoded = await tryBrowserDecode(data, decoder);
      if (decoded) return fromAudioBuffer(decoded, `${format} (browser-decoded)`, name, maxSeconds);
      throw e;
    }
    checkAudioDuration(wav.channels[0]?.length ?? 0, wav.sampleRate, wav.channels.length, name, maxSeconds);
    return wav;
  }
  const decoded = await tryBrowserDecode(data, decoder);
  if (decoded) {
    if (decoded.length === 0) throw new FacePolicyError('audio-empty', `${name} decodes to no audio samples.`);
    return fromAudioBuffer(decoded, format ?? 'browser-decoded audio', name, maxSeconds);
  }
  if (format) {
    throw new FacePolicyError('audio-corrupt',
      `${name} looks like ${format} audio, but this browser could not decode it: the file is corrupt, truncated or uses a codec the browser lacks. Try converting it to WAV.`);
  }
  throw new FacePolicyError('audio-unsupported',
    `${name} is not an audio file this browser can read (it starts with bytes ${hex(bytes.subarray(0, 8))}). Use WAV, MP3, Ogg, FLAC or M4A.`);
}

async function tryBrowserDecode(data: ArrayBuffer, decoder: AudioDecoder): Promise<AudioBuffer | undefined> {
  try {
    // decodeAudioData detaches its argument; keep ours intact for error reporting.
    return await decoder.decodeAudioData(data.slice(0));
  } catch {
    return undefined;
  }
}

function fromAudioBuffer(b: AudioBuffer, format: string, name: string, maxSeconds: number): DecodedAudio {
  // Before the channels are copied: a too-long decode is refused without doubling its memory.
  checkAudioDuration(b.length, b.sampleRate, b.numberOfChannels, name, maxSeconds);
  const channels = Array.from({ length: b.numberOfChannels }, (_, c) => new Float32Array(b.getChannelData(c)));
  return { sampleRate: b.sampleRate, channels, description: `${format}, ${b.numberOfChannels} ch, ${b.sampleRate} Hz` };
}

function hex(b: Uint8Array): string {
  return Array.from(b, (x) => x.toString(16).padStart(2, '0')).join(' ');
}

/** Mono mix-down for the model: the plain average of all channels. */
export function mixToMono(channels: Float32Array[]): Float32Array {
  if (channels.length === 1) return channels[0];
  const n = channels[0].length;
  const out = new Float32Array(n);
  for (const ch of channels) for (let i = 0; i < n; i++) out[i] += ch[i];
  const k = 1 / channels.length;
  for (let i = 0; i < n; i++) out[i] *= k;
  return out;
}

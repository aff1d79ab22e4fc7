import { FacePolicyError } from '../core/errors';
import { looksLikeWav, parseWav, type DecodedAudio } from './wav';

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
export async function decodeAudioFile(data: ArrayBuffer, name: string, decoder: AudioDecoder): Promise<DecodedAudio> {
  const bytes = new Uint8Array(data);
  if (bytes.length === 0) throw new FacePolicyError('audio-empty', `${name} is empty (0 bytes).`);
  const format = sniffFormat(bytes);
  if (format === 'WAV') {
    try {
      return parseWav(data, name);
    } catch (e) {
      // A WAV codec we do not decode ourselves (ADPCM, GSM...) may still be one the browser knows.
      if (!(e instanceof FacePolicyError) || e.code !== 'audio-unsupported') throw e;
      const decoded = await tryBrowserDecode(data, decoder);
      if (decoded) return fromAudioBuffer(decoded, `${format} (browser-decoded)`);
      throw e;
    }
  }
  const decoded = await tryBrowserDecode(data, decoder);
  if (decoded) {
    if (decoded.length === 0) throw new FacePolicyError('audio-empty', `${name} decodes to no audio samples.`);
    return fromAudioBuffer(decoded, format ?? 'browser-decoded audio');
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

function fromAudioBuffer(b: AudioBuffer, format: string): DecodedAudio {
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

import { FacePolicyError } from '../core/errors';

/** Decoded PCM: one Float32Array per channel, samples in [-1, 1]. */
export interface DecodedAudio {
  sampleRate: number;
  channels: Float32Array[];
  /** Human-readable description of the source encoding, e.g. "WAV PCM 24-bit, 2 ch, 44100 Hz". */
  description: string;
}

/** Web Audio's most channels per buffer (createBuffer throws beyond it). */
export const MAX_CHANNELS = 32;

const WAVE_FORMAT_PCM = 0x0001;
const WAVE_FORMAT_IEEE_FLOAT = 0x0003;
const WAVE_FORMAT_ALAW = 0x0006;
const WAVE_FORMAT_MULAW = 0x0007;
const WAVE_FORMAT_EXTENSIBLE = 0xfffe;

/** Names of the WAV encodings people meet in practice, for the "unsupported" message. */
const KNOWN_TAGS: Record<number, string> = {
  0x0002: 'Microsoft ADPCM',
  0x0011: 'IMA ADPCM',
  0x0031: 'GSM 6.10',
  0x0050: 'MPEG',
  0x0055: 'MP3',
  0x0161: 'WMA',
  0x2000: 'AC-3',
};

/** Whether the bytes start like a RIFF/RF64 WAVE file (so errors can be WAV-specific). */
export function looksLikeWav(bytes: Uint8Array): boolean {
  const id = ascii(bytes, 0, 4);
  return bytes.length >= 4 && (id === 'RIFF' || id === 'RF64' || id === 'RIFX');
}

interface Fmt {
  formatTag: number;
  channels: number;
  sampleRate: number;
  blockAlign: number;
  bitsPerSample: number;
  /** PCM, float, A-law or mu-law after resolving WAVE_FORMAT_EXTENSIBLE. */
  encoding: 'pcm' | 'float' | 'alaw' | 'mulaw';
  /** Bits actually used per container sample (wValidBitsPerSample), for the description only. */
  validBits: number;
}

/**
 * Parses a RIFF (or RF64) WAVE file. Every failure names the file, what is wrong and what to do:
 * these messages are what the user sees when a dropped file cannot be played.
 *
 * A data chunk whose size field is 0 or 0xFFFFFFFF is the convention of writers that stream to a
 * pipe and cannot seek back: its samples run to the end of the file.
 */
export function parseWav(buffer: ArrayBuffer, name = 'the file'): DecodedAudio {
  const bytes = new Uint8Array(buffer);
  const view = new DataView(buffer);
  const corrupt = (what: string) =>
    new FacePolicyError('audio-corrupt', `${name} is not a valid WAV file: ${what}. Re-export it from your audio editor.`);
  if (bytes.length < 12) throw corrupt(`it is only ${bytes.length} bytes long, shorter than a WAV header`);
  const riff = ascii(bytes, 0, 4);
  if (riff === 'RIFX') {
    throw new FacePolicyError('audio-unsupported',
      `${name} is a big-endian (RIFX) WAV file, which browsers do not play. Convert it to a standard little-endian WAV.`);
  }
  if (riff !== 'RIFF' && riff !== 'RF64') throw corrupt('it does not start with "RIFF"');
  if (ascii(bytes, 8, 4) !== 'WAVE') throw corrupt(`the RIFF form type is "${printable(bytes, 8, 4)}", not "WAVE"`);

  let fmt: Fmt | undefined;
  let rf64DataSize: number | undefined;
  let offset = 12;
  while (offset + 8 <= bytes.length) {
    const id = ascii(bytes, offset, 4);
    let size = view.getUint32(offset + 4, true);
    const body = offset + 8;
    if (id === 'ds64') {
      if (size < 16 || body + 16 > bytes.length) throw corrupt('its RF64 ds64 chunk is too short');
      rf64DataSize = Number(view.getBigUint64(body + 8, true));
    } else if (id === 'fmt ') {
      if (body + size > bytes.length) {
        throw new FacePolicyError('audio-truncated', `${name} is truncated: it ends inside its format header. The file was cut off; export or download it again.`);
      }
      fmt = parseFmt(view, body, size, corrupt, name);
    } else if (id === 'data') {
      if (!fmt) throw corrupt('its sample data comes before the format chunk ("fmt "), or the format chunk is missing');
      if (riff === 'RF64' && size === 0xffffffff && rf64DataSize !== undefined) size = rf64DataSize;
      const available = bytes.length - body;
      const riffSize = view.getUint32(4, true);
      const streamed = size === 0xffffffff || (size === 0 && (riffSize === 0 || riffSize === 0xffffffff));
      if (streamed) size = available - (available % fmt.blockAlign);
      if (size > available) {
        const have = (available / (fmt.blockAlign * fmt.sampleRate)).toFixed(2);
        const want = (size / (fmt.blockAlign * fmt.sampleRate)).toFixed(2);
        throw new FacePolicyError('audio-truncated',
          `${name} is truncated: its header promises ${want} s of audio but the file holds only ${have} s ` +
          `(${available} of ${size} data bytes). The file was cut off; export or download it again.`);
      }
      const frames = Math.floor(size / fmt.blockAlign);
      if (frames === 0) {
        throw new FacePolicyError('audio-empty', `${name} contains no audio samples (its data chunk is empty).`);
      }
      return {
        sampleRate: fmt.sampleRate,
        channels: decodeSamples(view, body, frames, fmt),
        description: describe(fmt),
      };
    }
    // Chunks are padded to an even size.
    offset = body + size + (size & 1);
  }
  if (!fmt) throw corrupt('it has no format chunk ("fmt ")');
  throw new FacePolicyError('audio-truncated',
    `${name} is truncated or corrupt: it has a format header but no sample data ("data" chunk). Export or download it again.`);
}

function parseFmt(view: DataView, at: number, size: number, corrupt: (w: string) => Error, name: string): Fmt {
  if (size < 14) throw corrupt(`its format chunk is ${size} bytes, too short to describe the audio`);
  let formatTag = view.getUint16(at, true);
  const channels = view.getUint16(at + 2, true);
  const sampleRate = view.getUint32(at + 4, true);
  const blockAlign = view.getUint16(at + 12, true);
  const bitsPerSample = size >= 16 ? view.getUint16(at + 14, true) : 8 * Math.floor(blockAlign / Math.max(channels, 1));
  let validBits = bitsPerSample;
  if (formatTag === WAVE_FORMAT_EXTENSIBLE) {
    if (size < 40) throw corrupt(`it says WAVE_FORMAT_EXTENSIBLE but its format chunk is only ${size} bytes (needs 40)`);
    validBits = view.getUint16(at + 18, true) || bitsPerSample;
    // The sub-format GUID's first two bytes are the classic format tag; the rest is a fixed suffix.
    formatTag = view.getUint16(at + 24, true);
  }
  if (channels === 0) throw corrupt('its header says it has 0 channels');
  if (channels > MAX_CHANNELS) {
    throw new FacePolicyError('audio-unsupported',
      `${name} has ${channels} channels; at most ${MAX_CHANNELS} can be played (the browser's Web Audio limit). ` +
      'Mix it down to mono or stereo (for example: ffmpeg -i in.wav -ac 1 out.wav).');
  }
  if (sampleRate === 0) throw corrupt('its header says the sample rate is 0 Hz');
  let encoding: Fmt['encoding'];
  if (formatTag === WAVE_FORMAT_PCM) {
    if (![8, 16, 24, 32].includes(bitsPerSample)) {
      throw new FacePolicyError('audio-unsupported', `${name} uses ${bitsPerSample}-bit PCM samples; supported are 8, 16, 24 and 32 bits. Convert it to 16-bit PCM.`);
    }
    encoding = 'pcm';
  } else if (formatTag === WAVE_FORMAT_IEEE_FLOAT) {
    if (bitsPerSample !== 32 && bitsPerSample !== 64) {
      throw new FacePolicyError('audio-unsupported', `${name} uses ${bitsPerSample}-bit floating-point samples; supported are 32 and 64 bits.`);
    }
    encoding = 'float';
  } else if (formatTag === WAVE_FORMAT_ALAW || formatTag === WAVE_FORMAT_MULAW) {
    if (bitsPerSample !== 8) throw corrupt(`G.711 audio must have 8-bit samples, this one says ${bitsPerSample}`);
    encoding = formatTag === WAVE_FORMAT_ALAW ? 'alaw' : 'mulaw';
  } else {
    const known = KNOWN_TAGS[formatTag];
    throw new FacePolicyError('audio-unsupported',
      `${name} is a WAV file with ${known ? `${known}-compressed` : 'an unsupported'} audio ` +
      `(format tag 0x${formatTag.toString(16).padStart(4, '0')}). Convert it to PCM WAV, MP3, Ogg or FLAC.`);
  }
  const expectedAlign = channels * (bitsPerSample / 8);
  if (blockAlign !== expectedAlign) {
    throw corrupt(`its block size is ${blockAlign} bytes but ${channels} channel(s) of ${bitsPerSample}-bit samples need ${expectedAlign}`);
  }
  return { formatTag, channels, sampleRate, blockAlign, bitsPerSample, encoding, validBits };
}

function decodeSamples(view: DataView, at: number, frames: number, fmt: Fmt): Float32Array[] {
  const { channels: nch, bitsPerSample: bits, encoding } = fmt;
  const out = Array.from({ length: nch }, () => new Float32Array(frames));
  const bytesPer = bits / 8;
  const read = sampleReader(view, encoding, bits);
  let p = at;
  for (let i = 0; i < frames; i++) {
    for (let c = 0; c < nch; c++) {
      out[c][i] = read(p);
      p += bytesPer;
    }
  }
  return out;
}

function sampleReader(view: DataView, encoding: Fmt['encoding'], bits: number): (p: number) => number {
  switch (encoding) {
    case 'float':
      return bits === 32 ? (p) => view.getFloat32(p, true) : (p) => view.getFloat64(p, true);
    case 'alaw':
      return (p) => alawToLinear(view.getUint8(p)) / 32768;
    case 'mulaw':
      return (p) => mulawToLinear(view.getUint8(p)) / 32768;
    case 'pcm':
      switch (bits) {
        case 8: return (p) => (view.getUint8(p) - 128) / 128; // 8-bit WAV is unsigned
        case 16: return (p) => view.getInt16(p, true) / 32768;
        case 24: return (p) => ((view.getUint8(p) | (view.getUint8(p + 1) << 8) | (view.getInt8(p + 2) << 16))) / 8388608;
        default: return (p) => view.getInt32(p, true) / 2147483648;
      }
  }
}

/** G.711 A-law expansion to 16-bit linear (ITU-T G.711). */
export function alawToLinear(a: number): number {
  a ^= 0x55;
  const sign = a & 0x80;
  const exponent = (a >> 4) & 0x07;
  const mantissa = a & 0x0f;
  let sample = exponent === 0 ? (mantissa << 4) + 8 : ((mantissa << 4) + 0x108) << (exponent - 1);
  return sign ? sample : -sample;
}

/** G.711 mu-law expansion to 16-bit linear (ITU-T G.711). */
export function mulawToLinear(u: number): number {
  u = ~u & 0xff;
  const sign = u & 0x80;
  const exponent = (u >> 4) & 0x07;
  const mantissa = u & 0x0f;
  const sample = (((mantissa << 3) + 0x84) << exponent) - 0x84;
  return sign ? -sample : sample;
}

function describe(f: Fmt): string {
  const kind = f.encoding === 'pcm' ? `PCM ${f.validBits !== f.bitsPerSample ? `${f.validBits}-in-${f.bitsPerSample}` : f.bitsPerSample}-bit`
    : f.encoding === 'float' ? `float ${f.bitsPerSample}-bit` : f.encoding === 'alaw' ? 'A-law' : 'mu-law';
  return `WAV ${kind}, ${f.channels} ch, ${f.sampleRate} Hz`;
}

function ascii(bytes: Uint8Array, at: number, n: number): string {
  let s = '';
  for (let i = at; i < at + n && i < bytes.length; i++) s += String.fromCharCode(bytes[i]);
  return s;
}

function printable(bytes: Uint8Array, at: number, n: number): string {
  return ascii(bytes, at, n).replace(/[^\x20-\x7e]/g, '?');
}

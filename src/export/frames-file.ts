import { FacePolicyError } from '../core/errors';

/**
 * The frames file (.fpframes): a small JSON header followed by little-endian float32 arrays, so
 * any language reads it with a few lines (docs/export.md has a Python reader).
 *
 *   bytes 0..7    magic "FPFRAMES"
 *   bytes 8..11   uint32 LE format version (1)
 *   bytes 12..15  uint32 LE byte length H of the header (a multiple of 4)
 *   bytes 16..    header: UTF-8 JSON, padded with spaces to H bytes
 *   then          the arrays the header lists, each at its absolute byte `offset`
 */
export const FRAMES_MAGIC = 'FPFRAMES';
export const FRAMES_VERSION = 1;

export interface FramesFileHeader {
  format: 'facepolicy-frames';
  version: number;
  fps: number;
  frame_count: number;
  vertex_count: number;
  units: 'metres';
  /** Free text: what the vertex space and frame times are. */
  frame_time: string;
  model?: string;
  /** The ARKit blendshape names, in the order of `arkit_weights`' last axis. */
  arkit_names?: string[];
  arrays: Record<string, { offset: number; shape: number[]; dtype: '<f4' }>;
}

export interface FramesFile {
  header: FramesFileHeader;
  /** frame_count × vertex_count × 3, flat. */
  vertices: Float32Array;
  /** frame_count × 52, flat, when the file has weights. */
  arkitWeights?: Float32Array;
}

export interface FramesFileInput {
  fps: number;
  frames: readonly Float32Array[];
  weights?: readonly Float32Array[];
  names?: readonly string[];
  model?: string;
}

export function encodeFramesFile(input: FramesFileInput): Blob {
  const { fps, frames, weights, names } = input;
  if (frames.length === 0) throw new FacePolicyError('export-failed', 'There is no animation to save yet: play a file or use the microphone first.');
  const size = frames[0].length;
  if (size % 3 !== 0 || frames.some((f) => f.length !== size)) throw new FacePolicyError('export-failed', 'All frames must hold the same number of vertices (x, y, z each).');
  if (weights && (!names || weights.length !== frames.length || weights.some((w) => w.length !== names.length))) {
    throw new FacePolicyError('export-failed', `ARKit weights must come with their names and one vector per frame (got ${weights.length} for ${frames.length} frames).`);
  }
  const header: FramesFileHeader = {
    format: 'facepolicy-frames', version: FRAMES_VERSION, fps, frame_count: frames.length, vertex_count: size / 3,
    units: 'metres',
    frame_time: 'frame k is shown at k / fps seconds from the start of the audio; frame 0 is the template at rest; ' +
      'vertices are in the template mesh\'s local space',
    ...(input.model ? { model: input.model } : {}),
    ...(weights ? { arkit_names: [...names!] } : {}),
    arrays: {},
  };
  // Offsets depend on the header's length, which depends on the offsets' digits: lay out with a
  // generous guess, then settle (the second pass only grows if a number gained a digit).
  let headerBytes = 0;
  let json = '';
  for (let pass = 0; pass < 3; pass++) {
    let offset = 16 + headerBytes;
    header.arrays = { vertices: { offset, shape: [frames.length, size / 3, 3], dtype: '<f4' } };
    offset += frames.length * size * 4;
    if (weights) header.arrays.arkit_weights = { offset, shape: [frames.length, names!.length], dtype: '<f4' };
    json = JSON.stringify(header);
    const needed = Math.ceil(new TextEncoder().encode(json).length / 4) * 4;
    if (needed === headerBytes) break;
    headerBytes = needed;
  }
  const text = new TextEncoder().encode(json.padEnd(headerBytes, ' '));
  if (text.length !== headerBytes) throw new Error('frames file header layout did not settle');
  const prefix = new DataView(new ArrayBuffer(16));
  for (let i = 0; i < 8; i++) prefix.setUint8(i, FRAMES_MAGIC.charCodeAt(i));
  prefix.setUint32(8, FRAMES_VERSION, true);
  prefix.setUint32(12, headerBytes, true);
  // Float32Array bytes are little-endian on every platform browsers run on.
  const parts: BlobPart[] = [prefix.buffer, text, ...frames.map((f) => f as Float32Array<ArrayBuffer>)];
  if (weights) parts.push(...weights.map((w) => w as Float32Array<ArrayBuffer>));
  return new Blob(parts, { type: 'application/octet-stream' });
}

export function decodeFramesFile(data: ArrayBuffer): FramesFile {
  const bytes = new Uint8Array(data);
  const bad = (why: string) => new FacePolicyError('export-failed', `Not a readable FacePolicy frames file: ${why}.`);
  if (bytes.length < 16 || String.fromCharCode(...bytes.subarray(0, 8)) !== FRAMES_MAGIC) throw bad('it does not start with "FPFRAMES"');
  const view = new DataView(data);
  const version = view.getUint32(8, true);
  if (version !== FRAMES_VERSION) throw bad(`format version ${version}, this reader knows ${FRAMES_VERSION}`);
  const length = view.getUint32(12, true);
  if (16 + length > bytes.length) throw bad(`its header claims ${length} bytes, the file holds ${bytes.length - 16}`);
  let header: FramesFileHeader;
  try {
    header = JSON.parse(new TextDecoder().decode(bytes.subarray(16, 16 + length)));
  } catch (e) {
    throw bad(`its header is not JSON (${(e as Error).message})`);
  }
  const array = (key: string): Float32Array | undefined => {
    const a = header.arrays?.[key];
    if (!a) return undefined;
    const count = a.shape.reduce((p, x) => p * x, 1);
    if (a.dtype !== '<f4' || a.offset % 4 !== 0 || a.offset + count * 4 > bytes.length) throw bad(`array ${key} (${a.dtype}, offset ${a.offset}, shape ${a.shape}) does not fit the file`);
    return new Float32Array(data, a.offset, count);
  };
  const vertices = array('vertices');
  if (!vertices) throw bad('it holds no vertices array');
  return { header, vertices, arkitWeights: array('arkit_weights') };
}

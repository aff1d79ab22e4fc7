import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import type { Manifest } from '../../src/core/manifest';

// The default model, or the one in $FACEPOLICY_MODELS_DIR/default (as the dev server serves it).
export const MODEL_DIR = resolve(import.meta.dirname, '../..', process.env.FACEPOLICY_MODELS_DIR ?? 'models', 'default');

export interface GoldenTensor { file: string; dtype: 'float32' | 'int64'; shape: number[] }
export interface GoldenIndex {
  tensors: Record<string, GoldenTensor>;
  cases: Record<string, { inputs: Record<string, string>; outputs: Record<string, string> }>;
  stream: {
    audio: string; n_frames: number; ddim_steps: number; noise_scale?: number; frames: string; clamped_actions: number;
    steps: ({ c: number; audio_window_start: number } & Record<string, string | number>)[];
  };
  tolerance: { graphs: number; stream_frames_m: number };
}

/**
 * fetch() over a model folder on disk, served at URL path `prefix`: `override` replaces or adds
 * files (by path inside the folder), `corrupt` flips one byte of a file.
 */
export function folderFetch(dir: string, opts: { prefix?: string; override?: Record<string, Uint8Array>; corrupt?: string } = {}): typeof fetch {
  const prefix = opts.prefix ?? '/models/default/';
  return (async (input: RequestInfo | URL) => {
    const path = decodeURIComponent(new URL(String(input)).pathname);
    const rel = path.startsWith(prefix) ? path.slice(prefix.length) : undefined;
    try {
      if (rel === undefined) throw new Error('outside the folder');
      const buf = new Uint8Array(opts.override?.[rel] ?? readBuffer(resolve(dir, rel)));
      if (rel === opts.corrupt) buf[Math.min(100, buf.length - 1)] ^= 1;
      return new Response(buf, { headers: { 'Content-Length': String(buf.length) } });
    } catch {
      return new Response('not found', { status: 404, statusText: 'Not Found' });
    }
  }) as typeof fetch;
}

/** A manifest as read from disk, before validation: schema 1 names the DDIM step count `default_steps`. */
export type RawManifest = Manifest & { scheduler: { default_steps?: number } };

/** The shipped model's manifest.json, parsed afresh each call (tests edit their copy). */
export function shippedManifest(modelDir = MODEL_DIR): RawManifest {
  return JSON.parse(readFileSync(resolve(modelDir, 'manifest.json'), 'utf8')) as RawManifest;
}

/**
 * A copy of `m` without closure guidance (contract section 6a) and without an articulation gain
 * (section 6b): no `graphs.closure`, no `closure` or `articulation` block, no hashes for their
 * files. A plain model (the loop of section 6 alone) of the same schema version; `m` itself is
 * left alone. Tests of the plain loop use it so that they hold whether or not the shipped model
 * is guided or gained.
 */
export function withoutGuidance<M extends Manifest>(m: M): M {
  const out = structuredClone(m);
  const files = [out.graphs.closure?.file, out.closure?.pose.file, out.articulation?.weights.file];
  delete out.graphs.closure;
  delete out.closure;
  delete out.articulation;
  for (const f of files) if (f !== undefined) delete out.files[f];
  return out;
}

/**
 * A copy of `m` (any schema version) converted to `version`, without closure guidance or a gain:
 * schema 1 names the step count `scheduler.default_steps` and has no `windows.lookahead_samples`;
 * schemas 2 to 4 name it `ddim_steps` and carry the look-ahead (contract section 2). Tests of the
 * older readers build their manifests with this, so that they read a real manifest of that
 * version whichever one the shipped model has.
 */
export function asSchema(m: Manifest, version: 1 | 2 | 3 | 4): RawManifest {
  const out = withoutGuidance(m) as RawManifest;
  const steps = out.scheduler.ddim_steps ?? out.scheduler.default_steps;
  delete (out.scheduler as Partial<RawManifest['scheduler']>).ddim_steps;
  delete out.scheduler.default_steps;
  delete (out.windows as Partial<Manifest['windows']>).lookahead_samples;
  out.schema_version = version;
  if (version === 1) {
    out.scheduler.default_steps = steps;
  } else {
    out.scheduler.ddim_steps = steps!;
    const w = out.windows;
    w.lookahead_samples = w.audio_window - w.audio_left - Math.floor((w.n_obs * out.sample_rate) / out.fps);
  }
  return out;
}

export function readBuffer(path: string): ArrayBuffer {
  const b = readFileSync(path);
  return b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer;
}

export function loadGolden(modelDir = MODEL_DIR) {
  const index = JSON.parse(readFileSync(resolve(modelDir, 'golden/index.json'), 'utf8')) as GoldenIndex;
  const tensor = (key: string): Float32Array | BigInt64Array => {
    const t = index.tensors[key];
    if (!t) throw new Error(`golden/index.json has no tensor ${key}`);
    const buf = readBuffer(resolve(modelDir, 'golden', t.file));
    return t.dtype === 'int64' ? new BigInt64Array(buf) : new Float32Array(buf);
  };
  return { index, tensor, f32: (key: string) => tensor(key) as Float32Array };
}

export function maxAbs(a: ArrayLike<number>, b: ArrayLike<number>): number {
  if (a.length !== b.length) throw new Error(`length ${a.length} != ${b.length}`);
  let m = 0;
  for (let i = 0; i < a.length; i++) m = Math.max(m, Math.abs(a[i] - b[i]));
  return m;
}

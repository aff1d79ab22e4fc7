import { describe, expect, it } from 'vitest';
import { FacePolicyError } from '../../src/core/errors';
import { loadModel, sha256Hex } from '../../src/player/model-loader';
import { modelFiles, modelGraphNames, readArticulationWeights, supportedSteps, validateManifest, type Manifest } from '../../src/core/manifest';
import { asSchema, folderFetch, MODEL_DIR, shippedManifest as raw, withoutGuidance } from './golden';

function problem(mutate: (m: Manifest) => void): FacePolicyError {
  const m = raw();
  mutate(m);
  try { validateManifest(m, 'models/x/manifest.json'); } catch (e) { if (e instanceof FacePolicyError) return e; throw e; }
  throw new Error('expected the manifest to be refused');
}

/** fetch() over the model folder on disk, optionally corrupting one file. */
const diskFetch = (corrupt?: string) => folderFetch(MODEL_DIR, { corrupt });

describe('manifest validation', () => {
  it('accepts the exported default model', () => {
    const m = validateManifest(raw(), 'manifest.json');
    expect(m.vertex_count).toBeGreaterThan(0);
    expect(supportedSteps(m)[0]).toBe(1);
    expect(supportedSteps(m)).toContain(m.scheduler.ddim_steps);
  });

  it('refuses another schema version with advice', () => {
    const e = problem((m) => { m.schema_version = 5; });
    expect(e.code).toBe('manifest-invalid');
    expect(e.message).toMatch(/schema_version 5, but this app reads versions 1, 2, 3 and 4\. Re-export/);
  });

  it('reads version 1 with version 2\'s names: ddim_steps from default_steps, the look-ahead computed', () => {
    const v1 = asSchema(raw(), 1);
    expect([v1.schema_version, 'ddim_steps' in v1.scheduler, 'lookahead_samples' in v1.windows]).toEqual([1, false, false]);
    const m = validateManifest(structuredClone(v1), 'manifest.json');
    expect(m.scheduler.ddim_steps).toBe(v1.scheduler.default_steps);
    expect(m.scheduler.ddim_steps).toBeGreaterThan(0);
    expect(m.windows.lookahead_samples).toBe(6668); // contract v2's value for these windows
  });

  it('reads version 2 and checks its look-ahead against the windows', () => {
    const v2 = () => asSchema(raw(), 2);
    expect(v2().schema_version).toBe(2);
    const m = validateManifest(v2(), 'manifest.json');
    expect([m.scheduler.ddim_steps, m.windows.lookahead_samples]).toEqual([validateManifest(raw(), 'manifest.json').scheduler.ddim_steps, 6668]);
    const e = problem((x) => Object.assign(x, v2(), { windows: { ...v2().windows, lookahead_samples: 6000 } }));
    expect(e.message).toMatch(/windows.lookahead_samples is 6000, but audio_window - audio_left - floor\(n_obs \* sample_rate \/ fps\) = 6668/);
    const noSteps = problem((x) => { Object.assign(x, v2()); delete (x.scheduler as Partial<Manifest['scheduler']>).ddim_steps; });
    expect(noSteps.message).toMatch(/scheduler.ddim_steps undefined is not among the listed step counts/);
  });

  it.each([
    ['windows that do not fit the horizon', (m: Manifest) => { m.windows.n_act = 12; }, /n_obs=8, n_act=12 do not fit horizon 16/],
    ['an audio window that disagrees with the rates', (m: Manifest) => { m.windows.audio_window += 1; }, /windows.audio_window is \d+, but audio_left/],
    ['a graph input with the wrong vertex count', (m: Manifest) => { m.graphs.perception.inputs[0].shape[2] = 100; }, /graphs.perception states has shape \["batch",8,100,3\]/],
    ['a missing graph tensor', (m: Manifest) => { m.graphs.denoiser.inputs = m.graphs.denoiser.inputs.filter((t) => t.name !== 'timestep'); }, /graphs.denoiser.inputs lacks "timestep"/],
    ['a timestep list that does not start at T - 1', (m: Manifest) => { m.scheduler.timesteps['2'] = [98, 50]; }, /scheduler.timesteps\[2\] is \[98,50\]: not 2 descending timesteps starting at 99/],
    ['a timestep list that is not descending', (m: Manifest) => { m.scheduler.timesteps['3'] = [99, 20, 40]; }, /scheduler.timesteps\[3\]/],
    ['a lip index beyond the mesh', (m: Manifest) => { m.regions.lip.push(m.vertex_count); }, /regions.lip must be a non-empty list of vertex indices below vertex_count/],
    ['a file without a hash', (m: Manifest) => { delete m.files[m.graphs.denoiser.file]; }, /files has no sha256 for denoiser.onnx/],
    ['a stochastic scheduler', (m: Manifest) => { m.scheduler.eta = 1; }, /deterministic DDIM/],
    ['a starting-noise scale above 1', (m: Manifest) => { m.scheduler.initial_noise_scale = 1.5; }, /scheduler.initial_noise_scale must be a number in \(0, 1\], got 1.5/],
  ])('refuses %s', (_name, mutate, message) => {
    const e = problem(mutate);
    expect(e.code).toBe('manifest-invalid');
    expect(e.message).toMatch(message);
    expect(e.message).toContain('models/x/manifest.json');
  });

  it('lists every problem at once', () => {
    const e = problem((m) => { m.fps = -1; m.actions.beta = 0; });
    expect(e.message).toMatch(/fps must be a positive number/);
    expect(e.message).toMatch(/actions.beta must be positive/);
  });
});

/**
 * The default model's manifest as schema 3 with closure guidance (contract section 6a): a detector
 * graph and a pose file, whose hashes are `hashes` (placeholders unless a test serves the files).
 */
function guided(hashes: { onnx: string; bin: string } = { onnx: 'a'.repeat(64), bin: 'b'.repeat(64) }): Manifest {
  const m = asSchema(raw(), 3);
  const H = m.windows.horizon, A = m.graphs.audio_encoder.outputs[0].shape[2];
  m.graphs.closure = {
    file: 'closure.onnx',
    inputs: [{ name: 'audio_features', shape: ['batch', H, A], dtype: 'float32' }],
    outputs: [{ name: 'closure', shape: ['batch', H], dtype: 'float32' }],
  };
  m.closure = { graph: 'closure', pose: { file: 'closure.bin', dtype: 'float32', shape: [m.vertex_count, 4] }, from: 0.02, to: 0.2, viseme: 'PP', method: 'test' };
  m.files['closure.onnx'] = hashes.onnx;
  m.files['closure.bin'] = hashes.bin;
  return m;
}

function guidedProblem(mutate: (m: Manifest) => void): FacePolicyError {
  return problem((m) => { Object.assign(m, guided()); mutate(m); });
}

describe('closure guidance in the manifest (schema 3)', () => {
  it('accepts a guided manifest and lists closure.onnx and closure.bin among the files to load', () => {
    const m = validateManifest(guided(), 'manifest.json');
    expect(m.closure!.pose.shape).toEqual([m.vertex_count, 4]);
    const files = modelFiles(m);
    expect(files.map((f) => f.file)).toEqual(['audio_encoder.onnx', 'perception.onnx', 'denoiser.onnx', 'closure.onnx', m.template.file, 'closure.bin']);
    expect(files.find((f) => f.file === 'closure.onnx')).toMatchObject({ key: 'closure', graph: true, sha256: 'a'.repeat(64) });
    expect(files.find((f) => f.file === 'closure.bin')).toMatchObject({ key: 'closure_pose', graph: false, sha256: 'b'.repeat(64) });
    // A model without guidance needs only its graphs and template.
    expect(modelFiles(validateManifest(withoutGuidance(raw()), 'manifest.json')).map((f) => f.file)).toEqual(['audio_encoder.onnx', 'perception.onnx', 'denoiser.onnx', m.template.file]);
  });

  it('runs a schema-2 manifest unguided, whatever closure fields it carries (as the Python reader does)', () => {
    const m = guided();
    m.schema_version = 2;
    const read = validateManifest(m, 'manifest.json');
    expect([read.closure, read.graphs.closure]).toEqual([undefined, undefined]);
    expect(modelFiles(read).map((f) => f.file)).not.toContain('closure.bin');
  });

  const V = raw().vertex_count;
  it.each([
    ['a detector graph without the closure block', (m: Manifest) => { delete m.closure; }, /graphs.closure is present but the closure block is missing/],
    ['a closure block without its graph', (m: Manifest) => { delete m.graphs.closure; }, /closure is present but graphs.closure is missing/],
    ['a block that names another graph', (m: Manifest) => { (m.closure as { graph: string }).graph = 'viseme'; }, /closure.graph is "viseme", expected "closure"/],
    ['detector features of another width than the encoder\'s', (m: Manifest) => { m.graphs.closure!.inputs[0].shape[2] = 64; }, /graphs.closure audio_features has shape \["batch",16,64\], expected \["batch",16,128\]/],
    ['a detector output that is not one value per horizon row', (m: Manifest) => { m.graphs.closure!.outputs[0].shape = ['batch', 16, 1]; }, /graphs.closure closure has shape \["batch",16,1\], expected \["batch",16\]/],
    ['a detector without its output', (m: Manifest) => { m.graphs.closure!.outputs[0].name = 'visemes'; }, /graphs.closure.outputs lacks "closure" \(has visemes\)/],
    ['a detector with a float16 input', (m: Manifest) => { (m.graphs.closure!.inputs[0] as { dtype: string }).dtype = 'float16'; }, /graphs.closure audio_features has dtype float16, expected float32/],
    ['a float16 pose', (m: Manifest) => { (m.closure!.pose as { dtype: string }).dtype = 'float16'; }, /closure.pose.dtype is "float16", expected "float32"/],
    ['a pose without weights', (m: Manifest) => { m.closure!.pose.shape = [V, 3]; }, new RegExp(`closure.pose.shape is \\[${V},3\\], expected \\[${V}, 4\\]`)],
    ['a pose for another mesh', (m: Manifest) => { m.closure!.pose.shape = [V - 1, 4]; }, /closure.pose.shape is \[\d+,4\], expected/],
    ['a range that is empty', (m: Manifest) => { m.closure!.from = 0.2; m.closure!.to = 0.2; }, /closure.from 0.2 and closure.to 0.2 must satisfy 0 <= from < to <= 1/],
    ['a range above 1', (m: Manifest) => { m.closure!.to = 1.5; }, /closure.from 0.02 and closure.to 1.5 must satisfy 0 <= from < to <= 1/],
    ['a range below 0', (m: Manifest) => { m.closure!.from = -0.1; }, /closure.from -0.1 and closure.to 0.2 must satisfy/],
    ['a range bound that is not a number', (m: Manifest) => { (m.closure as unknown as { to: string }).to = '0.2'; }, /closure.to must be a finite number \(got "0.2"\)/],
    ['a pose file outside the folder', (m: Manifest) => { m.closure!.pose.file = '../closure.bin'; }, /closure.pose.file is "..\/closure.bin", which/],
    ['a detector file given as a URL', (m: Manifest) => { m.graphs.closure!.file = 'https://example.org/closure.onnx'; }, /graphs.closure.file is "https:\/\/example.org\/closure.onnx", which/],
    ['a pose file without a hash', (m: Manifest) => { delete m.files['closure.bin']; }, /files has no sha256 for closure.bin/],
    ['a detector file without a hash', (m: Manifest) => { delete m.files['closure.onnx']; }, /files has no sha256 for closure.onnx/],
    ['a closure block that is not an object', (m: Manifest) => { (m as { closure: unknown }).closure = 'on'; }, /closure must be an object \{graph, pose, from, to\} \(got "on"\)/],
  ])('refuses %s', (_name, mutate, message) => {
    const e = guidedProblem(mutate);
    expect(e.code).toBe('manifest-invalid');
    expect(e.message).toMatch(message);
    expect(e.message).toContain('models/x/manifest.json');
  });
});

/**
 * The default model's manifest as schema 4 with an articulation gain (contract section 6b) and
 * without closure guidance: a weights file whose hash is `hash` (a placeholder unless a test
 * serves the file).
 */
function gained(hash = 'c'.repeat(64)): Manifest {
  const m = asSchema(raw(), 4);
  m.articulation = { gain: 1.5, dead_zone: 0.0003, weights: { file: 'articulation.bin', dtype: 'float32', shape: [m.vertex_count] }, method: 'test' };
  m.files['articulation.bin'] = hash;
  return m;
}

function gainedProblem(mutate: (m: Manifest) => void): FacePolicyError {
  return problem((m) => { Object.assign(m, gained()); mutate(m); });
}

describe('the articulation gain in the manifest (schema 4)', () => {
  it('accepts a manifest with a gain and lists articulation.bin among the files to load', () => {
    const m = validateManifest(gained(), 'manifest.json');
    expect(m.articulation).toMatchObject({ gain: 1.5, dead_zone: 0.0003, weights: { shape: [m.vertex_count] } });
    const files = modelFiles(m);
    expect(files.map((f) => f.file)).toEqual(['audio_encoder.onnx', 'perception.onnx', 'denoiser.onnx', m.template.file, 'articulation.bin']);
    expect(files.find((f) => f.file === 'articulation.bin')).toMatchObject({ key: 'articulation_weights', field: 'articulation.weights.file', graph: false, sha256: 'c'.repeat(64) });
    // With closure guidance too: both blocks' files.
    const both = guided();
    Object.assign(both, { schema_version: 4, articulation: gained().articulation });
    both.files['articulation.bin'] = 'c'.repeat(64);
    expect(modelFiles(validateManifest(both, 'manifest.json')).map((f) => f.file)).toEqual(
      ['audio_encoder.onnx', 'perception.onnx', 'denoiser.onnx', 'closure.onnx', m.template.file, 'closure.bin', 'articulation.bin']);
    // Schema 4 without the block: no gain.
    expect(validateManifest(asSchema(raw(), 4), 'manifest.json').articulation).toBeUndefined();
  });

  it('emits a schema-3 manifest\'s frames ungained, whatever articulation fields it carries', () => {
    const m = gained();
    m.schema_version = 3;
    const read = validateManifest(m, 'manifest.json');
    expect(read.articulation).toBeUndefined();
    expect(modelFiles(read).map((f) => f.file)).not.toContain('articulation.bin');
    // Even a broken block: it is not read at all.
    const broken = gained();
    Object.assign(broken, { schema_version: 3, articulation: { gain: 'big' } });
    expect(validateManifest(broken, 'manifest.json').articulation).toBeUndefined();
  });

  const V = raw().vertex_count;
  type Loose = { articulation: Record<string, unknown> & { weights: Record<string, unknown> } };
  const loose = (m: Manifest) => m as unknown as Loose;
  it.each([
    ['a block that is not an object', (m: Manifest) => { (m as { articulation: unknown }).articulation = 1.5; }, /articulation must be an object \{gain, dead_zone, weights\} \(got 1.5\)/],
    ['a gain of 0', (m: Manifest) => { m.articulation!.gain = 0; }, /articulation.gain must be a finite number with 0 < gain <= 4 \(got 0\)/],
    ['a negative gain', (m: Manifest) => { m.articulation!.gain = -1; }, /articulation.gain must be a finite number with 0 < gain <= 4 \(got -1\)/],
    ['a gain above 4', (m: Manifest) => { m.articulation!.gain = 4.5; }, /articulation.gain must be a finite number with 0 < gain <= 4 \(got 4.5\)/],
    ['a gain that is not a number', (m: Manifest) => { loose(m).articulation.gain = '1.5'; }, /articulation.gain must be a finite number with 0 < gain <= 4 \(got "1.5"\)/],
    ['a missing gain', (m: Manifest) => { delete loose(m).articulation.gain; }, /articulation.gain must be a finite number/],
    ['a negative dead zone', (m: Manifest) => { m.articulation!.dead_zone = -0.001; }, /articulation.dead_zone must be a finite number >= 0, in metres \(got -0.001\)/],
    ['a dead zone that is not a number', (m: Manifest) => { loose(m).articulation.dead_zone = null; }, /articulation.dead_zone must be a finite number >= 0, in metres \(got null\)/],
    ['weights that are not an object', (m: Manifest) => { (loose(m).articulation as Record<string, unknown>).weights = 'articulation.bin'; }, /articulation.weights must be \{file, dtype, shape\} \(got "articulation.bin"\)/],
    ['weights without a file', (m: Manifest) => { delete loose(m).articulation.weights.file; }, /articulation.weights.file must name a file \(got undefined\)/],
    ['float16 weights', (m: Manifest) => { loose(m).articulation.weights.dtype = 'float16'; }, /articulation.weights.dtype is "float16", expected "float32"/],
    ['weights for another mesh', (m: Manifest) => { m.articulation!.weights.shape = [V - 1]; }, new RegExp(`articulation.weights.shape is \\[${V - 1}\\], expected \\[${V}\\] \\(one weight per vertex\\)`)],
    ['weights of another shape', (m: Manifest) => { loose(m).articulation.weights.shape = [V, 1]; }, new RegExp(`articulation.weights.shape is \\[${V},1\\], expected \\[${V}\\]`)],
    ['a weights file outside the folder', (m: Manifest) => { m.articulation!.weights.file = '../articulation.bin'; }, /articulation.weights.file is "..\/articulation.bin", which/],
    ['a weights file without a hash', (m: Manifest) => { delete m.files['articulation.bin']; }, /files has no sha256 for articulation.bin/],
  ])('refuses %s', (_name, mutate, message) => {
    const e = gainedProblem(mutate);
    expect(e.code).toBe('manifest-invalid');
    expect(e.message).toMatch(message);
    expect(e.message).toContain('models/x/manifest.json');
  });

  it('accepts the ends of the ranges: a gain of 4, a gain below 1, no dead zone', () => {
    for (const [gain, dead_zone] of [[4, 0], [0.5, 0.002], [1, 0]]) {
      const m = gained();
      Object.assign(m.articulation!, { gain, dead_zone });
      expect(validateManifest(m, 'manifest.json').articulation).toMatchObject({ gain, dead_zone });
    }
  });
});

describe('readArticulationWeights', () => {
  const V = raw().vertex_count;
  const bytes = (w: Float32Array) => w.buffer.slice(w.byteOffset, w.byteOffset + w.byteLength) as ArrayBuffer;
  const ramp = () => Float32Array.from({ length: V }, (_, i) => (i % 11) / 10);

  it('reads one weight per vertex, a copy of the bytes', () => {
    const w = ramp(), buf = bytes(w);
    const read = readArticulationWeights(buf, V, 'models/x/articulation.bin');
    expect(Array.from(read)).toEqual(Array.from(w));
    expect(read.buffer).not.toBe(buf);
  });

  it('refuses a file of the wrong size, naming it and the size it needs', () => {
    expect(() => readArticulationWeights(bytes(ramp()).slice(0, 4 * V - 4), V, 'models/x/articulation.bin'))
      .toThrow(new RegExp(`models/x/articulation\\.bin is ${4 * V - 4} bytes, but articulation.weights needs ${4 * V} \\(${V} vertices x 1 float32 weight\\)\\. Re-export the model\\.`));
  });

  it.each([[Number.NaN, 'NaN'], [Number.POSITIVE_INFINITY, 'Infinity'], [-0.25, '-0.25'], [1.5, '1.5']])('refuses a weight of %s, naming the vertex', (bad, shown) => {
    const w = ramp();
    w[17] = bad;
    let err: unknown;
    try { readArticulationWeights(bytes(w), V, 'models/x/articulation.bin'); } catch (e) { err = e; }
    expect(err).toBeInstanceOf(FacePolicyError);
    expect((err as FacePolicyError).code).toBe('model-load-failed');
    expect((err as FacePolicyError).message).toBe(`models/x/articulation.bin: vertex 17 has the articulation weight ${shown}, which is not a number in [0, 1]. Re-export the model.`);
  });
});

describe('model loading', () => {
  it('loads every file and checks its sha256', async () => {
    const progress: number[] = [];
    const model = await loadModel('http://localhost/models/default/', (p) => progress.push(p.loaded), diskFetch());
    expect(await sha256Hex(model.graphs.denoiser)).toBe(model.manifest.files[model.manifest.graphs.denoiser.file]);
    expect(model.template.byteLength).toBeGreaterThan(0);
    expect(progress.length).toBeGreaterThan(3);
    // Every file the model needs, a guided model's closure.onnx and closure.bin and a gained
    // model's articulation.bin too, is loaded and counted.
    const m = model.manifest;
    expect(Object.keys(model.graphs).sort()).toEqual(modelGraphNames(m).sort());
    expect(model.closurePose !== undefined).toBe(m.closure !== undefined);
    expect(model.articulationWeights !== undefined).toBe(m.articulation !== undefined);
    if (m.graphs.closure) expect(await sha256Hex(model.graphs.closure!)).toBe(m.files[m.graphs.closure.file]);
    const extras = (model.closurePose?.byteLength ?? 0) + (model.articulationWeights?.byteLength ?? 0);
    expect(progress[progress.length - 1]).toBe(modelGraphNames(m).reduce((s, g) => s + model.graphs[g]!.byteLength, model.template.byteLength + extras));
  });

  it('refuses a file whose bytes do not match the manifest', async () => {
    const err = await loadModel('http://localhost/models/default/', undefined, diskFetch('perception.onnx')).catch((e) => e);
    expect(err).toBeInstanceOf(FacePolicyError);
    expect(err.code).toBe('hash-mismatch');
    expect(err.message).toMatch(/perception\.onnx failed its integrity check/);
  });

  /** The default folder served as a guided model: its manifest with guidance, closure.onnx and closure.bin added. */
  async function guidedFetch(pose: Uint8Array, corrupt?: string): Promise<typeof fetch> {
    // The loader hashes and caps closure.onnx but never parses it (the sessions do): these bytes stand in for it.
    const onnx = new TextEncoder().encode('closure detector bytes, hash-checked by the loader');
    const bytes = (u: Uint8Array) => u.buffer.slice(u.byteOffset, u.byteOffset + u.byteLength) as ArrayBuffer;
    const m = guided({ onnx: await sha256Hex(bytes(onnx)), bin: await sha256Hex(bytes(pose)) });
    return folderFetch(MODEL_DIR, { corrupt, override: { 'manifest.json': new TextEncoder().encode(JSON.stringify(m)), 'closure.onnx': onnx, 'closure.bin': pose } });
  }
  const V = raw().vertex_count;
  const posePattern = () => new Uint8Array(Float32Array.from({ length: V * 4 }, (_, i) => (i % 4 === 3 ? (i % 7) / 7 : 0.001 * i)).buffer);

  it('loads a guided model\'s closure detector and pose, hash-checked', async () => {
    const pose = posePattern();
    const progress: number[] = [];
    const model = await loadModel('http://localhost/models/default/', (p) => progress.push(p.total), await guidedFetch(pose), { cache: false });
    expect(new TextDecoder().decode(model.graphs.closure)).toMatch(/closure detector bytes/);
    expect(Array.from(model.closurePose!)).toEqual(Array.from(new Float32Array(pose.buffer)));
    const sizes = Object.values(model.graphs).reduce((s, b) => s + b.byteLength, model.template.byteLength + pose.byteLength);
    expect(progress[progress.length - 1]).toBe(sizes);
  });

  it('refuses a guided model whose closure.bin does not match its hash', async () => {
    const err = await loadModel('http://localhost/models/default/', undefined, await guidedFetch(posePattern(), 'closure.bin'), { cache: false }).catch((e) => e);
    expect(err.code).toBe('hash-mismatch');
    expect(err.message).toMatch(/closure\.bin failed its integrity check/);
  });

  it('refuses a closure.bin of the wrong size, naming it', async () => {
    const short = posePattern().slice(0, V * 12);
    const err = await loadModel('http://localhost/models/default/', undefined, await guidedFetch(short), { cache: false }).catch((e) => e);
    expect(err).toBeInstanceOf(FacePolicyError);
    expect(err.message).toMatch(new RegExp(`models/default/closure\\.bin is ${V * 12} bytes, but closure.pose needs ${V * 16} \\(${V} vertices x 4 float32`));
  });

  it('refuses a closure.bin with a weight outside [0, 1]', async () => {
    const bad = new Float32Array(posePattern().buffer.slice(0));
    bad[4 * 10 + 3] = 1.5;
    const err = await loadModel('http://localhost/models/default/', undefined, await guidedFetch(new Uint8Array(bad.buffer)), { cache: false }).catch((e) => e);
    expect(err.message).toMatch(/closure\.bin: vertex 10 has a non-finite position or a weight outside \[0, 1\]/);
  });

  /** The default folder served as a model with a gain: its manifest with the block, and articulation.bin. */
  async function gainedFetch(weights: Uint8Array, corrupt?: string): Promise<typeof fetch> {
    const bytes = weights.buffer.slice(weights.byteOffset, weights.byteOffset + weights.byteLength) as ArrayBuffer;
    const m = gained(await sha256Hex(bytes));
    return folderFetch(MODEL_DIR, { corrupt, override: { 'manifest.json': new TextEncoder().encode(JSON.stringify(m)), 'articulation.bin': weights } });
  }
  const weightsPattern = () => new Uint8Array(Float32Array.from({ length: V }, (_, i) => (i % 9) / 8).buffer);

  it('loads the articulation weights of a model with a gain, hash-checked', async () => {
    const weights = weightsPattern();
    const model = await loadModel('http://localhost/models/default/', undefined, await gainedFetch(weights), { cache: false });
    expect(model.manifest.articulation!.gain).toBe(1.5);
    expect(Array.from(model.articulationWeights!)).toEqual(Array.from(new Float32Array(weights.buffer)));
    expect(model.cache!.fromNetwork).toContain('articulation.bin');
  });

  it('refuses articulation.bin when it does not match its hash, or is of the wrong size', async () => {
    const corrupt = await loadModel('http://localhost/models/default/', undefined, await gainedFetch(weightsPattern(), 'articulation.bin'), { cache: false }).catch((e) => e);
    expect(corrupt.code).toBe('hash-mismatch');
    expect(corrupt.message).toMatch(/articulation\.bin failed its integrity check/);
    const short = await loadModel('http://localhost/models/default/', undefined, await gainedFetch(weightsPattern().slice(0, 4 * V - 8)), { cache: false }).catch((e) => e);
    expect(short.code).toBe('model-load-failed');
    expect(short.message).toMatch(new RegExp(`models/default/articulation\\.bin is ${4 * V - 8} bytes, but articulation.weights needs ${4 * V}`));
  });

  it('says which file is missing', async () => {
    const err = await loadModel('http://localhost/models/nothing/', undefined, diskFetch()).catch((e) => e);
    expect(err.code).toBe('model-load-failed');
    expect(err.message).toMatch(/models\/nothing\/manifest.json: HTTP 404/);
  });
});

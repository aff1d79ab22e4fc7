import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { FacePolicyError } from '../../src/core/errors';
import { loadModel, sha256Hex } from '../../src/player/model-loader';
import { supportedSteps, validateManifest, type Manifest } from '../../src/core/manifest';
import { MODEL_DIR, readBuffer } from './golden';

const raw = () => JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8')) as Manifest;

function problem(mutate: (m: Manifest) => void): FacePolicyError {
  const m = raw();
  mutate(m);
  try { validateManifest(m, 'models/x/manifest.json'); } catch (e) { if (e instanceof FacePolicyError) return e; throw e; }
  throw new Error('expected the manifest to be refused');
}

/** fetch() over the model folder on disk, optionally corrupting one file. */
function diskFetch(corrupt?: string): typeof fetch {
  return (async (input: RequestInfo | URL) => {
    const url = new URL(String(input));
    const rel = decodeURIComponent(url.pathname).replace(/^\/models\/default\//, '');
    try {
      const buf = new Uint8Array(readBuffer(resolve(MODEL_DIR, rel)));
      if (rel === corrupt) buf[100] ^= 1;
      return new Response(buf, { headers: { 'Content-Length': String(buf.length) } });
    } catch {
      return new Response('not found', { status: 404, statusText: 'Not Found' });
    }
  }) as typeof fetch;
}

describe('manifest validation', () => {
  it('accepts the exported default model', () => {
    const m = validateManifest(raw(), 'manifest.json');
    expect(m.vertex_count).toBeGreaterThan(0);
    expect(supportedSteps(m)[0]).toBe(1);
    expect(supportedSteps(m)).toContain(m.scheduler.ddim_steps);
  });

  it('refuses another schema version with advice', () => {
    const e = problem((m) => { m.schema_version = 3; });
    expect(e.code).toBe('manifest-invalid');
    expect(e.message).toMatch(/schema_version 3, but this app reads versions 1 and 2\. Re-export/);
  });

  it('reads version 1 with version 2\'s names: ddim_steps from default_steps, the look-ahead computed', () => {
    const v1 = raw() as Manifest & { scheduler: { default_steps?: number } };
    expect(v1.schema_version).toBe(1);
    const m = validateManifest(v1, 'manifest.json');
    expect(m.scheduler.ddim_steps).toBe(v1.scheduler.default_steps);
    expect(m.windows.lookahead_samples).toBe(6668); // contract v2's value for these windows
  });

  it('reads version 2 and checks its look-ahead against the windows', () => {
    const v2 = () => {
      const m = raw() as Manifest & { scheduler: { default_steps?: number } };
      m.schema_version = 2;
      m.scheduler.ddim_steps = m.scheduler.default_steps!;
      delete m.scheduler.default_steps;
      m.windows.lookahead_samples = 6668;
      return m;
    };
    const m = validateManifest(v2(), 'manifest.json');
    expect([m.scheduler.ddim_steps, m.windows.lookahead_samples]).toEqual([1, 6668]);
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

describe('model loading', () => {
  it('loads every file and checks its sha256', async () => {
    const progress: number[] = [];
    const model = await loadModel('http://localhost/models/default/', (p) => progress.push(p.loaded), diskFetch());
    expect(await sha256Hex(model.graphs.denoiser)).toBe(model.manifest.files[model.manifest.graphs.denoiser.file]);
    expect(model.template.byteLength).toBeGreaterThan(0);
    expect(progress.length).toBeGreaterThan(3);
    expect(progress[progress.length - 1]).toBe(
      ['audio_encoder', 'perception', 'denoiser'].reduce((s, g) => s + (model.graphs as Record<string, ArrayBuffer>)[g].byteLength, model.template.byteLength));
  });

  it('refuses a file whose bytes do not match the manifest', async () => {
    const err = await loadModel('http://localhost/models/default/', undefined, diskFetch('perception.onnx')).catch((e) => e);
    expect(err).toBeInstanceOf(FacePolicyError);
    expect(err.code).toBe('hash-mismatch');
    expect(err.message).toMatch(/perception\.onnx failed its integrity check/);
  });

  it('says which file is missing', async () => {
    const err = await loadModel('http://localhost/models/nothing/', undefined, diskFetch()).catch((e) => e);
    expect(err.code).toBe('model-load-failed');
    expect(err.message).toMatch(/models\/nothing\/manifest.json: HTTP 404/);
  });
});

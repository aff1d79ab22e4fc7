import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import * as ort from 'onnxruntime-web';
import { beforeAll, describe, expect, it } from 'vitest';
import { validateManifest, type Manifest } from '../../src/core/manifest';
import { AudioStream, PolicyStream, type StepRecord } from '../../src/core/policy';
import { OrtGraphs } from '../../workers/ort-graphs';
import { loadGolden, maxAbs, MODEL_DIR, readBuffer } from './golden';
import { readTemplateGlb } from './template-glb';

// The model's golden vectors, run through onnxruntime-web's WASM backend under Node.
ort.env.wasm.numThreads = 1;

let manifest: Manifest;
let graphs: OrtGraphs;
const golden = loadGolden();

beforeAll(async () => {
  manifest = validateManifest(JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8')), 'manifest.json');
  const buffers = {
    audio_encoder: readBuffer(resolve(MODEL_DIR, manifest.graphs.audio_encoder.file)),
    perception: readBuffer(resolve(MODEL_DIR, manifest.graphs.perception.file)),
    denoiser: readBuffer(resolve(MODEL_DIR, manifest.graphs.denoiser.file)),
  };
  graphs = await OrtGraphs.create(ort, manifest, buffers, 'wasm');
});

describe('golden vectors (onnxruntime-web WASM in Node)', () => {
  it('each graph reproduces its expected output', async () => {
    const tol = golden.index.tolerance.graphs;
    const c = golden.index.cases;
    const f = (k: string) => golden.f32(k);
    const feats = await graphs.encodeAudio(f(c.audio_encoder.inputs.audio));
    expect(maxAbs(feats, f(c.audio_encoder.outputs.audio_features))).toBeLessThan(tol);
    const obs = await graphs.observe(f(c.perception.inputs.states), f(c.perception.inputs.audio_features));
    expect(maxAbs(obs, f(c.perception.outputs.observation))).toBeLessThan(tol);
    const t = Number((golden.tensor(c.denoiser.inputs.timestep) as BigInt64Array)[0]);
    const noise = await graphs.predictNoise(f(c.denoiser.inputs.noisy_actions), t, f(c.denoiser.inputs.observation));
    expect(maxAbs(noise, f(c.denoiser.outputs.noise))).toBeLessThan(tol);
  });

  it('the template mesh in template.glb is the model\'s template', () => {
    const fromGlb = readTemplateGlb(resolve(MODEL_DIR, manifest.template.file), manifest.template.mesh).restPositions;
    const first = golden.f32(golden.index.stream.steps[0].states as string).subarray(0, manifest.vertex_count * 3);
    expect(fromGlb.length).toBe(manifest.vertex_count * 3);
    expect(maxAbs(fromGlb, first)).toBe(0);
  });

  it('the streaming loop matches the Python reference step by step', async () => {
    const s = golden.index.stream;
    const audio = golden.f32(s.audio);
    const template = golden.f32(s.steps[0].states as string).slice(0, manifest.vertex_count * 3);
    const noises = s.steps.map((st) => golden.f32(st.noise as string));
    const loop = new PolicyStream(manifest, template, graphs, (k) => noises[k]);
    loop.ddimSteps = s.ddim_steps;
    loop.initialNoiseScale = s.noise_scale ?? 1;
    const input = new AudioStream();
    input.append(audio);
    const nFrames = loop.windows.frameCount(audio.length);
    expect(nFrames).toBe(s.n_frames);
    const frames: Float32Array[] = [template];
    const expected = golden.f32(s.frames);
    const frameSize = manifest.vertex_count * 3;
    const tol = golden.index.tolerance;
    for (const [k, st] of s.steps.entries()) {
      expect(loop.c).toBe(st.c);
      expect(loop.windows.audioWindowStart(loop.c)).toBe(st.audio_window_start);
      const window = input.window(loop.windows.audioWindowStart(loop.c), loop.audioWindow);
      expect(maxAbs(window, golden.f32(st.audio_window as string)), `step ${k} audio window`).toBe(0);
      let rec: StepRecord | undefined;
      frames.push(await loop.step(window, (r) => { rec = r; }));
      expect(maxAbs(rec!.states, golden.f32(st.states as string)), `step ${k} states`).toBeLessThan(tol.stream_frames_m);
      expect(maxAbs(rec!.audioFeatures, golden.f32(st.audio_features as string)), `step ${k} features`).toBeLessThan(tol.graphs);
      expect(maxAbs(rec!.observation, golden.f32(st.observation as string)), `step ${k} observation`).toBeLessThan(tol.graphs);
      // The DDIM sample is only stable to ~1e-3 between backends (the first step divides by
      // sqrt(alpha-bar_{T-1}) ~ 5e-4); the frames made from it are held to the tight tolerance.
      expect(maxAbs(rec!.actions, golden.f32(st.actions as string)), `step ${k} actions`).toBeLessThan(1e-2);
      // Step k emits x^{c+1} .. x^{c+n_act}: the run's frames from 1 + k n_act on (the last step is cut).
      const first = 1 + k * manifest.windows.n_act;
      const emitted = expected.subarray(first * frameSize, Math.min(first + manifest.windows.n_act, s.n_frames) * frameSize);
      expect(emitted.length, `step ${k} emits frames`).toBeGreaterThan(0);
      expect(maxAbs(rec!.frames.subarray(0, emitted.length), emitted), `step ${k} frames`).toBeLessThan(tol.stream_frames_m);
    }
    const all = new Float32Array(frames.reduce((n, f) => n + f.length, 0));
    frames.reduce((o, f) => (all.set(f, o), o + f.length), 0);
    expect(maxAbs(all.subarray(0, expected.length), expected)).toBeLessThan(tol.stream_frames_m);
    expect(loop.clampedActions).toBe(s.clamped_actions);
  });
});

import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import * as ort from 'onnxruntime-web';
import { afterAll, beforeAll, describe, expect, it } from 'vitest';
import { readArticulationWeights, readClosurePose, validateManifest, type Manifest } from '../../src/core/manifest';
import { AudioStream, PolicyStream, type StepRecord } from '../../src/core/policy';
import { OrtGraphs, type GraphBuffers } from '../../workers/ort-graphs';
import { loadGolden, maxAbs, readBuffer } from './golden';
import { readTemplateGlb } from './template-glb';

// A model folder's golden vectors, run through onnxruntime-web's WASM backend under Node.
ort.env.wasm.numThreads = 1;

/** A model folder opened for the golden checks: its manifest, sessions, golden vectors and closure pose. */
export interface GoldenModel {
  dir: string;
  manifest: Manifest;
  graphs: OrtGraphs;
  golden: ReturnType<typeof loadGolden>;
  /** closure.bin of a guided model (contract section 6a). */
  closurePose?: Float32Array;
  /** articulation.bin of a model with a gain (contract section 6b). */
  articulationWeights?: Float32Array;
}

export async function openGoldenModel(dir: string): Promise<GoldenModel> {
  const manifest = validateManifest(JSON.parse(readFileSync(resolve(dir, 'manifest.json'), 'utf8')), resolve(dir, 'manifest.json'));
  const buffers: GraphBuffers = {
    audio_encoder: readBuffer(resolve(dir, manifest.graphs.audio_encoder.file)),
    perception: readBuffer(resolve(dir, manifest.graphs.perception.file)),
    denoiser: readBuffer(resolve(dir, manifest.graphs.denoiser.file)),
    ...(manifest.graphs.closure ? { closure: readBuffer(resolve(dir, manifest.graphs.closure.file)) } : {}),
  };
  const poseFile = manifest.closure?.pose.file;
  const closurePose = poseFile ? readClosurePose(manifest, readBuffer(resolve(dir, poseFile)), resolve(dir, poseFile)) : undefined;
  const weightsFile = manifest.articulation?.weights.file;
  const articulationWeights = weightsFile ? readArticulationWeights(readBuffer(resolve(dir, weightsFile)), manifest.vertex_count, resolve(dir, weightsFile)) : undefined;
  const graphs = await OrtGraphs.create(ort, manifest, buffers, 'wasm');
  return { dir, manifest, graphs, golden: loadGolden(dir), closurePose, articulationWeights };
}

/** The golden stream's template (x^0) and a loop set up as the Python reference ran it. */
export function goldenLoop(model: GoldenModel): PolicyStream {
  const { manifest, graphs, golden, closurePose, articulationWeights } = model;
  const s = golden.index.stream;
  const template = golden.f32(s.steps[0].states as string).slice(0, manifest.vertex_count * 3);
  const noises = s.steps.map((st) => golden.f32(st.noise as string));
  const loop = new PolicyStream(manifest, template, graphs, (k) => noises[k], { closurePose, articulationWeights });
  loop.ddimSteps = s.ddim_steps;
  loop.initialNoiseScale = s.noise_scale ?? 1;
  return loop;
}

/**
 * The golden checks of one model folder (contract section 7): every graph case (the closure
 * detector's too, when the model has one), the template, and the streaming loop step by step
 * against the Python reference's run (guided, for a guided model; its frames gained and its
 * states not, for a model with an articulation gain). `folder` is read when the
 * suite starts, so a folder made by an earlier beforeAll works.
 */
export function describeGoldenModel(title: string, folder: () => string): void {
  describe(title, () => {
    let model: GoldenModel;
    beforeAll(async () => { model = await openGoldenModel(folder()); });
    afterAll(async () => { await model?.graphs.release(); });

    it('each graph reproduces its expected output', async () => {
      const { graphs, golden, manifest } = model;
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
      // A guided model's detector has its own case; a plain model has neither.
      expect(graphs.closure !== undefined, 'closure graph loaded').toBe(manifest.graphs.closure !== undefined);
      expect(c.closure !== undefined, 'golden closure case').toBe(manifest.graphs.closure !== undefined);
      if (c.closure) {
        const p = await graphs.closure!(f(c.closure.inputs.audio_features));
        expect(p.length).toBe(manifest.windows.horizon);
        expect(maxAbs(p, f(c.closure.outputs.closure))).toBeLessThan(tol);
      }
    });

    it('the template mesh in template.glb is the model\'s template', () => {
      const { manifest, golden } = model;
      const fromGlb = readTemplateGlb(resolve(model.dir, manifest.template.file), manifest.template.mesh).restPositions;
      const first = golden.f32(golden.index.stream.steps[0].states as string).subarray(0, manifest.vertex_count * 3);
      expect(fromGlb.length).toBe(manifest.vertex_count * 3);
      expect(maxAbs(fromGlb, first)).toBe(0);
    });

    it('the streaming loop matches the Python reference step by step', async () => {
      const { manifest, golden } = model;
      const s = golden.index.stream;
      const audio = golden.f32(s.audio);
      const loop = goldenLoop(model);
      expect(loop.closureGuidance).toBe(manifest.closure !== undefined);
      expect(loop.articulationGain).toBe(manifest.articulation?.gain ?? 1);
      const template = golden.f32(s.steps[0].states as string).slice(0, manifest.vertex_count * 3);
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
        // A guided run records the detector's probabilities of every step.
        expect(rec!.closure !== undefined, `step ${k} closure recorded`).toBe(st.closure !== undefined);
        if (st.closure !== undefined) {
          expect(maxAbs(rec!.closure!, golden.f32(st.closure as string)), `step ${k} closure`).toBeLessThan(tol.graphs);
        }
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
}

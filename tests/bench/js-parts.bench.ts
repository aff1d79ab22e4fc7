import { test } from '@playwright/test';
import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { accumulateInto } from '../../src/core/actions';
import { ddimStep } from '../../src/core/ddim';
import { readArticulationWeights, readClosurePose } from '../../src/core/manifest';
import { articulateFrames, gaussianNoise, guideFrames, PolicyStream, type PolicyGraphs } from '../../src/core/policy';
import { budget, f, manifest, MODEL_DIR, stats, table, writeSection } from './lib';

// The JavaScript of a policy step (the "rest" column of the policy-step table) piece by piece,
// and the whole step with graphs that answer at once, in this Node process: the same V8 as
// Chromium's worker, no browser around it. Box-Muller (the noise before the ziggurat) is timed
// beside it, so that a busy machine still shows the ratio. Closure guidance and the articulation
// gain are timed on every vertex (their worst case) whether or not the model has them, and the
// whole step runs them as the model has them.

/** A model file's bytes. */
function modelFile(file: string): ArrayBuffer {
  const b = readFileSync(resolve(MODEL_DIR, file));
  return b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer;
}

const BAR_MS = 2;

/** The previous noise source: xoshiro128** and Box-Muller, one log, sqrt, cos and sin per pair. */
function boxMuller(length: number): Float32Array {
  const out = new Float32Array(length);
  for (let i = 0; i < length; i += 2) {
    const u = 1 - Math.random(), v = Math.random();
    const m = Math.sqrt(-2 * Math.log(u));
    out[i] = m * Math.cos(2 * Math.PI * v);
    if (i + 1 < length) out[i + 1] = m * Math.sin(2 * Math.PI * v);
  }
  return out;
}

test('JavaScript parts of a policy step', async () => {
  const V3 = manifest.vertex_count * 3, H = manifest.windows.horizon, A = manifest.windows.n_act, O = manifest.windows.n_obs;
  const noise = gaussianNoise(3);
  const time = (fn: () => void) => {
    for (let i = 0; i < 5; i++) fn();
    const ms: number[] = [];
    for (let i = 0; i < 60; i++) { const t = performance.now(); fn(); ms.push(performance.now() - t); }
    return stats(ms);
  };
  const x = noise(0, H * V3), eps = noise(1, H * V3), buf = new Float32Array(H * V3);
  const template = Float32Array.from({ length: V3 }, (_, i) => 0.05 * Math.sin(i));
  const actions = noise(2, A * V3).map((v) => 0.01 * v);
  const frames = new Float32Array(A * V3);
  const acp = manifest.scheduler.alphas_cumprod, fin = manifest.scheduler.final_alphas_cumprod;
  const from = (O - 1) * V3, to = from + A * V3;
  // Every vertex pulled and gained, every frame inside the guidance range / beyond the dead zone.
  const V = manifest.vertex_count;
  const fullPose = Float32Array.from({ length: 4 * V }, (_, i) => (i % 4 === 3 ? 1 : template[3 * (i >> 2) + (i % 4)] - 0.002));
  const fullWeights = new Float32Array(V).fill(1);
  const moved = Float32Array.from({ length: A * V3 }, (_, i) => template[i % V3] + 0.004 * Math.sin(i));
  const halfway = new Float32Array(A).fill(0.5);
  const work = new Float32Array(A * V3);
  const parts = {
    noiseBoxMuller: time(() => { boxMuller(H * V3); }),
    noise: time(() => { noise(0, H * V3, buf); }),
    ddimUpdate: time(() => { ddimStep(x, eps, 99, 49, acp, buf, fin); }),
    ddimLastUpdate: time(() => { ddimStep(x, eps, 99, -1, acp, buf, fin, from, to); }),
    inverseAccumulate: time(() => { accumulateInto(template, actions, template, manifest.actions, frames); }),
    closureGuidance: time(() => { work.set(moved); guideFrames(work, halfway, fullPose, Math.fround(0.02), Math.fround(0.18)); }),
    articulationGain: time(() => { work.set(moved); articulateFrames(work, template, fullWeights, 1.5, 3e-4); }),
    copyOnly: time(() => { work.set(moved); }),
  };

  // The whole step: PolicyStream.step() with graphs that return at once (their outputs made
  // beforehand), noise drawn in the step as when the stream never waits, and drawn ahead.
  const feats = new Float32Array(H * 128), obs = new Float32Array(H * 256);
  // The model's own guidance and gain (its pose and weights), the detector answering at once inside the range.
  const closurePose = manifest.closure ? readClosurePose(manifest, modelFile(manifest.closure.pose.file), manifest.closure.pose.file) : undefined;
  const articulationWeights = manifest.articulation
    ? readArticulationWeights(modelFile(manifest.articulation.weights.file), V, manifest.articulation.weights.file) : undefined;
  const probabilities = new Float32Array(H).fill(manifest.closure ? (manifest.closure.from + manifest.closure.to) / 2 : 0);
  const instant: PolicyGraphs = {
    encodeAudio: async () => feats, observe: async () => obs, predictNoise: async () => eps,
    ...(manifest.closure ? { closure: async () => probabilities } : {}),
  };
  const window = new Float32Array(manifest.windows.audio_window);
  const k = manifest.scheduler.ddim_steps;
  const wholeStep = async (ahead: boolean) => {
    const loop = new PolicyStream(manifest, template, instant, gaussianNoise(1), { closurePose, articulationWeights });
    loop.ddimSteps = k;
    const ms: number[] = [];
    for (let i = 0; i < 65; i++) {
      if (ahead) loop.drawNoiseAhead();
      const t = performance.now();
      await loop.step(window);
      if (i >= 5) ms.push(performance.now() - t);
    }
    return stats(ms);
  };
  const step = { noiseInStep: await wholeStep(false), noiseAhead: await wholeStep(true) };
  const extras = [manifest.closure ? 'with closure guidance' : 'no closure guidance', manifest.articulation ? `gain ${manifest.articulation.gain}` : 'no gain'].join(', ');

  const rows = [
    [`noise for one step (H × 3V = ${H * V3} values), ziggurat`, f(parts.noise.p50, 2), f(parts.noise.p95, 2)],
    ['the same with Box-Muller (before)', f(parts.noiseBoxMuller.p50, 2), f(parts.noiseBoxMuller.p95, 2)],
    ['one DDIM update, whole sample (the first K − 1 per step)', f(parts.ddimUpdate.p50, 2), f(parts.ddimUpdate.p95, 2)],
    [`the last DDIM update, executed actions only (${A} of ${H} frames)`, f(parts.ddimLastUpdate.p50, 2), f(parts.ddimLastUpdate.p95, 2)],
    [`action inverse + accumulation (N_act = ${A} frames)`, f(parts.inverseAccumulate.p50, 2), f(parts.inverseAccumulate.p95, 2)],
    [`closure guidance, every vertex pulled (N_act frames; includes a copy of them)`, f(parts.closureGuidance.p50, 2), f(parts.closureGuidance.p95, 2)],
    [`articulation gain, every vertex weighted and beyond the dead zone (N_act frames; includes a copy)`, f(parts.articulationGain.p50, 2), f(parts.articulationGain.p95, 2)],
    ['the copy of N_act frames alone', f(parts.copyOnly.p50, 2), f(parts.copyOnly.p95, 2)],
    [`whole step at K = ${k}, graphs answering at once, noise drawn in the step (${extras})`, f(step.noiseInStep.p50, 2), f(step.noiseInStep.p95, 2)],
    [`the same, noise drawn ahead (while the stream waits for audio)`, f(step.noiseAhead.p50, 2), f(step.noiseAhead.p95, 2)],
  ];
  const text = [
    table(['part', 'p50 ms', 'p95 ms'], rows),
    '',
    budget(`the step's JavaScript ≤ ${BAR_MS} ms (noise in the step, K = ${k})`, `p50 ${f(step.noiseInStep.p50, 2)} ms, p95 ${f(step.noiseInStep.p95, 2)} ms`, step.noiseInStep.p50 <= BAR_MS),
  ].join('\n');
  writeSection('2c-js-parts', `JavaScript parts of a policy step, ${manifest.name} model (Node, same V8)`, text, { ...parts, step });
});

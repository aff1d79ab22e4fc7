import { describe, expect, it } from 'vitest';
import { accumulate, accumulateInto, maxScaledNorm } from '../../src/core/actions';
import { ddimStep } from '../../src/core/ddim';
import { validateManifest, type Manifest } from '../../src/core/manifest';
import { articulateFrames, gaussianNoise, PolicyStream, type PolicyGraphs, type StepRecord } from '../../src/core/policy';
import { maxAbs, shippedManifest, withoutGuidance } from './golden';

// The policy step reuses its buffers (sample, history, noise) from step to step; these tests hold
// it to the plain computation: same frames, a history that is the newest N_obs states, frames
// that belong to the caller. The golden test holds it to the Python reference.

// The shipped model without guidance: these stand-in graphs have no detector, and the guided
// tests below add their own (a detector of these graphs' feature width, a pose).
const base = validateManifest(withoutGuidance(shippedManifest()), 'manifest.json');
const V3 = base.vertex_count * 3;

/** The manifest with other window sizes (as a short-look-ahead model has: N_act < N_obs). */
function withWindows(horizon: number, nAct: number): Manifest {
  return { ...base, windows: { ...base.windows, horizon, n_act: nAct } };
}

/** Graphs whose outputs depend on every input, so that a wrong buffer shows in the frames. */
function echoGraphs(m: Manifest): PolicyGraphs {
  const H = m.windows.horizon;
  return {
    encodeAudio: async (w) => Float32Array.from({ length: H * 4 }, (_, i) => w[(i * 37) % w.length]),
    observe: async (states, feats) => {
      let s = 0;
      for (let i = 0; i < states.length; i += 101) s += states[i];
      return Float32Array.from({ length: H * 4 }, (_, i) => s + feats[i % feats.length]);
    },
    predictNoise: async (x, t, obs) => Float32Array.from(x, (v, i) => 0.3 * v + 1e-3 * obs[i % obs.length] + t * 1e-4),
  };
}

const template = Float32Array.from({ length: V3 }, (_, i) => 0.01 * Math.sin(i));
const audio = (k: number, n: number) => Float32Array.from({ length: n }, (_, i) => Math.sin(0.01 * i + k));

async function run(m: Manifest, steps: number, ahead: boolean, record?: (r: StepRecord) => void): Promise<Float32Array[]> {
  const loop = new PolicyStream(m, template, echoGraphs(m), gaussianNoise(5));
  loop.ddimSteps = 2;
  const out: Float32Array[] = [];
  for (let k = 0; k < steps; k++) {
    if (ahead) loop.drawNoiseAhead();
    out.push(await loop.step(audio(k, loop.audioWindow), record));
  }
  return out;
}

describe('PolicyStream step', () => {
  for (const [horizon, nAct] of [[base.windows.horizon, base.windows.n_act], [10, 3]]) {
    it(`keeps the newest N_obs states as its history (H ${horizon}, N_act ${nAct}, N_obs ${base.windows.n_obs})`, async () => {
      const m = withWindows(horizon, nAct);
      const records: StepRecord[] = [];
      await run(m, 5, false, (r) => records.push(r));
      const nObs = m.windows.n_obs;
      for (let k = 0; k + 1 < records.length; k++) {
        const all = new Float32Array((nObs + nAct) * V3);
        all.set(records[k].states);
        all.set(records[k].frames, nObs * V3);
        expect(Array.from(records[k + 1].states)).toEqual(Array.from(all.subarray(nAct * V3)));
      }
      // Step k's first frame builds on the newest state of its history.
      const frameBefore = records[1].states.subarray((nObs - 1) * V3);
      expect(Array.from(frameBefore)).toEqual(Array.from(records[0].frames.subarray((nAct - 1) * V3)));
    });
  }

  it('gives the same frames whether the noise is drawn ahead or in the step', async () => {
    const m = withWindows(10, 3);
    const inStep = await run(m, 4, false);
    const ahead = await run(m, 4, true);
    for (let k = 0; k < 4; k++) expect(Array.from(ahead[k])).toEqual(Array.from(inStep[k]));
    // Recording (which keeps the whole DDIM sample) changes nothing either.
    const recorded = await run(m, 4, false, () => {});
    for (let k = 0; k < 4; k++) expect(Array.from(recorded[k])).toEqual(Array.from(inStep[k]));
  });

  it('hands out new frames each step (the worker transfers them to the page)', async () => {
    const frames = await run(withWindows(10, 3), 3, false);
    expect(frames[0].buffer).not.toBe(frames[1].buffer);
    expect(frames[1].buffer).not.toBe(frames[2].buffer);
    expect(Array.from(frames[0])).not.toEqual(Array.from(frames[1]));
  });

  it('refuses a noise source of the wrong length with the step it failed on', async () => {
    const loop = new PolicyStream(base, template, echoGraphs(base), (_k, n) => new Float32Array(n - 1));
    await expect(loop.step(audio(0, loop.audioWindow))).rejects.toThrow(/gave \d+ values for step 0, the step needs \d+/);
  });
});

/** The manifest as a guided model's (contract section 6a): a closure block, its detector graph. */
function guidedManifest(m: Manifest): Manifest {
  const H = m.windows.horizon;
  return {
    ...m,
    graphs: { ...m.graphs, closure: { file: 'closure.onnx', inputs: [{ name: 'audio_features', shape: ['batch', H, 4], dtype: 'float32' }], outputs: [{ name: 'closure', shape: ['batch', H], dtype: 'float32' }] } },
    closure: { graph: 'closure', pose: { file: 'closure.bin', dtype: 'float32', shape: [m.vertex_count, 4] }, from: 0.1, to: 0.6 },
  };
}

/** A pose pulling every vertex toward a shifted template, weights from 0 to 1. */
const pose = Float32Array.from({ length: 4 * base.vertex_count }, (_, i) => (i % 4 === 3 ? (i >> 2) % 5 / 4 : template[3 * (i >> 2) + (i % 4)] + 0.004));

/** Echo graphs with a detector whose probabilities span the guidance range, varying with the features. */
function guidedGraphs(m: Manifest): PolicyGraphs {
  return { ...echoGraphs(m), closure: async (feats) => Float32Array.from({ length: m.windows.horizon }, (_, h) => 0.35 + 0.3 * Math.sin(h + feats[h])) };
}

describe('PolicyStream with closure guidance', () => {
  const m = guidedManifest(withWindows(10, 3));

  it('switched off, draws exactly the frames of the same model without guidance', async () => {
    const plain = await run(withWindows(10, 3), 4, false);
    const loop = new PolicyStream(m, template, guidedGraphs(m), gaussianNoise(5), { closurePose: pose });
    expect([loop.hasClosureGuidance, loop.closureGuidance]).toEqual([true, true]);
    loop.closureGuidance = false;
    loop.ddimSteps = 2;
    for (let k = 0; k < 4; k++) expect(Array.from(await loop.step(audio(k, loop.audioWindow)))).toEqual(Array.from(plain[k]));
  });

  it('emits the guided frames and keeps them in its history', async () => {
    const loop = new PolicyStream(m, template, guidedGraphs(m), gaussianNoise(5), { closurePose: pose });
    loop.ddimSteps = 2;
    const records: StepRecord[] = [];
    const frames: Float32Array[] = [];
    for (let k = 0; k < 3; k++) frames.push(await loop.step(audio(k, loop.audioWindow), (r) => records.push(r)));
    const plain = await run(withWindows(10, 3), 1, false);
    expect(maxAbs(frames[0], plain[0])).toBeGreaterThan(1e-4);
    expect(records[0].closure).toHaveLength(m.windows.horizon);
    expect(records[0].frames).toBe(frames[0]);
    // The next step observes the guided frames: its newest state is the last guided frame.
    expect(Array.from(records[1].states.subarray((m.windows.n_obs - 1) * V3))).toEqual(Array.from(frames[0].subarray((m.windows.n_act - 1) * V3)));
  });

  it('refuses a guided model without its pose, a pose without guidance, and a pose of the wrong size', () => {
    expect(() => new PolicyStream(m, template, guidedGraphs(m))).toThrow(/closure guidance \(manifest closure\): pass its pose \(closure.bin\) as options.closurePose/);
    expect(() => new PolicyStream(base, template, echoGraphs(base), undefined, { closurePose: pose })).toThrow(/the manifest has no closure guidance/);
    expect(() => new PolicyStream(m, template, guidedGraphs(m), undefined, { closurePose: pose.subarray(4) })).toThrow(/the closure pose has \d+ values, the manifest's \d+ vertices need \d+/);
  });

  it('a step whose detector fails changes nothing: redone, it gives the same frames (the worker redoes it on WASM)', async () => {
    const fresh = new PolicyStream(m, template, guidedGraphs(m), gaussianNoise(5), { closurePose: pose });
    fresh.ddimSteps = 2;
    const expected = await fresh.step(audio(0, fresh.audioWindow));
    let fail = true;
    const flaky = { ...guidedGraphs(m), closure: (f: Float32Array) => (fail ? Promise.reject(new Error('device lost')) : guidedGraphs(m).closure!(f)) };
    const loop = new PolicyStream(m, template, flaky, gaussianNoise(5), { closurePose: pose });
    loop.ddimSteps = 2;
    await expect(loop.step(audio(0, loop.audioWindow))).rejects.toThrow('device lost');
    fail = false;
    expect(Array.from(await loop.step(audio(0, loop.audioWindow)))).toEqual(Array.from(expected));
    expect([loop.c, loop.stepIndex, loop.clampedActions]).toEqual([fresh.c, fresh.stepIndex, fresh.clampedActions]);
  });

  it('says so when the graphs have no closure detector', async () => {
    const loop = new PolicyStream(m, template, echoGraphs(m), gaussianNoise(5), { closurePose: pose });
    await expect(loop.step(audio(0, loop.audioWindow))).rejects.toThrow(/the graphs have no closure detector/);
  });
});

/** The manifest as a gained model's (contract section 6b): an articulation block. */
function gainedManifest(m: Manifest, gain = 1.5, deadZone = 2e-4): Manifest {
  return { ...m, articulation: { gain, dead_zone: deadZone, weights: { file: 'articulation.bin', dtype: 'float32', shape: [m.vertex_count] } } };
}

/** Weights 0, fractional and 1 across the mesh. */
const gainWeights = Float32Array.from({ length: base.vertex_count }, (_, v) => (v % 5) / 4);

describe('PolicyStream with an articulation gain', () => {
  const plainManifest = withWindows(10, 3);
  const m = gainedManifest(plainManifest);
  const stream = (gain?: number) => {
    const loop = new PolicyStream(m, template, echoGraphs(m), gaussianNoise(5), { articulationWeights: gainWeights });
    loop.ddimSteps = 2;
    if (gain !== undefined) loop.articulationGain = gain;
    return loop;
  };
  const steps = async (loop: PolicyStream, n: number) => {
    const records: StepRecord[] = [];
    const frames: Float32Array[] = [];
    for (let k = 0; k < n; k++) frames.push(await loop.step(audio(k, loop.audioWindow), (r) => records.push(r)));
    return { frames, records };
  };

  it('has the model\'s gain by default; a model without one stays at 1', () => {
    const loop = stream();
    expect([loop.hasArticulation, loop.articulationGain]).toEqual([true, 1.5]);
    const plain = new PolicyStream(plainManifest, template, echoGraphs(plainManifest));
    expect([plain.hasArticulation, plain.articulationGain]).toEqual([false, 1]);
    plain.articulationGain = 2;
    expect(plain.articulationGain).toBe(1);
  });

  it('at gain 1, draws exactly the frames of the same model without a gain', async () => {
    const plain = await run(plainManifest, 4, false);
    const { frames } = await steps(stream(1), 4);
    for (let k = 0; k < 4; k++) expect(Array.from(frames[k])).toEqual(Array.from(plain[k]));
  });

  it('emits the gained frames, and its history keeps the loop\'s frames: the steps after are those of gain 1, gained', async () => {
    const off = await steps(stream(1), 4);
    const on = await steps(stream(), 4);
    for (let k = 0; k < 4; k++) {
      // The same history, step after step: the gain never reaches what the policy observes.
      expect(Array.from(on.records[k].states), `step ${k} states`).toEqual(Array.from(off.records[k].states));
      const expected = off.frames[k].slice();
      articulateFrames(expected, template, gainWeights, 1.5, 2e-4);
      expect(Array.from(on.frames[k]), `step ${k} frames`).toEqual(Array.from(expected));
      expect(on.records[k].frames).toBe(on.frames[k]);
      expect(maxAbs(on.frames[k], off.frames[k]), `step ${k} moved`).toBeGreaterThan(1e-5);
    }
    // The newest state of the next step is the last frame before the gain, not the one emitted.
    const newest = on.records[1].states.subarray((m.windows.n_obs - 1) * V3);
    expect(Array.from(newest)).toEqual(Array.from(off.frames[0].subarray((m.windows.n_act - 1) * V3)));
  });

  it('changed between steps, applies from the next step and leaves the history alone', async () => {
    const loop = stream();
    const off = await steps(stream(1), 3);
    const first = await loop.step(audio(0, loop.audioWindow));
    loop.articulationGain = 1;
    const second = await loop.step(audio(1, loop.audioWindow));
    loop.articulationGain = 3;
    const third = await loop.step(audio(2, loop.audioWindow));
    expect(maxAbs(first, off.frames[0])).toBeGreaterThan(1e-5);
    expect(Array.from(second)).toEqual(Array.from(off.frames[1]));
    const expected = off.frames[2].slice();
    articulateFrames(expected, template, gainWeights, 3, 2e-4);
    expect(Array.from(third)).toEqual(Array.from(expected));
  });

  it('refuses a model with a gain without its weights, weights without a gain, weights of the wrong size, and a gain out of range', () => {
    expect(() => new PolicyStream(m, template, echoGraphs(m))).toThrow(/has an articulation gain \(manifest articulation\): pass its weights \(articulation.bin\) as options.articulationWeights/);
    expect(() => new PolicyStream(plainManifest, template, echoGraphs(plainManifest), undefined, { articulationWeights: gainWeights })).toThrow(/the manifest has no articulation gain/);
    expect(() => new PolicyStream(m, template, echoGraphs(m), undefined, { articulationWeights: gainWeights.subarray(1) })).toThrow(/the articulation weights have \d+ values, the manifest's \d+ vertices need one each/);
    const loop = stream();
    for (const bad of [0, -1, 4.01, Number.NaN, Number.POSITIVE_INFINITY]) {
      expect(() => { loop.articulationGain = bad; }, String(bad)).toThrow(/the articulation gain must be a finite number with 0 < gain <= 4 \(1: off\)/);
    }
    expect(loop.articulationGain).toBe(1.5);
  });
});

describe('articulateFrames', () => {
  const V = 4;
  const tpl = Float32Array.from([0, 0, 0, 0.01, 0.02, -0.03, 0.05, 0, 0, -0.02, 0.01, 0.04]);
  const w = Float32Array.from([1, 0.5, 0, 1]);

  it('scales displacements beyond the dead zone by (G - 1) w (1 - d0 / |d|) and leaves the rest alone', () => {
    const d0 = 1e-3;
    // Vertex 0: 2 mm along x (beyond d0); 1: 3 mm along y, half weight; 2: weight 0; 3: 0.5 mm (inside d0).
    const frames = Float32Array.from([0.002, 0, 0, 0.01, 0.023, -0.03, 0.06, 0.01, 0, -0.0205, 0.01, 0.04]);
    const out = frames.slice();
    articulateFrames(out, tpl, w, 2, d0);
    const f = Math.fround;
    const x = frames[0]; // float32(0.002)
    expect(out[0]).toBe(f(x + 1 * (1 - d0 / x) * x)); // 3 mm: 1 mm of the 2 is beyond d0 and doubled
    expect(out[0]).toBeCloseTo(0.003, 9);
    expect(out[4]).toBe(f(frames[4] + 0.5 * (1 - d0 / (frames[4] - tpl[4])) * (frames[4] - tpl[4])));
    expect(Array.from(out.subarray(6, 9))).toEqual(Array.from(frames.subarray(6, 9))); // weight 0
    expect(Array.from(out.subarray(9, 12))).toEqual(Array.from(frames.subarray(9, 12))); // inside the dead zone
    // A gain below 1 draws the motion in toward the template instead.
    const less = frames.slice();
    articulateFrames(less, tpl, w, 0.5, d0);
    expect(less[0]).toBeLessThan(frames[0]);
    expect(less[0]).toBeGreaterThan(d0);
  });

  it('works frame by frame and refuses weights of another mesh or partial frames', () => {
    const one = Float32Array.from({ length: 3 * V }, (_, i) => tpl[i] + 0.004 * Math.sin(i + 1));
    const two = new Float32Array(6 * V);
    two.set(one);
    two.set(one, 3 * V);
    articulateFrames(one, tpl, w, 1.7, 5e-4);
    articulateFrames(two, tpl, w, 1.7, 5e-4);
    expect(Array.from(two)).toEqual([...one, ...one]);
    expect(() => articulateFrames(two, tpl, w.subarray(1), 1.7, 5e-4)).toThrow(/the template has 4 vertices, the weights 3/);
    expect(() => articulateFrames(two.subarray(1), tpl, w, 1.7, 5e-4)).toThrow(/not whole frames of 4 vertices/);
  });
});

describe('the step\'s arithmetic in place', () => {
  it('accumulateInto equals accumulate bit for bit and counts clamped frames', () => {
    const p = { eps: 1000, beta: 0.1, leak: 0.03 };
    const noise = gaussianNoise(11);
    const n = 4;
    const actions = noise(0, n * V3).map((v) => 0.02 * v);
    // Frame 2 beyond the domain: ||a|| / eps over the largest invertible norm.
    const big = noise(1, V3);
    let s = 0;
    for (const v of big) s += v * v;
    actions.set(big.map((v) => (v / Math.sqrt(s)) * p.eps * maxScaledNorm(p.beta) * 1.5), 2 * V3);
    const start = template.map((t, i) => t + 1e-4 * Math.cos(i));
    const out = new Float32Array(n * V3);
    const clamped = accumulateInto(start, actions, template, p, out);
    expect(clamped).toBe(1);
    expect(Array.from(out)).toEqual(Array.from(accumulate(start, actions, template, p)));
    expect(() => accumulateInto(start, actions.subarray(1), template, p, out)).toThrow(/not whole frames/);
  });

  it('a DDIM update over a range leaves the rest alone and matches the full update there', () => {
    const noise = gaussianNoise(12);
    const x = noise(0, 1000), e = noise(1, 1000);
    const acp = base.scheduler.alphas_cumprod;
    const full = ddimStep(x, e, 99, -1, acp, new Float32Array(1000), base.scheduler.final_alphas_cumprod);
    const part = ddimStep(x, e, 99, -1, acp, new Float32Array(1000), base.scheduler.final_alphas_cumprod, 300, 700);
    expect(Array.from(part.subarray(300, 700))).toEqual(Array.from(full.subarray(300, 700)));
    expect(part.subarray(0, 300).every((v) => v === 0) && part.subarray(700).every((v) => v === 0)).toBe(true);
  });
});

import { describe, expect, it } from 'vitest';
import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { ARKIT_BLENDSHAPES, applyArkitWeights, arkitResidual, createArkitSolver, driveMorphTargets, solveArkitWeights } from '../../src/face/arkit-solve';
import { FacePolicyError } from '../../src/core/errors';
import { MODEL_DIR, loadGolden } from './golden';
import { readTemplateGlb } from './template-glb';

const template = readTemplateGlb(resolve(MODEL_DIR, 'template.glb'));
const manifest = JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8'));
const solver = createArkitSolver(template);

/** Lehmer generator: the same "random" weights on every run. */
function random(seed: number) {
  return () => (seed = (seed * 16807) % 2147483647) / 2147483647;
}

const median = (a: ArrayLike<number>) => { const s = Array.from(a).sort((x, y) => x - y); return s[Math.floor(s.length / 2)]; };

describe('ARKit solve', () => {
  it('finds all 52 targets of the shipped template (tongueOut is empty in the Face Cap head)', () => {
    expect(solver.names).toEqual(ARKIT_BLENDSHAPES);
    expect(solver.missing).toEqual(['tongueOut']);
  });

  it('recovers random bounded weights from the vertices they make', () => {
    const rnd = random(7);
    let worst = 0;
    for (let trial = 0; trial < 20; trial++) {
      // Realistic poses: about a third of the weights at 0, some at 1, the rest anywhere between.
      const truth = Float32Array.from(ARKIT_BLENDSHAPES, (name) => {
        const r = rnd();
        return name === 'tongueOut' || r < 0.3 ? 0 : r > 0.9 ? 1 : rnd();
      });
      const got = solveArkitWeights(solver, applyArkitWeights(solver, truth));
      for (let k = 0; k < 52; k++) worst = Math.max(worst, Math.abs(got[k] - truth[k]));
    }
    // eyeLookUp/Down move a few eyelid vertices by micrometres: the weakest-determined weights.
    expect(worst).toBeLessThan(1e-4);
  });

  it('keeps weights in [0, 1] and is optimal there (KKT) when the pose lies outside the box', () => {
    const rnd = random(11);
    const wild = Float32Array.from(ARKIT_BLENDSHAPES, () => 3 * rnd() - 1); // -1 .. 2
    const frame = applyArkitWeights(solver, wild);
    const w = solveArkitWeights(solver, frame);
    expect(Math.min(...w)).toBeGreaterThanOrEqual(0);
    expect(Math.max(...w)).toBeLessThanOrEqual(1);
    expect(w.some((x) => x === 0) && w.some((x) => x === 1)).toBe(true);
    // Gradient of ½||Bw − d||² at the solution: ≈0 inside the box, pushing outward on the bounds.
    const d = Float64Array.from(frame, (v, i) => v - solver.rest[i]);
    const r = Float64Array.from(applyArkitWeights(solver, w), (v, i) => v - solver.rest[i] - d[i]);
    const scale = Math.max(...Array.from({ length: 52 }, (_, k) => solver.gram[k * 52 + k]));
    for (let k = 0; k < 51; k++) {
      const { index, value } = solver.columns[k];
      let g = 0;
      for (let t = 0; t < index.length; t++) g += value[t] * r[index[t]];
      const tol = 1e-5 * scale;
      if (w[k] > 1e-6 && w[k] < 1 - 1e-6) expect(Math.abs(g)).toBeLessThan(tol);
      else if (w[k] <= 1e-6) expect(g).toBeGreaterThan(-tol);
      else expect(g).toBeLessThan(tol);
    }
  });

  it('reproduces the model\'s golden frames on the lips within 0.15 mm (median), under 8 % of their motion', () => {
    const { index, f32 } = loadGolden();
    const all = f32(index.stream.frames);
    const n = template.restPositions.length;
    const errors: number[] = [], motion: number[] = [];
    let prev: Float32Array | undefined;
    for (let k = 1; k < all.length / n; k++) {
      const frame = all.subarray(k * n, (k + 1) * n);
      const w = solveArkitWeights(solver, frame, prev);
      prev = w;
      const r = arkitResidual(solver, frame, w, manifest.regions.lip);
      errors.push(...r.errors);
      motion.push(...r.motion);
    }
    const e = median(errors), m = median(motion);
    console.log(`golden frames: median lip-vertex error ${(e * 1e3).toFixed(3)} mm, median lip motion ${(m * 1e3).toFixed(3)} mm (${(100 * e / m).toFixed(1)} %)`);
    expect(m).toBeGreaterThan(5e-4); // the frames do move the lips (0.5 mm or more)
    expect(e).toBeLessThan(0.15e-3);
    expect(e / m).toBeLessThan(0.08);
  });

  it('applies weights as rest + Σ w·delta', () => {
    const w = new Float32Array(52);
    w[ARKIT_BLENDSHAPES.indexOf('jawOpen')] = 0.5;
    const v = applyArkitWeights(solver, w);
    const jaw = template.targets.get('jawOpen')!;
    for (let i = 0; i < v.length; i += 97) expect(v[i]).toBeCloseTo(template.restPositions[i] + 0.5 * jaw[i], 7);
  });

  it('drives another head\'s morph targets by name, whatever their order', () => {
    const w = Float32Array.from(ARKIT_BLENDSHAPES, (_, k) => k / 100);
    // An avatar with a few ARKit targets in its own order, and one unrelated target.
    const avatar = { morphTargetDictionary: { mouthClose: 0, blink_custom: 1, jawOpen: 2 }, morphTargetInfluences: [0, 0.5, 0] };
    expect(driveMorphTargets(avatar, w)).toBe(2);
    expect(avatar.morphTargetInfluences).toEqual([w[ARKIT_BLENDSHAPES.indexOf('mouthClose')], 0.5, w[ARKIT_BLENDSHAPES.indexOf('jawOpen')]]);
    expect(driveMorphTargets({}, w)).toBe(0);
  });

  it('refuses bad input with a clear message', () => {
    expect(() => solveArkitWeights(solver, new Float32Array(30))).toThrow(/frame of 30 values.*2694 vertices/);
    const nan = template.restPositions.slice();
    nan[100] = NaN;
    expect(() => solveArkitWeights(solver, nan)).toThrow(/non-finite/);
    expect(() => createArkitSolver({ restPositions: new Float32Array(9), targets: new Map([['smile', new Float32Array(9)]]) }))
      .toThrow(FacePolicyError);
    expect(() => createArkitSolver({ restPositions: new Float32Array(9), targets: new Map([['smile', new Float32Array(9)]]) }))
      .toThrow(/none of the 52 ARKit morph targets \(it has smile\)/);
    expect(() => createArkitSolver({ restPositions: new Float32Array(9), targets: new Map([['jawOpen', new Float32Array(6)]]) }))
      .toThrow(/"jawOpen" has 2 vertices, its mesh has 3/);
  });
});

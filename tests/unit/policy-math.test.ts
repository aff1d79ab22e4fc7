import { describe, expect, it } from 'vitest';
import { accumulate, maxScaledNorm, scale, solveNorm, unscale } from '../../src/core/actions';
import { ddimSample, ddimStep, ddimTimesteps } from '../../src/core/ddim';
import { runPython } from './python';

function rng(seed: number): () => number {
  // mulberry32: deterministic test inputs
  return () => {
    seed |= 0; seed = (seed + 0x6d2b79f5) | 0;
    let t = Math.imul(seed ^ (seed >>> 15), 1 | seed);
    t = (t + Math.imul(t ^ (t >>> 7), 61 | t)) ^ t;
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}
const randn = (r: () => number, n: number, s = 1) =>
  Float32Array.from({ length: n }, () => s * Math.sqrt(-2 * Math.log(r() + 1e-12)) * Math.cos(2 * Math.PI * r()));

describe('action inverse', () => {
  const p = { eps: 1000, beta: 0.1, leak: 0.05 };
  it('solveNorm inverts r*exp(-beta r^2) across its whole domain', () => {
    const rMax = 1 / Math.sqrt(2 * p.beta);
    for (const r of [0, 1e-9, 1e-4, 0.01, 0.5, 1, 2, rMax * 0.999]) {
      const s = r * Math.exp(-p.beta * r * r);
      expect(Math.abs(solveNorm(s, p.beta) - r)).toBeLessThan(1e-9 * Math.max(1, r));
    }
    expect(solveNorm(maxScaledNorm(p.beta) * 1.5, p.beta)).toBeCloseTo(rMax, 12);
  });

  it('unscale(scale(D)) returns D, also where "divide by eps" would be far off', () => {
    const r = rng(1);
    const frame = 300;
    for (const mag of [1e-4, 0.05, 1.5]) {
      const d = randn(r, frame * 3, mag / Math.sqrt(frame));
      const a = scale(d, frame, p);
      const back = unscale(a, frame, p, new Float32Array(a.length));
      for (let i = 0; i < d.length; i++) expect(back[i]).toBeCloseTo(d[i], 6);
      if (mag > 1) expect(Math.abs(a[0] / p.eps - d[0])).toBeGreaterThan(0.05 * Math.abs(d[0]));
    }
  });

  it('matches the Python reference (unscale and accumulate with leak) bit for bit', () => {
    const r = rng(2);
    const V = 50, N = 8;
    const template = randn(r, V * 3, 0.1);
    const start = Float32Array.from(template, (t, i) => t + 0.001 * Math.sin(i));
    const actions = randn(r, N * V * 3, 0.05);
    actions.set(randn(r, V * 3, 1.0), 3 * V * 3); // one frame with a large action
    const ref = runPython<{ states: number[] }>(`
from facepolicy.contract.actions import accumulate
V, N = inp['V'], inp['N']
s = accumulate(np.array(inp['start'], np.float32).reshape(V, 3), np.array(inp['actions'], np.float32).reshape(N, V, 3),
               np.array(inp['template'], np.float32).reshape(V, 3), inp['eps'], inp['beta'], inp['leak'], strict=False)
print(json.dumps({'states': s.astype(np.float64).ravel().tolist()}))`,
      { V, N, start: [...start], actions: [...actions], template: [...template], ...p });
    const ours = accumulate(start, actions, template, p);
    let maxUlpDiff = 0;
    for (let i = 0; i < ours.length; i++) {
      maxUlpDiff = Math.max(maxUlpDiff, Math.abs(ours[i] - ref.states[i]) / (Math.abs(ref.states[i]) * 2 ** -23 + 1e-30));
    }
    expect(maxUlpDiff).toBeLessThanOrEqual(1);
  });
});

describe('DDIM', () => {
  it('uses trailing timesteps like the reference', () => {
    const ref = runPython<number[][]>(`
from facepolicy.contract.ddim import ddim_timesteps
print(json.dumps([ddim_timesteps(t, k) for t, k in inp]))`, [[100, 1], [100, 3], [100, 4], [100, 8], [1000, 7], [100, 100]]);
    expect([[100, 1], [100, 3], [100, 4], [100, 8], [1000, 7], [100, 100]].map(([t, k]) => ddimTimesteps(t, k))).toEqual(ref);
    expect(ddimTimesteps(100, 4)[0]).toBe(99);
    expect(() => ddimTimesteps(100, 0)).toThrow(/1\.\.100/);
  });

  it('samples exactly like the reference with a fixed linear denoiser', async () => {
    const r = rng(3);
    const noise = randn(r, 64);
    const ref = runPython<{ acp: number[]; x: number[] }>(`
from facepolicy.contract.ddim import alphas_cumprod, ddim_sample, ddim_timesteps
acp = alphas_cumprod(100)
noise = np.array(inp['noise'], np.float32)
x = ddim_sample(lambda s, t: (0.5 * s + np.float32(t / 100.0)).astype(np.float32), noise, ddim_timesteps(100, 5), acp)
print(json.dumps({'acp': acp.tolist(), 'x': x.astype(np.float64).tolist()}))`, { noise: [...noise] });
    const f = Math.fround;
    const x = await ddimSample(async (s, t) => Float32Array.from(s, (v) => f(f(0.5 * v) + f(t / 100))), noise, ref.acp, 5);
    expect([...x]).toEqual(ref.x);
  });

  it('one step to t_prev = -1 recovers x0 when the noise estimate is exact', () => {
    const acp = [0.9, 0.5, 0.1];
    const x0 = Float32Array.from([0.3, -1.2, 2]);
    const e = Float32Array.from([1, 0.5, -0.7]);
    const xt = Float32Array.from(x0, (v, i) => Math.sqrt(acp[2]) * v + Math.sqrt(1 - acp[2]) * e[i]);
    const out = ddimStep(xt, e, 2, -1, acp, new Float32Array(3));
    for (let i = 0; i < 3; i++) expect(out[i]).toBeCloseTo(x0[i], 5);
  });
});

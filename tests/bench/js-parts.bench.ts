import { test } from '@playwright/test';
import { accumulate } from '../../src/core/actions';
import { ddimStep } from '../../src/core/ddim';
import { gaussianNoise } from '../../src/core/policy';
import { f, manifest, stats, table, writeSection } from './lib';

// The JavaScript part of a policy step (the "rest" column of the policy-step table) piece by
// piece, in this Node process: the same V8 as Chromium's worker, no browser around it.

test('JavaScript parts of a policy step', () => {
  const V3 = manifest.vertex_count * 3, H = manifest.windows.horizon, A = manifest.windows.n_act;
  const noise = gaussianNoise(3);
  const time = (fn: () => void) => {
    for (let i = 0; i < 3; i++) fn();
    const ms: number[] = [];
    for (let i = 0; i < 40; i++) { const t = performance.now(); fn(); ms.push(performance.now() - t); }
    return stats(ms);
  };
  const x = noise(0, H * V3), eps = noise(1, H * V3);
  const template = Float32Array.from({ length: V3 }, (_, i) => 0.05 * Math.sin(i));
  const actions = noise(2, A * V3).map((v) => 0.01 * v);
  const parts = {
    noise: time(() => { noise(0, H * V3); }),
    ddimUpdate: time(() => { ddimStep(x, eps, 99, 49, manifest.scheduler.alphas_cumprod, new Float32Array(x.length), manifest.scheduler.final_alphas_cumprod); }),
    inverseAccumulate: time(() => { accumulate(template, actions, template, manifest.actions); }),
  };
  const k = manifest.scheduler.ddim_steps;
  const rows = [
    [`noise for one step (H × 3V = ${H * V3} values)`, f(parts.noise.p50, 2), f(parts.noise.p95, 2)],
    ['one DDIM update (K per step)', f(parts.ddimUpdate.p50, 2), f(parts.ddimUpdate.p95, 2)],
    [`action inverse + accumulation (N_act = ${A} frames)`, f(parts.inverseAccumulate.p50, 2), f(parts.inverseAccumulate.p95, 2)],
    [`sum at the default K = ${k}`, f(parts.noise.p50 + k * parts.ddimUpdate.p50 + parts.inverseAccumulate.p50, 2), ''],
  ];
  writeSection('2c-js-parts', 'JavaScript parts of a policy step (Node, same V8)', table(['part', 'p50 ms', 'p95 ms'], rows), parts);
});

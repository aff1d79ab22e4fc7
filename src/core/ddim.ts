/**
 * The DDIM sampler (eta = 0) of training/facepolicy/contract/ddim.py. The schedule itself
 * (alpha-bar per training timestep) comes from the manifest, so this file holds no model numbers.
 */

/**
 * Trailing spacing: t_i = floor(T - i T/K + 1/2) - 1, descending, first = T - 1. The runtime reads
 * the manifest's table; this rule is for step counts the table does not list.
 */
export function ddimTimesteps(trainTimesteps: number, steps: number): number[] {
  if (!Number.isInteger(steps) || steps < 1 || steps > trainTimesteps) {
    throw new RangeError(`DDIM step count must be an integer in 1..${trainTimesteps}, got ${steps}`);
  }
  const ratio = trainTimesteps / steps;
  return Array.from({ length: steps }, (_, i) => Math.floor(trainTimesteps - i * ratio + 0.5) - 1);
}

/**
 * One deterministic DDIM update t -> tPrev (tPrev = -1: to the clean sample, whose alpha-bar is
 * the manifest's final_alphas_cumprod), in float32 arithmetic
 * as the reference does it. Writes into `out` (may alias `sample`); only indices [from, to) when
 * given (the runtime's last update needs only the executed slice).
 */
export function ddimStep(
  sample: Float32Array,
  epsHat: Float32Array,
  t: number,
  tPrev: number,
  alphasCumprod: ArrayLike<number>,
  out: Float32Array = sample,
  finalAlphaCumprod = 1,
  from = 0,
  to = sample.length,
): Float32Array {
  const f = Math.fround;
  const aT = f(alphasCumprod[t]);
  const aPrev = f(tPrev >= 0 ? alphasCumprod[tPrev] : finalAlphaCumprod);
  const sqrtOneMinusAT = f(Math.sqrt(f(1 - aT)));
  const sqrtAT = f(Math.sqrt(aT));
  const sqrtAPrev = f(Math.sqrt(aPrev));
  const sqrtOneMinusAPrev = f(Math.sqrt(f(1 - aPrev)));
  for (let i = from; i < to; i++) {
    const e = epsHat[i];
    const x0 = f(f(sample[i] - f(sqrtOneMinusAT * e)) / sqrtAT);
    out[i] = f(f(sqrtAPrev * x0) + f(sqrtOneMinusAPrev * e));
  }
  return out;
}

/** K DDIM steps from `noise`; `denoise(sample, t)` returns the predicted noise. */
export async function ddimSample(
  denoise: (sample: Float32Array, t: number) => Promise<Float32Array>,
  noise: Float32Array,
  alphasCumprod: ArrayLike<number>,
  steps: number,
): Promise<Float32Array> {
  const ts = ddimTimesteps(alphasCumprod.length, steps);
  let x: Float32Array = new Float32Array(noise);
  for (let i = 0; i < ts.length; i++) {
    const tPrev = i + 1 < ts.length ? ts[i + 1] : -1;
    x = ddimStep(x, await denoise(x, ts[i]), ts[i], tPrev, alphasCumprod);
  }
  return x;
}

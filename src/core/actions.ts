/**
 * Actions and their exact inverse, a line-for-line port of training/facepolicy/contract/actions.py
 * (the reference; see its docstring for the maths). Norms and the Newton solve run in float64
 * (JS numbers); results are rounded to float32 where the reference casts, so that both runtimes
 * produce the same bits and the golden vectors can be compared tightly.
 */

const NEWTON_MAX_ITERATIONS = 60;
const NEWTON_TOLERANCE = 1e-13;

export interface ActionParams {
  eps: number;
  beta: number;
  leak: number;
}

/** Largest ||a||/eps that has a preimage: g(1/sqrt(2 beta)). */
export function maxScaledNorm(beta: number): number {
  return Math.exp(-0.5) / Math.sqrt(2 * beta);
}

/** r >= 0 with r exp(-beta r^2) = s; s at or above the maximum gives r = 1/sqrt(2 beta). */
export function solveNorm(s: number, beta: number): number {
  const rMax = 1 / Math.sqrt(2 * beta);
  if (s >= maxScaledNorm(beta)) return rMax;
  let r = Math.min(s, rMax);
  for (let i = 0; i < NEWTON_MAX_ITERATIONS; i++) {
    const e = Math.exp(-beta * r * r);
    const slope = e * (1 - 2 * beta * r * r);
    const step = slope <= 0 ? 0 : (r * e - s) / slope;
    r = Math.min(r - step, rMax);
    if (Math.abs(step) <= NEWTON_TOLERANCE * Math.max(r, 1e-300)) break;
  }
  return r;
}

function norm(x: ArrayLike<number>, from: number, len: number): number {
  let sum = 0;
  for (let i = from; i < from + len; i++) sum += x[i] * x[i];
  return Math.sqrt(sum);
}

/**
 * G: actions of `frames` frames (frames * frameSize floats) -> displacements, in place into `out`.
 * Actions past the domain are clamped (runtime mode): a wild prediction must not stop the face.
 */
export function unscale(actions: ArrayLike<number>, frameSize: number, p: ActionParams, out: Float32Array): Float32Array {
  const frames = actions.length / frameSize;
  for (let f = 0; f < frames; f++) {
    const o = f * frameSize;
    const r = solveNorm(norm(actions, o, frameSize) / p.eps, p.beta);
    const factor = p.eps * Math.exp(-p.beta * r * r);
    for (let i = o; i < o + frameSize; i++) out[i] = actions[i] / factor;
  }
  return out;
}

/** a = eps exp(-beta ||D||^2) D, frame by frame (for tests and tools; the runtime only inverts). */
export function scale(displacements: ArrayLike<number>, frameSize: number, p: ActionParams): Float32Array {
  const out = new Float32Array(displacements.length);
  for (let o = 0; o < displacements.length; o += frameSize) {
    const r = norm(displacements, o, frameSize);
    const factor = p.eps * Math.exp(-p.beta * r * r);
    for (let i = o; i < o + frameSize; i++) out[i] = displacements[i] * factor;
  }
  return out;
}

/**
 * Applies `actions` (N frames) from state `start`:
 *   x^{n+1} = template + (1 - leak)(x^n - template) + G(a^n),
 * in float32 arithmetic like the reference. Returns the N next states, concatenated.
 */
export function accumulate(
  start: ArrayLike<number>,
  actions: ArrayLike<number>,
  template: ArrayLike<number>,
  p: ActionParams,
): Float32Array {
  const out = new Float32Array(actions.length);
  accumulateInto(Float32Array.from(start), Float32Array.from(actions), Float32Array.from(template), p, out);
  return out;
}

/**
 * accumulate() into `out` (N frames) without scratch arrays, for the runtime's every step: G is
 * one factor per frame times the action, so the inverse folds into the accumulation loop
 * (a / factor rounded to float32 is exactly what unscale() stores). Returns how many of the N
 * frames' actions lay beyond the domain and were clamped (||a|| / eps > maxScaledNorm).
 */
export function accumulateInto(
  start: Float32Array,
  actions: Float32Array,
  template: Float32Array,
  p: ActionParams,
  out: Float32Array,
): number {
  const size = template.length;
  const frames = actions.length / size;
  if (!Number.isInteger(frames) || out.length < actions.length || start.length < size) {
    throw new RangeError(`accumulate: ${actions.length} action values are not whole frames of ${size}, or the state/output is too short`);
  }
  const keep = Math.fround(1 - p.leak);
  const limit = maxScaledNorm(p.beta);
  const f = Math.fround;
  let clamped = 0;
  let prev = start;
  let prevAt = 0;
  for (let n = 0; n < frames; n++) {
    const o = n * size;
    const scaled = norm(actions, o, size) / p.eps;
    if (scaled > limit) clamped++;
    const r = solveNorm(scaled, p.beta);
    const factor = p.eps * Math.exp(-p.beta * r * r);
    for (let i = 0; i < size; i++) {
      const t = template[i];
      out[o + i] = f(f(t + f(keep * f(prev[prevAt + i] - t))) + f(actions[o + i] / factor));
    }
    prev = out;
    prevAt = o;
  }
  return clamped;
}

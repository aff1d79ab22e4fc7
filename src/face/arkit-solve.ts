import { FacePolicyError } from '../core/errors';

/**
 * The 52 ARKit blendshape names, in the order every weight vector of this project uses (the
 * order of the Face Cap head and of most ARKit exporters). Avatars from Ready Player Me, VRM
 * conversions and similar heads name their morph targets the same way.
 */
export const ARKIT_BLENDSHAPES = [
  'browInnerUp', 'browDown_L', 'browDown_R', 'browOuterUp_L', 'browOuterUp_R',
  'eyeLookUp_L', 'eyeLookUp_R', 'eyeLookDown_L', 'eyeLookDown_R', 'eyeLookIn_L', 'eyeLookIn_R',
  'eyeLookOut_L', 'eyeLookOut_R', 'eyeBlink_L', 'eyeBlink_R', 'eyeSquint_L', 'eyeSquint_R',
  'eyeWide_L', 'eyeWide_R', 'cheekPuff', 'cheekSquint_L', 'cheekSquint_R', 'noseSneer_L',
  'noseSneer_R', 'jawOpen', 'jawForward', 'jawLeft', 'jawRight', 'mouthFunnel', 'mouthPucker',
  'mouthLeft', 'mouthRight', 'mouthRollUpper', 'mouthRollLower', 'mouthShrugUpper',
  'mouthShrugLower', 'mouthClose', 'mouthSmile_L', 'mouthSmile_R', 'mouthFrown_L', 'mouthFrown_R',
  'mouthDimple_L', 'mouthDimple_R', 'mouthUpperUp_L', 'mouthUpperUp_R', 'mouthLowerDown_L',
  'mouthLowerDown_R', 'mouthPress_L', 'mouthPress_R', 'mouthStretch_L', 'mouthStretch_R', 'tongueOut',
] as const;

export type ArkitName = (typeof ARKIT_BLENDSHAPES)[number];

const K = ARKIT_BLENDSHAPES.length;

/** A blendshape's delta, stored only where it moves a vertex coordinate (most targets are local). */
interface SparseColumn {
  index: Uint32Array;
  value: Float32Array;
}

/** What `solveArkitWeights` needs, precomputed once per template. */
export interface ArkitSolver {
  readonly names: readonly ArkitName[];
  readonly rest: Float32Array;
  readonly vertexCount: number;
  /** ARKit names the template has no (or an all-zero) target for: their weight is always 0. */
  readonly missing: readonly ArkitName[];
  readonly columns: readonly SparseColumn[];
  /** BᵀB, K×K row-major, float64. */
  readonly gram: Float64Array;
  readonly tolerance: number;
  readonly maxSweeps: number;
}

export interface ArkitSolverOptions {
  /** Stop when no weight changed by more than this in a sweep (weights are 0..1). */
  tolerance?: number;
  /** Cap on coordinate-descent sweeps per frame. */
  maxSweeps?: number;
}

/**
 * Precomputes the least-squares system for one template: B holds the template's ARKit targets
 * (vertex deltas in the model's vertex space) as columns, BᵀB is 52×52.
 */
export function createArkitSolver(
  template: { restPositions: Float32Array; targets: Map<string, Float32Array> },
  opts: ArkitSolverOptions = {},
): ArkitSolver {
  const rest = template.restPositions;
  const n = rest.length;
  const columns: SparseColumn[] = [];
  const missing: ArkitName[] = [];
  for (const name of ARKIT_BLENDSHAPES) {
    const d = template.targets.get(name);
    if (d && d.length !== n) {
      throw new FacePolicyError('template-invalid',
        `The template's morph target "${name}" has ${d.length / 3} vertices, its mesh has ${n / 3}. Re-export the template.`);
    }
    const index: number[] = [];
    if (d) for (let i = 0; i < n; i++) if (d[i] !== 0) index.push(i);
    if (index.length === 0) missing.push(name);
    columns.push({ index: Uint32Array.from(index), value: Float32Array.from(index, (i) => d![i]) });
  }
  if (missing.length === K) {
    throw new FacePolicyError('template-invalid',
      `The template has none of the 52 ARKit morph targets (it has ${[...template.targets.keys()].join(', ') || 'none'}), ` +
      'so no ARKit weights can be solved for it. Use a head whose morph targets carry ARKit names (jawOpen, mouthClose, ...).');
  }
  // BᵀB through a dense scratch column: each entry is a sparse-dense dot product.
  const gram = new Float64Array(K * K);
  const dense = new Float64Array(n);
  for (let a = 0; a < K; a++) {
    const ca = columns[a];
    for (let t = 0; t < ca.index.length; t++) dense[ca.index[t]] = ca.value[t];
    for (let b = a; b < K; b++) {
      const cb = columns[b];
      let s = 0;
      for (let t = 0; t < cb.index.length; t++) s += dense[cb.index[t]] * cb.value[t];
      gram[a * K + b] = s;
      gram[b * K + a] = s;
    }
    for (let t = 0; t < ca.index.length; t++) dense[ca.index[t]] = 0;
  }
  return {
    names: ARKIT_BLENDSHAPES, rest, vertexCount: n / 3, missing, columns, gram,
    tolerance: opts.tolerance ?? 1e-6, maxSweeps: opts.maxSweeps ?? 1000,
  };
}

/**
 * The ARKit weights w (each in [0, 1]) that minimise ||B w − (frame − rest)||². Projected
 * Gauss–Seidel (exact coordinate descent) on the 52-dimensional normal equations: the problem is
 * convex, so it converges to the bounded least-squares optimum; `init` (e.g. the previous frame's
 * weights) only changes how fast.
 */
export function solveArkitWeights(solver: ArkitSolver, frame: Float32Array, init?: ArrayLike<number>): Float32Array {
  const { rest, columns, gram } = solver;
  if (frame.length !== rest.length) {
    throw new FacePolicyError('export-failed',
      `A frame of ${frame.length} values cannot be solved for ARKit weights: the template has ${rest.length / 3} vertices (${rest.length} values).`);
  }
  // Bᵀd with d = frame − rest, over each target's support only.
  const rhs = new Float64Array(K);
  for (let k = 0; k < K; k++) {
    const { index, value } = columns[k];
    let s = 0;
    for (let t = 0; t < index.length; t++) { const i = index[t]; s += value[t] * (frame[i] - rest[i]); }
    rhs[k] = s;
  }
  for (let k = 0; k < K; k++) {
    if (!Number.isFinite(rhs[k])) throw new FacePolicyError('export-failed', 'A frame holds non-finite vertex values (NaN or infinity); no ARKit weights can be solved for it.');
  }
  const w = new Float64Array(K);
  if (init) for (let k = 0; k < K; k++) w[k] = Math.min(1, Math.max(0, init[k]));
  // g = BᵀB w − Bᵀd, kept up to date as single weights change.
  const g = new Float64Array(K);
  for (let a = 0; a < K; a++) {
    let s = -rhs[a];
    for (let b = 0; b < K; b++) s += gram[a * K + b] * w[b];
    g[a] = s;
  }
  for (let sweep = 0; sweep < solver.maxSweeps; sweep++) {
    let largest = 0;
    for (let k = 0; k < K; k++) {
      const h = gram[k * K + k];
      if (h <= 0) { w[k] = 0; continue; } // an empty target: no information, weight 0
      const next = Math.min(1, Math.max(0, w[k] - g[k] / h));
      const step = next - w[k];
      if (step === 0) continue;
      w[k] = next;
      for (let a = 0; a < K; a++) g[a] += step * gram[a * K + k];
      largest = Math.max(largest, Math.abs(step));
    }
    if (largest < solver.tolerance) break;
  }
  return Float32Array.from(w);
}

/** Vertices of the template posed by ARKit weights (in ARKIT_BLENDSHAPES order): rest + Σ w·delta. */
export function applyArkitWeights(solver: ArkitSolver, weights: ArrayLike<number>, out = new Float32Array(solver.rest.length)): Float32Array {
  if (weights.length !== K) throw new FacePolicyError('export-failed', `Expected ${K} ARKit weights, got ${weights.length}.`);
  out.set(solver.rest);
  for (let k = 0; k < K; k++) {
    const wk = weights[k];
    if (wk === 0) continue;
    const { index, value } = solver.columns[k];
    for (let t = 0; t < index.length; t++) out[index[t]] += wk * value[t];
  }
  return out;
}

/** How well the weights reproduce a frame on a set of vertices (e.g. the manifest's lip region). */
export interface ArkitResidual {
  /** Per-vertex distance between the posed template and the frame, metres. */
  errors: Float64Array;
  /** Per-vertex displacement of the frame from the rest pose, metres. */
  motion: Float64Array;
}

export function arkitResidual(solver: ArkitSolver, frame: Float32Array, weights: ArrayLike<number>, vertices: readonly number[]): ArkitResidual {
  const posed = applyArkitWeights(solver, weights);
  const rest = solver.rest;
  const errors = new Float64Array(vertices.length);
  const motion = new Float64Array(vertices.length);
  vertices.forEach((v, j) => {
    let e = 0, m = 0;
    for (let c = 0; c < 3; c++) {
      const i = v * 3 + c;
      e += (posed[i] - frame[i]) ** 2;
      m += (frame[i] - rest[i]) ** 2;
    }
    errors[j] = Math.sqrt(e);
    motion[j] = Math.sqrt(m);
  });
  return { errors, motion };
}

/**
 * Drives another head's ARKit-named morph targets (a three.js Mesh: Ready Player Me, VRM
 * conversions, ...) with solved weights. Matching is by name; returns how many targets matched,
 * so a caller can tell a head without ARKit names (0) from one with all of them.
 */
export function driveMorphTargets(
  mesh: { morphTargetDictionary?: Record<string, number>; morphTargetInfluences?: number[] },
  weights: ArrayLike<number>,
  names: readonly string[] = ARKIT_BLENDSHAPES,
): number {
  const dict = mesh.morphTargetDictionary, influences = mesh.morphTargetInfluences;
  if (!dict || !influences) return 0;
  let matched = 0;
  names.forEach((name, k) => {
    const i = dict[name];
    if (i === undefined) return;
    influences[i] = weights[k];
    matched++;
  });
  return matched;
}

import { articulationGainProblem, type Manifest } from './manifest';
import { StreamWindows } from './windows';
import { accumulateInto, type ActionParams } from './actions';
import { ddimStep } from './ddim';

/**
 * The three graphs behind one interface, whatever runs them (onnxruntime-web on WebGPU or WASM,
 * or a test double). Shapes follow the manifest: window (W), states (N_obs*V*3),
 * features (H*A), noisy actions (H*3V), observation (H*O), all for batch 1. A guided model
 * (contract section 6a) also has `closure`: features (H*A) to H closure probabilities.
 */
export interface PolicyGraphs {
  encodeAudio(window: Float32Array): Promise<Float32Array>;
  observe(states: Float32Array, features: Float32Array): Promise<Float32Array>;
  predictNoise(noisy: Float32Array, timestep: number, observation: Float32Array): Promise<Float32Array>;
  closure?(features: Float32Array): Promise<Float32Array>;
}

export interface PolicyStreamOptions {
  /**
   * A guided model's sealed-lips pose (closure.bin, `readClosurePose`): vertex_count rows of
   * x, y, z and weight. Required exactly when the manifest has a `closure` block.
   */
  closurePose?: Float32Array;
  /**
   * The articulation weights of a model with a gain (articulation.bin, `readArticulationWeights`):
   * one per vertex. Required exactly when the manifest has an `articulation` block.
   */
  articulationWeights?: Float32Array;
}

/** Per-step intermediates, for parity tests and diagnostics. */
export interface StepRecord {
  c: number;
  audioWindowStart: number;
  audioWindow: Float32Array;
  audioFeatures: Float32Array;
  states: Float32Array;
  observation: Float32Array;
  noise: Float32Array;
  actions: Float32Array;
  /** The emitted frames (guided when guidance ran, and gained when the gain did; `states` keep them un-gained). */
  frames: Float32Array;
  /** The closure detector's H probabilities, when guidance ran this step. */
  closure?: Float32Array;
}

/**
 * The starting noise of the step with index `stepIndex`: `length` standard normal values. A source
 * may fill `out` (the caller's reused buffer, `length` long) and return it, or return an array of
 * its own (the golden runs return their recorded noise), which the caller copies.
 */
export type NoiseSource = (stepIndex: number, length: number, out?: Float32Array) => Float32Array;

/**
 * The streaming policy loop of training/facepolicy/contract/stream.py, step for step:
 * frame n is the face at n / fps; x^0 and the history before it are the template; the step at
 * current frame c reads audio [audioWindowStart(c), + W) (core/windows.ts),
 * observes x^{c-N_obs+1} .. x^c, denoises H actions with K DDIM steps, executes the N_act actions
 * starting at index N_obs - 1 and emits x^{c+1} .. x^{c+N_act}.
 *
 * It holds no model weights and no sessions, only the face's state: a backend switch mid-stream
 * (WebGPU lost) swaps `graphs` and carries on from the same history.
 *
 * A step allocates only the frames it returns (they are handed on, transferred to the page): the
 * sample, the history and the noise live in buffers made once, so the JavaScript between graph
 * calls makes no garbage for the collector to stop the worker for.
 *
 * A guided model (contract section 6a) then pulls each emitted frame toward its sealed-lips pose,
 * as strongly as its closure detector hears /p b m/ in that frame's audio; the guided frames are
 * what is emitted and what the history keeps. `closureGuidance = false` gives the plain loop's frames.
 *
 * A model with an articulation gain (contract section 6b) then scales up the mouth's larger
 * motion on the emitted frames only: the history keeps the frames as the loop (and guidance) made
 * them, so the policy observes its own frames as it was trained to. `articulationGain = 1` emits
 * those frames unchanged.
 */
export class PolicyStream {
  readonly windows: StreamWindows;
  readonly nObs: number;
  readonly nAct: number;
  readonly horizon: number;
  readonly audioWindow: number;
  readonly frameSize: number;
  private readonly template: Float32Array;
  private readonly alphasCumprod: number[];
  private readonly finalAlphaCumprod: number;
  private readonly timestepTable: Record<string, number[]>;
  private readonly action: ActionParams;
  /** x^{c-N_obs+1} .. x^c, flat, updated in place. */
  private readonly history: Float32Array;
  /** The newest state x^c (a view into the history). */
  readonly current: Float32Array;
  /** The DDIM sample of the step: the noise, then each update in place. */
  private readonly sample: Float32Array;
  /** The sample already holds the next step's starting noise (drawn while the stream waited). */
  private noiseReady = false;
  /** Current frame: the newest state in the history is x^c. */
  c = 0;
  stepIndex = 0;
  clampedActions = 0;
  ddimSteps: number;
  /** Standard deviation of the starting sample of each step's DDIM run. */
  initialNoiseScale: number;
  /** The model has closure guidance (a `closure` block and its pose). */
  readonly hasClosureGuidance: boolean;
  /** Apply closure guidance (default: whenever the model has it; no effect on a model without). */
  closureGuidance: boolean;
  /** The guidance's constants in float32, as the Python reference computes them. */
  private readonly guide?: { pose: Float32Array; from: number; span: number };
  /** The model has an articulation gain (an `articulation` block and its weights). */
  readonly hasArticulation: boolean;
  private readonly articulation?: { weights: Float32Array; deadZone: number };
  private gain = 1;

  constructor(
    manifest: Manifest,
    template: Float32Array,
    public graphs: PolicyGraphs,
    private readonly noise: NoiseSource = gaussianNoise(1),
    options: PolicyStreamOptions = {},
  ) {
    this.windows = new StreamWindows(manifest);
    ({ n_obs: this.nObs, n_act: this.nAct, horizon: this.horizon, audio_window: this.audioWindow } = manifest.windows);
    this.frameSize = manifest.vertex_count * 3;
    if (template.length !== this.frameSize) {
      throw new Error(`template has ${template.length / 3} vertices, the manifest says ${manifest.vertex_count}`);
    }
    this.template = template;
    this.alphasCumprod = manifest.scheduler.alphas_cumprod;
    this.finalAlphaCumprod = manifest.scheduler.final_alphas_cumprod;
    this.timestepTable = manifest.scheduler.timesteps;
    this.ddimSteps = manifest.scheduler.ddim_steps;
    this.initialNoiseScale = manifest.scheduler.initial_noise_scale ?? 1;
    this.action = manifest.actions;
    this.history = new Float32Array(this.nObs * this.frameSize);
    for (let k = 0; k < this.nObs; k++) this.history.set(template, k * this.frameSize);
    this.current = this.history.subarray((this.nObs - 1) * this.frameSize);
    this.sample = new Float32Array(this.horizon * this.frameSize);
    const closure = manifest.closure, pose = options.closurePose;
    if (closure && !pose) throw new Error(`this model has closure guidance (manifest closure): pass its pose (${closure.pose.file}) as options.closurePose`);
    if (pose && !closure) throw new Error('a closure pose was given, but the manifest has no closure guidance');
    if (closure && pose) {
      if (pose.length !== manifest.vertex_count * 4) {
        throw new Error(`the closure pose has ${pose.length} values, the manifest's ${manifest.vertex_count} vertices need ${manifest.vertex_count * 4} (x, y, z, weight)`);
      }
      this.guide = { pose, from: Math.fround(closure.from), span: Math.fround(closure.to - closure.from) };
    }
    this.hasClosureGuidance = this.guide !== undefined;
    this.closureGuidance = this.hasClosureGuidance;
    const articulation = manifest.articulation, weights = options.articulationWeights;
    if (articulation && !weights) throw new Error(`this model has an articulation gain (manifest articulation): pass its weights (${articulation.weights.file}) as options.articulationWeights`);
    if (weights && !articulation) throw new Error('articulation weights were given, but the manifest has no articulation gain');
    if (articulation && weights) {
      if (weights.length !== manifest.vertex_count) {
        throw new Error(`the articulation weights have ${weights.length} values, the manifest's ${manifest.vertex_count} vertices need one each`);
      }
      this.articulation = { weights, deadZone: articulation.dead_zone };
      this.gain = articulation.gain;
    }
    this.hasArticulation = this.articulation !== undefined;
  }

  /**
   * The articulation gain G applied to the emitted frames from the next step on (default: the
   * model's; 1, the default of a model without a gain, emits the loop's frames unchanged). A
   * model without a gain has no weights to apply it with: it stays 1 there whatever is set.
   */
  get articulationGain(): number {
    return this.gain;
  }

  set articulationGain(g: number) {
    const problem = articulationGainProblem(g);
    if (problem) throw new RangeError(problem);
    if (this.articulation) this.gain = g;
  }

  /**
   * One policy step. `window` holds the step's audio (audioWindow samples, zeros outside the
   * input). Returns N_act frames, flat, in a new array the caller may keep or transfer.
   */
  async step(window: Float32Array, record?: (r: StepRecord) => void): Promise<Float32Array> {
    const timesteps = this.timestepTable[String(this.ddimSteps)];
    if (!timesteps) throw new RangeError(`this model supports DDIM step counts ${Object.keys(this.timestepTable).join(', ')}, not ${this.ddimSteps}`);
    const features = await this.graphs.encodeAudio(window);
    const observation = await this.graphs.observe(this.history, features);
    // The detector runs with the other graphs, before the step changes any state: a step that
    // fails (WebGPU lost) can be redone from the same state.
    let closure: Float32Array | undefined;
    if (this.guide && this.closureGuidance) {
      if (!this.graphs.closure) throw new Error('closure guidance is on, but the graphs have no closure detector (closure.onnx)');
      closure = await this.graphs.closure(features);
      if (closure.length !== this.horizon) throw new RangeError(`the closure detector gave ${closure.length} probabilities, the horizon is ${this.horizon}`);
    }
    const sample = this.sample;
    if (!this.noiseReady) this.drawNoise();
    this.noiseReady = false;
    const noise = record ? sample.slice() : sample;
    if (this.initialNoiseScale !== 1) scaleBy(sample, this.initialNoiseScale);
    const from = (this.nObs - 1) * this.frameSize;
    const to = from + this.nAct * this.frameSize;
    for (let i = 0; i < timesteps.length; i++) {
      const last = i + 1 === timesteps.length;
      const tPrev = last ? -1 : timesteps[i + 1];
      const epsHat = await this.graphs.predictNoise(sample, timesteps[i], observation);
      // Only the executed actions of the last update are used (all of them when recorded).
      ddimStep(sample, epsHat, timesteps[i], tPrev, this.alphasCumprod, sample, this.finalAlphaCumprod,
        last && !record ? from : 0, last && !record ? to : sample.length);
    }
    const executed = sample.subarray(from, to);
    const frames = new Float32Array(this.nAct * this.frameSize);
    this.clampedActions += accumulateInto(this.current, executed, this.template, this.action, frames);
    if (closure) guideFrames(frames, closure.subarray(this.nObs - 1, this.nObs - 1 + this.nAct), this.guide!.pose, this.guide!.from, this.guide!.span);
    const states = record ? this.history.slice() : undefined;
    // The history takes the frames first: the gain changes only what is emitted.
    this.pushHistory(frames);
    if (this.articulation && this.gain !== 1) articulateFrames(frames, this.template, this.articulation.weights, this.gain, this.articulation.deadZone);
    if (record) {
      record({
        c: this.c, audioWindowStart: this.windows.audioWindowStart(this.c), audioWindow: window, audioFeatures: features,
        states: states!, observation, noise, actions: sample.slice(), frames, ...(closure ? { closure } : {}),
      });
    }
    this.c += this.nAct;
    this.stepIndex++;
    return frames;
  }

  /**
   * Draws the next step's starting noise now, off its critical path: the worker calls this while
   * the stream waits for audio. The noise source is still called once per step, in step order.
   */
  drawNoiseAhead(): void {
    if (!this.noiseReady) this.drawNoise();
    this.noiseReady = true;
  }

  private drawNoise(): void {
    const sample = this.sample;
    const drawn = this.noise(this.stepIndex, sample.length, sample);
    if (drawn !== sample) {
      if (drawn.length !== sample.length) throw new RangeError(`the noise source gave ${drawn.length} values for step ${this.stepIndex}, the step needs ${sample.length}`);
      sample.set(drawn);
    }
  }

  /** The history keeps the newest N_obs states: the old ones shift down, the new frames go on top. */
  private pushHistory(frames: Float32Array): void {
    const size = this.frameSize;
    const kept = Math.max(0, this.nObs - this.nAct);
    if (kept > 0) this.history.copyWithin(0, this.nAct * size, this.nObs * size);
    this.history.set(frames.subarray((this.nAct - (this.nObs - kept)) * size), kept * size);
  }
}

/**
 * Closure guidance (contract section 6a) on consecutive frames, in place: frame j is pulled toward
 * the sealed pose by g_j = clamp((p[j] - from) / span, 0, 1) times each vertex's weight,
 * x += g_j w_v (sealed_v - x), every operation rounded to float32 as the Python reference
 * (contract/closure.py, guide_frames) computes it. `from` and `span` are float32 already
 * (from, to - from). A frame or vertex whose pull is 0 is left as it is (adding 0 changes nothing).
 */
export function guideFrames(frames: Float32Array, p: ArrayLike<number>, pose: Float32Array, from: number, span: number): void {
  const V = pose.length / 4, size = 3 * V;
  if (frames.length !== p.length * size) throw new RangeError(`guideFrames: ${frames.length} values are not ${p.length} frames of ${V} vertices`);
  const f = Math.fround;
  for (let j = 0; j < p.length; j++) {
    if (!Number.isFinite(p[j])) throw new RangeError(`the closure detector gave ${p[j]} for frame ${j}: the model is broken (re-export it)`);
    const q = f(f(p[j] - from) / span);
    const g = q < 0 ? 0 : q > 1 ? 1 : q;
    if (g === 0) continue;
    for (let v = 0, o = j * size; v < V; v++, o += 3) {
      const gw = f(g * pose[4 * v + 3]);
      if (gw === 0) continue;
      frames[o] = frames[o] + f(gw * f(pose[4 * v] - frames[o]));
      frames[o + 1] = frames[o + 1] + f(gw * f(pose[4 * v + 1] - frames[o + 1]));
      frames[o + 2] = frames[o + 2] + f(gw * f(pose[4 * v + 2] - frames[o + 2]));
    }
  }
}

/**
 * The articulation gain (contract section 6b) on consecutive frames, in place: every vertex v
 * with a weight w_v > 0 moves along its displacement from the template, d = x_v - template_v, by
 * k = (G - 1) w_v (1 - d0 / |d|) where |d| > d0 (else not at all), y_v = float32(x_v + k d).
 * Every operation is in double precision, in the order of the Python reference
 * (contract/articulation.py, articulate_frames), so both give the same bits.
 */
export function articulateFrames(frames: Float32Array, template: Float32Array, weights: Float32Array, gain: number, deadZone: number): void {
  const size = template.length, V = weights.length;
  if (size !== 3 * V) throw new RangeError(`articulateFrames: the template has ${size / 3} vertices, the weights ${V}`);
  if (frames.length % size !== 0) throw new RangeError(`articulateFrames: ${frames.length} values are not whole frames of ${V} vertices`);
  const g1 = gain - 1;
  for (let o0 = 0; o0 < frames.length; o0 += size) {
    for (let v = 0, o = o0, t = 0; v < V; v++, o += 3, t += 3) {
      const w = weights[v];
      if (w === 0) continue;
      const dx = frames[o] - template[t], dy = frames[o + 1] - template[t + 1], dz = frames[o + 2] - template[t + 2];
      const n = Math.sqrt(dx * dx + dy * dy + dz * dz);
      const k = n > deadZone ? (g1 * w) * (1 - deadZone / n) : 0;
      if (k === 0) continue; // y = x exactly, down to the sign of a zero coordinate (as in Python)
      frames[o] = frames[o] + k * dx; // the Float32Array rounds once, as float32() does
      frames[o + 1] = frames[o + 1] + k * dy;
      frames[o + 2] = frames[o + 2] + k * dz;
    }
  }
}

/**
 * Standard normal noise from a seeded generator: xoshiro128** for the bits, Marsaglia and Tsang's
 * ziggurat (128 strips) for the shape. Almost every value costs one 32-bit draw, a compare and a
 * multiply (no log, sqrt or trig), which makes a step's 10^5 values about ten times cheaper than
 * Box-Muller; the tails past the last strip are sampled exactly (Marsaglia's tail method).
 * Streams stay reproducible per seed; the golden runs bring their own recorded noise.
 */
export function gaussianNoise(seed: number): NoiseSource {
  const { kn, wn, fn } = ZIGGURAT;
  let a = 0x9e3779b9 ^ seed, b = 0x243f6a88, c = 0xb7e15162, d = seed | 1;
  const nextInt = () => {
    const r = Math.imul(rotl(Math.imul(b, 5), 7), 9);
    const t = b << 9;
    c ^= a; d ^= b; b ^= c; a ^= d; c ^= t; d = rotl(d, 11);
    return r | 0;
  };
  // In (0, 1): never 0, so that log() stays finite.
  const uniform = () => ((nextInt() >>> 0) + 0.5) / 4294967296;
  // The rare way out of the fast path: the wedge of strip iz, or the tail beyond ZIGGURAT_R.
  const slow = (hz: number, iz: number): number => {
    for (;;) {
      const x = hz * wn[iz];
      if (iz === 0) {
        let tx: number, ty: number;
        do { tx = -Math.log(uniform()) / ZIGGURAT_R; ty = -Math.log(uniform()); } while (ty + ty < tx * tx);
        return hz > 0 ? ZIGGURAT_R + tx : -ZIGGURAT_R - tx;
      }
      if (fn[iz] + uniform() * (fn[iz - 1] - fn[iz]) < Math.exp(-0.5 * x * x)) return x;
      hz = nextInt();
      iz = hz & 127;
      if (Math.abs(hz) < kn[iz]) return hz * wn[iz];
    }
  };
  for (let i = 0; i < 16; i++) nextInt();
  return (_step, length, out) => {
    const o = out && out.length === length ? out : new Float32Array(length);
    for (let i = 0; i < length; i++) {
      const hz = nextInt();
      const iz = hz & 127;
      o[i] = Math.abs(hz) < kn[iz] ? hz * wn[iz] : slow(hz, iz);
    }
    return o;
  };
}

/** Where the ziggurat's last strip ends and its tail begins (128 strips of equal area). */
const ZIGGURAT_R = 3.442619855899;

/** The strips' tables (Marsaglia and Tsang 2000, "The Ziggurat Method for Generating Random Variables"). */
const ZIGGURAT = (() => {
  const kn = new Float64Array(128), wn = new Float64Array(128), fn = new Float64Array(128);
  const m1 = 2147483648, vn = 9.91256303526217e-3;
  let dn = ZIGGURAT_R, tn = dn;
  const q = vn / Math.exp(-0.5 * dn * dn);
  kn[0] = (dn / q) * m1;
  kn[1] = 0;
  wn[0] = q / m1;
  wn[127] = dn / m1;
  fn[0] = 1;
  fn[127] = Math.exp(-0.5 * dn * dn);
  for (let i = 126; i >= 1; i--) {
    dn = Math.sqrt(-2 * Math.log(vn / dn + Math.exp(-0.5 * dn * dn)));
    kn[i + 1] = (dn / tn) * m1;
    tn = dn;
    fn[i] = Math.exp(-0.5 * dn * dn);
    wn[i] = dn / m1;
  }
  return { kn, wn, fn };
})();

function scaleBy(x: Float32Array, s: number): void {
  for (let i = 0; i < x.length; i++) x[i] *= s;
}

function rotl(x: number, k: number): number {
  return (x << k) | (x >>> (32 - k));
}

/**
 * Input audio with absolute sample positions, for streaming: appended as it arrives, read as
 * step windows (zeros outside what exists), trimmed behind the oldest window still needed.
 */
export class AudioStream {
  private buffer = new Float32Array(1 << 16);
  private start = 0; // absolute index of buffer[0]
  private length = 0; // samples held
  ended = false;

  /** Samples received so far (absolute end). */
  get received(): number {
    return this.start + this.length;
  }

  append(samples: Float32Array): void {
    if (this.length + samples.length > this.buffer.length) {
      const grown = new Float32Array(Math.max(this.buffer.length * 2, this.length + samples.length));
      grown.set(this.buffer.subarray(0, this.length));
      this.buffer = grown;
    }
    this.buffer.set(samples, this.length);
    this.length += samples.length;
  }

  /** Samples [from, from + n) with zeros outside the received range. */
  window(from: number, n: number, out = new Float32Array(n)): Float32Array {
    out.fill(0);
    const lo = Math.max(from, this.start), hi = Math.min(from + n, this.received);
    if (hi > lo) out.set(this.buffer.subarray(lo - this.start, hi - this.start), lo - from);
    return out;
  }

  /** Forgets samples before absolute index `before`. */
  discard(before: number): void {
    const drop = Math.min(Math.max(0, before - this.start), this.length);
    if (drop === 0) return;
    this.buffer.copyWithin(0, drop, this.length);
    this.start += drop;
    this.length -= drop;
  }
}

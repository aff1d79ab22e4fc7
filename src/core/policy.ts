import type { Manifest } from './manifest';
import { StreamWindows } from './windows';
import { accumulate, maxScaledNorm, type ActionParams } from './actions';
import { ddimStep } from './ddim';

/**
 * The three graphs behind one interface, whatever runs them (onnxruntime-web on WebGPU or WASM,
 * or a test double). Shapes follow the manifest: window (W), states (N_obs*V*3),
 * features (H*A), noisy actions (H*3V), observation (H*O), all for batch 1.
 */
export interface PolicyGraphs {
  encodeAudio(window: Float32Array): Promise<Float32Array>;
  observe(states: Float32Array, features: Float32Array): Promise<Float32Array>;
  predictNoise(noisy: Float32Array, timestep: number, observation: Float32Array): Promise<Float32Array>;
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
  frames: Float32Array;
}

export type NoiseSource = (stepIndex: number, length: number) => Float32Array;

/**
 * The streaming policy loop of training/facepolicy/contract/stream.py, step for step:
 * frame n is the face at n / fps; x^0 and the history before it are the template; the step at
 * current frame c reads audio [audioWindowStart(c), + W) (core/windows.ts),
 * observes x^{c-N_obs+1} .. x^c, denoises H actions with K DDIM steps, executes the N_act actions
 * starting at index N_obs - 1 and emits x^{c+1} .. x^{c+N_act}.
 *
 * It holds no model weights and no sessions, only the face's state: a backend switch mid-stream
 * (WebGPU lost) swaps `graphs` and carries on from the same history.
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
  private readonly maxNorm: number;
  /** x^{c-N_obs+1} .. x^c, flat. */
  private history: Float32Array;
  /** Current frame: the newest state in the history is x^c. */
  c = 0;
  stepIndex = 0;
  clampedActions = 0;
  ddimSteps: number;
  /** Standard deviation of the starting sample of each step's DDIM run. */
  initialNoiseScale: number;

  constructor(
    manifest: Manifest,
    template: Float32Array,
    public graphs: PolicyGraphs,
    private readonly noise: NoiseSource = gaussianNoise(1),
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
    this.maxNorm = maxScaledNorm(manifest.actions.beta);
    this.history = new Float32Array(this.nObs * this.frameSize);
    for (let k = 0; k < this.nObs; k++) this.history.set(template, k * this.frameSize);
  }

  /** The newest state x^c. */
  get current(): Float32Array {
    return this.history.subarray((this.nObs - 1) * this.frameSize);
  }

  /**
   * One policy step. `window` holds the step's audio (audioWindow samples, zeros outside the
   * input). Returns N_act frames, flat.
   */
  async step(window: Float32Array, record?: (r: StepRecord) => void): Promise<Float32Array> {
    const timesteps = this.timestepTable[String(this.ddimSteps)];
    if (!timesteps) throw new RangeError(`this model supports DDIM step counts ${Object.keys(this.timestepTable).join(', ')}, not ${this.ddimSteps}`);
    const features = await this.graphs.encodeAudio(window);
    const observation = await this.graphs.observe(this.history, features);
    const noise = this.noise(this.stepIndex, this.horizon * this.frameSize);
    let sample: Float32Array = new Float32Array(noise);
    if (this.initialNoiseScale !== 1) for (let i = 0; i < sample.length; i++) sample[i] *= this.initialNoiseScale;
    for (let i = 0; i < timesteps.length; i++) {
      const tPrev = i + 1 < timesteps.length ? timesteps[i + 1] : -1;
      const epsHat = await this.graphs.predictNoise(sample, timesteps[i], observation);
      sample = ddimStep(sample, epsHat, timesteps[i], tPrev, this.alphasCumprod, sample, this.finalAlphaCumprod);
    }
    const from = (this.nObs - 1) * this.frameSize;
    const executed = sample.subarray(from, from + this.nAct * this.frameSize);
    this.countClamped(executed);
    const frames = accumulate(this.current, executed, this.template, this.action);
    if (record) {
      record({
        c: this.c, audioWindowStart: this.windows.audioWindowStart(this.c), audioWindow: window, audioFeatures: features,
        states: this.history.slice(), observation, noise, actions: sample, frames,
      });
    }
    // The history keeps the newest N_obs states.
    const all = new Float32Array((this.nObs + this.nAct) * this.frameSize);
    all.set(this.history);
    all.set(frames, this.history.length);
    this.history = all.slice(this.nAct * this.frameSize);
    this.c += this.nAct;
    this.stepIndex++;
    return frames;
  }

  private countClamped(actions: Float32Array): void {
    for (let o = 0; o < actions.length; o += this.frameSize) {
      let s = 0;
      for (let i = o; i < o + this.frameSize; i++) s += actions[i] * actions[i];
      if (Math.sqrt(s) / this.action.eps > this.maxNorm) this.clampedActions++;
    }
  }
}

/** Standard normal noise from a seeded generator (xoshiro128** + Box-Muller). */
export function gaussianNoise(seed: number): NoiseSource {
  let a = 0x9e3779b9 ^ seed, b = 0x243f6a88, c = 0xb7e15162, d = seed | 1;
  const next = () => {
    const r = Math.imul(rotl(Math.imul(b, 5), 7), 9);
    const t = b << 9;
    c ^= a; d ^= b; b ^= c; a ^= d; c ^= t; d = rotl(d, 11);
    return (r >>> 0) / 4294967296;
  };
  for (let i = 0; i < 16; i++) next();
  return (_step, length) => {
    const out = new Float32Array(length);
    for (let i = 0; i < length; i += 2) {
      const u = 1 - next(), v = next();
      const m = Math.sqrt(-2 * Math.log(u));
      out[i] = m * Math.cos(2 * Math.PI * v);
      if (i + 1 < length) out[i + 1] = m * Math.sin(2 * Math.PI * v);
    }
    return out;
  };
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

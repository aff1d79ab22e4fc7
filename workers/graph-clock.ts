import type { PolicyGraphs } from '../src/core/policy';
import type { StepParts } from '../src/core/protocol';

/**
 * Passes one policy step's graph calls through and times each (wall time, ms, as the worker
 * sees it: session run plus tensor copies). The rest of the step is JavaScript: the DDIM
 * updates, the action inverse and the accumulation on the face's state.
 */
export class GraphClock implements PolicyGraphs {
  private audioEncoderMs = 0;
  private perceptionMs = 0;
  private closureMs = 0;
  private readonly denoiserCallMs: number[] = [];
  /** Defined exactly when the inner graphs have a closure detector (the loop asks for it by its presence). */
  readonly closure?: (features: Float32Array) => Promise<Float32Array>;

  constructor(readonly inner: PolicyGraphs) {
    if (inner.closure) {
      this.closure = (features) => this.timed(() => inner.closure!(features), (ms) => { this.closureMs += ms; });
    }
  }

  private async timed<T>(call: () => Promise<T>, done: (ms: number) => void): Promise<T> {
    const t0 = performance.now();
    try {
      return await call();
    } finally {
      done(performance.now() - t0);
    }
  }

  encodeAudio(window: Float32Array): Promise<Float32Array> {
    return this.timed(() => this.inner.encodeAudio(window), (ms) => { this.audioEncoderMs += ms; });
  }

  observe(states: Float32Array, features: Float32Array): Promise<Float32Array> {
    return this.timed(() => this.inner.observe(states, features), (ms) => { this.perceptionMs += ms; });
  }

  predictNoise(noisy: Float32Array, timestep: number, observation: Float32Array): Promise<Float32Array> {
    return this.timed(() => this.inner.predictNoise(noisy, timestep, observation), (ms) => { this.denoiserCallMs.push(ms); });
  }

  /** The split of a step that took `stepMs` in all; `closureMs` when the closure detector ran. */
  parts(stepMs: number): StepParts & { closureMs?: number } {
    const denoiserMs = this.denoiserCallMs.reduce((a, b) => a + b, 0);
    return {
      audioEncoderMs: this.audioEncoderMs,
      perceptionMs: this.perceptionMs,
      denoiserMs,
      denoiserCallMs: [...this.denoiserCallMs],
      ...(this.closure ? { closureMs: this.closureMs } : {}),
      otherMs: Math.max(0, stepMs - this.audioEncoderMs - this.perceptionMs - denoiserMs - this.closureMs),
    };
  }
}

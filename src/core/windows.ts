/**
 * The window arithmetic of the model contract (docs/model-contract.md, section 6), in one place:
 * which input samples the policy step at frame c reads, how many must exist before it can run,
 * how many frames an input animates, and the look-ahead. The policy loop, the worker, the file
 * session and the manifest check all read it; tests/unit/windows.test.ts holds it to the
 * manifest's own formulas and to the golden run.
 */
export interface ManifestWindows {
  fps: number;
  sample_rate: number;
  windows: { horizon: number; n_obs: number; n_act: number; audio_left: number; audio_right: number; audio_window: number };
}

export class StreamWindows {
  readonly fps: number;
  readonly sampleRate: number;
  /** Samples of audio each step reads (W). */
  readonly audioWindow: number;
  private readonly w: ManifestWindows['windows'];

  constructor(m: ManifestWindows) {
    this.fps = m.fps;
    this.sampleRate = m.sample_rate;
    this.w = m.windows;
    this.audioWindow = m.windows.audio_window;
  }

  /** First input sample of the step at frame c (may be negative: zeros before the input). */
  audioWindowStart(c: number): number {
    return Math.floor(((c - (this.w.n_obs - 1)) * this.sampleRate) / this.fps + 0.5) - this.w.audio_left;
  }

  /** Input samples that must exist before the step at frame c can run. */
  samplesNeeded(c: number): number {
    return this.audioWindowStart(c) + this.audioWindow;
  }

  /** Frames x^0 .. x^{T-1} that an input of n samples animates (at least x^0). */
  frameCount(samples: number): number {
    return Math.max(1, Math.ceil((samples * this.fps) / this.sampleRate - 1e-9));
  }

  /** Samples of audio one policy step's N_act frames span (rounded up). */
  get stepSamples(): number {
    return Math.ceil((this.w.n_act * this.sampleRate) / this.fps);
  }

  /** What audio_window must be: the horizon's span plus both margins. */
  get expectedAudioWindow(): number {
    return this.w.audio_left + Math.ceil((this.w.horizon * this.sampleRate) / this.fps - 1e-9) + this.w.audio_right;
  }

  /**
   * Audio a step needs after the time of its first emitted frame (contract v2's
   * `windows.lookahead_samples`): the least a live source's face can lag behind its voice.
   */
  get lookaheadSamples(): number {
    return this.audioWindow - this.w.audio_left - Math.floor((this.w.n_obs * this.sampleRate) / this.fps);
  }
}

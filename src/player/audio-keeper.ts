/**
 * Live audio kept for the recording (export, video) at the model's rate, batch by batch, up to a
 * cap: a live source has no end, and only the recording's first seconds are exported.
 */
export class AudioKeeper {
  private batches: Float32Array[] = [];
  private kept = 0;

  constructor(private readonly maxSamples: number) {}

  /** Keeps a copy (the batch itself goes on to the worker, which takes it over). */
  readonly add = (samples: Float32Array): void => {
    if (this.kept >= this.maxSamples) return;
    this.batches.push(samples.slice());
    this.kept += samples.length;
  };

  /** A new utterance: a new recording. */
  reset(): void {
    this.batches = [];
    this.kept = 0;
  }

  joined(): Float32Array {
    const all = new Float32Array(this.kept);
    let o = 0;
    for (const b of this.batches) { all.set(b, o); o += b.length; }
    return all;
  }
}
